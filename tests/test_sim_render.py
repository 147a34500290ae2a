"""The synthetic camera: exact labels, occlusion, determinism, blood and the camera pipeline."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import InputError
from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, needle_endpoints
from magsuture.sim.render import SceneRenderer, _Thread, end_hidden_by_tissue, needle_outline_mm
from magsuture.sim.scene import CATEGORIES, sample_scene, scene_to_dict
from magsuture.sim.textures import polygon_signed_distance

SMALL = (320, 256)


def _scene(category: str, seed: int, size=SMALL, **changes):
    scene = sample_scene(category, np.random.default_rng(seed), image_size=size)
    return dataclasses.replace(scene, **changes) if changes else scene


def _quiet(scene):
    """The scene without thread and sensor noise: frames differ from the static frame only at the needle."""
    return dataclasses.replace(scene, thread=dataclasses.replace(scene.thread, present=False),
                               camera=dataclasses.replace(scene.camera, noise_sigma=0.0))


def _outline_px(scene, center_mm, theta, points=400):
    return scene.dish.mm_to_px(needle_outline_mm(center_mm, theta, bevel_length_mm=scene.needle.bevel_length_mm,
                                                 points=points))


def _polygon_centroid(poly):
    x, y = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)


def _contrast(frame, mask):
    """Mean absolute grey-level difference of the needle's pixels from the background just around it."""
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(float)
    near = cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~mask
    return float(np.mean(np.abs(grey[mask] - np.median(grey[near]))))


def test_same_seed_same_frames():
    frames = []
    for _ in range(2):
        scene = _scene("D", 11)
        renderer = SceneRenderer(scene, np.random.default_rng(5))
        frames.append([renderer.render((1.0 + 0.2 * i, -3.0), 0.4 + 0.05 * i, velocity_mm_s=(12.0, 0.0), omega=3.0)
                       for i in range(4)])
    for a, b in zip(*frames):
        assert np.array_equal(a.frame_bgr, b.frame_bgr)
        assert np.array_equal(a.needle_mask, b.needle_mask)
    other = SceneRenderer(_scene("D", 12), np.random.default_rng(5)).render((1.0, -3.0), 0.4)
    assert not np.array_equal(other.frame_bgr, frames[0][0].frame_bgr)


def test_needle_pixels_match_the_label_at_full_resolution():
    scene = _quiet(_scene("A", 3, size=(1280, 1024)))
    renderer = SceneRenderer(scene, np.random.default_rng(0))
    length_px = scene.dish.length_mm_to_px(NEEDLE_LENGTH_MM)
    assert 265 < length_px < 295  # ~12 px/mm: the paper's 85 mm dish in a 1024-row frame
    rng = np.random.default_rng(1)
    for _ in range(5):
        center, theta = rng.uniform(-15, 15, 2), rng.uniform(-math.pi, math.pi)
        f = renderer.render(center, theta)
        assert f.frame_bgr.shape == (1024, 1280, 3) and f.frame_bgr.dtype == np.uint8
        tip, tail = needle_endpoints(center, theta)
        np.testing.assert_allclose(f.tip_px, scene.dish.mm_to_px(tip), atol=1e-9)
        np.testing.assert_allclose(f.tail_px, scene.dish.mm_to_px(tail), atol=1e-9)
        np.testing.assert_allclose(f.center_px, scene.dish.mm_to_px(center), atol=1e-9)
        v, u = np.nonzero(f.needle_mask)
        pts = np.column_stack([u, v]).astype(float)
        # The bevel thins the tip, so the area centroid lies a known amount behind the centre.
        assert np.linalg.norm(pts.mean(axis=0) - _polygon_centroid(_outline_px(scene, center, theta))) < 0.5
        evals, evecs = np.linalg.eigh(np.cov((pts - pts.mean(axis=0)).T))
        axis = evecs[:, -1]
        line_angle = math.atan2(-axis[1], axis[0])  # image v points down
        assert abs((line_angle - theta + math.pi / 2) % math.pi - math.pi / 2) < math.radians(0.5)
        direction = (f.tip_px - f.tail_px) / np.linalg.norm(f.tip_px - f.tail_px)
        along = (pts - f.center_px) @ direction
        assert abs((along.max() - along.min()) - length_px) < 2.0
        # Tip and tail are where the label says: the pointed end lies towards tip_px.
        assert abs(along.min() + length_px / 2) < 1.0 and abs(along.max() - length_px / 2) < 2.0


@pytest.fixture(scope="module")
def small_a():
    scene = _quiet(_scene("A", 4))
    return scene, SceneRenderer(scene, np.random.default_rng(0))


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-20, 20), y=st.floats(-20, 20), theta=st.floats(-math.pi, math.pi))
def test_mask_is_the_pixel_centres_inside_the_outline(small_a, x, y, theta):
    scene, renderer = small_a
    f = renderer.render((x, y), theta)
    poly = _outline_px(scene, (x, y), theta).astype(np.float32)
    v, u = np.mgrid[0:SMALL[1], 0:SMALL[0]]
    lo, hi = poly.min(axis=0) - 3, poly.max(axis=0) + 3
    box = (u > lo[0]) & (u < hi[0]) & (v > lo[1]) & (v < hi[1])
    for uu, vv in zip(u[box], v[box]):
        d = cv2.pointPolygonTest(poly, (float(uu), float(vv)), True)
        if abs(d) > 0.02:  # leave the pixels that the polygon's chords could decide either way
            assert f.needle_mask[vv, uu] == (d > 0), (uu, vv, d)
    assert not f.needle_mask[~box].any()


def test_visible_mask_is_needle_minus_tissue():
    scene = _scene("C", 21)
    renderer = SceneRenderer(scene, np.random.default_rng(0))
    # The tissue mask is the set of pixel centres under a polygon, checked independently.
    v, u = np.mgrid[0:SMALL[1], 0:SMALL[0]]
    under = np.zeros(SMALL[::-1], bool)
    for poly in scene.tissue_polygons_px():
        under |= (np.array([cv2.pointPolygonTest(poly.astype(np.float32), (float(a), float(b)), False)
                            for a, b in zip(u.ravel(), v.ravel())]) >= 0).reshape(under.shape)
    assert np.array_equal(renderer.tissue_mask, under)
    hidden_some = False
    for i in range(6):
        f = renderer.render((-12.0 + 5 * i, 3.0 - i), 0.3 * i)
        assert np.array_equal(f.visible_mask, f.needle_mask & ~renderer.tissue_mask)
        hidden_some |= bool((f.needle_mask & ~f.visible_mask).any())
    assert hidden_some


def test_tip_and_tail_visibility_follow_a_planted_plate():
    base = _scene("C", 8)
    square = ((0.0, -6.0), (12.0, -6.0), (12.0, 6.0), (0.0, 6.0))
    scene = dataclasses.replace(base, tissue=(dataclasses.replace(base.tissue[0], polygon_mm=square),))
    renderer = SceneRenderer(scene, np.random.default_rng(0))
    half = NEEDLE_LENGTH_MM / 2
    # Tip 5 mm under the plate, tail far outside it.
    f = renderer.render((5.0 - half, 0.0), 0.0)
    assert not f.tip_visible and f.tail_visible
    assert f.visible_mask.sum() < f.needle_mask.sum()
    # Turned round: the tail is under, the tip outside.
    f = renderer.render((5.0 - half, 0.0), math.pi)
    assert f.tip_visible and not f.tail_visible
    # The tip 0.3 mm short of the edge counts as hidden (within end_radius_mm), 1.5 mm short not.
    assert not renderer.render((-0.3 - half, 0.0), 0.0).tip_visible
    clear = renderer.render((-1.5 - half, 0.0), 0.0)
    assert clear.tip_visible and clear.tail_visible
    assert np.array_equal(clear.visible_mask, clear.needle_mask)
    assert end_hidden_by_tissue((1.0, 0.0), [np.array(square)], 0.5)
    assert not end_hidden_by_tissue((-1.0, 0.0), [np.array(square)], 0.5)


def test_categories_fix_tissue_and_blood():
    for seed in range(12):
        scenes = {c: sample_scene(c, np.random.default_rng(seed), image_size=SMALL) for c in CATEGORIES}
        assert scenes["A"].tissue == () and scenes["B"].tissue == ()
        assert 1 <= len(scenes["C"].tissue) <= 3 and 1 <= len(scenes["D"].tissue) <= 3
        assert scenes["A"].blood.level in ("none", "low") and scenes["C"].blood.level in ("none", "low")
        assert scenes["B"].blood.level == "heavy" and scenes["D"].blood.level == "heavy"
        for c in "CD":
            radius = scenes[c].dish.radius_mm
            for poly in scenes[c].tissue_polygons_mm():
                assert np.all(np.hypot(poly[:, 0], poly[:, 1]) < radius)  # plates lie inside the dish
    with pytest.raises(InputError, match="category must be one of A, B, C, D"):
        sample_scene("E", np.random.default_rng(0))


def test_heavy_blood_hides_the_needle_that_a_clear_dish_shows():
    for seed in range(5):
        clear = _scene("A", 30 + seed)
        clear = dataclasses.replace(clear, blood=dataclasses.replace(clear.blood, level="none"),
                                    distractors=dataclasses.replace(clear.distractors, glare=()))
        heavy_blood = _scene("B", 30 + seed).blood
        bloody = dataclasses.replace(clear, blood=dataclasses.replace(heavy_blood, coverage=1.0))
        pose = ((2.0, -1.0), 0.7)
        seen = SceneRenderer(clear, np.random.default_rng(0)).render(*pose)
        hidden = SceneRenderer(bloody, np.random.default_rng(0)).render(*pose)
        assert np.array_equal(seen.needle_mask, hidden.needle_mask)
        # The needle stands out in a clear dish, and blood over it takes most of that away.
        assert _contrast(seen.frame_bgr, seen.needle_mask) > 12.0
        assert _contrast(hidden.frame_bgr, hidden.needle_mask) < 0.7 * _contrast(seen.frame_bgr, seen.needle_mask)
    # And over whole categories as sampled: B's needle stands out far less than A's.
    contrast = {}
    for category in "AB":
        frames = [SceneRenderer(_scene(category, 200 + seed), np.random.default_rng(0)).render((2.0, -1.0), 0.7)
                  for seed in range(8)]
        contrast[category] = np.median([_contrast(f.frame_bgr, f.needle_mask) for f in frames])
    assert contrast["B"] < 0.6 * contrast["A"]


def test_windows_are_seamless_and_blur_keeps_the_label():
    scene = _quiet(_scene("C", 17))
    renderer = SceneRenderer(scene, np.random.default_rng(0))
    still = renderer.render((3.0, 2.0), 1.0)
    moving = renderer.render((3.0, 2.0), 1.0, velocity_mm_s=(40.0, -25.0), omega=4.0)
    # The labels are the mid-exposure pose; the blurred image differs.
    assert np.array_equal(still.needle_mask, moving.needle_mask)
    assert not np.array_equal(still.frame_bgr, moving.frame_bgr)
    # Away from the needle the frame is exactly the cached whole-frame render: no seams.
    near = cv2.dilate(still.needle_mask.astype(np.uint8), np.ones((81, 81), np.uint8)).astype(bool)
    assert np.array_equal(still.frame_bgr[~near], renderer.static_frame[~near])
    assert not np.array_equal(still.frame_bgr[near], renderer.static_frame[near])


def test_thread_trails_the_tail_along_its_path():
    scene = _scene("A", 2)
    thread = _Thread(dataclasses.replace(scene.thread, length_mm=40.0), scene.dish.radius_mm)
    for i in range(80):  # straight ahead along +x, 0.25 mm per frame
        center = np.array([-10.0 + 0.25 * i, 3.0])
        tip, tail = needle_endpoints(center, 0.0)
        thread.follow(tail, center, 0.0)
    nodes = thread.nodes
    assert np.allclose(nodes[0], tail)
    assert np.all(np.linalg.norm(np.diff(nodes, axis=0), axis=1) <= 1.0 + 1e-9)  # inextensible
    # The stretch the tail has been dragged along lies on its path.
    trailing = nodes[1:15]
    assert np.all(np.abs(trailing[:, 1] - 3.0) < 0.05) and np.all(trailing[:, 0] < tail[0])


def test_bad_poses_are_refused_and_scenes_serialise():
    scene = _scene("B", 1)
    renderer = SceneRenderer(scene, np.random.default_rng(0))
    with pytest.raises(InputError, match="center_mm must be two finite numbers"):
        renderer.render((float("nan"), 0.0), 0.0)
    with pytest.raises(InputError, match="dt_s must be a positive number"):
        renderer.render((0.0, 0.0), 0.0, dt_s=0.0)
    data = json.loads(json.dumps(scene_to_dict(scene)))
    assert data["category"] == "B" and data["dish"]["radius_px"] == scene.dish.radius_px


def test_outline_has_the_labelled_ends_and_width():
    center, theta = np.array([3.0, -2.0]), 0.8
    outline = needle_outline_mm(center, theta, bevel_length_mm=1.5, points=50)
    tip, tail = needle_endpoints(center, theta)
    h = np.array([math.cos(theta), math.sin(theta)])
    along = (outline - center) @ h
    across = (outline - center) @ np.array([-h[1], h[0]])
    np.testing.assert_allclose(outline[0], tip, atol=1e-12)  # the point of the bevel is the tip
    assert along.max() == pytest.approx(NEEDLE_LENGTH_MM / 2) and along.min() == pytest.approx(-NEEDLE_LENGTH_MM / 2)
    np.testing.assert_allclose(outline[np.isclose(along, -NEEDLE_LENGTH_MM / 2)].mean(axis=0), tail, atol=1e-12)
    assert np.abs(across).max() == pytest.approx(NEEDLE_DIAMETER_MM / 2)
    assert np.all(np.abs(across[along > NEEDLE_LENGTH_MM / 2 - 1.5 + 1e-9]) < NEEDLE_DIAMETER_MM / 2)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=30, max_size=30),
       st.integers(3, 7), st.floats(0, 2 * math.pi))
def test_signed_distance_agrees_with_opencv(points, sides, turn):
    # A convex polygon (so it is simple) with a random number of sides and orientation.
    angles = turn + np.linspace(0, 2 * math.pi, sides, endpoint=False)
    poly = np.column_stack([8 * np.cos(angles) + 1.0, 5 * np.sin(angles) - 2.0])
    pts = np.asarray(points)
    ours = polygon_signed_distance(pts[:, 0], pts[:, 1], poly)
    theirs = np.array([-cv2.pointPolygonTest(poly.astype(np.float32), (float(x), float(y)), True) for x, y in pts])
    np.testing.assert_allclose(ours, theirs, atol=1e-3)


def test_a_servo_scene_puts_the_tissue_where_the_path_sutures_it():
    from magsuture.control.planning import tissue_band_polygon
    from magsuture.formats.path import TissueBand
    from magsuture.sim.scene import with_tissue

    band = tissue_band_polygon(TissueBand((1.0, -2.0), 90.0, 5.0, 30.0))
    np.testing.assert_allclose(np.sort(band[:, 0]), [-1.5, -1.5, 3.5, 3.5], atol=1e-9)  # 5 mm across x
    np.testing.assert_allclose(np.sort(band[:, 1]), [-17.0, -17.0, 13.0, 13.0], atol=1e-9)  # 30 mm along y
    rng = np.random.default_rng(4)
    for category in "CD":
        scene = with_tissue(sample_scene(category, rng, image_size=(320, 256)), [band], rng)
        assert len(scene.tissue) == 1
        np.testing.assert_allclose(scene.tissue[0].polygon_array_mm(), band)
    clean = sample_scene("A", rng, image_size=(320, 256))
    assert with_tissue(clean, [band], rng) is clean  # A and B have no tissue


# ---------------------------------------------------------------------------------------------------
# Appearance: the training look unchanged, and the held-out ``shift`` look outside its ranges.

# The training look did not change when the appearance option came: that was checked once, by hashing
# five scenes' parameters and three rendered frames each with the code before it and after it (same
# venv). The hashes are not pinned here: frames depend on OpenCV's and numpy's builds, and a test must
# hold on any machine. What holds anywhere: the default is the training look, drawn the same way.
_TRAIN_CASES = [("A", 3, (320, 256)), ("B", 7, (320, 256)), ("C", 11, (320, 256)), ("D", 19, (320, 256)),
                ("D", 500003, (1280, 1024))]


def _rendered(scene, seed):
    renderer = SceneRenderer(scene, np.random.default_rng(seed + 1))
    return [renderer.render((2.0 + 1.5 * i, -1.0 + 0.5 * i), 0.3 + 0.2 * i, velocity_mm_s=(20.0, -5.0), omega=1.5)
            for i in range(2)]


@pytest.mark.parametrize("key", _TRAIN_CASES)
def test_the_default_appearance_is_the_training_look(key):
    category, seed, size = key
    default = sample_scene(category, np.random.default_rng(seed), image_size=size)
    explicit = sample_scene(category, np.random.default_rng(seed), image_size=size, appearance="train")
    assert default == explicit and default.appearance == "train" and default.shift is None
    for a, b in zip(_rendered(default, seed), _rendered(explicit, seed)):
        np.testing.assert_array_equal(a.frame_bgr, b.frame_bgr)
        np.testing.assert_array_equal(a.needle_mask, b.needle_mask)


def _inside(value, spec) -> bool:
    if isinstance(spec, frozenset):
        return value in spec
    return any(lo - 1e-9 <= value <= hi + 1e-9 for lo, hi in spec)


def _outside(value, spec) -> bool:
    if isinstance(spec, frozenset):
        return value not in spec
    return all(value < lo - 1e-12 or value > hi + 1e-12 for lo, hi in spec)


def test_shift_parameters_lie_outside_the_training_ranges_and_train_ones_inside():
    from magsuture.sim.scene import SHIFT_RANGES, TRAIN_RANGES, scene_parameters

    assert set(SHIFT_RANGES) == set(TRAIN_RANGES)
    seen = {name: 0 for name in SHIFT_RANGES}
    for seed in range(40):
        for category in CATEGORIES:
            shift = sample_scene(category, np.random.default_rng(seed), image_size=SMALL, appearance="shift")
            train = sample_scene(category, np.random.default_rng(seed), image_size=SMALL)
            assert shift.appearance == "shift" and shift.shift is not None
            # Geometry is drawn as in training: the same dish in the frame for the same seed.
            assert shift.dish == train.dish
            p_shift, p_train = scene_parameters(shift), scene_parameters(train)
            assert set(p_shift) == set(p_train) == set(SHIFT_RANGES)
            for name, values in p_shift.items():
                for v in values:
                    assert _outside(v, TRAIN_RANGES[name]), (name, v, TRAIN_RANGES[name], category, seed)
                    assert _inside(v, SHIFT_RANGES[name]) or name.startswith("shift.streak_"), (name, v, category, seed)
                    seen[name] += 1
            for name, values in p_train.items():
                for v in values:
                    assert _inside(v, TRAIN_RANGES[name]), (name, v, TRAIN_RANGES[name], category, seed)
    # Every parameter was drawn (none of the rows is dead).
    assert all(n > 0 for n in seen.values()), [k for k, n in seen.items() if n == 0]


def test_shift_scenes_render_valid_frames_with_exact_labels():
    for category, seed in (("A", 5), ("B", 6), ("C", 7), ("D", 8)):
        scene = _quiet(sample_scene(category, np.random.default_rng(seed), image_size=(640, 512), appearance="shift"))
        renderer = SceneRenderer(scene, np.random.default_rng(0))
        center, theta = np.array([3.0, -2.0]), 0.6
        f = renderer.render(center, theta, velocity_mm_s=(15.0, 4.0), omega=1.0)
        assert f.frame_bgr.shape == (512, 640, 3) and f.frame_bgr.dtype == np.uint8
        assert 20 < f.frame_bgr.mean() < 235 and f.frame_bgr.std() > 5  # neither black, white nor flat
        # The needle keeps its size; the labels are exact.
        tip, tail = needle_endpoints(center, theta)
        np.testing.assert_allclose(f.tip_px, scene.dish.mm_to_px(tip), atol=1e-9)
        np.testing.assert_allclose(f.tail_px, scene.dish.mm_to_px(tail), atol=1e-9)
        assert np.linalg.norm(scene.dish.px_to_mm(f.tip_px) - scene.dish.px_to_mm(f.tail_px)) == pytest.approx(
            NEEDLE_LENGTH_MM)
        v, u = np.nonzero(f.needle_mask)
        pts = np.column_stack([u, v]).astype(float)
        assert np.linalg.norm(pts.mean(axis=0) - _polygon_centroid(_outline_px(scene, center, theta))) < 0.5
        assert np.array_equal(f.visible_mask, f.needle_mask & ~renderer.tissue_mask)
        # Same seed, same frames.
        again = SceneRenderer(scene, np.random.default_rng(0)).render(center, theta, velocity_mm_s=(15.0, 4.0),
                                                                      omega=1.0)
        assert np.array_equal(again.frame_bgr, f.frame_bgr)


def _grey(scene, size=(640, 512)):
    frame = SceneRenderer(scene, np.random.default_rng(0)).static_frame
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(float)


def test_shift_elements_arc_meniscus_and_streaks_change_the_image_where_they_lie():
    from magsuture.sim.textures import PixelGrid

    base = sample_scene("A", np.random.default_rng(3), image_size=(640, 512), appearance="shift")
    base = dataclasses.replace(_quiet(base), blood=dataclasses.replace(base.blood, level="none"),
                               distractors=dataclasses.replace(base.distractors, glare=(), bubbles=()),
                               lighting=dataclasses.replace(base.lighting, reflection=False))
    base = dataclasses.replace(base, camera=dataclasses.replace(base.camera, jpeg_quality=0))  # no codec's spread
    off = dataclasses.replace(base.shift, arc=False, meniscus_dark_strength=0.0, streaks=())
    plain = _grey(dataclasses.replace(base, shift=off))
    grid = PixelGrid.of(base.dish, 640, 512)
    r = np.broadcast_to(grid.radius_mm(), plain.shape)
    radius = base.dish.radius_mm
    # The reflected arc: brighter along its middle than without it.
    arc = dataclasses.replace(off, arc=True, arc_center_mm=(0.0, 0.0), arc_radius_mm=25.0, arc_mid_angle=0.0,
                              arc_span=1.5, arc_width_mm=1.5, arc_strength=1.0)
    lit = _grey(dataclasses.replace(base, shift=arc))
    phi = np.broadcast_to(np.arctan2(grid.y_mm, grid.x_mm), plain.shape)
    on_arc = (np.abs(r - 25.0) < 0.7) & (np.abs(phi) < 0.3)
    assert (lit - plain)[on_arc].mean() > 30.0
    assert np.abs(lit - plain)[r < 15.0].max() < 1.0
    # The dark meniscus: the last millimetres of fluid darker, the middle of the dish unchanged.
    dark = _grey(dataclasses.replace(base, shift=dataclasses.replace(off, meniscus_dark_width_mm=2.5,
                                                                      meniscus_dark_strength=0.6)))
    rim = (r > radius - 0.8) & (r < radius - 0.3)
    assert (plain - dark)[rim].mean() > 10.0
    assert np.abs(plain - dark)[r < radius - 3.0].max() < 1.0
    # A thin dark streak: darker on its line than beside it.
    streak = dataclasses.replace(off, streaks=(((( -10.0, 5.0), (10.0, 5.0)), 0.25, 2.0, 1),))
    marked = _grey(dataclasses.replace(base, shift=streak))
    line = base.dish.mm_to_px(np.array([[-5.0, 5.0], [5.0, 5.0]]))
    row, cols = int(round(line[0, 1])), slice(int(line[0, 0]), int(line[1, 0]))
    assert (plain - marked)[row, cols].mean() > 15.0
    assert np.abs(plain - marked)[row + 8, cols].mean() < 1.0


def test_an_unknown_appearance_is_refused():
    with pytest.raises(InputError, match="appearance must be one of train, shift"):
        sample_scene("A", np.random.default_rng(0), appearance="test")
