"""The vectorised RANSAC line fit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import InputError
from magsuture.localize.paper.ransac import fit_line_lsq, fit_line_ransac


def planted(seed: int, n: int = 300, outlier_fraction: float = 0.3, angle: float = 0.7):
    """Points near a known line plus outliers at known indices (all farther than 5 from it)."""
    rng = np.random.default_rng(seed)
    d = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    c = np.array([50.0, 40.0])
    n_out = int(round(outlier_fraction * n))
    t = rng.uniform(-60, 60, n)
    pts = c + t[:, None] * d + rng.uniform(-1.0, 1.0, n)[:, None] * nrm
    out_idx = rng.choice(n, n_out, replace=False)
    off = rng.uniform(5.0, 40.0, n_out) * rng.choice([-1.0, 1.0], n_out)
    pts[out_idx] = c + rng.uniform(-60, 60, n_out)[:, None] * d + off[:, None] * nrm
    inlier = np.ones(n, bool)
    inlier[out_idx] = False
    return pts, inlier, d


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_line_with_30_percent_outliers(seed):
    pts, inlier, d = planted(seed)
    fit = fit_line_ransac(pts, residual_threshold=2.0, max_trials=200, min_inliers=10, rng=np.random.default_rng(seed))
    assert fit and fit.failure == "" and fit.reason == ""
    np.testing.assert_array_equal(fit.inliers, inlier)
    assert abs(abs(fit.direction @ d) - 1.0) < 1e-4  # within ~0.8 degrees
    assert np.all(fit.residuals(pts[inlier]) <= 2.0)
    assert fit.rms_residual < 1.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), perm_seed=st.integers(0, 10_000), angle=st.floats(-3.2, 3.2))
def test_invariant_to_point_order(seed, perm_seed, angle):
    pts, _, _ = planted(seed, n=120, angle=angle)
    perm = np.random.default_rng(perm_seed).permutation(len(pts))
    a = fit_line_ransac(pts, residual_threshold=2.0, rng=np.random.default_rng(7), min_inliers=2)
    b = fit_line_ransac(pts[perm], residual_threshold=2.0, rng=np.random.default_rng(7), min_inliers=2)
    np.testing.assert_array_equal(a.inliers[perm], b.inliers)
    np.testing.assert_allclose(a.direction, b.direction, atol=1e-12)
    np.testing.assert_allclose(a.point, b.point, atol=1e-9)


def test_vertical_and_horizontal_lines():
    v = np.stack([np.full(50, 3.0), np.arange(50.0)], axis=1)
    fit = fit_line_ransac(v, residual_threshold=0.5, rng=np.random.default_rng(0))
    np.testing.assert_allclose(fit.direction, [0.0, 1.0], atol=1e-12)
    assert fit.n_inliers == 50
    np.testing.assert_allclose(fit.project(v[[0, -1]]), [-24.5, 24.5])
    np.testing.assert_allclose(fit.at(np.array([0.0])), [[3.0, 24.5]])
    h = v[:, ::-1]
    np.testing.assert_allclose(fit_line_ransac(h, residual_threshold=0.5, rng=np.random.default_rng(0)).direction, [1.0, 0.0], atol=1e-12)


def test_least_squares_direction_is_the_principal_axis():
    rng = np.random.default_rng(3)
    t = rng.normal(size=500) * 20
    pts = np.stack([t, 0.5 * t + rng.normal(size=500) * 0.1], axis=1)
    c, d = fit_line_lsq(pts)
    np.testing.assert_allclose(d, np.array([2.0, 1.0]) / np.sqrt(5.0), atol=1e-3)
    np.testing.assert_allclose(c, pts.mean(axis=0))


def test_failures_are_falsy_with_a_reason():
    rng = np.random.default_rng(0)
    one = fit_line_ransac(np.zeros((1, 2)), residual_threshold=1.0, rng=rng)
    assert not one and one.failure == "too_few_points" and "at least 2" in one.reason
    same = fit_line_ransac(np.ones((20, 2)), residual_threshold=1.0, rng=rng)
    assert not same and same.failure == "degenerate" and np.all(np.isnan(same.direction))
    pts, _, _ = planted(0, n=60)
    few = fit_line_ransac(pts, residual_threshold=2.0, min_inliers=100, rng=rng)
    assert not few and few.failure == "too_few_inliers" and "need at least 100" in few.reason
    with pytest.raises(InputError, match=r"\(N, 2\)"):
        fit_line_ransac(np.zeros((5, 3)), residual_threshold=1.0, rng=rng)
    with pytest.raises(InputError, match="positive"):
        fit_line_ransac(pts, residual_threshold=0.0, rng=rng)
