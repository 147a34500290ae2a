"""A randomised family of Petri-dish rim looks with known ground truth, for ``msx calibrate-dish``.

Not msx's own renderer (:mod:`magsuture.sim`): an independent, deliberately
simple generator of the looks a dish's rim takes on other benches, so the
detector is tested on what it was not tuned on. Every image shows, from the
centre outward:

* the fluid (clear, pink, saturated blood red, dark red, dark, or close to the
  background), with distractors lying in it (a dark needle-like bar, tissue blobs,
  some of them over the rim);
* the meniscus: the fluid shaded darker or lighter over its last 0-3 mm before the
  wall (a power-law, linear or S-shaped ramp);
* **the rim**: the fluid's edge at the inner wall of the dish, a circle of known
  centre and radius (the ground truth: what the dish's 85 mm inner diameter refers to);
* the wall, an annulus 0.5-2 mm wide, lighter or darker than the fluid (or as grey as
  the bench seen through it), uneven around, with glare arcs;
* the background (a bench, grey or coloured, unevenly lit).

The dish may be off-centre or cut by the frame's edge; the camera adds blur, noise
and JPEG compression. The rim is visible by construction: the fluid's colour at
the wall differs from the wall's by at least :data:`MIN_RIM_STEP` grey levels
(Euclidean distance in BGR).

Sizes: the 85 mm dish spans ~800-1000 px at 1280 x 1024 (~9.4-11.8 px/mm), and
the same fraction of a smaller frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DISH_MM = 85.0
MIN_RIM_STEP = 18.0
"""Least colour step (BGR distance, grey levels) between the fluid at the wall and the wall."""


@dataclass(frozen=True)
class RimCase:
    """One image of the family and its truth."""

    image: np.ndarray
    center: tuple[float, float]
    radius: float
    px_per_mm: float
    look: str
    """What was drawn, in words (for failure messages)."""


def _coverage(d: np.ndarray, radius: float) -> np.ndarray:
    """Anti-aliased inside-ness of a disc: the 50% level lies on the circle (pixel centres at integers)."""
    return np.clip(radius - d + 0.5, 0.0, 1.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _fluid_colour(rng: np.random.Generator, background: np.ndarray) -> tuple[str, np.ndarray]:
    kind = str(rng.choice(["clear", "pink", "red", "dark red", "dark", "near background", "random"]))
    if kind == "clear":
        c = background * rng.uniform(0.8, 1.0) + rng.uniform(-10, 10, 3)
    elif kind == "pink":
        c = np.array([rng.uniform(100, 160), rng.uniform(90, 150), rng.uniform(180, 235)])
    elif kind == "red":  # saturated, blood-like
        c = np.array([rng.uniform(0, 25), rng.uniform(0, 25), rng.uniform(120, 235)])
    elif kind == "dark red":
        c = np.array([rng.uniform(0, 15), rng.uniform(0, 15), rng.uniform(45, 100)])
    elif kind == "dark":
        c = np.full(3, rng.uniform(15, 50)) + rng.uniform(-5, 5, 3)
    elif kind == "near background":  # low contrast against the bench
        c = background + rng.choice([-1, 1]) * rng.uniform(4, 14, 3)
    else:
        c = rng.uniform(0, 255, 3)
    return kind, np.clip(c, 0, 255)


def rim_case(seed: int, size: tuple[int, int] = (640, 512)) -> RimCase:
    """Draw case ``seed`` of the family at ``size`` = (width, height)."""
    rng = np.random.default_rng(seed)
    w, h = size
    k = rng.uniform(800, 1000) / DISH_MM * (min(w / 1280, h / 1024))  # px per mm
    radius = 0.5 * DISH_MM * k
    # Off-centre, or cut by the frame's edge (up to a sixth of the radius beyond it).
    if rng.random() < 0.3:
        push = rng.uniform(0.03, 0.17) * radius
        side = int(rng.integers(4))
        cu = w / 2 + rng.uniform(-1, 1) * max(0.0, w / 2 - radius)
        cv = h / 2 + rng.uniform(-1, 1) * max(0.0, h / 2 - radius)
        if side < 2:
            cu = radius - push if side == 0 else w - radius + push
        else:
            cv = radius - push if side == 2 else h - radius + push
        placement = "cut by the frame"
    else:
        cu = w / 2 + rng.uniform(-1, 1) * max(2.0, w / 2 - radius - 2) * 0.7
        cv = h / 2 + rng.uniform(-1, 1) * max(2.0, h / 2 - radius - 2) * 0.7
        placement = "off-centre" if np.hypot(cu - w / 2, cv - h / 2) > 0.02 * radius else "centred"
    cu, cv = float(cu + rng.uniform(-0.5, 0.5)), float(cv + rng.uniform(-0.5, 0.5))

    u = np.arange(w, dtype=np.float64)[None, :]
    v = np.arange(h, dtype=np.float64)[:, None]
    d = np.hypot(u - cu, v - cv)
    phi = np.arctan2(v - cv, u - cu)

    # Background: a bench, grey or coloured, unevenly lit, faintly textured.
    if rng.random() < 0.6:
        background = np.full(3, rng.uniform(50, 210)) + rng.uniform(-6, 6, 3)
        bg_kind = "grey bench"
    else:
        background = rng.uniform(20, 230, 3)
        bg_kind = "coloured bench"
    fluid_kind, fluid = _fluid_colour(rng, background)

    # Meniscus: the fluid shaded over its last m mm before the wall.
    m_mm = 0.0 if rng.random() < 0.15 else rng.uniform(0.3, 3.0)
    menisc_dark = rng.random() < 0.6
    shape = str(rng.choice(["power", "linear", "S"]))
    power = rng.uniform(1.5, 3.0)
    for _ in range(50):
        b = rng.uniform(0.2, 0.7) if menisc_dark else rng.uniform(0.1, 0.5)
        menisc_end = fluid * (1 - b) if menisc_dark else fluid + (255 - fluid) * b
        rim_fluid = menisc_end if m_mm > 0 else fluid
        wall_kind = str(rng.choice(["lighter", "darker", "as the bench"]))
        if wall_kind == "lighter":
            wall = rim_fluid + (255 - rim_fluid) * rng.uniform(0.15, 0.7)
        elif wall_kind == "darker":
            wall = rim_fluid * rng.uniform(0.2, 0.75)
        else:
            wall = background * rng.uniform(0.85, 1.05)
        wall = np.clip(wall, 0, 255)
        if np.linalg.norm(wall - rim_fluid) >= MIN_RIM_STEP / 0.85:  # 0.85: the uneven-around floor below
            break
    wall_mm = rng.uniform(0.5, 2.0)
    outer = radius + wall_mm * k

    img = np.broadcast_to(background, (h, w, 3)).astype(np.float64)
    # Bench texture and a soft shadow of the dish on it.
    tex = cv2.GaussianBlur(rng.normal(0, 1, (h // 8 + 1, w // 8 + 1)), (0, 0), 1.5)
    tex = cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC)
    img = img * (1 + 0.05 * tex[..., None])
    if rng.random() < 0.5:
        shadow = 0.25 * rng.uniform(0, 1) * np.exp(-np.maximum(d - outer, 0) / (rng.uniform(1, 5) * k))
        img = img * (1 - shadow * (d > outer))[..., None]

    # Wall, uneven around.
    around = 1 + 0.15 * np.cos(phi - rng.uniform(-np.pi, np.pi)) * rng.uniform(0, 1)
    wall_img = np.clip(wall[None, None, :] * around[..., None], 0, 255)
    cover_outer = _coverage(d, outer)[..., None]
    img = img * (1 - cover_outer) + wall_img * cover_outer
    # Glare arcs on the wall (saturated).
    n_glare = int(rng.integers(0, 4))
    for _ in range(n_glare):
        a0, span = rng.uniform(-np.pi, np.pi), rng.uniform(np.radians(5), np.radians(40))
        dphi = np.angle(np.exp(1j * (phi - a0)))
        r_mid = radius + rng.uniform(0.3, 0.7) * wall_mm * k
        half_w = max(0.6, rng.uniform(0.15, 0.35) * wall_mm * k)
        g = np.exp(-((d - r_mid) / half_w) ** 4) * _smoothstep((span / 2 - np.abs(dphi)) / (0.2 * span))
        img = img + (rng.uniform(150, 400) * g)[..., None]

    # Fluid and meniscus.
    fl = np.broadcast_to(fluid, (h, w, 3)).astype(np.float64)
    if m_mm > 0:
        x = np.clip((d - (radius - m_mm * k)) / (m_mm * k), 0, 1)
        t = x ** power if shape == "power" else x if shape == "linear" else _smoothstep(x)
        fl = fl + (menisc_end - fluid)[None, None, :] * t[..., None]
    fl = fl * (1 + 0.02 * tex[..., None])
    cover = _coverage(d, radius)[..., None]
    img = img * (1 - cover) + fl * cover

    # Distractors in the fluid: tissue blobs (some over the rim) and a dark needle-like bar.
    n_blobs = int(rng.integers(0, 4))
    for _ in range(n_blobs):
        rr = radius * (rng.uniform(0.0, 0.8) if rng.random() < 0.6 else rng.uniform(0.95, 1.03))
        a = rng.uniform(-np.pi, np.pi)
        centre = (int(cu + rr * np.cos(a)), int(cv + rr * np.sin(a)))
        axes = (int(rng.uniform(1.5, 5) * k), int(rng.uniform(1, 3.5) * k))
        colour = (rng.uniform(60, 170), rng.uniform(60, 140), rng.uniform(120, 230))
        layer = np.array(img, order="C")  # a copy
        cv2.ellipse(layer, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1, cv2.LINE_AA)
        img = 0.15 * img + 0.85 * layer
    has_bar = rng.random() < 0.7
    if has_bar:
        length, width = rng.uniform(8, 20) * k, rng.uniform(0.4, 1.0) * k
        rr, a, ang = radius * rng.uniform(0, 0.7), rng.uniform(-np.pi, np.pi), rng.uniform(0, np.pi)
        p = np.array([cu + rr * np.cos(a), cv + rr * np.sin(a)])
        e = 0.5 * length * np.array([np.cos(ang), np.sin(ang)])
        sh = 4
        p0, p1 = (tuple(int(x) for x in np.round(q * 2**sh)) for q in (p - e, p + e))
        img = np.ascontiguousarray(img)
        cv2.line(img, p0, p1, (float(rng.uniform(10, 45)),) * 3, max(1, int(round(width))), cv2.LINE_AA,
                 shift=sh)

    # Camera: vignetting, blur, noise, JPEG.
    vign = 1 - rng.uniform(0, 0.25) * ((u - w / 2) ** 2 + (v - h / 2) ** 2) / (0.5 * np.hypot(w, h)) ** 2
    img = img * vign[..., None]
    blur = rng.uniform(0.3, 1.2) * max(1.0, k / 10)
    img = cv2.GaussianBlur(img, (0, 0), blur)
    noise = rng.uniform(0.5, 5.0)
    img = np.clip(np.round(img + rng.normal(0, noise, img.shape)), 0, 255).astype(np.uint8)
    jpeg = int(rng.integers(55, 96)) if rng.random() < 0.5 else None
    if jpeg is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg])
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    look = (f"seed {seed} {w}x{h} {k:.2f} px/mm, {placement}, {bg_kind} {np.round(background).astype(int).tolist()}, "
            f"{fluid_kind} fluid {np.round(fluid).astype(int).tolist()}, "
            f"meniscus {m_mm:.1f} mm {'darker' if menisc_dark else 'lighter'} {shape}, "
            f"wall {wall_mm:.1f} mm {wall_kind} {np.round(wall).astype(int).tolist()}, "
            f"{n_glare} glare arcs, {n_blobs} blobs, {'a bar, ' if has_bar else ''}blur {blur:.1f} px, "
            f"noise {noise:.1f}, {'JPEG q%d' % jpeg if jpeg else 'no JPEG'}")
    return RimCase(img, (cu, cv), float(radius), float(k), look)
