"""Finding the needle in the frame near an expected pose when the network saw nothing."""

from __future__ import annotations

import math
import re

import cv2
import numpy as np
import pytest

from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration, needle_endpoints
from magsuture.localize import LocalizerConfig, NetGeometry
from magsuture.localize.rescue.bar_search import search_bar, search_line
from magsuture.localize.expectation import Expectation
from magsuture.localize.pipeline import Localizer
from magsuture.localize.result import Status

from test_localize_end_trace import PlantedNetwork, bar, bevelled_scene, scene, thread_mask

DISH = DishCalibration((640.0, 512.0), 500.0)
PPM = DISH.px_per_mm
L = NEEDLE_LENGTH_MM
W = NEEDLE_DIAMETER_MM


def expected_px(center_mm, theta):
    tip, tail = needle_endpoints(np.asarray(center_mm, float), theta, L)
    a, b = DISH.mm_to_px(tail), DISH.mm_to_px(tip)
    return (a + b) / 2, b - a


@pytest.mark.parametrize("theta_deg, off_mm, turn_deg", [(0.0, 0.0, 0.0), (3.0, 2.0, -5.0), (-120.0, -2.5, 6.0), (90.0, 1.0, 3.0)])
def test_the_needle_is_found_near_where_it_is_expected(theta_deg, off_mm, turn_deg):
    theta = math.radians(theta_deg)
    center = np.array([2.0, -3.0])
    img, tip, tail = bevelled_scene(center, theta, thread_mm=12.0)
    # The expectation: off across the axis and turned, its centre 3 mm off along it.
    h = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-h[1], h[0]])
    c_px, h_px = expected_px(center + off_mm * n + 3.0 * h, theta + math.radians(turn_deg))
    found = search_bar(img, c_px, h_px, PPM, W, L)
    assert found is not None
    assert np.linalg.norm(found.ends_px[1] - tip) / PPM < 0.4  # ordered tail -> tip, the bevel followed
    assert np.linalg.norm(found.ends_px[0] - tail) / PPM < 0.4  # the thread is not the needle
    assert found.length_mm == pytest.approx(L, abs=0.6)
    assert found.contrast > 10 * max(found.background, 1.0)


def test_a_plate_edge_and_a_thread_are_not_a_needle():
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (150, 120, 100)
    c = DISH.mm_to_px(np.array([0.0, 0.0]))
    img[: int(c[1]), :] = (90, 90, 160)  # a plate whose straight edge runs along the expected axis
    bar(img, DISH.mm_to_px(np.array([-15.0, -4.0])), DISH.mm_to_px(np.array([15.0, -4.0])), 0.25, (30, 30, 30))  # a thread
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    for y in (0.0, -4.0):
        c_px, h_px = expected_px([0.0, y], 0.0)
        assert search_bar(img, c_px, h_px, PPM, W, L, max_offset_mm=1.0) is None


def test_nothing_there_nothing_found():
    rng = np.random.default_rng(1)
    img = np.clip(rng.normal(128, 6, (1024, 1280, 3)), 0, 255).astype(np.uint8)
    c_px, h_px = expected_px([0.0, 0.0], 0.4)
    assert search_bar(img, c_px, h_px, PPM, W, L) is None


def test_a_short_bar_is_no_needle():
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (150, 120, 100)
    bar(img, DISH.mm_to_px(np.array([-2.0, 0.0])), DISH.mm_to_px(np.array([2.0, 0.0])), W, (60, 60, 60))
    c_px, h_px = expected_px([0.0, 0.0], 0.0)
    assert search_bar(img, c_px, h_px, PPM, W, L) is None
    assert search_bar(img, c_px, h_px, PPM, W, L, min_length_mm=3.0) is not None


class BlindNetwork:
    """A network that marks nothing (and says both ends are visible)."""

    def __call__(self, batch):
        n, _, s, _ = batch.shape
        return np.zeros((n, 1, s, s), np.float32), np.tile(np.array([[0.5, 0.5, 0.9, 0.9]], np.float32), (n, 1))


def test_the_localizer_falls_back_to_the_frame_only_with_an_expectation():
    theta = math.radians(4.0)
    center = np.array([-5.0, 2.0])
    img, _, _ = bevelled_scene(center, theta)
    loc = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256), rng=np.random.default_rng(0))
    blind = loc.process(img, 0, 0.0)
    assert not blind.raw.detected and blind.raw.status == Status.NO_MASK_PIXELS
    expect = Expectation(center + np.array([1.0, 0.5]), theta + math.radians(3.0), 5.0, 30.0)
    seen = loc.process(img, 1, 0.033, expect=expect)
    assert seen.raw.detected and seen.raw.basis == "both" and "found in the frame" in seen.raw.reason
    assert np.linalg.norm(seen.raw.center_mm - center) < 0.3
    assert abs(math.remainder(seen.raw.theta - theta, 2 * math.pi)) < math.radians(0.5)
    off = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256, bar_search=False), rng=np.random.default_rng(0))
    assert not off.process(img, 0, 0.0, expect=expect).raw.detected


@pytest.mark.parametrize("theta_deg", [7.0, -120.0])
def test_a_mask_of_less_than_half_the_needle_is_looked_past_in_the_frame(theta_deg):
    from magsuture.geometry import direction_bits

    theta = math.radians(theta_deg)
    center = np.array([-3.0, 1.0])
    h = np.array([math.cos(theta), math.sin(theta)])
    img, tip, tail = scene(center, theta)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    n = np.array([-d[1], d[0]])
    # A 3 mm drop of blood across the needle 9.75 mm from its point: the end trace stops at it.
    drop = DISH.mm_to_px(center + 0.5 * h)
    bar(img, drop - 6 * PPM * n, drop + 6 * PPM * n, 3.0, (40, 40, 110))
    geo = NetGeometry.around(DISH, 256)
    marked = thread_mask(center - 1.0 * h, theta, -13.0, geo)  # the tip's 9 mm, to 1 mm short of the point
    up, left = direction_bits(theta)
    expect = Expectation(center + 0.8 * h, theta + math.radians(2.0), 5.0, 30.0)

    def seen(below_mm):
        net = PlantedNetwork(marked, [float(up), float(left), 1.0, 1.0])
        loc = Localizer(DISH, net, LocalizerConfig(input_size=256, bar_search_below_mm=below_mm), rng=np.random.default_rng(0))
        return loc.process(img, 0, 0.0, expect=expect).raw

    whole = seen(12.0)
    assert whole.detected and np.linalg.norm(whole.center_mm - center) < 0.3
    assert re.search(r"(9\.\d|10\.\d) mm of needle in the network's mask; 23\.\d mm of needle found in the frame", whole.reason)
    # Searched only below 6 mm (a scrap), the mask's 10 mm stand: a partial view, its midpoint 7 mm off.
    part = seen(6.0)
    assert part.detected and np.linalg.norm(part.center_mm - center) > 6.0


def test_a_needle_partly_under_a_plate_is_found_to_the_plate_and_called_seen_to_both_ends():
    theta = 0.0
    center = np.array([0.0, 0.0])
    img, tip, tail = bevelled_scene(center, theta)
    edge_x = int(round(DISH.mm_to_px(np.array([4.0, 0.0]))[0]))
    img[:, edge_x:] = (120, 140, 190)  # a tissue plate over the last 7.75 mm
    loc = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256), rng=np.random.default_rng(0))
    seen = loc.process(img, 0, 0.0, expect=Expectation(center, theta, 5.0, 30.0)).raw
    assert seen.detected and seen.status == Status.OK and seen.basis == "both"
    ends = DISH.px_to_mm(seen.seen_ends_px)
    assert abs(ends[0][0] - (-L / 2)) < 0.4 and abs(ends[1][0] - 4.0) < 0.4  # the tail, and the plate's edge


def test_a_needle_crossing_a_plate_is_seen_on_both_sides_of_it():
    theta = 0.0
    center = np.array([0.0, 0.0])
    img, tip, tail = bevelled_scene(center, theta)
    x0, x1 = (int(round(DISH.mm_to_px(np.array([x, 0.0]))[0])) for x in (2.0, 7.0))
    img[:, x0:x1] = (120, 140, 190)  # a 5 mm band across the needle, 4.75 mm of tip beyond it
    c_px, h_px = expected_px(center + np.array([1.5, 0.0]), theta)
    found = search_bar(img, c_px, h_px, PPM, W, L)
    assert found is not None and found.length_mm == pytest.approx(L, abs=0.6)
    assert np.linalg.norm(found.ends_px[0] - tail) / PPM < 0.4 and np.linalg.norm(found.ends_px[1] - tip) / PPM < 0.4
    # Not across a wider gap, nor when the far part would make the needle too long.
    alone = search_bar(img, c_px, h_px, PPM, W, L, max_hidden_gap_mm=4.0)
    assert alone is not None and np.linalg.norm(alone.ends_px[1] - DISH.mm_to_px(np.array([2.0, 0.0]))) / PPM < 0.4
    long_img, _, _ = bevelled_scene(center, theta)
    long_img[:, x0:x1] = (120, 140, 190)
    bar(long_img, DISH.mm_to_px(np.array([7.0, 0.0])), DISH.mm_to_px(np.array([16.0, 0.0])), W, (60, 60, 60))  # a look-alike beyond
    joined = search_bar(long_img, c_px, h_px, PPM, W, L)
    assert joined is not None and joined.length_mm <= L + 0.6


def blood_scene(center_mm, theta, *, crest=(70, 80, 150), blood=(40, 40, 120), spots_mm=(), spot_across_mm=0.0, seed=0, line_mm=None,
                bevel_mm=0.0, bevel=(20, 20, 80)):
    """A needle under a film of blood: only its specular crest shows, a line ~0.15 needle widths wide.

    ``line_mm`` draws the crest from ``-line_mm[0]`` to ``+line_mm[1]`` about the centre instead of
    along the needle (a thread or fibre); ``bevel_mm`` ends it short of the tip, the point there darker
    than the blood. Returns (image, tip_px, tail_px)."""
    rng = np.random.default_rng(seed)
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = blood
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.asarray(center_mm, float), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    a, b = (tail, tip) if line_mm is None else (DISH.mm_to_px(np.asarray(center_mm, float)) - line_mm[0] * PPM * d,
                                                  DISH.mm_to_px(np.asarray(center_mm, float)) + line_mm[1] * PPM * d)
    bar(img, a, b - bevel_mm * PPM * d, 0.15 * W, crest)
    if bevel_mm:  # the point, lit darker than the blood
        bar(img, b - bevel_mm * PPM * d, b, 0.3 * W, bevel)
    n = np.array([-d[1], d[0]])
    for s in spots_mm:  # the ring light's reflections on or beside the line
        at = tail + s * PPM * d + spot_across_mm * PPM * n
        cv2.circle(img, tuple(int(round(c)) for c in at), int(0.6 * PPM), (200, 200, 250), -1, cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 1.0).astype(float) + rng.normal(0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), tip, tail


@pytest.mark.parametrize("theta_deg, off_mm, turn_deg, spot_across_mm", [(0.0, 0.0, 0.0, 0.0), (2.0, 2.0, -5.0, 0.0), (-60.0, -1.5, 6.0, 0.0),
                                                                      (5.0, 1.0, 2.0, 0.7), (-30.0, 0.0, 0.0, -0.9)])
def test_a_needle_under_blood_is_found_by_its_thin_line(theta_deg, off_mm, turn_deg, spot_across_mm):
    theta = math.radians(theta_deg)
    center = np.array([2.0, -3.0])
    # Two LED spots on the crest, or beside it (either hides it over 3.4 mm, a thread's worth: it is bridged).
    img, tip, tail = blood_scene(center, theta, spots_mm=(9.0, 10.5), spot_across_mm=spot_across_mm)
    h = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-h[1], h[0]])
    c_px, h_px = expected_px(center + off_mm * n + 2.0 * h, theta + math.radians(turn_deg))
    assert search_bar(img, c_px, h_px, PPM, W, L, thin_line=False) is None  # not needle-wide
    found = search_bar(img, c_px, h_px, PPM, W, L)
    assert found is not None and found.thin
    # Across the LED spots, ordered tail -> tip; the averaging along the line blurs the ends by up to 1 mm.
    assert np.linalg.norm(found.ends_px[1] - tip) / PPM < 0.6
    assert np.linalg.norm(found.ends_px[0] - tail) / PPM < 0.6
    assert found.length_mm == pytest.approx(L, abs=0.8)


@pytest.mark.parametrize("line_mm", [(16.0, 16.0), (6.0, 5.0), (16.0, 5.0)])
def test_a_thin_line_too_short_or_running_on_past_the_needle_is_no_needle(line_mm):
    img, _, _ = blood_scene([0.0, 0.0], 0.0, line_mm=line_mm)
    c_px, h_px = expected_px([0.0, 0.0], 0.0)
    assert search_line(img, c_px, h_px, PPM, W, L) is None


def test_a_thin_line_is_not_found_in_blood_alone():
    img, _, _ = blood_scene([0.0, 0.0], 0.0, crest=(40, 40, 120))
    c_px, h_px = expected_px([0.0, 0.0], 0.3)
    assert search_line(img, c_px, h_px, PPM, W, L) is None
    # Nor a dark line of the needle's length there (a thread: the crest is a highlight).
    dark, _, _ = blood_scene([0.0, 0.0], 0.0, crest=(20, 20, 60))
    near_px, along_px = expected_px([0.0, 0.5], 0.05)
    assert search_line(dark, near_px, along_px, PPM, W, L) is None
    assert search_line(blood_scene([0.0, 0.0], 0.0)[0], near_px, along_px, PPM, W, L) is not None
    # Nor along the straight edge of a blood pool (it differs on one side only).
    img[: int(DISH.mm_to_px(np.array([0.0, 0.0]))[1]), :] = (60, 60, 150)
    assert search_line(img, c_px, h_px, PPM, W, L) is None


def test_a_needle_under_blood_is_placed_from_its_tail_by_the_localizer():
    # The crest stops where the bevel begins: the line is 2.5 mm short at the tip, the tail is plain.
    theta = math.radians(3.0)
    center = np.array([-4.0, 1.0])
    h = np.array([math.cos(theta), math.sin(theta)])
    img, _, _ = blood_scene(center - 0.75 * h, theta, line_mm=(11.0, 10.0))  # from the tail to 2.5 mm short of the tip
    loc = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256), rng=np.random.default_rng(0))
    seen = loc.process(img, 0, 0.0, expect=Expectation(center + np.array([0.8, -0.6]), theta - math.radians(4.0), 5.0, 30.0)).raw
    assert seen.detected and seen.status == Status.OK and seen.basis == "tail" and "thin line" in seen.reason
    assert np.linalg.norm(seen.center_mm - center) < 0.4
    assert abs(math.remainder(seen.theta - theta, 2 * math.pi)) < math.radians(1.0)
    off = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256, bar_search_thin_line=False), rng=np.random.default_rng(0))
    assert not off.process(img, 0, 0.0, expect=Expectation(center, theta, 5.0, 30.0)).raw.detected


def test_a_needle_under_blood_with_its_tail_hidden_is_placed_from_its_tip():
    # A thicker film over the tail: the line runs from 2.5 mm inside the tail to the bevel, then the point.
    # Placed from its tail, as when the crest stops short of the point, it would be 2.5 mm ahead.
    theta = math.radians(-4.0)
    center = np.array([3.0, -2.0])
    img, _, _ = blood_scene(center, theta, line_mm=(L / 2 - 2.5, L / 2), bevel_mm=1.5)
    loc = Localizer(DISH, BlindNetwork(), LocalizerConfig(input_size=256), rng=np.random.default_rng(0))
    h = np.array([math.cos(theta), math.sin(theta)])
    seen = loc.process(img, 0, 0.0, expect=Expectation(center - 0.4 * h + np.array([0.0, 0.5]), theta + math.radians(3.0), 5.0, 30.0)).raw
    assert seen.detected and seen.basis == "tip" and "placed from its tip" in seen.reason
    assert np.linalg.norm(seen.center_mm - center) < 0.6  # the ends of a line averaged along it blur by up to 0.6 mm


@pytest.mark.parametrize("theta_deg", [0.0, 160.0])
def test_the_thin_line_is_followed_over_the_darker_bevel_to_the_point(theta_deg):
    theta = math.radians(theta_deg)
    img, tip, tail = blood_scene([1.0, 2.0], theta, bevel_mm=1.8)
    c_px, h_px = expected_px([1.0, 2.0], theta)
    found = search_line(img, c_px, h_px, PPM, W, L)
    assert found is not None
    assert np.linalg.norm(found.ends_px[1] - tip) / PPM < 0.6 and np.linalg.norm(found.ends_px[0] - tail) / PPM < 0.6
    # Not at the tail: a dark thread leaving the tail in line is not followed (there it makes the view a thread's).
    img, tip, tail = blood_scene([1.0, 2.0], theta, bevel_mm=0.0)
    dark_tail = blood_scene([1.0, 2.0], theta + math.pi, bevel_mm=1.8)[0]
    found = search_line(dark_tail, c_px, h_px, PPM, W, L)
    assert found is not None and np.linalg.norm(found.ends_px[0] - tail) / PPM > 1.2  # the crest's end, 1.8 mm in


def test_a_thread_as_wide_as_the_needles_interior_is_not_taken_for_its_tail():
    # Servo scene C seed 1: a black thread 0.45 mm wide leaves a light steel needle's tail in line; the
    # bar test passes it (it differs from the background 0.3 widths off the axis), the needle's colour not.
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (170, 130, 110)
    theta = math.radians(2.0)
    center = np.array([-3.0, 1.0])
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(center, theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    bar(img, tail - 8.0 * PPM * d, tail, 0.45, (25, 25, 25))
    bar(img, tail, tip, W, (95, 95, 95))  # the steel's darker edges
    bar(img, tail, tip, 0.7 * W, (190, 195, 195))  # and its light middle
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    c_px, h_px = expected_px(center - np.array([2.0, 0.5]), theta)
    found = search_bar(img, c_px, h_px, PPM, W, L)
    assert found is not None and not found.thin
    assert np.linalg.norm(found.ends_px[0] - tail) / PPM < 0.4
    assert np.linalg.norm(found.ends_px[1] - tip) / PPM < 0.4
    # Asked along the turned heading (a reversed track), the thread is still cut from the tail,
    # which now lies ahead; the ends come ordered along the heading asked.
    turned = search_bar(img, c_px, -h_px, PPM, W, L, tip_ahead=False)
    assert turned is not None
    assert np.linalg.norm(turned.ends_px[1] - tail) / PPM < 0.4 and np.linalg.norm(turned.ends_px[0] - tip) / PPM < 0.4
    # Told the tip lies behind when it lies ahead, the thread is not cut: the bevel end is looked at instead.
    wrong = search_bar(img, c_px, -h_px, PPM, W, L)
    assert wrong is not None and np.linalg.norm(wrong.ends_px[1] - tail) / PPM > 3.0


def faint_line_past_the_tail_scene(center_mm, theta, faint_mm, *, hidden_tip_mm=4.0, crest=(70, 80, 150), faint=(49, 52, 129),
                                   blood=(40, 40, 120)):
    """As :func:`blood_scene`, with a faint light line (30% of the crest's contrast) going on ``faint_mm`` in line beyond the
    tail, and the tip's last ``hidden_tip_mm`` unseen (under the tissue), so that the two together fit the needle."""
    rng = np.random.default_rng(3)
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = blood
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.asarray(center_mm, float), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    bar(img, tail, tip - hidden_tip_mm * PPM * d, 0.15 * W, crest)
    bar(img, tail - faint_mm * PPM * d, tail, 0.15 * W, faint)
    img = cv2.GaussianBlur(img, (0, 0), 1.0).astype(float) + rng.normal(0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), tip, tail


@pytest.mark.parametrize("theta_deg", [0.0, 35.0])
def test_a_faint_line_in_line_beyond_the_tail_is_left_out_at_a_higher_line_fraction(theta_deg):
    theta = math.radians(theta_deg)
    center = np.array([1.0, 2.0])
    img, tip, tail = faint_line_past_the_tail_scene(center, theta, 3.0)
    c_px, h_px = expected_px(center, theta)
    low = search_line(img, c_px, h_px, PPM, W, L, fraction=0.25)
    high = search_line(img, c_px, h_px, PPM, W, L, fraction=0.35)
    assert low is not None and high is not None
    # A quarter of the crest's score takes the faint line for the crest; 0.35 ends at the tail (the 2 mm
    # averaging along the line blurs an end by up to 1 mm).
    assert np.linalg.norm(low.ends_px[0] - tail) / PPM > 1.5
    assert np.linalg.norm(high.ends_px[0] - tail) / PPM < 1.0
    # The tip end is where the crest stops either way.
    for found in (low, high):
        assert abs(np.linalg.norm(found.ends_px[1] - tip) / PPM - 4.0) < 0.8


def test_the_line_fraction_reaches_search_line_through_the_localizer_config():
    with pytest.raises(ValueError, match="bar_search_line_fraction"):
        LocalizerConfig(input_size=256, bar_search_line_fraction=1.5)
    assert LocalizerConfig.from_mapping({"bar_search_line_fraction": 0.35}).bar_search_line_fraction == 0.35
