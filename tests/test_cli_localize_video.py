"""msx localize-video: streams poses.h5, resumes, ranges, several videos, and refuses bad input by name."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from magsuture.formats.dish import write_dish
from magsuture.formats.labels import read_labels
from magsuture.formats.poses import read_poses
from magsuture.nn.io import save_model
from magsuture.nn.model import NeedleNet, preset
from magsuture.sim.video import simulate_video
from magsuture_cli.main import main

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("lv")
    sim = simulate_video(d / "v.mp4", category="A", seconds=1.0, seed=4, fps=10, image_size=(320, 256))
    torch.manual_seed(0)
    save_model(NeedleNet(preset("tiny", input_size=64)), d / "model", card={"name": "tiny-test"})
    write_dish(d / "dish.yaml", read_labels(sim.labels).dish)
    return d, sim


def run(*args):
    return main([str(a) for a in args])


def test_writes_one_row_per_frame_with_overlay(setup, monkeypatch):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--out", d / "p.h5", "--overlay", d / "o.mp4",
               "--debug-dir", d / "dbg", "--debug-frames", "2") == 0
    poses = read_poses(d / "p.h5")
    assert poses["frame"].tolist() == list(range(sim.n_frames))
    assert poses.attrs["video"] == str(sim.video)
    undetected = ~poses["detected"]
    assert np.isnan(poses["center_px"][undetected]).all()
    assert (d / "o.mp4").stat().st_size > 0
    assert sorted(p.name for p in (d / "dbg").glob("frame000002_*.png"))[:2] == ["frame000002_1_input.png", "frame000002_2_network_mask.png"]


def test_frame_range_and_resume(setup, monkeypatch):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--out", d / "r.h5", "--frames", "0-3") == 0
    assert read_poses(d / "r.h5")["frame"].tolist() == [0, 1, 2, 3]
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--out", d / "r.h5", "--resume") == 0
    assert read_poses(d / "r.h5")["frame"].tolist() == list(range(sim.n_frames))


def test_batched_inference_writes_every_frame_once(setup, monkeypatch):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    args = ("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--backend", "torch")
    assert run(*args, "--out", d / "b1.h5") == 0
    assert run(*args, "--out", d / "b4.h5", "--batch", "4") == 0
    one, four = read_poses(d / "b1.h5"), read_poses(d / "b4.h5")
    assert four["frame"].tolist() == list(range(sim.n_frames))
    np.testing.assert_allclose(four["bits"], one["bits"], atol=1e-4)


def test_several_videos_and_automatic_dish(setup, monkeypatch, capsys):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    second = d / "w.mp4"
    shutil.copy(sim.video, second)
    assert run("localize-video", sim.video, second, "--model", d / "model", "--out-dir", d / "many") == 0
    assert {p.name for p in (d / "many").glob("*.poses.h5")} == {"v.poses.h5", "w.poses.h5"}
    assert "calibrated automatically" in capsys.readouterr().err


def test_refusals_name_the_file(setup, tmp_path, capsys):
    d, sim = setup
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", tmp_path / "nomodel", "--out", tmp_path / "x.h5") == 1
    assert "nomodel" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(d / "model", broken)
    (broken / "weights.pt").write_bytes(b"not a checkpoint")
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", broken, "--out", tmp_path / "x.h5") == 1
    assert "weights.pt" in capsys.readouterr().err
    other = read_labels(sim.labels).dish
    from magsuture.frames import DishCalibration

    write_dish(tmp_path / "big.yaml", DishCalibration(other.center_px, other.radius_px, image_size=(1280, 1024)))
    assert run("localize-video", sim.video, "--dish", tmp_path / "big.yaml", "--model", d / "model", "--out", tmp_path / "x.h5") == 1
    assert "1280x1024" in capsys.readouterr().err
    text = tmp_path / "notvideo.mp4"
    text.write_text("hello")
    assert run("localize-video", text, "--dish", d / "dish.yaml", "--model", d / "model", "--out", tmp_path / "x.h5") == 1
    assert "notvideo.mp4" in capsys.readouterr().err
    assert run("localize-video", sim.video, "--frames", "9-3", "--model", d / "model") == 2
