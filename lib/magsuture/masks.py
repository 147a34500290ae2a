"""Ground-truth masks and class bits from labels (``msx build-masks``), paper Sec. V-A.

A label gives the needle's centre and heading; the mask is the needle's
rectangle (full length, known width) drawn in the network's input frame, minus
the labelled tissue regions, as in the paper: the masks are rectangles
extrapolated from the pose, not pixel-perfect outlines.

An end marked hidden (``tip_visible`` or ``tail_visible`` false) is hidden by
tissue, and the tissue polygons are what takes the hidden part out of the
rectangle. Where no tissue polygon of the frame lies over a hidden end, the
labels do not say how much of the needle the tissue hides, and the rectangle
would cover needle nobody can see: such a frame's mask is uncertain
(:func:`uncertain_mask_frames`), and ``msx build-masks`` leaves the frame out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, direction_bits, needle_endpoints
from magsuture.localize.paper.preprocess import NetGeometry

if TYPE_CHECKING:
    from magsuture.formats.labels import VideoLabels

__all__ = ["needle_polygon_mm", "needle_mask", "label_bits", "uncertain_mask_frames"]

_SHIFT = 4  # cv2 fixed-point bits: 1/16 pixel vertex precision


def needle_polygon_mm(center_mm: np.ndarray, theta: float, *, length_mm: float = NEEDLE_LENGTH_MM, width_mm: float = NEEDLE_DIAMETER_MM) -> np.ndarray:
    """The needle's rectangle in the dish frame, (4, 2) mm, tip side first."""
    tip, tail = needle_endpoints(center_mm, theta, length_mm)
    n = np.array([-np.sin(theta), np.cos(theta)]) * (width_mm / 2.0)
    return np.array([tip + n, tip - n, tail - n, tail + n])


def _fill(mask: np.ndarray, polygon_net: np.ndarray, value: int) -> None:
    pts = np.round(np.asarray(polygon_net) * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(mask, [pts], value, lineType=cv2.LINE_8, shift=_SHIFT)


def needle_mask(
    geometry: NetGeometry,
    center_mm: np.ndarray | None,
    theta: float,
    tissue_px: list[np.ndarray] | tuple = (),
    *,
    length_mm: float = NEEDLE_LENGTH_MM,
    width_mm: float = NEEDLE_DIAMETER_MM,
) -> np.ndarray:
    """The ground-truth mask of one frame in network-input pixels.

    Parameters
    ----------
    geometry : NetGeometry
        The crop and resize of the frame (the same the localizer uses).
    center_mm : array_like (2,) or None
        Needle centre in the dish frame; None (or NaN) gives an empty mask.
    theta : float
        Heading, radians, dish frame.
    tissue_px : list of numpy.ndarray (K, 2)
        Tissue polygons in ORIGINAL frame pixels; their pixels are removed.

    Returns
    -------
    numpy.ndarray, uint8, shape (S, S)
        1 on needle pixels, 0 elsewhere.
    """
    s = geometry.input_size
    mask = np.zeros((s, s), np.uint8)
    if center_mm is None or not np.all(np.isfinite(center_mm)) or not np.isfinite(theta):
        return mask
    rect = needle_polygon_mm(np.asarray(center_mm, float), float(theta), length_mm=length_mm, width_mm=width_mm)
    _fill(mask, geometry.mm_to_net(rect), 1)
    for poly in tissue_px:
        _fill(mask, geometry.frame_to_net(np.asarray(poly, float)), 0)
    return mask


def label_bits(theta: float, tip_visible: bool, tail_visible: bool, present: bool = True) -> np.ndarray:
    """The four class bits (angle_up, angle_left, tip_visible, tail_visible) as uint8 (4,).

    A frame without a needle has all four bits 0.
    """
    if not present or not np.isfinite(theta):
        return np.zeros(4, np.uint8)
    up, left = direction_bits(theta)
    return np.array([up, left, tip_visible, tail_visible], dtype=np.uint8)


def _covered(point: np.ndarray, polygons: list[np.ndarray], reach_px: float) -> bool:
    """Whether ``point`` lies inside one of ``polygons`` or within ``reach_px`` of its edge."""
    p = (float(point[0]), float(point[1]))
    for poly in polygons:
        contour = np.asarray(poly, np.float32).reshape(-1, 1, 2)
        if cv2.pointPolygonTest(contour, p, True) >= -reach_px:
            return True
    return False


def uncertain_mask_frames(labels: "VideoLabels") -> np.ndarray:
    """(N,) bool: frames whose mask would cover a hidden part of the needle.

    A frame is uncertain when its needle is present, an end is marked hidden,
    and no tissue polygon that applies to the frame lies over that end (the end
    inside it, or within one needle width of its edge: an end counts as hidden
    when tissue touches it, as :mod:`magsuture.sim.render` decides). The needle
    width in pixels comes from the label itself: its length in pixels times
    ``needle_diameter_mm / needle_length_mm``.
    """
    out = np.zeros(labels.n_frames, bool)
    hidden = labels.present & ~(labels.tip_visible & labels.tail_visible)
    ratio = labels.needle_diameter_mm / labels.needle_length_mm
    for i in np.flatnonzero(hidden):
        polygons = labels.tissue_at(int(i))
        width_px = float(np.hypot(*(labels.tip_px[i] - labels.tail_px[i]))) * ratio
        ends = [p for p, visible in ((labels.tip_px[i], labels.tip_visible[i]), (labels.tail_px[i], labels.tail_visible[i]))
                if not visible]
        out[i] = not all(_covered(p, polygons, width_px) for p in ends)
    return out
