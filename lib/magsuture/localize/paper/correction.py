"""Error correction (paper Sec. III-D): which end is the tip, and where the centre is.

The fitted line leaves two ambiguities. Its direction is known only up to 180
degrees: ``angle_left`` decides when the line is nearer horizontal, ``angle_up``
when nearer vertical (:func:`magsuture.geometry.heading_consistent_with_bits`).
Its ends may be the needle's ends or where it vanishes under tissue:
``tip_visible`` and ``tail_visible`` say which end to trust; when both are
called visible, the frame may still show that one of them is not the needle's
end (:mod:`magsuture.localize.rescue.end_check`), and the other one places the centre.

Geometry is done in dish millimetres (y up), never in image pixels (v down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magsuture.geometry import NEEDLE_LENGTH_MM, heading_consistent_with_bits, heading_from_points_mm, needle_endpoints

__all__ = ["CenterBasis", "CorrectedPose", "bits_reverse", "correct_pose"]


class CenterBasis:
    """How the centre was found (values of :attr:`CorrectedPose.basis`)."""

    BOTH = "both"
    """Both ends visible: the midpoint of the visible ends."""
    TIP = "tip"
    """Only the tip visible (or the only end the frame confirms): tip minus half a length along the heading."""
    TAIL = "tail"
    """Only the tail visible (or the only end the frame confirms): tail plus half a length along the heading."""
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
        Whether the heading reversed the line's first direction (``end_a -> end_b``).
    unconfirmed_end : str
        ``"tip"`` or ``"tail"`` when both ends were called visible but the frame did
        not confirm this one, so the centre was placed from the other; else ``""``.
    """

    center_mm: np.ndarray
    theta: float
    tip_mm: np.ndarray
    tail_mm: np.ndarray
    seen_tip_mm: np.ndarray
    seen_tail_mm: np.ndarray
    basis: str
    flipped: bool
    unconfirmed_end: str = ""

    @property
    def guessed(self) -> bool:
        """Neither end was visible: the centre is a best guess."""
        return self.basis == CenterBasis.GUESS


def bits_reverse(end_a_mm: np.ndarray, end_b_mm: np.ndarray, angle_up: float, angle_left: float) -> bool:
    """Whether the direction bits make ``end_a`` the tip (the heading ``end_b -> end_a``).

    Parameters
    ----------
    end_a_mm, end_b_mm : array_like, shape (2,)
        The two visible ends, dish frame.
    angle_up, angle_left : float
        Network outputs in [0, 1].
    """
    theta0 = float(heading_from_points_mm(np.asarray(end_a_mm, dtype=float), np.asarray(end_b_mm, dtype=float)))
    # heading_consistent_with_bits returns theta0 or theta0 + pi, wrapped.
    return abs(np.cos(float(heading_consistent_with_bits(theta0, angle_up, angle_left)) - theta0) + 1.0) < 1e-9


def correct_pose(
    end_a_mm: np.ndarray,
    end_b_mm: np.ndarray,
    bits: np.ndarray,
    *,
    needle_length_mm: float = NEEDLE_LENGTH_MM,
    visibility_threshold: float = 0.5,
    doubtful: tuple[bool, bool] = (False, False),
    max_shortfall_mm: float = 8.0,
    tip_index: int | None = None,
) -> CorrectedPose:
    """Resolve the heading (the image's call of the tip, else ``angle_up``/``angle_left``) and place the centre with the visibility bits.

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
    doubtful : (bool, bool)
        Whether the frame does not confirm ``end_a`` / ``end_b`` as a real end
        (:func:`magsuture.localize.rescue.end_check.doubtful_ends`). With both ends
        visible, a needle seen shorter than its length and exactly one end
        doubtful, the centre is placed from the other end.
    max_shortfall_mm : float
        Only when the seen needle is at most this much shorter than its length:
        a needle seen much shorter is likely cut at both ends, and the midpoint
        is then the safer guess.
    tip_index : int, optional
        Which of ``end_a`` (0) and ``end_b`` (1) the frame shows as the tip
        (:func:`magsuture.localize.rescue.polarity.call_tip`); it decides the heading
        instead of ``angle_up``/``angle_left``.

    Returns
    -------
    CorrectedPose
    """
    a = np.asarray(end_a_mm, dtype=float)
    b = np.asarray(end_b_mm, dtype=float)
    up, left, tip_vis, tail_vis = (float(x) for x in np.asarray(bits, dtype=float).reshape(4))
    if tip_index is None:
        theta = float(heading_consistent_with_bits(heading_from_points_mm(a, b), up, left))
        flipped = bits_reverse(a, b, up, left)
    else:
        flipped = int(tip_index) == 0
        theta = float(heading_from_points_mm(b, a) if flipped else heading_from_points_mm(a, b))
    seen_tail, seen_tip = (b, a) if flipped else (a, b)
    doubt_tail, doubt_tip = (doubtful[1], doubtful[0]) if flipped else (doubtful[0], doubtful[1])
    h = np.array([np.cos(theta), np.sin(theta)])
    half = 0.5 * float(needle_length_mm)
    tip_seen_ok = tip_vis > visibility_threshold
    tail_seen_ok = tail_vis > visibility_threshold
    seen_length = float(np.hypot(*(seen_tip - seen_tail)))
    cut_once = float(needle_length_mm) - float(max_shortfall_mm) < seen_length < float(needle_length_mm)
    unconfirmed = ""
    if tip_seen_ok and tail_seen_ok and cut_once and doubt_tail != doubt_tip:
        basis, center = (CenterBasis.TIP, seen_tip - half * h) if doubt_tail else (CenterBasis.TAIL, seen_tail + half * h)
        unconfirmed = "tail" if doubt_tail else "tip"
    elif tip_seen_ok and tail_seen_ok:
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
        unconfirmed_end=unconfirmed,
    )
