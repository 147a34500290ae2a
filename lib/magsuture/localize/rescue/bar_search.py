"""Find the needle in the frame itself, near where it is expected, when the network saw little or nothing.

In a closed loop the localizer is told where the needle should be (the path's
start pose, then the dipole model's prediction). When the network marks no
pixel there, or less than half the needle, the needle is often still plain in
the frame: the shipped model has scenes in which it misses a needle lying near
the image's x axis, or under a film of blood that leaves the bar visible. This
module looks for the bar directly, in ORIGINAL frame pixels, along lines close
to the expected axis.

A line scores where it runs along something needle-wide that differs from the
background on BOTH sides: the axis and two points 0.3 widths off it (inside
the needle, whose edges lie at 0.5) against two points 1.5 widths off (the
background beside it). A step edge (a tissue plate's cut edge, the dish wall)
differs on one side only; a thread is narrower than the needle, so its points
0.3 widths off are background. The best of a coarse grid of lines is refined,
the longest run of needle-like samples on it is the visible needle, and
:func:`~magsuture.localize.rescue.end_trace.trace_ends` extends it to where the bar
stops. A run shorter than ``min_length_mm`` or not clearly above the frame's
background level is no needle.

Under a heavier film of blood not even the bar shows: the needle's body looks
like the blood around it, and only its specular crest is left, a bright line a
fraction of the needle's width (:func:`search_line`). A thread is a thin line
too, so a line is taken only when it is bright (a dark thread is not the
crest), straight over half the needle or more, ends within the searched reach
and has nothing in line beyond its ends.

This is not in the paper, and it is used only with an expectation: without a
prior the whole dish would have to be searched, and look-alikes abound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.localize.rescue.end_trace import OWN_LOOK_SIDES_WIDTHS, extend_tip, own_look_start, trace_ends
from magsuture.localize.rescue.sampling import sample_colours

__all__ = ["BarFound", "search_bar", "search_line"]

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
    thin : bool
        Found as a thin line (:func:`search_line`: the needle under blood), not a bar.
    """

    ends_px: np.ndarray
    length_mm: float
    contrast: float
    background: float
    thin: bool = False


def _bar_scores(image: np.ndarray, points: np.ndarray, normals: np.ndarray, width_px: float, step_mm: float = 0.0) -> np.ndarray:
    """Needle-likeness at ``points`` (..., 2) across unit ``normals`` (..., 2) -> (...) (``step_mm`` unused)."""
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


# A thin line: the needle under a film of blood shows only its specular crest. The axis
# against two points 0.8 widths off (just outside the needle), colours averaged along the
# line over _LINE_SMOOTH_MM first (the crest is faint: noise must not make or break it).
_LINE_ACROSS = np.array([0.0, -0.8, 0.8])
_LINE_SMOOTH_MM = 2.0
# A sample counts toward its line's score up to this many times the least contrast (LED
# spots crossing a line score ten times a faint crest).
_LINE_CAP = 4.0
# A sample is on the thin line where its score is at least this fraction of the line's 90th
# percentile (LocalizerConfig.bar_search_line_fraction).
DEFAULT_LINE_FRACTION = 0.25
# A thin line longer than the needle by more than this runs on beyond it: not the needle;
# nor one with another line (1.5 mm or more) in line within _LINE_RUNS_ON_MM beyond an end.
# The line is searched this much beyond the needle's half-length either way.
LINE_LONG_SLACK_MM = 1.5
_LINE_RUNS_ON_MM = 3.0
_LINE_EXTRA_REACH_MM = 5.0
# A part of a faint crest beyond a gap joins it from this long (blood's texture makes specks).
_LINE_MIN_PIECE_MM = 3.0
# Beyond the crest's tip end the bevel (the needle's point) is followed for at most this long.
_LINE_BEVEL_MM = 2.5
# A bright spot beside the line: this much brighter (0-255 grey) than along most of it, over at most
# _SPOT_MAX_MM of the line.
_SPOT_BRIGHTER = 40.0
_SPOT_MAX_MM = 2.5


def _line_scores(image: np.ndarray, points: np.ndarray, normals: np.ndarray, width_px: float, step_mm: float) -> np.ndarray:
    """Thin-line-likeness at ``points`` (..., T, 2) across unit ``normals`` -> (..., T).

    The axis must differ from the background on both sides, which must look alike; the
    score is negative where the axis is darker than they are.
    """
    across = _LINE_ACROSS * width_px
    pts = points[..., None, :] + across[:, None] * normals[..., None, :]
    shape = pts.shape[:-2]
    col = sample_colours(image, pts).astype(np.float32).reshape(shape + (len(_LINE_ACROSS), -1))
    k = max(1, int(round(_LINE_SMOOTH_MM / step_mm)))
    if k > 1:
        c = np.cumsum(np.pad(col, [(0, 0)] * (col.ndim - 3) + [(1, 0), (0, 0), (0, 0)]), axis=-3)
        t = col.shape[-3]
        lo = np.clip(np.arange(t) - k // 2, 0, t)
        hi = np.clip(lo + k, 0, t)
        col = (np.take(c, hi, axis=-3) - np.take(c, lo, axis=-3)) / (hi - lo)[:, None, None]
    a, s1, s2 = col[..., 0, :], col[..., 1, :], col[..., 2, :]
    d = np.minimum(np.linalg.norm(a - s1, axis=-1), np.linalg.norm(a - s2, axis=-1))
    score = np.maximum(d - 0.5 * np.linalg.norm(s1 - s2, axis=-1), 0.0)
    # Signed: + where the axis is lighter than the blood beside it (the crest is a highlight), - darker.
    return np.where(a.sum(axis=-1) > 0.5 * (s1.sum(axis=-1) + s2.sum(axis=-1)), score, -score)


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


def _own_look_span(image: np.ndarray, p0: np.ndarray, u: np.ndarray, n: np.ndarray, along: np.ndarray, lo: int, hi: int,
                   px_per_mm: float, width_px: float, *, tail_first: bool) -> tuple[int, int]:
    """The run ``lo..hi`` cut back at its tail end to where its axis looks like the needle's middle.

    The bar test asks only that the line differ from the background: a thread as wide as
    the needle's interior, leaving the tail in line, passes it, and the run goes on along
    it (a black thread behind a light steel needle). The run's tail end (the first sample
    when ``tail_first``, else the last) is moved inward as
    :func:`~magsuture.localize.rescue.end_trace.own_look_start` finds; the tip end is left alone.
    The trace then goes on from there only as far as the bar still looks like the needle.
    """
    t = along[lo : hi + 1]
    if len(t) < 2:
        return lo, hi
    across = np.array((0.0,) + OWN_LOOK_SIDES_WIDTHS) * width_px
    pts = p0 + (t[:, None, None] * px_per_mm) * u + across[None, :, None] * n
    col = sample_colours(image, pts).astype(np.float32).reshape(len(t), len(across), -1)
    if not tail_first:
        col = col[::-1]
    j = own_look_start(col[:, 0], col[:, 1:], float(t[1] - t[0]))
    if j is None:
        return lo, hi
    return (lo + j, hi) if tail_first else (lo, hi - j)


def _across_a_gap(runs: list[tuple[int, int]], lo: int, hi: int, along: np.ndarray, needle_length_mm: float, max_gap_mm: float,
                  min_piece_mm: float = 1.5) -> tuple[int, int]:
    """The run ``lo..hi`` joined with ``runs`` beyond gaps up to ``max_gap_mm`` while the whole fits the needle.

    A joined run must itself be at least ``min_piece_mm`` long (a speck of texture does not join).
    """
    step = float(along[1] - along[0]) if len(along) > 1 else 1.0
    limit = needle_length_mm + 0.5
    for direction in (-1, 1):
        while True:
            beyond = [r for r in runs if (r[1] < lo if direction < 0 else r[0] > hi)]
            if not beyond:
                break
            r = max(beyond, key=lambda q: q[1]) if direction < 0 else min(beyond, key=lambda q: q[0])
            gap = ((lo - r[1]) if direction < 0 else (r[0] - hi)) * step
            new_lo, new_hi = (r[0], hi) if direction < 0 else (lo, r[1])
            if gap > max_gap_mm or (r[1] - r[0]) * step < min_piece_mm or (along[new_hi] - along[new_lo]) > limit:
                break
            lo, hi = new_lo, new_hi
    return lo, hi


def _runs(good: np.ndarray, max_gap: int, passable: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Every run of ``good`` samples bridging gaps of at most ``max_gap``, as (first, last) indices.

    With ``passable`` (a superset of ``good``: samples where the line is hidden, not absent)
    runs connect through passable samples, and begin and end on good ones.
    """
    connect = good if passable is None else (good | passable)
    idx = np.flatnonzero(connect)
    if not len(idx):
        return []
    runs, start = [], idx[0]
    for prev, cur in zip(idx[:-1], idx[1:]):
        if cur - prev - 1 > max_gap:
            runs.append((int(start), int(prev)))
            start = cur
    runs.append((int(start), int(idx[-1])))
    if passable is None:
        return runs
    trimmed = []
    for a, b in runs:
        inside = np.flatnonzero(good[a : b + 1])
        if len(inside):
            trimmed.append((a + int(inside[0]), a + int(inside[-1])))
    return trimmed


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
    thin_line: bool = True,
    min_line_length_mm: float = 12.0,
    min_line_contrast: float = 5.0,
    max_line_gap_mm: float = 2.0,
    line_fraction: float = DEFAULT_LINE_FRACTION,
    tip_ahead: bool = True,
) -> BarFound | None:
    """Look for the needle's bar on lines near the expected axis, then for its thin line.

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
    thin_line : bool
        When no bar is found, look for the needle's thin line (:func:`search_line`).
    min_line_length_mm, min_line_contrast, max_line_gap_mm, line_fraction : float
        Its :func:`search_line` limits.
    tip_ahead : bool
        The needle's tip lies ahead along ``heading_px`` (False: the heading is turned
        from the needle's own). The thread is cut from the end behind, the bevel
        followed at the end ahead; the ends are ordered along the heading either way.

    Returns
    -------
    BarFound or None
    """
    c, h, base, w = _frame_axis(center_px, heading_px, px_per_mm, needle_width_mm)
    reach = 0.5 * float(needle_length_mm) + 1.0
    found = _best_line(image, c, base, w, px_per_mm, reach, max_offset_mm, max_angle_deg, _bar_scores)
    if found is not None:
        p0, u, n, along, b, background = found
        threshold = max(0.5 * float(np.percentile(b, 90)), float(min_contrast), _MIN_SIGNAL_RATIO * background)
        good = b >= threshold
        runs = _runs(good, int(round(max_gap_mm / _FINE[2])))
        run = max(runs, key=lambda r: r[1] - r[0]) if runs else None
        if run is not None and (along[run[1]] - along[run[0]]) >= float(min_length_mm):
            lo, hi = _across_a_gap(runs, run[0], run[1], along, float(needle_length_mm), float(max_hidden_gap_mm))
            seen = along[lo : hi + 1][good[lo : hi + 1]]
            p0 = p0 + _bar_middle(image, p0, u, n, seen, float(px_per_mm), w) * n
            lo, hi = _own_look_span(image, p0, u, n, along, lo, hi, float(px_per_mm), w, tail_first=(float(u @ h) >= 0) == tip_ahead)
            ends = np.stack([p0 + along[lo] * float(px_per_mm) * u, p0 + along[hi] * float(px_per_mm) * u])
            ends, _ = trace_ends(image, ends, float(px_per_mm), float(needle_width_mm), float(needle_length_mm))
            if float((ends[1] - ends[0]) @ h) < 0:
                ends = ends[::-1].copy()
            ends = extend_tip(image, ends, 1 if tip_ahead else 0, float(px_per_mm), float(needle_width_mm), float(needle_length_mm))
            contrast = float(np.median(b[lo : hi + 1]))
            return BarFound(ends_px=ends, length_mm=float(np.hypot(*(ends[1] - ends[0]))) / float(px_per_mm), contrast=contrast,
                            background=background)
    if not thin_line:
        return None
    return search_line(image, center_px, heading_px, px_per_mm, needle_width_mm, needle_length_mm, max_offset_mm=max_offset_mm,
                       max_angle_deg=max_angle_deg, min_length_mm=min_line_length_mm, min_contrast=min_line_contrast,
                       max_gap_mm=max_line_gap_mm, fraction=line_fraction, tip_ahead=tip_ahead)


def search_line(
    image: np.ndarray,
    center_px: np.ndarray,
    heading_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    needle_length_mm: float,
    *,
    max_offset_mm: float = 3.0,
    max_angle_deg: float = 8.0,
    min_length_mm: float = 12.0,
    min_contrast: float = 5.0,
    max_gap_mm: float = 2.0,
    max_hidden_gap_mm: float = 7.0,
    fraction: float = DEFAULT_LINE_FRACTION,
    tip_ahead: bool = True,
) -> BarFound | None:
    """Look for the needle's thin line near the expected axis: the needle under a film of blood.

    Under blood the needle's body looks like the blood around it and only its
    specular crest shows, a line far narrower than the needle, which
    :func:`search_bar` does not take for one. A thread is such a line too, so
    this asks more of it: it must be straight over at least ``min_length_mm``
    (half the needle) and end within the searched reach, with no other line in
    line with it near either end (a line that runs on beyond the needle's length is
    a thread or a fibre, not the needle). Gaps up to ``max_gap_mm`` are bridged (the
    ring light's reflected LED spots cross the line), and parts beyond wider gaps
    join while the whole fits the needle (the crest fades where the film
    thickens). The crest stops where the bevel begins; the point beyond, lit
    darker or lighter than the blood, is followed for up to 2.5 mm. The ends are
    where the line stops; they are not traced, as the trace compares the
    needle-wide profile.

    Parameters
    ----------
    image, center_px, heading_px, px_per_mm, needle_width_mm, needle_length_mm
        As :func:`search_bar`.
    max_offset_mm, max_angle_deg : float
        The searched lines, as :func:`search_bar`.
    min_length_mm : float
        A shorter line is no needle.
    min_contrast : float
        Nor one fainter than this (colour distance after averaging over 2 mm along it).
    max_gap_mm : float
        Gaps bridged (an LED spot).
    max_hidden_gap_mm : float
        Parts beyond wider gaps join while the whole fits the needle (the longest part
        must be half ``min_length_mm``), as in :func:`search_bar`.
    fraction : float
        A sample is on the line where its score is at least this fraction of the line's
        90th percentile (and at least ``min_contrast``).
    tip_ahead : bool
        Where the bevel is followed, as :func:`search_bar`.

    Returns
    -------
    BarFound or None
    """
    c, h, base, w = _frame_axis(center_px, heading_px, px_per_mm, needle_width_mm)
    # Wider than the needle, so that a line running on past its length shows as one, and that a
    # needle a few millimetres off the expected place along its axis is seen to its ends.
    reach = 0.5 * float(needle_length_mm) + _LINE_EXTRA_REACH_MM
    found = _best_line(image, c, base, w, px_per_mm, reach, max_offset_mm, max_angle_deg, _line_scores,
                       cap=_LINE_CAP * float(min_contrast))
    if found is None:
        return None
    p0, u, n, along, signed, background = found
    b = np.maximum(signed, 0.0)  # the crest: lighter than the blood (a dark thread is not it)
    threshold = max(float(fraction) * float(np.percentile(b, 90)), float(min_contrast), _MIN_SIGNAL_RATIO * background)
    good = b >= threshold
    # Where a bright spot lies on the line (the ring light's reflection) the crest is hidden, not absent.
    spot = _bright_spots(image, p0, u, n, along, float(px_per_mm), w)
    bridge = int(round(max_gap_mm / _FINE[2]))
    runs = _runs(good, bridge, spot)
    if not runs:
        return None
    run = max(runs, key=lambda r: r[1] - r[0])
    if (along[run[1]] - along[run[0]]) < 0.5 * float(min_length_mm):
        return None
    # Parts beyond a wider gap (a thick patch of the film) join it while the whole fits the needle;
    # the whole must be long enough, and must not run on beyond its ends.
    lo, hi = _across_a_gap(runs, run[0], run[1], along, float(needle_length_mm), float(max_hidden_gap_mm), min_piece_mm=_LINE_MIN_PIECE_MM)
    if lo == 0 or hi == len(along) - 1:
        return None
    length = float(along[hi] - along[lo])
    if length < float(min_length_mm) or length > float(needle_length_mm) + LINE_LONG_SLACK_MM:
        return None
    step = float(along[1] - along[0])
    near = int(round(_LINE_RUNS_ON_MM / step))
    for r0, r1 in runs:
        beyond = (r1 < lo and lo - r1 <= near) or (r0 > hi and r0 - hi <= near)
        if beyond and (r1 - r0) * step >= 1.5:
            return None  # a line in line with it, too long to be the needle's: a thread, a fibre
    # The bevel beyond the crest's tip end is lit differently (darker or lighter): followed while the
    # line goes on, either way, for at most the bevel's length. Where the averaging mixes a light crest
    # with a dark point the two cancel: a gap up to the averaging's half-width is crossed.
    lit = np.abs(signed) >= threshold
    bevel, skip = int(round(_LINE_BEVEL_MM / step)), int(round(0.5 * _LINE_SMOOTH_MM / step))
    forward = (float(u @ h) >= 0) == tip_ahead  # the tip lies at the run's high end
    if forward:
        beyond = np.flatnonzero(lit[hi + 1 : min(len(along) - 1, hi + 1 + bevel)]) + hi + 1
    else:
        beyond = lo - 1 - np.flatnonzero(lit[max(1, lo - bevel) : lo][::-1])
    end = hi if forward else lo
    for k in beyond:
        if abs(int(k) - end) > skip + 1:
            break
        end = int(k)
    lo, hi = (lo, end) if forward else (end, hi)
    length = float(along[hi] - along[lo])
    ends = np.stack([p0 + along[lo] * float(px_per_mm) * u, p0 + along[hi] * float(px_per_mm) * u])
    if float((ends[1] - ends[0]) @ h) < 0:
        ends = ends[::-1].copy()
    return BarFound(ends_px=ends, length_mm=length, contrast=float(np.median(b[lo : hi + 1][good[lo : hi + 1]])), background=background,
                    thin=True)


def _bright_spots(image: np.ndarray, p0: np.ndarray, u: np.ndarray, n: np.ndarray, along: np.ndarray, px_per_mm: float,
                  width_px: float) -> np.ndarray:
    """Which samples of the line ``p0 + along u`` lie in or by a small bright spot (T,) bool.

    A spot is where the background just beside the line (0.8 widths off, either side)
    is far brighter than along most of the line, over at most :data:`_SPOT_MAX_MM` (a
    reflected LED; a tissue plate is wider, and is a gap of its own): the two sides no
    longer look alike, and the crest cannot be judged there, nor within the
    averaging's half-width of it.
    """
    sides = np.array([-0.8, 0.8]) * width_px
    pts = p0 + (along[:, None, None] * px_per_mm) * u + sides[None, :, None] * n
    col = sample_colours(image, pts).astype(np.float32).reshape(len(along), len(sides), -1)
    luminance = col.mean(axis=-1).max(axis=-1)  # a spot on either side spoils the comparison
    bright = luminance > float(np.median(luminance)) + _SPOT_BRIGHTER
    step = float(along[1] - along[0]) if len(along) > 1 else 1.0
    out = np.zeros(len(along), dtype=bool)
    pad = int(round(0.5 * _LINE_SMOOTH_MM / step))
    for a, b in _runs(bright, 0):
        if (b - a + 1) * step <= _SPOT_MAX_MM:
            out[max(0, a - pad) : b + pad + 1] = True
    return out


def _frame_axis(center_px, heading_px, px_per_mm: float, needle_width_mm: float):
    """The expected centre (2,), unit heading (2,), its image angle and the needle width, frame pixels."""
    c = np.asarray(center_px, dtype=float)
    h = np.asarray(heading_px, dtype=float)
    h = h / max(float(np.hypot(*h)), 1e-12)
    return c, h, math.atan2(h[1], h[0]), float(needle_width_mm) * float(px_per_mm)


def _best_line(image, c, base, w, px_per_mm, reach, max_offset_mm, max_angle_deg, scores, cap=np.inf):
    """The best line of a coarse grid about the expected axis, refined on a finer one.

    A line's score is the sum of its samples' scores, each at most ``cap`` (so that a few
    bright spots crossing a line do not outweigh a faint line's length).

    Scores may be signed; lines are judged by their magnitude.

    Returns ``(p0 (2,), u (2,), n (2,), along_mm (T,), scores (T,), background)`` of the best
    fine line ``p0 + along u`` (frame pixels; ``n`` its unit normal; its scores as ``scores``
    gave them), ``background`` the median magnitude of the coarse grid's; None when no line scores.
    """

    def grid(step_o, step_a, step_t, span_o, span_a, centre_o=0.0, centre_a=0.0):
        offsets = centre_o + np.arange(-span_o, span_o + 1e-9, step_o)
        angles = np.radians(centre_a + np.arange(-span_a, span_a + 1e-9, step_a))
        along = np.arange(-reach, reach + 1e-9, step_t)
        pts, normals, _, _ = _lines(c, base, offsets, angles, along, float(px_per_mm))
        return offsets, angles, along, scores(image, pts, normals, w, step_t)

    offsets, angles, _, coarse = grid(*_COARSE, float(max_offset_mm), float(max_angle_deg))
    coarse = np.abs(coarse)
    background = float(np.median(coarse))
    line_score = np.minimum(coarse, cap).sum(axis=-1)
    if not np.any(line_score > 0):
        return None
    io, ia = np.unravel_index(int(np.argmax(line_score)), line_score.shape)
    offsets, angles, along, fine = grid(*_FINE, *_FINE_SPAN, centre_o=float(offsets[io]), centre_a=math.degrees(float(angles[ia])))
    line_score = np.minimum(np.abs(fine), cap).sum(axis=-1)
    io, ia = np.unravel_index(int(np.argmax(line_score)), line_score.shape)
    phi = base + float(angles[ia])
    u = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-u[1], u[0]])
    return c + float(offsets[io]) * float(px_per_mm) * n, u, n, along, fine[io, ia], background
