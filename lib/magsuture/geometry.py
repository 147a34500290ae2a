"""Coordinate frames, units and the needle's geometry: the one place that converts.

Conventions (``docs/design.md``, "Coordinate conventions"):

* Image pixels ``(u, v)`` = (column, row), origin at the centre of the top-left
  pixel, ``v`` downward.
* Dish frame in millimetres: origin at the dish centre, ``x`` to the image's
  right, ``y`` to the image's TOP::

      x = (u - cu) * s,   y = -(v - cv) * s,   s = diameter_mm / (2 * radius_px)

* Heading ``theta``: direction from tail to tip in the dish frame,
  counter-clockwise from ``+x``, in ``(-pi, pi]``.
* Class bits: ``angle_up`` = ``sin(theta) > 0`` (tip above tail in the image),
  ``angle_left`` = ``cos(theta) < 0`` (tip left of tail).

Nothing else in msx converts between pixels and millimetres by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from magsuture.errors import InputError

__all__ = [
    "NEEDLE_LENGTH_MM",
    "NEEDLE_DIAMETER_MM",
    "DISH_DIAMETER_MM",
    "BIT_NAMES",
    "DishCalibration",
    "wrap_angle",
    "angle_difference",
    "heading_from_points_mm",
    "heading_from_points_px",
    "heading_px_to_dish",
    "heading_dish_to_px",
    "needle_endpoints",
    "direction_bits",
    "heading_consistent_with_bits",
]

NEEDLE_LENGTH_MM = 23.5
"""Full length of the needle, tip to tail (paper, Sec. II)."""
NEEDLE_DIAMETER_MM = 0.7176
"""Outer diameter of the 22 gauge hypodermic needle."""
DISH_DIAMETER_MM = 85.0
"""Inner diameter of the paper's Petri dish."""
BIT_NAMES = ("angle_up", "angle_left", "tip_visible", "tail_visible")
"""The four class outputs of the network, in this order everywhere."""


@dataclass(frozen=True)
class DishCalibration:
    """Where the Petri dish lies in the image, which fixes pixels <-> millimetres.

    Parameters
    ----------
    center_px : tuple of float
        Dish centre ``(cu, cv)`` in image pixels.
    radius_px : float
        Inner rim radius in pixels.
    diameter_mm : float
        The dish's real inner diameter; default the paper's 85 mm.
    image_size : tuple of int or None
        ``(width, height)`` of the frames this calibration belongs to.
    quality : float or None
        Detection score in [0, 1] (None when given by hand).
    """

    center_px: tuple[float, float]
    radius_px: float
    diameter_mm: float = DISH_DIAMETER_MM
    image_size: tuple[int, int] | None = None
    quality: float | None = None
    method: str = field(default="manual", compare=False)

    def __post_init__(self) -> None:
        cu, cv = (float(c) for c in self.center_px)
        object.__setattr__(self, "center_px", (cu, cv))
        object.__setattr__(self, "radius_px", float(self.radius_px))
        object.__setattr__(self, "diameter_mm", float(self.diameter_mm))
        if self.image_size is not None:
            w, h = (int(s) for s in self.image_size)
            object.__setattr__(self, "image_size", (w, h))
        if not (math.isfinite(cu) and math.isfinite(cv)):
            raise InputError(f"dish centre must be finite, got {self.center_px}")
        if not (math.isfinite(self.radius_px) and self.radius_px > 0):
            raise InputError(f"dish radius must be a positive number of pixels, got {self.radius_px}")
        if not (math.isfinite(self.diameter_mm) and self.diameter_mm > 0):
            raise InputError(f"dish diameter must be a positive number of mm, got {self.diameter_mm}")

    @property
    def mm_per_px(self) -> float:
        """Scale ``s`` in millimetres per pixel."""
        return self.diameter_mm / (2.0 * self.radius_px)

    @property
    def px_per_mm(self) -> float:
        """Inverse scale in pixels per millimetre."""
        return 2.0 * self.radius_px / self.diameter_mm

    @property
    def radius_mm(self) -> float:
        return self.diameter_mm / 2.0

    def px_to_mm(self, uv: np.ndarray) -> np.ndarray:
        """Image pixels to dish millimetres.

        Parameters
        ----------
        uv : array_like, shape (..., 2)
            Pixel coordinates ``(u, v)``.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            Dish coordinates ``(x, y)`` in mm (NaN stays NaN).
        """
        uv = np.asarray(uv, dtype=float)
        s = self.mm_per_px
        out = np.empty(uv.shape, dtype=float)
        out[..., 0] = (uv[..., 0] - self.center_px[0]) * s
        out[..., 1] = -(uv[..., 1] - self.center_px[1]) * s
        return out

    def mm_to_px(self, xy: np.ndarray) -> np.ndarray:
        """Dish millimetres to image pixels; the exact inverse of :meth:`px_to_mm`.

        Parameters
        ----------
        xy : array_like, shape (..., 2)

        Returns
        -------
        numpy.ndarray, shape (..., 2)
        """
        xy = np.asarray(xy, dtype=float)
        k = self.px_per_mm
        out = np.empty(xy.shape, dtype=float)
        out[..., 0] = xy[..., 0] * k + self.center_px[0]
        out[..., 1] = -xy[..., 1] * k + self.center_px[1]
        return out

    def length_mm_to_px(self, length_mm: float) -> float:
        """A length in mm as pixels in this image."""
        return float(length_mm) * self.px_per_mm

    def fits_image(self, width: int, height: int) -> bool:
        """Whether the dish centre lies inside a ``width`` x ``height`` image."""
        cu, cv = self.center_px
        return 0 <= cu < width and 0 <= cv < height and self.radius_px < 2 * max(width, height)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians into ``(-pi, pi]``.

    Parameters
    ----------
    angle : float or array_like
        Angles in radians.
    """
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    # np.mod may return the divisor itself for inputs just above pi.
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def angle_difference(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray | float:
    """Signed smallest difference ``a - b`` in ``(-pi, pi]``."""
    return wrap_angle(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))


def heading_px_to_dish(angle_px: np.ndarray | float) -> np.ndarray | float:
    """A direction angle measured in the image (``atan2(dv, du)``) as a dish heading.

    The dish's ``y`` axis points up, the image's ``v`` down, so the angle flips sign.
    """
    return wrap_angle(-np.asarray(angle_px, dtype=float))


def heading_dish_to_px(theta: np.ndarray | float) -> np.ndarray | float:
    """A dish heading as the image angle ``atan2(dv, du)``; inverse of :func:`heading_px_to_dish`."""
    return wrap_angle(-np.asarray(theta, dtype=float))


def heading_from_points_mm(tail_mm: np.ndarray, tip_mm: np.ndarray) -> np.ndarray | float:
    """Heading of the tail -> tip direction from points in the dish frame, shape (..., 2)."""
    d = np.asarray(tip_mm, dtype=float) - np.asarray(tail_mm, dtype=float)
    return wrap_angle(np.arctan2(d[..., 1], d[..., 0]))


def heading_from_points_px(tail_px: np.ndarray, tip_px: np.ndarray) -> np.ndarray | float:
    """Dish-frame heading of the tail -> tip direction from image points, shape (..., 2)."""
    d = np.asarray(tip_px, dtype=float) - np.asarray(tail_px, dtype=float)
    return wrap_angle(np.arctan2(-d[..., 1], d[..., 0]))


def needle_endpoints(
    center: np.ndarray, theta: np.ndarray | float, length: float = NEEDLE_LENGTH_MM
) -> tuple[np.ndarray, np.ndarray]:
    """Tip and tail of a needle of ``length`` from its centre and dish heading.

    Works in the dish frame (mm). For image points use
    ``dish.mm_to_px(needle_endpoints(dish.px_to_mm(c), theta)[k])``.

    Parameters
    ----------
    center : array_like, shape (..., 2)
        Centre in mm.
    theta : float or array_like, shape (...)
        Heading in radians.
    length : float
        Full needle length in the same unit as ``center``.

    Returns
    -------
    tip, tail : numpy.ndarray, shape (..., 2)
    """
    c = np.asarray(center, dtype=float)
    th = np.asarray(theta, dtype=float)
    h = np.stack([np.cos(th), np.sin(th)], axis=-1) * (length / 2.0)
    return c + h, c - h


def direction_bits(theta: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The ``angle_up`` and ``angle_left`` bits of a dish heading.

    Returns
    -------
    angle_up, angle_left : numpy.ndarray of bool
        ``sin(theta) > 0`` and ``cos(theta) < 0``.
    """
    th = np.asarray(theta, dtype=float)
    return np.sin(th) > 0, np.cos(th) < 0


def heading_consistent_with_bits(
    theta: np.ndarray | float, angle_up: np.ndarray | float, angle_left: np.ndarray | float
) -> np.ndarray:
    """Resolve the 180 degree ambiguity of a line angle with the network's bits (paper Sec. III-D).

    Where the line is closer to horizontal, ``angle_left`` decides; closer to
    vertical, ``angle_up`` decides.

    Parameters
    ----------
    theta : float or array_like
        A heading (either direction along the fitted line), radians.
    angle_up, angle_left : float or array_like
        Network outputs in [0, 1] (or bools).

    Returns
    -------
    numpy.ndarray
        ``theta`` or ``theta + pi``, wrapped, whichever agrees with the chosen bit.
    """
    th = np.asarray(theta, dtype=float)
    up = np.asarray(angle_up, dtype=float) > 0.5
    left = np.asarray(angle_left, dtype=float) > 0.5
    horizontal = np.abs(np.cos(th)) >= np.abs(np.sin(th))
    agrees = np.where(horizontal, (np.cos(th) < 0) == left, (np.sin(th) > 0) == up)
    return np.asarray(wrap_angle(np.where(agrees, th, th + np.pi)))
