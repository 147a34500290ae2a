"""Paired clip comparisons (:mod:`magsuture.metrics.paired`): pooled metrics from clip rows, and chance."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.metrics.localization import FrameErrors, concat_errors, summarize_localization
from magsuture.metrics.paired import POOLED, category_intervals, paired_interval, pooled
from magsuture.metrics.report import Report, compare_reports, direction


def clip_errors(rng: np.random.Generator, n: int, p_correct: float, p_incorrect: float, p_flip: float,
                error_mm: float) -> FrameErrors:
    """Frames of one clip: each correct, incorrect or undetected at random, with centre errors of ``error_mm`` scale."""
    kind = rng.choice(3, size=n, p=[p_correct, p_incorrect, 1 - p_correct - p_incorrect])
    correct, incorrect, none = kind == 0, kind == 1, kind == 2
    err = rng.normal(0, error_mm, (n, 2)) + incorrect[:, None] * 20.0
    err[none] = np.nan
    heading = np.where(none, np.nan, rng.normal(0, 0.05, n))
    return FrameErrors(
        frame=np.arange(n), time_s=np.arange(n) / 60.0, present=np.ones(n, bool), detected=~none,
        correct=correct, incorrect=incorrect, no_detection=none, flipped=correct & (rng.random(n) < p_flip),
        error_mm=err, center_error_mm=np.hypot(err[:, 0], err[:, 1]), along_mm=err[:, 0], across_mm=err[:, 1],
        tip_error_mm=np.hypot(err[:, 0], err[:, 1]) * 1.1, heading_error_rad=heading, heading_error_corrected_rad=heading,
    )


def rows_for(clips: list[FrameErrors], category: str = "A", pose: str = "raw") -> list[dict]:
    """A localization report's rows: each clip, its category, overall (as msx eval writes them)."""
    rows = [{"scope": "video", "name": f"clip {i}", "category": category, "pose": pose, **summarize_localization(e).as_dict()}
            for i, e in enumerate(clips)]
    whole = summarize_localization(concat_errors(clips)).as_dict()
    rows.append({"scope": "category", "name": category, "category": category, "pose": pose, **whole})
    rows.append({"scope": "overall", "name": "all", "category": "", "pose": pose, **whole})
    return rows


def some_clips(seed: int, n_clips: int = 6, **kw) -> list[FrameErrors]:
    rng = np.random.default_rng(seed)
    args = dict(p_correct=0.7, p_incorrect=0.2, p_flip=0.1, error_mm=0.8) | kw
    return [clip_errors(rng, int(rng.integers(20, 200)), **args) for _ in range(n_clips)]


@given(st.integers(0, 10_000), st.integers(1, 8))
@settings(max_examples=40, deadline=None)
def test_pooling_the_clips_rows_gives_the_metric_over_all_their_frames(seed, n_clips):
    clips = some_clips(seed, n_clips)
    rows = rows_for(clips)
    whole = rows[-1]
    for m in POOLED:
        assert pooled(rows[:n_clips], m) == pytest.approx(whole[m], rel=1e-9, abs=1e-12, nan_ok=True), m


def test_the_same_clips_twice_change_nothing():
    rows = rows_for(some_clips(1))[:-2]
    for m in POOLED:
        iv = paired_interval(rows, rows, m, direction(m))
        assert iv.delta == 0 and iv.low == 0 and iv.high == 0 and iv.verdict == "same"


def test_fewer_incorrect_frames_in_every_clip_is_better_and_more_is_worse():
    old = rows_for(some_clips(2, 10, p_correct=0.6, p_incorrect=0.3))[:-2]
    new = [dict(r, n_incorrect=r["n_incorrect"] // 2) for r in old]
    iv = paired_interval(new, old, "incorrect_detection_rate", direction("incorrect_detection_rate"))
    assert iv.delta < 0 and iv.high < 0 and iv.verdict == "better"
    iv = paired_interval(old, new, "incorrect_detection_rate", direction("incorrect_detection_rate"))
    assert iv.delta > 0 and iv.low > 0 and iv.verdict == "worse"


def test_one_clip_turning_around_is_within_chance():
    # One clip of eight wholly reversed: the category's flips rise by an eighth, but another draw of
    # eight clips leaves that clip out a third of the time.
    old = rows_for(some_clips(3, 8, p_flip=0.0))[:-2]
    new = [dict(r) for r in old]
    new[5]["n_flipped"] = new[5]["n_correct"]
    iv = paired_interval(new, old, "flip_rate", direction("flip_rate"))
    assert iv.delta > 0.05 and iv.low <= 0 <= iv.high and iv.verdict == "same"


def test_a_larger_rms_in_every_clip_is_worse():
    old = rows_for(some_clips(4, 6))[:-2]
    new = [dict(r, rms_center_mm=r["rms_center_mm"] * 1.3) for r in old]
    iv = paired_interval(new, old, "rms_center_mm", direction("rms_center_mm"))
    assert iv.new == pytest.approx(1.3 * iv.old) and iv.low > 0 and iv.verdict == "worse"


def test_the_interval_is_reproducible_and_holds_the_change():
    old, new = rows_for(some_clips(5))[:-2], rows_for(some_clips(6))[:-2]
    new = [dict(b, name=a["name"]) for a, b in zip(old, new)]
    a = paired_interval(new, old, "correct_rate", 1)
    assert a == paired_interval(new, old, "correct_rate", 1)
    assert a.low <= a.delta <= a.high


def test_a_clip_without_correct_detections_leaves_the_rms_to_the_others():
    clips = some_clips(7, 4)
    rows = rows_for(clips)[:-2]
    rows[0] = dict(rows[0], n_correct=0, rms_center_mm=math.nan)
    assert math.isfinite(pooled(rows, "rms_center_mm"))
    assert math.isnan(pooled(rows[:1], "rms_center_mm"))


def test_compare_reports_calls_a_category_better_only_beyond_chance():
    clips = some_clips(8, 8, p_flip=0.0)
    old = Report("localization", rows_for(clips))
    one_turned = list(clips)
    one_turned[2] = replace(clips[2], flipped=clips[2].correct.copy())
    new = Report("localization", rows_for(one_turned))
    cmp = compare_reports(new, old)
    by = {(d.scope, d.name, d.metric): d for d in cmp.differences}
    clip, category = by[("video", "clip 2", "flip_rate")], by[("category", "A", "flip_rate")]
    assert clip.verdict == "worse" and clip.n_clips == 0 and math.isnan(clip.low)
    assert category.delta > 0 and category.verdict == "same" and category.n_clips == 8
    assert category.low <= 0 <= category.high


def test_category_intervals_pair_clips_by_name_and_need_two():
    rows = rows_for(some_clips(9, 3))
    got = category_intervals(rows, rows, {m: direction(m) for m in POOLED})
    assert set(got) == {("category", "A", "raw"), ("overall", "all", "raw")}
    assert all(iv.n_clips == 3 for iv in got[("category", "A", "raw")].values())
    renamed = [dict(r, name="other " + r["name"]) if r["scope"] == "video" else r for r in rows]
    assert category_intervals(renamed, rows, {m: direction(m) for m in POOLED}) == {}
