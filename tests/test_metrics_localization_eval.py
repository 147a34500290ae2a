"""Poses files against labels files: pairing, refusals, the dish, filtered poses, per-category rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.formats.labels import VideoLabels, write_labels
from magsuture.formats.poses import TRACK_STATUS, PosesWriter
from magsuture.geometry import DishCalibration, needle_endpoints
from magsuture.metrics.localization_eval import evaluate_localization, pair_poses_with_labels, same_video

DISH = DishCalibration(center_px=(320.0, 240.0), radius_px=200.0, diameter_mm=85.0)


def write_video_labels(path: Path, n: int, *, video: str, category: str = "A", dish=DISH, absent=(), unlabelled=(), seed=0) -> VideoLabels:
    rng = np.random.default_rng(seed)
    lab = VideoLabels.empty(video, n, 10.0, (640, 480), category=category, dish=dish, source="simulate")
    for i in range(n):
        if i in unlabelled:
            continue
        if i in absent:
            lab.set_frame(i, tip_px=None, tail_px=None, origin="simulated")
            continue
        center = rng.uniform(-15, 15, 2)
        theta = rng.uniform(-math.pi, math.pi)
        tip, tail = needle_endpoints(center, theta)
        ref = dish or DISH
        lab.set_frame(i, tip_px=ref.mm_to_px(tip), tail_px=ref.mm_to_px(tail), origin="simulated")
    write_labels(path, lab)
    return lab


def write_poses(path: Path, lab: VideoLabels, *, video: str | None = None, across_mm=0.0, detect=None, flip=(), frames=None,
                dish=DISH, filtered_dish=None, attrs_dish=True) -> None:
    """Poses of ``lab``'s needle shifted ``across_mm`` across it; ``detect(i)`` says which frames are found."""
    ref = dish
    attrs = {"video": lab.video if video is None else video, "n_frames_video": lab.n_frames, "fps": lab.fps,
             "frame_width": lab.frame_size[0], "frame_height": lab.frame_size[1]}
    own = filtered_dish or ref
    if attrs_dish:
        attrs.update(dish_center_px=list(own.center_px), dish_radius_px=own.radius_px, dish_diameter_mm=own.diameter_mm)
    with PosesWriter(path, status_names={0: "ok", 1: "no_needle"}, stage_names=["total"], attrs=attrs) as w:
        for i in (range(lab.n_frames) if frames is None else frames):
            found = lab.present[i] and (detect is None or detect(i))
            if not found:
                nan2 = np.full(2, np.nan)
                w.write(frame=i, time_s=i / lab.fps, detected=False, status=1, center_px=nan2, tip_px=nan2, tail_px=nan2,
                        center_mm=nan2, theta=np.nan, bits=np.zeros(4), n_points=0, center_mm_filtered=nan2,
                        theta_filtered=np.nan, track_status=TRACK_STATUS["lost" if filtered_dish else "off"], stage_ms=[5.0])
                continue
            th = lab.theta[i]
            c = ref.px_to_mm(lab.center_px[i]) + across_mm * np.array([-math.sin(th), math.cos(th)])
            if i in flip:
                th = th + math.pi if th <= 0 else th - math.pi
            tip, tail = needle_endpoints(c, th)
            w.write(frame=i, time_s=i / lab.fps, detected=True, status=0, center_px=ref.mm_to_px(c), tip_px=ref.mm_to_px(tip),
                    tail_px=ref.mm_to_px(tail), center_mm=c, theta=th, bits=np.zeros(4), n_points=100,
                    center_mm_filtered=own.px_to_mm(ref.mm_to_px(c)) if filtered_dish else c, theta_filtered=th,
                    track_status=TRACK_STATUS["measured"] if filtered_dish else TRACK_STATUS["off"], stage_ms=[5.0])


def test_constant_across_offset_through_pixels_and_the_labels_dish(tmp_path):
    lab = write_video_labels(tmp_path / "a.labels.h5", 20, video="runs/a.mp4")
    write_poses(tmp_path / "a.poses.h5", lab, across_mm=0.8)
    result = evaluate_localization(pair_poses_with_labels([tmp_path / "a.poses.h5"], [tmp_path / "a.labels.h5"]))
    video = result.rows[0]
    assert (video["scope"], video["name"], video["category"], video["pose"]) == ("video", "a", "A", "raw")
    assert video["rms_across_mm"] == pytest.approx(0.8)
    assert video["rms_along_mm"] == pytest.approx(0.0, abs=1e-9)
    assert video["rms_tip_mm"] == pytest.approx(0.8)
    assert video["rms_heading_deg"] == pytest.approx(0.0, abs=1e-9)
    assert [r["scope"] for r in result.rows] == ["video", "category", "overall"]


def test_rows_per_category_pool_their_videos(tmp_path):
    specs = [("a", "A", 20, lambda i: True, 0.5), ("b", "B", 10, lambda i: i % 2 == 0, 1.0), ("d", "D", 10, lambda i: False, 0.0)]
    poses, labels = [], []
    for name, cat, n, detect, off in specs:
        lab = write_video_labels(tmp_path / f"{name}.labels.h5", n, video=f"{name}.mp4", category=cat, seed=len(name) + n)
        write_poses(tmp_path / f"{name}.poses.h5", lab, across_mm=off, detect=detect, flip=(3,) if name == "a" else ())
        poses.append(tmp_path / f"{name}.poses.h5")
        labels.append(tmp_path / f"{name}.labels.h5")
    result = evaluate_localization(pair_poses_with_labels(poses, labels))
    rows = {(r["scope"], r["name"]): r for r in result.rows}
    assert rows[("category", "A")]["flip_rate"] == pytest.approx(1 / 20)
    assert rows[("category", "B")]["no_detection_rate"] == pytest.approx(0.5)
    assert rows[("category", "D")]["no_detection_rate"] == 1.0
    assert ("category", "C") not in rows
    overall = rows[("overall", "all")]
    assert overall["n_frames"] == 40
    assert overall["no_detection_rate"] == pytest.approx(15 / 40)
    assert overall["rms_across_mm"] == pytest.approx(math.sqrt((20 * 0.25 + 5 * 1.0) / 25))


def test_pairs_by_video_name_whatever_the_order_and_with_extra_labels(tmp_path):
    la = write_video_labels(tmp_path / "la.h5", 5, video="/data/a.mp4", seed=1)
    lb = write_video_labels(tmp_path / "lb.h5", 6, video="/data/b.mp4", seed=2)
    write_video_labels(tmp_path / "lc.h5", 4, video="/data/c.mp4", seed=3)
    write_poses(tmp_path / "pa.h5", la, video="a.mp4")  # recorded without the folder: matched by file name
    write_poses(tmp_path / "pb.h5", lb, video="/elsewhere/b.avi")  # matched by stem
    pairs = pair_poses_with_labels([tmp_path / "pb.h5", tmp_path / "pa.h5"], [tmp_path / "la.h5", tmp_path / "lb.h5", tmp_path / "lc.h5"])
    assert [(p.poses_path.name, p.labels_path.name) for p in pairs] == [("pb.h5", "lb.h5"), ("pa.h5", "la.h5")]


def test_pairs_by_order_when_the_poses_name_no_video(tmp_path):
    la = write_video_labels(tmp_path / "la.h5", 5, video="a.mp4", seed=1)
    lb = write_video_labels(tmp_path / "lb.h5", 5, video="b.mp4", seed=2)
    write_poses(tmp_path / "pa.h5", la, video="")
    write_poses(tmp_path / "pb.h5", lb, video="")
    pairs = pair_poses_with_labels([tmp_path / "pa.h5", tmp_path / "pb.h5"], [tmp_path / "la.h5", tmp_path / "lb.h5"])
    assert [p.labels_path.name for p in pairs] == ["la.h5", "lb.h5"]


def test_labels_of_another_video_are_refused_naming_both_files(tmp_path):
    la = write_video_labels(tmp_path / "la.h5", 5, video="a.mp4")
    write_video_labels(tmp_path / "lb.h5", 5, video="b.mp4")
    write_poses(tmp_path / "pa.h5", la)
    with pytest.raises(InputError) as err:
        pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "lb.h5"])
    assert "pa.h5" in str(err.value) and "lb.h5" in str(err.value) and "a.mp4" in str(err.value)


def test_poses_with_frames_beyond_the_labels_are_refused_naming_both_files(tmp_path):
    long = write_video_labels(tmp_path / "long.h5", 12, video="a.mp4")
    write_video_labels(tmp_path / "short.h5", 8, video="a.mp4")
    write_poses(tmp_path / "pa.h5", long)
    with pytest.raises(InputError, match=r"pa\.h5 holds frame 11 but .*short\.h5 labels frames 0\.\.7"):
        pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "short.h5"])


def test_missing_labels_and_unmatched_poses_are_refused(tmp_path):
    la = write_video_labels(tmp_path / "la.h5", 5, video="a.mp4")
    write_video_labels(tmp_path / "lb.h5", 5, video="b.mp4")
    write_video_labels(tmp_path / "lc.h5", 5, video="c.mp4")
    write_poses(tmp_path / "pa.h5", la, video="zzz.mp4")
    with pytest.raises(InputError, match="--labels"):
        pair_poses_with_labels([tmp_path / "pa.h5"], [])
    with pytest.raises(InputError, match=r"pa\.h5 \(video 'zzz\.mp4'\).*found none"):
        pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "lb.h5", tmp_path / "lc.h5"])
    with pytest.raises(InputError, match="no such file"):
        pair_poses_with_labels([tmp_path / "nope.h5"], [tmp_path / "lb.h5"])


def test_dish_falls_back_to_the_poses_file_and_is_refused_when_neither_has_one(tmp_path):
    lab = write_video_labels(tmp_path / "l.h5", 6, video="a.mp4", dish=None)
    write_poses(tmp_path / "p.h5", lab, across_mm=0.3)
    result = evaluate_localization(pair_poses_with_labels([tmp_path / "p.h5"], [tmp_path / "l.h5"]))
    assert result.rows[0]["rms_across_mm"] == pytest.approx(0.3)
    assert any("no dish calibration" in n for n in result.notes)
    write_poses(tmp_path / "p2.h5", lab, attrs_dish=False)
    with pytest.raises(InputError, match=r"l\.h5 has no dish calibration and .*p2\.h5"):
        evaluate_localization(pair_poses_with_labels([tmp_path / "p2.h5"], [tmp_path / "l.h5"]))


def test_unlabelled_frames_are_skipped_and_absent_ones_count(tmp_path):
    lab = write_video_labels(tmp_path / "l.h5", 10, video="a.mp4", absent=(0, 1), unlabelled=(8, 9))
    write_poses(tmp_path / "p.h5", lab)
    result = evaluate_localization(pair_poses_with_labels([tmp_path / "p.h5"], [tmp_path / "l.h5"]))
    row = result.rows[0]
    assert row["n_frames"] == 8 and row["n_present"] == 6 and row["correct_rate"] == pytest.approx(6 / 8)
    assert result.videos[0].n_unlabelled == 2


def test_filtered_pose_is_evaluated_through_the_poses_own_dish(tmp_path):
    # The localizer's calibration differs from the labels'; its filtered centre is in its own mm.
    other = DishCalibration(center_px=(330.0, 250.0), radius_px=190.0, diameter_mm=85.0)
    lab = write_video_labels(tmp_path / "l.h5", 8, video="a.mp4")
    write_poses(tmp_path / "p.h5", lab, across_mm=0.4, filtered_dish=other)
    result = evaluate_localization(pair_poses_with_labels([tmp_path / "p.h5"], [tmp_path / "l.h5"]))
    by_pose = {(r["scope"], r["pose"]): r for r in result.rows}
    assert by_pose[("video", "filtered")]["rms_across_mm"] == pytest.approx(0.4)
    assert by_pose[("video", "raw")]["rms_across_mm"] == pytest.approx(0.4)
    assert [r["pose"] for r in result.rows].count("filtered") == 3


@pytest.mark.parametrize("a, b, same", [("x/a.mp4", "a.mp4", True), ("a.mp4", "a.avi", True), ("a.mp4", "b.mp4", False), ("", "", False)])
def test_same_video(a, b, same):
    assert same_video(a, b) is same


def test_poses_of_another_recording_of_the_same_name_are_refused(tmp_path):
    # The first 8 frames of a 12-frame a.mp4 scored against the labels of an 8-frame a.mp4: every frame is in range.
    long = write_video_labels(tmp_path / "long.h5", 12, video="a.mp4")
    write_video_labels(tmp_path / "short.h5", 8, video="a.mp4")
    write_poses(tmp_path / "pa.h5", long, frames=range(8))
    with pytest.raises(InputError, match=r"pa\.h5 holds poses of a video of 12 frames but .*short\.h5 labels a video of 8 frames"):
        pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "short.h5"])


def test_a_differing_video_fingerprint_is_refused_and_an_equal_one_accepted(tmp_path):
    import h5py

    lab = write_video_labels(tmp_path / "la.h5", 6, video="a.mp4")
    write_poses(tmp_path / "pa.h5", lab)
    with h5py.File(tmp_path / "pa.h5", "r+") as f:
        f.attrs["video_fingerprint"] = "0123abcd"
    with h5py.File(tmp_path / "la.h5", "r+") as f:
        f.attrs["video_fingerprint"] = "ffff0000"
    with pytest.raises(InputError, match=r"pa\.h5 and .*la\.h5 are of different recordings \(video_fingerprint 0123abcd vs ffff0000\)"):
        pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "la.h5"])
    with h5py.File(tmp_path / "la.h5", "r+") as f:
        f.attrs["video_fingerprint"] = "0123abcd"
    assert len(pair_poses_with_labels([tmp_path / "pa.h5"], [tmp_path / "la.h5"])) == 1
