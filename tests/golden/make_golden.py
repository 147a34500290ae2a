"""Write the golden files of ``tests/golden/``: one small file per file kind and format version.

This script is the record of how the golden files were made; the tests never run it.
They read the files it wrote and compare them with values hard-coded in
``tests/test_golden.py``, which proves that files written by an earlier msx still
load. Re-running it is only right when a format version is ADDED: then write the
new version's files under new names and keep the old ones (an old golden file is
never regenerated, or it would prove nothing).

Usage::

    .venv/bin/python tests/golden/make_golden.py [--out DIR] [--force]

Every value below is fixed, so the content (not the stamps' ``msx_command``,
nor HDF5's internal timestamps) is the same on every run.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from magsuture.formats.dataset import DatasetWriter
from magsuture.formats.dish import write_dish
from magsuture.formats.labels import TissuePolygon, VideoLabels, write_labels
from magsuture.formats.path import SuturePath, TissueBand, write_path
from magsuture.formats.poses import TRACK_STATUS, PosesWriter
from magsuture.formats.recipe import Recipe, write_manifest, write_recipe
from magsuture.formats.servo_log import ServoLogWriter
from magsuture.geometry import DishCalibration, needle_endpoints
from magsuture.localize.result import STAGE_NAMES, status_names
from magsuture.masks import label_bits
from magsuture.rig import load_rig, write_rig
from magsuture.servo.loop import STAGES as SERVO_LOOP_STAGES
from magsuture.servo.safety import STATUS_NAMES as SERVO_STATUS_NAMES

HERE = Path(__file__).resolve().parent

DISH = DishCalibration(center_px=(160.25, 128.5), radius_px=100.0, diameter_mm=85.0, image_size=(320, 256),
                       quality=0.875, method="hough+edge-fit")
VIDEO = "golden.mp4"
FPS = 30.0
SIZE = 32
# What localize-video and servo write in these attributes (copied, as they were when the files were made).
POSES_STAGES = STAGE_NAMES
POSES_STATUS = status_names()
SERVO_STAGES = SERVO_LOOP_STAGES
SERVO_STATUS = SERVO_STATUS_NAMES


def golden_image(k: int) -> np.ndarray:
    """(SIZE, SIZE, 3) uint8 pattern of sample ``k``: ``(7 i + 3 j + 50 c + 100 k) mod 256``."""
    i, j, c = np.meshgrid(np.arange(SIZE), np.arange(SIZE), np.arange(3), indexing="ij")
    return ((7 * i + 3 * j + 50 * c + 100 * k) % 256).astype(np.uint8)


def write_golden_labels(path: Path) -> VideoLabels:
    labels = VideoLabels.empty(VIDEO, 5, FPS, (320, 256), category="C", dish=DISH, source="annotate")
    labels.set_frame(0, tip_px=(180.0, 110.0), tail_px=(140.0, 150.0), origin="manual", keyframe=True)
    labels.set_frame(1, tip_px=(182.0, 112.0), tail_px=(142.0, 152.0), origin="interpolated")
    labels.set_frame(2, tip_px=(200.0, 130.0), tail_px=(150.0, 130.0), tip_visible=False, origin="manual", keyframe=True)
    labels.set_frame(3, tip_px=None, tail_px=None, origin="manual", keyframe=True)
    # frame 4 stays unlabelled
    labels.tissue = [
        TissuePolygon(np.array([[190.0, 115.0], [215.0, 115.0], [215.0, 145.0], [190.0, 145.0]]), 2, 3),
        TissuePolygon(np.array([[100.0, 200.0], [120.0, 190.0], [110.0, 220.0]])),  # every frame (default range)
    ]
    write_labels(path, labels)
    return labels


def _pose_columns(center_px: tuple[float, float], theta: float) -> dict[str, np.ndarray]:
    center_mm = DISH.px_to_mm(np.array(center_px))
    tip_mm, tail_mm = needle_endpoints(center_mm, theta)
    return {"center_px": np.array(center_px), "center_mm": center_mm,
            "tip_px": DISH.mm_to_px(tip_mm), "tail_px": DISH.mm_to_px(tail_mm), "theta": theta}


POSES_ATTRS = {
    "video": VIDEO, "n_frames_video": 5, "fps": FPS, "frame_width": 320, "frame_height": 256,
    "dish_center_px": list(DISH.center_px), "dish_radius_px": DISH.radius_px, "dish_diameter_mm": DISH.diameter_mm,
    "model": "models/golden", "config": '{"input_size": 512, "mask_threshold": 0.5, "dbscan_eps": 3.0}',
}


def poses_rows() -> list[dict]:
    stage = np.arange(1, 11, dtype=np.float32) / 4  # 0.25 .. 2.5 ms
    r0 = _pose_columns((160.25, 128.5), 0.0)
    r2 = _pose_columns((177.25, 111.5), math.pi / 2)
    r3 = _pose_columns((180.0, 112.0), -2.5)
    return [
        {"frame": 0, "time_s": 0.0, "detected": True, "status": 0, **r0,
         "bits": np.array([0.125, 0.0625, 0.875, 0.75], np.float32), "n_points": 412,
         "center_mm_filtered": r0["center_mm"], "theta_filtered": r0["theta"], "track_status": TRACK_STATUS["measured"],
         "stage_ms": stage},
        # no detection: the coordinates are left out and fill with NaN; the network's bits still exist
        {"frame": 1, "time_s": 1 / FPS, "detected": False, "status": 1,
         "bits": np.array([0.5, 0.5, 0.25, 0.25], np.float32), "n_points": 0,
         "center_mm_filtered": np.array([0.5, 0.0]), "theta_filtered": 0.0, "track_status": TRACK_STATUS["coasted"],
         "stage_ms": stage + 10},
        {"frame": 2, "time_s": 2 / FPS, "detected": True, "status": 0, **r2,
         "bits": np.array([0.9375, 0.25, 0.875, 0.9375], np.float32), "n_points": 388,
         "center_mm_filtered": r2["center_mm"], "theta_filtered": r2["theta"], "track_status": TRACK_STATUS["measured"],
         "stage_ms": stage + 20},
        {"frame": 3, "time_s": 3 / FPS, "detected": True, "status": 5, **r3,
         "bits": np.array([0.0625, 0.875, 0.125, 0.25], np.float32), "n_points": 97,
         "center_mm_filtered": np.array([8.0, 7.5]), "theta_filtered": 0.75, "track_status": TRACK_STATUS["rejected"],
         "stage_ms": stage + 30},
    ]


def write_golden_poses(path: Path) -> None:
    with PosesWriter(path, status_names=POSES_STATUS, stage_names=POSES_STAGES, attrs=POSES_ATTRS) as w:
        for row in poses_rows():
            w.write(**row)


def killed_poses_writer(path: Path) -> None:
    """Child process: stream three flushed rows and one queued row, then die by SIGKILL."""
    w = PosesWriter(path, status_names=POSES_STATUS, stage_names=POSES_STAGES, attrs=POSES_ATTRS, flush_interval_s=3600)
    rows = poses_rows()
    for row in rows[:3]:
        w.write(**row)
    w.flush()
    w.write(**rows[3])  # queued, never flushed: lost with the process
    os.kill(os.getpid(), signal.SIGKILL)


def write_golden_dataset(path: Path) -> None:
    w = DatasetWriter(path, size=SIZE, attrs={"label_files": ["golden.labels.h5"], "fps": 0.0, "n_videos": 1})
    vi = w.add_video(VIDEO, "golden.labels.h5", "C")
    mask = np.zeros((SIZE, SIZE), np.uint8)
    mask[14:18, 6:26] = 1
    w.add_sample(image=golden_image(0), mask=mask, bits=label_bits(0.0, False, True, True), theta=0.0, present=True,
                 video_index=vi, frame=2, category="C")
    w.add_sample(image=golden_image(1), mask=np.zeros((SIZE, SIZE), np.uint8), bits=label_bits(math.nan, False, False, False),
                 theta=math.nan, present=False, video_index=vi, frame=3, category="C")
    w.close()


GOLDEN_PATH = SuturePath(np.array([[-5.0, 0.0], [5.0, 0.0], [5.0, 4.0]]), 0.5, "running",
                         TissueBand((0.0, 0.0), 90.0, 5.0, 30.0), {"passes": 1, "bite_mm": 2.5, "spacing_mm": 4.0, "turn": "sharp"})


def write_golden_servo(path: Path, path_yaml_text: str, rig_yaml_text: str) -> None:
    attrs = {
        "rig": "default", "rig_yaml": rig_yaml_text, "path_yaml": path_yaml_text,
        "gains": '{"controller": {"gain_per_s": 1.0}, "current_limit_A": 10.0, "slew_limit_A_per_s": 10.0}',
        "source": "sim", "driver": "simulated", "localizer": "truth+noise", "rate_hz": 10.0, "realtime": False,
        "environment": "clean",
    }
    nan2 = np.full(2, np.nan)
    w = ServoLogWriter(path, stage_names=SERVO_STAGES, status_names=SERVO_STATUS, attrs=attrs)
    w.event(t_s=0.0, tick=0, code=50, reason="servo started: 3 waypoints, 28.0 s at 10 Hz")
    w.tick(tick=0, t_s=0.0, tip_ref_mm=[-5.0, 0.0], tip_measured_mm=[-5.25, 0.5], tip_true_mm=[-5.2, 0.45],
           center_measured_mm=[-17.0, 0.5], theta_measured=0.0, theta_true=0.015625,
           currents_cmd_A=[1.0, 0.5, -1.0, -0.5], currents_read_A=[0.96875, 0.5, -1.0, -0.5],
           status=0, deadline_missed=False, stage_ms=np.array([1.0, 2.0, 0.5, 0.25, 0.125], np.float32))
    # localization failed this tick: the measured columns are left out and fill with NaN
    w.tick(tick=1, t_s=0.1, tip_ref_mm=[-4.95, 0.0], tip_true_mm=[-5.15, 0.4], theta_true=0.015625,
           currents_cmd_A=[1.5, 0.5, -1.5, -0.5], currents_read_A=[1.5, 0.5, -1.5, -0.5],
           status=2, deadline_missed=True, stage_ms=np.array([1.0, 120.0, 0.5, 0.25, 0.125], np.float32))
    # the zeroing row, logged with the stop's code
    w.tick(tick=2, t_s=0.2, tip_ref_mm=[-4.9, 0.0], tip_measured_mm=nan2, tip_true_mm=[-5.1, 0.35],
           center_measured_mm=nan2, theta_measured=math.nan, theta_true=0.015625,
           currents_cmd_A=np.zeros(4), currents_read_A=np.zeros(4), status=102, deadline_missed=False,
           stage_ms=np.zeros(5, np.float32))
    w.event(t_s=0.2, tick=2, code=102, reason="interrupted by the user (Ctrl-C)")
    w.close()


def write_golden_model_card(directory: Path) -> None:
    """``model.yaml`` written by :func:`save_model` for a tiny network (its weights are not kept)."""
    import torch

    from magsuture.nn.io import save_model
    from magsuture.nn.model import NeedleNet, NetConfig

    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = NeedleNet(NetConfig(encoder_width=0.25, decoder_channels=(16, 16, 8, 8, 8), input_size=32, dropout=0.2))
    card = {
        "name": "golden",
        "description": "tiny network for the golden-file tests (weights not kept)",
        "training": {"preset": "tiny", "epochs": 1, "batch_size": 2, "lr": 0.0001},
        "metrics": {"held_out": {"overall": {"iou": 0.5, "precision": 0.625}}},
        "data": {"dataset": "dataset.h5", "train_videos": [VIDEO], "test_videos": []},
        "reproduce": "msx train dataset.h5 --out models/golden --preset tiny --epochs 1",
        "license": "CC0-1.0",
        "authors": ["msx tests"],
        "notes": "golden",
    }
    with tempfile.TemporaryDirectory() as tmp:
        save_model(model, tmp, card=card, fp16=True)
        directory.mkdir(parents=True, exist_ok=True)
        shutil.copy(Path(tmp) / "model.yaml", directory / "model.yaml")


def write_golden_train_config(out: Path, dataset: Path) -> None:
    """``train_config.yaml`` as :func:`train_model` writes it (one step on the golden dataset)."""
    import torch

    from magsuture.nn.train import TrainConfig, train_model

    torch.set_num_threads(1)
    config = TrainConfig(preset="tiny", epochs=1, batch_size=2, max_steps=1, seed=3, threads=1, device="cpu")
    with tempfile.TemporaryDirectory() as tmp:
        train_model(dataset.name, Path(tmp) / "run", config, name="golden")
        shutil.copy(Path(tmp) / "run" / "train_config.yaml", out)


def write_golden_report(directory: Path) -> None:
    from magsuture.metrics.report import Report, write_report

    base = {"n_frames": 5, "n_present": 3, "n_detected": 3, "n_correct": 2, "n_incorrect": 1, "n_no_detection": 0,
            "n_flipped": 1, "no_detection_rate": 0.0, "incorrect_detection_rate": 1 / 3, "correct_rate": 2 / 3,
            "rms_center_mm": 0.75, "rms_along_mm": 0.5, "rms_across_mm": 0.25, "mean_along_mm": 0.125,
            "mean_across_mm": -0.0625, "p95_center_mm": math.nan, "rms_tip_mm": 1.5, "flip_rate": 0.2,
            "rms_heading_deg": 1.75}
    rows = [
        {"scope": "video", "name": VIDEO, "category": "C", "pose": "raw", **base},
        {"scope": "overall", "name": "all", "category": "", "pose": "raw", **base, "rms_center_mm": 0.875},
    ]
    write_report(directory, Report("localization", rows, {"tolerance_mm": 5.0, "correct_within_mm": 2.0},
                                   ["golden report"], ["golden.poses.h5", "golden.labels.h5"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="directory to write (default: this script's)")
    parser.add_argument("--force", action="store_true", help="overwrite existing golden files")
    parser.add_argument("--killed-poses", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.killed_poses:
        killed_poses_writer(args.killed_poses)
        return 1  # not reached
    out = args.out.resolve()
    if (out / "labels.h5").exists() and not args.force:
        print(f"{out}: golden files exist and old golden files are never regenerated; write new ones with --out NEW_DIR", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    os.chdir(out)  # recorded paths (dataset, label files) are relative to the golden directory

    write_dish(out / "dish.yaml", DISH, source=VIDEO)
    labels = write_golden_labels(out / "labels.h5")
    write_golden_poses(out / "poses.h5")
    killed = out / "poses_killed.h5"
    if killed.exists():
        killed.unlink()
    child = subprocess.run([sys.executable, __file__, "--killed-poses", killed.name], cwd=out)
    assert child.returncode == -signal.SIGKILL, child.returncode
    write_golden_dataset(out / "dataset.h5")
    write_path(out / "path.yaml", GOLDEN_PATH)
    write_recipe(out / "recipe.yaml", Recipe("golden", seed=7, fps=30.0, image_size=(320, 256), seconds=0.5,
                                             videos={"A": 1, "B": 0, "C": 2, "D": 1}, plant={"friction": True}))
    write_manifest(out / "manifest.yaml", {"recipe": "golden", "videos": [
        {"name": "golden_A_000", "category": "A", "seed": 7, "video": "golden_A_000.mp4",
         "labels": "golden_A_000.labels.h5", "frames": 15}]})
    rig = load_rig("default")
    write_rig(out / "rig.yaml", rig)
    import yaml

    write_golden_servo(out / "servo.h5", (out / "path.yaml").read_text(), yaml.safe_dump(rig.to_yaml_body(), sort_keys=False))
    write_golden_model_card(out / "model")
    write_golden_train_config(out / "train_config.yaml", out / "dataset.h5")
    write_golden_report(out / "report")

    from magsuture.annotate.exchange import write_keypoints_csv, write_keypoints_json
    from magsuture.annotate.sidecar import sidecar_path_for, write_sidecar

    write_keypoints_csv(out / "keypoints.csv", labels)
    write_keypoints_json(out / "keypoints.json", labels)
    write_sidecar(sidecar_path_for(out / "labels.h5"), labels_name="labels.h5", n_frames=5, current_frame=2,
                  unsure=np.array([0.125, math.nan, 0.875, 0.25, 0.0]))
    total = 0
    for p in sorted(out.rglob("*")):
        if p.is_file() and p.suffix != ".py" and "__pycache__" not in p.parts:
            total += p.stat().st_size
            print(f"{p.stat().st_size:7d}  {p.relative_to(out)}")
    print(f"{total:7d}  total")
    return 0


if __name__ == "__main__":
    sys.exit(main())
