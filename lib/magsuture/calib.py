"""Find the Petri dish's inner rim in a video or image (``msx calibrate-dish``).

Method: the per-pixel median of several frames removes the moving needle and
most transient glare; a Hough circle transform on a downscaled copy proposes
candidates; each candidate is refined to sub-pixel accuracy by finding, along
``n_rays`` radial rays, the strongest brightness edge near the proposed radius,
and fitting a circle to those edge points robustly (RANSAC over algebraic
fits, then least squares on the inliers). Blood, tissue and glare hide parts
of the rim; the rays they spoil become outliers. The quality score is the
fraction of rays whose edge agrees with the fitted circle, weighted by edge
contrast; below ``min_quality`` there is no convincing circle and the caller
is told so instead of getting a wrong calibration.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.frames import DISH_DIAMETER_MM, DishCalibration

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
    search_frac : float
        Half-width of the radial search window as a fraction of the radius.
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
    search_frac: float = 0.12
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
        fracs = (self.min_radius_frac, self.max_radius_frac, self.search_frac, self.inlier_px)
        if not all(math.isfinite(x) and x > 0 for x in fracs) or self.min_radius_frac >= self.max_radius_frac:
            raise InputError(f"radius fractions, search_frac and inlier_px must be positive (min < max radius), got {fracs}")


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


def _radial_profiles(gray: np.ndarray, center: np.ndarray, radii: np.ndarray, n_rays: int) -> tuple[np.ndarray, np.ndarray]:
    """Brightness along ``n_rays`` rays at ``radii``: profiles (n_rays, R) and an inside-image mask."""
    h, w = gray.shape
    angles = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    map_x = (center[0] + radii[None, :] * np.cos(angles)[:, None]).astype(np.float32)
    map_y = (center[1] + radii[None, :] * np.sin(angles)[:, None]).astype(np.float32)
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    return cv2.remap(gray, map_x, map_y, cv2.INTER_LINEAR), inside


def _innermost_rim(gray: np.ndarray, center: np.ndarray, radius: float, cfg: DishDetectConfig) -> tuple[float, int]:
    """Radius of the innermost strong concentric edge in ``[0.88 r, 1.04 r]``, and its polarity.

    A dish wall has two edges (liquid/wall and wall/outside) and the outer one,
    often a bright highlight, is usually the stronger; the calibration wants the
    inner one. The angular median of the radial profiles suppresses blood, tissue
    and glare, leaving only what is concentric. Under a ring light the liquid's
    edge is a meniscus, bright, meeting the darker wall: a step that falls going
    outward, while the meniscus itself only ramps up. So the innermost falling
    edge at least 15% as strong as the strongest falling edge is taken: behind
    a bright wall highlight under heavy blood the meniscus step can be a fifth of
    the outer edge's (a 20% floor took the outer wall in 1 of 160 rendered
    1280 x 1024 scenes, a 1.5 mm radius error; 40% in 12%), while the concentric
    ripple inside the dish (shadow, dust, blood thinning at the wall) peaks below
    15%. Where no strong falling edge exists (a dark dish on a bright table
    has one rising edge), the innermost edge at least 60% as strong
    as the strongest of either sign.

    Returns
    -------
    radius : float
        Pixels.
    polarity : int
        -1 when the edge falls going outward (the meniscus meeting the wall), 0
        when it was chosen regardless of sign; the last refinement looks for
        edges of this polarity only, since a meniscus that rises steeply out of
        dark blood a few pixels inside the rim can be the stronger edge of the two.
    """
    radii = np.arange(0.88 * radius, 1.04 * radius, 0.5)
    profiles, inside = _radial_profiles(gray, center, radii, cfg.n_rays)
    ok = inside.all(axis=1)
    if ok.sum() < 0.2 * cfg.n_rays:
        return radius, 0
    median = np.median(profiles[ok], axis=0)
    signed = np.gradient(median)

    def innermost_peak(g: np.ndarray, fraction: float) -> int | None:
        floor = fraction * g.max()
        peaks = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:]) & (g[1:-1] >= floor)) + 1
        return int(peaks[0]) if len(peaks) else None

    falling = np.clip(-signed, 0, None)
    k = innermost_peak(falling, 0.15) if falling.max() >= 0.3 * np.abs(signed).max() else None
    if k is not None:
        return float(radii[k]), -1
    k = innermost_peak(np.abs(signed), 0.6)
    return (float(radii[k]) if k is not None else radius), 0


def _edge_points(gray: np.ndarray, center: np.ndarray, radius: float, cfg: DishDetectConfig, half: float | None = None,
                 *, polarity: int = 0, candidates: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strong radial edges along each ray near ``radius``.

    Parameters
    ----------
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
        Edge contrast over the median gradient along its ray (a signal-to-noise ratio).
    ray : numpy.ndarray, shape (K,) int
        The ray each point lies on.
    """
    h, w = gray.shape
    angles = np.linspace(0, 2 * np.pi, cfg.n_rays, endpoint=False)
    half = max(6.0, cfg.search_frac * radius) if half is None else half
    radii = np.arange(radius - half, radius + half, 0.5)
    cos, sin = np.cos(angles), np.sin(angles)
    map_x = (center[0] + radii[None, :] * cos[:, None]).astype(np.float32)
    map_y = (center[1] + radii[None, :] * sin[:, None]).astype(np.float32)
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    profiles = cv2.remap(gray, map_x, map_y, cv2.INTER_LINEAR)
    signed = np.gradient(profiles, axis=1)
    magnitude = np.abs(signed)
    grad = magnitude if polarity == 0 else np.clip(polarity * signed, 0, None)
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
    # Edge strength relative to the typical gradient along the ray: a signal-to-noise ratio.
    background = np.median(magnitude, axis=1) + 1e-6
    return pts[valid], (strength / background[rows])[valid], rows[valid]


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


def detect_dish(image_bgr: np.ndarray, config: DishDetectConfig = DishDetectConfig(), *, rng: np.random.Generator | None = None) -> DishDetection:
    """Find the dish's inner rim in one (median) image.

    Parameters
    ----------
    image_bgr : numpy.ndarray, shape (H, W, 3) uint8
    config : DishDetectConfig

    Returns
    -------
    DishDetection

    Raises
    ------
    InputError
        When no circle reaches ``config.min_quality``.
    """
    rng = rng or np.random.default_rng(0)
    h, w = image_bgr.shape[:2]
    gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY) if image_bgr.ndim == 3 else image_bgr
    gray_f = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.5)
    scale = 400.0 / max(h, w)
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), 2.0)
    # Stretch contrast so a faint rim (dark medium, dim light) still passes Canny.
    lo, hi = np.percentile(small, (1, 99))
    small = np.clip((small.astype(np.float32) - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255).astype(np.uint8)
    short = min(small.shape)
    candidates = []
    for param1, param2 in ((80, 40), (50, 25), (30, 15)):
        circles = cv2.HoughCircles(
            small, cv2.HOUGH_GRADIENT, dp=1.0, minDist=short / 8, param1=param1, param2=param2,
            minRadius=int(config.min_radius_frac * short), maxRadius=int(config.max_radius_frac * short),
        )
        if circles is not None:
            candidates.extend(circles[0][:6].tolist())
        if len(candidates) >= 3:
            break
    if not candidates:
        raise InputError("no circular dish rim found in the image (no Hough circle); give --center U V --radius R")
    best: DishDetection | None = None
    for cu, cv, r in candidates:
        center = np.array([cu, cv]) / scale
        radius = r / scale
        # Two wide passes with several candidate edges per ray (the Hough circle is
        # coarse, and the wall's two edges must not be mixed); then the inner edge alone,
        # twice: the wide passes can leave the centre a few pixels off, which smears a
        # faint inner edge out of the median profile, and the first narrow pass (on
        # whichever concentric edge was found) puts the centre right for the second.
        polarity = 0
        for half in (None, None, "inner", "inner"):
            candidates = 4 if half is None else 1
            if half == "inner":
                # The centre is right by now (both wall edges share it); move to the inner edge.
                radius, polarity = _innermost_rim(gray_f, center, radius, config)
                half = max(3.0, 0.012 * radius)
            pts, strength, rays = _edge_points(gray_f, center, radius, config, half, polarity=polarity,
                                               candidates=candidates)
            if len(np.unique(rays)) < 0.2 * config.n_rays:
                break
            # With one edge per ray, scoring by rays is scoring by points; many candidates need more trials.
            center, radius, inl = _robust_circle(pts, config.inlier_px, rng, trials=600 if candidates > 1 else 200,
                                                 rays=rays)
            if half is None:
                # Edge contrast against the wide window's typical gradient (the narrow
                # window of the last pass is mostly edge and would understate it).
                snr = np.median(strength[inl]) if inl.any() else 0.0
        else:
            # Score: share of rays agreeing with the circle, discounted for edges barely above noise.
            quality = float(inl.sum() / config.n_rays * min(1.0, snr / 4.0))
            if best is None or quality > best.quality:
                dish = DishCalibration(
                    center_px=(float(center[0]), float(center[1])), radius_px=float(radius),
                    diameter_mm=config.diameter_mm, image_size=(w, h), quality=quality, method="hough+edge-fit",
                )
                best = DishDetection(dish, quality, pts, inl)
    if best is None or best.quality < config.min_quality:
        q = 0.0 if best is None else best.quality
        raise InputError(
            f"no convincing dish rim found (best quality {q:.2f} < {config.min_quality}); "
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
