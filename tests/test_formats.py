"""Tests of :mod:`magsuture.formats`: round trips of every file kind, refusals, atomic and streaming writes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import atomic_path, read_yaml, write_yaml
from magsuture.formats.dataset import DatasetReader, DatasetWriter
from magsuture.formats.dish import read_dish, write_dish
from magsuture.formats.labels import ORIGIN, TissuePolygon, VideoLabels, read_labels, write_labels
from magsuture.formats.path import SuturePath, TissueBand, read_path, write_path
from magsuture.formats.poses import TRACK_STATUS, PosesWriter, read_poses
from magsuture.formats.servo_log import ServoLogWriter, read_servo_log
from magsuture.geometry import DishCalibration, heading_from_points_px


def refuses(exc_type, fn, *fragments):
    """Call ``fn``; it must raise ``exc_type`` whose message holds every fragment (the file, the key...)."""
    with pytest.raises(exc_type) as info:
        fn()
    msg = str(info.value)
    for frag in fragments:
        assert str(frag) in msg, f"{frag!r} not in message {msg!r}"
    return msg


def only_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# -- dish.yaml ----------------------------------------------------------------------

DISH = DishCalibration(center_px=(640.2345, 511.8), radius_px=498.7, image_size=(1280, 1024), quality=0.93, method="hough+edge-fit")


def test_dish_round_trip(tmp_path):
    p = write_dish(tmp_path / "dish.yaml", DISH, source="trial.mp4")
    got = read_dish(p)
    assert got.center_px == pytest.approx(DISH.center_px, abs=1e-3)
    assert got.radius_px == pytest.approx(DISH.radius_px, abs=1e-3)
    assert got.diameter_mm == DISH.diameter_mm
    assert got.image_size == (1280, 1024)
    assert got.quality == pytest.approx(0.93)
    assert got.method == "hough+edge-fit"
    raw = yaml.safe_load(p.read_text())
    assert raw["msx_format"] == "dish" and raw["msx_version"] == 1
    assert raw["source"] == "trial.mp4"
    assert {"msx_software_version", "msx_command"} <= set(raw)
    assert only_files(tmp_path) == ["dish.yaml"]


def test_dish_round_trip_manual(tmp_path):
    dish = DishCalibration(center_px=(100.0, 80.0), radius_px=60.0, diameter_mm=90.0)
    got = read_dish(write_dish(tmp_path / "d.yaml", dish))
    assert got == dish  # image_size None, quality None survive
    assert got.method == "manual"


def _dish_yaml(tmp_path, **changes) -> Path:
    p = write_dish(tmp_path / "dish.yaml", DISH)
    data = yaml.safe_load(p.read_text())
    for k, v in changes.items():
        if v is KeyError:
            del data[k]
        else:
            data[k] = v
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    "changes, fragments",
    [
        ({"raduis_px": 3.0}, ["unknown key(s) raduis_px", "allowed"]),
        ({"radius_px": KeyError}, ["missing key(s) radius_px"]),
        ({"center_px": [1.0, 2.0, 3.0]}, ["'center_px' has shape (3,)"]),
        ({"center_px": ["a", "b"]}, ["'center_px' is not numeric"]),
        ({"radius_px": float("nan")}, ["'radius_px' holds NaN"]),
        ({"radius_px": -4.0}, ["'radius_px' is -4.0", "positive"]),
        ({"diameter_mm": 0.0}, ["'diameter_mm' is 0.0"]),
        ({"image_size": [1280, -1]}, ["'image_size'"]),
        ({"msx_version": 7}, ["'dish' format version 7 is not supported", "reads versions 1"]),
        ({"msx_format": "path"}, ["holds a 'path' file; expected a 'dish' file"]),
        ({"msx_format": KeyError}, ["not an msx file", "'dish'"]),
        ({"msx_version": "one"}, ["without a valid 'msx_version'"]),
    ],
)
def test_dish_refusals(tmp_path, changes, fragments):
    p = _dish_yaml(tmp_path, **changes)
    refuses(FormatError, lambda: read_dish(p), p, *fragments)


def test_dish_refuses_non_numeric_quality(tmp_path):
    p = _dish_yaml(tmp_path, quality="high")
    refuses(FormatError, lambda: read_dish(p), p, "'quality'")


def test_yaml_refuses_not_yaml_and_non_mapping(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("center_px: [1, 2\nradius_px: }\n")
    refuses(FormatError, lambda: read_dish(bad), bad, "not valid YAML", "'dish'")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage\x00")
    refuses(FormatError, lambda: read_dish(binary), binary, "not valid YAML")
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    refuses(FormatError, lambda: read_dish(listing), listing, "holds a YAML list")


def test_yaml_missing_file(tmp_path):
    p = tmp_path / "nothere.yaml"
    msg = refuses(InputError, lambda: read_dish(p), p, "no such file", "'dish'")
    assert "\n" not in msg
    refuses(InputError, lambda: read_path(p), p, "no such file", "'path'")


def test_read_yaml_returns_body_without_stamp(tmp_path):
    p = write_yaml(tmp_path / "x.yaml", "thing", 3, {"a": np.float64(1.5), "b": np.arange(3), "c": {"d": np.int64(2)}})
    version, body = read_yaml(p, "thing", (2, 3))
    assert version == 3
    assert body == {"a": 1.5, "b": [0, 1, 2], "c": {"d": 2}}


# -- path.yaml ----------------------------------------------------------------------

def test_path_round_trip_and_times(tmp_path):
    sp = SuturePath(
        np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0], [-2.0, 10.0]]),
        2.0,
        kind="running",
        tissue=TissueBand((1.0, -2.0), 45.0, 4.0, 20.0),
        meta={"stitches": 3},
    )
    # t_0 = 0, t_i = t_{i-1} + |q_i - q_{i-1}| / v: segments 5, 6, 5 mm at 2 mm/s.
    np.testing.assert_allclose(sp.times_s, [0.0, 2.5, 5.5, 8.0])
    assert sp.duration_s == pytest.approx(8.0)
    assert sp.length_mm == pytest.approx(16.0)
    got = read_path(write_path(tmp_path / "path.yaml", sp))
    np.testing.assert_allclose(got.waypoints_mm, sp.waypoints_mm)
    assert got.speed_mm_s == 2.0 and got.kind == "running"
    assert got.tissue == sp.tissue
    assert got.meta == {"stitches": 3}
    np.testing.assert_allclose(got.times_s, sp.times_s)


def test_path_round_trip_without_tissue(tmp_path):
    sp = SuturePath(np.array([[-10.0, 0.0], [10.0, 0.0]]), 0.2)
    got = read_path(write_path(tmp_path / "p.yaml", sp))
    assert got.tissue is None and got.kind == "waypoints"
    np.testing.assert_allclose(got.times_s, [0.0, 100.0])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-40, 40), st.floats(-40, 40)), min_size=2, max_size=12),
    st.floats(0.05, 20.0),
)
def test_path_times_recurrence(waypoints, speed):
    q = np.asarray(waypoints)
    t = SuturePath(q, speed).times_s
    assert t[0] == 0.0 and t.shape == (len(q),)
    for i in range(1, len(q)):
        assert t[i] == pytest.approx(t[i - 1] + np.linalg.norm(q[i] - q[i - 1]) / speed, rel=1e-12, abs=1e-12)


def _path_yaml(tmp_path, **changes) -> Path:
    sp = SuturePath(np.array([[0.0, 0.0], [1.0, 1.0]]), 1.0, tissue=TissueBand())
    p = write_path(tmp_path / "path.yaml", sp)
    data = yaml.safe_load(p.read_text())
    data.update(changes)
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    "changes, fragments",
    [
        ({"speed": 1.0}, ["unknown key(s) speed"]),
        ({"tissue": {"width_mm": 3.0}}, ["unknown key(s) width_mm in 'tissue'"]),
        ({"tissue": [1, 2]}, ["'tissue' must be a mapping"]),
        ({"waypoints_mm": [[0.0, 0.0]]}, ["at least two"]),
        ({"waypoints_mm": [[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]]}, ["'waypoints_mm' has shape (2, 3)"]),
        ({"waypoints_mm": [[0.0, 0.0], [float("nan"), 1.0]]}, ["'waypoints_mm' holds NaN"]),
        ({"speed_mm_s": 0.0}, ["speed must be positive"]),
        ({"msx_format": "dish"}, ["holds a 'dish' file; expected a 'path' file"]),
        ({"msx_version": 2}, ["'path' format version 2 is not supported"]),
    ],
)
def test_path_refusals(tmp_path, changes, fragments):
    p = _path_yaml(tmp_path, **changes)
    refuses(FormatError, lambda: read_path(p), p, *fragments)


# -- labels.h5 ----------------------------------------------------------------------

ARRAY_ATTR_BUG = "bug: h5common.read_attrs compares an array attribute with 'none' (ValueError: truth value of an array)"


def make_labels(n: int = 12, *, with_dish: bool = False) -> VideoLabels:
    dish = DishCalibration(center_px=(320.5, 240.25), radius_px=200.0, image_size=(640, 480), quality=0.8) if with_dish else None
    lab = VideoLabels.empty("trial.mp4", n, 30.0, (640, 480), category="C", dish=dish, source="simulate")
    rng = np.random.default_rng(5)
    for i in range(n):
        if i % 4 == 3:
            lab.set_frame(i, tip_px=None, tail_px=None, origin="manual", keyframe=True)
        elif i % 4 != 2:  # frames 2, 6, 10 stay unlabelled
            tip = rng.uniform(100, 500, 2)
            tail = tip + rng.uniform(-80, 80, 2)
            lab.set_frame(i, tip_px=tip, tail_px=tail, tip_visible=bool(i % 2), tail_visible=True,
                          origin="simulated" if i % 3 else "interpolated", keyframe=i == 0)
    lab.tissue = [
        TissuePolygon(np.array([[10.0, 10.0], [60.0, 12.0], [40.0, 70.5]]), 0, 5),
        TissuePolygon(np.array([[100.0, 100.0], [150.0, 100.0], [150.0, 150.0], [100.0, 150.0]]), 3),
    ]
    return lab


LABEL_ARRAYS = ("present", "center_px", "theta", "tip_px", "tail_px", "tip_visible", "tail_visible", "keyframe", "origin")


@pytest.mark.parametrize(
    "with_dish", [False, True]
)
def test_labels_round_trip(tmp_path, with_dish):
    lab = make_labels(with_dish=with_dish)
    p = write_labels(tmp_path / "labels.h5", lab)
    assert only_files(tmp_path) == ["labels.h5"]
    got = read_labels(p)
    for name in LABEL_ARRAYS:
        np.testing.assert_array_equal(getattr(got, name), getattr(lab, name), err_msg=name)
        assert getattr(got, name).dtype.kind == getattr(lab, name).dtype.kind, name
    assert (got.video, got.n_frames, got.fps, got.frame_size) == ("trial.mp4", 12, 30.0, (640, 480))
    assert (got.category, got.source) == ("C", "simulate")
    assert got.dish == lab.dish
    assert got.needle_length_mm == lab.needle_length_mm and got.needle_diameter_mm == lab.needle_diameter_mm
    assert len(got.tissue) == 2
    for a, b in zip(got.tissue, lab.tissue):
        np.testing.assert_array_equal(a.vertices_px, b.vertices_px)
        assert (a.first_frame, a.last_frame) == (b.first_frame, min(b.last_frame, 2**62))
    assert [len(v) for v in got.tissue_at(4)] == [3, 4]
    assert [len(v) for v in got.tissue_at(8)] == [4]
    np.testing.assert_array_equal(got.labelled, lab.origin != ORIGIN["unlabelled"])


def test_labels_rows_are_self_consistent():
    lab = make_labels()
    i = 0
    assert lab.present[i]
    np.testing.assert_allclose(lab.center_px[i], (lab.tip_px[i] + lab.tail_px[i]) / 2)
    assert lab.theta[i] == pytest.approx(heading_from_points_px(lab.tail_px[i], lab.tip_px[i]))
    assert not lab.present[3] and np.isnan(lab.center_px[3]).all() and np.isnan(lab.theta[3])


def test_labels_round_trip_empty_and_no_dish(tmp_path):
    lab = VideoLabels.empty("v.mp4", 0, 25.0, (64, 48))
    got = read_labels(write_labels(tmp_path / "l.h5", lab))
    assert got.n_frames == 0 and got.dish is None and got.tissue == [] and got.category == ""
    lab = VideoLabels.empty("v.mp4", 3, 25.0, (64, 48))
    got = read_labels(write_labels(tmp_path / "l.h5", lab))
    assert got.dish is None and not got.present.any() and not got.labelled.any()


def _edit_h5(path: Path, edit) -> Path:
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _replace(name, data):
    def edit(f):
        del f[name]
        f.create_dataset(name, data=data)
    return edit


def _set_attr(key, value):
    def edit(f):
        f.attrs[key] = value
    return edit


def _delete(name):
    def edit(f):
        del f[name]
    return edit


def _labels_nan(f):
    c = f["frames/center_px"][()]
    assert f["frames/present"][4]
    c[4] = np.nan
    f["frames/center_px"][...] = c


def _del_attr(key):
    def edit(f):
        del f.attrs[key]
    return edit


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (_set_attr("msx_version", 99), ["'labels' format version 99 is not supported", "reads versions 1"]),
        (_set_attr("msx_format", "poses"), ["holds a 'poses' file; expected a 'labels' file"]),
        (_del_attr("msx_format"), ["not an msx file"]),
        (_delete("frames/theta"), ["missing dataset '/frames/theta'"]),
        (_replace("frames/center_px", np.zeros((12, 3))), ["'/frames/center_px' has shape (12, 3)", "expected (12, 2)"]),
        (_replace("frames/tip_px", np.zeros((11, 2))), ["'/frames/tip_px' has shape (11, 2)"]),
        (_replace("frames/present", np.ones(12, float)), ["'/frames/present' has dtype float64"]),
        (_replace("frames/origin", np.ones(12, float)), ["'/frames/origin' has dtype float64"]),
        (_labels_nan, ["frame 4 is marked present but has NaN coordinates"]),
        (_set_attr("category", "E"), ["category is 'E'"]),
        (_del_attr("n_frames"), ["'n_frames' is missing"]),
        (_replace("tissue/offsets", np.array([0, 2, 7])), ["'/tissue/offsets'"]),
    ],
)
def test_labels_refusals(tmp_path, edit, fragments):
    p = _edit_h5(write_labels(tmp_path / "labels.h5", make_labels()), edit)
    refuses(FormatError, lambda: read_labels(p), p, *fragments)


def test_labels_reader_refuses_a_poses_file(tmp_path):
    p = tmp_path / "run.poses.h5"
    with PosesWriter(p, status_names={0: "ok"}, stage_names=STAGES) as w:
        w.write(**_pose_row(0))
    refuses(FormatError, lambda: read_labels(p), p, "holds a 'poses' file; expected a 'labels' file")
    lp = write_labels(tmp_path / "l.h5", make_labels())
    refuses(FormatError, lambda: read_poses(lp), lp, "holds a 'labels' file; expected a 'poses' file")


@pytest.mark.parametrize("reader", [read_labels, read_poses, read_servo_log, DatasetReader])
def test_h5_readers_refuse_missing_and_non_hdf5(tmp_path, reader):
    missing = tmp_path / "missing.h5"
    refuses(InputError, lambda: reader(missing), missing, "no such file")
    text = tmp_path / "notes.h5"
    text.write_text("this is not HDF5\n")
    msg = refuses(InputError, lambda: reader(text), text, "not a readable HDF5 file")
    assert "\n" not in msg
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    refuses(FormatError, lambda: reader(plain), plain, "not an msx file")


# -- poses.h5 -----------------------------------------------------------------------

STAGES = ["decode", "network", "post"]


def _pose_row(i: int) -> dict:
    detected = i % 5 != 4
    nan2 = [np.nan, np.nan]
    return {
        "frame": i,
        "time_s": i / 60.0,
        "detected": detected,
        "status": 0 if detected else 2,
        "center_px": [100.0 + i, 50.0 + 0.5 * i] if detected else nan2,
        "tip_px": [110.0 + i, 50.0] if detected else nan2,
        "tail_px": [90.0 + i, 50.0] if detected else nan2,
        "center_mm": [0.1 * i, -0.2 * i] if detected else nan2,
        "theta": 0.01 * i if detected else np.nan,
        "bits": [0.9, 0.1, 1.0, 0.0],
        "n_points": 100 + i,
        "center_mm_filtered": [0.1 * i, -0.2 * i],
        "theta_filtered": 0.01 * i,
        "track_status": TRACK_STATUS["measured"] if detected else TRACK_STATUS["coasted"],
        "stage_ms": [1.5, 30.0 + i, 0.5],
    }


def test_poses_round_trip(tmp_path):
    p = tmp_path / "run.poses.h5"
    rows = [_pose_row(i) for i in range(25)]
    with PosesWriter(p, status_names={0: "ok", 2: "no needle"}, stage_names=STAGES,
                     attrs={"video": "trial.mp4", "fps": 60.0, "dish_radius_px": 200.0}) as w:
        for r in rows:
            w.write(**r)
        assert w.rows("poses") == 25
    poses = read_poses(p)
    assert len(poses) == 25
    for name in rows[0]:
        want = np.asarray([r[name] for r in rows], dtype=poses[name].dtype)
        np.testing.assert_array_equal(poses[name], want, err_msg=name)
    assert poses["stage_ms"].shape == (25, 3)
    assert poses["bits"].dtype == np.float32
    assert poses.status_names == {0: "ok", 2: "no needle"}
    assert poses.attrs["stage_names"] == STAGES
    assert poses.attrs["video"] == "trial.mp4" and poses.attrs["fps"] == 60.0
    assert poses.attrs["dish_radius_px"] == 200.0
    assert poses.attrs["msx_format"] == "poses" and poses.attrs["msx_version"] == 1
    assert poses.has_filtered
    # Undetected frames have NaN coordinates.
    und = ~poses["detected"]
    assert und.sum() == 5 and np.isnan(poses["center_px"][und]).all() and np.isnan(poses["theta"][und]).all()
    # Units and docs are stored on each dataset.
    with h5py.File(p, "r") as f:
        assert f["poses/center_mm"].attrs["unit"] == "mm"
        assert f["poses/center_px"].compression == "gzip"


def test_poses_array_attribute_round_trip(tmp_path):
    """poses.h5 documents the root attribute dish_center_px (2,): it must read back."""
    p = tmp_path / "p.h5"
    with PosesWriter(p, status_names={0: "ok"}, stage_names=STAGES, attrs={"dish_center_px": [320.0, 240.0]}) as w:
        w.write(**_pose_row(0))
    np.testing.assert_array_equal(read_poses(p).attrs["dish_center_px"], [320.0, 240.0])


def test_poses_none_means_absent(tmp_path):
    p = tmp_path / "p.h5"
    with PosesWriter(p, status_names={0: "ok"}, stage_names=["total"]) as w:
        row = _pose_row(0)
        row.update(center_px=None, tip_px=None, theta=None, stage_ms=None)
        w.write(**row)
    poses = read_poses(p)
    assert np.isnan(poses["center_px"]).all() and np.isnan(poses["tip_px"]).all() and np.isnan(poses["theta"]).all()
    assert poses["stage_ms"].shape == (1, 1)


def test_poses_missing_fields_get_fill_values(tmp_path):
    p = tmp_path / "p.h5"
    with PosesWriter(p, status_names={1: "no needle"}, stage_names=["total"]) as w:
        w.write(frame=0, time_s=0.0, detected=False, status=1)
    poses = read_poses(p)
    assert np.isnan(poses["center_px"]).all() and poses["center_px"].shape == (1, 2)
    assert poses["n_points"][0] == -1


def test_poses_writer_refuses_unknown_field(tmp_path):
    with PosesWriter(tmp_path / "p.h5", status_names={}, stage_names=["total"]) as w:
        with pytest.raises(KeyError, match="centre_px"):
            w.write(frame=0, centre_px=[1.0, 2.0])


def test_poses_resume_carries_rows(tmp_path):
    first = tmp_path / "first.h5"
    with PosesWriter(first, status_names={0: "ok"}, stage_names=STAGES) as w:
        for i in range(4):
            w.write(**_pose_row(i))
    old = read_poses(first)
    second = tmp_path / "second.h5"
    with PosesWriter(second, status_names={0: "ok"}, stage_names=STAGES, resume=old) as w:
        assert w.rows("poses") == 4
        for i in range(4, 7):
            w.write(**_pose_row(i))
    got = read_poses(second)
    np.testing.assert_array_equal(got["frame"], np.arange(7))
    np.testing.assert_array_equal(got["stage_ms"][:4], old["stage_ms"])


def _poses_file(tmp_path) -> Path:
    p = tmp_path / "run.poses.h5"
    with PosesWriter(p, status_names={0: "ok"}, stage_names=STAGES) as w:
        for i in range(6):
            w.write(**_pose_row(i))
    return p


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (_set_attr("msx_version", 5), ["'poses' format version 5 is not supported"]),
        (_delete("poses/theta"), ["missing dataset '/poses/theta'"]),
        (_delete("poses"), ["missing group '/poses'"]),
        (_replace("poses/center_px", np.zeros((6, 3))), ["'/poses/center_px' has rows of shape (3,); expected (2,)"]),
        (_replace("poses/frame", np.arange(6, dtype=float)), ["'/poses/frame' has dtype float64; expected int64"]),
        (_replace("poses/detected", np.zeros(6, np.int8)), ["'/poses/detected' has dtype int8; expected bool"]),
        (_replace("poses/frame", np.array([0, 1, 2, 2, 3, 4])), ["'/poses/frame' is not strictly increasing"]),
    ],
)
def test_poses_refusals(tmp_path, edit, fragments):
    p = _edit_h5(_poses_file(tmp_path), edit)
    refuses(FormatError, lambda: read_poses(p), p, *fragments)


def test_closed_stream_is_a_plain_hdf5_file(tmp_path):
    p = _poses_file(tmp_path)
    with h5py.File(p, "r") as f:  # no swmr=True needed once closed
        assert f.attrs["msx_format"] == "poses"
        assert f["poses/frame"].shape == (6,)
        np.testing.assert_array_equal(f["poses/frame"][()], np.arange(6))


# A writer that streams rows as fast as it can, flushing every few ms, and says when
# the first 200 rows are surely on disk; the parent kills it mid-stream.
_KILLED_WRITER = textwrap.dedent(
    """
    import sys
    from magsuture.formats.poses import PosesWriter

    w = PosesWriter(sys.argv[1], status_names={0: "ok"}, stage_names=["decode", "network"])
    w.flush_interval_s = 0.005
    i = 0
    while True:
        w.write(frame=i, time_s=i / 60.0, detected=True, status=0, center_px=[i, 2.0 * i], tip_px=[i + 1.0, 0.0],
                tail_px=[i - 1.0, 0.0], center_mm=[0.5 * i, 0.0], theta=0.001 * i, bits=[1, 0, 1, 1], n_points=i,
                center_mm_filtered=[0.5 * i, 0.0], theta_filtered=0.001 * i, track_status=1, stage_ms=[1.0, 2.0])
        i += 1
        if i == 200:
            w.flush()
            print("flushed", i, flush=True)
    """
)


def _kill_writer_after_a_flush(p, delay_s: float = 0.0) -> int:
    """Run the stream writer of ``_KILLED_WRITER`` on ``p`` and SIGKILL it after its first flush; the rows it knew flushed."""
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(p)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("flushed"), f"writer failed: {proc.stderr.read() if proc.poll() is not None else line}"
        known = int(line.split()[1])
        time.sleep(delay_s)
        assert proc.poll() is None, "the writer stopped by itself"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return known


@pytest.mark.parametrize("delay_s", [0.0, 0.25])
def test_killed_stream_writer_leaves_readable_file(tmp_path, delay_s):
    p = tmp_path / "killed.poses.h5"
    known = _kill_writer_after_a_flush(p, delay_s)
    poses = read_poses(p)
    n = len(poses)
    print(f"killed writer: {known} rows known flushed, {n} read back")
    assert n >= known
    lengths = {k: len(v) for k, v in poses.columns.items()}
    assert set(lengths.values()) == {n}, lengths
    frames = poses["frame"]
    assert np.all(np.diff(frames) > 0)
    # Every row read back is a real row, not fill or garbage.
    np.testing.assert_array_equal(frames, np.arange(n))
    np.testing.assert_allclose(poses["center_px"], np.column_stack([frames, 2.0 * frames]))
    np.testing.assert_allclose(poses["time_s"], frames / 60.0)
    assert poses["detected"].all()
    assert poses["stage_ms"].shape == (n, 2)


# -- servo.h5 -----------------------------------------------------------------------

def test_servo_log_round_trip(tmp_path):
    p = tmp_path / "servo.h5"
    stages = ["grab", "localize", "control"]
    rows = []
    for k in range(10):
        rows.append({
            "tick": k, "t_s": 0.05 * k, "tip_ref_mm": [0.2 * k, 0.0],
            "tip_measured_mm": [np.nan, np.nan] if k == 3 else [0.2 * k + 0.01, 0.02],
            "tip_true_mm": [0.2 * k, 0.01], "center_measured_mm": [0.2 * k - 11.75, 0.0],
            "theta_measured": 0.0, "theta_true": 0.001, "currents_cmd_A": [1.0, -2.0, 0.5 * k, 0.0],
            "currents_read_A": [np.nan] * 4, "status": 1 if k == 3 else 0, "deadline_missed": k == 7,
            "stage_ms": [1.0, 20.0, 0.1],
        })
    with ServoLogWriter(p, stage_names=stages, status_names={0: "ok", 1: "stale", 9: "stop"},
                        attrs={"rig": "default", "path_yaml": "kind: running\n", "rate_hz": 20.0}) as w:
        for r in rows:
            w.tick(**r)
        w.event(t_s=0.5, tick=9, code=9, reason="needle left the workspace")
    log = read_servo_log(p)
    assert len(log) == 10
    for name in rows[0]:
        want = np.asarray([r[name] for r in rows], dtype=log.log[name].dtype)
        np.testing.assert_array_equal(log.log[name], want, err_msg=name)
    assert log.event_reasons == ["needle left the workspace"]
    assert log.events["tick"].tolist() == [9] and log.events["code"].tolist() == [9]
    assert log.attrs["rig"] == "default" and log.attrs["rate_hz"] == 20.0
    assert log.attrs["stage_names"] == stages
    assert json.loads(log.attrs["status_names"]) == {"0": "ok", "1": "stale", "9": "stop"}


def test_servo_log_without_stage_names(tmp_path):
    p = tmp_path / "servo.h5"
    with ServoLogWriter(p, stage_names=[], status_names={0: "ok"}) as w:
        w.tick(tick=0, t_s=0.0)
    assert len(read_servo_log(p)) == 1


def test_servo_log_refusals(tmp_path):
    p = tmp_path / "servo.h5"
    with ServoLogWriter(p, stage_names=["total"], status_names={0: "ok"}) as w:
        w.tick(tick=0, t_s=0.0, tip_ref_mm=[0, 0], tip_measured_mm=[0, 0], tip_true_mm=[0, 0], center_measured_mm=[0, 0],
               theta_measured=0.0, theta_true=0.0, currents_cmd_A=[0] * 4, currents_read_A=[0] * 4, status=0,
               deadline_missed=False, stage_ms=[1.0])
    _edit_h5(p, _delete("log/currents_cmd_A"))
    refuses(FormatError, lambda: read_servo_log(p), p, "missing dataset '/log/currents_cmd_A'")
    _edit_h5(p, _set_attr("msx_format", "poses"))
    refuses(FormatError, lambda: read_servo_log(p), p, "holds a 'poses' file; expected a 'servo_log' file")


# -- dataset.h5 ---------------------------------------------------------------------

def _dataset_file(tmp_path, n: int = 40, size: int = 16) -> tuple[Path, list[dict]]:
    p = tmp_path / "dataset.h5"
    rng = np.random.default_rng(3)
    samples = []
    with DatasetWriter(p, size=size, attrs={"label_files": ["a.labels.h5", "b.labels.h5"], "fps": 5.0}) as w:
        va = w.add_video("a.mp4", "a.labels.h5", "A")
        vb = w.add_video("b.mp4", "b.labels.h5", "D")
        assert (va, vb) == (0, 1)
        for i in range(n):
            s = {
                "image": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
                "mask": (rng.random((size, size)) < 0.1).astype(np.uint8),
                "bits": rng.integers(0, 2, 4).astype(np.uint8),
                "theta": float(rng.uniform(-np.pi, np.pi)) if i % 7 else float("nan"),
                "present": bool(i % 7),
                "video_index": i % 2,
                "frame": 3 * i,
                "category": "AD"[i % 2],
            }
            w.add_sample(**s)
            samples.append(s)
    return p, samples


def test_dataset_round_trip(tmp_path):
    p, samples = _dataset_file(tmp_path)
    with DatasetReader(p) as ds:
        assert len(ds) == 40 and ds.size == 16
        assert ds.videos == ["a.mp4", "b.mp4"]
        assert ds.label_files == ["a.labels.h5", "b.labels.h5"]
        assert ds.video_categories == ["A", "D"]
        assert ds.attrs["label_files"] == ["a.labels.h5", "b.labels.h5"] and ds.attrs["fps"] == 5.0
        np.testing.assert_array_equal(ds.categories, [s["category"] for s in samples])
        np.testing.assert_array_equal(ds.video_index, [s["video_index"] for s in samples])
        for i in (0, 7, 31, 32, 39):  # on both sides of the 32-sample flush
            got = ds.sample(i)
            want = samples[i]
            np.testing.assert_array_equal(got["image"], want["image"])
            np.testing.assert_array_equal(got["mask"], want["mask"])
            np.testing.assert_array_equal(got["bits"], want["bits"])
            np.testing.assert_array_equal(got["theta"], want["theta"])  # NaN == NaN here
            assert got["present"] == want["present"] and got["frame"] == want["frame"]
            assert got["video_index"] == want["video_index"] and got["category"] == want["category"].encode()
    with h5py.File(p, "r") as f:
        assert f["samples/image"].chunks == (1, 16, 16, 3)  # one image per chunk, for random access


def test_dataset_refuses_missing_mask(tmp_path):
    p, _ = _dataset_file(tmp_path, n=2)
    _edit_h5(p, _delete("samples/mask"))
    refuses(FormatError, lambda: DatasetReader(p), p, "'/samples/mask'")


def test_dataset_writer_refuses_wrong_sample_shape(tmp_path):
    with DatasetWriter(tmp_path / "d.h5", size=8) as w:
        with pytest.raises(ValueError, match="expected"):
            w.add_sample(image=np.zeros((8, 8), np.uint8), mask=np.zeros((8, 8), np.uint8), bits=np.zeros(4),
                         theta=0.0, present=True, video_index=0, frame=0, category="A")


def _shrink_videos(f):
    for name in ("name", "label_file", "category"):
        ds = f["videos/" + name]
        ds.resize((1,))


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (_set_attr("size", 8), ["'/samples/image' has shape (40, 16, 16, 3)", "expected (N, 8, 8, 3)", "msx build-masks"]),
        (_delete("samples/image"), ["missing '/samples/image'"]),
        (_delete("samples/bits"), ["missing dataset '/samples/bits'"]),
        (_replace("samples/mask", np.zeros((40, 16, 8), np.uint8)), ["'/samples/mask' has shape (40, 16, 8)"]),
        (_replace("samples/theta", np.zeros(40, np.int32)), ["'/samples/theta' has dtype int32"]),
        (_shrink_videos, ["'/samples/video_index' refers to videos outside '/videos' (1 rows)"]),
        (_set_attr("msx_format", "labels"), ["holds a 'labels' file; expected a 'dataset' file"]),
        (_set_attr("msx_version", 3), ["'dataset' format version 3 is not supported"]),
    ],
)
def test_dataset_refusals(tmp_path, edit, fragments):
    p, _ = _dataset_file(tmp_path)
    _edit_h5(p, edit)
    refuses(FormatError, lambda: DatasetReader(p), p, *fragments)
    # The refused file was closed: it can be opened for writing again in this process.
    with h5py.File(p, "r+"):
        pass


# -- atomic writes ------------------------------------------------------------------

def test_atomic_path_keeps_old_file_on_error(tmp_path):
    target = tmp_path / "out.yaml"
    target.write_text("old content\n")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp != target
            tmp.write_text("half-written new content")
            raise RuntimeError("boom")
    assert target.read_text() == "old content\n"
    assert only_files(tmp_path) == ["out.yaml"]


def test_atomic_path_replaces_on_success(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("new")
        assert not target.exists()  # nothing visible until the rename
    assert target.read_text() == "new"
    assert only_files(target.parent) == ["out.txt"]


def test_atomic_path_output_gets_default_permissions(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    with atomic_path(tmp_path / "out.yaml") as tmp:
        tmp.write_text("x")
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert (tmp_path / "out.yaml").stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == 0o666 & ~umask


def test_write_yaml_failure_leaves_old_file(tmp_path):
    p = write_dish(tmp_path / "dish.yaml", DISH)
    before = p.read_bytes()
    with pytest.raises(yaml.YAMLError):
        write_yaml(p, "dish", 1, {"center_px": object()})  # not representable: fails mid-dump
    assert p.read_bytes() == before
    assert only_files(tmp_path) == ["dish.yaml"]
    assert read_dish(p) == read_dish(p)


def test_write_labels_failure_leaves_old_file(tmp_path):
    p = write_labels(tmp_path / "labels.h5", make_labels())
    before = p.read_bytes()
    bad = make_labels()
    bad.tissue = [TissuePolygon(np.array([1.0, 2.0, 3.0]))]  # 3 numbers are no (K, 2) polygon
    with pytest.raises(ValueError):
        write_labels(p, bad)
    assert p.read_bytes() == before
    assert only_files(tmp_path) == ["labels.h5"]
    assert read_labels(p).n_frames == 12


def test_write_labels_to_new_path_failure_leaves_nothing(tmp_path):
    bad = make_labels()
    bad.tissue = [TissuePolygon(np.array([1.0, 2.0, 3.0]))]
    with pytest.raises(ValueError):
        write_labels(tmp_path / "new.labels.h5", bad)
    assert only_files(tmp_path) == []


def test_stream_rows_are_copied_when_queued(tmp_path):
    """A caller that reuses one buffer for every row (as the Preprocessor does) must not change queued rows."""
    from magsuture.formats.dataset import DatasetReader, DatasetWriter

    buf = np.zeros((8, 8, 3), np.uint8)
    mask = np.zeros((8, 8), np.uint8)
    with DatasetWriter(tmp_path / "d.h5", size=8) as w:
        vi = w.add_video("v.mp4", "v.labels.h5", "A")
        for k in range(5):
            buf[...] = k
            mask[...] = k % 2
            w.add_sample(image=buf, mask=mask, bits=np.zeros(4), theta=0.0, present=True, video_index=vi, frame=k, category="A")
    with DatasetReader(tmp_path / "d.h5") as r:
        assert [int(r.sample(k)["image"][0, 0, 0]) for k in range(5)] == [0, 1, 2, 3, 4]
        assert [int(r.sample(k)["mask"][0, 0]) for k in range(5)] == [0, 1, 0, 1, 0]


# -- truncated and corrupt HDF5 files (issue #29 items 5 and 11) ---------------------

def _stream_files(tmp_path: Path) -> dict[str, Path]:
    """A closed dataset.h5, poses.h5 and servo.h5, as their writers leave them."""
    ds = tmp_path / "d.dataset.h5"
    with DatasetWriter(ds, size=32) as w:
        vi = w.add_video("v.mp4", "v.labels.h5", "A")
        for k in range(6):
            w.add_sample(image=np.full((32, 32, 3), k, np.uint8), mask=np.zeros((32, 32), np.uint8), bits=np.zeros(4),
                         theta=0.0, present=True, video_index=vi, frame=k, category="A")
    poses = tmp_path / "run.poses.h5"
    with PosesWriter(poses, status_names={0: "ok"}, stage_names=STAGES) as w:
        for i in range(40):
            w.write(**_pose_row(i))
    servo = tmp_path / "run.servo.h5"
    with ServoLogWriter(servo, stage_names=["total"], status_names={0: "ok"}) as w:
        for k in range(40):
            w.tick(tick=k, t_s=0.05 * k, tip_ref_mm=[0.1 * k, 0.0], status=0, stage_ms=[1.0])
    return {"dataset": ds, "poses": poses, "servo": servo}


def _cut(path: Path, n_bytes: int, name: str) -> Path:
    out = path.with_name(name)
    out.write_bytes(path.read_bytes()[:n_bytes])
    return out


# Each reader runs in a child process with a timeout: before the fix, reading a cut file spun
# inside HDF5's SWMR retries for hours, deaf to Ctrl-C, which would hang the test run itself.
_READ_EACH = textwrap.dedent(
    """
    import sys
    from magsuture.errors import MsxError
    from magsuture.formats.dataset import DatasetReader
    from magsuture.formats.poses import read_poses
    from magsuture.formats.servo_log import read_servo_log

    readers = {"dataset": lambda p: DatasetReader(p).close(), "poses": read_poses, "servo": read_servo_log}
    for arg in sys.argv[1:]:
        kind, path = arg.split("=", 1)
        try:
            readers[kind](path)
            print("READ", path)
        except MsxError as exc:
            print("REFUSED", exc)
    """
)


def _read_in_child(items: list[tuple[str, Path]], timeout: float = 60) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _READ_EACH, *(f"{k}={p}" for k, p in items)],
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.splitlines()


def test_superblock_end_of_file_is_the_size_of_a_closed_file(tmp_path):
    from magsuture.formats.h5common import h5_truncation, superblock_eof

    for path in _stream_files(tmp_path).values():
        assert superblock_eof(path) == path.stat().st_size
        assert h5_truncation(path) is None
    text = tmp_path / "notes.h5"
    text.write_text("not HDF5\n")
    assert superblock_eof(text) is None and h5_truncation(text) is None


def test_truncated_h5_files_are_refused_at_once_naming_the_file(tmp_path):
    items = []
    for kind, path in _stream_files(tmp_path).items():
        size = path.stat().st_size
        for frac in (0.3, 0.6, 0.9):
            items.append((kind, _cut(path, int(size * frac), f"{kind}_{frac}.h5")))
    lines = _read_in_child(items)
    assert len(lines) == len(items)
    for (kind, path), line in zip(items, lines):
        expected = f"{path}: truncated or corrupt HDF5 file ({path.stat().st_size} bytes, expected "
        assert line.startswith("REFUSED ") and expected in line, (kind, line)


def test_killed_writer_file_cut_or_damaged_is_refused_at_once(tmp_path):
    """A killed stream writer's file (open-for-write flag set) stays readable; cut or damaged, it is refused quickly."""
    p = tmp_path / "killed.poses.h5"
    _kill_writer_after_a_flush(p)
    with pytest.raises(OSError, match="open for write"):
        h5py.File(p, "r")  # the flag this test is about
    data = p.read_bytes()
    cut = tmp_path / "cut.poses.h5"
    cut.write_bytes(data[: len(data) // 2])
    # Damage the checksummed index blocks of the tables' chunks (extensible array index blocks,
    # signature "EAIB"): SWMR reads retry a bad checksum, with doubling sleeps, 100 times by default.
    damaged = tmp_path / "damaged.poses.h5"
    spoilt = bytearray(data)
    starts = [m.start() for m in re.finditer(rb"EAIB", data)]
    assert starts
    for at in starts:
        spoilt[at + 6:at + 14] = b"\xff" * 8
    damaged.write_bytes(bytes(spoilt))
    lines = _read_in_child([("poses", p), ("poses", cut), ("poses", damaged)])
    assert lines[0] == f"READ {p}"
    assert lines[1].startswith(f"REFUSED {cut}: truncated or corrupt HDF5 file ({len(data) // 2} bytes, expected {len(data)})")
    assert lines[2].startswith(f"REFUSED {damaged}: ") and "corrupt" in lines[2]


def test_cli_names_a_truncated_file_in_one_line(tmp_path):
    """msx eval (poses.h5, servo.h5, --dataset) and msx train on cut files: one line naming the file, exit 1."""
    files = _stream_files(tmp_path)
    cut = {k: _cut(p, p.stat().st_size // 2, f"cut_{p.name}") for k, p in files.items()}
    model = Path(__file__).resolve().parents[1] / "models" / "msx-fast-sim"
    runs = [
        (["eval", str(cut["poses"]), "--out", str(tmp_path / "r1")], cut["poses"]),
        (["eval", str(cut["servo"]), "--out", str(tmp_path / "r2")], cut["servo"]),
        (["eval", "--model", str(model), "--dataset", str(cut["dataset"]), "--out", str(tmp_path / "r3")], cut["dataset"]),
        (["train", str(cut["dataset"]), "--out", str(tmp_path / "run"), "--preset", "tiny", "--max-steps", "1"], cut["dataset"]),
    ]
    for args, path in runs:
        out = subprocess.run([sys.executable, "-m", "magsuture_cli.main", *args], capture_output=True, text=True, timeout=120,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
        errors = [line for line in out.stderr.splitlines() if line.startswith("msx: ")]
        assert out.returncode == 1, (args, out.stderr[-1500:])
        assert errors == [f"msx: error: {path}: truncated or corrupt HDF5 file ({path.stat().st_size} bytes, "
                          f"expected {files[next(k for k, v in cut.items() if v == path)].stat().st_size})"], out.stderr
    assert not (tmp_path / "run").exists()
