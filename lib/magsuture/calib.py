"""Find the Petri dish's rim in a video or image (``msx calibrate-dish``).

The rim msx fits is the fluid's edge at the dish's inner wall: the circle the
dish's inner diameter (85 mm by default) refers to. Going outward from the
centre an image shows the fluid, shaded over its last 0-3 mm by the meniscus
(darker or lighter, a smooth ramp), then the wall, a band 0.5-2 mm wide that
may be lighter or darker than the fluid (with glare on it), then the background
(the bench). The rim is the step from the fluid to the wall, not the meniscus's
ramp nor the wall's outer edge.

Method: the per-pixel median of several frames removes the moving needle and
most transient glare; a Hough circle transform on a downscaled copy (on the
brightness and the two principal colour axes) proposes candidates; two wide
passes of ``n_rays`` radial rays find the centre from the strongest colour
edges (several per ray, so the wall's two edges are not mixed). The angular
median of the radial colour profiles then shows only what is concentric; in
it the outermost strong edge is where the dish ends, and the rim is the
innermost strong edge within a wall's width (:data:`WALL_MAX_MM`) inside it
that is a *step*, not the shading of a meniscus ending in the step just
outside it (see :func:`_shading_into`). Edges along each ray are then
measured along that step's colour direction, of its sign only, and a circle is
fitted to them robustly (RANSAC over algebraic fits, then least squares on the
inliers). The quality score is the share of all rays that see a step of the
rim's colour and sign on the circle, :data:`MIN_SNR` times the noise of the
gradient beside it on the same ray; below ``min_quality`` there is no
convincing circle and the caller is told what was seen instead of getting a
wrong calibration.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import DISH_DIAMETER_MM, DishCalibration

__all__ = ["DishDetectConfig", "DishDetection", "detect_dish", "median_frame", "fit_circle", "draw_dish_preview"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DishDetectConfig:
    """Parameters of dish detection.

    Attributes
    ----------
    min_radius_frac, max_radius_frac : float
        Radius search range as a fraction of the image's shorter side.
    n_rays : int
        Radial rays used for the sub-pixel refinement.
    inlier_px : float
        Distance from the circle for an edge point to count as an inlier.
    min_quality : float
        Below this score no circle is reported.
    max_frames : int
        Frames sampled (evenly) for the median image.
    """

    min_radius_frac: float = 0.25
    max_radius_frac: float = 0.62
    n_rays: int = 360
    inlier_px: float = 1.5
    min_quality: float = 0.45
    max_frames: int = 15
    diameter_mm: float = DISH_DIAMETER_MM

    def __post_init__(self) -> None:
        # NaN passes every comparison, so a NaN min_quality would accept any circle: refuse it here too.
        if not (math.isfinite(self.min_quality) and self.min_quality >= 0.0):
            raise InputError(f"min_quality must be a finite number of at least 0, got {self.min_quality}")
        if not (math.isfinite(self.diameter_mm) and self.diameter_mm > 0):
            raise InputError(f"dish diameter must be a positive number of mm, got {self.diameter_mm}")
        if int(self.max_frames) != self.max_frames or self.max_frames < 1:
            raise InputError(f"max_frames must be a whole number of at least 1, got {self.max_frames}")
        if int(self.n_rays) != self.n_rays or self.n_rays < 8:
            raise InputError(f"n_rays must be a whole number of at least 8, got {self.n_rays}")
        fracs = (self.min_radius_frac, self.max_radius_frac, self.inlier_px)
        if not all(math.isfinite(x) and x > 0 for x in fracs) or self.min_radius_frac >= self.max_radius_frac:
            raise InputError(f"radius fractions and inlier_px must be positive (min < max radius), got {fracs}")


@dataclass(frozen=True)
class DishDetection:
    """A detected dish: the calibration, its score and the edge points used (for previews)."""

    dish: DishCalibration
    quality: float
    edge_points: np.ndarray
    inliers: np.ndarray


def median_frame(frames: Iterable[np.ndarray], max_frames: int = 15, n_total: int | None = None) -> np.ndarray:
    """Per-pixel median of up to ``max_frames`` frames sampled evenly from ``frames``.

    Parameters
    ----------
    frames : iterable of numpy.ndarray (H, W, 3) uint8
    n_total : int, optional
        Length of ``frames`` when known, to sample evenly over the whole video.
    """
    if max_frames < 1:
        raise InputError(f"max_frames must be at least 1, got {max_frames}")
    step = max(1, (n_total or max_frames) // max_frames)
    picked = []
    for i, f in enumerate(frames):
        if i % step == 0:
            picked.append(f)
            if len(picked) >= max_frames:
                break
    if not picked:
        raise InputError("no frames to calibrate the dish on")
    if len(picked) == 1:
        return picked[0]
    return np.median(np.stack(picked), axis=0).astype(np.uint8)


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares algebraic (Kasa) circle fit.

    Parameters
    ----------
    points : numpy.ndarray, shape (N, 2), N >= 3

    Returns
    -------
    center : numpy.ndarray, shape (2,)
    radius : float
    """
    p = np.asarray(points, float)
    mean = p.mean(axis=0)
    q = p - mean  # centring keeps the normal equations well conditioned
    a = np.column_stack([q, np.ones(len(q))])
    b = (q ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    center = sol[:2] / 2.0
    radius = float(np.sqrt(max(sol[2] + center @ center, 0.0)))
    return center + mean, radius


WALL_MAX_MM = 3.0
"""Widest a dish's wall shows, mm: walls are 0.5-2 mm thick, and a camera looking in at a slant adds the lip."""

MENISCUS_MAX_MM = 3.0
"""Farthest a meniscus shades the fluid inside the wall, mm."""

STEP_FLOOR = 0.15
"""A concentric edge counts as one of the rim's when at least this fraction of the strongest such edge near it."""

RAMP_WIDTH = 1.25
"""Shading (a meniscus) ending in a step is wider than that step by more than this factor, with no plateau between.

Measured margins (angular-median profiles at the true circle; msx's renderer at
1280 x 1024 and tests/rim_family.py at 1280 x 1024 and 640 x 512): a meniscus
was 1.3-6.5 times as wide as the step it ends in, with the step's half-maximum
span beginning within 1.05 of the step's width from the meniscus's. A rim
followed closely by a stronger edge (a thin wall's other side) was at most 1.2
times as wide as it; one wider than the next edge by up to 1.7 (the recovery
from a renderer's thin dark contact line at the rim) was at least 2.4 times as
strong; a wall showed a plateau of at least 1.5 widths between its two edges.
Two 640 x 512 misses (seeds 29 and 45, in the tests' known misses) fall on the
wrong side.
"""

MIN_SNR = 3.0
"""A ray sees a step where the edge's gradient stands this many noise deviations above its ray's gradients."""


def _as_float(image: np.ndarray) -> np.ndarray:
    """``image`` (H, W) or (H, W, C) as float32 (H, W, C), smoothed over 1.5 px against noise and JPEG blocks."""
    img = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.5)
    return img[..., None] if img.ndim == 2 else img


def _radial_profiles(img: np.ndarray, center: np.ndarray, radii: np.ndarray, n_rays: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour along ``n_rays`` rays at ``radii``: profiles (n_rays, R, C) and an inside-image mask (n_rays, R)."""
    h, w = img.shape[:2]
    angles = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    map_x = (center[0] + radii[None, :] * np.cos(angles)[:, None]).astype(np.float32)
    map_y = (center[1] + radii[None, :] * np.sin(angles)[:, None]).astype(np.float32)
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    prof = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR)
    return prof.reshape(n_rays, len(radii), img.shape[2]), inside


def _px_per_mm(radius: float, cfg: DishDetectConfig) -> float:
    return radius / (0.5 * cfg.diameter_mm)


def _rim_step(img: np.ndarray, center: np.ndarray, radius: float, cfg: DishDetectConfig) -> tuple[float, np.ndarray] | None:
    """The rim near the dish's strongest concentric edges at ``radius``: its radius and the colour direction of its step.

    The rim is the fluid's edge at the dish's inner wall. Going outward, the
    angular median of the radial colour profiles (which keeps only what is
    concentric: blood, tissue, the needle and glare arcs cover a minority of the
    rays) shows the fluid, shaded by the meniscus over its last few mm (a smooth
    ramp, whose gradient stays below a step's), then the wall, a band at most
    :data:`WALL_MAX_MM` wide, lighter or darker than the fluid, then the bench.
    So: the outermost strong step is where the dish ends (the wall against the
    bench, or the fluid against a bench as grey as the wall), and the rim is
    the innermost strong step within a wall's width inside it; a gradient peak
    that is a meniscus's shading ending in the next edge out is passed over for
    that edge (:func:`_shading_into`). "Strong" is
    relative (:data:`STEP_FLOOR` of the strongest) and the steps are measured
    in colour (the norm of the colour gradient), so a saturated red fluid on a
    grey bench of the same brightness has a rim too.

    ``radius`` is that of the dish's strongest concentric edges (the wide
    passes): that edge is the rim or the wall's outer side, so the dish ends at
    most a wall's width beyond it, and what lies further out is the bench (its
    vignetting, the coils' housings), never the rim.

    Returns
    -------
    (radius, direction) or None
        ``direction``, a unit colour vector (C,), points from the fluid's colour
        to the wall's; None when too few rays lie inside the image.
    """
    k = _px_per_mm(radius, cfg)
    radii = np.arange(radius - (WALL_MAX_MM + MENISCUS_MAX_MM) * k, radius + WALL_MAX_MM * k, 0.5)
    profiles, inside = _radial_profiles(img, center, radii, cfg.n_rays)
    ok = inside.all(axis=1)
    if ok.sum() < 0.2 * cfg.n_rays:
        return None
    median = np.median(profiles[ok], axis=0)  # (R, C)
    gv = np.gradient(median, axis=0)
    g = np.linalg.norm(gv, axis=1)
    peaks = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] > g[2:])) + 1
    if not len(peaks):
        return None
    strong = peaks[g[peaks] >= STEP_FLOOR * g[peaks].max()]
    # Ripples on one edge (a flat-topped meniscus gradient, noise on a step) are one edge:
    # a peak that does not fall to half its height before a stronger one is not resolved from it.
    strong = np.array([p for p in strong if not any(
        g[q] > g[p] and g[min(p, q):max(p, q) + 1].min() > 0.5 * g[p] for q in strong)], int)
    outer = strong[-1]
    band = strong[radii[strong] >= radii[outer] - WALL_MAX_MM * k]
    # The innermost edge of the band, unless it is shading that ends in the next edge out
    # (a meniscus ramping against the wall's step): then that next edge, and so on.
    rim = int(band[0])
    for nxt in band[1:]:
        if not _shading_into(g, rim, int(nxt)):
            break
        rim = int(nxt)
    step = gv[rim]
    norm = float(np.linalg.norm(step))
    direction = step / norm if norm > 0 else np.ones(img.shape[2]) / math.sqrt(img.shape[2])
    return float(radii[rim]), direction


def _half_widths(g: np.ndarray, p: int) -> tuple[float, float]:
    """Distances (samples, linearly interpolated) from the peak of ``g`` at ``p`` to half its height, inward and outward."""
    half = 0.5 * g[p]
    lo = p
    while lo > 0 and g[lo - 1] > half:
        lo -= 1
    hi = p
    while hi < len(g) - 1 and g[hi + 1] > half:
        hi += 1
    left = lo - (g[lo] - half) / max(g[lo] - g[lo - 1], 1e-9) if lo > 0 else float(lo)
    right = hi + (g[hi] - half) / max(g[hi] - g[hi + 1], 1e-9) if hi < len(g) - 1 else float(hi)
    return float(p - left), float(right - p)


def _shading_into(g: np.ndarray, p: int, q: int) -> bool:
    """Whether the gradient peak at ``p`` is shading that ends in the step at ``q`` (further out), not a step itself.

    A meniscus is a ramp ending at the wall: whichever way it shades, its
    gradient runs straight into the step's, with no plateau between them, and it
    is spread wider than the camera's blur, which the step shows. A wall instead
    puts a plateau (the wall, at least 0.5 mm) between its two steps, and two
    steps are as wide as each other. So ``p`` is shading into ``q`` when the
    half-maximum spans of their gradient peaks are less than
    :data:`RAMP_WIDTH` times the step's width apart and ``p``'s peak is wider
    than ``q``'s by more than :data:`RAMP_WIDTH`, and by more than it is
    stronger: an edge both stronger and about as wide as the next (the fluid's
    edge before the recovery from a thin dark contact line) is the step.
    """
    p_in, p_out = _half_widths(g, p)
    q_in, q_out = _half_widths(g, q)
    q_width = q_in + q_out
    gap = (q - q_in) - (p + p_out)
    return gap < RAMP_WIDTH * q_width and p_in + p_out > max(RAMP_WIDTH, g[p] / g[q]) * q_width


def _edge_points(img: np.ndarray, center: np.ndarray, radius: float, cfg: DishDetectConfig, half: float | None = None,
                 *, polarity: int = 0, candidates: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strong radial edges along each ray near ``radius``.

    Parameters
    ----------
    img : numpy.ndarray, shape (H, W, C) float32
        With C > 1 edges are measured by the norm of the colour gradient and
        ``polarity`` must be 0.
    polarity : {0, -1, 1}
        0: edges of either sign; -1: only edges that fall going outward; 1: only rising ones.
    candidates : int
        Edges kept per ray: the strongest, or with more than one the strongest
        local maxima of the gradient (each at least 30% of the ray's strongest).
        A wall has two concentric edges of similar strength; with one edge per ray
        the inner edge wins on one side of the dish and the outer on the other,
        and a circle shifted by half the wall's width fits both (a 1 mm centre
        error); keeping both lets the fit find the concentric circles instead.

    Returns
    -------
    points : numpy.ndarray, shape (K, 2)
        Pixels.
    strength : numpy.ndarray, shape (K,)
        Edge contrast (gradient, levels per pixel).
    ray : numpy.ndarray, shape (K,) int
        The ray each point lies on.
    """
    angles = np.linspace(0, 2 * np.pi, cfg.n_rays, endpoint=False)
    half = max(6.0, (WALL_MAX_MM + MENISCUS_MAX_MM) * _px_per_mm(radius, cfg)) if half is None else half
    radii = np.arange(radius - half, radius + half, 0.5)
    cos, sin = np.cos(angles), np.sin(angles)
    profiles, inside = _radial_profiles(img, center, radii, cfg.n_rays)
    signed = np.gradient(profiles, axis=1)
    if img.shape[2] == 1:
        signed = signed[..., 0]
        grad = np.abs(signed) if polarity == 0 else np.clip(polarity * signed, 0, None)
    else:
        grad = np.linalg.norm(signed, axis=2)
    grad[~inside] = 0
    if candidates <= 1:
        rows = np.arange(len(angles))
        k = np.argmax(grad, axis=1)
    else:
        peak = np.zeros_like(grad, dtype=bool)
        peak[:, 1:-1] = (grad[:, 1:-1] >= grad[:, :-2]) & (grad[:, 1:-1] > grad[:, 2:])
        value = np.where(peak, grad, 0.0)
        order = np.argsort(-value, axis=1)[:, :candidates]
        top = np.take_along_axis(value, order, axis=1)
        keep = (top > 0) & (top >= 0.3 * top[:, :1])
        rows = np.broadcast_to(np.arange(len(angles))[:, None], order.shape)[keep]
        k = order[keep]
    strength = grad[rows, k]
    # Parabolic interpolation of the gradient peak for sub-sample accuracy.
    k_lo, k_hi = np.clip(k - 1, 0, len(radii) - 1), np.clip(k + 1, 0, len(radii) - 1)
    g0, g1, g2 = grad[rows, k_lo], strength, grad[rows, k_hi]
    denom = g0 - 2 * g1 + g2
    safe = np.where(np.abs(denom) > 1e-9, denom, 1.0)
    offset = np.where(np.abs(denom) > 1e-9, 0.5 * (g0 - g2) / safe, 0.0).clip(-0.5, 0.5)
    r_edge = radii[k] + offset * (radii[1] - radii[0])
    pts = np.column_stack([center[0] + r_edge * cos[rows], center[1] + r_edge * sin[rows]])
    valid = inside.all(axis=1)[rows] & (strength > 0)
    return pts[valid], strength[valid], rows[valid]


def _ray_noise(img: np.ndarray, center: np.ndarray, radius: float, cfg: DishDetectConfig) -> np.ndarray:
    """Robust deviation (1.4826 MAD, at least a quarter grey level per px) of the radial gradient along each ray.

    Sampled over the fluid and bench beside the rim (``img`` has one channel), so
    the few edge samples do not move it.
    """
    k = _px_per_mm(radius, cfg)
    reach = (WALL_MAX_MM + MENISCUS_MAX_MM) * k
    radii = np.r_[np.arange(radius - 2 * reach, radius - reach, 0.5), np.arange(radius + reach, radius + 2 * reach, 0.5)]
    profiles, inside = _radial_profiles(img, center, radii, cfg.n_rays)
    g = np.gradient(profiles[..., 0], axis=1)
    g = np.where(inside, g, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a ray wholly outside the image: all NaN
        mad = np.nanmedian(np.abs(g - np.nanmedian(g, axis=1, keepdims=True)), axis=1)
    return np.maximum(np.nan_to_num(1.4826 * mad, nan=np.inf), 0.25)


def _robust_circle(points: np.ndarray, inlier_px: float, rng: np.random.Generator, trials: int = 200,
                   rays: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC circle through ``points`` (N, 2), N >= 3, then least squares on the inliers.

    With ``rays`` (N,), the ray of each point when a ray holds several candidate
    edges, a circle is scored by the rays it passes through, not the points, so
    a ray's clutter cannot outvote another ray's edge.
    """
    n = len(points)
    # All trials at once: the circle through each random triple in closed form
    # (centred coordinates keep it well conditioned), residuals as a (trials, N) table.
    mean = points.mean(axis=0)
    q = points - mean
    idx = rng.integers(0, n, size=(trials, 3))
    idx = idx[(idx[:, 0] != idx[:, 1]) & (idx[:, 1] != idx[:, 2]) & (idx[:, 0] != idx[:, 2])]
    (ax, ay), (bx, by), (cx, cy) = (q[idx[:, j]].T for j in range(3))
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ok = np.abs(d) > 1e-9
    d = np.where(ok, d, 1.0)
    a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    ux, uy = ux[ok], uy[ok]
    r = np.hypot(ax[ok] - ux, ay[ok] - uy)
    inliers = np.abs(np.hypot(q[None, :, 0] - ux[:, None], q[None, :, 1] - uy[:, None]) - r[:, None]) < inlier_px * 2
    if rays is None:
        support = inliers.sum(axis=1)
    else:
        # Points come grouped by ray; a ray counts once however many of its candidates agree.
        order = np.argsort(rays, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(rays[order]) != 0])
        support = np.logical_or.reduceat(inliers[:, order], starts, axis=1).sum(axis=1)
    best = inliers[int(np.argmax(support))] if len(support) else np.zeros(n, bool)
    if best.sum() < 3:
        best[:] = True
    for _ in range(3):  # refit on inliers, re-select
        c, r = fit_circle(points[best])
        resid = np.abs(np.linalg.norm(points - c, axis=1) - r)
        best = resid < inlier_px
        if best.sum() < 3:
            break
    return c, r, best


def _hough_candidates(image: np.ndarray, cfg: DishDetectConfig) -> tuple[list[tuple[float, float, float]], float]:
    """Circles proposed by a Hough transform on a 400 px copy, in full-size pixels, and the downscale factor.

    Run on the brightness and on the image's two principal colour axes, pooled:
    a rim between two colours of similar brightness (saturated red on grey) shows
    in a colour axis only. Near-duplicates (the same dish found again, or the
    other edge of its wall) are dropped: the refinement finds the rim from either.
    """
    h, w = image.shape[:2]
    scale = 400.0 / max(h, w)
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32)
    if small.ndim == 2:
        channels = [small]
    else:
        flat = small.reshape(-1, 3)
        flat = flat[:: max(1, len(flat) // 20000)] - flat.mean(axis=0)
        axes = np.linalg.svd(flat, full_matrices=False)[2]
        channels = [cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)] + [small @ axes[i] for i in range(2)]
    short = min(small.shape[:2])
    found: list[tuple[float, float, float]] = []
    for ch in channels:
        ch = cv2.GaussianBlur(ch, (0, 0), 2.0)
        # Stretch contrast so a faint rim (dark medium, dim light) still passes Canny.
        lo, hi = np.percentile(ch, (1, 99))
        ch = np.clip((ch - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255).astype(np.uint8)
        n = 0
        for param1, param2 in ((80, 40), (50, 25), (30, 15)):
            circles = cv2.HoughCircles(
                ch, cv2.HOUGH_GRADIENT, dp=1.0, minDist=short / 8, param1=param1, param2=param2,
                minRadius=int(cfg.min_radius_frac * short), maxRadius=int(cfg.max_radius_frac * short),
            )
            if circles is not None:
                for cu, cv, r in circles[0][:6].tolist():
                    n += 1
                    if all(math.hypot(cu - a, cv - b) > 0.03 * r or abs(r - c) > 0.08 * r for a, b, c in found):
                        found.append((cu, cv, r))
            if n >= 3:
                break
    return [(cu / scale, cv / scale, r / scale) for cu, cv, r in found], scale


def detect_dish(image_bgr: np.ndarray, config: DishDetectConfig = DishDetectConfig(), *, rng: np.random.Generator | None = None) -> DishDetection:
    """Find the dish's rim (the fluid's edge at the inner wall) in one (median) image.

    Parameters
    ----------
    image_bgr : numpy.ndarray, shape (H, W, 3) or (H, W) uint8
    config : DishDetectConfig

    Returns
    -------
    DishDetection

    Raises
    ------
    InputError
        When no circle reaches ``config.min_quality``; the message says what was seen.
    """
    rng = rng or np.random.default_rng(0)
    h, w = image_bgr.shape[:2]
    candidates, _ = _hough_candidates(image_bgr, config)
    if not candidates:
        lo, hi = np.percentile(image_bgr, (1, 99))
        raise InputError(
            f"no circular dish rim found in the {w}x{h} image (no Hough circle of radius "
            f"{config.min_radius_frac * min(w, h):.0f}-{config.max_radius_frac * min(w, h):.0f} px; "
            f"its levels span {lo:.0f}-{hi:.0f}); give --center U V --radius R"
        )
    img = _as_float(image_bgr)
    # The rim is read off the median profile of the unsmoothed image: the median over
    # hundreds of rays is quiet already, and smoothing would merge a thin wall's two edges.
    raw = image_bgr.astype(np.float32).reshape(h, w, -1)
    n = config.n_rays
    best: DishDetection | None = None
    seen_best = ""
    for cu, cv, r in candidates:
        center, radius = np.array([cu, cv]), r
        # Two wide passes with several candidate edges per ray, in colour (the Hough
        # circle is coarse, and the wall's two edges must not be mixed): the centre.
        for _ in range(2):
            pts, _, rays = _edge_points(img, center, radius, config, candidates=4)
            if len(np.unique(rays)) < 0.2 * n:
                break
            center, radius, inl = _robust_circle(pts, config.inlier_px, rng, trials=600, rays=rays)
        else:
            # Then the rim itself, twice: the first narrow pass puts the centre right for the
            # second's median profile. The window stays inside the thinnest wall (0.5 mm).
            # Edges are measured along the rim step's own colour direction, and only
            # those of its sign count: the wall's other edge, or a meniscus rising the
            # other way, is not the rim.
            anchor = radius
            for _ in range(2):
                rim = _rim_step(raw, center, anchor, config)
                if rim is None:
                    break
                radius, direction = rim
                proj = (img @ direction.astype(np.float32))[..., None]
                half = max(2.5, 0.4 * _px_per_mm(radius, config))
                pts, strength, rays = _edge_points(proj, center, radius, config, half, polarity=1)
                if len(np.unique(rays)) < 0.2 * n:
                    break
                center, radius, inl = _robust_circle(pts, config.inlier_px, rng, rays=rays)
            else:
                # Score: the share of all rays that see a step of the rim's colour and sign on
                # the circle, MIN_SNR deviations above the gradients beside it on the same ray.
                noise = _ray_noise(proj, center, radius, config)
                step = inl & (strength >= MIN_SNR * noise[rays])
                quality = float(len(np.unique(rays[step])) / n)
                if best is None or quality > best.quality:
                    dish = DishCalibration(
                        center_px=(float(center[0]), float(center[1])), radius_px=float(radius),
                        diameter_mm=config.diameter_mm, image_size=(w, h), quality=quality, method="hough+edge-fit",
                    )
                    best = DishDetection(dish, quality, pts, inl)
                    on_circle = len(np.unique(rays[inl])) / n
                    seen_best = (f"the best circle, centre ({center[0]:.0f}, {center[1]:.0f}) px, radius {radius:.0f} px, "
                                 f"has a clear step on {quality:.0%} of its rays ({on_circle:.0%} with an edge on it)")
    if best is None or best.quality < config.min_quality:
        q = 0.0 if best is None else best.quality
        seen = seen_best or f"{len(candidates)} Hough circle(s), none with edges on a fifth of its rays"
        raise InputError(
            f"no convincing dish rim found (best quality {q:.2f} < {config.min_quality}): {seen}; "
            "check the image, or give --center U V --radius R"
        )
    return best


def draw_dish_preview(image_bgr: np.ndarray, detection: DishDetection | None, dish: DishCalibration) -> np.ndarray:
    """The image with the fitted circle, its centre, and the edge points (green inliers, red outliers)."""
    out = image_bgr.copy()
    c = (int(round(dish.center_px[0] * 16)), int(round(dish.center_px[1] * 16)))
    cv2.circle(out, c, int(round(dish.radius_px * 16)), (0, 255, 255), 2, cv2.LINE_AA, shift=4)
    cv2.drawMarker(out, (int(dish.center_px[0]), int(dish.center_px[1])), (0, 255, 255), cv2.MARKER_CROSS, 30, 2)
    if detection is not None:
        for p, ok in zip(detection.edge_points, detection.inliers):
            cv2.circle(out, (int(p[0]), int(p[1])), 2, (0, 200, 0) if ok else (0, 0, 255), -1)
    q = "manual" if dish.quality is None else f"quality {dish.quality:.2f}"
    text = f"centre ({dish.center_px[0]:.1f}, {dish.center_px[1]:.1f}) px  radius {dish.radius_px:.1f} px  {q}"
    cv2.putText(out, text, (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, text, (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2, cv2.LINE_AA)
    return out
