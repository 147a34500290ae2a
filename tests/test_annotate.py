"""msx annotate: interpolation, snapping, session saves, resume, locks, import/export, refine, frame cache, API, CLI."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.annotate import (
    ConflictError,
    FrameCache,
    LabelsLock,
    LockHeldError,
    apply_keypoints,
    import_labels,
    interpolate_keyframes,
    lock_path_for,
    open_session,
    prefill_from_poses,
    read_keypoints_csv,
    read_keypoints_json,
    review_order,
    sidecar_path_for,
    snap_to_length,
    start_annotator,
    unsure_scores,
    write_keypoints_csv,
    write_keypoints_json,
)
from magsuture.errors import FormatError, InputError
from magsuture.formats.labels import ORIGIN, VideoLabels, read_labels, write_labels
from magsuture.formats.poses import Poses, PosesWriter, read_poses
from magsuture.geometry import DishCalibration, angle_difference, heading_from_points_px
from magsuture.video import VideoWriter

W, H = 320, 256
N_FRAMES = 12


def planted(t: float, length: float = 110.0) -> tuple[np.ndarray, np.ndarray]:
    """Tail and tip (px) of a needle whose centre and heading move linearly with frame t."""
    c = np.array([120.0 + 6.0 * t, 140.0 - 3.0 * t])
    theta = 0.3 + 0.05 * t  # dish frame, counter-clockwise; the image angle is -theta
    d = np.array([math.cos(-theta), math.sin(-theta)]) * length / 2
    return c - d, c + d


def make_video(path: Path, n: int = N_FRAMES) -> Path:
    with VideoWriter(path, 10.0, (W, H)) as vw:
        for t in range(n):
            img = np.full((H, W, 3), 225, np.uint8)
            tail, tip = planted(t)
            cv2.line(img, tuple(int(round(x)) for x in tail), tuple(int(round(x)) for x in tip), (40, 40, 40), 3)
            cv2.putText(img, str(t), (5, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 200), 2)
            vw.write(img)
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return make_video(tmp_path_factory.mktemp("vid") / "clip.mp4")


def empty_labels(n: int = N_FRAMES, **kw) -> VideoLabels:
    return VideoLabels.empty("clip.mp4", n, 10.0, (W, H), **kw)


def session(tmp_path: Path, name: str = "clip.labels.h5", **kw):
    return open_session(tmp_path / name, video="clip.mp4", n_frames=N_FRAMES, fps=10.0, frame_size=(W, H), **kw)


# ---------------------------------------------------------------- snapping


@settings(max_examples=60, deadline=None)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(-500, 500), st.floats(-500, 500), st.floats(1, 400))
def test_snap_keeps_direction_and_sets_length(au, av, cu, cv, length):
    anchor, click = np.array([au, av]), np.array([cu, cv])
    if np.hypot(cu - au, cv - av) < 1e-3:
        return
    out = snap_to_length(anchor, click, length)
    assert np.hypot(*(out - anchor)) == pytest.approx(length, rel=1e-9)
    d0, d1 = click - anchor, out - anchor
    assert d0[0] * d1[1] - d0[1] * d1[0] == pytest.approx(0.0, abs=1e-6 * length * np.hypot(*d0))
    assert d0 @ d1 > 0


def test_snap_without_length_returns_the_click():
    assert snap_to_length([0, 0], [3, 4], None).tolist() == [3.0, 4.0]
    assert snap_to_length([1, 1], [1, 1], 50.0).tolist() == [1.0, 1.0]


# ---------------------------------------------------------------- interpolation


def test_interpolation_recovers_linear_motion_of_centre_and_heading():
    L = empty_labels()
    for k in (0, 10):
        tail, tip = planted(k)
        L.set_frame(k, tip_px=tip, tail_px=tail, origin="manual", keyframe=True)
    interpolate_keyframes(L)
    for t in range(1, 10):
        tail, tip = planted(t)
        assert L.origin[t] == ORIGIN["interpolated"] and not L.keyframe[t]
        np.testing.assert_allclose(L.tail_px[t], tail, atol=1e-9)
        np.testing.assert_allclose(L.tip_px[t], tip, atol=1e-9)
        assert L.theta[t] == pytest.approx(0.3 + 0.05 * t)
    assert L.origin[11] == ORIGIN["unlabelled"] and not L.present[11]  # after the last keyframe: nothing to go on


point = st.tuples(st.floats(0, 320), st.floats(0, 256))


@settings(max_examples=50, deadline=None)
@given(point, point, point, point, st.integers(2, 9), st.one_of(st.none(), st.floats(5, 300)))
def test_interpolated_rows_are_self_consistent(tail_a, tip_a, tail_b, tip_b, gap, length):
    if np.hypot(*np.subtract(tip_a, tail_a)) < 1 or np.hypot(*np.subtract(tip_b, tail_b)) < 1:
        return
    L = empty_labels()
    L.set_frame(0, tail_px=tail_a, tip_px=tip_a, keyframe=True)
    L.set_frame(gap, tail_px=tail_b, tip_px=tip_b, keyframe=True)
    interpolate_keyframes(L, length_px=length)
    rows = np.arange(1, gap)
    assert (L.origin[rows] == ORIGIN["interpolated"]).all()
    np.testing.assert_allclose(L.center_px[rows], (L.tip_px[rows] + L.tail_px[rows]) / 2, atol=1e-9)
    np.testing.assert_allclose(np.cos(heading_from_points_px(L.tail_px[rows], L.tip_px[rows]) - L.theta[rows]), 1.0, atol=1e-9)
    if length is not None:
        np.testing.assert_allclose(np.hypot(*(L.tip_px[rows] - L.tail_px[rows]).T), length, rtol=1e-9)
    # the heading turns monotonically along the shorter arc, never by more than half a turn overall
    turn = np.asarray(angle_difference(L.theta[rows], L.theta[0]))
    total = angle_difference(L.theta[gap], L.theta[0])
    np.testing.assert_allclose(turn, total * rows / gap, atol=1e-9)


def test_interpolation_wraps_the_heading_the_short_way():
    L = empty_labels()
    for k, deg in ((0, 170.0), (4, -170.0)):
        th = math.radians(deg)
        c = np.array([160.0, 128.0])
        d = np.array([math.cos(-th), math.sin(-th)]) * 50
        L.set_frame(k, tail_px=c - d, tip_px=c + d, keyframe=True)
    interpolate_keyframes(L)
    assert abs(angle_difference(L.theta[2], math.pi)) < 1e-9  # through 180 degrees, not through 0
    assert abs(angle_difference(L.theta[1], math.radians(175))) < 1e-9


def test_interpolation_uses_the_dish_length_when_given_else_the_keyframes():
    L = empty_labels()
    L.set_frame(0, tail_px=[100, 100], tip_px=[200, 100], keyframe=True)  # 100 px
    L.set_frame(2, tail_px=[90, 100], tip_px=[210, 100], keyframe=True)  # 120 px
    M = L.copy()
    interpolate_keyframes(L)
    assert np.hypot(*(L.tip_px[1] - L.tail_px[1])) == pytest.approx(110.0)
    interpolate_keyframes(M, length_px=150.0)
    assert np.hypot(*(M.tip_px[1] - M.tail_px[1])) == pytest.approx(150.0)
    np.testing.assert_allclose(M.center_px[1], [150.0, 100.0])


def test_interpolation_absent_and_mixed_keyframes_and_untouched_rows():
    L = empty_labels()
    L.set_frame(0, tip_px=None, tail_px=None, keyframe=True)
    L.set_frame(3, tip_px=None, tail_px=None, keyframe=True)
    L.set_frame(6, tail_px=[10, 10], tip_px=[60, 10], tip_visible=False, keyframe=True)
    L.set_frame(8, tail_px=[20, 10], tip_px=[70, 10], keyframe=True)
    L.set_frame(7, tail_px=[1, 1], tip_px=[2, 2], origin="model")  # a model row between keyframes stays
    interpolate_keyframes(L)
    assert (L.origin[1:3] == ORIGIN["interpolated"]).all() and not L.present[1:3].any()
    assert (L.origin[4:6] == ORIGIN["unlabelled"]).all()  # absent -> present: a person decides where it appears
    assert L.origin[7] == ORIGIN["model"] and L.tail_px[7].tolist() == [1.0, 1.0]


def test_interpolation_visibility_follows_the_nearer_keyframe():
    L = empty_labels()
    L.set_frame(0, tail_px=[10, 10], tip_px=[60, 10], tip_visible=False, keyframe=True)
    L.set_frame(4, tail_px=[10, 20], tip_px=[60, 20], keyframe=True)
    interpolate_keyframes(L)
    assert L.tip_visible[1:3].tolist() == [False, False] and L.tip_visible[3]


# ---------------------------------------------------------------- session


def test_session_saves_every_edit_with_interpolation(tmp_path):
    s = session(tmp_path)
    try:
        t0, p0 = planted(0)
        changed = s.label(0, t0, p0)
        assert changed == [0]
        on_disk = read_labels(tmp_path / "clip.labels.h5")
        assert on_disk.keyframe[0] and on_disk.origin[0] == ORIGIN["manual"]
        np.testing.assert_allclose(on_disk.tip_px[0], p0)
        t10, p10 = planted(10)
        changed = s.label(10, t10, p10)
        assert changed == list(range(1, 11))
        on_disk = read_labels(tmp_path / "clip.labels.h5")
        np.testing.assert_allclose(on_disk.tail_px[5], planted(5)[0], atol=1e-9)
        assert on_disk.origin[5] == ORIGIN["interpolated"]
        s.mark_absent(11)
        assert not read_labels(s.path).present[11] and read_labels(s.path).keyframe[11]
        s.set_category("c")
        assert read_labels(s.path).category == "C"
        assert s.summary()["keyframes"] == 3 and s.summary()["interpolated"] == 9
    finally:
        s.close()
    assert not lock_path_for(s.path).exists()


def test_session_keyframe_release_accept_clear_undo_redo(tmp_path):
    s = session(tmp_path)
    try:
        for k in (0, 4, 8):
            s.label(k, *planted(k))
        odd = planted(4)[0] + [5, 0], planted(4)[1] + [5, 0]
        s.label(4, *odd)
        s.set_keyframe(4, False)  # back to interpolation between 0 and 8: the planted motion
        np.testing.assert_allclose(read_labels(s.path).tail_px[4], planted(4)[0], atol=1e-9)
        with pytest.raises(InputError, match="no keyframe on both sides"):
            s.set_keyframe(0, False)
        s.set_keyframe(2, True)
        L = read_labels(s.path)
        assert L.keyframe[2] and L.origin[2] == ORIGIN["manual"]
        s.clear(2)
        assert read_labels(s.path).origin[2] == ORIGIN["interpolated"]  # cleared, then filled again between 0 and 8
        s.clear(8)
        assert read_labels(s.path).origin[5] == ORIGIN["unlabelled"]
        s.undo()
        assert read_labels(s.path).keyframe[8] and read_labels(s.path).origin[5] == ORIGIN["interpolated"]
        s.redo()
        assert not read_labels(s.path).keyframe[8]
        with pytest.raises(InputError, match="outside the video"):
            s.label(12, [0, 0], [10, 10])
        with pytest.raises(InputError, match="same point"):
            s.label(1, [5, 5], [5, 5])
        with pytest.raises(InputError, match="category"):
            s.set_category("E")
    finally:
        s.close()


def test_session_snaps_the_tip_to_the_dish_length(tmp_path):
    dish = DishCalibration(center_px=(160, 128), radius_px=120, image_size=(W, H))
    s = session(tmp_path, dish=dish)
    try:
        length = dish.length_mm_to_px(23.5)
        s.label(3, [100, 100], [110, 100], snap=True)
        L = read_labels(s.path)
        np.testing.assert_allclose(L.tip_px[3], [100 + length, 100])
        assert L.dish == dish
    finally:
        s.close()


def test_session_tissue_polygons_persist(tmp_path):
    s = session(tmp_path)
    try:
        k = s.add_tissue([[10, 10], [60, 10], [40, 50]])
        assert k == 0
        s.update_tissue(0, first_frame=2)
        c = s.split_tissue(0, 6)
        s.update_tissue(c, vertices=[[20, 20], [70, 20], [50, 60]])
        L = read_labels(s.path)
        assert [(p.first_frame, p.last_frame) for p in L.tissue] == [(2, 5), (6, 2**62)]
        np.testing.assert_allclose(L.tissue[1].vertices_px[0], [20, 20])
        assert len(L.tissue_at(1)) == 0 and len(L.tissue_at(4)) == 1
        with pytest.raises(InputError, match="at least 3"):
            s.add_tissue([[0, 0], [1, 1]])
        s.delete_tissue(0)
        assert len(read_labels(s.path).tissue) == 1
    finally:
        s.close()


def test_resume_keeps_labels_and_the_current_frame(tmp_path):
    s = session(tmp_path)
    s.label(0, *planted(0))
    s.label(10, *planted(10))
    s.set_current_frame(7)
    s.close()
    again = session(tmp_path)
    try:
        assert again.current_frame == 7
        np.testing.assert_allclose(again.labels.tip_px[10], planted(10)[1])
        assert again.labels.origin[5] == ORIGIN["interpolated"]
    finally:
        again.close()
    sidecar_path_for(tmp_path / "clip.labels.h5").unlink()
    third = session(tmp_path)  # without the side file: the last keyframe
    try:
        assert third.current_frame == 10
    finally:
        third.close()


def test_resume_refuses_labels_of_another_frame_size(tmp_path):
    write_labels(tmp_path / "clip.labels.h5", VideoLabels.empty("clip.mp4", N_FRAMES, 10.0, (640, 480)))
    with pytest.raises(InputError, match="640x480"):
        session(tmp_path)
    assert not lock_path_for(tmp_path / "clip.labels.h5").exists()


# ---------------------------------------------------------------- locks and conflicts


def test_second_annotator_is_refused_while_the_first_runs(tmp_path):
    first = session(tmp_path)
    try:
        with pytest.raises(LockHeldError, match=rf"process {os.getpid()} .*--force-unlock"):
            session(tmp_path)
    finally:
        first.close()
    session(tmp_path).close()  # free again after the first closed


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True)
    dead = int(proc.stdout)
    lock = lock_path_for(tmp_path / "clip.labels.h5")
    lock.write_text(json.dumps({"pid": dead, "host": socket.gethostname(), "user": "x", "started": time.time()}))
    s = session(tmp_path)
    try:
        assert s.lock.owned()
    finally:
        s.close()


def test_lock_from_another_host_needs_force_unlock(tmp_path):
    lock = lock_path_for(tmp_path / "clip.labels.h5")
    lock.write_text(json.dumps({"pid": 1, "host": "some-other-host", "user": "ann", "started": time.time()}))
    with pytest.raises(LockHeldError, match="some-other-host"):
        session(tmp_path)
    session(tmp_path, force_unlock=True).close()


def test_a_broken_lock_or_a_replaced_file_stops_saving(tmp_path):
    first = session(tmp_path)
    first.label(0, *planted(0))
    second = session(tmp_path, force_unlock=True)
    try:
        with pytest.raises(ConflictError, match="no longer holds the lock"):
            first.label(1, *planted(1))
        assert first.labels.origin[1] == ORIGIN["unlabelled"]  # not applied either
        second.label(5, *planted(5))
    finally:
        first.lock.acquired = False  # it lost the lock; do not release the second's
        first.close()
        second.close()
    third = session(tmp_path)
    try:
        write_labels(third.path, empty_labels())  # another program replaces the file
        with pytest.raises(ConflictError, match="replaced"):
            third.label(2, *planted(2))
        assert read_labels(third.path).labelled.sum() == 0
    finally:
        third.close()


def test_labels_lock_roundtrip(tmp_path):
    lock = LabelsLock(tmp_path / "x.h5")
    with lock:
        info = json.loads(lock.path.read_text())
        assert info["pid"] == os.getpid() and info["host"] == socket.gethostname()
    assert not lock.path.exists()


# ---------------------------------------------------------------- import / export


def labelled_fixture() -> VideoLabels:
    L = empty_labels(category="B")
    L.set_frame(0, tail_px=[10.125, 20.5], tip_px=[100.0 / 3, 40.0], keyframe=True)
    L.set_frame(3, tail_px=None, tip_px=None, keyframe=True)
    L.set_frame(5, tail_px=[50.0, 60.0], tip_px=[90.0, 61.0], tip_visible=False, keyframe=True)
    L.set_frame(7, tail_px=[1e-3, 255.0], tip_px=[319.0, 0.5], tail_visible=False, keyframe=True)
    return L


def assert_same_rows(a: VideoLabels, b: VideoLabels) -> None:
    np.testing.assert_array_equal(a.labelled, b.labelled)
    np.testing.assert_array_equal(a.present, b.present)
    np.testing.assert_array_equal(a.tip_px, b.tip_px)  # exact: NaN where absent, same floats elsewhere
    np.testing.assert_array_equal(a.tail_px, b.tail_px)
    np.testing.assert_array_equal(a.tip_visible[a.present], b.tip_visible[b.present])
    np.testing.assert_array_equal(a.tail_visible[a.present], b.tail_visible[b.present])


@pytest.mark.parametrize("kind", ["csv", "json"])
def test_export_import_round_trip(tmp_path, kind):
    L = labelled_fixture()
    path = tmp_path / f"k.{kind}"
    (write_keypoints_csv if kind == "csv" else write_keypoints_json)(path, L)
    rows = read_keypoints_csv(path) if kind == "csv" else read_keypoints_json(path)[0]
    M = empty_labels()
    apply_keypoints(M, rows)
    assert_same_rows(L, M)
    assert (M.origin[M.labelled] == ORIGIN["imported"]).all()
    if kind == "json":
        assert read_keypoints_json(path)[1] == "B"


def test_csv_nan_and_empty_mean_not_visible_and_flags_parse(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("frame,tail_u,tail_v,tip_u,tip_v,tip_visible,tail_visible\n"
                 "0,1,2,3,4,0,yes\n1,NaN,nan,,,,\n2,5,6,7,8,,\n")
    rows = read_keypoints_csv(p)
    assert [r.present for r in rows] == [True, False, True]
    assert (rows[0].tip_visible, rows[0].tail_visible) == (False, True)
    assert (rows[2].tip_visible, rows[2].tail_visible) == (True, True)
    assert rows[0].tail_px == (1.0, 2.0) and rows[0].tip_px == (3.0, 4.0)


@pytest.mark.parametrize("text, message", [
    ("frame,tail_u,tail_v,tip_u\n0,1,2,3\n", "missing column"),
    ("frame,tail_u,tail_v,tip_u,tip_v,note\n0,1,2,3,4,x\n", "unknown column"),
    ("frame,tail_u,tail_v,tip_u,tip_v\n0,1,2,,4\n", "only some"),
    ("frame,tail_u,tail_v,tip_u,tip_v\n0,1,2,3,4\n0,1,2,3,4\n", "more than once"),
    ("frame,tail_u,tail_v,tip_u,tip_v\n-1,1,2,3,4\n", "integer >= 0"),
    ("frame,tail_u,tail_v,tip_u,tip_v\n0,a,2,3,4\n", "expected a number"),
])
def test_csv_refusals(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        read_keypoints_csv(p)


def test_json_layouts(tmp_path):
    layouts = {
        "records": [{"frame": 2, "coords": [[1, 2], [3, 4]]}, {"frame": 4, "keypoints": None}],
        "wrapped": {"category": "D", "annotations": [{"frame": 2, "points": {"tail": [1, 2], "tip": [3, 4]}},
                                                     {"frame": 4, "coords": [[None, None], [None, None]]}]},
        "by_frame": {"2": [1, 2, 3, 4], "4": []},
        "coco": [{"frame": 2, "keypoints": [1, 2, 2, 3, 4, 1]}, {"frame": 4, "keypoints": [0, 0, 0, 0, 0, 0]}],
    }
    for name, data in layouts.items():
        p = tmp_path / f"{name}.json"
        p.write_text(json.dumps(data))
        rows, cat = read_keypoints_json(p)
        assert [r.frame for r in rows] == [2, 4], name
        assert rows[0].tail_px == (1.0, 2.0) and rows[0].tip_px == (3.0, 4.0), name
        assert not rows[1].present, name
        assert cat == ("D" if name == "wrapped" else None)
        if name == "coco":
            assert rows[0].tail_visible and not rows[0].tip_visible
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"frame": 0, "coords": [[1, 2], [3, 4], [5, 6]]}]))
    with pytest.raises(FormatError, match="3 points"):
        read_keypoints_json(bad)
    bad.write_text(json.dumps([{"coords": [[1, 2], [3, 4]]}]))
    with pytest.raises(FormatError, match="'frame' key"):
        read_keypoints_json(bad)


def test_import_labels_file(tmp_path, video):
    csv_path = tmp_path / "in.csv"
    t0, p0 = (x.tolist() for x in planted(0))
    t10, p10 = (x.tolist() for x in planted(10))
    csv_path.write_text("frame,tail_u,tail_v,tip_u,tip_v\n"
                        f"0,{t0[0]!r},{t0[1]!r},{p0[0]!r},{p0[1]!r}\n10,{t10[0]!r},{t10[1]!r},{p10[0]!r},{p10[1]!r}\n11,,,,\n")
    out = tmp_path / "imp.labels.h5"
    L = import_labels(video, csv_path, out, category="a", interpolate=True)
    M = read_labels(out)
    assert M.n_frames == N_FRAMES and M.category == "A" and M.source == "import"
    assert M.origin[0] == ORIGIN["imported"] and M.origin[5] == ORIGIN["interpolated"] and not M.present[11]
    np.testing.assert_allclose(M.tip_px[5], planted(5)[1], atol=1e-9)
    assert L.n_frames == M.n_frames
    import_labels(video, csv_path, out)  # an import over an import is a rerun: replaced
    assert read_labels(out).origin[5] == ORIGIN["unlabelled"]
    s = open_session(out, video=str(video), n_frames=N_FRAMES, fps=10.0, frame_size=(W, H))
    try:
        s.label(4, [5, 5], [60, 5])  # a hand label: an import may no longer replace the file
    finally:
        s.close()
    with pytest.raises(InputError, match="1 frame labelled by hand"):
        import_labels(video, csv_path, out)
    csv_path.write_text("frame,tail_u,tail_v,tip_u,tip_v\n12,1,2,3,4\n")
    with pytest.raises(InputError, match="outside the video"):
        import_labels(video, csv_path, tmp_path / "other.h5")


# ---------------------------------------------------------------- refine (--init)


def fake_poses(n: int = 7) -> Poses:
    theta = np.array([0.1, 0.12, 0.12 + math.pi, 0.2, np.nan, 0.25, 0.26])[:n]
    detected = np.array([True, True, True, True, False, True, True])[:n]
    bits = np.array([[0.9, 0.1, 1.0, 1.0], [0.5, 0.0, 1, 1], [1, 0, 1, 1], [1, 0, 1, 1], [np.nan] * 4, [1, 0, 1, 1],
                     [1, 0, 0.2, 1]], float)[:n]
    tip = np.where(detected[:, None], [[200.0, 100.0]], np.nan)
    tail = np.where(detected[:, None], [[100.0, 100.0]], np.nan)
    cols = {"frame": np.arange(n), "detected": detected, "bits": bits, "theta": theta, "tip_px": tip, "tail_px": tail,
            "track_status": np.array([0, 0, 0, 0, 0, 4, 0])[:n]}
    return Poses(columns=cols, attrs={"frame_width": W, "frame_height": H})


def test_unsure_scores_and_review_order():
    scores = unsure_scores(fake_poses(), N_FRAMES)
    assert scores[0] == pytest.approx(0.2)  # least decided bit 0.9 -> 1 - |1.8 - 1|
    assert scores[1] == pytest.approx(1.0)  # a coin-toss angle bit
    assert scores[2] == pytest.approx(0.9)  # the heading flipped by ~180 degrees...
    assert scores[3] == pytest.approx(0.9)  # ...and back: either side may be the wrong one
    assert scores[4] == 1.0  # no detection
    assert scores[5] == pytest.approx(0.8)  # rejected by the tracking filter
    assert scores[6] == pytest.approx(0.4)  # tip_visible 0.2
    assert np.isnan(scores[7:]).all()  # never reached
    order = review_order(N_FRAMES, scores)
    assert order[:7] == [1, 4, 2, 3, 5, 6, 0] and order[7:] == list(range(7, N_FRAMES))


def test_prefill_fills_only_unlabelled_rows():
    L = empty_labels()
    L.set_frame(1, tail_px=[5, 5], tip_px=[50, 5], keyframe=True)
    n = prefill_from_poses(L, fake_poses())
    assert n == 5  # 0, 2, 3, 5, 6: frame 1 is a person's, frame 4 undetected
    assert L.origin[0] == ORIGIN["model"] and not L.keyframe[0]
    assert L.tail_px[1].tolist() == [5.0, 5.0]
    assert not L.tip_visible[6] and L.tail_visible[6]
    assert L.origin[4] == ORIGIN["unlabelled"]
    wrong = fake_poses()
    wrong.attrs["frame_width"] = 640
    with pytest.raises(InputError, match="640x256"):
        prefill_from_poses(empty_labels(), wrong)


def test_open_session_with_init_from_a_real_poses_file(tmp_path):
    fp = fake_poses()
    with PosesWriter(tmp_path / "p.h5", status_names={0: "ok"}, stage_names=["total"],
                     attrs={"frame_width": W, "frame_height": H}) as w:
        for k in range(len(fp)):
            w.write(**{c: fp[c][k] for c in fp.columns})
    s = session(tmp_path, init=read_poses(tmp_path / "p.h5"))
    try:
        assert s.current_frame == 1  # a fresh refine session opens at the least sure frame
        assert s.labels.origin[0] == ORIGIN["model"]
        assert s.review_order()[:2] == [1, 4]
        assert s.summary()["unsure"] == 5
    finally:
        s.close()
    again = session(tmp_path)  # the review order survives a restart without --init
    try:
        assert again.review_order()[:2] == [1, 4]
    finally:
        again.close()


# ---------------------------------------------------------------- frame cache


def test_frame_cache_decodes_every_frame_once_and_spills(video):
    with FrameCache(video).start() as mem, FrameCache(video, max_memory_bytes=20_000).start() as disk:
        assert mem.wait_done(30) and disk.wait_done(30)
        assert mem.n_frames == disk.n_frames == N_FRAMES
        assert mem.spilled_frames == 0 and disk.spilled_frames > 0
        for i in (0, 5, N_FRAMES - 1):
            a, b = mem.jpeg(i), disk.jpeg(i)
            assert a == b
            img = cv2.imdecode(np.frombuffer(a, np.uint8), cv2.IMREAD_COLOR)
            assert img.shape == (H, W, 3)
            tail, tip = planted(i)
            mid = ((tail + tip) / 2).round().astype(int)
            assert img[mid[1], mid[0]].mean() < 120  # the planted bar is where frame i drew it
        assert mem.jpeg(N_FRAMES) is None and mem.jpeg(-1) is None


# ---------------------------------------------------------------- HTTP API


def call(url: str, body=None, *, headers=None, method=None):
    data = None if body is None else json.dumps(body).encode()
    h = {"Content-Type": "application/json"} if body is not None else {}
    h.update(headers or {})
    req = urllib.request.Request(url, data=data, headers=h, method=method)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read(), r.headers
    except urllib.error.HTTPError as e:
        return e.code, e.read(), e.headers


def test_http_api(tmp_path, video):
    out = tmp_path / "api.labels.h5"
    ann = start_annotator(video, out, port=0, background=True, category="B")
    base = ann.url
    try:
        assert base.startswith("http://127.0.0.1:")
        code, page, hdr = call(base)
        assert code == 200 and b'<canvas id="view">' in page
        assert re.search(rb"https?://", page) is None  # self-contained: no CDN, no fonts from the internet
        code, body, _ = call(base + "api/state")
        state = json.loads(body)
        assert state["n_frames"] == N_FRAMES and state["width"] == W and state["category"] == "B"
        code, jpg, hdr = call(base + "api/frame/3.jpg")
        assert code == 200 and hdr["Content-Type"] == "image/jpeg" and jpg[:2] == b"\xff\xd8"
        assert call(base + "api/frame/99.jpg")[0] == 404
        t0, p0 = planted(0)
        t10, p10 = planted(10)
        code, body, _ = call(base + "api/label", {"frame": 0, "tail": t0.tolist(), "tip": p0.tolist()})
        assert code == 200 and json.loads(body)["changed"]["0"][0] is True
        code, body, _ = call(base + "api/label", {"frame": 10, "tail": t10.tolist(), "tip": p10.tolist()})
        changed = json.loads(body)["changed"]
        assert sorted(map(int, changed)) == list(range(1, 11))
        tail5 = changed["5"][1:3]
        np.testing.assert_allclose(tail5, planted(5)[0], atol=1e-9)
        L = read_labels(out)
        assert L.origin[5] == ORIGIN["interpolated"] and L.category == "B"
        assert call(base + "api/current", {"frame": 10})[0] == 200
        code, body, _ = call(base + "api/label", {"frame": 50, "tail": [0, 0], "tip": [1, 1]})
        assert code == 400 and "outside the video" in json.loads(body)["error"]
        code, body, _ = call(base + "api/tissue", {"action": "add", "vertices": [[1, 1], [50, 1], [20, 40]]})
        assert code == 200 and json.loads(body)["tissue"][0]["last_frame"] is None
        assert len(read_labels(out).tissue) == 1
        code, body, _ = call(base + "api/labels")
        rows = json.loads(body)["rows"]
        assert len(rows) == N_FRAMES and rows[11][0] is False and rows[11][1] is None
        # a foreign Host (DNS rebinding), a cross-site origin, a form post: refused, nothing saved
        assert call(base + "api/state", headers={"Host": "evil.example:80"})[0] == 403
        assert call(base + "api/absent", {"frame": 1}, headers={"Origin": "http://evil.example"})[0] == 403
        req = urllib.request.Request(base + "api/absent", data=b"frame=1", method="POST",
                                     headers={"Content-Type": "application/x-www-form-urlencoded"})
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=10)
        assert err.value.code == 415
        assert read_labels(out).present[1]
        write_labels(out, empty_labels())  # someone else replaces the file
        code, body, _ = call(base + "api/absent", {"frame": 1})
        assert code == 409 and "replaced" in json.loads(body)["error"]
    finally:
        ann.close()
    assert not lock_path_for(out).exists()


def test_resume_after_server_restart(tmp_path, video):
    out = tmp_path / "r.labels.h5"
    ann = start_annotator(video, out, background=True)
    try:
        call(ann.url + "api/label", {"frame": 4, "tail": [10, 10], "tip": [90, 30]})
        call(ann.url + "api/current", {"frame": 6})
    finally:
        ann.close()
    ann = start_annotator(video, out, background=True)
    try:
        state = json.loads(call(ann.url + "api/state")[1])
        assert state["current_frame"] == 6
        rows = json.loads(call(ann.url + "api/labels")[1])["rows"]
        assert rows[4][:5] == [True, 10.0, 10.0, 90.0, 30.0] and rows[4][7] is True
    finally:
        ann.close()


def test_port_in_use_is_refused_with_the_option_named(tmp_path, video):
    ann = start_annotator(video, tmp_path / "a.h5", background=True)
    try:
        with pytest.raises(InputError, match=f"--port {ann.server.port}"):
            start_annotator(video, tmp_path / "b.h5", port=ann.server.port)
        assert not lock_path_for(tmp_path / "b.h5").exists()
    finally:
        ann.close()


# ---------------------------------------------------------------- CLI


def test_cli_help_import_export(tmp_path, video):
    from click.testing import CliRunner

    from magsuture_cli.annotate import command

    runner = CliRunner()
    res = runner.invoke(command, ["--help"])
    assert res.exit_code == 0 and "--force-unlock" in res.output and "--export-csv" in res.output
    src = tmp_path / "in.json"
    src.write_text(json.dumps([{"frame": 1, "coords": [[10, 20], [30, 40]]}, {"frame": 2, "coords": None}]))
    out = tmp_path / "x.labels.h5"
    res = runner.invoke(command, [str(video), "--import", str(src), "--out", str(out), "--category", "c"])
    assert res.exit_code == 0, res.output
    assert read_labels(out).category == "C"
    csv_out = tmp_path / "x.csv"
    res = runner.invoke(command, [str(video), "--out", str(out), "--export-csv", str(csv_out)])
    assert res.exit_code == 0, res.output
    assert csv_out.read_text().splitlines() == [
        "frame,tail_u,tail_v,tip_u,tip_v,tip_visible,tail_visible", "1,10.0,20.0,30.0,40.0,1,1", "2,,,,,,"]
    res = runner.invoke(command, [str(video), "--import", str(src), "--export-csv", str(csv_out)])
    assert res.exit_code == 2 and "do not go together" in res.output


def test_cli_serves_prints_the_url_and_stops_cleanly(tmp_path, video):
    out = tmp_path / "cli.labels.h5"
    # Through the entry point a user runs: it turns SIGTERM into the stop Ctrl-C makes.
    proc = subprocess.Popen([sys.executable, "-m", "magsuture_cli.main", "annotate", str(video), "--out", str(out), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:"), proc.stderr.read() if proc.poll() is not None else url
        assert call(url + "api/label", {"frame": 2, "tail": [5, 5], "tip": [60, 5]})[0] == 200
        assert lock_path_for(out).exists()
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "stopped" in err and "1 keyframes" in err
    assert not lock_path_for(out).exists()
    assert read_labels(out).keyframe[2]


def test_library_imports_no_cli_or_torch():
    code = ("import sys, magsuture.annotate, magsuture.annotate.server; "
            "bad = [m for m in ('click', 'rich', 'tqdm', 'torch') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_resize_to_the_decoded_frame_count_never_drops_labels(tmp_path):
    s = session(tmp_path)
    try:
        s.label(2, [5, 5], [60, 5])
        s.resize(N_FRAMES + 3)
        L = read_labels(s.path)
        assert L.n_frames == N_FRAMES + 3 and L.keyframe[2] and L.origin[N_FRAMES + 2] == ORIGIN["unlabelled"]
        s.resize(5)
        assert read_labels(s.path).n_frames == 5
        s.resize(2)  # frame 2 carries a label: kept
        assert read_labels(s.path).n_frames == 5 and s.n_frames == 5
    finally:
        s.close()
