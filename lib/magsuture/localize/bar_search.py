"""Find the needle in the frame itself, near where it is expected, when the network saw nothing.

In a closed loop the localizer is told where the needle should be (the path's
start pose, then the dipole model's prediction). When the network marks no
pixel there, the needle is often still plain in the frame: the shipped model
has scenes in which it misses a needle lying near the image's x axis, or under
a film of blood that leaves the bar visible. This module looks for the bar
directly, in ORIGINAL frame pixels, along lines close to the expected axis.

A line scores where it runs along something needle-wide that differs from the
background on BOTH sides: the axis and two points 0.3 widths off it (inside
the needle, whose edges lie at 0.5) against two points 1.5 widths off (the
background beside it). A step edge (a tissue plate's cut edge, the dish wall)
differs on one side only; a thread is narrower than the needle, so its points
0.3 widths off are background. The best of a coarse grid of lines is refined,
the longest run of needle-like samples on it is the visible needle, and
:func:`~magsuture.localize.end_trace.trace_ends` extends it to where the bar
stops. A run shorter than ``min_length_mm`` or not clearly above the frame's
background level is no needle.

This is not in the paper, and it is used only with an expectation: without a
prior the whole dish would have to be searched, and look-alikes abound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.localize.end_trace import extend_tip, trace_ends
from magsuture.localize.sampling import sample_colours

__all__ = ["BarFound", "search_bar"]

# Across the line, in needle widths: the axis, two interior points, two background points.
_ACROSS = np.array([0.0, -0.3, 0.3, -1.5, 1.5])
# The coarse grid: 0.2 mm across, 1 degree in heading, 0.5 mm along; then a finer one around the best.
_COARSE = (0.2, 1.0, 0.5)
_FINE = (0.05, 0.25, 0.25)
_FINE_SPAN = (0.2, 1.0)  # +- mm and +- degrees about the coarse best
# The bar must stand this far above the frame's background level along the searched lines.
_MIN_SIGNAL_RATIO = 3.0


@dataclass(frozen=True)
class BarFound:
    """The needle's visible part found in the frame.

    Attributes
    ----------
    ends_px : numpy.ndarray, shape (2, 2)
        Its ends, frame pixels, ordered along the expected heading ``[tail side, tip side]``.
    length_mm : float
        Between the ends.
    contrast : float
        Median bar contrast along the run (colour distance, 0-441).
    background : float
        Median bar score of the searched lines (what noise and texture give).
    """

    ends_px: np.ndarray
    length_mm: float
    contrast: float
    background: float


def _bar_scores(image: np.ndarray, points: np.ndarray, normals: np.ndarray, width_px: float) -> np.ndarray:
    """Needle-likeness at ``points`` (..., 2) across unit ``normals`` (..., 2) -> (...)."""
    across = _ACROSS * width_px
    pts = points[..., None, :] + across[:, None] * normals[..., None, :]
    shape = pts.shape[:-2]
    col = sample_colours(image, pts).astype(np.float32)
    col = col.reshape(shape + (len(_ACROSS), -1))
    inner, s1, s2 = col[..., :3, :], col[..., 3:4, :], col[..., 4:5, :]
    d1 = np.linalg.norm(inner - s1, axis=-1)
    d2 = np.linalg.norm(inner - s2, axis=-1)
    differs = np.minimum(d1, d2)  # (..., 3): each interior point against the nearer-looking side
    axis, inner = differs[..., 0], differs[..., 1:].min(axis=-1)
    sides = np.linalg.norm(s1[..., 0, :] - s2[..., 0, :], axis=-1)
    score = np.maximum(np.minimum(axis, inner) - 0.5 * sides, 0.0)
    # Needle-wide: 0.3 widths off the axis it still differs about as much (a thread does not).
    return np.where(inner >= 0.5 * axis, score, 0.0)


def _lines(center: np.ndarray, base_angle: float, offsets_mm: np.ndarray, angles: np.ndarray, along_mm: np.ndarray, px_per_mm: float):
    """Sample points (O, A, T, 2) and normals (O, A, T, 2) of a grid of lines, frame pixels.

    Frame pixels have v down; angles here are image angles (atan2 of v, u), so the grid is
    symmetric about the expected axis whatever the convention.
    """
    phi = base_angle + angles  # (A,)
    u = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (A, 2)
    n = np.stack([-u[:, 1], u[:, 0]], axis=-1)
    pts = (
        center[None, None, None, :]
        + (offsets_mm[:, None, None, None] * px_per_mm) * n[None, :, None, :]
        + (along_mm[None, None, :, None] * px_per_mm) * u[None, :, None, :]
    )
    normals = np.broadcast_to(n[None, :, None, :], pts.shape)
    return pts, normals, u, n


def _bar_middle(image: np.ndarray, p0: np.ndarray, u: np.ndarray, n: np.ndarray, along_mm: np.ndarray, px_per_mm: float, width_px: float) -> float:
    """Offset (frame pixels, along ``n``) of the middle of the bar under the line ``p0 + t u``.

    The best-scoring line can sit on a dark edge of a needle whose bright axis looks like
    the background; the middle of the needle's extent across the line does not.
    """
    across = np.arange(-1.0, 1.0001, 0.05) * width_px
    sides = np.array([-2.5, 2.5]) * width_px
    s = np.concatenate([across, sides])
    pts = p0 + (along_mm[:, None, None] * px_per_mm) * u + s[None, :, None] * n
    col = sample_colours(image, pts)
    col = col.reshape(len(along_mm), len(s), -1)
    profile = np.median(col[:, : len(across)], axis=0)
    background = np.median(col[:, len(across) :].reshape(-1, col.shape[-1]), axis=0)
    distinct = np.linalg.norm(profile - background, axis=1)
    bar = np.flatnonzero(distinct >= 0.5 * distinct.max())
    return float(across[bar].mean()) if len(bar) else 0.0


def _across_a_gap(good: np.ndarray, lo: int, hi: int, along: np.ndarray, needle_length_mm: float, max_gap_mm: float, bridge: int) -> tuple[int, int]:
    """The run ``lo..hi`` joined with runs beyond gaps up to ``max_gap_mm`` while the whole fits the needle.

    A joined run must itself be at least 1.5 mm long (a speck of texture does not join).
    """
    step = float(along[1] - along[0]) if len(along) > 1 else 1.0
    limit = needle_length_mm + 0.5
    runs = _runs(good, bridge)
    for direction in (-1, 1):
        while True:
            beyond = [r for r in runs if (r[1] < lo if direction < 0 else r[0] > hi)]
            if not beyond:
                break
            r = max(beyond, key=lambda q: q[1]) if direction < 0 else min(beyond, key=lambda q: q[0])
            gap = ((lo - r[1]) if direction < 0 else (r[0] - hi)) * step
            new_lo, new_hi = (r[0], hi) if direction < 0 else (lo, r[1])
            if gap > max_gap_mm or (r[1] - r[0]) * step < 1.5 or (along[new_hi] - along[new_lo]) > limit:
                break
            lo, hi = new_lo, new_hi
    return lo, hi


def _runs(good: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """Every run of ``good`` samples bridging gaps of at most ``max_gap``, as (first, last) indices."""
    idx = np.flatnonzero(good)
    if not len(idx):
        return []
    runs, start = [], idx[0]
    for prev, cur in zip(idx[:-1], idx[1:]):
        if cur - prev - 1 > max_gap:
            runs.append((int(start), int(prev)))
            start = cur
    runs.append((int(start), int(idx[-1])))
    return runs


def _longest_run(good: np.ndarray, max_gap: int) -> tuple[int, int] | None:
    """First and last index of the longest run of ``good`` samples bridging gaps of at most ``max_gap``."""
    runs = _runs(good, max_gap)
    return max(runs, key=lambda r: r[1] - r[0]) if runs else None


def search_bar(
    image: np.ndarray,
    center_px: np.ndarray,
    heading_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    needle_length_mm: float,
    *,
    max_offset_mm: float = 3.0,
    max_angle_deg: float = 8.0,
    min_length_mm: float = 6.0,
    min_contrast: float = 12.0,
    max_gap_mm: float = 1.0,
    max_hidden_gap_mm: float = 7.0,
) -> BarFound | None:
    """Look for the needle's bar on lines near the expected axis.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
        The original frame.
    center_px : array_like, shape (2,)
        The expected needle centre, frame pixels.
    heading_px : array_like, shape (2,)
        The expected heading (tail -> tip) in frame pixels; only its axis is searched about,
        the result's ends are ordered along it.
    px_per_mm, needle_width_mm, needle_length_mm : float
    max_offset_mm : float
        Lines are searched up to this far across the expected axis ...
    max_angle_deg : float
        ... and turned up to this much from it.
    min_length_mm : float
        A shorter run of bar is no needle.
    min_contrast : float
        Nor is one fainter than this (colour distance).
    max_gap_mm : float
        Gaps in the run up to this long are bridged (an LED spot, a bubble).
    max_hidden_gap_mm : float
        A second run on the same line beyond a gap up to this long joins the first when
        both together are no longer than the needle: a needle crossing a tissue band is
        seen on both sides of it (a 5 mm band crossed at 20 degrees hides 5.3 mm).

    Returns
    -------
    BarFound or None
    """
    c = np.asarray(center_px, dtype=float)
    h = np.asarray(heading_px, dtype=float)
    h = h / max(float(np.hypot(*h)), 1e-12)
    base = math.atan2(h[1], h[0])
    w = float(needle_width_mm) * float(px_per_mm)
    reach = 0.5 * float(needle_length_mm) + 1.0

    def grid(step_o, step_a, step_t, span_o, span_a, centre_o=0.0, centre_a=0.0):
        offsets = centre_o + np.arange(-span_o, span_o + 1e-9, step_o)
        angles = np.radians(centre_a + np.arange(-span_a, span_a + 1e-9, step_a))
        along = np.arange(-reach, reach + 1e-9, step_t)
        pts, normals, _, _ = _lines(c, base, offsets, angles, along, float(px_per_mm))
        return offsets, angles, along, _bar_scores(image, pts, normals, w)

    offsets, angles, _, coarse = grid(*_COARSE, float(max_offset_mm), float(max_angle_deg))
    background = float(np.median(coarse))
    line_score = coarse.sum(axis=-1)
    io, ia = np.unravel_index(int(np.argmax(line_score)), line_score.shape)
    offsets, angles, along, fine = grid(*_FINE, *_FINE_SPAN, centre_o=float(offsets[io]), centre_a=math.degrees(float(angles[ia])))
    line_score = fine.sum(axis=-1)
    io, ia = np.unravel_index(int(np.argmax(line_score)), line_score.shape)
    b = fine[io, ia]
    level = float(np.percentile(b, 90))
    threshold = max(0.5 * level, float(min_contrast), _MIN_SIGNAL_RATIO * background)
    good = b >= threshold
    run = _longest_run(good, int(round(max_gap_mm / _FINE[2])))
    if run is None:
        return None
    lo, hi = run
    if (along[hi] - along[lo]) < float(min_length_mm):
        return None
    lo, hi = _across_a_gap(good, lo, hi, along, float(needle_length_mm), float(max_hidden_gap_mm), int(round(max_gap_mm / _FINE[2])))
    phi = base + float(angles[ia])
    u = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-u[1], u[0]])
    p0 = c + float(offsets[io]) * float(px_per_mm) * n
    seen = along[lo : hi + 1][good[lo : hi + 1]]
    p0 = p0 + _bar_middle(image, p0, u, n, seen, float(px_per_mm), w) * n
    ends = np.stack([p0 + along[lo] * float(px_per_mm) * u, p0 + along[hi] * float(px_per_mm) * u])
    ends, _ = trace_ends(image, ends, float(px_per_mm), float(needle_width_mm), float(needle_length_mm))
    if float((ends[1] - ends[0]) @ h) < 0:
        ends = ends[::-1].copy()
    ends = extend_tip(image, ends, 1, float(px_per_mm), float(needle_width_mm), float(needle_length_mm))
    contrast = float(np.median(b[lo : hi + 1]))
    return BarFound(ends_px=ends, length_mm=float(np.hypot(*(ends[1] - ends[0]))) / float(px_per_mm), contrast=contrast, background=background)
