"""DBSCAN clustering of the mask's pixels, fast (paper Sec. III-C).

Clusters smaller than ``N_min = (needle width in pixels)^2`` are discarded with
DBSCAN's noise: a cluster that small cannot have its long side along the needle.

Two implementations give the same clusters:

``"sklearn"``
    :class:`sklearn.cluster.DBSCAN` on every mask pixel's coordinates: the
    reference, fine for a few thousand points (46 ms for 13,000 points).
``"grid"`` (default)
    The same definition evaluated on the pixel grid, about 1-4 ms for any mask:
    the number of mask pixels within ``eps`` of each pixel is a convolution with
    a disc (so core points are exact), 8-connected components of the core
    pixels are clusters already (``eps >= sqrt 2``), and components are merged
    where a core pixel lies within ``eps`` of another's boundary (closest pairs
    of two pixel sets lie on their boundaries, so checking boundary pixels
    against every disc offset is exact). A border point joins the cluster of
    its nearest core pixel (sklearn gives it to whichever cluster reached it
    first; the two can differ only for border points between two clusters).

Defaults, for a 512 x 512 input where the needle is ~4.3 px wide and ~140 px
long: ``eps = 3`` px (joins pixels across a one-pixel gap in the mask, not across
a tissue strip) and ``min_samples = 5`` (a one-pixel-wide line still has core
pixels: 7 of its pixels lie within 3 px; isolated speckle does not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from magsuture.errors import InputError

__all__ = ["DEFAULT_EPS", "DEFAULT_MIN_SAMPLES", "Clusters", "cluster_mask", "cluster_points", "n_min_from_width"]

DEFAULT_EPS = 3.0
"""DBSCAN neighbourhood radius in network-input pixels (suits a 512 px input)."""
DEFAULT_MIN_SAMPLES = 5
"""DBSCAN core-point count, the point itself included (sklearn's convention)."""


def n_min_from_width(width_px: float, factor: float = 1.0) -> int:
    """The paper's smallest cluster size, ``factor * width^2`` rounded up, at least 2."""
    return max(2, int(math.ceil(factor * float(width_px) ** 2 - 1e-9)))


@dataclass(frozen=True, eq=False)
class Clusters:
    """Clusters of mask pixels, largest first, noise and small clusters dropped.

    Attributes
    ----------
    points : numpy.ndarray of int, shape (N, 2)
        ``(u, v)`` of every kept pixel.
    labels : numpy.ndarray of int, shape (N,)
        Cluster index of each point, 0 = the largest cluster.
    sizes : numpy.ndarray of int, shape (K,)
        Points per cluster, non-increasing.
    n_input : int
        Mask pixels before clustering.
    n_noise : int
        Pixels DBSCAN called noise.
    n_small : int
        Clusters dropped for having fewer than ``min_cluster_size`` points.
    """

    points: np.ndarray
    labels: np.ndarray
    sizes: np.ndarray
    n_input: int
    n_noise: int
    n_small: int

    @property
    def n_clusters(self) -> int:
        return int(self.sizes.size)

    def __len__(self) -> int:
        return self.n_clusters

    def cluster(self, k: int) -> np.ndarray:
        """Points (M, 2) of cluster ``k``."""
        return self.points[self.labels == k]

    def as_list(self) -> list[np.ndarray]:
        """Every cluster's points, largest first."""
        order = np.argsort(self.labels, kind="stable")
        return np.split(self.points[order], np.cumsum(self.sizes)[:-1]) if self.n_clusters else []


def _disc_offsets(eps: float) -> np.ndarray:
    """Integer offsets (dv, du) with length <= eps, nearest first, excluding (0, 0)."""
    r = int(math.floor(eps))
    dv, du = np.mgrid[-r : r + 1, -r : r + 1]
    d2 = dv * dv + du * du
    keep = (d2 <= eps * eps) & (d2 > 0)
    off = np.stack([dv[keep], du[keep]], axis=1)
    return off[np.argsort(d2[keep], kind="stable")]


def _finish(points: np.ndarray, raw_labels: np.ndarray, n_input: int, min_cluster_size: int) -> Clusters:
    """Drop noise (label < 0) and small clusters; relabel by decreasing size."""
    keep = raw_labels >= 0
    n_noise = int(np.count_nonzero(~keep))
    points, raw_labels = points[keep], raw_labels[keep]
    if raw_labels.size == 0:
        return Clusters(np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), n_input, n_noise, 0)
    uniq, first, inverse, counts = np.unique(raw_labels, return_index=True, return_inverse=True, return_counts=True)
    big = counts >= min_cluster_size
    n_small = int(np.count_nonzero(~big))
    # Largest first; ties broken by the first pixel in row-major order, so the
    # result never depends on how the raw labels were numbered.
    order = np.lexsort((first, -counts))
    order = order[big[order]]
    new_index = np.full(uniq.size, -1, dtype=np.int64)
    new_index[order] = np.arange(order.size)
    labels = new_index[inverse]
    kept = labels >= 0
    return Clusters(
        points=points[kept].astype(np.int64, copy=False),
        labels=labels[kept],
        sizes=counts[order].astype(np.int64),
        n_input=n_input,
        n_noise=n_noise,
        n_small=n_small,
    )


def cluster_points(
    points: np.ndarray, *, eps: float = DEFAULT_EPS, min_samples: int = DEFAULT_MIN_SAMPLES, min_cluster_size: int = 1
) -> Clusters:
    """DBSCAN (scikit-learn) of arbitrary 2-D points; noise and small clusters dropped.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Point coordinates (pixels).
    eps, min_samples
        As :class:`sklearn.cluster.DBSCAN`.
    min_cluster_size : int
        Clusters with fewer points are dropped (the paper's ``N_min``).
    """
    from sklearn.cluster import DBSCAN

    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (N, 2), got {pts.shape}")
    if len(pts) == 0:
        return _finish(pts.reshape(0, 2), np.zeros(0, np.int64), 0, min_cluster_size)
    labels = DBSCAN(eps=float(eps), min_samples=int(min_samples)).fit(pts.astype(float)).labels_
    return _finish(pts, labels.astype(np.int64), len(pts), min_cluster_size)


def _grid_labels(mask_u8: np.ndarray, eps: float, min_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """DBSCAN labels of every mask pixel, on the grid. Returns (points (N,2) as (u,v), labels (N,))."""
    r = int(math.floor(eps))
    # Work inside the mask's bounding box (plus the disc radius): masks are mostly empty.
    bu, bv, bw, bh = cv2.boundingRect(mask_u8)
    if bw == 0 or bh == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    sub = np.zeros((bh + 2 * r, bw + 2 * r), np.uint8)
    sub[r : r + bh, r : r + bw] = mask_u8[bv : bv + bh, bu : bu + bw]
    nz = cv2.findNonZero(sub).reshape(-1, 2)  # (u, v) in row-major order, like np.nonzero
    cols, rows = nz[:, 0].astype(np.intp), nz[:, 1].astype(np.intp)
    n = rows.size
    offsets = _disc_offsets(eps)
    kernel = np.zeros((2 * r + 1, 2 * r + 1), np.float32)
    kernel[offsets[:, 0] + r, offsets[:, 1] + r] = 1.0
    kernel[r, r] = 1.0
    counts = cv2.filter2D(sub, cv2.CV_32F, kernel, borderType=cv2.BORDER_CONSTANT)
    core = ((counts >= min_samples - 0.5) & (sub > 0)).view(np.uint8)
    n_cc, cc = cv2.connectedComponents(core, connectivity=8, ltype=cv2.CV_32S)
    labels = np.full(n, -1, dtype=np.int64)
    points = np.stack([cols - r + bu, rows - r + bv], axis=1).astype(np.int64)
    if n_cc <= 1:
        return points, labels
    # ``sub`` has a margin of r zeros, so every disc offset from a mask pixel stays inside it.
    # Merge components closer than eps: only boundary core pixels can be closest.
    boundary = core > cv2.erode(core, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    bnz = cv2.findNonZero(boundary.view(np.uint8)).reshape(-1, 2)
    b_u, b_v = bnz[:, 0].astype(np.intp), bnz[:, 1].astype(np.intp)
    src = cc[b_v, b_u]
    far = offsets[(offsets[:, 0] ** 2 + offsets[:, 1] ** 2) > 2]
    # Half the disc suffices: the pair (a, b) is found from a or from b.
    far = far[(far[:, 0] > 0) | ((far[:, 0] == 0) & (far[:, 1] > 0))]
    a_list, b_list = [np.arange(n_cc)], [np.arange(n_cc)]
    for dv, du in far:
        dst = cc[b_v + dv, b_u + du]
        hit = (dst > 0) & (dst != src)
        if hit.any():
            a_list.append(src[hit])
            b_list.append(dst[hit])
    if len(a_list) > 1:
        a, b = np.concatenate(a_list), np.concatenate(b_list)
        graph = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n_cc, n_cc))
        _, merged = connected_components(graph, directed=False)
        merged = merged.astype(np.int64)
    else:
        merged = np.arange(n_cc, dtype=np.int64)
    pix_cc = cc[rows, cols]
    is_core = pix_cc > 0
    labels[is_core] = merged[pix_cc[is_core]]
    # Border points: nearest core pixel within eps.
    todo = np.nonzero(~is_core)[0]
    for dv, du in offsets:
        if todo.size == 0:
            break
        dst = cc[rows[todo] + dv, cols[todo] + du]
        hit = dst > 0
        if hit.any():
            labels[todo[hit]] = merged[dst[hit]]
            todo = todo[~hit]
    return points, labels


def cluster_mask(
    mask: np.ndarray,
    *,
    eps: float = DEFAULT_EPS,
    min_samples: int = DEFAULT_MIN_SAMPLES,
    min_cluster_size: int = 1,
    method: str = "grid",
) -> Clusters:
    """DBSCAN of a binary mask's pixel coordinates; noise and small clusters dropped.

    Parameters
    ----------
    mask : numpy.ndarray, shape (H, W)
        Nonzero = needle pixel.
    eps : float
        Neighbourhood radius in pixels, at least ``sqrt 2`` for ``"grid"``
        (default 3).
    min_samples : int
        Points within ``eps`` (itself included) that make a core point (default 5).
    min_cluster_size : int
        Smallest cluster kept (the paper's ``N_min``).
    method : {"grid", "sklearn"}
        See the module docstring; both give the same clusters.

    Returns
    -------
    Clusters
        Points as ``(u, v)`` = (column, row), largest cluster first.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise InputError(f"mask must be 2-D (H, W), got shape {mask.shape}")
    if not (eps > 0 and math.isfinite(eps)):
        raise InputError(f"DBSCAN eps must be a positive number of pixels, got {eps}")
    if int(min_samples) < 1:
        raise InputError(f"DBSCAN min_samples must be at least 1, got {min_samples}")
    mask_u8 = (mask > 0).view(np.uint8)
    if method == "sklearn":
        rows, cols = np.nonzero(mask_u8)
        return cluster_points(np.stack([cols, rows], axis=1), eps=eps, min_samples=min_samples, min_cluster_size=min_cluster_size)
    if method != "grid":
        raise InputError(f"cluster method must be 'grid' or 'sklearn', got {method!r}")
    if eps < math.sqrt(2.0):
        raise InputError(f"the grid DBSCAN needs eps >= sqrt(2) pixels (8-neighbours), got {eps}; use method='sklearn'")
    points, labels = _grid_labels(mask_u8, float(eps), int(min_samples))
    return _finish(points, labels, len(points), int(min_cluster_size))
