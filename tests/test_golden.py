"""Golden files: every file kind, as written by an earlier msx, still loads and yields its known values.

The files in ``tests/golden/`` were written once by ``tests/golden/make_golden.py`` (never run
here). The expected values below are the ones that script wrote, hard-coded, so a reader that
changes what an old file means fails here. A new format version gets NEW golden files beside
these; these are never regenerated.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from magsuture.errors import FormatError
from magsuture.formats.common import STAMP_KEYS

GOLDEN = Path(__file__).resolve().parent / "golden"
NAN = math.nan
NAN2 = [NAN, NAN]


def same(got, expected) -> None:
    """Exact equality of arrays (NaN equals NaN; dtype-independent)."""
    np.testing.assert_array_equal(np.asarray(got), np.asarray(expected, dtype=np.asarray(got).dtype))


def refuses(fn, *fragments: str) -> str:
    with pytest.raises(FormatError) as info:
        fn()
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return msg


# -- the directory ------------------------------------------------------------------

EXPECTED_FILES = {
    "dish.yaml", "labels.h5", "poses.h5", "poses_killed.h5", "dataset.h5", "servo.h5", "path.yaml", "recipe.yaml",
    "manifest.yaml", "rig.yaml", "model/model.yaml", "train_config.yaml", "report/metrics.json", "report/metrics.csv",
    "keypoints.csv", "keypoints.json", "labels.h5.session.json",
}


def test_golden_files_are_all_there_and_small():
    found = {str(p.relative_to(GOLDEN)) for p in GOLDEN.rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc")}
    assert EXPECTED_FILES <= found
    sizes = {name: (GOLDEN / name).stat().st_size for name in EXPECTED_FILES}
    assert max(sizes.values()) < 50_000, sizes
    assert sum(sizes.values()) < 200_000


# -- dish.yaml ----------------------------------------------------------------------

def test_dish_v1():
    from magsuture.formats.dish import read_dish

    dish = read_dish(GOLDEN / "dish.yaml")
    assert dish.center_px == (160.25, 128.5)
    assert dish.radius_px == 100.0
    assert dish.diameter_mm == 85.0
    assert dish.image_size == (320, 256)
    assert dish.quality == 0.875
    assert dish.method == "hough+edge-fit"
    assert dish.mm_per_px == 0.425
    raw = yaml.safe_load((GOLDEN / "dish.yaml").read_text())
    assert raw["source"] == "golden.mp4"


# -- labels.h5 ----------------------------------------------------------------------

def test_labels_v1_frames():
    from magsuture.formats.labels import ORIGIN, read_labels

    lab = read_labels(GOLDEN / "labels.h5")
    assert (lab.video, lab.n_frames, lab.fps, lab.frame_size) == ("golden.mp4", 5, 30.0, (320, 256))
    assert (lab.category, lab.source) == ("C", "annotate")
    assert (lab.needle_length_mm, lab.needle_diameter_mm) == (23.5, 0.7176)
    same(lab.present, [True, True, True, False, False])
    same(lab.center_px, [[160.0, 130.0], [162.0, 132.0], [175.0, 130.0], NAN2, NAN2])
    same(lab.theta, [0.7853981633974483, 0.7853981633974483, 0.0, NAN, NAN])
    same(lab.tip_px, [[180.0, 110.0], [182.0, 112.0], [200.0, 130.0], NAN2, NAN2])
    same(lab.tail_px, [[140.0, 150.0], [142.0, 152.0], [150.0, 130.0], NAN2, NAN2])
    same(lab.tip_visible, [True, True, False, False, False])
    same(lab.tail_visible, [True, True, True, False, False])
    same(lab.keyframe, [True, False, True, True, False])
    same(lab.origin, [ORIGIN["manual"], ORIGIN["interpolated"], ORIGIN["manual"], ORIGIN["manual"], ORIGIN["unlabelled"]])
    same(lab.origin, [1, 2, 1, 1, 0])  # the codes themselves are part of the format
    # frame 0: tail (140, 150) -> tip (180, 110) points up and right in the image: 45 degrees CCW in the dish
    assert lab.theta[0] == pytest.approx(math.pi / 4, abs=1e-15)


def test_labels_v1_dish_and_tissue():
    from magsuture.formats.labels import read_labels

    lab = read_labels(GOLDEN / "labels.h5")
    assert lab.dish.center_px == (160.25, 128.5)
    assert (lab.dish.radius_px, lab.dish.diameter_mm, lab.dish.quality, lab.dish.image_size) == (100.0, 85.0, 0.875, (320, 256))
    assert len(lab.tissue) == 2
    square, triangle = lab.tissue
    same(square.vertices_px, [[190.0, 115.0], [215.0, 115.0], [215.0, 145.0], [190.0, 145.0]])
    assert (square.first_frame, square.last_frame) == (2, 3)
    same(triangle.vertices_px, [[100.0, 200.0], [120.0, 190.0], [110.0, 220.0]])
    assert (triangle.first_frame, triangle.last_frame) == (0, 2**62)
    assert [len(lab.tissue_at(i)) for i in range(5)] == [1, 1, 2, 2, 1]
    with h5py.File(GOLDEN / "labels.h5", "r") as f:
        same(f["tissue/offsets"][()], [0, 4, 7])
        same(f["frames/frame"][()], [0, 1, 2, 3, 4])
        assert f["frames/center_px"].attrs["unit"] == "px (u, v), original frame"
        assert f["frames/theta"].attrs["unit"] == "rad, dish frame, tail->tip"


# -- poses.h5 -----------------------------------------------------------------------

POSES_COLUMNS = {
    "frame": [0, 1, 2, 3],
    "time_s": [0.0, 0.03333333333333333, 0.06666666666666667, 0.1],
    "detected": [True, False, True, True],
    "status": [0, 1, 0, 5],
    "center_px": [[160.25, 128.5], NAN2, [177.25, 111.5], [180.0, 112.0]],
    "tip_px": [[187.89705882352942, 128.5], NAN2, [177.25, 83.85294117647058], [157.8507353348789, 128.54599457228585]],
    "tail_px": [[132.60294117647058, 128.5], NAN2, [177.25, 139.14705882352942], [202.1492646651211, 95.45400542771415]],
    "center_mm": [[0.0, -0.0], NAN2, [7.225, 7.225], [8.393749999999999, 7.0125]],
    "theta": [0.0, NAN, 1.5707963267948966, -2.5],
    "bits": [[0.125, 0.0625, 0.875, 0.75], [0.5, 0.5, 0.25, 0.25], [0.9375, 0.25, 0.875, 0.9375], [0.0625, 0.875, 0.125, 0.25]],
    "n_points": [412, 0, 388, 97],
    "center_mm_filtered": [[0.0, -0.0], [0.5, 0.0], [7.225, 7.225], [8.0, 7.5]],
    "theta_filtered": [0.0, 0.0, 1.5707963267948966, 0.75],
    "track_status": [1, 2, 1, 4],
    "stage_ms": [[0.25 * k + 10 * r for k in range(1, 11)] for r in range(4)],
}
POSES_STAGES = ["preprocess", "network", "threshold", "debias", "cluster", "ransac", "needle_points", "correction", "tracking", "total"]
POSES_STATUS = {0: "OK", 1: "NO_MASK_PIXELS", 2: "NO_CLUSTER", 3: "RANSAC_FAILED", 4: "TOO_FEW_INLIERS",
                5: "BOTH_ENDS_HIDDEN_GUESS", 6: "FRAME_ERROR"}


def test_poses_v1():
    from magsuture.formats.poses import TRACK_STATUS, read_poses

    poses = read_poses(GOLDEN / "poses.h5")
    assert len(poses) == 4
    assert set(poses.columns) == set(POSES_COLUMNS)
    for name, expected in POSES_COLUMNS.items():
        same(poses[name], expected)
    # frame 2: centre at (177.25, 111.5) px is 17 px right of and 17 px above the dish centre: +x, +y in mm
    assert poses["center_mm"][2] == pytest.approx([17 * 0.425, 17 * 0.425], abs=1e-12)
    assert poses.status_names == POSES_STATUS
    assert poses.has_filtered
    assert TRACK_STATUS == {"off": 0, "measured": 1, "coasted": 2, "lost": 3, "rejected": 4}
    a = poses.attrs
    assert a["stage_names"] == POSES_STAGES
    assert (a["video"], a["n_frames_video"], a["fps"], a["frame_width"], a["frame_height"]) == ("golden.mp4", 5, 30.0, 320, 256)
    same(a["dish_center_px"], [160.25, 128.5])
    assert (a["dish_radius_px"], a["dish_diameter_mm"], a["model"]) == (100.0, 85.0, "models/golden")
    assert json.loads(a["config"]) == {"input_size": 512, "mask_threshold": 0.5, "dbscan_eps": 3.0}


def test_poses_v1_units_are_recorded():
    with h5py.File(GOLDEN / "poses.h5", "r") as f:
        g = f["poses"]
        assert g["center_px"].attrs["unit"] == "px"
        assert g["center_mm"].attrs["unit"] == "mm"
        assert g["theta"].attrs["unit"] == "rad"
        assert g["time_s"].attrs["unit"] == "s"
        assert g["stage_ms"].attrs["unit"] == "ms"
        assert g["status"].dtype == np.int16 and g["bits"].dtype == np.float32


def test_poses_v1_left_by_a_killed_writer():
    from magsuture.formats.poses import read_poses

    path = GOLDEN / "poses_killed.h5"
    # The SWMR writer died with the file open: plain readers are turned away, SWMR readers are not.
    with pytest.raises(OSError):
        h5py.File(path, "r")
    with h5py.File(path, "r", swmr=True) as f:
        same(f["poses/frame"][()], [0, 1, 2])
    poses = read_poses(path)
    assert len(poses) == 3  # the fourth row was queued, never flushed
    for name, expected in POSES_COLUMNS.items():
        same(poses[name], expected[:3])
    assert poses.attrs["msx_command"] == "make_golden.py --killed-poses poses_killed.h5"


# -- dataset.h5 ---------------------------------------------------------------------

def golden_image(k: int) -> np.ndarray:
    i, j, c = np.meshgrid(np.arange(32), np.arange(32), np.arange(3), indexing="ij")
    return ((7 * i + 3 * j + 50 * c + 100 * k) % 256).astype(np.uint8)


def test_dataset_v1():
    from magsuture.formats.dataset import DatasetReader

    with DatasetReader(GOLDEN / "dataset.h5") as ds:
        assert len(ds) == 2 and ds.size == 32
        assert ds.videos == ["golden.mp4"]
        assert ds.label_files == ["golden.labels.h5"]
        assert ds.video_categories == ["C"]
        assert (ds.attrs["label_files"], ds.attrs["fps"], ds.attrs["n_videos"]) == (["golden.labels.h5"], 0.0, 1)
        same(ds.categories, ["C", "C"])
        same(ds.video_index, [0, 0])
        s0, s1 = ds.sample(0), ds.sample(1)
        assert s0["image"].dtype == np.uint8 and s0["image"].shape == (32, 32, 3)
        same(s0["image"], golden_image(0))
        same(s1["image"], golden_image(1))
        expected_mask = np.zeros((32, 32), np.uint8)
        expected_mask[14:18, 6:26] = 1
        same(s0["mask"], expected_mask)
        same(s1["mask"], np.zeros((32, 32)))
        # heading 0 (tip to the right), tip hidden, tail visible; no needle: all bits 0
        same(s0["bits"], [0, 0, 0, 1])
        same(s1["bits"], [0, 0, 0, 0])
        assert (s0["theta"], bool(s0["present"]), int(s0["frame"])) == (0.0, True, 2)
        assert math.isnan(s1["theta"]) and not s1["present"] and int(s1["frame"]) == 3
    with h5py.File(GOLDEN / "dataset.h5", "r") as f:
        assert f["samples/image"].chunks == (1, 32, 32, 3)  # one image per chunk: random access


# -- servo.h5 -----------------------------------------------------------------------

SERVO_LOG = {
    "tick": [0, 1, 2],
    "t_s": [0.0, 0.1, 0.2],
    "tip_ref_mm": [[-5.0, 0.0], [-4.95, 0.0], [-4.9, 0.0]],
    "tip_measured_mm": [[-5.25, 0.5], NAN2, NAN2],
    "tip_true_mm": [[-5.2, 0.45], [-5.15, 0.4], [-5.1, 0.35]],
    "center_measured_mm": [[-17.0, 0.5], NAN2, NAN2],
    "theta_measured": [0.0, NAN, NAN],
    "theta_true": [0.015625, 0.015625, 0.015625],
    "currents_cmd_A": [[1.0, 0.5, -1.0, -0.5], [1.5, 0.5, -1.5, -0.5], [0.0, 0.0, 0.0, 0.0]],
    "currents_read_A": [[0.96875, 0.5, -1.0, -0.5], [1.5, 0.5, -1.5, -0.5], [0.0, 0.0, 0.0, 0.0]],
    "status": [0, 2, 102],
    "deadline_missed": [False, True, False],
    "stage_ms": [[1.0, 2.0, 0.5, 0.25, 0.125], [1.0, 120.0, 0.5, 0.25, 0.125], [0.0] * 5],
}


def test_servo_log_v1(tmp_path):
    from magsuture.formats.path import read_path
    from magsuture.formats.servo_log import read_servo_log

    log = read_servo_log(GOLDEN / "servo.h5")
    assert len(log) == 3
    assert set(log.log) == set(SERVO_LOG)
    for name, expected in SERVO_LOG.items():
        same(log.log[name], expected)
    same(log.events["t_s"], [0.0, 0.2])
    same(log.events["tick"], [0, 2])
    same(log.events["code"], [50, 102])
    assert log.event_reasons == ["servo started: 3 waypoints, 28.0 s at 10 Hz", "interrupted by the user (Ctrl-C)"]
    a = log.attrs
    assert a["stage_names"] == ["source", "localize", "control", "driver", "log"]
    names = {int(k): v for k, v in json.loads(a["status_names"]).items()}
    assert (names[0], names[2], names[50], names[100], names[102]) == ("ok", "coasting", "started", "end_of_path", "interrupted")
    assert (a["rig"], a["source"], a["driver"], a["localizer"], a["rate_hz"], a["realtime"], a["environment"]) == (
        "default", "sim", "simulated", "truth+noise", 10.0, False, "clean")
    assert json.loads(a["gains"])["current_limit_A"] == 10.0
    assert yaml.safe_load(a["rig_yaml"])["coil_positions_mm"][0] == [70.0, 0.0]
    # the path text is a complete path.yaml: it reads back as the golden path
    (tmp_path / "path.yaml").write_text(a["path_yaml"])
    same(read_path(tmp_path / "path.yaml").waypoints_mm, [[-5.0, 0.0], [5.0, 0.0], [5.0, 4.0]])


# -- YAML kinds ---------------------------------------------------------------------

def test_path_v1():
    from magsuture.formats.path import TissueBand, read_path

    p = read_path(GOLDEN / "path.yaml")
    same(p.waypoints_mm, [[-5.0, 0.0], [5.0, 0.0], [5.0, 4.0]])
    assert (p.speed_mm_s, p.kind) == (0.5, "running")
    assert p.tissue == TissueBand((0.0, 0.0), 90.0, 5.0, 30.0)
    assert p.meta == {"passes": 1, "bite_mm": 2.5, "spacing_mm": 4.0, "turn": "sharp"}
    same(p.times_s, [0.0, 20.0, 28.0])  # t_i = t_{i-1} + |q_i - q_{i-1}| / v_des
    assert p.length_mm == 14.0


def test_recipe_and_manifest_v1():
    from magsuture.formats.recipe import read_manifest, read_recipe

    r = read_recipe(GOLDEN / "recipe.yaml")
    assert (r.name, r.seed, r.fps, r.image_size, r.seconds) == ("golden", 7, 30.0, (320, 256), 0.5)
    assert r.videos == {"A": 1, "B": 0, "C": 2, "D": 1}
    assert r.plant == {"friction": True}
    assert [(j.name, j.category, j.seed) for j in r.jobs()] == [
        ("golden_A_000", "A", 7), ("golden_C_000", "C", 8), ("golden_D_000", "D", 9), ("golden_C_001", "C", 10)]
    m = read_manifest(GOLDEN / "manifest.yaml")
    assert m == {"recipe": "golden", "videos": [{"name": "golden_A_000", "category": "A", "seed": 7, "video": "golden_A_000.mp4",
                                                 "labels": "golden_A_000.labels.h5", "frames": 15}]}


def test_rig_v1():
    from magsuture.rig import read_rig

    rig = read_rig(GOLDEN / "rig.yaml")
    assert rig.name == "default"
    same(rig.coil_positions_m, [[0.07, 0.0], [0.0, 0.07], [-0.07, 0.0], [0.0, -0.07]])
    same(rig.coil_axes, [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    same(rig.coil_moments_T_m3_per_A, [1e-7] * 4)
    assert (rig.coil_radius_m, rig.coil_length_m, rig.coil_turns, rig.coil_face_distance_m) == (0.02, 0.04, 796.0, 0.05)
    assert (rig.needle_moment_A_m2, rig.needle_length_m, rig.magnet_column_length_m) == (0.001535625, 0.0235, 0.021)
    assert rig.drag_translation_N_s_per_m == 0.044586561293398254
    assert rig.drag_rotation_N_m_s_per_rad == 4.760545877802369e-06
    assert (rig.current_limit_A, rig.slew_limit_A_per_s, rig.dish_diameter_m, rig.workspace_margin_m) == (10.0, 10.0, 0.085, 0.002)


def test_model_card_v1_reads_without_weights():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from magsuture.nn.io import read_model_card
    from magsuture.nn.model import NetConfig

    card = read_model_card(GOLDEN / "model")
    assert card.config == NetConfig(encoder_width=0.25, decoder_channels=(16, 16, 8, 8, 8), input_size=32, dropout=0.2)
    assert card.input_size == (32, 32)
    assert card.mean == (0.485, 0.456, 0.406) and card.std == (0.229, 0.224, 0.225)
    assert card.weights_file == GOLDEN / "model" / "weights.pt"
    assert card.weights_dtype == "float16"
    assert card.weights_sha256 == "41aeb7e0b7490b4e2434edb47f9bb431aa866886aa8002248761263181b0926d"
    assert card.parameters == 444557
    assert card.software_version == "0.1.0"
    assert card.card["name"] == "golden"
    assert card.card["metrics"] == {"held_out": {"overall": {"iou": 0.5, "precision": 0.625}}}
    assert card.card["data"]["train_videos"] == ["golden.mp4"]
    assert card.card["authors"] == ["msx tests"]


TRAIN_CONFIG_KEYS = {
    "preset": "tiny", "encoder_width": None, "decoder_channels": None, "epochs": 1, "batch_size": 2, "lr": 0.0001,
    "max_steps": 1, "folds": 0, "fold": 0, "test_videos": [], "seed": 3, "threads": 1, "device": "cpu", "amp": False,
    "encoder_weights": None, "eval_every": 5, "checkpoint_every_s": 120.0,
}


def test_train_config_v1_holds_the_resolved_config():
    pytest.importorskip("torch").set_num_threads(1)
    from magsuture.formats.common import read_yaml
    from magsuture.nn.train import TrainConfig

    version, body = read_yaml(GOLDEN / "train_config.yaml", "train_config", (1,))
    assert version == 1
    assert {k: body[k] for k in TRAIN_CONFIG_KEYS} == TRAIN_CONFIG_KEYS
    assert body["dataset"] == "dataset.h5"
    assert body["net"] == {"encoder_width": 0.25, "decoder_channels": [16, 16, 8, 8, 8], "input_size": 32, "dropout": 0.2}
    assert body["train_videos"] == ["golden.mp4"] and body["test_videos"] == []
    fields = {k: v for k, v in body.items() if k not in ("dataset", "net", "train_videos")}
    config = TrainConfig.from_dict(fields)
    assert (config.preset, config.epochs, config.batch_size, config.max_steps, config.seed) == ("tiny", 1, 2, 1, 3)
    assert config.augment.saturation_range == (0.7, 1.3)
    assert config.loss.dice_weight == 1.0


def test_train_config_v1_reads_with_read_train_config():
    pytest.importorskip("torch").set_num_threads(1)
    from magsuture.nn.train import read_train_config

    values = read_train_config(GOLDEN / "train_config.yaml")
    assert values["preset"] == "tiny"


# -- eval report --------------------------------------------------------------------

REPORT_ROW = {
    "n_frames": 5, "n_present": 3, "n_detected": 3, "n_correct": 2, "n_incorrect": 1, "n_no_detection": 0, "n_flipped": 1,
    "no_detection_rate": 0.0, "incorrect_detection_rate": 0.3333333333333333, "correct_rate": 0.6666666666666666,
    "rms_center_mm": 0.75, "rms_along_mm": 0.5, "rms_across_mm": 0.25, "mean_along_mm": 0.125, "mean_across_mm": -0.0625,
    "p95_center_mm": NAN, "rms_tip_mm": 1.5, "flip_rate": 0.2, "rms_heading_deg": 1.75,
}


def _check_report_rows(rows) -> None:
    assert len(rows) == 2
    video, overall = rows
    assert (video["scope"], video["name"], video["category"], video["pose"]) == ("video", "golden.mp4", "C", "raw")
    assert (overall["scope"], overall["name"], overall["category"], overall["pose"]) == ("overall", "all", "", "raw")
    for key, value in REPORT_ROW.items():
        for row, expected in ((video, value), (overall, 0.875 if key == "rms_center_mm" else value)):
            if isinstance(expected, float) and math.isnan(expected):
                assert math.isnan(row[key]), key
            else:
                assert row[key] == expected and type(row[key]) is type(expected), key


def test_eval_report_v1_json_and_csv():
    from magsuture.metrics.report import read_metrics_csv, read_report

    report = read_report(GOLDEN / "report")
    assert report.kind == "localization"
    _check_report_rows(report.rows)
    assert report.config == {"tolerance_mm": 5.0, "correct_within_mm": 2.0}
    assert report.notes == ["golden report"]
    assert report.inputs == ["golden.poses.h5", "golden.labels.h5"]
    _check_report_rows(read_metrics_csv(GOLDEN / "report" / "metrics.csv", "localization"))
    raw = json.loads((GOLDEN / "report" / "metrics.json").read_text())
    assert raw["rows"][0]["p95_center_mm"] is None  # NaN is JSON null


# -- annotate side files ------------------------------------------------------------

def test_keypoint_csv_and_json():
    from magsuture.annotate.exchange import KeypointRow, read_keypoints_csv, read_keypoints_json

    expected = [
        KeypointRow(0, (140.0, 150.0), (180.0, 110.0), True, True),
        KeypointRow(1, (142.0, 152.0), (182.0, 112.0), True, True),
        KeypointRow(2, (150.0, 130.0), (200.0, 130.0), False, True),
        KeypointRow(3, None, None, False, False),
    ]
    assert read_keypoints_csv(GOLDEN / "keypoints.csv") == expected
    assert read_keypoints_json(GOLDEN / "keypoints.json") == (expected, "C")


def test_session_sidecar():
    from magsuture.annotate.sidecar import read_sidecar, sidecar_path_for

    path = sidecar_path_for(GOLDEN / "labels.h5")
    assert path == GOLDEN / "labels.h5.session.json"
    got = read_sidecar(path, 5)
    assert got["current_frame"] == 2
    same(got["unsure"], [0.125, NAN, 0.875, 0.25, 0.0])
    # for a video of another length, what no longer fits is dropped
    assert read_sidecar(path, 6) == {"current_frame": 2}
    assert read_sidecar(path, 2) == {}


# -- stamps and refusals ------------------------------------------------------------

YAML_KINDS = {
    "dish.yaml": "dish", "path.yaml": "path", "recipe.yaml": "recipe", "manifest.yaml": "sim_manifest", "rig.yaml": "rig",
    "model/model.yaml": "model", "train_config.yaml": "train_config",
}
H5_KINDS = {"labels.h5": "labels", "poses.h5": "poses", "poses_killed.h5": "poses", "dataset.h5": "dataset", "servo.h5": "servo_log"}


@pytest.mark.parametrize("name", sorted(YAML_KINDS))
def test_yaml_stamp(name):
    data = yaml.safe_load((GOLDEN / name).read_text())
    assert list(data)[:4] == list(STAMP_KEYS)
    assert (data["msx_format"], data["msx_version"], data["msx_software_version"]) == (YAML_KINDS[name], 1, "0.1.0")
    assert data["msx_command"] == "make_golden.py"


@pytest.mark.parametrize("name", sorted(H5_KINDS))
def test_h5_stamp(name):
    with h5py.File(GOLDEN / name, "r", swmr=True) as f:
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items() if k in STAMP_KEYS}
    assert (attrs["msx_format"], int(attrs["msx_version"]), attrs["msx_software_version"]) == (H5_KINDS[name], 1, "0.1.0")
    assert attrs["msx_command"].startswith("make_golden.py")


def _yaml_readers():
    from magsuture.formats.dish import read_dish
    from magsuture.formats.path import read_path
    from magsuture.formats.recipe import read_manifest, read_recipe
    from magsuture.rig import read_rig

    return {"dish.yaml": read_dish, "path.yaml": read_path, "recipe.yaml": read_recipe, "manifest.yaml": read_manifest,
            "rig.yaml": read_rig}


@pytest.mark.parametrize("name", ["dish.yaml", "path.yaml", "recipe.yaml", "manifest.yaml", "rig.yaml"])
def test_yaml_future_version_is_refused(tmp_path, name):
    text = (GOLDEN / name).read_text()
    assert "\nmsx_version: 1\n" in text
    target = tmp_path / name
    target.write_text(text.replace("\nmsx_version: 1\n", "\nmsx_version: 2\n"))
    refuses(lambda: _yaml_readers()[name](target), str(target), f"'{YAML_KINDS[name]}' format version 2 is not supported",
            "reads versions 1")


def test_yaml_other_kind_is_refused():
    from magsuture.formats.dish import read_dish

    refuses(lambda: read_dish(GOLDEN / "path.yaml"), "path.yaml", "holds a 'path' file; expected a 'dish' file")


def _h5_readers():
    from magsuture.formats.dataset import DatasetReader
    from magsuture.formats.labels import read_labels
    from magsuture.formats.poses import read_poses
    from magsuture.formats.servo_log import read_servo_log

    return {"labels.h5": read_labels, "poses.h5": read_poses, "dataset.h5": lambda p: DatasetReader(p).close(),
            "servo.h5": read_servo_log}


@pytest.mark.parametrize("name", ["labels.h5", "poses.h5", "dataset.h5", "servo.h5"])
def test_h5_future_version_is_refused(tmp_path, name):
    target = tmp_path / name
    shutil.copy(GOLDEN / name, target)
    with h5py.File(target, "r+") as f:
        f.attrs["msx_version"] = 2
    refuses(lambda: _h5_readers()[name](target), str(target), f"'{H5_KINDS[name]}' format version 2 is not supported",
            "reads versions 1")


def test_h5_other_kind_is_refused():
    from magsuture.formats.poses import read_poses

    refuses(lambda: read_poses(GOLDEN / "labels.h5"), "labels.h5", "holds a 'labels' file; expected a 'poses' file")


def test_report_future_version_is_refused(tmp_path):
    from magsuture.metrics.report import read_report

    body = json.loads((GOLDEN / "report" / "metrics.json").read_text())
    body["msx_version"] = 2
    target = tmp_path / "metrics.json"
    target.write_text(json.dumps(body))
    refuses(lambda: read_report(target), str(target), "'eval_report' format version 2 is not supported")
