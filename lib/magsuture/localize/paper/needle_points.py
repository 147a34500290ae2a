"""Algorithm 1 of the paper: the final set of needle points, and the needle's visible ends.

Starting from the largest cluster (of RANSAC inliers), every other cluster is
appended, largest first, when its farthest distance to the needle points so far
stays below ``1.1 x`` the needle's length: pieces of one needle split by an
occluding strip join, a look-alike farther away does not. The visible ends are
the extreme needle points along the fitted line.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence

import cv2
import numpy as np

from magsuture.errors import InputError

__all__ = [
    "DEFAULT_LENGTH_FACTOR",
    "NeedlePoints",
    "grow_needle_points",
    "max_distance",
    "extreme_points_along",
]

DEFAULT_LENGTH_FACTOR = 1.1
"""The paper's bound on the farthest distance of a joined cluster, in needle lengths."""


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices (M, 2) of points (N, 2); the farthest pair of two sets lies on their hulls."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    if len(p) <= 3:
        return p.astype(float)
    return cv2.convexHull(p).reshape(-1, 2).astype(float)


def max_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between a point of ``a`` (N, 2) and a point of ``b`` (M, 2)."""
    ha, hb = _hull(a), _hull(b)
    d = ha[:, None, :] - hb[None, :, :]
    return float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", d, d))))


@dataclass(frozen=True, eq=False)
class NeedlePoints:
    """The result of Algorithm 1.

    Attributes
    ----------
    points : numpy.ndarray, shape (N, 2)
        The needle points (pixels).
    clusters : tuple of int
        Indices (into the input sequence) of the clusters used, the seed first.
    rejected : tuple of int
        Indices of clusters left out for being too far.
    """

    points: np.ndarray
    clusters: tuple[int, ...]
    rejected: tuple[int, ...]


def grow_needle_points(
    clusters: Sequence[np.ndarray], *, needle_length_px: float, length_factor: float = DEFAULT_LENGTH_FACTOR
) -> NeedlePoints:
    """Algorithm 1: grow the needle from the largest cluster.

    Parameters
    ----------
    clusters : sequence of numpy.ndarray, each (N_i, 2)
        Point sets (pixels), in any order; empty ones are ignored.
    needle_length_px : float
        Full needle length in the same pixels.
    length_factor : float
        A cluster joins when its farthest distance to the needle points is below
        ``length_factor * needle_length_px`` (the paper's 1.1).

    Returns
    -------
    NeedlePoints

    Raises
    ------
    InputError
        No non-empty cluster.
    """
    sizes = np.array([len(c) for c in clusters], dtype=np.int64)
    if sizes.size == 0 or sizes.max() == 0:
        raise InputError("grow_needle_points needs at least one non-empty cluster")
    order = [int(k) for k in np.argsort(-sizes, kind="stable") if sizes[k] > 0]
    limit = float(length_factor) * float(needle_length_px)
    seed = order[0]
    hull = _hull(np.asarray(clusters[seed], dtype=float))
    used, rejected = [seed], []
    for k in order[1:]:
        pts = np.asarray(clusters[k], dtype=float)
        hk = _hull(pts)
        d = hk[:, None, :] - hull[None, :, :]
        farthest = float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", d, d))))
        if farthest < limit:
            used.append(k)
            hull = _hull(np.concatenate([hull, hk]))
        else:
            rejected.append(k)
    points = np.concatenate([np.asarray(clusters[k], dtype=float) for k in used])
    return NeedlePoints(points=points, clusters=tuple(used), rejected=tuple(rejected))


def extreme_points_along(
    points: np.ndarray, point: np.ndarray, direction: np.ndarray, *, extension_px: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The two ends of ``points`` along a line, projected onto it.

    Parameters
    ----------
    points : numpy.ndarray, shape (N, 2)
        Pixel centres.
    point, direction : numpy.ndarray, shape (2,)
        The line ``point + t * direction`` (``direction`` a unit vector).
    extension_px : float
        How far to move each end outward. A pixel covers half a pixel beyond its
        centre, so 0.5 suits a mask whose pixels are drawn when their centre is
        inside the needle; ``cv2.fillPoly`` draws every pixel the polygon touches
        and its extreme pixel centres are already unbiased within ~0.3 px (0).

    Returns
    -------
    end_low, end_high : numpy.ndarray, shape (2,)
        The ends at the smallest and largest line coordinate.
    """
    p = np.asarray(points, dtype=float)
    d = np.asarray(direction, dtype=float)
    c = np.asarray(point, dtype=float)
    t = (p - c) @ d
    lo, hi = float(t.min()) - extension_px, float(t.max()) + extension_px
    return c + lo * d, c + hi * d
