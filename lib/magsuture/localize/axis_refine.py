"""Refit the needle's line on the bar the frame shows, before walking along it.

The line through the network's mask is fitted in network pixels (a 256 px input
spans a 1,000 px dish: four frame pixels to one). Over a short piece of mask, the
few millimetres left where the tip is inside tissue or the mask fades under
blood, its heading is off by 1-2 degrees, and 10 mm from the piece the line runs
a third of a needle width beside the needle's axis. The walk of
:mod:`magsuture.localize.end_trace` then compares the needle's profile with a
profile half off the needle and stops, mid-needle, or it follows the thread
that leaves the tail (thinner, and centred where the line has drifted to). The
frame itself says where the axis is: across the needle, at every millimetre of
the piece, the middle of what differs from the background beside it. A line
fitted to those middles, robustly, is the needle's axis to a few hundredths of
a millimetre; the ends are moved onto it (across only, not along).

Not in the paper. Nothing changes where the piece is too short or too faint to
fit a line on, or where the refit would turn the line by more than a mask's
error (the bar found is then something else beside the needle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.localize.sampling import sample_colours

__all__ = ["AxisRefit", "refine_axis"]

# Across the line, in needle widths: where the bar's middle is looked for (it may be half a width
# off at the far end of a piece) and the background beside it, both sides.
_ACROSS_WIDTHS = np.round(np.arange(-1.0, 1.0001, 0.05), 2)
_SIDE_WIDTHS = np.array([-3.0, -2.5, 2.5, 3.0])
# Samples along the piece every _STEP_MM, pooled (median) into blocks of _BLOCK_MM: one middle each.
_STEP_MM = 0.25
_BLOCK_MM = 0.5
# Left out at each end of the piece: the mask's end is rasterised, and the tip's bevel narrows.
_END_MARGIN_MM = 0.75
# At least this many middles over at least this much of the needle fix a line.
_MIN_BLOCKS = 6
_MIN_SPAN_MM = 3.0
# A block whose bar stands out from the background by less than this (0-441 colour distance) has no
# middle to find (under a film of blood the needle is a shade of the blood around it).
_MIN_CONTRAST = 12.0
# Middles further than this from the first fit (needle widths) are not the bar (an LED spot, a
# bubble's rim, the thread beside it); at most this much turn and shift is a mask's error.
_OUTLIER_WIDTHS = 0.15
_MAX_TURN_DEG = 5.0
_MAX_SHIFT_WIDTHS = 0.75


@dataclass(frozen=True)
class AxisRefit:
    """What the refit did.

    Attributes
    ----------
    turn_deg : float
        Angle from the given line to the refitted one, degrees (0 when not refitted).
    shift_mm : float
        Distance across the given line of the refitted line at the piece's middle, mm.
    n_middles : int
        Bar middles the refitted line rests on (0: not refitted).
    reason : str
        Why the line was kept (empty when refitted).
    """

    turn_deg: float
    shift_mm: float
    n_middles: int
    reason: str = ""

    @property
    def refitted(self) -> bool:
        return self.n_middles > 0


def _half_max_middle(profile: np.ndarray, level: float) -> float:
    """Midway between the outermost crossings of ``level`` on either side (needle widths, interpolated).

    Edges, not the set above the level: a needle's look varies across it (the specular line, the
    magnets inside), and which inner samples pass the level moves the set's mean by a tenth of a
    width along the needle; its edges against the background do not move.
    """
    above = np.flatnonzero(profile >= level)
    lo, hi = int(above[0]), int(above[-1])
    x = _ACROSS_WIDTHS

    def crossing(inside: int, outside: int) -> float:
        if outside < 0 or outside >= len(profile):
            return float(x[inside])
        a, b = float(profile[outside]), float(profile[inside])
        f = (level - a) / (b - a) if b > a else 1.0
        return float(x[outside] + f * (x[inside] - x[outside]))

    return 0.5 * (crossing(lo, lo - 1) + crossing(hi, hi + 1))


def _middles(image: np.ndarray, p0: np.ndarray, u: np.ndarray, n: np.ndarray, t_mm: np.ndarray, px_per_mm: float,
             width_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets across (frame px) of the bar's middle per block along ``p0 + t u``, and each block's contrast."""
    s = np.concatenate([_ACROSS_WIDTHS, _SIDE_WIDTHS]) * width_px
    pts = p0 + (t_mm[:, None, None] * px_per_mm) * u + s[None, :, None] * n
    col = sample_colours(image, pts).astype(np.float32).reshape(len(t_mm), len(s), -1)
    n_across = len(_ACROSS_WIDTHS)
    per_block = max(1, int(round(_BLOCK_MM / _STEP_MM)))
    n_blocks = len(t_mm) // per_block
    col = col[: n_blocks * per_block].reshape(n_blocks, per_block, len(s), -1)
    col = np.median(col, axis=1)  # (blocks, samples, C): a speck or an LED spot is one sample in four
    background = np.median(col[:, n_across:], axis=1)  # (blocks, C)
    distinct = np.linalg.norm(col[:, :n_across] - background[:, None], axis=2)  # (blocks, across)
    peak = distinct.max(axis=1)
    offsets = np.full(n_blocks, np.nan)
    for b in range(n_blocks):
        if peak[b] < _MIN_CONTRAST:
            continue
        # The middle of the needle's extent across the line: a grey needle differs most at its dark
        # edges and may not at its bright axis, so the half-maximum set, not the peak.
        offsets[b] = _half_max_middle(distinct[b], 0.5 * peak[b]) * width_px
    return offsets, peak


def _theil_sen(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Slope and intercept of the Theil-Sen line through ``(x, y)`` (median of pairwise slopes)."""
    i, j = np.triu_indices(len(x), k=1)
    dx = x[j] - x[i]
    ok = dx != 0
    slope = float(np.median((y[j] - y[i])[ok] / dx[ok]))
    return slope, float(np.median(y - slope * x))


def refine_axis(image: np.ndarray, ends_px: np.ndarray, px_per_mm: float, needle_width_mm: float) -> tuple[np.ndarray, AxisRefit]:
    """The visible ends moved onto the needle's axis as the frame shows it between them.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
        The original frame.
    ends_px : array_like, shape (2, 2)
        The visible ends, frame pixels, in any order.
    px_per_mm : float
        Frame pixels per millimetre at the dish.
    needle_width_mm : float
        The needle's diameter.

    Returns
    -------
    ends_px : numpy.ndarray, shape (2, 2)
        In the order given, each end moved across onto the refitted line (its place along
        the line kept), or the ends unchanged.
    refit : AxisRefit
    """
    img = image if image.ndim == 3 else image[:, :, None]
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2)
    k = float(px_per_mm)
    w = float(needle_width_mm) * k
    seen_mm = float(np.hypot(*(ends[1] - ends[0]))) / k
    if seen_mm - 2 * _END_MARGIN_MM < _MIN_SPAN_MM:
        return ends.copy(), AxisRefit(0.0, 0.0, 0, f"{seen_mm:.1f} mm seen: too short to fit a line on")
    u = (ends[1] - ends[0]) / (seen_mm * k)
    n = np.array([-u[1], u[0]])
    t_mm = np.arange(_END_MARGIN_MM, seen_mm - _END_MARGIN_MM + 1e-9, _STEP_MM)
    offsets, _ = _middles(img, ends[0], u, n, t_mm, k, w)
    per_block = max(1, int(round(_BLOCK_MM / _STEP_MM)))
    centres = t_mm[: len(offsets) * per_block].reshape(len(offsets), per_block).mean(axis=1) * k  # along, px
    good = np.isfinite(offsets)
    if good.sum() < _MIN_BLOCKS or np.ptp(centres[good]) < (_MIN_SPAN_MM - _BLOCK_MM) * k:
        return ends.copy(), AxisRefit(0.0, 0.0, 0, f"{int(good.sum())} bar middles found: too few to fit a line on")
    # Theil-Sen first (a speck on the needle or a bubble's rim beside it moves a middle or two by a
    # fifth of a width, and least squares would turn the line by a degree for them), then least
    # squares on the middles that lie on it.
    slope, shift = _theil_sen(centres[good], offsets[good])
    good = good & (np.abs(np.where(np.isfinite(offsets), offsets, np.inf) - (shift + slope * centres)) <= _OUTLIER_WIDTHS * w)
    if good.sum() < _MIN_BLOCKS:
        return ends.copy(), AxisRefit(0.0, 0.0, 0, f"{int(good.sum())} bar middles on one line: too few")
    slope, shift = np.polyfit(centres[good], offsets[good], 1)
    turn = math.degrees(math.atan(float(slope)))
    mid = 0.5 * seen_mm * k
    shift_mid = float(shift + slope * mid)
    if abs(turn) > _MAX_TURN_DEG or abs(shift_mid) > _MAX_SHIFT_WIDTHS * w:
        return ends.copy(), AxisRefit(0.0, 0.0, 0, f"the bar's middles turn the line {turn:.1f} deg and shift it "
                                                     f"{shift_mid / k:.2f} mm: not the needle's line")
    # Each end keeps its place along the line and moves across onto the refit.
    along = np.array([0.0, seen_mm * k])
    moved = ends[0] + along[:, None] * u + (shift + slope * along)[:, None] * n
    return moved, AxisRefit(turn, shift_mid / k, int(good.sum()))
