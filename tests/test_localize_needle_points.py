"""Algorithm 1 (needle points) and the visible ends."""

from __future__ import annotations

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.localize.paper.needle_points import extreme_points_along, grow_needle_points, max_distance


def segment(u0: float, u1: float, v: float = 50.0, width: int = 4) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), v + np.arange(width))
    return np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)


def test_occluded_pieces_join_and_a_far_look_alike_does_not():
    length = 140.0
    left, right = segment(0, 60), segment(90, 139)  # one needle, a tissue strip over 61..89
    far = segment(300, 340)  # a shorter look-alike on the same line, farther than 1.1 lengths
    res = grow_needle_points([right, far, left], needle_length_px=length)
    assert res.clusters == (2, 0) and res.rejected == (1,)
    assert len(res.points) == len(left) + len(right)


def test_farthest_distance_decides_against_the_growing_set():
    length = 100.0
    seed = segment(0, 60)
    near_limit = segment(105, 108, width=1)  # farthest from seed: ~108 < 110
    beyond = segment(112, 113, width=1)  # 113 > 110
    res = grow_needle_points([seed, near_limit, beyond], needle_length_px=length)
    assert res.clusters == (0, 1) and res.rejected == (2,)
    res = grow_needle_points([seed, near_limit, beyond], needle_length_px=length, length_factor=1.2)
    assert res.clusters == (0, 1, 2)


def test_max_distance_equals_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(rng.integers(1, 40), 2)) * 10
        b = rng.normal(size=(rng.integers(1, 40), 2)) * 10 + 5
        brute = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).max()
        assert max_distance(a, b) == pytest.approx(brute, rel=1e-5)


def test_extreme_points_along_the_line():
    pts = segment(10, 70, v=20.0, width=5)
    lo, hi = extreme_points_along(pts, np.array([40.0, 22.0]), np.array([1.0, 0.0]))
    np.testing.assert_allclose(lo, [10.0, 22.0])
    np.testing.assert_allclose(hi, [70.0, 22.0])
    lo, hi = extreme_points_along(pts, np.array([40.0, 22.0]), np.array([1.0, 0.0]), extension_px=0.5)
    np.testing.assert_allclose([lo[0], hi[0]], [9.5, 70.5])


def test_needs_a_cluster():
    with pytest.raises(InputError, match="non-empty"):
        grow_needle_points([np.zeros((0, 2))], needle_length_px=10.0)
