"""Error correction (paper Sec. III-D): which end is the tip, and where the centre is.

The fitted line leaves two ambiguities. Its direction is known only up to 180
degrees: ``angle_left`` decides when the line is nearer horizontal, ``angle_up``
when nearer vertical (:func:`magsuture.frames.heading_consistent_with_bits`).
Its ends may be the needle's ends or where it vanishes under tissue:
``tip_visible`` and ``tail_visible`` say which end to trust.

Geometry is done in dish millimetres (y up), never in image pixels (v down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magsuture.frames import NEEDLE_LENGTH_MM, heading_consistent_with_bits, heading_from_points_mm, needle_endpoints

__all__ = ["CenterBasis", "CorrectedPose", "correct_pose"]


class CenterBasis:
    """How the centre was found (values of :attr:`CorrectedPose.basis`)."""

    BOTH = "both"
    """Both ends visible: the midpoint of the visible ends."""
    TIP = "tip"
    """Only the tip visible: tip minus half a length along the heading."""
    TAIL = "tail"
    """Only the tail visible: tail plus half a length along the heading."""
    GUESS = "guess"
    """Neither end visible: the midpoint of the visible ends, a guess."""


@dataclass(frozen=True, eq=False)
class CorrectedPose:
    """The needle's pose after error correction, dish frame.

    Attributes
    ----------
    center_mm : numpy.ndarray, shape (2,)
        Centre of the full needle.
    theta : float
        Heading tail -> tip, radians in (-pi, pi].
    tip_mm, tail_mm : numpy.ndarray, shape (2,)
        Ends of the full needle (``center +- length/2`` along the heading).
    seen_tip_mm, seen_tail_mm : numpy.ndarray, shape (2,)
        The visible ends on the tip's and on the tail's side.
    basis : str
        A :class:`CenterBasis` value.
    flipped : bool
        Whether the bits reversed the line's first direction (``end_a -> end_b``).
    """

    center_mm: np.ndarray
    theta: float
    tip_mm: np.ndarray
    tail_mm: np.ndarray
    seen_tip_mm: np.ndarray
    seen_tail_mm: np.ndarray
    basis: str
    flipped: bool

    @property
    def guessed(self) -> bool:
        """Neither end was visible: the centre is a best guess."""
        return self.basis == CenterBasis.GUESS


def correct_pose(
    end_a_mm: np.ndarray,
    end_b_mm: np.ndarray,
    bits: np.ndarray,
    *,
    needle_length_mm: float = NEEDLE_LENGTH_MM,
    visibility_threshold: float = 0.5,
) -> CorrectedPose:
    """Resolve the heading with ``angle_up``/``angle_left`` and place the centre with the visibility bits.

    Parameters
    ----------
    end_a_mm, end_b_mm : array_like, shape (2,)
        The two visible ends of the detected needle, dish frame, in any order.
    bits : array_like, shape (4,)
        Network outputs ``angle_up, angle_left, tip_visible, tail_visible`` in [0, 1].
    needle_length_mm : float
        Full needle length.
    visibility_threshold : float
        A visibility output above it means visible.

    Returns
    -------
    CorrectedPose
    """
    a = np.asarray(end_a_mm, dtype=float)
    b = np.asarray(end_b_mm, dtype=float)
    up, left, tip_vis, tail_vis = (float(x) for x in np.asarray(bits, dtype=float).reshape(4))
    theta0 = float(heading_from_points_mm(a, b))
    theta = float(heading_consistent_with_bits(theta0, up, left))
    # heading_consistent_with_bits returns theta0 or theta0 + pi, wrapped.
    flipped = abs(np.cos(theta - theta0) + 1.0) < 1e-9
    seen_tail, seen_tip = (b, a) if flipped else (a, b)
    h = np.array([np.cos(theta), np.sin(theta)])
    half = 0.5 * float(needle_length_mm)
    tip_seen_ok = tip_vis > visibility_threshold
    tail_seen_ok = tail_vis > visibility_threshold
    if tip_seen_ok and tail_seen_ok:
        basis, center = CenterBasis.BOTH, 0.5 * (seen_tip + seen_tail)
    elif tip_seen_ok:
        basis, center = CenterBasis.TIP, seen_tip - half * h
    elif tail_seen_ok:
        basis, center = CenterBasis.TAIL, seen_tail + half * h
    else:
        basis, center = CenterBasis.GUESS, 0.5 * (seen_tip + seen_tail)
    tip, tail = needle_endpoints(center, theta, float(needle_length_mm))
    return CorrectedPose(
        center_mm=center,
        theta=theta,
        tip_mm=np.asarray(tip, dtype=float),
        tail_mm=np.asarray(tail, dtype=float),
        seen_tip_mm=seen_tip.copy(),
        seen_tail_mm=seen_tail.copy(),
        basis=basis,
        flipped=bool(flipped),
    )
