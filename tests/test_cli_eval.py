"""``msx eval`` end to end: tables, metrics files, plots, --compare, and refusals naming the files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from magsuture.formats.dataset import DatasetWriter
from magsuture.formats.labels import VideoLabels, write_labels
from magsuture.formats.poses import TRACK_STATUS, PosesWriter
from magsuture.formats.servo_log import ServoLogWriter
from magsuture.geometry import DishCalibration, needle_endpoints
from magsuture_cli import main as cli_main

DISH = DishCalibration(center_px=(160.0, 120.0), radius_px=100.0)
NAN2 = np.full(2, np.nan)


@pytest.fixture
def msx(monkeypatch, capsys):
    """Run ``msx ARGS...``; returns (exit code, stdout, stderr)."""
    monkeypatch.setitem(cli_main.COMMANDS, "eval", ("magsuture_cli.eval", "Evaluate localization, a model or servo runs."))

    def run(*args):
        code = cli_main.main([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


def labels_and_poses(tmp_path, name, category, *, n=20, across_mm=0.5, miss_every=0, seed=0):
    rng = np.random.default_rng(seed)
    lab = VideoLabels.empty(f"clips/{name}.mp4", n, 10.0, (320, 240), category=category, dish=DISH, source="simulate")
    with PosesWriter(tmp_path / f"{name}.poses.h5", status_names={0: "ok", 1: "none"}, stage_names=["total"],
                     attrs={"video": f"{name}.mp4", "frame_width": 320, "frame_height": 240}) as w:
        for i in range(n):
            c = rng.uniform(-10, 10, 2)
            th = rng.uniform(-3, 3)
            tip, tail = needle_endpoints(c, th)
            lab.set_frame(i, tip_px=DISH.mm_to_px(tip), tail_px=DISH.mm_to_px(tail), origin="simulated")
            if miss_every and i % miss_every == 0:
                w.write(frame=i, time_s=i / 10, detected=False, status=1, center_px=NAN2, tip_px=NAN2, tail_px=NAN2, center_mm=NAN2,
                        theta=np.nan, bits=np.zeros(4), n_points=0, center_mm_filtered=NAN2, theta_filtered=np.nan,
                        track_status=TRACK_STATUS["off"], stage_ms=[4.0])
                continue
            e = c + across_mm * np.array([-math.sin(th), math.cos(th)])
            etip, etail = needle_endpoints(e, th)
            w.write(frame=i, time_s=i / 10, detected=True, status=0, center_px=DISH.mm_to_px(e), tip_px=DISH.mm_to_px(etip),
                    tail_px=DISH.mm_to_px(etail), center_mm=e, theta=th, bits=np.zeros(4), n_points=50, center_mm_filtered=e,
                    theta_filtered=th, track_status=TRACK_STATUS["off"], stage_ms=[4.0])
    write_labels(tmp_path / f"{name}.labels.h5", lab)
    return tmp_path / f"{name}.poses.h5", tmp_path / f"{name}.labels.h5"


def servo_run(tmp_path, name, environment, offset_mm):
    path = tmp_path / f"{name}.servo.h5"
    with ServoLogWriter(path, stage_names=["total"], status_names={0: "ok"}, attrs={"environment": environment}) as w:
        for k in range(80):
            t = k * 0.1
            ref = np.array([15 * math.cos(t / 2), 15 * math.sin(t / 2)])
            tip = ref + np.array([offset_mm, 0.0])
            w.tick(tick=k, t_s=t, tip_ref_mm=ref, tip_measured_mm=tip, tip_true_mm=tip, center_measured_mm=NAN2, theta_measured=0.0,
                   theta_true=0.0, currents_cmd_A=np.array([1.0, -1.0, 0.5, 0.0]), currents_read_A=np.full(4, np.nan), status=0,
                   deadline_missed=False, stage_ms=[30.0])
    return path


def test_help(msx):
    code, out, _ = msx("eval", "--help")
    assert code == 0 and "--labels" in out and "--compare" in out and "--incorrect-threshold-mm" in out


def test_localization_report_table_files_and_plots(tmp_path, msx):
    pa, la = labels_and_poses(tmp_path, "a", "A", across_mm=0.5)
    pd, ld = labels_and_poses(tmp_path, "d", "D", across_mm=1.0, miss_every=4, seed=1)
    out = tmp_path / "rep"
    code, stdout, err = msx("eval", pa, pd, "--labels", ld, "--labels", la, "--out", out)
    assert code == 0, err
    assert "RMS centre mm" in stdout and "(0.73)" in stdout and "(2.72)" in stdout and "(29.0)" in stdout
    body = json.loads((out / "metrics.json").read_text())
    rows = {(r["scope"], r["name"]): r for r in body["rows"]}
    assert rows[("category", "A")]["rms_across_mm"] == pytest.approx(0.5)
    assert rows[("category", "D")]["no_detection_rate"] == pytest.approx(5 / 20)
    assert body["config"]["incorrect_threshold_mm"] == 5.0
    assert any("more than 5 mm" in n for n in body["notes"])
    for name in ("metrics.csv", "localization_bars.png", "errors_a.png", "errors_d.png"):
        assert (out / name).stat().st_size > 1000, name


def test_threshold_flag_and_compare(tmp_path, msx):
    pa, la = labels_and_poses(tmp_path, "a", "A", across_mm=0.5)
    code, _, _ = msx("eval", pa, "--labels", la, "--out", tmp_path / "old", "--no-plots")
    assert code == 0 and not list((tmp_path / "old").glob("*.png"))
    code, stdout, _ = msx("eval", pa, "--labels", la, "--out", tmp_path / "strict", "--incorrect-threshold-mm", 0.3,
                          "--compare", tmp_path / "old", "--no-plots")
    assert code == 0
    strict = json.loads((tmp_path / "strict" / "metrics.json").read_text())
    assert strict["rows"][0]["incorrect_detection_rate"] == 1.0
    assert any("more than 0.3 mm" in n for n in strict["notes"])
    assert "change against" in stdout and "worse: " in stdout
    assert "+100.0" in stdout  # incorrect detections went from 0 to 100 %
    # A report directory alone prints the report again.
    code, stdout, _ = msx("eval", tmp_path / "strict")
    assert code == 0 and "localization" in stdout and "100.0" in stdout


def test_servo_report_with_paper_values_and_plots(tmp_path, msx):
    runs = [servo_run(tmp_path, "r1", "A", 2.0), servo_run(tmp_path, "r2", "C", 4.0)]
    code, stdout, err = msx("eval", *runs, "--out", tmp_path / "rep")
    assert code == 0, err
    assert "tip RMS mm" in stdout and "(3.00)" in stdout and "(3.70)" in stdout
    body = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    rows = {(r["scope"], r["name"]): r for r in body["rows"]}
    assert rows[("environment", "C")]["tip_rms_mm"] == pytest.approx(4.0)
    assert rows[("overall", "all")]["tip_rms_mm"] == pytest.approx(math.sqrt(10))
    assert rows[("run", "r1")]["loop_p50_ms"] == pytest.approx(30.0)
    for name in ("control_bars.png", "servo_r1.png", "servo_r2.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 1000
    assert len((tmp_path / "rep" / "metrics.csv").read_text().splitlines()) == 1 + 5  # header, 2 runs, 2 environments, overall


def test_segmentation_with_a_model_on_chosen_videos(tmp_path, msx, monkeypatch):
    size = 8
    with DatasetWriter(tmp_path / "d.h5", size=size) as w:
        for v, cat in enumerate("BD"):
            w.add_video(f"v{v}.mp4", f"v{v}.labels.h5", cat)
            for i in range(3):
                mask = np.zeros((size, size), np.uint8)
                mask[2:4, 1:7] = 1
                w.add_sample(image=np.zeros((size, size, 3), np.uint8), mask=mask, bits=np.array([1, 0, 1, 1], np.uint8), theta=0.5,
                             present=True, video_index=v, frame=i, category=cat)
    (tmp_path / "model").mkdir()

    def fake_predict_fn(model_dir, backend, threads):
        def predict(images):
            prob = np.zeros(images.shape[:3])
            prob[:, 2:4, 1:4] = 0.9  # half the needle
            return prob, np.tile([0.9, 0.1, 0.9, 0.1], (len(images), 1))
        return predict

    import magsuture_cli.eval as eval_module

    monkeypatch.setattr(eval_module, "_model_predict_fn", fake_predict_fn)
    code, stdout, err = msx("eval", "--model", tmp_path / "model", "--dataset", tmp_path / "d.h5", "--videos", "v1", "--out", tmp_path / "rep")
    assert code == 0, err
    body = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    rows = {(r["scope"], r["name"]): r for r in body["rows"]}
    assert set(rows) == {("video", "v1"), ("category", "D"), ("overall", "all")}
    assert rows[("overall", "all")]["iou"] == pytest.approx(0.5) and rows[("overall", "all")]["precision"] == 1.0
    assert rows[("overall", "all")]["tail_visible_accuracy"] == 0.0 and rows[("overall", "all")]["angle_up_accuracy"] == 1.0
    assert (tmp_path / "rep" / "segmentation_bars.png").stat().st_size > 1000
    code, _, err = msx("eval", "--model", tmp_path / "model", "--dataset", tmp_path / "d.h5", "--videos", "nope")
    assert code == 1 and "--videos nope" in err and "v0.mp4" in err


def test_refusals_name_the_files(tmp_path, msx):
    pa, la = labels_and_poses(tmp_path, "a", "A")
    pb, lb = labels_and_poses(tmp_path, "b", "B", seed=3)
    code, _, err = msx("eval", pa, "--out", tmp_path / "r")
    assert code == 1 and "--labels" in err
    code, _, err = msx("eval", pa, "--labels", lb, "--out", tmp_path / "r")
    assert code == 1 and "a.poses.h5" in err and "b.labels.h5" in err
    code, _, err = msx("eval", la, "--out", tmp_path / "r")
    assert code == 1 and "a.labels.h5" in err and "holds a 'labels' file" in err
    run = servo_run(tmp_path, "r1", "A", 1.0)
    code, _, err = msx("eval", pa, run, "--labels", la, "--out", tmp_path / "r")
    assert code == 1 and "one kind at a time" in err
    code, _, err = msx("eval", "--model", tmp_path)
    assert code == 2 and "--dataset" in err
    assert not (tmp_path / "r").exists()


# -- #29: another recording of the same name, empty datasets, killed runs, what the RMS covers, outputs, numbers -------


def test_poses_of_another_recording_with_the_same_name_are_refused(tmp_path, msx):
    # Labels of a 20-frame a.mp4; poses of the first 20 frames of another, 30-frame a.mp4.
    _, la = labels_and_poses(tmp_path, "a", "A")
    other = tmp_path / "other"
    other.mkdir()
    pa, _ = labels_and_poses(other, "a", "A", n=20)
    import h5py

    with h5py.File(pa, "r+") as f:
        f.attrs["n_frames_video"] = 30
    code, _, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "r")
    assert code == 1 and str(pa) in err and str(la) in err and "30 frames" in err and "20 frames" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_a_model_on_an_empty_dataset_is_an_error(tmp_path, msx):
    with DatasetWriter(tmp_path / "d.h5", size=8) as w:
        w.add_video("v0.mp4", "v0.labels.h5", "A")
    (tmp_path / "model").mkdir()
    code, _, err = msx("eval", "--model", tmp_path / "model", "--dataset", tmp_path / "d.h5", "--out", tmp_path / "rep")
    assert code == 1 and "d.h5" in err and "no samples" in err
    assert not (tmp_path / "rep").exists()


def test_a_servo_log_without_an_end_event_is_reported_as_killed(tmp_path, msx):
    killed = servo_run(tmp_path, "killed", "A", 2.0)  # rows only: no stop row, no stop event (SIGKILL)
    code, stdout, err = msx("eval", killed, "--out", tmp_path / "rep", "--no-plots")
    assert code == 0, err
    body = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert {r["stop"] for r in body["rows"]} == {"no end event"}
    assert "killed: no end event: the run was killed or crashed" in " ".join(stdout.split())
    assert any("no end event: the run was killed or crashed" in n for n in body["notes"])


def test_the_summary_says_what_the_rms_covers(tmp_path, msx):
    # 4 of 5 detections are 8 mm off (incorrect): the RMS covers the fifth only.
    pa, la = labels_and_poses(tmp_path, "a", "A", n=20, across_mm=8.0)
    import h5py

    from magsuture.formats.labels import read_labels

    lab = read_labels(la)
    with h5py.File(pa, "r+") as f:
        center = f["poses/center_px"][()]
        center[::5] = lab.center_px[::5]
        f["poses/center_px"][...] = center
    code, stdout, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep", "--no-plots")
    assert code == 0, err
    text = " ".join(stdout.split())
    assert "correct %" in text and "(correct det.)" in text and "cover the correct detections only" in text
    assert "The RMS errors cover correct detections only: 20.0% of the 20 frames; 80.0% were incorrect" in text
    body = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert any("cover correct detections only: 20.0%" in n for n in body["notes"])


def test_report_outputs_never_replace_an_input_or_a_foreign_file(tmp_path, msx):
    pa, la = labels_and_poses(tmp_path, "a", "A")
    code, _, err = msx("eval", pa, "--labels", la, "--out", la)
    assert code == 2 and "--out" in err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "metrics.csv").write_text("my,own,table\n")
    code, _, err = msx("eval", pa, "--labels", la, "--out", mine)
    assert code == 1 and "metrics.csv" in err and (mine / "metrics.csv").read_text() == "my,own,table\n"
    code, _, _ = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep", "--no-plots")
    assert code == 0
    code, _, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep", "--compare", tmp_path / "rep" / "metrics.json")
    assert code == 1 and "is also an input" in err
    code, _, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep", "--compare", tmp_path / "rep")
    assert code == 1 and "is also an input" in err
    code, _, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep")  # a rerun replaces its own report
    assert code == 0, err


@pytest.mark.parametrize("option, value", [("--incorrect-threshold-mm", "nan"), ("--incorrect-threshold-mm", "0"), ("--flip-threshold-deg", "inf"),
                                           ("--flip-threshold-deg", "200"), ("--settle-threshold-mm", "nan"), ("--saturation-fraction", "1.5"),
                                           ("--batch-size", "0"), ("--threads", "nan")])
def test_numeric_options_refuse_nan_and_out_of_range(tmp_path, msx, option, value):
    pa, la = labels_and_poses(tmp_path, "a", "A")
    code, _, err = msx("eval", pa, "--labels", la, "--out", tmp_path / "rep", option, value)
    assert code == 2 and option in err
