"""Follow the needle in the frame beyond where the network's mask stops.

The mask often stops short of a needle end that the frame shows plainly: where
the suture thread leaves the tail, across the ring light's reflected LED spots,
or wherever the network is unsure (the shipped model loses much of a needle
lying near the image's x axis). The fitted line is precise across the needle
(0.03-0.08 mm), so the rest of the needle lies on it: walking outward from a
visible end along the line, in ORIGINAL frame pixels, the bar goes on as long
as the axis looks like the needle's own axis just inside the end and differs
from the background beside it. Where it stops (a real end, the edge of tissue
that hides the rest, the needle fading under blood), the walk stops.

What is not the needle is told apart by its colour: the thread that leaves the
tail is dark, the needle's axis is its bright specular line; a tissue plate or
the background beside the needle looks like the background. Short gaps (an LED
spot, a bubble) are walked over. The traced needle is never longer than the
needle: when both walks together would make it longer, the end whose walk
matched the needle's colour less well gives way.

The decision what the new ends mean (the tip or the tail, a real end or an
occluded one) stays with the visibility bits and the end check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magsuture.localize.rescue.sampling import sample_colours

__all__ = ["TracedEnd", "trace_end", "trace_ends", "trace_taper", "extend_tip", "own_look_start", "cut_thread_tail"]

# The needle's own look is taken 1.5-5 mm inside the end, as in the end check.
_INSIDE_MM = (-5.0, -1.5)
# Across the fitted line: where the bar may lie (+-0.6 widths, 0.1 apart), and two
# side bands of background at 2.5-3.5 widths.
_ACROSS_WIDTHS = np.round(np.arange(-0.6, 0.61, 0.1), 2)
_SIDE_WIDTHS = np.array([-3.5, -2.5, 2.5, 3.5])
# The profile compared: +-0.3 widths about the bar's middle (inside the needle,
# whose edges lie at +-0.5). How many offsets the followed middle may move a step.
_HALF = 3
_DRIFT = 2
# Below this colour distance between axis and background the needle's own look
# is noise: no walk (0-441 scale; the bar in a clean scene is 40-120).
MIN_OWN_CONTRAST = 12.0


@dataclass(frozen=True)
class TracedEnd:
    """One end after the walk along the needle's line.

    Attributes
    ----------
    end_px : numpy.ndarray, shape (2,)
        The end, frame pixels (the visible end itself when nothing was found beyond it).
    extension_mm : float
        How far the end moved outward.
    mismatch : float
        Mean colour distance of the walked axis samples from the needle's own axis
        colour, in units of the needle's contrast (0: the same look; nan: no walk).
    """

    end_px: np.ndarray
    extension_mm: float
    mismatch: float


def _walk(needle_like: np.ndarray, *, max_gap: int, min_run: int) -> int:
    """Index of the last sample of the bar walked from sample 0, or -1.

    Runs of needle-like samples are followed across gaps of at most ``max_gap``
    samples; the run touching the start counts whatever its length, a run
    beyond a gap only when at least ``min_run`` samples long (else the walk ends).
    """
    last, i, n = -1, 0, len(needle_like)
    while i < n:
        if not needle_like[i]:
            if i - last - 1 >= max_gap:
                break
            i += 1
            continue
        j = i
        while j + 1 < n and needle_like[j + 1]:
            j += 1
        if i > last + 1 and j - i + 1 < min_run:
            break
        last, i = j, j + 1
    return last


def _bar_beyond(
    img: np.ndarray,
    e: np.ndarray,
    d: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    step_mm: float,
    t_out: np.ndarray,
    min_contrast: float,
    max_mismatch: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Contrast and profile mismatch (both in units of the needle's own contrast) at ``t_out`` mm
    beyond the end ``e`` along the unit direction ``d``; None where the needle's own look is noise."""
    n = np.array([-d[1], d[0]])
    w = needle_width_mm * px_per_mm
    t_in = np.arange(*_INSIDE_MM, step_mm)
    t = np.concatenate([t_in, t_out]) * px_per_mm
    s = np.concatenate([_ACROSS_WIDTHS, _SIDE_WIDTHS]) * w
    colours = sample_colours(img, e + t[:, None, None] * d + s[None, :, None] * n).reshape(len(t), len(s), -1)
    n_in, n_across = len(t_in), len(_ACROSS_WIDTHS)
    side = np.median(colours[:, n_across:], axis=1)  # (steps, C)
    # The needle's own across-profile just inside the end, and where its middle lies
    # across the fitted line (the line may be off by a fraction of the width).
    profile = np.median(colours[:n_in, :n_across], axis=0)  # (offsets, C)
    own_side = np.median(side[:n_in], axis=0)
    distinct = np.linalg.norm(profile - own_side, axis=1)
    bar = np.flatnonzero(distinct >= 0.5 * distinct.max())
    centre = int(np.clip(round(float(bar.mean())), _HALF, n_across - 1 - _HALF))
    own_profile = profile[centre - _HALF : centre + _HALF + 1]
    own = float(np.mean(distinct[centre - _HALF : centre + _HALF + 1]))
    if own < MIN_OWN_CONTRAST:
        return None
    out, out_side = colours[n_in:, :n_across], side[n_in:]
    # Every step's profile mismatch and contrast about every possible middle, at once:
    # windows (steps, middles, C, 2*_HALF+1) of the across-samples.
    win = np.lib.stride_tricks.sliding_window_view(out, 2 * _HALF + 1, axis=1)
    miss_all = np.linalg.norm(win - own_profile.T[None, None], axis=2).mean(axis=-1) / own  # (steps, middles)
    contrast_all = np.linalg.norm(win - out_side[:, None, :, None], axis=2).mean(axis=-1) / own
    contrast = np.empty(len(t_out))
    mismatch = np.empty(len(t_out))
    middle = centre - _HALF  # index into the middles axis
    top = n_across - 2 * _HALF - 1
    for k in range(len(t_out)):
        # The whole profile, not the axis alone, must match: a thread is narrower than the
        # needle, and where its dark line blends with the background it matches the
        # colour of a grey needle's axis but not its width. The followed line may move
        # by 0.2 widths a step (a line tilted by a degree is 0.3 mm off after 15 mm).
        lo, hi = max(middle - _DRIFT, 0), min(middle + _DRIFT, top)
        j = lo + int(np.argmin(miss_all[k, lo : hi + 1]))
        mismatch[k], contrast[k] = miss_all[k, j], contrast_all[k, j]
        if contrast[k] >= min_contrast and mismatch[k] <= max_mismatch:
            middle = j
    return contrast, mismatch


def trace_end(
    image: np.ndarray,
    end_px: np.ndarray,
    outward_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    *,
    max_extension_mm: float,
    step_mm: float = 0.25,
    max_gap_mm: float = 1.0,
    min_contrast: float = 0.5,
    max_mismatch: float = 0.5,
    min_run_mm: float = 0.75,
) -> TracedEnd:
    """Walk outward from one visible end while the frame shows the needle's bar.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
        The original frame.
    end_px : array_like, shape (2,)
        The visible end ``(u, v)``, frame pixels.
    outward_px : array_like, shape (2,)
        Direction out of the needle at this end (frame pixels; normalised here).
    px_per_mm : float
        Frame pixels per millimetre at the dish.
    needle_width_mm : float
        The needle's diameter.
    max_extension_mm : float
        The walk goes no further (what is left of the needle's length).
    step_mm : float
        Spacing of the samples along the line.
    max_gap_mm : float
        A stretch up to this long that does not look like the needle is walked over.
    min_contrast : float
        A sample is the needle's where its axis differs from the background beside it
        by at least this fraction of the needle's own contrast ...
    max_mismatch : float
        ... and its axis colour lies within this fraction of that contrast of the
        needle's own axis colour.
    min_run_mm : float
        Beyond a gap, the bar must go on at least this long to count (the first
        millimetre of a thread leaving the tail in line is as dark as a shadowed
        needle; a needle goes on).

    Returns
    -------
    TracedEnd
    """
    img = image if image.ndim == 3 else image[:, :, None]
    e = np.asarray(end_px, dtype=float)
    d = np.asarray(outward_px, dtype=float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    nothing = TracedEnd(end_px=e.copy(), extension_mm=0.0, mismatch=float("nan"))
    if max_extension_mm < step_mm:
        return nothing
    t_out = np.arange(step_mm, float(max_extension_mm) + 1e-9, step_mm)
    measured = _bar_beyond(img, e, d, float(px_per_mm), float(needle_width_mm), step_mm, t_out, min_contrast, max_mismatch)
    if measured is None:
        return nothing
    contrast, mismatch = measured
    needle_like = (contrast >= min_contrast) & (mismatch <= max_mismatch)
    last = _walk(needle_like, max_gap=int(round(max_gap_mm / step_mm)), min_run=int(round(min_run_mm / step_mm)))
    if last < 0:
        return nothing
    ext = float(t_out[last])
    walked = mismatch[: last + 1][needle_like[: last + 1]]
    return TracedEnd(end_px=e + ext * float(px_per_mm) * d, extension_mm=ext, mismatch=float(np.mean(walked)))


def trace_ends(
    image: np.ndarray,
    ends_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    needle_length_mm: float,
    *,
    length_slack_mm: float = 0.5,
    **walk: float,
) -> tuple[np.ndarray, tuple[TracedEnd, TracedEnd]]:
    """Extend both visible ends along their line as far as the frame shows the needle.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
    ends_px : array_like, shape (2, 2)
        The two visible ends, frame pixels, in any order.
    px_per_mm, needle_width_mm : float
    needle_length_mm : float
        The traced needle is at most this long plus ``length_slack_mm``.
    **walk
        Options of :func:`trace_end` (``step_mm``, ``max_gap_mm``, ``min_contrast``, ``max_mismatch``).

    Returns
    -------
    ends_px : numpy.ndarray, shape (2, 2)
        The extended ends, in the order given.
    traced : (TracedEnd, TracedEnd)
    """
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2)
    axis = ends[1] - ends[0]
    seen_mm = float(np.hypot(*axis)) / float(px_per_mm)
    room = max(float(needle_length_mm) + float(length_slack_mm) - seen_mm, 0.0)
    a = trace_end(image, ends[0], -axis, px_per_mm, needle_width_mm, max_extension_mm=room, **walk)
    b = trace_end(image, ends[1], axis, px_per_mm, needle_width_mm, max_extension_mm=room, **walk)
    if a.extension_mm + b.extension_mm > room:
        # Longer than the needle: one walk went on along something else. The walk
        # that looked less like the needle keeps only what the other leaves.
        worse_is_a = a.mismatch > b.mismatch
        keep, give = (b, a) if worse_is_a else (a, b)
        left = max(room - keep.extension_mm, 0.0)
        direction = (-axis if worse_is_a else axis) / max(float(np.hypot(*axis)), 1e-12)
        origin = ends[0] if worse_is_a else ends[1]
        give = TracedEnd(end_px=origin + left * float(px_per_mm) * direction, extension_mm=left, mismatch=give.mismatch)
        a, b = (give, keep) if worse_is_a else (keep, give)
    return np.stack([a.end_px, b.end_px]), (a, b)


def trace_taper(
    image: np.ndarray,
    end_px: np.ndarray,
    outward_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    *,
    max_mm: float = 2.5,
    min_contrast: float = 0.35,
    step_mm: float = 0.25,
) -> float:
    """How far the bevelled tip goes on beyond where the needle's full profile stops (mm).

    The bevel narrows the needle to its point over 1.2-2.2 mm, so the profile walk of
    :func:`trace_end` stops at its heel. Along the axis alone (the best of +-0.2 widths)
    the point still differs from the background beside it (1.5 widths off): the walk
    goes on while that contrast is at least ``min_contrast`` of the needle's own, and
    counts only when it ends within ``max_mm`` (a thread or a shadow goes on; a point
    does not). Used at the end known to be the tip.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
    end_px, outward_px : array_like, shape (2,)
        The traced tip end and the direction out of the needle there (frame pixels).
    px_per_mm, needle_width_mm : float
    max_mm, min_contrast, step_mm : float

    Returns
    -------
    float
        The extension, 0 when there is no taper to follow.
    """
    img = image if image.ndim == 3 else image[:, :, None]
    e = np.asarray(end_px, dtype=float)
    d = np.asarray(outward_px, dtype=float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    n = np.array([-d[1], d[0]])
    w = float(needle_width_mm) * float(px_per_mm)
    t_in = np.arange(*_INSIDE_MM, step_mm)
    t_out = np.arange(step_mm, float(max_mm) + step_mm + 1e-9, step_mm)
    t = np.concatenate([t_in, t_out]) * float(px_per_mm)
    s = np.array([-0.2, 0.0, 0.2, -1.5, 1.5]) * w
    colours = sample_colours(img, e + t[:, None, None] * d + s[None, :, None] * n).reshape(len(t), len(s), -1)
    side = 0.5 * (colours[:, 3] + colours[:, 4])
    contrast = np.linalg.norm(colours[:, :3] - side[:, None], axis=2).max(axis=1)
    own = float(np.median(contrast[: len(t_in)]))
    if own < MIN_OWN_CONTRAST:
        return 0.0
    beyond = contrast[len(t_in) :] / own
    below = np.flatnonzero(beyond < min_contrast)
    if not len(below) or t_out[below[0]] > max_mm + 1e-9:
        return 0.0  # goes on past a bevel's length: not a point
    return float(t_out[below[0] - 1]) if below[0] > 0 else 0.0


def extend_tip(
    image: np.ndarray,
    ends_px: np.ndarray,
    tip_index: int,
    px_per_mm: float,
    needle_width_mm: float,
    needle_length_mm: float,
    *,
    length_slack_mm: float = 0.5,
) -> np.ndarray:
    """``ends_px`` (2, 2) with the end ``tip_index`` moved out along :func:`trace_taper`'s bevel.

    Never beyond the needle's length plus ``length_slack_mm``.
    """
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2).copy()
    tip, other = ends[tip_index], ends[1 - tip_index]
    out = tip - other
    seen_mm = float(np.hypot(*out)) / float(px_per_mm)
    room = float(needle_length_mm) + float(length_slack_mm) - seen_mm
    if room <= 0.0:
        return ends
    ext = min(trace_taper(image, tip, out, px_per_mm, needle_width_mm), room)
    ends[tip_index] = tip + ext * float(px_per_mm) * out / max(float(np.hypot(*out)), 1e-12)
    return ends


# A thread is cut from the tail only where the axis has looked like the needle's middle
# for this long (a speck of light on the thread is no needle).
_OWN_LOOK_STEADY_MM = 0.5
# The background beside the axis when judging the needle's own look, in needle widths.
OWN_LOOK_SIDES_WIDTHS = (-1.5, 1.5)
# A mask's tail is cut only where the needle stands out this much from the background: under a
# film of blood (contrast 20-30) the needle's colour varies along it by as much as it differs,
# and a cut there measured 0.3-12 mm off real tails (servo scene B seed 2). A dyed thread
# behind a plain needle: contrast ~110.
THREAD_CUT_MIN_CONTRAST = 3.0 * MIN_OWN_CONTRAST


def _own_look(axis: np.ndarray, sides: np.ndarray) -> tuple[np.ndarray, float]:
    """The needle's own axis colour (the median over the middle half) and its distance to the background."""
    quarter = len(axis) // 4
    own = np.median(axis[quarter : len(axis) - quarter], axis=0)
    background = np.median(np.asarray(sides, dtype=np.float32).reshape(-1, axis.shape[-1]), axis=0)
    return own, float(np.linalg.norm(own - background))


def own_look_start(axis: np.ndarray, sides: np.ndarray, step_mm: float, *, min_contrast: float = MIN_OWN_CONTRAST) -> int | None:
    """Where, walking in from the tail end, the axis starts to look like the needle's middle.

    Parameters
    ----------
    axis : numpy.ndarray, shape (N, C)
        Colours on the axis, sampled ``step_mm`` apart from the tail end inward.
    sides : numpy.ndarray, shape (N, M, C)
        Colours of the background beside each axis sample.
    step_mm : float
    min_contrast : float
        Below this colour distance between the needle's own axis colour and the
        background the look is too faint to tell anything apart by.

    Returns
    -------
    int or None
        The first index from which the axis stays within half the needle's contrast of the
        needle's own axis colour (the median over the middle half) for 0.5 mm; None when the
        samples are too few, the needle's own look is too faint (contrast below
        ``min_contrast``), or nowhere steady.
    """
    axis = np.asarray(axis, dtype=np.float32)
    if len(axis) < 8:
        return None
    own, contrast = _own_look(axis, sides)
    if contrast < float(min_contrast):
        return None
    like = np.linalg.norm(axis - own, axis=1) <= 0.5 * contrast
    k = max(1, int(round(_OWN_LOOK_STEADY_MM / float(step_mm))))
    steady = np.flatnonzero(np.convolve(like.astype(float), np.ones(k), mode="valid") >= k)
    return int(steady[0]) if len(steady) else None


def cut_thread_tail(
    image: np.ndarray,
    ends_px: np.ndarray,
    tail_index: int,
    px_per_mm: float,
    needle_width_mm: float,
    *,
    step_mm: float = 0.1,
) -> tuple[np.ndarray, float]:
    """Move the tail end in to where the axis looks like the needle's middle.

    The suture thread leaves the needle's tail in line with it, and a mask (or a bar
    test, which asks only that a line differ from the background) often goes on along
    it: the view is then longer at the tail by a piece of thread. The thread's colour
    is not the needle's, whose axis is its specular line. The tip end is left alone:
    no thread leaves it, and its bevel looks unlike the middle. Nothing is cut where the
    needle is faint (its contrast to the background below
    :data:`THREAD_CUT_MIN_CONTRAST`), nor a piece whose median colour lies within half
    that contrast of the needle's own, nor one lighter than the needle's axis (the
    axis is the needle's specular line: a lighter piece is a highlight on it; dyed
    threads are darker), nor one as wide as the needle (its own body, lit or filmed
    differently there: under blood the needle's look changes along it).

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
    ends_px : array_like, shape (2, 2)
        The visible ends, frame pixels.
    tail_index : int
        Which of them is the tail (0 or 1).
    px_per_mm, needle_width_mm : float
    step_mm : float
        Sampling step along the axis.

    Returns
    -------
    ends_px : numpy.ndarray, shape (2, 2)
        In the order given, the tail moved inward (or unchanged).
    cut_mm : float
        How far the tail moved.
    """
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2).copy()
    tail, tip = ends[tail_index], ends[1 - tail_index]
    length_px = float(np.hypot(*(tip - tail)))
    k = float(px_per_mm)
    if length_px < 1e-9:
        return ends, 0.0
    u = (tip - tail) / length_px
    n = np.array([-u[1], u[0]])
    t = np.arange(0.0, length_px / k + 1e-9, float(step_mm))
    across = np.array((0.0,) + OWN_LOOK_SIDES_WIDTHS) * float(needle_width_mm) * k
    pts = tail + (t[:, None, None] * k) * u + across[None, :, None] * n
    col = sample_colours(image, pts).astype(np.float32).reshape(len(t), len(across), -1)
    axis, sides = col[:, 0], col[:, 1:]
    j = own_look_start(axis, sides, float(step_mm), min_contrast=THREAD_CUT_MIN_CONTRAST)
    if not j:
        return ends, 0.0
    # The piece cut must look unlike the needle as a whole, not only sample by sample.
    own, contrast = _own_look(axis, sides)
    piece = np.median(axis[:j], axis=0)
    if float(np.linalg.norm(piece - own)) <= 0.5 * contrast:
        return ends, 0.0
    if float(piece.mean()) >= float(own.mean()):
        # Lighter than the needle's specular axis: a highlight on the needle (or an undyed thread,
        # which looks like the steel and is not told apart here).
        return ends, 0.0
    if not _narrower_than_the_needle(image, tail, u, n, t[:j], k, float(needle_width_mm)):
        return ends, 0.0  # needle-wide: the needle's own body, lit or filmed differently there
    ends[tail_index] = tail + float(t[j]) * k * u
    return ends, float(t[j])


# Across the piece to be cut: where a thread would lie (its middle may be off the fitted axis by a
# few tenths of a needle width) and where only the needle reaches (its edge is at +-0.5 widths).
_PIECE_CORE_WIDTHS = (0.0, -0.3, 0.3)
_PIECE_EDGE_WIDTHS = (-0.45, 0.45)
# A piece is narrower than the needle when on one side, at the needle's edge, it differs from the
# background by at most this fraction of how much its core does.
_NARROW_EDGE_FRACTION = 0.3


def _narrower_than_the_needle(image: np.ndarray, tail: np.ndarray, u: np.ndarray, n: np.ndarray, t: np.ndarray,
                              px_per_mm: float, needle_width_mm: float) -> bool:
    """Whether the piece ``tail + t u`` (t in mm) is a line narrower than the needle (a thread).

    Threads are 0.2-0.45 mm wide against the needle's 0.72 mm: near the needle's edge, on at
    least one side, a thread's piece shows the background, while the needle's own body (dark
    under a film of blood, say) still differs from it there on both sides.
    """
    offsets = np.array(_PIECE_CORE_WIDTHS + _PIECE_EDGE_WIDTHS + OWN_LOOK_SIDES_WIDTHS) * needle_width_mm * px_per_mm
    pts = tail + (np.asarray(t)[:, None, None] * px_per_mm) * u + offsets[None, :, None] * n
    col = np.median(sample_colours(image, pts).astype(np.float32).reshape(len(t), len(offsets), -1), axis=0)
    background = col[-len(OWN_LOOK_SIDES_WIDTHS):].mean(axis=0)
    off = np.linalg.norm(col - background, axis=1)
    core = float(off[: len(_PIECE_CORE_WIDTHS)].max())
    edge = float(off[len(_PIECE_CORE_WIDTHS) : len(_PIECE_CORE_WIDTHS) + len(_PIECE_EDGE_WIDTHS)].min())
    return edge <= _NARROW_EDGE_FRACTION * core
