"""Whether one localization report beats another beyond clip-to-clip chance (``msx eval --compare``).

Two models (or two settings of one) scored on the same clips differ in every
category's numbers; most of that difference can be a few clips turning around
(a whole clip reversed, or locked on a look-alike), which another draw of clips
would not repeat. So a category's change is judged on its clips, paired: the
clips both reports scored are resampled with replacement (a bootstrap), the
category's pooled metric is recomputed for each report from the resampled
clips' rows, and the change's 95% interval is read off the resampled
differences. A change whose interval excludes zero is called better or worse;
the rest are within chance. With four clips a category the interval is wide
(and coarse); it narrows as the clips grow in number, not in length.

The pooled metrics are those :func:`magsuture.metrics.localization.summarize_localization`
computes over the frames of several clips, rebuilt from each clip's row: the
rates over frames (``no_detection_rate``, ``incorrect_detection_rate``,
``correct_rate``), the flips over correct detections (``flip_rate``), and the
RMS errors over correct detections (``rms_*``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["POOLED", "Interval", "pooled", "paired_interval", "category_intervals"]

_RATES = {
    "no_detection_rate": ("n_no_detection", "n_frames"),
    "incorrect_detection_rate": ("n_incorrect", "n_frames"),
    "correct_rate": ("n_correct", "n_frames"),
    "flip_rate": ("n_flipped", "n_correct"),
}
_RMS = ("rms_center_mm", "rms_along_mm", "rms_across_mm", "rms_tip_mm", "rms_heading_deg")
POOLED: tuple[str, ...] = (*_RATES, *_RMS)
"""Metrics that can be pooled over clips from the clips' rows."""

LEVEL = 0.95
"""Coverage of the interval."""

RESAMPLES = 4000
"""Bootstrap resamples: the interval's ends move by well under a tenth of its width between seeds."""


@dataclass(frozen=True)
class Interval:
    """A pooled metric's change ``new - old`` over the paired clips, with its 95% bootstrap interval.

    ``verdict`` is ``better`` or ``worse`` (by the metric's direction) when the
    interval excludes zero, ``same`` when it does not.
    """

    metric: str
    n_clips: int
    old: float
    new: float
    delta: float
    low: float
    high: float
    verdict: str


def _weights_and_values(rows: Sequence[Mapping[str, Any]], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """Per clip: the denominator (frames or correct detections) and numerator of ``metric``'s pooled form."""
    if metric in _RATES:
        num, den = _RATES[metric]
        return np.array([float(r[den]) for r in rows]), np.array([float(r[num]) for r in rows])
    if metric in _RMS:
        n = np.array([float(r["n_correct"]) for r in rows])
        sq = np.array([float(r[metric]) ** 2 if n_i > 0 else 0.0 for r, n_i in zip(rows, n)])
        return n, n * np.nan_to_num(sq)
    raise ValueError(f"{metric}: not a pooled metric; expected one of {', '.join(POOLED)}")


def _finish(metric: str, den: np.ndarray, num: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        value = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return np.sqrt(value) if metric in _RMS else value


def pooled(rows: Sequence[Mapping[str, Any]], metric: str) -> float:
    """``metric`` over the frames of all ``rows`` (clip rows of a localization report), NaN when undefined."""
    den, num = _weights_and_values(rows, metric)
    return float(_finish(metric, np.array([den.sum()]), np.array([num.sum()]))[0])


@functools.lru_cache(maxsize=8)
def _resample_counts(n: int, seed: int) -> np.ndarray:
    """How often each of ``n`` clips is drawn in each resample, (RESAMPLES, n); the same draws for every metric."""
    counts = np.random.default_rng(seed).multinomial(n, np.full(n, 1.0 / n), size=RESAMPLES).astype(float)
    counts.flags.writeable = False
    return counts


def paired_interval(new_rows: Sequence[Mapping[str, Any]], old_rows: Sequence[Mapping[str, Any]], metric: str,
                    direction: int, *, seed: int = 0) -> Interval:
    """The change of pooled ``metric`` from ``old_rows`` to ``new_rows`` (the same clips, in the same order).

    Parameters
    ----------
    new_rows, old_rows : sequence of mapping
        Clip rows; row ``i`` of each is the same clip.
    direction : {+1, -1}
        +1 when a larger value is better.
    seed : int
        Of the resampling (the interval is reproducible).
    """
    if len(new_rows) != len(old_rows) or not len(new_rows):
        raise ValueError(f"paired clips needed: {len(new_rows)} new rows against {len(old_rows)} old")
    n = len(new_rows)
    dn, nn = _weights_and_values(new_rows, metric)
    do, no = _weights_and_values(old_rows, metric)
    old, new = pooled(old_rows, metric), pooled(new_rows, metric)
    counts = _resample_counts(n, seed)
    diff = _finish(metric, counts @ dn, counts @ nn) - _finish(metric, counts @ do, counts @ no)
    diff = diff[np.isfinite(diff)]
    delta = new - old
    if not len(diff) or not math.isfinite(delta):
        return Interval(metric, n, old, new, delta, math.nan, math.nan, "")
    low, high = (float(q) for q in np.quantile(diff, [(1 - LEVEL) / 2, (1 + LEVEL) / 2]))
    verdict = "same"
    if low > 0 or high < 0:
        verdict = "better" if delta * direction > 0 else "worse"
    return Interval(metric, n, old, new, delta, low, high, verdict)


def category_intervals(new_rows: Sequence[Mapping[str, Any]], old_rows: Sequence[Mapping[str, Any]],
                       directions: Mapping[str, int]) -> dict[tuple[str, str, str], dict[str, Interval]]:
    """Intervals for every category and overall row, from the clip rows both reports hold.

    Parameters
    ----------
    new_rows, old_rows : sequence of mapping
        All rows of two localization reports.
    directions : mapping
        Metric -> +1 / -1 (larger is better / worse); metrics missing or 0 are left out.

    Returns
    -------
    dict
        ``(scope, name, pose)`` -> metric -> :class:`Interval`, for summary rows
        with at least two paired clips.
    """
    old_clips = {(r["name"], r["pose"]): r for r in old_rows if r["scope"] == "video"}
    pairs = [(r, old_clips[(r["name"], r["pose"])]) for r in new_rows
             if r["scope"] == "video" and (r["name"], r["pose"]) in old_clips]
    out: dict[tuple[str, str, str], dict[str, Interval]] = {}
    for r in new_rows:
        if r["scope"] not in ("category", "overall"):
            continue
        group = [(a, b) for a, b in pairs if a["pose"] == r["pose"] and (r["scope"] == "overall" or a["category"] == r["name"])]
        if len(group) < 2:
            continue
        news, olds = [a for a, _ in group], [b for _, b in group]
        out[(r["scope"], r["name"], r["pose"])] = {
            m: paired_interval(news, olds, m, directions[m]) for m in POOLED if directions.get(m)
        }
    return out
