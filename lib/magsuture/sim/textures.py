"""Procedural textures and the static layers of the synthetic bench, computed once per video.

Noise primitives (fractal value noise, directional noise, domain warps,
signed distances to segments and polygons), the material maps built from them
(the surface under the dish, the blood's optical density, a tissue plate, the
illumination gain) and :func:`build_static_layers`, which stacks them into what
:mod:`magsuture.sim.render` composites the moving needle into. Everything
returns float32 arrays; colours are BGR in [0, 1]. Randomness comes only from
the ``rng`` argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from magsuture.geometry import DishCalibration
from magsuture.sim.scene import Background, Blood, DishLook, Lighting, Scene, TissueSlab

__all__ = [
    "PixelGrid",
    "smoothstep",
    "fbm_noise",
    "directional_noise",
    "domain_warp",
    "segment_distance",
    "polygon_signed_distance",
    "background_map",
    "polyline_distance",
    "blood_density_map",
    "TissuePatch",
    "tissue_patch",
    "illumination_gain",
    "StaticLayers",
    "build_static_layers",
]


@dataclass(frozen=True)
class PixelGrid:
    """Pixel centres of a frame and their dish coordinates, as broadcastable axes.

    ``u`` has shape (1, W), ``v`` (H, 1); ``x_mm`` (1, W) and ``y_mm`` (H, 1) are
    the same pixels in the dish frame (the mapping is separable).
    """

    u: np.ndarray
    v: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    px_per_mm: float

    @classmethod
    def of(cls, dish: DishCalibration, width: int, height: int) -> "PixelGrid":
        u = np.arange(width, dtype=float)
        v = np.arange(height, dtype=float)
        cu, cv = dish.center_px
        x = dish.px_to_mm(np.column_stack([u, np.full(width, cv)]))[:, 0]
        y = dish.px_to_mm(np.column_stack([np.full(height, cu), v]))[:, 1]
        return cls(u[None, :].astype(np.float32), v[:, None].astype(np.float32),
                   x[None, :].astype(np.float32), y[:, None].astype(np.float32), dish.px_per_mm)

    @property
    def shape(self) -> tuple[int, int]:
        return self.v.shape[0], self.u.shape[1]

    def box_mm(self, x_mm: float, y_mm: float, half_mm: float) -> tuple[slice, slice] | None:
        """Rows and columns of the pixels within ``half_mm`` of ``(x_mm, y_mm)`` in both axes, or None."""
        cols = np.flatnonzero(np.abs(self.x_mm[0] - x_mm) <= half_mm)
        rows = np.flatnonzero(np.abs(self.y_mm[:, 0] - y_mm) <= half_mm)
        if cols.size == 0 or rows.size == 0:
            return None
        return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)

    def radius_mm(self) -> np.ndarray:
        """Distance of every pixel from the dish centre, (H, W) mm."""
        return np.sqrt(self.x_mm**2 + self.y_mm**2)


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``edge0`` to 1 at ``edge1``."""
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _octave(shape: tuple[int, int], scale: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    sy, sx = max(scale[0], 1.0), max(scale[1], 1.0)
    gh, gw = int(math.ceil(h / sy)) + 3, int(math.ceil(w / sx)) + 3
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    up = cv2.resize(grid, (int(round(gw * sx)), int(round(gh * sy))), interpolation=cv2.INTER_CUBIC)
    oy, ox = int(rng.integers(0, max(1, up.shape[0] - h))), int(rng.integers(0, max(1, up.shape[1] - w)))
    tile = up[oy:oy + h, ox:ox + w]
    return tile / max(float(tile[:: max(1, h // 64), :: max(1, w // 64)].std()), 1e-6)


def fbm_noise(
    shape: tuple[int, int],
    scale_px: float | tuple[float, float],
    rng: np.random.Generator,
    *,
    octaves: int = 4,
    persistence: float = 0.5,
) -> np.ndarray:
    """Fractal value noise of about zero mean and unit standard deviation.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` of the result.
    scale_px : float or (float, float)
        Feature size of the coarsest octave in pixels, ``(rows, columns)`` if anisotropic.
    rng : numpy.random.Generator
    octaves : int
        Each octave halves the feature size.
    persistence : float
        Amplitude ratio between successive octaves.

    Returns
    -------
    numpy.ndarray, shape (H, W), float32
    """
    sy, sx = (scale_px, scale_px) if np.isscalar(scale_px) else scale_px  # type: ignore[misc]
    out = np.zeros(shape, np.float32)
    amp, norm = 1.0, 0.0
    for _ in range(octaves):
        out += amp * _octave(shape, (float(sy), float(sx)), rng)
        norm += amp * amp
        amp *= persistence
        sy, sx = sy / 2.0, sx / 2.0
    return out / math.sqrt(norm)


def directional_noise(
    shape: tuple[int, int],
    scale_along_px: float,
    scale_across_px: float,
    angle: float,
    rng: np.random.Generator,
    *,
    octaves: int = 3,
) -> np.ndarray:
    """Noise stretched along the image direction ``angle`` (radians, from +u towards +v): fibres, grain."""
    h, w = shape
    d = int(math.ceil(math.hypot(h, w))) + 4
    big = fbm_noise((d, d), (scale_across_px, scale_along_px), rng, octaves=octaves)
    m = cv2.getRotationMatrix2D((d / 2.0, d / 2.0), -math.degrees(angle), 1.0)
    rot = cv2.warpAffine(big, m, (d, d), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    y0, x0 = (d - h) // 2, (d - w) // 2
    return np.ascontiguousarray(rot[y0:y0 + h, x0:x0 + w])


def domain_warp(field: np.ndarray, dx_px: np.ndarray, dy_px: np.ndarray) -> np.ndarray:
    """Resample ``field`` at each pixel displaced by ``(dx_px, dy_px)``: swirls and streaks."""
    h, w = field.shape[:2]
    mx = (np.arange(w, dtype=np.float32)[None, :] + dx_px).astype(np.float32)
    my = (np.arange(h, dtype=np.float32)[:, None] + dy_px).astype(np.float32)
    return cv2.remap(field, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def segment_distance(x: np.ndarray, y: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Distance from points ``(x, y)`` (broadcastable arrays) to the segment ``p0``-``p1``."""
    dx, dy = float(p1[0] - p0[0]), float(p1[1] - p0[1])
    length2 = dx * dx + dy * dy
    px, py = x - float(p0[0]), y - float(p0[1])
    t = np.clip((px * dx + py * dy) / length2, 0.0, 1.0) if length2 > 0 else 0.0
    return np.sqrt((px - t * dx) ** 2 + (py - t * dy) ** 2)


def polygon_signed_distance(x: np.ndarray, y: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Signed distance from points to a simple polygon: negative inside, positive outside.

    Parameters
    ----------
    x, y : array_like
        Point coordinates, broadcastable to one shape.
    polygon : array_like, shape (K, 2)
        Vertices in the same unit, in order (either orientation), K >= 3.

    Returns
    -------
    numpy.ndarray
        Distances in the points' unit, shape of ``x + y``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    dist = np.full(np.broadcast(x, y).shape, np.inf)
    inside = np.zeros(dist.shape, bool)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        dist = np.minimum(dist, segment_distance(x, y, a, b))
        # Even-odd crossing test along +x.
        straddles = (a[1] > y) != (b[1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= straddles & (x < x_cross)
    return np.where(inside, -dist, dist)


def background_map(grid: PixelGrid, dish: DishCalibration, background: Background, dish_look: DishLook,
                   rng: np.random.Generator) -> np.ndarray:
    """The surface under and around the dish, as the camera would see it without the dish's contents.

    Returns
    -------
    numpy.ndarray, shape (H, W, 3), float32 BGR
    """
    h, w = grid.shape
    k = grid.px_per_mm
    radius_mm = dish.radius_mm
    colour = np.asarray(background.colour_bgr, np.float32)
    grain = fbm_noise((h, w), background.texture_scale_mm * k, rng, octaves=3)
    broad = fbm_noise((h, w), 35.0 * k, rng, octaves=2)
    shade = 1.0 + background.texture_strength * grain + 0.035 * broad
    if background.kind == "wood":
        fibres = directional_noise((h, w), 30.0 * k, 1.2 * k, background.line_angle, rng, octaves=4)
        shade = shade * (1.0 + 0.07 * fibres)
    elif background.kind == "brushed_steel":
        # Shift only: fine parallel brushing marks.
        fibres = directional_noise((h, w), 25.0 * k, 0.25 * k, background.line_angle, rng, octaves=3)
        shade = shade * (1.0 + 0.09 * fibres)
    elif background.kind == "blue_drape":
        # Shift only: a woven drape, a fine crossed weave.
        c, s = math.cos(background.line_angle), math.sin(background.line_angle)
        a, b = (grid.x_mm * c + grid.y_mm * s) * k, (-grid.x_mm * s + grid.y_mm * c) * k
        weave = np.sin(2 * math.pi * a / max(2.0, 0.6 * k)) * np.sin(2 * math.pi * b / max(2.0, 0.6 * k))
        shade = shade * (1.0 + 0.05 * weave)
    img = colour[None, None, :] * shade[..., None]
    if background.line_spacing_mm > 0:
        c, s = math.cos(background.line_angle), math.sin(background.line_angle)
        along = grid.x_mm * c + grid.y_mm * s
        across = -grid.x_mm * s + grid.y_mm * c
        sp = background.line_spacing_mm
        if background.kind == "mat":
            # Cutting-mat grid: thin light lines every spacing in both directions.
            half = 0.09
            d = np.maximum(np.abs((along % sp) - sp / 2), np.abs((across % sp) - sp / 2)) - (sp / 2 - half)
            line = (np.clip(0.5 + d * k, 0.0, 1.0) * 0.7)[..., None]
            img = img * (1 - line) + np.asarray(background.line_colour_bgr, np.float32) * line
        else:
            # Layer lines of a 3D print: a faint ripple.
            img = img * (1.0 + 0.03 * np.sin(2 * math.pi * across / sp))[..., None]
    r = grid.radius_mm()
    if background.coils_visible:
        for ax, ay in ((1, 0), (0, 1), (-1, 0), (0, -1)):
            dist = background.coil_distance_mm
            d = np.sqrt((grid.x_mm - ax * dist) ** 2 + (grid.y_mm - ay * dist) ** 2)
            inside = np.clip(0.5 + (background.coil_radius_mm - d) * k, 0.0, 1.0)
            if not np.any(inside > 0):
                continue
            rel = d / background.coil_radius_mm
            # The coil's end cap: a bore, a flange ring, a faint ring of windings under lacquer.
            cap = np.where(rel < 0.3, 0.4, np.where(rel > 0.88, 1.2, 1.0)) * (1.0 - 0.2 * rel) * (1.0 + 0.06 * grain)
            coil = np.asarray(background.coil_colour_bgr, np.float32) * cap[..., None]
            img = img * (1 - inside[..., None]) + coil * inside[..., None]
    # The dish and its wall shade the surface under the ring light.
    outer = radius_mm + dish_look.wall_width_mm
    shadow = np.where(r > outer, np.exp(-np.maximum(r - outer, 0) / dish_look.shadow_width_mm),
                      0.4 * np.exp(-np.maximum(radius_mm - r, 0) / dish_look.shadow_width_mm))
    img = img * (1.0 - dish_look.shadow_strength * shadow)[..., None]
    # Dust and lint on the dish bottom.
    n_dust = int(dish_look.dust_density * 3.0 * radius_mm)
    if n_dust:
        specks = np.zeros((h, w), np.float32)
        rr = radius_mm * np.sqrt(rng.random(n_dust))
        a = rng.uniform(-math.pi, math.pi, n_dust)
        at_px = dish.mm_to_px(np.column_stack([rr * np.cos(a), rr * np.sin(a)]))
        for (pu, pv), size, dark in zip(at_px, rng.uniform(0.04, 0.2, n_dust), rng.uniform(0.15, 0.6, n_dust)):
            cv2.circle(specks, (int(round(pu)), int(round(pv))), max(1, int(round(size * k))), float(dark), -1,
                       cv2.LINE_AA)
        specks = cv2.GaussianBlur(specks, (0, 0), 0.6)
        img = img * (1.0 - specks)[..., None]
    return img.astype(np.float32)


def polyline_distance(grid: PixelGrid, points_mm, pad_mm: float):
    """Distance (mm) of the pixels around a polyline to it, over the box within ``pad_mm`` of its points, or None."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    box = grid.box_mm(float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2), float((hi - lo).max() / 2 + pad_mm))
    if box is None:
        return None, None
    gx, gy = grid.x_mm[:, box[1]], grid.y_mm[box[0], :]
    d = np.full((box[0].stop - box[0].start, box[1].stop - box[1].start), np.inf, np.float32)
    for a, b in zip(pts[:-1], pts[1:]):
        d = np.minimum(d, segment_distance(gx, gy, a, b))
    return box, d


def blood_density_map(grid: PixelGrid, blood: Blood, radius_mm: float, rng: np.random.Generator,
                      paths: tuple = ()) -> np.ndarray:
    """Optical density of the fake blood: soft clouds, swirled streaks and clots, zero outside the dish.

    ``paths`` are more streaks as polylines, ``(points_mm, width_mm, density)`` (the ``shift``
    appearance's curved ones); drawn like the straight ones, then swirled with them.

    Returns
    -------
    numpy.ndarray, shape (H, W), float32
        Density in the units of :attr:`Blood.density` (0 where there is no blood).
    """
    h, w = grid.shape
    if blood.level == "none":
        return np.zeros((h, w), np.float32)
    k = grid.px_per_mm
    scale = blood.feature_scale_mm * k
    base = fbm_noise((h, w), scale, rng, octaves=4, persistence=0.45)
    r = grid.radius_mm()
    inside = r < radius_mm
    sample = base[inside][:: max(1, int(inside.sum()) // 20000)]
    threshold = float(np.quantile(sample, 1.0 - blood.coverage)) if blood.coverage > 0 else float(sample.max())
    clouds = smoothstep(threshold - 1.0, threshold + 0.8, base)
    for x0, y0, x1, y1, width, dens in blood.streaks:
        d = segment_distance(grid.x_mm, grid.y_mm, np.array([x0, y0]), np.array([x1, y1]))
        clouds += (dens / max(blood.density, 1e-6)) * np.exp(-(d / width) ** 2)
    for points, width, dens in paths:
        box, d = polyline_distance(grid, points, 3.0 * width + 1.0)
        if box is not None:
            clouds[box] += (dens / max(blood.density, 1e-6)) * np.exp(-(d / width) ** 2)
    # Stirring drags clouds and streaks into swirls.
    warp = blood.swirl * scale
    clouds = domain_warp(clouds.astype(np.float32), warp * fbm_noise((h, w), scale * 2.5, rng, octaves=1),
                         warp * fbm_noise((h, w), scale * 2.5, rng, octaves=1))
    fine = fbm_noise((h, w), max(2.0, scale / 6.0), rng, octaves=3)
    mixed = blood.haze_fraction + (1.0 - blood.haze_fraction) * clouds
    # Blood poured in one place stays denser there: a broad swell over the clouds.
    swell = 0.55 + 0.45 * smoothstep(-1.2, 1.2, fbm_noise((h, w), 3.0 * scale, rng, octaves=2))
    density = blood.density * mixed * swell * np.clip(1.0 + 0.15 * fine, 0.5, None)
    for cx, cy, radius, dens in blood.clots:
        box = grid.box_mm(cx, cy, 1.6 * radius)
        if box is None:
            continue
        d = np.sqrt((grid.x_mm[:, box[1]] - cx) ** 2 + (grid.y_mm[box[0], :] - cy) ** 2)
        lobes = fbm_noise(d.shape, max(2.0, 0.8 * radius * k), rng, octaves=3)
        edge = radius * (1.0 + 0.25 * lobes + 0.05 * fine[box])
        density[box] += dens * smoothstep(0.0, 0.35 * radius, edge - d)
    # The blood thins out in the meniscus at the wall and stops there.
    density *= smoothstep(radius_mm, radius_mm - 1.0, r)
    return density.astype(np.float32)


@dataclass(frozen=True)
class TissuePatch:
    """One tissue plate rasterised over its bounding box ``rows`` x ``cols`` (slices of the frame).

    ``signed_distance_px`` is negative under the plate; ``colour`` (h, w, 3) its
    lit surface; ``sheen`` (h, w) additive wet highlights; ``shadow`` (h, w) the
    fraction of light it takes from the surface beside it.
    """

    rows: slice
    cols: slice
    signed_distance_px: np.ndarray
    colour: np.ndarray
    sheen: np.ndarray
    shadow: np.ndarray


def tissue_patch(grid: PixelGrid, dish: DishCalibration, slab: TissueSlab, blood_scatter_bgr: tuple,
                 rng: np.random.Generator, *, margin_mm: float = 6.0) -> TissuePatch | None:
    """Rasterise one plate: exact signed distance to its cut edges, a thick wet textured surface.

    Returns None when the plate lies outside the frame.
    """
    h, w = grid.shape
    k = grid.px_per_mm
    poly_px = dish.mm_to_px(slab.polygon_array_mm())
    margin = margin_mm * k
    u0, v0 = (int(max(0, math.floor(c - margin))) for c in poly_px.min(axis=0))
    u1, v1 = int(min(w, math.ceil(poly_px[:, 0].max() + margin))), int(min(h, math.ceil(poly_px[:, 1].max() + margin)))
    if u1 <= u0 or v1 <= v0:
        return None
    rows, cols = slice(v0, v1), slice(u0, u1)
    sd = polygon_signed_distance(grid.u[:, cols], grid.v[rows, :], poly_px).astype(np.float32)
    shape = sd.shape
    s = slab.texture_scale_mm * k
    # Thickness and bumps of the moulded plate, mottling, pores, a grain of fibres.
    bumps = fbm_noise(shape, 9.0 * k, rng, octaves=4)
    mottle = fbm_noise(shape, 2.0 * s, rng, octaves=4)
    pores = fbm_noise(shape, max(1.2, 0.12 * k), rng, octaves=1)
    fibres = directional_noise(shape, 5.0 * s, 0.6 * s, slab.fibre_angle, rng, octaves=2)
    t = slab.texture_strength
    # A plate lies a little tilted: a gentle ramp of brightness across it.
    tilt = rng.normal(0.0, 0.08, 2) / max(1.0, float(np.ptp(poly_px)))
    ramp = (grid.u[:, cols] - poly_px[:, 0].mean()) * tilt[0] + (grid.v[rows, :] - poly_px[:, 1].mean()) * tilt[1]
    shade = 1.0 + 0.12 * bumps + t * (0.7 * mottle + 0.35 * fibres) + 0.05 * pores + ramp
    colour = np.asarray(slab.colour_bgr, np.float32)[None, None, :] * shade[..., None]
    stain = (slab.stain * smoothstep(0.2, 1.4, fbm_noise(shape, 6.0 * k, rng, octaves=4)))[..., None]
    colour = colour * (1 - stain) + np.asarray(blood_scatter_bgr, np.float32) * 0.8 * stain
    band = max(slab.edge_band_mm * k, 1.0)
    # The cut edge is rounded and uneven: here it catches the ring light, there its grazing-lit
    # face shows dark; the top surface darkens a little before it.
    uneven = smoothstep(-0.6, 1.2, fbm_noise(shape, 4.0 * k, rng, octaves=3))
    rim = (smoothstep(-band, -0.4 * band, sd) * (1.0 - smoothstep(-0.25 * band, 0.5, sd)) * uneven)[..., None]
    colour = colour * (1 - 0.18 * rim) + np.asarray(slab.edge_colour_bgr, np.float32) * 0.18 * rim
    face = (smoothstep(-0.5 * band, 0.0, sd) * (0.4 + 0.6 * (1.0 - uneven)))[..., None]
    colour *= 1.0 - 0.3 * face
    colour *= (1.0 - 0.15 * smoothstep(-4.0 * band, -band, sd) * (1.0 - smoothstep(-band, -0.5 * band, sd)))[..., None]
    wet = fbm_noise(shape, 3.0 * k, rng, octaves=3)
    sparkle = fbm_noise(shape, max(1.5, 0.2 * k), rng, octaves=1)
    sheen = slab.wetness * (0.15 * smoothstep(0.8, 2.4, wet + 0.5 * bumps) + 0.5 * smoothstep(2.6, 3.3, sparkle))
    sheen = sheen + 0.25 * slab.wetness * np.exp(-((sd + 0.55 * band) / (0.25 * band)) ** 2)
    sheen = cv2.GaussianBlur((sheen * (sd < 0)).astype(np.float32), (0, 0), 0.7)
    shadow = slab.shadow_strength * np.exp(-np.maximum(sd, 0.0) / (1.8 * k)) * (sd > -0.5)
    return TissuePatch(rows, cols, sd, colour.astype(np.float32), sheen, shadow.astype(np.float32))


def illumination_gain(grid: PixelGrid, lighting: Lighting, radius_mm: float, cast_bgr: tuple) -> np.ndarray:
    """Relative exposure of every pixel: ring-light fall-off, gradient, vignetting, white balance, cast.

    Returns
    -------
    numpy.ndarray, shape (H, W, 3), float32
    """
    h, w = grid.shape
    lx, ly = lighting.light_center_mm
    r_light = np.sqrt((grid.x_mm - lx) ** 2 + (grid.y_mm - ly) ** 2) / radius_mm
    illum = 1.0 - lighting.falloff * np.clip(r_light, 0, 1.6) ** 2
    gu = (grid.u - (w - 1) / 2.0) / (w / 2.0)
    gv = (grid.v - (h - 1) / 2.0) / (h / 2.0)
    illum = illum * (1.0 + lighting.gradient[0] * gu + lighting.gradient[1] * gv)
    r_img2 = (gu**2 * (w / 2.0) ** 2 + gv**2 * (h / 2.0) ** 2) / ((w / 2.0) ** 2 + (h / 2.0) ** 2)
    # cos^4-like optical vignetting, normalised to ``vignetting`` loss in the corners.
    illum = illum * (1.0 - lighting.vignetting * r_img2**1.5)
    colour = np.asarray(lighting.white_balance_bgr, np.float32) * np.asarray(cast_bgr, np.float32) * lighting.intensity
    return (illum[..., None] * colour[None, None, :]).astype(np.float32)


@dataclass(frozen=True)
class StaticLayers:
    """The parts of a video's frames that do not move, relative to the needle at the dish bottom.

    A frame before the camera is ``below * transmit + emit`` where ``below`` is
    ``bottom`` with the needle and thread painted in. Arrays are (H, W, 3)
    float32 except ``tissue_mask`` (H, W) bool: pixel centres under tissue.
    """

    bottom: np.ndarray
    transmit: np.ndarray
    emit: np.ndarray
    tissue_mask: np.ndarray


class _Stack:
    """Accumulates layers over the needle as one affine map ``x -> x * transmit + emit``."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.transmit = np.ones(shape + (3,), np.float32)
        self.emit = np.zeros(shape + (3,), np.float32)

    def over(self, t, e=None, where: tuple[slice, slice] = (slice(None), slice(None))) -> None:
        """Put a layer of transmission ``t`` and own light ``e`` over everything so far (within ``where``)."""
        self.transmit[where] *= t
        self.emit[where] *= t
        if e is not None:
            self.emit[where] += e


def _box(grid: PixelGrid, center_mm, radius_mm: float) -> tuple[slice, slice] | None:
    return grid.box_mm(float(center_mm[0]), float(center_mm[1]), radius_mm + 1.0 / grid.px_per_mm)


def _edge_alpha(grid: PixelGrid, dish: DishCalibration, edge: tuple):
    x0, y0, x1, y1, width = edge[:5]
    box = _box(grid, ((x0 + x1) / 2, (y0 + y1) / 2), math.hypot(x1 - x0, y1 - y0) / 2 + width + 1.0)
    if box is None:
        return None, None
    rows, cols = box
    k = grid.px_per_mm
    gx, gy = grid.x_mm[:, cols], grid.y_mm[rows, :]
    d_px = segment_distance(gx, gy, np.array([x0, y0]), np.array([x1, y1])) * k
    half = max(width * k / 2.0, 0.5)
    # Position along the line: fibres and scratches fade in and out and vary along their length.
    length = max(math.hypot(x1 - x0, y1 - y0), 1e-6)
    t = ((gx - x0) * (x1 - x0) + (gy - y0) * (y1 - y0)) / length
    fade = smoothstep(0.0, 1.5, t) * smoothstep(length, length - 1.5, t)
    fade = fade * (0.7 + 0.3 * np.sin(t * 0.9 + edge[4] * 50.0))
    # Lines thinner than a pixel keep their contrast-times-width, as an optical image does.
    alpha = edge[8] * min(1.0, width * k) * np.clip(0.5 + half - d_px, 0.0, 1.0) * fade
    return box, alpha[..., None].astype(np.float32)


def build_static_layers(scene: Scene, grid: PixelGrid, rng: np.random.Generator) -> StaticLayers:
    """Every layer of the scene except the needle and its thread, once per video.

    From the bottom: the surface seen through the dish (with scratches);
    above the needle: medium, blood, tissue with shadows, blood over tissue,
    fibres, bubbles, meniscus and wall, reflections, glare; then the light.
    """
    dish, k = scene.dish, grid.px_per_mm
    h, w = grid.shape
    radius = dish.radius_mm
    bottom = background_map(grid, dish, scene.background, scene.dish_look, rng)
    for edge in scene.distractors.edges:
        if edge[9] == 0:
            box, alpha = _edge_alpha(grid, dish, edge)
            if box is not None:
                bottom[box] = bottom[box] * (1 - alpha) + np.asarray(edge[5:8], np.float32) * alpha
    r = grid.radius_mm()
    phi = np.arctan2(grid.y_mm, grid.x_mm)
    in_dish = np.clip(0.5 + (radius - r) * k, 0.0, 1.0)[..., None]
    stack = _Stack((h, w))

    med = scene.medium
    swirl = 1.0 + med.schlieren * fbm_noise((h, w), 10.0 * k, rng, octaves=3)[..., None]
    tint = np.clip(np.asarray(med.transmission_bgr, np.float32) * swirl, 0, 1)
    stack.over(1.0 - in_dish * (1.0 - tint), in_dish * med.haze * np.asarray(med.haze_bgr, np.float32))

    blood = scene.blood
    shift = scene.shift
    blood_paths = tuple((p, w, d) for p, w, d, kind in shift.streaks if kind == 0) if shift is not None else ()
    density = blood_density_map(grid, blood, radius, rng, blood_paths) if blood_paths else \
        blood_density_map(grid, blood, radius, rng)
    absorption = np.asarray(blood.absorption_bgr, np.float32)
    scatter_colour = np.asarray(blood.scatter_bgr, np.float32)

    def blood_layer(d):
        d = d[..., None]
        stack.over(np.exp(-d * (absorption + blood.scatter)), scatter_colour * (1.0 - np.exp(-d * blood.scatter)))

    if blood.level != "none":
        blood_layer(density * (1.0 - blood.top_fraction))
    tissue_mask = np.zeros((h, w), bool)
    for slab in scene.tissue:
        patch = tissue_patch(grid, dish, slab, blood.scatter_bgr, rng)
        if patch is None:
            continue
        p = (patch.rows, patch.cols)
        sd = patch.signed_distance_px
        alpha = np.clip(0.5 - sd, 0.0, 1.0)[..., None]
        stack.over((1.0 - patch.shadow)[..., None] * (1.0 - alpha), patch.colour * alpha + patch.sheen[..., None],
                   where=p)
        tissue_mask[p] |= sd <= 0.0
    if blood.level != "none":
        blood_layer(density * blood.top_fraction)
    if shift is not None:
        # Shift only: thin streaks of a dark pigment in the medium, over everything below.
        dark = np.asarray(shift.dark_absorption_bgr, np.float32)
        for points, width, dens, kind in shift.streaks:
            if kind != 1:
                continue
            box, d = polyline_distance(grid, points, 3.0 * width + 1.0)
            if box is None:
                continue
            # Lines thinner than a pixel keep their density-times-width, as an optical image does.
            w_px = width * k
            dd = dens * min(1.0, w_px) * np.exp(-(d * k / max(w_px, 1.0)) ** 2)
            fade = 0.75 + 0.25 * np.cos(grid.x_mm[:, box[1]] * 0.37 + grid.y_mm[box[0], :] * 0.23)  # uneven along
            stack.over(np.exp(-(dd * fade)[..., None] * dark).astype(np.float32), where=box)
    for edge in scene.distractors.edges:
        if edge[9] != 0:
            box, alpha = _edge_alpha(grid, dish, edge)
            if box is not None:
                stack.over(1 - alpha, np.asarray(edge[5:8], np.float32) * alpha, where=box)
    for bx, by, br in scene.distractors.bubbles:
        box = _box(grid, (bx, by), br * 1.6 + 0.5)
        if box is None:
            continue
        gx, gy = grid.x_mm[:, box[1]], grid.y_mm[box[0], :]
        d = np.sqrt((gx - bx) ** 2 + (gy - by) ** 2)
        ring = (1.0 - 0.6 * np.exp(-((d - br) / (0.15 * br + 0.6 / k)) ** 2))[..., None]
        glint = np.exp(-(np.sqrt((gx - bx + 0.35 * br) ** 2 + (gy - by - 0.35 * br) ** 2) / (0.12 * br + 0.5 / k)) ** 2)
        stack.over(ring, (0.05 * (d < br) + 0.9 * glint)[..., None], where=box)

    # Meniscus, wall and rim under the ring light; brighter on one side, uneven around.
    look = scene.dish_look
    lobes = fbm_noise((1, 720), (1, 40), rng, octaves=2)[0][((phi + math.pi) / (2 * math.pi) * 719).astype(int)]
    asymmetry = 0.45 if shift is None else shift.rim_asymmetry
    around = np.clip(1.0 + asymmetry * np.cos(phi - rng.uniform(-math.pi, math.pi)) + 0.3 * lobes, 0.15, None)
    m = look.meniscus_width_mm
    meniscus = np.clip((r - (radius - m)) / m, 0.0, 1.0) ** 2.5 * (r < radius)
    contact = np.exp(-(((r - radius) * k) / 1.5) ** 2)
    stack.over(1.0 - 0.55 * contact[..., None], (look.meniscus_strength * meniscus * around)[..., None])
    if shift is not None and shift.meniscus_dark_strength > 0:
        # Shift only: the meniscus seen darkening the last millimetres of fluid before the wall.
        mw = shift.meniscus_dark_width_mm
        band = smoothstep(radius - mw, radius - 0.15 * mw, r) * (r < radius + 0.1)
        band = band * np.clip(0.85 + 0.15 * lobes, 0.5, 1.2)
        stack.over((1.0 - shift.meniscus_dark_strength * band)[..., None])
    wall = smoothstep(radius - 0.1, radius + 0.15, r) * (1 - smoothstep(radius + look.wall_width_mm - 0.15,
                                                                        radius + look.wall_width_mm + 0.1, r))
    streaks = 1.0 + 0.15 * fbm_noise((1, 2048), (1, 12), rng, octaves=3)[0][
        ((phi + math.pi) / (2 * math.pi) * 2047).astype(int)]
    top = radius + 0.85 * look.wall_width_mm
    highlight = look.rim_highlight * (np.exp(-(((r - top) * k) / 1.6) ** 2) + 0.35 * np.exp(-((r - top) / 0.6) ** 2))
    stack.over(1.0 - (wall * (1.0 - look.wall_transmission * streaks))[..., None],
               (highlight * around + (0.08 if shift is None else shift.wall_glow) * wall)[..., None])

    emit = stack.emit
    emit += (look.surface_sheen * (0.6 + 0.4 * around) * in_dish[..., 0])[..., None]
    lit = scene.lighting
    if lit.reflection:
        # The ring light mirrored by the flat liquid surface: a ring of LED spots (or a diffuser's band).
        cx, cy = lit.reflection_center_mm
        dx, dy = grid.x_mm - cx, grid.y_mm - cy
        rho = np.sqrt(dx**2 + dy**2)
        ang = np.arctan2(dy, dx)
        spot = lit.reflection_spot_mm
        ring = np.exp(-((rho - lit.reflection_radius_mm) / spot) ** 2)
        if lit.reflection_leds:
            pitch = 2 * math.pi * lit.reflection_radius_mm / lit.reflection_leds
            along = ((ang / (2 * math.pi) * lit.reflection_leds) % 1.0 - 0.5) * pitch
            ring = ring * np.exp(-(along / spot) ** 2)
        else:
            # A diffuser's band is never even: brighter and wider where the LEDs behind it sit closer.
            width = spot * np.clip(1.0 + 0.4 * lobes, 0.4, None)
            ring = np.exp(-((rho - lit.reflection_radius_mm) / width) ** 2)
            ring = ring * 0.45 * np.clip(0.7 + 0.3 * lobes, 0.1, None)
        emit += (lit.reflection_strength * (1.0 + 0.3 * np.cos(ang - cx)) * ring * in_dish[..., 0])[..., None]
    if shift is not None and shift.arc:
        # Shift only: a bright, wide arc of the ring light mirrored by the liquid (a tilted light or a
        # curved surface shows only part of the ring), brighter in its middle, soft at its ends.
        ax, ay = shift.arc_center_mm
        dx, dy = grid.x_mm - ax, grid.y_mm - ay
        rho = np.sqrt(dx**2 + dy**2)
        off = np.angle(np.exp(1j * (np.arctan2(dy, dx) - shift.arc_mid_angle)))
        half = shift.arc_span / 2.0
        along = smoothstep(half, 0.6 * half, np.abs(off)) * (0.75 + 0.25 * np.cos(off / max(half, 1e-6) * math.pi / 2))
        width = shift.arc_width_mm * (1.0 + 0.25 * np.cos(3.0 * off + 1.0))
        band = np.exp(-((rho - shift.arc_radius_mm) / width) ** 2)
        emit += (shift.arc_strength * along * band * in_dish[..., 0]).astype(np.float32)[..., None]
    for gx, gy, gr, gs, elong, ga in scene.distractors.glare:
        box = _box(grid, (gx, gy), 2.5 * gr * elong)
        if box is None:
            continue
        ex, ey = grid.x_mm[:, box[1]] - gx, grid.y_mm[box[0], :] - gy
        ca, sa = math.cos(ga), math.sin(ga)
        q = np.sqrt(((ex * ca + ey * sa) / elong) ** 2 + (-ex * sa + ey * ca) ** 2) / gr
        ragged = fbm_noise(q.shape, max(2.0, 1.2 * gr * k), rng, octaves=2)
        # The light mirrored by a gently rippled surface: a saturated core, a soft uneven edge, a halo.
        patch = smoothstep(1.0, 0.35, q + 0.18 * ragged) * (0.85 + 0.15 * ragged) + 0.1 * np.exp(-(q / 2.0) ** 2)
        emit[box] += (gs * np.clip(patch, 0.0, None))[..., None]
    gain = illumination_gain(grid, lit, radius, scene.camera.colour_cast_bgr)
    return StaticLayers(bottom, (stack.transmit * gain).astype(np.float32), (emit * gain).astype(np.float32),
                        tissue_mask)
