"""Tests of :mod:`magsuture.calib`: dish detection accuracy on synthetic images with known circles.

Every synthetic image holds an anti-aliased disc whose edge (the 50 % grey level) lies
exactly on a known sub-pixel circle; the tests print the centre and radius errors in
pixels (run with ``-s``) and require both under 1 px.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.calib import DishDetectConfig, DishDetection, detect_dish, draw_dish_preview, fit_circle, median_frame
from magsuture.errors import InputError

MAX_ERROR_PX = 1.0


def disc_image(
    size: tuple[int, int],
    center: tuple[float, float],
    radius: float,
    *,
    inside: float,
    outside: float,
    noise: float = 0.0,
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0),
    rng: np.random.Generator,
) -> np.ndarray:
    """A BGR image of an anti-aliased disc: pixel ``(u, v)`` is covered by ``clip(r - d + 1/2, 0, 1)``.

    ``d`` is the distance of the pixel centre (integer ``u, v``, the msx pixel convention)
    from ``center``, so the half-covered grey level lies exactly on the circle.
    """
    w, h = size
    u = np.arange(w, dtype=np.float64)[None, :]
    v = np.arange(h, dtype=np.float64)[:, None]
    d = np.hypot(u - center[0], v - center[1])
    cover = np.clip(radius - d + 0.5, 0.0, 1.0)
    gray = outside + (inside - outside) * cover
    img = np.stack([gray * t for t in tint], axis=-1)
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def occlude_rim(img: np.ndarray, center, radius: float, n: int, rng: np.random.Generator, *, frac=(0.05, 0.1)) -> np.ndarray:
    """Paint ``n`` blobs of random grey (blood, tissue, glare) straddling the rim."""
    out = img.copy()
    for _ in range(n):
        a = rng.uniform(0, 2 * np.pi)
        r = radius + rng.uniform(-0.03, 0.03) * radius
        c = (int(center[0] + r * np.cos(a)), int(center[1] + r * np.sin(a)))
        colour = tuple(float(x) for x in rng.uniform(0, 255, 3))
        cv2.circle(out, c, int(rng.uniform(*frac) * radius), colour, -1, cv2.LINE_AA)
    return out


@dataclass(frozen=True)
class Case:
    name: str
    size: tuple[int, int]
    center: tuple[float, float]
    radius: float
    inside: float
    outside: float
    noise: float = 3.0
    blobs: int = 0
    ring: bool = False
    vignette: bool = False
    glare_and_needle: bool = False
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    seed: int = 0


CASES = [
    Case("bright disc 1280x1024", (1280, 1024), (640.37, 511.62), 470.29, 170, 60),
    Case("dark disc 1280x1024, off-centre", (1280, 1024), (571.81, 547.26), 431.55, 50, 180, noise=5, seed=1),
    Case("bright disc 320x256", (320, 256), (161.3, 124.64), 101.72, 160, 70, seed=2),
    Case("dark disc 400x300, off-centre", (400, 300), (178.45, 160.2), 118.9, 40, 150, seed=3),
    Case("tinted disc 640x512", (640, 512), (330.5, 250.25), 225.75, 200, 90, tint=(0.6, 0.8, 1.0), seed=4),
    Case("heavy noise", (1280, 1024), (652.6, 498.1), 455.4, 160, 70, noise=20, seed=5),
    Case("occluded rim, 6 blobs", (1280, 1024), (633.3, 517.7), 460.6, 170, 60, noise=4, blobs=6, seed=6),
    Case("occluded rim, 10 blobs, 640x512", (640, 512), (318.4, 262.9), 220.3, 60, 170, noise=4, blobs=10, seed=7),
    Case("low contrast", (1280, 1024), (631.4, 520.8), 455.5, 112, 100, noise=3, seed=8),
    Case("low contrast, occluded", (640, 512), (322.1, 255.6), 228.4, 92, 100, noise=2, blobs=5, seed=9),
    Case("dish wall ring outside the rim", (1280, 1024), (646.2, 505.5), 440.8, 150, 90, noise=4, ring=True, seed=10),
    Case("uneven lighting (vignetting)", (1280, 1024), (640.3, 512.2), 470.4, 170, 60, vignette=True, seed=11),
    Case("rim cut by the frame's left edge", (1280, 1024), (420.6, 512.3), 470.15, 170, 60, seed=12),
    Case("rim cut by the frame's bottom edge", (1280, 1024), (640.5, 560.3), 500.2, 170, 60, seed=13),
    Case("glare spots and a needle across the rim", (1280, 1024), (640.3, 512.2), 470.4, 150, 60,
         glare_and_needle=True, seed=14),
]


def render(case: Case) -> np.ndarray:
    rng = np.random.default_rng(case.seed)
    if case.ring:
        # The dish's wall: a dark band just outside the inner rim, weaker on its outer side.
        wall = disc_image(case.size, case.center, case.radius + 12, inside=30, outside=case.outside, rng=rng)
        inner = disc_image(case.size, case.center, case.radius, inside=case.inside, outside=0, rng=rng).astype(float)
        cover = inner / case.inside
        img = wall * (1 - cover) + case.inside * cover
        img = np.clip(img + rng.normal(0, case.noise, img.shape), 0, 255).astype(np.uint8)
    else:
        img = disc_image(case.size, case.center, case.radius, inside=case.inside, outside=case.outside,
                         noise=case.noise, tint=case.tint, rng=rng)
    if case.vignette:
        w, h = case.size
        u = np.arange(w)[None, :]
        v = np.arange(h)[:, None]
        light = 1.0 - 0.5 * ((u - 0.4 * w) ** 2 + (v - 0.4 * h) ** 2) / (0.7 * w) ** 2
        img = np.clip(img * light[..., None], 0, 255).astype(np.uint8)
    if case.glare_and_needle:
        cu, cv = case.center
        for _ in range(8):  # bright reflections just inside the rim
            a = rng.uniform(0, 2 * np.pi)
            rr = case.radius * rng.uniform(0.85, 0.95)
            cv2.circle(img, (int(cu + rr * np.cos(a)), int(cv + rr * np.sin(a))), 15, (255, 255, 255), -1)
        a = 3.6  # a dark needle lying across the rim
        p0 = (int(cu + 0.9 * case.radius * np.cos(a)), int(cv + 0.9 * case.radius * np.sin(a)))
        p1 = (int(cu + 1.1 * case.radius * np.cos(a + 0.3)), int(cv + 1.1 * case.radius * np.sin(a + 0.3)))
        cv2.line(img, p0, p1, (20, 20, 20), 8, cv2.LINE_AA)
    if case.blobs:
        img = occlude_rim(img, case.center, case.radius, case.blobs, rng)
    return img


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_detect_dish_accuracy(case):
    img = render(case)
    det = detect_dish(img, rng=np.random.default_rng(0))
    centre_err = float(np.hypot(det.dish.center_px[0] - case.center[0], det.dish.center_px[1] - case.center[1]))
    radius_err = float(det.dish.radius_px - case.radius)
    print(f"\n  {case.name}: centre error {centre_err:.3f} px, radius error {radius_err:+.3f} px, quality {det.quality:.2f}")
    assert centre_err < MAX_ERROR_PX
    assert abs(radius_err) < MAX_ERROR_PX
    assert 0.0 <= det.quality <= 1.0 and det.quality >= DishDetectConfig().min_quality
    assert det.dish.quality == det.quality
    assert det.dish.image_size == case.size
    assert det.dish.method == "hough+edge-fit"
    assert det.edge_points.ndim == 2 and det.edge_points.shape[1] == 2
    assert det.inliers.shape == (len(det.edge_points),) and det.inliers.dtype == bool
    # Inlier edge points lie on the true circle, to sub-pixel accuracy.
    d = np.hypot(*(det.edge_points[det.inliers] - case.center).T)
    assert np.median(np.abs(d - case.radius)) < MAX_ERROR_PX


def test_detect_dish_diameter_sets_scale():
    case = CASES[2]
    det = detect_dish(render(case), DishDetectConfig(diameter_mm=90.0))
    assert det.dish.diameter_mm == 90.0
    assert det.dish.mm_per_px == pytest.approx(90.0 / (2 * case.radius), rel=0.01)


def test_detect_dish_grayscale_input():
    case = CASES[2]
    gray = cv2.cvtColor(render(case), cv2.COLOR_BGR2GRAY)
    det = detect_dish(gray)
    assert np.hypot(*(np.asarray(det.dish.center_px) - case.center)) < MAX_ERROR_PX


def test_detect_dish_is_deterministic_for_a_given_rng():
    img = render(CASES[6])
    a = detect_dish(img, rng=np.random.default_rng(4))
    b = detect_dish(img, rng=np.random.default_rng(4))
    assert a.dish == b.dish and a.quality == b.quality


@pytest.mark.parametrize(
    "name, image",
    [
        ("uniform grey", np.full((512, 640, 3), 128, np.uint8)),
        ("noise only", np.clip(np.random.default_rng(11).normal(128, 25, (512, 640, 3)), 0, 255).astype(np.uint8)),
        ("black", np.zeros((256, 320, 3), np.uint8)),
        ("horizontal gradient", np.repeat(np.tile(np.linspace(0, 255, 640), (512, 1))[..., None], 3, 2).astype(np.uint8)),
    ],
)
def test_no_dish_is_refused(name, image):
    with pytest.raises(InputError) as e:
        detect_dish(image)
    msg = str(e.value)
    print(f"\n  {name}: {msg}")
    assert ("no convincing" in msg) or ("no circular" in msg)
    assert "--center" in msg and "--radius" in msg  # it tells the fix


def test_min_quality_refuses_a_good_circle_when_set_impossibly_high():
    with pytest.raises(InputError, match="no convincing"):
        detect_dish(render(CASES[2]), DishDetectConfig(min_quality=1.01))


# -- median_frame ------------------------------------------------------------------

def test_median_frame_removes_moving_blob():
    rng = np.random.default_rng(12)
    background = rng.integers(0, 200, (60, 80, 3), dtype=np.uint8)
    frames = []
    for i in range(9):
        f = background.copy()
        cv2.circle(f, (8 + 8 * i, 30), 6, (255, 255, 255), -1)  # the needle / glare moving across
        frames.append(f)
    med = median_frame(iter(frames), max_frames=9)
    np.testing.assert_array_equal(med, background)
    assert med.dtype == np.uint8 and med.shape == background.shape


def test_median_frame_samples_evenly():
    frames = [np.full((4, 4, 3), i, np.uint8) for i in range(30)]
    # 30 frames, 5 wanted: every 6th (0, 6, 12, 18, 24), median 12.
    med = median_frame(iter(frames), max_frames=5, n_total=30)
    np.testing.assert_array_equal(med, 12)
    # Without the total it takes the first max_frames: 0..4, median 2.
    np.testing.assert_array_equal(median_frame(iter(frames), max_frames=5), 2)


def test_median_frame_single_and_empty():
    one = np.full((3, 3, 3), 7, np.uint8)
    assert median_frame([one]) is one
    with pytest.raises(InputError, match="no frames"):
        median_frame([])


# -- fit_circle -----------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(
    st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(1.0, 2000.0),
    st.integers(3, 60), st.floats(0, 2 * np.pi), st.floats(0.0, 0.4),
)
def test_fit_circle_exact_on_circle_points(cu, cv, r, n, phase, jitter):
    k = np.arange(n)
    # Points spread round the circle (jittered, never coincident): the fit is exact up to rounding.
    angles = phase + 2 * np.pi * (k + jitter * np.sin(7.0 * k)) / n
    pts = np.column_stack([cu + r * np.cos(angles), cv + r * np.sin(angles)])
    c, radius = fit_circle(pts)
    tol = 1e-8 * (r + abs(cu) + abs(cv))
    assert abs(c[0] - cu) < tol and abs(c[1] - cv) < tol and abs(radius - r) < tol


@settings(max_examples=50, deadline=None)
@given(st.permutations(list(range(12))))
def test_fit_circle_ignores_point_order(order):
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False) + 0.1
    pts = np.column_stack([5 + 3 * np.cos(angles), -2 + 3 * np.sin(angles)])
    c1, r1 = fit_circle(pts)
    c2, r2 = fit_circle(pts[list(order)])
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    assert r1 == pytest.approx(r2, abs=1e-12)


def test_fit_circle_on_a_quarter_arc_and_noisy_points():
    rng = np.random.default_rng(13)
    a = np.linspace(0, np.pi / 2, 90)
    pts = np.column_stack([400 + 300 * np.cos(a), 300 + 300 * np.sin(a)])
    c, r = fit_circle(pts)
    np.testing.assert_allclose(c, [400, 300], atol=1e-6)
    assert r == pytest.approx(300, abs=1e-6)
    a = rng.uniform(0, 2 * np.pi, 400)
    noisy = np.column_stack([400 + 300 * np.cos(a), 300 + 300 * np.sin(a)]) + rng.normal(0, 0.5, (400, 2))
    c, r = fit_circle(noisy)
    assert np.hypot(*(c - [400, 300])) < 0.2 and abs(r - 300) < 0.2


# -- preview ----------------------------------------------------------------------------

def test_draw_dish_preview_marks_the_circle_and_keeps_the_input():
    case = CASES[4]
    img = render(case)
    original = img.copy()
    det = detect_dish(img)
    out = draw_dish_preview(img, det, det.dish)
    np.testing.assert_array_equal(img, original)
    assert out.shape == img.shape and out.dtype == np.uint8
    # The circle is drawn in yellow (0, 255, 255) on the rim.
    u = int(round(case.center[0] + case.radius))
    v = int(round(case.center[1]))
    patch = out[v - 2: v + 3, u - 2: u + 3].reshape(-1, 3).astype(int)
    assert np.any((patch[:, 0] < 80) & (patch[:, 1] > 180) & (patch[:, 2] > 180))
    assert isinstance(draw_dish_preview(img, None, det.dish), np.ndarray)


def test_detection_type():
    det = detect_dish(render(CASES[3]))
    assert isinstance(det, DishDetection)


@pytest.mark.parametrize("seed,category", [(1, "B"), (24, "A")])
def test_the_inner_rim_behind_a_bright_wall_highlight_is_found_on_a_rendered_scene(seed, category):
    # The meniscus step can be a quarter of the outer wall edge's strength; the
    # 40% rule of the first version took the outer wall (+14 px radius here).
    from magsuture.sim.render import SceneRenderer
    from magsuture.sim.scene import sample_scene

    rng = np.random.default_rng(seed)
    scene = sample_scene(category, rng, image_size=(640, 512))
    dish = detect_dish(SceneRenderer(scene, rng).static_frame).dish
    assert abs(dish.radius_px - scene.dish.radius_px) < 1.5
    assert np.linalg.norm(np.subtract(dish.center_px, scene.dish.center_px)) < 1.5


def test_a_wall_whose_two_edges_trade_strength_around_the_dish_is_not_fitted_half_inner_half_outer():
    # Inner rim (liquid to wall) strong on the left, the wall's outer edge strong on
    # the right: with one edge per ray, a circle shifted by half the wall's width
    # passes through both, and the first version reported it (6 px off here).
    rng = np.random.default_rng(3)
    size, center, radius, wall = (800, 700), (401.3, 352.7), 300.0, 22.0
    u = np.arange(size[0], dtype=float)[None, :]
    v = np.arange(size[1], dtype=float)[:, None]
    d = np.hypot(u - center[0], v - center[1])
    side = (u - center[0]) / np.maximum(d, 1.0)  # cos of the angle around the dish
    inner_step = 40.0 + 35.0 * (1.0 - side)  # falls from the liquid to the wall: strong on the left
    outer_step = 40.0 + 35.0 * (1.0 + side)  # the wall against the darker table: strong on the right
    table = 30.0
    wall_grey = table + outer_step
    liquid = wall_grey + inner_step
    img = np.where(d <= radius + 0.5, liquid, np.where(d <= radius + wall + 0.5, wall_grey, table))
    img = cv2.GaussianBlur(img, (0, 0), 1.0) + rng.normal(0.0, 2.0, img.shape)
    img = np.clip(np.repeat(img[..., None], 3, axis=2), 0, 255).astype(np.uint8)
    det = detect_dish(img, rng=np.random.default_rng(0))
    assert np.linalg.norm(np.subtract(det.dish.center_px, center)) < MAX_ERROR_PX
    assert abs(det.dish.radius_px - radius) < MAX_ERROR_PX


@pytest.mark.parametrize("seed,category,what", [
    (7, "A", "the wall's two edges mixed: centre 1.1 mm off"),
    (6, "B", "the meniscus rising out of blood 5 px inside the rim taken: radius 0.48 mm short"),
    (28, "D", "the inner rim a fifth of the outer edge's strength under heavy blood"),
])
def test_rendered_full_size_scenes_where_earlier_versions_went_wrong(seed, category, what):
    from magsuture.sim.render import SceneRenderer
    from magsuture.sim.scene import sample_scene

    rng = np.random.default_rng(seed)
    scene = sample_scene(category, rng, image_size=(1280, 1024))
    dish = detect_dish(SceneRenderer(scene, rng).static_frame).dish
    mm = scene.dish.mm_per_px
    assert abs(dish.radius_px - scene.dish.radius_px) * mm < 0.15, what
    assert np.linalg.norm(np.subtract(dish.center_px, scene.dish.center_px)) * mm < 0.1, what
