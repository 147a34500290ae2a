"""msx localize-video: streams poses.h5, resumes, ranges, several videos, and refuses bad input by name."""

from __future__ import annotations

import os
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
    from magsuture.geometry import DishCalibration

    write_dish(tmp_path / "big.yaml", DishCalibration(other.center_px, other.radius_px, image_size=(1280, 1024)))
    assert run("localize-video", sim.video, "--dish", tmp_path / "big.yaml", "--model", d / "model", "--out", tmp_path / "x.h5") == 1
    assert "1280x1024" in capsys.readouterr().err
    text = tmp_path / "notvideo.mp4"
    text.write_text("hello")
    assert run("localize-video", text, "--dish", d / "dish.yaml", "--model", d / "model", "--out", tmp_path / "x.h5") == 1
    assert "notvideo.mp4" in capsys.readouterr().err
    assert run("localize-video", sim.video, "--frames", "9-3", "--model", d / "model") == 2


# -- #29: resume equals an uninterrupted run, refuses other settings; outputs checked first; empty ranges --------------

NOT_TIMINGS = ("frame", "time_s", "detected", "status", "center_px", "tip_px", "tail_px", "center_mm", "theta", "bits", "n_points",
               "center_mm_filtered", "theta_filtered", "track_status")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 60-frame heavy-blood clip and the shipped model: detections, flips and a bias map to carry over a resume."""
    from magsuture.models_dir import resolve_model_dir

    d = tmp_path_factory.mktemp("lvr")
    sim = simulate_video(d / "b.mp4", category="B", seconds=2.0, seed=4, fps=30, image_size=(320, 256))
    write_dish(d / "b.dish.yaml", read_labels(sim.labels).dish)
    return d, sim, resolve_model_dir(None)


def assert_same_rows(a, b):
    assert a["frame"].tolist() == b["frame"].tolist()
    for name in NOT_TIMINGS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize("batch", ["1", "3"])
def test_a_resumed_run_writes_the_rows_of_an_uninterrupted_one(trained, monkeypatch, tmp_path, batch):
    # With --batch 3 the first run ends within a batch (frames 18-19): the resume recomputes them in the
    # batch an uninterrupted run puts them in (batched inference differs from single frames by round-off).
    d, sim, model = trained
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    args = ("localize-video", sim.video, "--dish", d / "b.dish.yaml", "--model", model, "--batch", batch)
    assert run(*args, "--out", tmp_path / "full.h5") == 0
    assert run(*args, "--out", tmp_path / "part.h5", "--frames", "0-19") == 0
    assert run(*args, "--out", tmp_path / "part.h5", "--resume") == 0
    full, resumed = read_poses(tmp_path / "full.h5"), read_poses(tmp_path / "part.h5")
    assert full["detected"].sum() > 40
    assert_same_rows(full, resumed)


def test_a_resume_after_a_kill_recomputes_the_rows_after_the_last_saved_state(trained, tmp_path):
    from magsuture.errors import Interrupted
    from magsuture.formats.dish import read_dish
    from magsuture.localize.config import LocalizerConfig
    from magsuture.localize.offline import localize_video
    from magsuture.nn.export import make_runner

    d, sim, model = trained
    runner = make_runner(model, backend="auto", threads=None, device="auto", cache_dir=tmp_path / "cache")
    calls = {"n": 0}

    def dies_at_frame_33(batch):
        calls["n"] += 1
        if calls["n"] == 34:
            raise Interrupted(9)
        return runner(batch)

    kw = {"dish": read_dish(d / "b.dish.yaml"), "config": LocalizerConfig(input_size=256), "checkpoint_frames": 8}
    localize_video(sim.video, tmp_path / "full.h5", runner=runner, **kw)
    with pytest.raises(Interrupted):
        localize_video(sim.video, tmp_path / "cut.h5", runner=dies_at_frame_33, **kw)
    cut = read_poses(tmp_path / "cut.h5")
    # Every 8 frames, and on the way out the state after the last frame done (it died within frame 33).
    assert len(cut) == 33 and cut.state["frame"].tolist() == [7, 15, 23, 31, 32]
    summary = localize_video(sim.video, tmp_path / "cut.h5", runner=runner, resume=True, **kw)
    assert summary.resumed_from == 33
    assert_same_rows(read_poses(tmp_path / "full.h5"), read_poses(tmp_path / "cut.h5"))


def test_resume_refuses_other_settings_and_leaves_the_file(setup, tmp_path, capsys, monkeypatch):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    args = ("localize-video", sim.video, "--model", d / "model", "--out", tmp_path / "r.h5")
    assert run(*args, "--dish", d / "dish.yaml", "--frames", "0-3") == 0
    capsys.readouterr()
    assert run(*args, "--dish", d / "dish.yaml", "--resume", "--no-tracking") == 1
    assert "config.tracking (True -> False)" in capsys.readouterr().err
    other = read_labels(sim.labels).dish
    from magsuture.geometry import DishCalibration

    write_dish(tmp_path / "moved.yaml", DishCalibration((other.center_px[0] + 9, other.center_px[1]), other.radius_px))
    assert run(*args, "--dish", tmp_path / "moved.yaml", "--resume") == 1
    assert "dish_center_px" in capsys.readouterr().err
    assert run(*args, "--dish", d / "dish.yaml", "--resume", "--frames", "2-") == 1
    assert "frames_start (0 -> 2)" in capsys.readouterr().err
    torch.manual_seed(1)
    save_model(NeedleNet(preset("tiny", input_size=64)), tmp_path / "other-model", card={"name": "tiny-other"})
    assert run("localize-video", sim.video, "--model", tmp_path / "other-model", "--out", tmp_path / "r.h5", "--dish", d / "dish.yaml", "--resume") == 1
    assert "model_fingerprint" in capsys.readouterr().err
    assert read_poses(tmp_path / "r.h5")["frame"].tolist() == [0, 1, 2, 3]


def test_outputs_that_would_destroy_an_input_are_refused_before_any_work(setup, tmp_path, capsys):
    d, sim = setup
    video_bytes = sim.video.read_bytes()
    labels_bytes = sim.labels.read_bytes()
    base = ("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model")
    assert run(*base, "--out", sim.video) == 1
    assert str(sim.video) in capsys.readouterr().err
    assert run(*base, "--out", sim.labels) == 1
    assert "'labels'" in capsys.readouterr().err
    assert run(*base, "--out", tmp_path / "p.h5", "--overlay", sim.labels) == 1
    capsys.readouterr()
    assert sim.video.read_bytes() == video_bytes and sim.labels.read_bytes() == labels_bytes
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    assert run(*base, "--out", tmp_path / "p.h5", "--overlay", blocker / "o.mp4") == 1
    assert "afile" in capsys.readouterr().err
    assert run(*base, "--out", tmp_path / "p.h5", "--debug-dir", blocker / "dbg") == 1
    assert "--debug-dir" in capsys.readouterr().err
    assert not (tmp_path / "p.h5").exists()


def test_a_run_that_fails_before_its_first_row_leaves_no_poses_file(setup, tmp_path):
    from magsuture.formats.dish import read_dish
    from magsuture.localize.config import LocalizerConfig
    from magsuture.localize.offline import localize_video

    d, sim = setup

    def broken(batch):
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        localize_video(sim.video, tmp_path / "p.h5", dish=read_dish(d / "dish.yaml"), runner=broken, config=LocalizerConfig(input_size=64),
                       overlay=tmp_path / "o.mp4")
    assert not (tmp_path / "p.h5").exists() and not (tmp_path / "o.mp4").exists()


def test_a_frame_range_outside_the_clip_is_an_error(setup, tmp_path, capsys):
    d, sim = setup
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--out", tmp_path / "p.h5", "--frames", "500-600") == 1
    err = capsys.readouterr().err
    assert f"has {sim.n_frames} frames" in err and len(err.strip().splitlines()) == 2  # the model line, the error
    assert not (tmp_path / "p.h5").exists()


def test_the_dish_file_beside_the_video_is_used(setup, tmp_path, capsys, monkeypatch):
    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    video = tmp_path / "clip.mp4"
    shutil.copy(sim.video, video)
    dish = read_labels(sim.labels).dish
    write_dish(tmp_path / "clip.dish.yaml", dish)
    assert run("localize-video", video, "--model", d / "model", "--frames", "0-1") == 0
    err = capsys.readouterr().err
    assert "clip.dish.yaml" in err and "calibrated automatically" not in err
    np.testing.assert_allclose(read_poses(tmp_path / "clip.poses.h5").attrs["dish_center_px"], dish.center_px, atol=1e-3)


@pytest.mark.parametrize("option, value", [("--threads", "nan"), ("--threads", "0"), ("--roi", "nan"), ("--roi", "inf"), ("--batch", "nan")])
def test_numeric_options_refuse_nan_and_out_of_range(setup, tmp_path, option, value):
    d, sim = setup
    assert run("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--out", tmp_path / "p.h5", option, value) == 2


def test_a_file_left_by_sigkill_resumes_to_the_uninterrupted_rows(setup, tmp_path, monkeypatch):
    import subprocess
    import sys
    import textwrap

    d, sim = setup
    monkeypatch.setenv("MSX_CACHE_DIR", str(d / "cache"))
    args = ("localize-video", sim.video, "--dish", d / "dish.yaml", "--model", d / "model", "--backend", "torch")
    assert run(*args, "--out", tmp_path / "full.h5") == 0
    # A run killed (SIGKILL: no clean-up at all) in its 7th frame, every row flushed as it came.
    script = textwrap.dedent(f"""
        import functools, os, signal
        import magsuture.localize.offline as offline
        from magsuture.formats.dish import read_dish
        from magsuture.localize.config import LocalizerConfig
        from magsuture.nn.export import make_runner
        offline.PosesWriter = functools.partial(offline.PosesWriter, flush_interval_s=0.0)
        runner = make_runner({str(d / "model")!r}, backend="torch", threads=1)
        calls = []
        def dies(batch):
            calls.append(1)
            if len(calls) == 7:
                os.kill(os.getpid(), signal.SIGKILL)
            return runner(batch)
        offline.localize_video({str(sim.video)!r}, {str(tmp_path / "cut.h5")!r}, dish=read_dish({str(d / "dish.yaml")!r}), runner=dies,
                       config=LocalizerConfig(input_size=64), checkpoint_frames=4, model_name={str(d / "model")!r})
    """)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == -9, done.stderr
    cut = read_poses(tmp_path / "cut.h5")
    assert len(cut) == 6 and cut.state["frame"].tolist() == [3]  # rows 4 and 5 came after the last saved state
    assert run(*args, "--out", tmp_path / "cut.h5", "--resume") == 0
    assert_same_rows(read_poses(tmp_path / "full.h5"), read_poses(tmp_path / "cut.h5"))
