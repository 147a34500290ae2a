"""DBSCAN of mask pixels: the fast grid version against scikit-learn, N_min, ordering."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import DBSCAN

from magsuture.errors import InputError
from magsuture.localize.paper.clusters import cluster_mask, cluster_points, n_min_from_width


def core_partition(clusters, core: set) -> set:
    """Clusters as sets of their core points (border points may go either way at a tie)."""
    parts = {frozenset(p for p in map(tuple, clusters.cluster(k)) if p in core) for k in range(clusters.n_clusters)}
    return parts - {frozenset()}


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    h=st.integers(3, 48),
    w=st.integers(3, 48),
    density=st.floats(0.02, 0.7),
    eps=st.sampled_from([1.5, 2.0, 2.5, 3.0, 3.3, 4.2]),
    min_samples=st.integers(1, 12),
)
def test_grid_equals_sklearn(seed, h, w, density, eps, min_samples):
    mask = np.random.default_rng(seed).random((h, w)) < density
    grid = cluster_mask(mask, eps=eps, min_samples=min_samples, method="grid")
    ref = cluster_mask(mask, eps=eps, min_samples=min_samples, method="sklearn")
    assert set(map(tuple, grid.points)) == set(map(tuple, ref.points))  # same noise
    assert grid.n_clusters == ref.n_clusters and grid.n_noise == ref.n_noise
    rows, cols = np.nonzero(mask)
    pts = np.stack([cols, rows], axis=1)
    if len(pts):
        db = DBSCAN(eps=eps, min_samples=min_samples).fit(pts)
        core = set(map(tuple, pts[db.core_sample_indices_]))
        assert core_partition(grid, core) == core_partition(ref, core)


def test_gap_wider_than_eps_splits_and_sizes_are_sorted():
    mask = np.zeros((40, 120), np.uint8)
    mask[18:22, 5:60] = 1  # 4 x 55
    mask[18:22, 64:90] = 1  # gap of 4 px (distance 4 > eps 3)
    c = cluster_mask(mask, eps=3.0, min_samples=5)
    assert c.n_clusters == 2
    np.testing.assert_array_equal(c.sizes, [220, 104])
    assert c.cluster(0)[:, 0].max() == 59 and c.cluster(1)[:, 0].min() == 64
    mask[18:22, 60:63] = 0
    mask[18:22, 62] = 1  # now the gap is 3 px wide in distance: joined
    c = cluster_mask(mask, eps=3.0, min_samples=5)
    assert c.n_clusters == 1
    parts = c.as_list()
    assert len(parts) == 1 and len(parts[0]) == c.sizes[0]


def test_small_clusters_and_noise_are_dropped():
    mask = np.zeros((64, 64), np.uint8)
    cv2.line(mask, (5, 5), (50, 20), 1, 3)
    mask[40:43, 40:43] = 1  # 9 points: a cluster below N_min = 19
    mask[60, 2] = 1  # isolated: noise
    c = cluster_mask(mask, eps=3.0, min_samples=5, min_cluster_size=19)
    assert c.n_clusters == 1 and c.n_small == 1 and c.n_noise == 1
    assert c.n_input == int(mask.sum())
    assert len(c.points) == c.sizes[0] == int(mask.sum()) - 10


def test_n_min_is_the_squared_needle_width():
    assert n_min_from_width(4.3224) == 19  # 0.7176 mm at 6.02 px/mm, 512 px input
    assert n_min_from_width(2.0, factor=2.0) == 8
    assert n_min_from_width(0.5) == 2


def test_empty_inputs_and_refusals():
    empty = cluster_mask(np.zeros((10, 10), bool))
    assert empty.n_clusters == 0 and empty.points.shape == (0, 2) and empty.as_list() == []
    assert cluster_points(np.zeros((0, 2))).n_clusters == 0
    with pytest.raises(InputError, match="sqrt"):
        cluster_mask(np.ones((4, 4), bool), eps=1.0)
    with pytest.raises(InputError, match="method"):
        cluster_mask(np.ones((4, 4), bool), method="optics")
    with pytest.raises(InputError, match="2-D"):
        cluster_mask(np.ones((4, 4, 3), bool))
