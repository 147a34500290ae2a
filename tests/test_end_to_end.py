"""Tiny data through the whole pipeline, as a lab would chain the subcommands in a script."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magsuture.formats.dish import read_dish
from magsuture.formats.labels import read_labels
from magsuture.formats.poses import read_poses
from magsuture.formats.servo_log import read_servo_log
from magsuture_cli.main import main


def msx(*args: str) -> None:
    assert main([str(a) for a in args]) == 0, f"msx {' '.join(map(str, args))} failed"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("e2e")


def test_simulate_calibrate_build_train_localize_eval(work, monkeypatch):
    import torch

    torch.set_num_threads(1)
    monkeypatch.setenv("MSX_CACHE_DIR", str(work / "cache"))
    recipe = work / "recipe.yaml"
    recipe.write_text(
        "msx_format: recipe\nmsx_version: 1\nname: e2e\nseed: 77\nfps: 10\nimage_size: [320, 256]\nseconds: 0.6\n"
        "videos: {A: 1, B: 1, C: 1, D: 1}\n"
    )
    msx("simulate", "dataset", "--recipe", recipe, "--out", work / "sim")
    labels = sorted((work / "sim").glob("*.labels.h5"))
    assert len(labels) == 4

    video = work / "sim" / "e2e_A_000.mp4"
    msx("calibrate-dish", video, "--out", work / "dish.yaml")
    truth = read_labels(work / "sim" / "e2e_A_000.labels.h5").dish
    found = read_dish(work / "dish.yaml")
    assert np.hypot(*(np.subtract(found.center_px, truth.center_px))) < 1.5
    assert abs(found.radius_px - truth.radius_px) < 2.0

    msx("build-masks", *labels, "--out", work / "ds.h5", "--size", "64", "--fps", "0")
    msx("train", work / "ds.h5", "--out", work / "model", "--preset", "tiny", "--max-steps", "2", "--test-videos", "e2e_D_000.mp4")
    card = json.loads(json.dumps(__import__("yaml").safe_load((work / "model" / "model.yaml").read_text())))
    assert card["metrics"]["held_out"]["per_category"]["D"]["n_frames"] == 6

    msx("localize-video", video, "--dish", work / "dish.yaml", "--model", work / "model", "--out", work / "a.poses.h5",
        "--overlay", work / "a.overlay.mp4")
    poses = read_poses(work / "a.poses.h5")
    assert len(poses) == 6 and poses["frame"].tolist() == list(range(6))
    assert (work / "a.overlay.mp4").stat().st_size > 0

    msx("eval", work / "a.poses.h5", "--labels", work / "sim" / "e2e_A_000.labels.h5", "--out", work / "report")
    metrics = json.loads((work / "report" / "metrics.json").read_text())
    assert metrics and (work / "report" / "metrics.csv").is_file()


def test_plan_servo_eval(work):
    msx("plan-path", "running", "--passes", "1", "--bite", "2", "--spacing", "3", "--speed", "2.0", "--out", work / "path.yaml")
    msx("servo", "--sim", "--path", work / "path.yaml", "--log", work / "servo.h5", "--localizer", "truth", "--set", "sim.plant=ideal", "--seconds", "6")
    log = read_servo_log(work / "servo.h5")
    assert len(log) > 100
    np.testing.assert_array_equal(log.log["currents_cmd_A"][-1], 0.0)  # the zeroing command is the last row
    err = np.linalg.norm(log.log["tip_true_mm"] - log.log["tip_ref_mm"], axis=1)
    assert np.nanmean(err[len(err) // 2:]) < 0.2
    msx("eval", work / "servo.h5", "--out", work / "servo_report")
    assert (work / "servo_report" / "metrics.json").is_file()
