"""Every randomised parameter of one synthetic video of the paper's bench, and how to draw them.

The bench (paper, Secs. II and V): a Petri dish of 85 mm filled with a viscous
medium, fake blood and SynDaver tissue plates, lit by a ring light and filmed
from above by a FLIR Blackfly at 1280 x 1024 and 60 FPS. A :class:`Scene`
fixes what stays constant during one video (where the dish lies in the frame,
the light, the medium, the blood, the tissue, the distractors, the camera and
the suture thread); :func:`sample_scene` draws one from the ranges of a
:class:`SceneConfig` so that a network trained on many scenes sees the spread
a lab's real setups have. Geometry is in dish millimetres (``docs/design.md``, "Coordinate conventions");
pixels come only from the scene's :class:`~magsuture.geometry.DishCalibration`.

Colours are BGR triples in [0, 1] (OpenCV order), display-referred.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration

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
    "ShiftLook",
    "Scene",
    "APPEARANCES",
    "TRAIN_RANGES",
    "SHIFT_RANGES",
    "sample_scene",
    "scene_to_dict",
]

CATEGORIES = ("A", "B", "C", "D")
"""Paper Sec. V-B: A no/low blood, no tissue; B heavy blood; C tissue; D heavy blood and tissue."""
REFERENCE_IMAGE_SIZE = (1280, 1024)
"""The paper's camera frame (width, height); pixel ranges in :class:`SceneConfig` refer to it."""

APPEARANCES = ("train", "shift")
"""Appearance distributions :func:`sample_scene` draws from: ``train`` the one every model was trained on,
``shift`` a held-out one whose appearance parameters lie outside the training ranges (``datasets/sim-shift.yaml``)."""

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
class ShiftLook:
    """Elements only the ``shift`` appearance draws (never in training scenes); the defaults are the training look.

    ``arc`` is a bright, wide stretch of the ring light mirrored by the liquid: an arc of radius
    ``arc_radius_mm`` about ``arc_center_mm`` spanning ``arc_span`` radians around ``arc_mid_angle``,
    ``arc_width_mm`` wide. ``meniscus_dark_*`` darken the fluid's last millimetres before the wall
    (transmission ``1 - strength`` at the wall). ``wall_glow`` is the wall's own light, ``rim_asymmetry``
    how much brighter one side of the rim is than the other. ``streaks`` are curved or thin streaks,
    ``(points_mm, width_mm, density, kind)`` with ``points_mm`` a polyline and kind 0 = blood (in the
    blood's density, its colour) or 1 = a dark pigment (absorbing ``dark_absorption_bgr``).
    """

    arc: bool = False
    arc_center_mm: PointMM = (0.0, 0.0)
    arc_radius_mm: float = 0.0
    arc_mid_angle: float = 0.0
    arc_span: float = 0.0
    arc_width_mm: float = 0.0
    arc_strength: float = 0.0
    meniscus_dark_width_mm: float = 0.0
    meniscus_dark_strength: float = 0.0
    wall_glow: float = 0.08
    rim_asymmetry: float = 0.45
    streaks: tuple = ()
    dark_absorption_bgr: BGR = (1.0, 1.0, 1.0)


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
    appearance: str = "train"
    shift: ShiftLook | None = None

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


# ---------------------------------------------------------------------------------------------------
# The held-out ``shift`` appearance: every appearance parameter drawn from outside its training range.
#
# Each row: the parameter (as :func:`scene_parameters` names it), its training range (an interval, or
# a set for a choice; jittered colours as +-3 sigma), and the shift's ranges (intervals, one per style
# where a group has styles: blood 0 = maroon, 1 = dye; needle 0 = dull, 1 = shiny). Geometry (the dish
# in the frame, tissue outlines, clot and bubble places, the thread's length and bends) and the
# needle's physics (size, bevel, motion) are drawn as in training.

_BLOOD_STYLES = ("maroon", "dye")
_FINISHES = ("dull", "shiny")

SHIFT_RANGES: dict[str, tuple] = {
    "lighting.intensity": ((0.55, 0.72), (1.28, 1.45)),
    "lighting.colour_temperature_K": ((2200.0, 2900.0), (8500.0, 11000.0)),
    "lighting.vignetting": ((0.0, 0.08), (0.62, 0.8)),
    "lighting.gradient_norm": ((0.3, 0.45),),
    "lighting.falloff": ((0.36, 0.5),),
    "lighting.reflection_radius_mm": ((6.0, 11.0), (36.0, 39.0)),
    "lighting.reflection_leds": frozenset({8, 12, 16}),
    "lighting.reflection_spot_mm": ((0.8, 1.3),),
    "lighting.reflection_strength": ((0.1, 0.25), (1.6, 2.2)),
    "shift.arc_width_mm": ((0.9, 2.5),),
    "shift.arc_strength": ((0.7, 1.5),),
    "shift.rim_asymmetry": ((0.75, 0.95),),
    "medium.kind": frozenset({"dyed"}),
    "medium.dye_transmission": ((0.62, 0.76),),
    "medium.haze": ((0.17, 0.26),),
    "background.kind": frozenset({"blue_drape", "brushed_steel", "yellow_plastic"}),
    "dish_look.wall_width_mm": ((0.6, 1.0), (3.0, 4.0)),
    "dish_look.wall_transmission": ((0.12, 0.32), (0.88, 0.97)),
    "dish_look.rim_highlight": ((0.0, 0.15), (1.3, 2.0)),
    "dish_look.meniscus_strength": ((0.0, 0.12),),
    "dish_look.shadow_strength": ((0.0, 0.08), (0.58, 0.8)),
    "dish_look.shadow_width_mm": ((6.0, 10.0),),
    "dish_look.dust_density": ((1.4, 2.5),),
    "dish_look.surface_sheen": ((0.08, 0.14),),
    "shift.meniscus_dark_width_mm": ((1.0, 3.0),),
    "shift.meniscus_dark_strength": ((0.3, 0.7),),
    "shift.wall_glow": ((0.0, 0.02), (0.2, 0.35)),
    "blood.density.low": ((0.5, 0.65), (0.5, 0.8)),
    "blood.density.heavy": ((0.3, 0.48), (1.7, 2.5)),
    "blood.absorption_bgr[0]": ((1.15, 1.4), (1.3, 1.7)),
    "blood.absorption_bgr[2]": ((0.42, 0.7), (0.0, 0.07)),
    "blood.scatter": ((1.0, 1.5), (0.04, 0.2)),
    "blood.scatter_bgr[1]": ((0.012, 0.026), (0.1, 0.16)),
    "blood.scatter_bgr[2]": ((0.12, 0.2), (0.66, 0.8)),
    "blood.haze_fraction.low": ((0.1, 0.2),),
    "blood.haze_fraction.heavy": ((0.5, 0.7),),
    "blood.feature_scale_mm": ((2.0, 4.0), (22.0, 32.0)),
    "blood.swirl": ((0.6, 1.0),),
    "blood.top_fraction": ((0.2, 0.35),),
    "blood.streak_pattern": frozenset({"thin", "curved", "across arc"}),
    "shift.streak_width_mm.thin": ((0.1, 0.3),),
    "shift.streak_radius_mm.curved": ((8.0, 30.0),),
    "tissue.colour": frozenset({"fat", "fascia", "liver"}),
    "tissue.texture_scale_mm": ((0.25, 0.5), (3.0, 4.5)),
    "tissue.texture_strength": ((0.26, 0.4),),
    "tissue.edge_band_mm": ((1.5, 2.4),),
    "tissue.shadow_strength": ((0.55, 0.75),),
    "tissue.wetness": ((1.2, 1.8),),
    "tissue.stain.C": ((0.25, 0.45),),
    "tissue.stain.D": ((0.65, 0.9),),
    "distractors.glare_strength": ((1.7, 2.1),),
    "distractors.glare_elongation": ((3.5, 5.5),),
    "distractors.bubbles": ((14, 30),),
    "distractors.fibre_colour": frozenset({"light"}),
    "camera.noise_sigma": ((7.0, 12.0),),
    "camera.defocus_sigma_px_1280": ((1.4, 2.2),),
    "camera.exposure_s": ((0.0004, 0.0015), (0.0155, 0.0167)),
    "camera.jpeg_quality": ((22, 45),),
    "camera.colour_cast_bgr[1]": ((0.82, 0.87), (1.13, 1.18)),
    "camera.gamma": ((0.7, 0.8), (1.22, 1.35)),
    "thread.colour": frozenset({"yellow", "orange", "brown", "white"}),
    "thread.width_mm": ((0.5, 0.75),),
    "thread.opacity": ((0.5, 0.7),),
    "needle.steel_bgr[1]": ((0.1, 0.17), (0.52, 0.65)),
    "needle.edge_darkness": ((0.55, 0.75), (0.02, 0.1)),
    "needle.specular": ((0.08, 0.3), (1.35, 2.0)),
    "needle.specular_width": ((0.3, 0.45), (0.05, 0.085)),
    "needle.bevel_brightness": ((0.3, 0.5), (1.8, 2.4)),
    "needle.contact_shadow": ((0.35, 0.5), (0.0, 0.04)),
}
"""The ``shift`` appearance's ranges (intervals; a set for a choice), by the names of :data:`TRAIN_RANGES`."""

TRAIN_RANGES: dict[str, tuple | frozenset] = {
    "lighting.intensity": ((0.8, 1.2),),
    "lighting.colour_temperature_K": ((3300.0, 7000.0),),
    "lighting.vignetting": ((0.15, 0.55),),
    "lighting.gradient_norm": ((0.0, 0.22),),
    "lighting.falloff": ((0.05, 0.3),),
    "lighting.reflection_radius_mm": ((14.0, 34.0),),
    "lighting.reflection_leds": frozenset({0, 24, 36, 48, 60}),
    "lighting.reflection_spot_mm": ((0.25, 0.7),),
    "lighting.reflection_strength": ((0.35, 1.4),),
    "shift.arc_width_mm": ((0.0, 0.0),),
    "shift.arc_strength": ((0.0, 0.0),),
    "shift.rim_asymmetry": ((0.45, 0.45),),
    "medium.kind": frozenset({"clear", "amber", "cloudy"}),
    "medium.dye_transmission": ((0.8, 1.0),),
    "medium.haze": ((0.0, 0.16),),
    "background.kind": frozenset({"white", "grey", "black", "mat", "wood", "printed"}),
    "dish_look.wall_width_mm": ((1.2, 2.6),),
    "dish_look.wall_transmission": ((0.45, 0.8),),
    "dish_look.rim_highlight": ((0.3, 1.0),),
    "dish_look.meniscus_strength": ((0.2, 0.7),),
    "dish_look.shadow_strength": ((0.15, 0.5),),
    "dish_look.shadow_width_mm": ((1.5, 5.0),),
    "dish_look.dust_density": ((0.0, 1.0),),
    "dish_look.surface_sheen": ((0.0, 0.06),),
    "shift.meniscus_dark_width_mm": ((0.0, 0.0),),
    "shift.meniscus_dark_strength": ((0.0, 0.0),),
    "shift.wall_glow": ((0.08, 0.08),),
    "blood.density.low": ((0.08, 0.45),),
    "blood.density.heavy": ((0.5, 1.6),),
    "blood.absorption_bgr[0]": ((0.85, 1.1),),
    "blood.absorption_bgr[2]": ((0.12, 0.3),),
    "blood.scatter": ((0.3, 0.9),),
    "blood.scatter_bgr[1]": ((0.033, 0.087),),
    "blood.scatter_bgr[2]": ((0.23, 0.61),),
    "blood.haze_fraction.low": ((0.0, 0.08),),
    "blood.haze_fraction.heavy": ((0.12, 0.45),),
    "blood.feature_scale_mm": ((5.0, 18.0),),
    "blood.swirl": ((0.05, 0.5),),
    "blood.top_fraction": ((0.02, 0.15),),
    "blood.streak_pattern": frozenset({"straight"}),
    "shift.streak_width_mm.thin": ((0.4, 2.5),),
    "shift.streak_radius_mm.curved": ((math.inf, math.inf),),
    "tissue.colour": frozenset({"pale", "pink", "salmon", "muscle", "dark muscle"}),
    "tissue.texture_scale_mm": ((0.6, 2.5),),
    "tissue.texture_strength": ((0.06, 0.2),),
    "tissue.edge_band_mm": ((0.3, 1.2),),
    "tissue.shadow_strength": ((0.15, 0.5),),
    "tissue.wetness": ((0.0, 1.0),),
    "tissue.stain.C": ((0.0, 0.2),),
    "tissue.stain.D": ((0.0, 0.6),),
    "distractors.glare_strength": ((0.4, 1.6),),
    "distractors.glare_elongation": ((1.0, 3.0),),
    "distractors.bubbles": ((0, 13),),
    "distractors.fibre_colour": frozenset({"dark"}),
    "camera.noise_sigma": ((1.5, 6.0),),
    "camera.defocus_sigma_px_1280": ((0.35, 1.1),),
    "camera.exposure_s": ((0.002, 0.014),),
    "camera.jpeg_quality": ((0, 0), (55, 95)),
    "camera.colour_cast_bgr[1]": ((0.88, 1.12),),
    "camera.gamma": ((0.85, 1.15),),
    "thread.colour": frozenset({"violet", "blue", "green", "black", "undyed"}),
    "thread.width_mm": ((0.2, 0.45),),
    "thread.opacity": ((0.75, 1.0),),
    "needle.steel_bgr[1]": ((0.18, 0.49),),
    "needle.edge_darkness": ((0.15, 0.5),),
    "needle.specular": ((0.45, 1.1),),
    "needle.specular_width": ((0.1, 0.22),),
    "needle.bevel_brightness": ((0.6, 1.6),),
    "needle.contact_shadow": ((0.05, 0.3),),
}
"""What :func:`sample_scene` draws for the ``train`` appearance: intervals (jittered colours: +-3 sigma) or a set."""


def _band(rng: np.random.Generator, name: str, style: int | None = None) -> float:
    """A value of the shift's range ``name``: from interval ``style`` (wrapped), or from one chosen at random."""
    bands = SHIFT_RANGES[name]
    i = int(rng.integers(len(bands))) if style is None else style % len(bands)
    return _u(rng, bands[i])


def _sample_lighting_shift(rng: np.random.Generator) -> Lighting:
    temperature = _band(rng, "lighting.colour_temperature_K")
    angle = rng.uniform(-math.pi, math.pi)
    g = _band(rng, "lighting.gradient_norm")
    return Lighting(
        intensity=_band(rng, "lighting.intensity"),
        colour_temperature_K=temperature,
        white_balance_bgr=_white_balance(temperature),
        vignetting=_band(rng, "lighting.vignetting"),
        gradient=(float(g * math.cos(angle)), float(g * math.sin(angle))),
        light_center_mm=tuple(float(c) for c in rng.normal(0.0, 6.0, 2)),  # type: ignore[arg-type]
        falloff=_band(rng, "lighting.falloff"),
        reflection=bool(rng.random() < 0.5),
        reflection_radius_mm=_band(rng, "lighting.reflection_radius_mm"),
        reflection_center_mm=tuple(float(c) for c in rng.normal(0.0, 3.0, 2)),  # type: ignore[arg-type]
        reflection_leds=int(rng.choice(sorted(SHIFT_RANGES["lighting.reflection_leds"]))),
        reflection_spot_mm=_band(rng, "lighting.reflection_spot_mm"),
        reflection_strength=_band(rng, "lighting.reflection_strength"),
    )


def _sample_medium_shift(rng: np.random.Generator) -> Medium:
    # A dyed, milky medium: a blue-green dye takes red, a violet one green (no trained medium takes
    # either below 0.8); far more haze than any trained medium.
    viscosity = float(math.exp(rng.uniform(math.log(0.2), math.log(10.0))))
    dye = _band(rng, "medium.dye_transmission")
    other = _u(rng, (0.86, 0.95))
    return Medium(
        kind="dyed",
        viscosity_Pa_s=viscosity,
        transmission_bgr=(_u(rng, (0.85, 0.95)), *((other, dye) if rng.random() < 0.5 else (dye, other))),
        haze=_band(rng, "medium.haze"),
        haze_bgr=_jitter(rng, (0.88, 0.9, 0.86), 0.05),
        schlieren=_u(rng, (0.07, 0.12)) * min(1.0, viscosity),
    )


_SHIFT_BACKGROUNDS = {
    # kind: (colour BGR, texture strength)
    "blue_drape": ((0.62, 0.42, 0.2), 0.05),
    "brushed_steel": ((0.6, 0.61, 0.6), 0.04),
    "yellow_plastic": ((0.25, 0.72, 0.82), 0.03),
}


def _sample_background_shift(rng: np.random.Generator) -> Background:
    kind = str(rng.choice(list(_SHIFT_BACKGROUNDS)))
    colour, texture = _SHIFT_BACKGROUNDS[kind]
    return Background(
        kind=kind,
        colour_bgr=_jitter(rng, colour, 0.06),
        texture_strength=texture * _u(rng, (0.6, 1.4)),
        texture_scale_mm=_u(rng, (0.3, 2.0)),
        line_spacing_mm=0.0,
        line_colour_bgr=tuple(0.85 * c for c in colour),  # type: ignore[arg-type]
        line_angle=float(rng.uniform(0, math.pi)),
        coils_visible=bool(rng.random() < 0.6),
        coil_colour_bgr=_jitter(rng, _COIL_COLOURS[int(rng.integers(len(_COIL_COLOURS)))], 0.1),
        coil_radius_mm=_u(rng, (14.0, 22.0)),
        coil_distance_mm=_u(rng, (62.0, 72.0)),
    )


def _sample_dish_look_shift(rng: np.random.Generator) -> DishLook:
    return DishLook(
        wall_width_mm=_band(rng, "dish_look.wall_width_mm"),
        wall_transmission=_band(rng, "dish_look.wall_transmission"),
        rim_highlight=_band(rng, "dish_look.rim_highlight"),
        meniscus_width_mm=_u(rng, (1.0, 3.0)),
        meniscus_strength=_band(rng, "dish_look.meniscus_strength"),
        shadow_strength=_band(rng, "dish_look.shadow_strength"),
        shadow_width_mm=_band(rng, "dish_look.shadow_width_mm"),
        dust_density=_band(rng, "dish_look.dust_density"),
        surface_sheen=_band(rng, "dish_look.surface_sheen"),
    )


def _sample_blood_shift(rng: np.random.Generator, category: str, cfg: SceneConfig, radius_mm: float) -> Blood:
    heavy = category in ("B", "D")
    style = int(rng.integers(len(_BLOOD_STYLES)))
    if not heavy and rng.random() < cfg.no_blood_probability:
        level, density, coverage = "none", 0.0, 0.0
    elif heavy:
        level, density, coverage = "heavy", _band(rng, "blood.density.heavy", style), _u(rng, cfg.heavy_blood_coverage)
    else:
        level, density, coverage = "low", _band(rng, "blood.density.low", style), _u(rng, cfg.low_blood_coverage)
    clots: list[tuple[float, float, float, float]] = []
    if level != "none":
        for _ in range(int(rng.integers(0, 5 if heavy else 3))):
            p = _random_point_in_disc(rng, radius_mm - 6.0)
            clots.append((float(p[0]), float(p[1]), _u(rng, (1.0, 6.0)), density * _u(rng, (1.0, 2.0))))
    # Maroon: old, browner blood that scatters a dark colour back; dye: a saturated, translucent red.
    scatter_bgr = (_u(rng, (0.01, 0.03)), _band(rng, "blood.scatter_bgr[1]", style),
                   _band(rng, "blood.scatter_bgr[2]", style))
    return Blood(
        level=level,
        density=density,
        coverage=coverage,
        haze_fraction=_band(rng, "blood.haze_fraction.heavy" if heavy else "blood.haze_fraction.low"),
        feature_scale_mm=_band(rng, "blood.feature_scale_mm"),
        swirl=_band(rng, "blood.swirl"),
        absorption_bgr=(_band(rng, "blood.absorption_bgr[0]", style), 1.0, _band(rng, "blood.absorption_bgr[2]", style)),
        scatter_bgr=scatter_bgr,
        scatter=_band(rng, "blood.scatter", style),
        top_fraction=_band(rng, "blood.top_fraction"),
        clots=tuple(clots),
        streaks=(),  # the shift's streaks are curved, thin or cross the reflected arc (ShiftLook.streaks)
    )


_SHIFT_TISSUE_COLOURS = {
    # name: (surface, cut face) BGR: pale yellow fat, grey-white fascia, dark liver.
    "fat": ((0.5, 0.78, 0.88), (0.62, 0.85, 0.92)),
    "fascia": ((0.7, 0.71, 0.72), (0.8, 0.8, 0.82)),
    "liver": ((0.1, 0.12, 0.3), (0.2, 0.25, 0.45)),
}
_TRAIN_TISSUE_NAMES = ("pale", "pink", "salmon", "muscle", "dark muscle")


def _tissue_slab_shift(rng: np.random.Generator, category: str, poly: np.ndarray) -> TissueSlab:
    name = str(rng.choice(list(_SHIFT_TISSUE_COLOURS)))
    colour, edge = _SHIFT_TISSUE_COLOURS[name]
    return TissueSlab(
        polygon_mm=tuple((float(x), float(y)) for x, y in np.asarray(poly, dtype=float).reshape(-1, 2)),
        colour_bgr=_jitter(rng, colour, 0.04),
        edge_colour_bgr=_jitter(rng, edge, 0.04),
        fibre_angle=float(rng.uniform(0, math.pi)),
        texture_scale_mm=_band(rng, "tissue.texture_scale_mm"),
        texture_strength=_band(rng, "tissue.texture_strength"),
        edge_band_mm=_band(rng, "tissue.edge_band_mm"),
        shadow_strength=_band(rng, "tissue.shadow_strength"),
        wetness=_band(rng, "tissue.wetness"),
        stain=_band(rng, f"tissue.stain.{category}"),
    )


def _sample_tissue_shift(rng: np.random.Generator, category: str, cfg: SceneConfig,
                         radius_mm: float) -> tuple[TissueSlab, ...]:
    outlines = _sample_tissue(rng, category, cfg, radius_mm)  # the training outlines, a new look
    return tuple(_tissue_slab_shift(rng, category, s.polygon_array_mm()) for s in outlines)


def _sample_distractors_shift(rng: np.random.Generator, radius_mm: float) -> Distractors:
    base = _sample_distractors(rng, radius_mm)
    edges = []
    for e in base.edges:
        if e[9] != 0:  # fibres in the medium: light lint instead of dark
            e = (*e[:5], *_jitter(rng, (0.82, 0.84, 0.86), 0.05), e[8], e[9])
        edges.append(e)
    glare = tuple((x, y, r, _band(rng, "distractors.glare_strength"), _band(rng, "distractors.glare_elongation"), a)
                  for x, y, r, _, _, a in base.glare)
    bubbles = []
    lo, hi = SHIFT_RANGES["distractors.bubbles"][0]
    for _ in range(int(rng.integers(lo, hi + 1))):
        p = _random_point_in_disc(rng, radius_mm - 2.0)
        bubbles.append((float(p[0]), float(p[1]), float(math.exp(rng.uniform(math.log(0.25), math.log(2.5))))))
    return Distractors(edges=tuple(edges), glare=glare, bubbles=tuple(bubbles))


def _sample_camera_shift(rng: np.random.Generator, scale: float) -> CameraEffects:
    lo, hi = SHIFT_RANGES["camera.jpeg_quality"][0]
    return CameraEffects(
        noise_sigma=_band(rng, "camera.noise_sigma"),
        defocus_sigma_px=_band(rng, "camera.defocus_sigma_px_1280") * max(scale, 0.35),
        exposure_s=_band(rng, "camera.exposure_s"),
        # A green or magenta tint the white balance leaves (the temperature's cast is blue-red).
        colour_cast_bgr=(_u(rng, (0.97, 1.03)), _band(rng, "camera.colour_cast_bgr[1]"), _u(rng, (0.97, 1.03))),
        gamma=_band(rng, "camera.gamma"),
        jpeg_quality=int(rng.integers(lo, hi + 1)),
    )


_SHIFT_THREAD_COLOURS = {
    "yellow": (0.1, 0.75, 0.85),
    "orange": (0.1, 0.42, 0.85),
    "brown": (0.08, 0.12, 0.3),
    "white": (0.93, 0.94, 0.94),
}
_TRAIN_THREAD_NAMES = ("violet", "blue", "green", "black", "undyed")


def _sample_thread_shift(rng: np.random.Generator) -> ThreadLook:
    n_terms = 3
    name = str(rng.choice(list(_SHIFT_THREAD_COLOURS)))
    return ThreadLook(
        present=True,
        colour_bgr=_jitter(rng, _SHIFT_THREAD_COLOURS[name], 0.03),
        width_mm=_band(rng, "thread.width_mm"),
        length_mm=_u(rng, (30.0, 80.0)),
        opacity=_band(rng, "thread.opacity"),
        start_angle=float(rng.normal(0.0, 0.35)),
        curvature_amplitudes=tuple(float(a) for a in rng.uniform(0.0, 0.12, n_terms) / (1 + np.arange(n_terms))),
        curvature_phases=tuple(float(p) for p in rng.uniform(-math.pi, math.pi, n_terms)),
    )


def _sample_needle_shift(rng: np.random.Generator) -> NeedleLook:
    finish = int(rng.integers(len(_FINISHES)))  # 0 dull (bead-blasted, dark), 1 shiny (mirror polished)
    grey = _band(rng, "needle.steel_bgr[1]", finish)
    return NeedleLook(
        steel_bgr=(grey * _u(rng, (0.97, 1.03)), grey, grey * 0.98 * _u(rng, (0.97, 1.03))),
        edge_darkness=_band(rng, "needle.edge_darkness", finish),
        specular=_band(rng, "needle.specular", finish),
        specular_offset=_u(rng, (0.08, 0.45)) * float(rng.choice([-1.0, 1.0])),
        specular_width=_band(rng, "needle.specular_width", finish),
        bevel_length_mm=_u(rng, (1.2, 2.2)),
        bevel_brightness=_band(rng, "needle.bevel_brightness", finish),
        contact_shadow=_band(rng, "needle.contact_shadow", finish),
    )


def _arc_points(rng: np.random.Generator, start: np.ndarray, heading: float, length: float,
                radius: float, n: int = 12) -> tuple[PointMM, ...]:
    """A circular arc of ``length`` and curvature radius ``radius`` from ``start``, turning either way."""
    turn = float(rng.choice([-1.0, 1.0])) / radius
    s = np.linspace(0.0, length, n)
    h = heading + turn * s
    if abs(turn) > 1e-12:
        x = start[0] + (np.sin(h) - math.sin(heading)) / turn
        y = start[1] - (np.cos(h) - math.cos(heading)) / turn
    else:
        x, y = start[0] + s * math.cos(heading), start[1] + s * math.sin(heading)
    return tuple((float(a), float(b)) for a, b in zip(x, y))


def _inside(points: tuple[PointMM, ...], radius_mm: float) -> tuple[PointMM, ...]:
    """Points pulled inside a disc of ``radius_mm`` (a streak stops at the wall)."""
    p = np.asarray(points, float)
    r = np.hypot(p[:, 0], p[:, 1])
    over = r > radius_mm
    p[over] *= (radius_mm / r[over])[:, None]
    return tuple((float(a), float(b)) for a, b in p)


def _sample_shift_look(rng: np.random.Generator, blood: Blood, radius_mm: float) -> ShiftLook:
    arc = bool(rng.random() < 0.85)
    arc_center = tuple(float(c) for c in rng.normal(0.0, 4.0, 2))
    arc_radius = _u(rng, (18.0, 38.0))
    arc_mid = float(rng.uniform(-math.pi, math.pi))
    arc_span = _u(rng, (0.6, 2.4))
    heavy = blood.level == "heavy"
    kind_blood = 0 if blood.level != "none" else 1
    base_density = max(blood.density, 0.3)
    streaks = []
    # Curved streaks of blood (or of the dark pigment where there is no blood).
    for _ in range(int(rng.integers(2, 6) if heavy else rng.integers(1, 4))):
        p = _random_point_in_disc(rng, radius_mm - 10.0)
        pts = _arc_points(rng, p, rng.uniform(-math.pi, math.pi), _u(rng, (12.0, 40.0)),
                          _band(rng, "shift.streak_radius_mm.curved"))
        streaks.append((_inside(pts, radius_mm - 2.0), _u(rng, (0.3, 1.5)), base_density * _u(rng, (0.6, 1.6)),
                        kind_blood))
    # Thin dark streaks: straight or gently bent, thinner than any trained streak.
    for _ in range(int(rng.integers(1, 5))):
        p = _random_point_in_disc(rng, radius_mm - 8.0)
        pts = _arc_points(rng, p, rng.uniform(-math.pi, math.pi), _u(rng, (10.0, 35.0)), _u(rng, (40.0, 200.0)))
        streaks.append((_inside(pts, radius_mm - 2.0), _band(rng, "shift.streak_width_mm.thin"), _u(rng, (1.0, 2.5)),
                        1))
    # Streaks crossing the reflected arc: a dark bar over a bright band, the look-alike of a needle.
    if arc:
        for _ in range(int(rng.integers(1, 4))):
            a = arc_mid + rng.uniform(-0.45, 0.45) * arc_span
            on_arc = np.asarray(arc_center) + arc_radius * np.array([math.cos(a), math.sin(a)])
            heading = a + rng.uniform(-0.5, 0.5) + (math.pi if rng.random() < 0.5 else 0.0)
            length = _u(rng, (10.0, 25.0))
            start = on_arc - 0.5 * length * np.array([math.cos(heading), math.sin(heading)])
            pts = _arc_points(rng, start, heading, length, _u(rng, (30.0, 120.0)), n=8)
            streaks.append((_inside(pts, radius_mm - 2.0), _u(rng, (0.45, 1.0)),
                            base_density * _u(rng, (0.8, 1.6)) if kind_blood == 0 else _u(rng, (0.8, 1.8)), kind_blood))
    return ShiftLook(
        arc=arc,
        arc_center_mm=arc_center,  # type: ignore[arg-type]
        arc_radius_mm=arc_radius,
        arc_mid_angle=arc_mid,
        arc_span=arc_span,
        arc_width_mm=_band(rng, "shift.arc_width_mm"),
        arc_strength=_band(rng, "shift.arc_strength"),
        meniscus_dark_width_mm=_band(rng, "shift.meniscus_dark_width_mm"),
        meniscus_dark_strength=_band(rng, "shift.meniscus_dark_strength"),
        wall_glow=_band(rng, "shift.wall_glow"),
        rim_asymmetry=_band(rng, "shift.rim_asymmetry"),
        streaks=tuple(streaks),
        dark_absorption_bgr=(_u(rng, (0.9, 1.1)), 1.0, _u(rng, (0.75, 0.95))),
    )


def _nearest_name(colour: BGR, palette: dict) -> str:
    return min(palette, key=lambda n: sum((a - b) ** 2 for a, b in zip(colour, palette[n])))


def scene_parameters(scene: Scene) -> dict[str, list]:
    """Every appearance parameter of :data:`TRAIN_RANGES` in ``scene``, as lists (one value per slab, glare, streak...).

    A parameter that does not apply (blood density in a scene without blood, tissue in A) is an empty list.
    """
    sh = scene.shift or ShiftLook()
    lit, med, look, blood, cam, th, nd = (scene.lighting, scene.medium, scene.dish_look, scene.blood, scene.camera,
                                          scene.thread, scene.needle)
    scale = min(scene.image_size[0] / REFERENCE_IMAGE_SIZE[0], scene.image_size[1] / REFERENCE_IMAGE_SIZE[1])
    has_blood = blood.level != "none"
    heavy = blood.level == "heavy"
    tissue_palette = dict(zip(_TRAIN_TISSUE_NAMES, (c for c, _ in _TISSUE_COLOURS)))
    tissue_palette.update({n: c for n, (c, _) in _SHIFT_TISSUE_COLOURS.items()})
    thread_palette = dict(zip(_TRAIN_THREAD_NAMES, _THREAD_COLOURS))
    thread_palette.update(_SHIFT_THREAD_COLOURS)
    thin = [w for pts, w, d, k in sh.streaks if w < 0.4]
    curved, patterns = [], []
    for pts, w, d, k in sh.streaks:
        p = np.asarray(pts, float)
        # Radius of the circle through the ends and the middle point.
        a, b, c = p[0], p[len(p) // 2], p[-1]
        area = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) / 2
        sides = np.linalg.norm(a - b) * np.linalg.norm(b - c) * np.linalg.norm(c - a)
        bend = sides / (4 * area) if area > 1e-9 else math.inf
        if w >= 0.4:
            curved.append(bend)
        patterns.append("thin" if w < 0.4 else "curved" if bend <= 30.0 + 1e-6 else "across arc")
    fibres = ["light" if min(e[5:8]) > 0.6 else "dark" for e in scene.distractors.edges if e[9] != 0]
    return {
        "lighting.intensity": [lit.intensity],
        "lighting.colour_temperature_K": [lit.colour_temperature_K],
        "lighting.vignetting": [lit.vignetting],
        "lighting.gradient_norm": [math.hypot(*lit.gradient)],
        "lighting.falloff": [lit.falloff],
        "lighting.reflection_radius_mm": [lit.reflection_radius_mm] if lit.reflection else [],
        "lighting.reflection_leds": [lit.reflection_leds] if lit.reflection else [],
        "lighting.reflection_spot_mm": [lit.reflection_spot_mm] if lit.reflection else [],
        "lighting.reflection_strength": [lit.reflection_strength] if lit.reflection else [],
        "shift.arc_width_mm": [sh.arc_width_mm] if sh.arc else [],
        "shift.arc_strength": [sh.arc_strength] if sh.arc else [],
        "shift.rim_asymmetry": [sh.rim_asymmetry],
        "medium.kind": [med.kind],
        "medium.dye_transmission": [min(med.transmission_bgr[1:])],
        "medium.haze": [med.haze],
        "background.kind": [scene.background.kind],
        "dish_look.wall_width_mm": [look.wall_width_mm],
        "dish_look.wall_transmission": [look.wall_transmission],
        "dish_look.rim_highlight": [look.rim_highlight],
        "dish_look.meniscus_strength": [look.meniscus_strength],
        "dish_look.shadow_strength": [look.shadow_strength],
        "dish_look.shadow_width_mm": [look.shadow_width_mm],
        "dish_look.dust_density": [look.dust_density],
        "dish_look.surface_sheen": [look.surface_sheen],
        "shift.meniscus_dark_width_mm": [sh.meniscus_dark_width_mm],
        "shift.meniscus_dark_strength": [sh.meniscus_dark_strength],
        "shift.wall_glow": [sh.wall_glow],
        "blood.density.low": [blood.density] if blood.level == "low" else [],
        "blood.density.heavy": [blood.density] if heavy else [],
        "blood.absorption_bgr[0]": [blood.absorption_bgr[0]] if has_blood else [],
        "blood.absorption_bgr[2]": [blood.absorption_bgr[2]] if has_blood else [],
        "blood.scatter": [blood.scatter] if has_blood else [],
        "blood.scatter_bgr[1]": [blood.scatter_bgr[1]] if has_blood else [],
        "blood.scatter_bgr[2]": [blood.scatter_bgr[2]] if has_blood else [],
        "blood.haze_fraction.low": [blood.haze_fraction] if blood.level == "low" else [],
        "blood.haze_fraction.heavy": [blood.haze_fraction] if heavy else [],
        "blood.feature_scale_mm": [blood.feature_scale_mm] if has_blood else [],
        "blood.swirl": [blood.swirl] if has_blood else [],
        "blood.top_fraction": [blood.top_fraction] if has_blood else [],
        "blood.streak_pattern": ["straight"] * len(blood.streaks) + patterns,
        "shift.streak_width_mm.thin": thin if scene.shift is not None else [w for *_, w, _ in blood.streaks],
        "shift.streak_radius_mm.curved": curved if scene.shift is not None else [math.inf] * len(blood.streaks),
        "tissue.colour": [_nearest_name(s.colour_bgr, tissue_palette) for s in scene.tissue],
        "tissue.texture_scale_mm": [s.texture_scale_mm for s in scene.tissue],
        "tissue.texture_strength": [s.texture_strength for s in scene.tissue],
        "tissue.edge_band_mm": [s.edge_band_mm for s in scene.tissue],
        "tissue.shadow_strength": [s.shadow_strength for s in scene.tissue],
        "tissue.wetness": [s.wetness for s in scene.tissue],
        "tissue.stain.C": [s.stain for s in scene.tissue] if scene.category == "C" else [],
        "tissue.stain.D": [s.stain for s in scene.tissue] if scene.category == "D" else [],
        "distractors.glare_strength": [g[3] for g in scene.distractors.glare],
        "distractors.glare_elongation": [g[4] for g in scene.distractors.glare],
        "distractors.bubbles": [len(scene.distractors.bubbles)],
        "distractors.fibre_colour": fibres,
        "camera.noise_sigma": [cam.noise_sigma],
        "camera.defocus_sigma_px_1280": [cam.defocus_sigma_px / max(scale, 0.35)],
        "camera.exposure_s": [cam.exposure_s],
        "camera.jpeg_quality": [cam.jpeg_quality],
        "camera.colour_cast_bgr[1]": [cam.colour_cast_bgr[1]],
        "camera.gamma": [cam.gamma],
        "thread.colour": [_nearest_name(th.colour_bgr, thread_palette)] if th.present else [],
        "thread.width_mm": [th.width_mm] if th.present else [],
        "thread.opacity": [th.opacity] if th.present else [],
        "needle.steel_bgr[1]": [nd.steel_bgr[1]],
        "needle.edge_darkness": [nd.edge_darkness],
        "needle.specular": [nd.specular],
        "needle.specular_width": [nd.specular_width],
        "needle.bevel_brightness": [nd.bevel_brightness],
        "needle.contact_shadow": [nd.contact_shadow],
    }


def sample_scene(
    category: str,
    rng: np.random.Generator,
    *,
    image_size: tuple[int, int] = REFERENCE_IMAGE_SIZE,
    config: SceneConfig | None = None,
    appearance: str = "train",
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
    appearance : {"train", "shift"}
        ``train`` (default): the distribution every model was trained on. ``shift``: a held-out
        one, every appearance parameter outside its training range (:data:`SHIFT_RANGES`) and the
        shift-only elements of :class:`ShiftLook` (a reflected arc, a dark meniscus, curved and thin
        streaks); the same geometry and needle. ``config`` sets the geometry and the blood's coverage.

    Returns
    -------
    Scene
    """
    if category not in CATEGORIES:
        raise InputError(f"category must be one of {', '.join(CATEGORIES)}, got {category!r}")
    if appearance not in APPEARANCES:
        raise InputError(f"appearance must be one of {', '.join(APPEARANCES)}, got {appearance!r}")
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
    if appearance == "shift":
        texture_seed = int(rng.integers(0, 2**31 - 1))
        lighting = _sample_lighting_shift(rng)
        medium = _sample_medium_shift(rng)
        background = _sample_background_shift(rng)
        dish_look = _sample_dish_look_shift(rng)
        blood = _sample_blood_shift(rng, category, cfg, radius_mm)
        return Scene(
            category=category,
            image_size=(width, height),
            dish=dish,
            texture_seed=texture_seed,
            lighting=lighting,
            medium=medium,
            background=background,
            dish_look=dish_look,
            blood=blood,
            tissue=_sample_tissue_shift(rng, category, cfg, radius_mm),
            distractors=_sample_distractors_shift(rng, radius_mm),
            camera=_sample_camera_shift(rng, scale),
            thread=_sample_thread_shift(rng),
            needle=_sample_needle_shift(rng),
            appearance="shift",
            shift=_sample_shift_look(rng, blood, radius_mm),
        )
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
