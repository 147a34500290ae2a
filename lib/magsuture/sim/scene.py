"""Every randomised parameter of one synthetic video of the paper's bench, and how to draw them.

The bench (paper, Secs. II and V): a Petri dish of 85 mm filled with a viscous
medium, fake blood and SynDaver tissue plates, lit by a ring light and filmed
from above by a FLIR Blackfly at 1280 x 1024 and 60 FPS. A :class:`Scene`
fixes what stays constant during one video (where the dish lies in the frame,
the light, the medium, the blood, the tissue, the distractors, the camera and
the suture thread); :func:`sample_scene` draws one from the ranges of a
:class:`SceneConfig` so that a network trained on many scenes sees the spread
a lab's real setups have. Geometry is in dish millimetres (``DESIGN.md``);
pixels come only from the scene's :class:`~magsuture.frames.DishCalibration`.

Colours are BGR triples in [0, 1] (OpenCV order), display-referred.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.frames import DishCalibration

__all__ = [
    "CATEGORIES",
    "with_tissue",
    "REFERENCE_IMAGE_SIZE",
    "SceneConfig",
    "Lighting",
    "Medium",
    "Background",
    "DishLook",
    "Blood",
    "TissueSlab",
    "Distractors",
    "CameraEffects",
    "ThreadLook",
    "NeedleLook",
    "Scene",
    "sample_scene",
    "scene_to_dict",
]

CATEGORIES = ("A", "B", "C", "D")
"""Paper Sec. V-B: A no/low blood, no tissue; B heavy blood; C tissue; D heavy blood and tissue."""
REFERENCE_IMAGE_SIZE = (1280, 1024)
"""The paper's camera frame (width, height); pixel ranges in :class:`SceneConfig` refer to it."""

BGR = tuple[float, float, float]
PointMM = tuple[float, float]


@dataclass(frozen=True)
class SceneConfig:
    """The ranges :func:`sample_scene` draws from; pixel values refer to a 1280 x 1024 frame.

    Parameters
    ----------
    dish_radius_px : (float, float)
        Inner rim radius range of the 85 mm dish (the paper crops 1024 x 1024 around it).
    dish_offset_px : (float, float)
        Largest offset of the dish centre from the image centre in ``u`` and ``v``.
    tissue_count_weights : tuple of float
        Probabilities of 1, 2, 3, ... tissue slabs in categories C and D.
    workspace_radius_mm : float
        Radius of the central disc the needle mostly moves in; tissue is placed to cover part of it.
    tissue_coverage : (float, float)
        Fraction of that disc the slabs together must cover.
    no_blood_probability : float
        Chance that a no/low-blood scene (A, C) has no blood at all.
    low_blood_density, heavy_blood_density : (float, float)
        Peak optical density of the blood clouds (green channel, natural log units).
    low_blood_coverage, heavy_blood_coverage : (float, float)
        Fraction of the dish the clouds cover.
    noise_sigma : (float, float)
        Sensor noise at mid grey, grey levels of 8 bits.
    defocus_sigma_px : (float, float)
        Gaussian optical blur.
    exposure_s : (float, float)
        Shutter time (motion blur); never longer than the frame interval.
    jpeg_quality : (int, int)
        Compression quality range; with ``no_compression_probability`` frames stay uncompressed.
    """

    dish_radius_px: tuple[float, float] = (480.0, 520.0)
    dish_offset_px: tuple[float, float] = (70.0, 30.0)
    tissue_count_weights: tuple[float, ...] = (0.45, 0.35, 0.2)
    workspace_radius_mm: float = 25.0
    tissue_coverage: tuple[float, float] = (0.12, 0.5)
    no_blood_probability: float = 0.35
    low_blood_density: tuple[float, float] = (0.08, 0.45)
    low_blood_coverage: tuple[float, float] = (0.05, 0.3)
    heavy_blood_density: tuple[float, float] = (0.5, 1.6)
    heavy_blood_coverage: tuple[float, float] = (0.45, 0.95)
    noise_sigma: tuple[float, float] = (1.5, 6.0)
    defocus_sigma_px: tuple[float, float] = (0.35, 1.1)
    exposure_s: tuple[float, float] = (0.002, 0.014)
    jpeg_quality: tuple[int, int] = (55, 95)
    no_compression_probability: float = 0.25
    thread_probability: float = 0.92
    ring_reflection_probability: float = 0.65

    def __post_init__(self) -> None:
        for name in ("dish_radius_px", "tissue_coverage", "low_blood_density", "heavy_blood_density",
                     "low_blood_coverage", "heavy_blood_coverage", "noise_sigma", "defocus_sigma_px",
                     "exposure_s", "jpeg_quality"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise InputError(f"SceneConfig.{name} must be a range (low, high) with 0 <= low <= high, "
                                 f"got {(lo, hi)}")
        if not self.tissue_count_weights or min(self.tissue_count_weights) < 0 or sum(self.tissue_count_weights) <= 0:
            raise InputError(f"SceneConfig.tissue_count_weights must be non-negative with a positive sum, "
                             f"got {self.tissue_count_weights}")


@dataclass(frozen=True)
class Lighting:
    """The ring light and the optics' fall-off, as one gain over the image.

    ``gradient`` is the relative change of illumination across half the image in
    ``u`` and ``v``; ``falloff`` the relative darkening at the dish rim around
    ``light_center_mm``. The ring light reflected by the flat liquid surface
    appears as a ring of LED spots (``reflection_leds`` of them; 0 = diffuser,
    a continuous ring) of radius ``reflection_radius_mm``.
    """

    intensity: float
    colour_temperature_K: float
    white_balance_bgr: BGR
    vignetting: float
    gradient: tuple[float, float]
    light_center_mm: PointMM
    falloff: float
    reflection: bool
    reflection_radius_mm: float
    reflection_center_mm: PointMM
    reflection_leds: int
    reflection_spot_mm: float
    reflection_strength: float


@dataclass(frozen=True)
class Medium:
    """The viscous medium: colour it lets through, haze, and the streaks of unmixed layers."""

    kind: str
    viscosity_Pa_s: float
    transmission_bgr: BGR
    haze: float
    haze_bgr: BGR
    schlieren: float


@dataclass(frozen=True)
class Background:
    """What lies under and around the dish (platform, mat, table) and the coil housings."""

    kind: str
    colour_bgr: BGR
    texture_strength: float
    texture_scale_mm: float
    line_spacing_mm: float
    line_colour_bgr: BGR
    line_angle: float
    coils_visible: bool
    coil_colour_bgr: BGR
    coil_radius_mm: float
    coil_distance_mm: float


@dataclass(frozen=True)
class DishLook:
    """The dish wall, rim and meniscus under the ring light."""

    wall_width_mm: float
    wall_transmission: float
    rim_highlight: float
    meniscus_width_mm: float
    meniscus_strength: float
    shadow_strength: float
    shadow_width_mm: float
    dust_density: float
    surface_sheen: float


@dataclass(frozen=True)
class Blood:
    """Fake blood in the medium: a smooth optical-density field with clots and streaks.

    The extinction per channel is ``density * (absorption_bgr + scatter)``
    (natural log units): blood darkens green and blue far more than red, and its
    pigment particles scatter ``scatter`` of the light in every channel back as
    their own colour ``scatter_bgr``, so heavy blood looks like opaque red paint
    and hides what lies beneath.
    ``haze_fraction`` of the peak density is mixed evenly into the medium;
    ``top_fraction`` of the density lies above the tissue plates.
    Clots are ``(x_mm, y_mm, radius_mm, density)``, streaks
    ``(x0_mm, y0_mm, x1_mm, y1_mm, width_mm, density)``.
    """

    level: str
    density: float
    coverage: float
    haze_fraction: float
    feature_scale_mm: float
    swirl: float
    absorption_bgr: BGR
    scatter_bgr: BGR
    scatter: float
    top_fraction: float
    clots: tuple[tuple[float, float, float, float], ...] = ()
    streaks: tuple[tuple[float, float, float, float, float, float], ...] = ()


@dataclass(frozen=True)
class TissueSlab:
    """A SynDaver-like tissue plate cut with straight edges, lying over the needle.

    ``polygon_mm`` are its vertices in the dish frame (counter-clockwise or not);
    every edge is a straight cut.
    """

    polygon_mm: tuple[PointMM, ...]
    colour_bgr: BGR
    edge_colour_bgr: BGR
    fibre_angle: float
    texture_scale_mm: float
    texture_strength: float
    edge_band_mm: float
    shadow_strength: float
    wetness: float
    stain: float

    def polygon_array_mm(self) -> np.ndarray:
        """Vertices as an array of shape (K, 2) in mm."""
        return np.asarray(self.polygon_mm, dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class Distractors:
    """Things segmentation mistakes for a needle: straight edges, glare, bubbles.

    ``edges`` are ``(x0_mm, y0_mm, x1_mm, y1_mm, width_mm, b, g, r, alpha, layer)``
    with layer 0 = a scratch on the dish bottom (below the needle) or 1 = a fibre
    or film edge in the medium (above it); ``glare`` are ``(x_mm, y_mm, radius_mm,
    strength, elongation, angle)``; ``bubbles`` are ``(x_mm, y_mm, radius_mm)``.
    """

    edges: tuple[tuple[float, ...], ...] = ()
    glare: tuple[tuple[float, float, float, float, float, float], ...] = ()
    bubbles: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class CameraEffects:
    """Sensor and codec: noise, optical blur, shutter time, colour cast, gamma and JPEG quality (0 = none)."""

    noise_sigma: float
    defocus_sigma_px: float
    exposure_s: float
    colour_cast_bgr: BGR
    gamma: float
    jpeg_quality: int


@dataclass(frozen=True)
class ThreadLook:
    """The suture thread trailing from the needle's tail.

    Its resting shape leaves the tail backwards, turned by ``start_angle``, and
    bends with curvature ``sum_k amplitude_k sin(2 pi k s / length + phase_k)``
    (rad/mm) along its arc length ``s``.
    """

    present: bool
    colour_bgr: BGR
    width_mm: float
    length_mm: float
    opacity: float
    start_angle: float
    curvature_amplitudes: tuple[float, ...]
    curvature_phases: tuple[float, ...]


@dataclass(frozen=True)
class NeedleLook:
    """The stainless needle's shading: grey body, dark edges, specular lines of the ring light, bevel."""

    steel_bgr: BGR
    edge_darkness: float
    specular: float
    specular_offset: float
    specular_width: float
    bevel_length_mm: float
    bevel_brightness: float
    contact_shadow: float


@dataclass(frozen=True)
class Scene:
    """Everything that stays fixed during one synthetic video.

    ``texture_seed`` seeds the procedural textures, so a scene alone fixes the
    static look of its video.
    """

    category: str
    image_size: tuple[int, int]
    dish: DishCalibration
    texture_seed: int
    lighting: Lighting
    medium: Medium
    background: Background
    dish_look: DishLook
    blood: Blood
    tissue: tuple[TissueSlab, ...]
    distractors: Distractors
    camera: CameraEffects
    thread: ThreadLook
    needle: NeedleLook

    def tissue_polygons_mm(self) -> list[np.ndarray]:
        """Every tissue slab's vertices, arrays of shape (K, 2) in dish mm."""
        return [s.polygon_array_mm() for s in self.tissue]

    def tissue_polygons_px(self) -> list[np.ndarray]:
        """Every tissue slab's vertices in image pixels, arrays of shape (K, 2)."""
        return [self.dish.mm_to_px(p) for p in self.tissue_polygons_mm()]


def scene_to_dict(scene: Scene) -> dict:
    """A scene as plain Python values (lists, floats, str), ready for YAML or JSON."""

    def plain(value):
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, (np.floating, np.integer, np.bool_)):
            return value.item()
        return value

    return plain(dataclasses.asdict(scene))


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _jitter(rng: np.random.Generator, colour: BGR, amount: float) -> BGR:
    jittered = (float(np.clip(c * (1.0 + rng.normal(0.0, amount)), 0.0, 1.0)) for c in colour)
    return tuple(jittered)  # type: ignore[return-value]


def _white_balance(temperature_K: float) -> BGR:
    # The camera's auto white balance compensates most of the light's colour; a
    # residual of about a third of the uncorrected cast stays in the image.
    t = (temperature_K - 5200.0) / 1500.0
    return (1.0 + 0.07 * t, 1.0, 1.0 - 0.07 * t)


def _sample_lighting(rng: np.random.Generator, cfg: SceneConfig) -> Lighting:
    temperature = _u(rng, (3300.0, 7000.0))
    angle = rng.uniform(-math.pi, math.pi)
    ring_center = tuple(float(c) for c in rng.normal(0.0, 3.0, 2))
    return Lighting(
        intensity=_u(rng, (0.8, 1.2)),
        colour_temperature_K=temperature,
        white_balance_bgr=_white_balance(temperature),
        vignetting=_u(rng, (0.15, 0.55)),
        gradient=(float(_u(rng, (0, 0.22)) * math.cos(angle)), float(_u(rng, (0, 0.22)) * math.sin(angle))),
        light_center_mm=tuple(float(c) for c in rng.normal(0.0, 6.0, 2)),  # type: ignore[arg-type]
        falloff=_u(rng, (0.05, 0.3)),
        reflection=bool(rng.random() < cfg.ring_reflection_probability),
        reflection_radius_mm=_u(rng, (14.0, 34.0)),
        reflection_center_mm=ring_center,  # type: ignore[arg-type]
        reflection_leds=int(rng.choice([0, 24, 36, 48, 60])),
        reflection_spot_mm=_u(rng, (0.25, 0.7)),
        reflection_strength=_u(rng, (0.35, 1.4)),
    )


def _sample_medium(rng: np.random.Generator) -> Medium:
    kind = str(rng.choice(["clear", "amber", "cloudy"], p=[0.45, 0.3, 0.25]))
    viscosity = float(math.exp(rng.uniform(math.log(0.2), math.log(10.0))))
    if kind == "clear":
        transmission = _jitter(rng, (0.96, 0.97, 0.98), 0.02)
        haze = _u(rng, (0.0, 0.03))
    elif kind == "amber":
        # Syrups darken blue first; thicker ones are more strongly coloured.
        depth = 0.5 + 0.5 * math.log10(viscosity * 10.0) / 2.0
        transmission = (_u(rng, (0.5, 0.8)) ** depth, _u(rng, (0.8, 0.92)) ** depth, _u(rng, (0.93, 1.0)))
        haze = _u(rng, (0.0, 0.05))
    else:
        transmission = _jitter(rng, (0.88, 0.9, 0.9), 0.03)
        haze = _u(rng, (0.05, 0.16))
    return Medium(
        kind=kind,
        viscosity_Pa_s=viscosity,
        transmission_bgr=transmission,  # type: ignore[arg-type]
        haze=haze,
        haze_bgr=_jitter(rng, (0.85, 0.88, 0.9), 0.05),
        schlieren=_u(rng, (0.0, 0.05)) * min(1.0, viscosity),
    )


_BACKGROUNDS = {
    # kind: (colour BGR, texture strength, line spacing mm)
    "white": ((0.86, 0.87, 0.86), 0.02, 0.0),
    "grey": ((0.55, 0.56, 0.56), 0.03, 0.0),
    "black": ((0.13, 0.13, 0.14), 0.08, 0.0),
    "mat": ((0.3, 0.45, 0.22), 0.04, 10.0),
    "wood": ((0.36, 0.52, 0.68), 0.06, 0.0),
    "printed": ((0.82, 0.8, 0.78), 0.03, 0.4),
}


_COIL_COLOURS = [(0.12, 0.12, 0.13), (0.2, 0.35, 0.55), (0.5, 0.5, 0.5)]  # black, copper, grey housings


def _sample_background(rng: np.random.Generator) -> Background:
    kind = str(rng.choice(list(_BACKGROUNDS), p=[0.28, 0.18, 0.14, 0.14, 0.1, 0.16]))
    colour, texture, spacing = _BACKGROUNDS[kind]
    if kind == "printed":
        # 3D-printed plates come in many filament colours.
        colour = [(0.82, 0.8, 0.78), (0.15, 0.15, 0.15), (0.62, 0.5, 0.35), (0.3, 0.5, 0.8), (0.6, 0.6, 0.6)][
            int(rng.integers(5))]
    line_colour = (0.85, 0.9, 0.85) if kind == "mat" else tuple(0.85 * c for c in colour)
    return Background(
        kind=kind,
        colour_bgr=_jitter(rng, colour, 0.06),
        texture_strength=texture * _u(rng, (0.6, 1.4)),
        texture_scale_mm=_u(rng, (0.3, 2.0)),
        line_spacing_mm=spacing * (_u(rng, (0.8, 1.2)) if kind == "printed" else 1.0),
        line_colour_bgr=line_colour,  # type: ignore[arg-type]
        line_angle=float(rng.uniform(0, math.pi)) if kind != "mat" else float(rng.normal(0.0, 0.05)),
        coils_visible=bool(rng.random() < 0.6),
        coil_colour_bgr=_jitter(rng, _COIL_COLOURS[int(rng.integers(len(_COIL_COLOURS)))], 0.1),
        coil_radius_mm=_u(rng, (14.0, 22.0)),
        coil_distance_mm=_u(rng, (62.0, 72.0)),
    )


def _sample_dish_look(rng: np.random.Generator) -> DishLook:
    return DishLook(
        wall_width_mm=_u(rng, (1.2, 2.6)),
        wall_transmission=_u(rng, (0.45, 0.8)),
        rim_highlight=_u(rng, (0.3, 1.0)),
        meniscus_width_mm=_u(rng, (1.0, 3.0)),
        meniscus_strength=_u(rng, (0.2, 0.7)),
        shadow_strength=_u(rng, (0.15, 0.5)),
        shadow_width_mm=_u(rng, (1.5, 5.0)),
        dust_density=_u(rng, (0.0, 1.0)),
        surface_sheen=_u(rng, (0.0, 0.06)),
    )


def _random_point_in_disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    r = radius * math.sqrt(rng.random())
    a = rng.uniform(-math.pi, math.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def _sample_blood(rng: np.random.Generator, category: str, cfg: SceneConfig, radius_mm: float) -> Blood:
    heavy = category in ("B", "D")
    if not heavy and rng.random() < cfg.no_blood_probability:
        level, density, coverage = "none", 0.0, 0.0
    elif heavy:
        level, density, coverage = "heavy", _u(rng, cfg.heavy_blood_density), _u(rng, cfg.heavy_blood_coverage)
    else:
        level, density, coverage = "low", _u(rng, cfg.low_blood_density), _u(rng, cfg.low_blood_coverage)
    clots: list[tuple[float, float, float, float]] = []
    streaks: list[tuple[float, float, float, float, float, float]] = []
    if level != "none":
        for _ in range(int(rng.integers(0, 5 if heavy else 3))):
            p = _random_point_in_disc(rng, radius_mm - 6.0)
            clots.append((float(p[0]), float(p[1]), _u(rng, (1.0, 6.0)), density * _u(rng, (1.0, 2.0))))
        for _ in range(int(rng.integers(0, 6 if heavy else 4))):
            p = _random_point_in_disc(rng, radius_mm - 8.0)
            a = rng.uniform(-math.pi, math.pi)
            length = _u(rng, (6.0, 30.0))
            q = p + length * np.array([math.cos(a), math.sin(a)])
            streaks.append((float(p[0]), float(p[1]), float(q[0]), float(q[1]), _u(rng, (0.4, 2.5)),
                            max(density, 0.3) * _u(rng, (0.5, 1.5))))
    # Fake blood (latex based) absorbs blue and green strongly and red weakly.
    absorption = (_u(rng, (0.85, 1.1)), 1.0, _u(rng, (0.12, 0.3)))
    return Blood(
        level=level,
        density=density,
        coverage=coverage,
        haze_fraction=_u(rng, (0.12, 0.45)) if heavy else _u(rng, (0.0, 0.08)),
        feature_scale_mm=_u(rng, (5.0, 18.0)),
        swirl=_u(rng, (0.05, 0.5)),
        absorption_bgr=absorption,
        scatter_bgr=_jitter(rng, (0.05, 0.06, 0.42), 0.15),
        scatter=_u(rng, (0.3, 0.9)),
        top_fraction=_u(rng, (0.02, 0.15)),
        clots=tuple(clots),
        streaks=tuple(streaks),
    )


def _slab_polygon(rng: np.random.Generator, radius_mm: float) -> np.ndarray:
    """One cut plate: a jittered rectangle or trapezoid whose inner edge crosses the workspace."""
    phi = rng.uniform(-math.pi, math.pi)
    normal = np.array([math.cos(phi), math.sin(phi)])
    along = np.array([-normal[1], normal[0]])
    inner = _u(rng, (-10.0, 14.0))
    depth = _u(rng, (12.0, 40.0))
    half_width = _u(rng, (10.0, 28.0))
    shift = _u(rng, (-10.0, 10.0))
    # Straight cuts are rarely parallel: tilt each edge a little.
    corners = [
        (inner + rng.normal(0, 1.5), shift - half_width + rng.normal(0, 2.0)),
        (inner + rng.normal(0, 1.5), shift + half_width + rng.normal(0, 2.0)),
        (inner + depth + rng.normal(0, 3.0), shift + half_width * _u(rng, (0.6, 1.2))),
        (inner + depth + rng.normal(0, 3.0), shift - half_width * _u(rng, (0.6, 1.2))),
    ]
    pts = [c[0] * normal + c[1] * along for c in corners]
    if rng.random() < 0.35:
        # A corner cut off: a fifth straight edge.
        k = int(rng.integers(4))
        a, b, c = pts[k - 1], pts[k], pts[(k + 1) % 4]
        f1, f2 = _u(rng, (0.15, 0.45)), _u(rng, (0.15, 0.45))
        pts = pts[:k] + [b + f1 * (a - b), b + f2 * (c - b)] + pts[k + 1:]
    poly = np.array(pts)
    # A plate lies inside the dish: pull vertices beyond the wall back in (chords stay inside).
    limit = radius_mm - 1.5
    r = np.hypot(poly[:, 0], poly[:, 1])
    over = r > limit
    if np.any(over):
        new_r = limit - rng.uniform(0.0, 3.0, int(over.sum()))
        poly[over] *= (new_r / r[over])[:, None]
    return poly


def _disc_coverage(polygons: list[np.ndarray], radius_mm: float) -> float:
    """Fraction of a disc of ``radius_mm`` under any polygon (on a 1 mm grid)."""
    from matplotlib.path import Path  # light import, only needed while sampling

    g = np.arange(-radius_mm, radius_mm + 1e-9, 1.0)
    xx, yy = np.meshgrid(g, g)
    inside_disc = xx**2 + yy**2 <= radius_mm**2
    pts = np.column_stack([xx[inside_disc], yy[inside_disc]])
    covered = np.zeros(len(pts), bool)
    for poly in polygons:
        covered |= Path(poly).contains_points(pts)
    return float(covered.mean())


_TISSUE_COLOURS = [
    # SynDaver plates: pale skin side, pink, salmon, muscle red; the cut face shows fat and fascia.
    ((0.55, 0.6, 0.8), (0.62, 0.74, 0.86)),
    ((0.45, 0.45, 0.76), (0.55, 0.65, 0.82)),
    ((0.36, 0.44, 0.78), (0.5, 0.66, 0.84)),
    ((0.2, 0.2, 0.55), (0.4, 0.52, 0.76)),
    ((0.26, 0.27, 0.64), (0.5, 0.66, 0.84)),
]


def _sample_tissue(rng: np.random.Generator, category: str, cfg: SceneConfig,
                   radius_mm: float) -> tuple[TissueSlab, ...]:
    if category in ("A", "B"):
        return ()
    weights = np.asarray(cfg.tissue_count_weights, float)
    count = int(rng.choice(len(weights), p=weights / weights.sum())) + 1
    polygons: list[np.ndarray] = []
    for _ in range(50):
        polygons = [_slab_polygon(rng, radius_mm) for _ in range(count)]
        lo, hi = cfg.tissue_coverage
        if lo <= _disc_coverage(polygons, cfg.workspace_radius_mm) <= hi:
            break
    return tuple(_tissue_slab(rng, category, poly) for poly in polygons)


def _tissue_slab(rng: np.random.Generator, category: str, poly: np.ndarray) -> TissueSlab:
    """A tissue plate of the given outline with a sampled look."""
    colour, edge = _TISSUE_COLOURS[int(rng.integers(len(_TISSUE_COLOURS)))]
    return TissueSlab(
        polygon_mm=tuple((float(x), float(y)) for x, y in np.asarray(poly, dtype=float).reshape(-1, 2)),
        colour_bgr=_jitter(rng, colour, 0.08),
        edge_colour_bgr=_jitter(rng, edge, 0.05),
        fibre_angle=float(rng.uniform(0, math.pi)),
        texture_scale_mm=_u(rng, (0.6, 2.5)),
        texture_strength=_u(rng, (0.06, 0.2)),
        edge_band_mm=_u(rng, (0.3, 1.2)),
        shadow_strength=_u(rng, (0.15, 0.5)),
        wetness=_u(rng, (0.0, 1.0)),
        stain=_u(rng, (0.0, 0.6)) if category == "D" else _u(rng, (0.0, 0.2)),
    )


def with_tissue(scene: Scene, polygons_mm: list[np.ndarray], rng: np.random.Generator) -> Scene:
    """``scene`` with its tissue plates replaced by plates of the given outlines (dish mm).

    The servo's scenes put the tissue where the path sutures it (the path's band), not at
    random. Categories A and B have no tissue and are returned unchanged.
    """
    if scene.category in ("A", "B"):
        return scene
    return dataclasses.replace(scene, tissue=tuple(_tissue_slab(rng, scene.category, p) for p in polygons_mm))


def _clip_to_disc(p: np.ndarray, q: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The part of segment p-q inside a disc about the origin (p must lie inside)."""
    d = q - p
    a, b, c = d @ d, 2 * p @ d, p @ p - radius**2
    if a == 0 or c > 0:
        return p, q
    t = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return p, p + min(1.0, t) * d


def _sample_distractors(rng: np.random.Generator, radius_mm: float) -> Distractors:
    edges = []
    for _ in range(int(rng.integers(0, 4))):
        p = _random_point_in_disc(rng, radius_mm - 5.0)
        a = rng.uniform(-math.pi, math.pi)
        if rng.random() < 0.5:
            length, width, layer = _u(rng, (5.0, 40.0)), _u(rng, (0.05, 0.15)), 0
            colour, alpha = ((0.95, 0.95, 0.95) if rng.random() < 0.6 else (0.2, 0.2, 0.2)), _u(rng, (0.15, 0.45))
        else:
            length, width, layer = _u(rng, (10.0, 45.0)), _u(rng, (0.2, 0.9)), 1
            colour, alpha = _jitter(rng, (0.25, 0.25, 0.27), 0.3), _u(rng, (0.3, 0.85))
        q = p + length * np.array([math.cos(a), math.sin(a)])
        p, q = _clip_to_disc(p, q, radius_mm - 1.0)
        edges.append((float(p[0]), float(p[1]), float(q[0]), float(q[1]), width, *colour, alpha, float(layer)))
    glare = []
    for _ in range(int(rng.integers(0, 5))):
        p = _random_point_in_disc(rng, radius_mm - 2.0)
        glare.append((float(p[0]), float(p[1]), _u(rng, (0.4, 3.0)), _u(rng, (0.4, 1.6)),
                      _u(rng, (1.0, 3.0)), float(rng.uniform(0, math.pi))))
    bubbles = []
    n_bubbles = int(rng.integers(0, 14))
    near_rim = rng.random() < 0.5
    for _ in range(n_bubbles):
        if near_rim:
            a = rng.uniform(-math.pi, math.pi)
            r = radius_mm - _u(rng, (1.5, 6.0))
            p = np.array([r * math.cos(a), r * math.sin(a)])
        else:
            p = _random_point_in_disc(rng, radius_mm - 2.0)
        bubbles.append((float(p[0]), float(p[1]), float(math.exp(rng.uniform(math.log(0.25), math.log(2.5))))))
    return Distractors(edges=tuple(edges), glare=tuple(glare), bubbles=tuple(bubbles))


def _sample_camera(rng: np.random.Generator, cfg: SceneConfig, scale: float) -> CameraEffects:
    lo, hi = cfg.jpeg_quality
    quality = 0 if rng.random() < cfg.no_compression_probability else int(rng.integers(lo, hi + 1))
    return CameraEffects(
        noise_sigma=_u(rng, cfg.noise_sigma),
        defocus_sigma_px=_u(rng, cfg.defocus_sigma_px) * max(scale, 0.35),
        exposure_s=_u(rng, cfg.exposure_s),
        colour_cast_bgr=_jitter(rng, (1.0, 1.0, 1.0), 0.04),
        gamma=_u(rng, (0.85, 1.15)),
        jpeg_quality=quality,
    )


_THREAD_COLOURS = [
    (0.45, 0.15, 0.35),  # violet (polyglactin)
    (0.55, 0.25, 0.08),  # blue (polypropylene)
    (0.2, 0.4, 0.12),    # green
    (0.1, 0.1, 0.1),     # black silk
    (0.75, 0.8, 0.82),   # undyed
]


def _sample_thread(rng: np.random.Generator, cfg: SceneConfig) -> ThreadLook:
    n_terms = 3
    return ThreadLook(
        present=bool(rng.random() < cfg.thread_probability),
        colour_bgr=_jitter(rng, _THREAD_COLOURS[int(rng.integers(len(_THREAD_COLOURS)))], 0.1),
        width_mm=_u(rng, (0.2, 0.45)),
        length_mm=_u(rng, (30.0, 80.0)),
        opacity=_u(rng, (0.75, 1.0)),
        start_angle=float(rng.normal(0.0, 0.35)),
        curvature_amplitudes=tuple(float(a) for a in rng.uniform(0.0, 0.12, n_terms) / (1 + np.arange(n_terms))),
        curvature_phases=tuple(float(p) for p in rng.uniform(-math.pi, math.pi, n_terms)),
    )


def _sample_needle(rng: np.random.Generator) -> NeedleLook:
    grey = _u(rng, (0.2, 0.45))
    return NeedleLook(
        steel_bgr=_jitter(rng, (grey, grey, grey * 0.98), 0.03),
        edge_darkness=_u(rng, (0.15, 0.5)),
        specular=_u(rng, (0.45, 1.1)),
        specular_offset=_u(rng, (0.08, 0.45)) * float(rng.choice([-1.0, 1.0])),
        specular_width=_u(rng, (0.1, 0.22)),
        bevel_length_mm=_u(rng, (1.2, 2.2)),
        bevel_brightness=_u(rng, (0.6, 1.6)),
        contact_shadow=_u(rng, (0.05, 0.3)),
    )


def sample_scene(
    category: str,
    rng: np.random.Generator,
    *,
    image_size: tuple[int, int] = REFERENCE_IMAGE_SIZE,
    config: SceneConfig | None = None,
) -> Scene:
    """Draw every parameter of one synthetic video of the paper's bench.

    Parameters
    ----------
    category : {"A", "B", "C", "D"}
        Paper Sec. V-B: B and D get heavy blood, C and D tissue plates.
    rng : numpy.random.Generator
        The only source of randomness; the same state gives the same scene.
    image_size : (int, int)
        Frame ``(width, height)`` in pixels; the dish scales with the smaller
        ratio to the paper's 1280 x 1024.
    config : SceneConfig, optional
        The ranges to draw from; default the ones above.

    Returns
    -------
    Scene
    """
    if category not in CATEGORIES:
        raise InputError(f"category must be one of {', '.join(CATEGORIES)}, got {category!r}")
    width, height = (int(s) for s in image_size)
    if width < 64 or height < 64:
        raise InputError(f"image_size must be at least 64 x 64 pixels, got {width} x {height}")
    cfg = config or SceneConfig()
    scale = min(width / REFERENCE_IMAGE_SIZE[0], height / REFERENCE_IMAGE_SIZE[1])
    radius_px = _u(rng, cfg.dish_radius_px) * scale
    du, dv = cfg.dish_offset_px
    center = (width / 2.0 - 0.5 + rng.uniform(-du, du) * scale, height / 2.0 - 0.5 + rng.uniform(-dv, dv) * scale)
    dish = DishCalibration(center_px=center, radius_px=radius_px, image_size=(width, height), method="simulated")
    radius_mm = dish.radius_mm
    return Scene(
        category=category,
        image_size=(width, height),
        dish=dish,
        texture_seed=int(rng.integers(0, 2**31 - 1)),
        lighting=_sample_lighting(rng, cfg),
        medium=_sample_medium(rng),
        background=_sample_background(rng),
        dish_look=_sample_dish_look(rng),
        blood=_sample_blood(rng, category, cfg, radius_mm),
        tissue=_sample_tissue(rng, category, cfg, radius_mm),
        distractors=_sample_distractors(rng, radius_mm),
        camera=_sample_camera(rng, cfg, scale),
        thread=_sample_thread(rng, cfg),
        needle=_sample_needle(rng),
    )
