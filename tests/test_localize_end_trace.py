"""Following the needle's bar beyond the mask's ends: a lost end found, a thread, a gap, the length cap."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration, needle_endpoints
from magsuture.localize.rescue.end_trace import trace_end, trace_ends

DISH = DishCalibration((640.0, 512.0), 500.0)  # 11.8 px/mm, the simulator's camera
PPM = DISH.px_per_mm
L = NEEDLE_LENGTH_MM
W = NEEDLE_DIAMETER_MM


def bar(img, a_px, b_px, width_mm, colour):
    """Draw an anti-aliased bar of ``width_mm`` from ``a_px`` to ``b_px``."""
    d = (b_px - a_px) / np.linalg.norm(b_px - a_px)
    n = np.array([-d[1], d[0]]) * width_mm * PPM / 2
    poly = np.array([a_px + n, b_px + n, b_px - n, a_px - n])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], colour, lineType=cv2.LINE_AA, shift=4)


def scene(center_mm, theta, *, thread_mm=0.0, thread_width_mm=0.3, spot_at_mm=None, background=(150, 120, 100)):
    """A grey needle with a bright axis and dark edges; optional thread in line with the tail and a bright spot.

    Returns (image, tip_px, tail_px)."""
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = background
    tip, tail = needle_endpoints(np.asarray(center_mm, float), theta, L)
    a, b = DISH.mm_to_px(tail), DISH.mm_to_px(tip)
    d = (b - a) / np.linalg.norm(b - a)
    if thread_mm:
        bar(img, a - thread_mm * PPM * d, a, thread_width_mm, (30, 30, 30))
    bar(img, a, b, W, (60, 60, 60))  # the dark edges
    bar(img, a, b, 0.45 * W, (105, 110, 110))  # the steel between them
    if spot_at_mm is not None:
        cv2.circle(img, tuple(int(round(c)) for c in a + spot_at_mm * PPM * d), int(0.25 * PPM), (250, 250, 250), -1)
    return cv2.GaussianBlur(img, (0, 0), 0.8), b, a


def along_mm(p, q, d):
    """Signed distance from q to p along the unit direction d, millimetres."""
    return float((np.asarray(p) - np.asarray(q)) @ d) / PPM


@pytest.mark.parametrize("theta_deg", [0.0, 23.0, 90.0, -140.0])
def test_a_lost_end_is_found_where_the_bar_stops(theta_deg):
    img, tip, tail = scene([2.0, -1.0], math.radians(theta_deg))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    seen_tip = tip - 9.0 * PPM * d  # the mask lost the last 9 mm
    got = trace_end(img, seen_tip, d, PPM, W, max_extension_mm=15.0)
    assert got.extension_mm > 8.0
    assert abs(along_mm(got.end_px, tip, d)) <= 0.3


def test_a_real_end_does_not_move():
    img, tip, tail = scene([0.0, 0.0], 0.3)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    got = trace_end(img, tip, d, PPM, W, max_extension_mm=10.0)
    assert got.extension_mm <= 0.25


def test_a_thread_in_line_with_the_tail_is_not_the_needle():
    img, tip, tail = scene([0.0, 3.0], math.radians(10.0), thread_mm=12.0)
    d = (tail - tip) / np.linalg.norm(tail - tip)  # outward at the tail
    seen_tail = tail - 4.0 * PPM * d
    got = trace_end(img, seen_tail, d, PPM, W, max_extension_mm=10.0)
    assert abs(along_mm(got.end_px, tail, d)) <= 0.3


def test_a_bright_spot_on_the_needle_is_walked_over():
    img, tip, tail = scene([0.0, 0.0], math.radians(-35.0), spot_at_mm=14.0)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    seen_tip = tail + 13.0 * PPM * d  # the mask stopped at the spot
    got = trace_end(img, seen_tip, d, PPM, W, max_extension_mm=12.0)
    assert abs(along_mm(got.end_px, tip, d)) <= 0.3


def test_a_tilted_line_still_reaches_the_end():
    # The fitted line is 1 degree off the bar and crosses it at the seen end.
    theta = math.radians(12.0)
    img, tip, tail = scene([0.0, 0.0], theta)
    d_true = (tip - tail) / np.linalg.norm(tip - tail)
    seen_tip = tip - 12.0 * PPM * d_true
    c, s = math.cos(math.radians(1.0)), math.sin(math.radians(1.0))
    d = np.array([c * d_true[0] - s * d_true[1], s * d_true[0] + c * d_true[1]])
    got = trace_end(img, seen_tip, d, PPM, W, max_extension_mm=15.0)
    assert abs(along_mm(got.end_px, tip, d_true)) <= 0.4


def test_no_contrast_no_walk():
    img = np.full((1024, 1280, 3), 128, np.uint8)
    got = trace_end(img, np.array([600.0, 500.0]), np.array([1.0, 0.0]), PPM, W, max_extension_mm=10.0)
    assert got.extension_mm == 0.0 and math.isnan(got.mismatch)


def test_the_traced_needle_is_never_longer_than_the_needle():
    # A bar twice the needle's length: both walks would go on; together they stop at L + slack.
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (150, 120, 100)
    a, b = DISH.mm_to_px(np.array([-2 * L / 2 * 0.9, 0.0])), DISH.mm_to_px(np.array([2 * L / 2 * 0.9, 0.0]))
    bar(img, a, b, W, (60, 60, 60))
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    mid = (a + b) / 2
    d = (b - a) / np.linalg.norm(b - a)
    ends = np.stack([mid - 4 * PPM * d, mid + 4 * PPM * d])
    out, (ta, tb) = trace_ends(img, ends, PPM, W, L, length_slack_mm=0.5)
    assert np.linalg.norm(out[1] - out[0]) / PPM == pytest.approx(L + 0.5, abs=0.26)
    assert ta.extension_mm > 0 and tb.extension_mm > 0


@settings(max_examples=25, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    lost_tip=st.floats(0.0, 10.0),
    lost_tail=st.floats(0.0, 6.0),
)
def test_tracing_recovers_both_ends_of_a_clean_needle(theta, lost_tip, lost_tail):
    img, tip, tail = scene([1.0, 1.5], theta)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    ends = np.stack([tail + lost_tail * PPM * d, tip - lost_tip * PPM * d])
    out, _ = trace_ends(img, ends, PPM, W, L)
    # Never shorter than what was seen, never longer than the needle plus its slack.
    assert along_mm(out[0], ends[0], -d) >= -1e-9 and along_mm(out[1], ends[1], d) >= -1e-9
    assert abs(along_mm(out[0], tail, d)) <= 0.3 and abs(along_mm(out[1], tip, d)) <= 0.3


def bevelled_scene(center_mm, theta, bevel_mm=1.8, thread_mm=0.0, background=(150, 120, 100)):
    """:func:`scene`'s needle with its last ``bevel_mm`` narrowing to a point (a triangle of steel)."""
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.asarray(center_mm, float), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    n = np.array([-d[1], d[0]])
    heel = tip - bevel_mm * PPM * d
    out = np.empty((1024, 1280, 3), np.uint8)
    out[:] = background
    if thread_mm:
        bar(out, tail - thread_mm * PPM * d, tail, 0.3, (30, 30, 30))
    bar(out, tail, heel, W, (60, 60, 60))
    bar(out, tail, heel, 0.45 * W, (105, 110, 110))
    half = 0.5 * W * PPM
    tri = np.array([heel + half * n, tip, heel - half * n])
    cv2.fillPoly(out, [np.round(tri * 16).astype(np.int32)], (80, 82, 84), lineType=cv2.LINE_AA, shift=4)
    return cv2.GaussianBlur(out, (0, 0), 0.8), tip, tail


def test_the_bevel_is_followed_to_the_point_at_the_tip_only():
    from magsuture.localize.rescue.end_trace import extend_tip, trace_taper

    theta = math.radians(15.0)
    img, tip, tail = bevelled_scene([0.0, 0.0], theta, thread_mm=10.0)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    ends, _ = trace_ends(img, np.stack([tail + 5 * PPM * d, tip - 8 * PPM * d]), PPM, W, L)
    assert along_mm(ends[1], tip, d) < -1.0  # the profile walk stops at the bevel's heel
    ext = trace_taper(img, ends[1], d, PPM, W)
    assert 1.0 < ext <= 2.0
    out = extend_tip(img, ends, 1, PPM, W, L)
    assert abs(along_mm(out[1], tip, d)) <= 0.4
    np.testing.assert_array_equal(out[0], ends[0])
    # At the tail the thread goes on beyond a bevel's length: not a point.
    assert trace_taper(img, ends[0], -d, PPM, W) == 0.0



def test_a_thread_is_cut_from_the_tail_and_the_needle_is_left_alone():
    from magsuture.localize.rescue.end_trace import cut_thread_tail

    theta = math.radians(-25.0)
    img, tip, tail = scene([1.0, -2.0], theta, thread_mm=10.0, thread_width_mm=0.45 * W)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    on_thread = tail - 4.0 * PPM * d
    out, cut = cut_thread_tail(img, np.stack([tip, on_thread]), 1, PPM, W)
    assert 3.6 <= cut <= 4.4
    assert abs(along_mm(out[1], tail, d)) <= 0.3
    np.testing.assert_array_equal(out[0], tip)  # the tip end is never moved
    # A view that ends at the needle's own tail is not cut, nor one with the thread named the tip.
    same, none = cut_thread_tail(img, np.stack([tip, tail]), 1, PPM, W)
    assert none <= 0.2
    _, at_tip = cut_thread_tail(img, np.stack([on_thread, tip]), 1, PPM, W)
    assert at_tip == 0.0


@settings(max_examples=20, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), on_thread_mm=st.floats(1.0, 6.0))
def test_the_cut_tail_lies_at_the_needles_tail(theta, on_thread_mm):
    from magsuture.localize.rescue.end_trace import cut_thread_tail

    img, tip, tail = scene([0.0, 1.0], theta, thread_mm=8.0, thread_width_mm=0.45 * W)
    d = (tip - tail) / np.linalg.norm(tip - tail)
    out, _ = cut_thread_tail(img, np.stack([tail - on_thread_mm * PPM * d, tip]), 0, PPM, W)
    assert abs(along_mm(out[0], tail, d)) <= 0.3


def thread_mask(center_mm, theta, thread_mm, geometry):
    """A network mask that marks the needle and ``thread_mm`` of thread behind its tail, needle-wide."""
    h = np.array([math.cos(theta), math.sin(theta)])
    tip = np.asarray(center_mm, float) + 0.5 * L * h
    tail = np.asarray(center_mm, float) - (0.5 * L + thread_mm) * h
    a, b = geometry.mm_to_net(tail), geometry.mm_to_net(tip)
    u = (b - a) / np.linalg.norm(b - a)
    n = np.array([-u[1], u[0]]) * geometry.length_mm_to_net_px(W) / 2
    mask = np.zeros((geometry.input_size, geometry.input_size), np.float32)
    cv2.fillPoly(mask, [np.round(np.array([a + n, b + n, b - n, a - n]) * 256).astype(np.int32)], 1.0, shift=8)
    return mask


@pytest.mark.parametrize("theta_deg", [12.0, -75.0, 160.0])
def test_the_pipeline_does_not_place_the_needle_on_its_thread(theta_deg):
    from magsuture.geometry import direction_bits
    from magsuture.localize import LocalizerConfig, NetGeometry, analyse_mask

    geo = NetGeometry.around(DISH, 256)
    center, theta = np.array([2.0, -3.0]), math.radians(theta_deg)
    # The thread is 4 mm long in the frame, all of it marked: nothing beyond its end tells it from a tail.
    img, _, _ = scene(center, theta, thread_mm=4.0, thread_width_mm=0.45 * W)
    mask = thread_mask(center, theta, 4.0, geo)
    up, left = direction_bits(theta)
    bits = np.array([float(up), float(left), 1.0, 1.0])
    cfg = LocalizerConfig(input_size=256)
    rng = np.random.default_rng(0)
    tail_net = geo.mm_to_net(needle_endpoints(center, theta, L)[1])
    est = analyse_mask(mask, bits, geo, cfg, rng=rng, frame_bgr=img, expected_tail=tail_net).estimate
    assert est.detected and np.linalg.norm(est.center_mm - center) < 0.3
    off = LocalizerConfig(input_size=256, end_trace_thread_cut=False)
    uncut = analyse_mask(mask, bits, geo, off, rng=rng, frame_bgr=img, expected_tail=tail_net).estimate
    assert np.linalg.norm(uncut.center_mm - center) > 1.5
    # The tail is the expected needle's, whatever the direction bits say.
    wrong = np.array([1.0 - up, 1.0 - left, 1.0, 1.0])
    expected = analyse_mask(mask, wrong, geo, cfg, rng=rng, frame_bgr=img, expected_tail=tail_net).estimate
    assert np.linalg.norm(expected.center_mm - center) < 0.3
    # Without an expectation nothing is cut (offline the bits' tail is too often the tip).
    offline = analyse_mask(mask, bits, geo, cfg, rng=np.random.default_rng(1), frame_bgr=img).estimate
    plain = analyse_mask(mask, bits, geo, off, rng=np.random.default_rng(1), frame_bgr=img).estimate
    np.testing.assert_allclose(offline.center_mm, plain.center_mm)


@pytest.mark.parametrize("theta_deg", [15.0, -100.0])
def test_with_an_expectation_the_bevel_is_followed_at_the_physical_tip(theta_deg):
    from magsuture.geometry import direction_bits
    from magsuture.localize import LocalizerConfig, NetGeometry, analyse_mask

    geo = NetGeometry.around(DISH, 256)
    center, theta = np.array([1.0, 2.0]), math.radians(theta_deg)
    img, tip, tail = bevelled_scene(center, theta, thread_mm=10.0)
    tail_mm = needle_endpoints(center, theta, L)[1]
    # The model marks the needle from its tail to 3 mm short of its point (the bevel is unmarked).
    h = np.array([math.cos(theta), math.sin(theta)])
    mask = thread_mask(center - 3.0 * h, theta, -3.0, geo)
    up, left = direction_bits(theta)
    wrong = np.array([1.0 - up, 1.0 - left, 1.0, 1.0])  # the bits call the tail the tip
    cfg = LocalizerConfig(input_size=256)
    d = (tip - tail) / np.linalg.norm(tip - tail)

    def seen_tip_short_mm(est):
        ends = np.asarray(est.seen_ends_px, float)
        return -max(along_mm(e, tip, d) for e in ends)

    expected = analyse_mask(mask, wrong, geo, cfg, rng=np.random.default_rng(0), frame_bgr=img,
                            expected_tail=geo.mm_to_net(tail_mm)).estimate
    assert expected.detected and seen_tip_short_mm(expected) <= 0.4
    # Without the expectation the walk runs at the end the bits name (the tail): the bevel stays unseen.
    offline = analyse_mask(mask, wrong, geo, cfg, rng=np.random.default_rng(0), frame_bgr=img).estimate
    assert offline.detected and seen_tip_short_mm(offline) >= 1.0


class PlantedNetwork:
    """A network that marks a fixed mask and says both ends are visible with the given heading bits."""

    def __init__(self, mask, bits):
        self.mask, self.bits = mask, bits

    def __call__(self, batch):
        n = batch.shape[0]
        return np.repeat(self.mask[None, None], n, axis=0), np.tile(np.asarray(self.bits, np.float32)[None], (n, 1))


def test_a_turned_expectation_still_cuts_the_thread_from_the_physical_tail():
    # A reversed track asks along the heading turned by 180 deg: its tail is where the tip is.
    from magsuture.geometry import direction_bits
    from magsuture.localize import Expectation, Localizer, LocalizerConfig, NetGeometry

    geo = NetGeometry.around(DISH, 256)
    center, theta = np.array([-1.0, 2.0]), math.radians(30.0)
    img, _, _ = scene(center, theta, thread_mm=4.0, thread_width_mm=0.45 * W)
    up, left = direction_bits(theta + math.pi)  # the network names the tail the tip
    runner = PlantedNetwork(thread_mask(center, theta, 4.0, geo), [float(up), float(left), 1.0, 1.0])

    def centre(turned):
        loc = Localizer(DISH, runner, LocalizerConfig(input_size=256, tracking=False), rng=np.random.default_rng(0))
        return loc.process(img, 0, 0.0, expect=Expectation(center, theta + math.pi, 5.0, 16.0, turned=turned)).raw.center_mm

    assert np.linalg.norm(centre(True) - center) < 0.3
    assert np.linalg.norm(centre(False) - center) > 1.5  # the cut looked at the tip, which has no thread


def test_nothing_is_cut_from_a_faint_needle_under_blood():
    # Under a film of blood the needle's axis differs from the blood by ~25 and its colour wanders
    # along it by half that: the look cannot tell a thread from the needle's own tail there.
    from magsuture.localize.rescue.end_trace import THREAD_CUT_MIN_CONTRAST, cut_thread_tail, own_look_start
    from magsuture.localize.rescue.sampling import sample_colours

    theta = math.radians(8.0)
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (120, 29, 28)
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.array([0.0, 1.0]), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    bar(img, tail, tip, W, (97, 24, 21))
    bar(img, tail, tail + 3.0 * PPM * d, W, (84, 27, 19))  # the tail's last 3 mm under a thicker film
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    out, cut = cut_thread_tail(img, np.stack([tail, tip]), 0, PPM, W)
    assert cut == 0.0
    np.testing.assert_array_equal(out[0], tail)
    # The look alone, with the floor for telling a bar from the background, would cut it.
    t = np.arange(0.0, L, 0.1)
    n = np.array([-d[1], d[0]])
    pts = tail + (t[:, None, None] * PPM) * d + np.array([0.0, -1.5, 1.5])[None, :, None] * W * PPM * n
    col = sample_colours(img, pts).astype(np.float32).reshape(len(t), 3, -1)
    assert own_look_start(col[:, 0], col[:, 1:], 0.1) >= 25
    assert own_look_start(col[:, 0], col[:, 1:], 0.1, min_contrast=THREAD_CUT_MIN_CONTRAST) is None


def test_a_needle_wide_dark_stretch_at_the_tail_is_the_needle_not_a_thread():
    # A thicker film of blood over the tail's last 4 mm darkens the needle there, as wide as the
    # needle: as unlike its lit middle as a dark thread, but no thread (those are 0.2-0.45 mm wide).
    from magsuture.localize.rescue.end_trace import cut_thread_tail

    theta = math.radians(-12.0)
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (150, 120, 100)
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.array([1.0, -1.0]), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    bar(img, tail, tip, W, (200, 200, 205))
    bar(img, tail, tail + 4.0 * PPM * d, W, (40, 40, 60))
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    _, cut = cut_thread_tail(img, np.stack([tail, tip]), 0, PPM, W)
    assert cut == 0.0
    # A thread as dark, 0.3 mm wide, in line behind the same needle is cut off.
    img2 = np.empty_like(img)
    img2[:] = (150, 120, 100)
    bar(img2, tail - 4.0 * PPM * d, tail, 0.3, (40, 40, 60))
    bar(img2, tail, tip, W, (200, 200, 205))
    img2 = cv2.GaussianBlur(img2, (0, 0), 0.8)
    out, cut2 = cut_thread_tail(img2, np.stack([tail - 4.0 * PPM * d, tip]), 0, PPM, W)
    assert cut2 == pytest.approx(4.0, abs=0.4) and abs(along_mm(out[0], tail, d)) <= 0.4


def test_a_highlight_at_the_tail_is_not_cut_as_thread():
    # Under blood only the needle's crest shows, a narrow line; where the ring light catches it near
    # the tail it is lighter than along the rest. Narrow and unlike the middle, but lighter than the
    # needle's specular axis: a highlight on the needle (dyed threads are darker).
    from magsuture.localize.rescue.end_trace import cut_thread_tail

    theta = math.radians(3.0)
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = (80, 40, 30)
    tip, tail = (DISH.mm_to_px(p) for p in needle_endpoints(np.array([-2.0, 0.5]), theta, L))
    d = (tip - tail) / np.linalg.norm(tip - tail)
    bar(img, tail, tip, 0.25, (170, 90, 90))  # the crest
    bar(img, tail, tail + 1.5 * PPM * d, 0.25, (230, 170, 170))  # lit brighter near the tail
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    _, cut = cut_thread_tail(img, np.stack([tail, tip]), 0, PPM, W)
    assert cut == 0.0
    # The same piece darker than the crest (a dyed thread) is cut.
    dark = np.empty_like(img)
    dark[:] = (80, 40, 30)
    bar(dark, tail, tip, 0.25, (170, 90, 90))
    bar(dark, tail, tail + 1.5 * PPM * d, 0.25, (110, 20, 60))
    dark = cv2.GaussianBlur(dark, (0, 0), 0.8)
    _, cut_dark = cut_thread_tail(dark, np.stack([tail, tip]), 0, PPM, W)
    assert cut_dark == pytest.approx(1.5, abs=0.4)
