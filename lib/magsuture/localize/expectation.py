"""Where the needle should be: a prior pose that limits where the localizer looks.

A closed loop knows more than a video does. Before the first tick the needle lies
where the operator placed it (the path's start pose); on every later tick the
dipole model predicts where the currents have taken it. An :class:`Expectation`
carries that pose and a radius, and the localizer then considers only the mask
pixels within the radius of the expected needle's segment (the data association
step of a tracker). A look-alike elsewhere in the dish (a tissue plate's cut
edge, a strand of thread, a scratch) can no longer be taken for the needle,
however many pixels it has, and with ``max_angle_deg`` a line crossing the
expected axis inside the gate (a tissue plate's edge by the needle's tip) is
set aside for the next best one. The gate is not a pull: inside it the pose is
measured exactly as without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import needle_endpoints

__all__ = ["Expectation", "expectation_region", "expected_segment_net", "near_segment"]


@dataclass(frozen=True)
class Expectation:
    """A prior pose of the needle and how far from it to look.

    Parameters
    ----------
    center_mm : numpy.ndarray, shape (2,)
        Expected needle centre, dish frame (mm).
    theta : float
        Expected heading, radians (only the axis matters: the gate is symmetric).
    radius_mm : float
        Mask pixels further than this from the expected needle's segment are ignored.
    max_angle_deg : float or None
        A line found at a larger angle to the expected axis (a look-alike crossing the
        expected needle) is set aside and the search goes on among the other pixels.
    turned : bool
        The heading points from the needle's tip to its tail: a caller whose localizer
        names the tail its tip asks in the localizer's sense (a closed loop's reversed
        track). What belongs to one physical end, the thread at the tail and the bevel
        at the tip, is then looked for at the other end of the heading.
    """

    center_mm: np.ndarray
    theta: float
    radius_mm: float
    max_angle_deg: float | None = None
    turned: bool = False

    def __post_init__(self) -> None:
        c = np.asarray(self.center_mm, dtype=float).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)) or not math.isfinite(float(self.theta)):
            raise InputError(f"expectation: centre {self.center_mm!r} and heading {self.theta!r} must be finite (2 + 1 numbers)")
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise InputError(f"expectation: radius_mm must be a positive number; got {self.radius_mm}")
        if self.max_angle_deg is not None and not (math.isfinite(self.max_angle_deg) and 0 < self.max_angle_deg <= 90):
            raise InputError(f"expectation: max_angle_deg must lie in (0, 90]; got {self.max_angle_deg}")
        object.__setattr__(self, "center_mm", c)

    def segment_mm(self, needle_length_mm: float) -> np.ndarray:
        """The expected needle's ends ``[tail, tip]``, shape (2, 2), mm."""
        tip, tail = needle_endpoints(self.center_mm, self.theta, needle_length_mm)
        return np.stack([tail, tip])


def near_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """Which of ``points`` (N, 2) lie within ``radius`` of the segment ``a``-``b`` (same units)."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((points - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(points))
    d = points - (a + t[:, None] * ab)
    return np.einsum("ij,ij->i", d, d) <= radius * radius


def expected_segment_net(geometry, expectation: Expectation, needle_length_mm: float) -> np.ndarray:
    """The expected needle's ends ``[tail, tip]`` in network-input pixels, shape (2, 2)."""
    return np.asarray(geometry.frame_to_net(geometry.dish.mm_to_px(expectation.segment_mm(needle_length_mm))), dtype=float)


def expectation_region(geometry, expectation: Expectation, needle_length_mm: float) -> np.ndarray:
    """The network-input pixels within ``expectation.radius_mm`` of the expected needle.

    Parameters
    ----------
    geometry : NetGeometry
        Network input <-> frame pixels <-> dish mm.
    expectation : Expectation
    needle_length_mm : float

    Returns
    -------
    numpy.ndarray of bool, shape (S, S)
        True where the localizer may look (a stadium around the expected segment).
    """
    s = int(geometry.input_size)
    a, b = expected_segment_net(geometry, expectation, needle_length_mm)
    r = float(geometry.length_mm_to_net_px(expectation.radius_mm))
    region = np.zeros((s, s), dtype=bool)
    # Only the bounding box of the stadium is evaluated (the gate is small beside the dish).
    lo = np.floor(np.minimum(a, b) - r).astype(int)
    hi = np.ceil(np.maximum(a, b) + r).astype(int) + 1
    c0, r0 = max(0, lo[0]), max(0, lo[1])
    c1, r1 = min(s, hi[0]), min(s, hi[1])
    if c0 >= c1 or r0 >= r1:
        return region
    ys, xs = np.mgrid[r0:r1, c0:c1]
    px = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)
    region[r0:r1, c0:c1] = near_segment(px, a, b, r).reshape(r1 - r0, c1 - c0)
    return region
