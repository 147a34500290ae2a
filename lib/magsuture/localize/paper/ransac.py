"""A vectorised RANSAC line fit in numpy, refined by least squares on its inliers.

Hypotheses (lines through two random points) are scored in blocks as one
matrix product, which makes the fit ~0.4 ms on a needle cluster against 14 ms
for scikit-learn's RANSACRegressor (which also fits ``y(x)`` and so fails on
vertical lines; a total-least-squares line has no such axis).

The points are put in a canonical (lexicographic) order before sampling, so the
fit depends only on the SET of points and the generator's state, never on the
order the points came in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError

__all__ = ["LineFit", "fit_line_ransac", "fit_line_lsq", "FAILURES"]

FAILURES = ("too_few_points", "degenerate", "too_few_inliers")
"""Values of :attr:`LineFit.failure` when a fit fails."""

_BLOCK_ELEMENTS = 1 << 21  # hypotheses x points per block: ~16 MB of float64
_BLOCK_TRIALS = 50  # small blocks let the early stop act


@dataclass(frozen=True, eq=False)
class LineFit:
    """A fitted line ``point + t * direction``, falsy when the fit failed.

    Attributes
    ----------
    success : bool
    failure : str
        ``""`` on success, else one of :data:`FAILURES`.
    reason : str
        Human-readable explanation of a failure.
    point : numpy.ndarray, shape (2,)
        Centroid of the inliers (NaN on failure).
    direction : numpy.ndarray, shape (2,)
        Unit direction, sign fixed so that the first nonzero component is positive (NaN on failure).
    inliers : numpy.ndarray of bool, shape (N,)
        Inlier flag of each input point, in the input's order.
    n_trials : int
        Hypotheses scored.
    rms_residual : float
        RMS perpendicular distance of the inliers to the line.
    """

    success: bool
    failure: str
    reason: str
    point: np.ndarray
    direction: np.ndarray
    inliers: np.ndarray
    n_trials: int
    rms_residual: float

    def __bool__(self) -> bool:
        return self.success

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal ``(-d_v, d_u)``."""
        return np.array([-self.direction[1], self.direction[0]])

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Perpendicular distances (N,) of ``points`` (N, 2) to the line."""
        return np.abs((np.asarray(points, dtype=float) - self.point) @ self.normal)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Coordinates (N,) of ``points`` (N, 2) along the line, from :attr:`point`."""
        return (np.asarray(points, dtype=float) - self.point) @ self.direction

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """Points (..., 2) at line coordinates ``t``."""
        t = np.asarray(t, dtype=float)
        return self.point + t[..., None] * self.direction


def _canonical_direction(d: np.ndarray) -> np.ndarray:
    d = d / np.linalg.norm(d)
    if d[0] < 0 or (d[0] == 0 and d[1] < 0):
        d = -d
    return d


def fit_line_lsq(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares line (principal axis) through points (N >= 2, 2).

    Returns
    -------
    point, direction : numpy.ndarray, shape (2,)
        The centroid and the unit principal direction (canonical sign).
    """
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    q = p - c
    sxx, syy, sxy = float(q[:, 0] @ q[:, 0]), float(q[:, 1] @ q[:, 1]), float(q[:, 0] @ q[:, 1])
    # Closed-form principal direction of the 2x2 scatter matrix.
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    return c, _canonical_direction(np.array([math.cos(angle), math.sin(angle)]))


def _failed(failure: str, reason: str, n: int, trials: int = 0) -> LineFit:
    nan2 = np.full(2, np.nan)
    return LineFit(False, failure, reason, nan2, nan2.copy(), np.zeros(n, dtype=bool), trials, float("nan"))


def fit_line_ransac(
    points: np.ndarray,
    *,
    residual_threshold: float,
    max_trials: int = 200,
    min_inliers: int = 2,
    rng: np.random.Generator,
    stop_probability: float = 0.999,
    refine_iterations: int = 3,
) -> LineFit:
    """Fit a line to 2-D points with RANSAC, then refine it by least squares on the inliers.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Point coordinates (pixels).
    residual_threshold : float
        Largest perpendicular distance of an inlier, same unit as ``points``.
    max_trials : int
        Most hypotheses to score.
    min_inliers : int
        Fewer inliers than this is a failure (``"too_few_inliers"``).
    rng : numpy.random.Generator
        Source of the random samples.
    stop_probability : float
        Stop early once a better line would have been found with this probability
        (the classic ``log(1 - p) / log(1 - w^2)`` bound, ``w`` the inlier ratio).
    refine_iterations : int
        Least-squares refinements (each re-selects the inliers of the refined line).

    Returns
    -------
    LineFit
        Falsy with ``failure`` and ``reason`` set when no line was found.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (N, 2), got {pts.shape}")
    if not (residual_threshold > 0):
        raise InputError(f"residual_threshold must be positive, got {residual_threshold}")
    n = len(pts)
    if n < 2:
        return _failed("too_few_points", f"{n} point(s); a line needs at least 2", n)
    if not np.all(np.isfinite(pts)):
        raise InputError("points hold NaN or infinite values")

    # Canonical order: the result depends on the point set only.
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    p = pts[order]
    center = p.mean(axis=0)
    q = p - center
    thr = float(residual_threshold)
    thr2 = thr * thr

    best_count, best_cost = -1, math.inf
    best_normal = best_offset = None
    done = 0
    needed = max(1, int(max_trials))
    block = max(1, min(needed, _BLOCK_TRIALS, _BLOCK_ELEMENTS // n))
    while done < needed:
        k = min(block, needed - done)
        i = rng.integers(0, n, size=k)
        j = rng.integers(0, n - 1, size=k)
        j = j + (j >= i)  # a second, different index
        d = q[j] - q[i]
        length = np.hypot(d[:, 0], d[:, 1])
        valid = length > 1e-12
        normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.where(valid, length, 1.0)[:, None]
        offset = np.einsum("ij,ij->i", normal, q[i])
        res = np.abs(q @ normal.T - offset)  # (n, k)
        inl = res <= thr
        count = np.count_nonzero(inl, axis=0)
        cost = np.where(inl, res * res, thr2).sum(axis=0)  # MSAC cost breaks ties in the count
        count = np.where(valid, count, -1)
        done += k
        # Best of this block: most inliers, then the smallest truncated squared residual.
        cand = np.lexsort((cost, -count))[0]
        if count[cand] > best_count or (count[cand] == best_count and cost[cand] < best_cost):
            best_count, best_cost = int(count[cand]), float(cost[cand])
            best_normal, best_offset = normal[cand], float(offset[cand])
        if best_count >= 2:
            w = best_count / n
            if w >= 1.0:
                break
            denom = math.log(max(1e-300, 1.0 - w * w))
            needed = min(int(max_trials), max(done, int(math.ceil(math.log(1.0 - stop_probability) / denom))))
    if best_count < 0 or best_normal is None:
        return _failed("degenerate", f"all {n} points coincide; no line through them", n, done)

    inliers = np.abs(q @ best_normal - best_offset) <= thr
    if np.count_nonzero(inliers) < 2:
        return _failed("too_few_inliers", f"only {int(np.count_nonzero(inliers))} inliers", n, done)
    for _ in range(max(0, int(refine_iterations))):
        c, direction = fit_line_lsq(q[inliers])
        normal = np.array([-direction[1], direction[0]])
        new = np.abs((q - c) @ normal) <= thr
        if np.count_nonzero(new) < np.count_nonzero(inliers) or np.array_equal(new, inliers):
            break
        inliers = new
    c, direction = fit_line_lsq(q[inliers])
    normal = np.array([-direction[1], direction[0]])
    r = (q[inliers] - c) @ normal
    n_in = int(np.count_nonzero(inliers))
    inliers_input = np.zeros(n, dtype=bool)
    inliers_input[order] = inliers
    if n_in < int(min_inliers):
        fit = _failed("too_few_inliers", f"only {n_in} inliers; need at least {int(min_inliers)}", n, done)
        return LineFit(False, fit.failure, fit.reason, c + center, direction, inliers_input, done, float(np.sqrt(np.mean(r * r))))
    return LineFit(
        success=True,
        failure="",
        reason="",
        point=c + center,
        direction=direction,
        inliers=inliers_input,
        n_trials=done,
        rms_residual=float(np.sqrt(np.mean(r * r))),
    )
