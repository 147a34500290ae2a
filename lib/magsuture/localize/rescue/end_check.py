"""Image evidence at the visible ends: does the needle really end there?

The network's mask often stops short of a needle end: where the suture thread
leaves the tail, under a film of blood, in a specular highlight. With both ends
called visible, the centre is then the midpoint of a segment that is too short,
off along the needle by half the shortfall. The frame itself, at full
resolution, tells a real end from a truncated one: beyond a real end the image
looks like the background beside the needle; beyond a truncated end the
needle's contrast goes on (the bar continues), or the image is saturated (a
highlight hides what is there). When exactly one end is doubtful, the centre is
placed from the other one and the known length (:func:`magsuture.localize.paper.correction.correct_pose`).

All sampling is along the fitted line in ORIGINAL frame pixels, a few
millimetres from the end, so the check costs a few hundred bilinear samples
per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magsuture.localize.rescue.sampling import sample_colours

__all__ = ["EndEvidence", "end_evidence", "doubtful_ends"]

# Where the needle's own contrast is measured (mm before the end) and where
# its continuation is looked for (mm beyond it). The inner band skips the last
# 1.5 mm, which the mask may already have lost; the outer band starts 0.75 mm
# out, past the rasterised end and the blur of the optics.
_INSIDE_MM = (-5.0, -1.5)
_OUTSIDE_MM = (0.75, 3.5)
_STEP_MM = 0.25
# Across the needle: the axis (+-0.2 widths) and two side bands at 2.5-3.5 widths.
_AXIS_WIDTHS = (-0.2, 0.0, 0.2)
_SIDE_WIDTHS = (-3.5, -2.5, 2.5, 3.5)
_SATURATED = 250


@dataclass(frozen=True)
class EndEvidence:
    """What the frame shows just beyond one visible end.

    Attributes
    ----------
    continuation : float
        Axis-vs-side contrast beyond the end over the needle's own axis-vs-side
        contrast before it: ~0 past a real end, ~1 where the bar goes on.
    saturated : float
        Fraction of the samples beyond the end with a channel at 250 or more (a highlight).
    contrast : float
        The needle's own contrast (colour distance, 0-441): how much the ratio can be trusted.
    """

    continuation: float
    saturated: float
    contrast: float


def end_evidence(image: np.ndarray, end_px: np.ndarray, outward_px: np.ndarray, px_per_mm: float, needle_width_mm: float) -> EndEvidence:
    """Measure whether the needle goes on beyond a visible end.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
        The original frame.
    end_px : array_like, shape (2,)
        The visible end ``(u, v)`` in frame pixels.
    outward_px : array_like, shape (2,)
        Direction pointing out of the needle at this end (frame pixels; normalised here).
    px_per_mm : float
        Frame pixels per millimetre at the dish.
    needle_width_mm : float
        The needle's diameter.

    Returns
    -------
    EndEvidence
    """
    img = image if image.ndim == 3 else image[:, :, None]
    d = np.asarray(outward_px, dtype=float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    n = np.array([-d[1], d[0]])
    e = np.asarray(end_px, dtype=float)
    w = float(needle_width_mm) * float(px_per_mm)

    # One bilinear lookup for every sample: rows are the positions along the line
    # (inside, then beyond the end), columns the offsets across it (axis, then sides).
    t_in = np.arange(*_INSIDE_MM, _STEP_MM)
    t_out = np.arange(*_OUTSIDE_MM, _STEP_MM)
    t = np.concatenate([t_in, t_out]) * float(px_per_mm)
    s = np.asarray(_AXIS_WIDTHS + _SIDE_WIDTHS) * w
    colours = sample_colours(img, e + t[:, None, None] * d + s[None, :, None] * n).reshape(len(t), len(s), -1)
    n_in, n_axis = len(t_in), len(_AXIS_WIDTHS)
    inside_axis, inside_side = colours[:n_in, :n_axis].reshape(-1, colours.shape[2]), colours[:n_in, n_axis:].reshape(-1, colours.shape[2])
    outside = colours[n_in:]
    outside_axis, outside_side = outside[:, :n_axis].reshape(-1, colours.shape[2]), outside[:, n_axis:].reshape(-1, colours.shape[2])
    # Medians: a bubble or a speck in one band must not decide.
    own = float(np.linalg.norm(np.median(inside_axis, axis=0) - np.median(inside_side, axis=0)))
    beyond = float(np.linalg.norm(np.median(outside_axis, axis=0) - np.median(outside_side, axis=0)))
    saturated = float(np.mean(outside.max(axis=2) >= _SATURATED))
    return EndEvidence(continuation=beyond / max(own, 1e-6), saturated=saturated, contrast=own)


def doubtful_ends(
    image: np.ndarray,
    ends_px: np.ndarray,
    px_per_mm: float,
    needle_width_mm: float,
    *,
    max_continuation: float = 0.4,
    max_saturated: float = 0.3,
) -> tuple[tuple[bool, bool], tuple[EndEvidence, EndEvidence]]:
    """Which of the two visible ends the frame does not confirm as the needle's end.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3) or (H, W)
    ends_px : array_like, shape (2, 2)
        The two visible ends, frame pixels, in any order.
    px_per_mm, needle_width_mm : float
    max_continuation : float
        An end whose :attr:`EndEvidence.continuation` exceeds it is doubtful (the bar goes on).
    max_saturated : float
        An end whose :attr:`EndEvidence.saturated` exceeds it is doubtful (a highlight hides it).

    Returns
    -------
    (doubtful_a, doubtful_b), (evidence_a, evidence_b)
    """
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2)
    axis = ends[1] - ends[0]
    ev_a = end_evidence(image, ends[0], -axis, px_per_mm, needle_width_mm)
    ev_b = end_evidence(image, ends[1], axis, px_per_mm, needle_width_mm)
    flags = tuple(ev.continuation > max_continuation or ev.saturated > max_saturated for ev in (ev_a, ev_b))
    return (bool(flags[0]), bool(flags[1])), (ev_a, ev_b)
