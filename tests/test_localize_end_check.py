"""The check of the visible ends against the frame: a real end, a truncated one, a highlight."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration, direction_bits, needle_endpoints
from magsuture.localize import LocalizerConfig, NetGeometry, analyse_mask
from magsuture.localize.paper.correction import CenterBasis, correct_pose
from magsuture.localize.rescue.end_check import doubtful_ends, end_evidence

DISH = DishCalibration((640.0, 512.0), 500.0)  # 11.8 px/mm, the simulator's camera
PPM = DISH.px_per_mm
GEO = NetGeometry.around(DISH, 256)
L = NEEDLE_LENGTH_MM


def frame_with_needle(center_mm, theta, *, background=(120, 110, 100), needle=(40, 45, 50), size=(1024, 1280)):
    """A frame with a dark needle-wide bar on a plain background; returns (image, tip_px, tail_px)."""
    img = np.empty(size + (3,), np.uint8)
    img[:] = background
    tip, tail = needle_endpoints(np.asarray(center_mm, float), theta, L)
    a, b = DISH.mm_to_px(tail), DISH.mm_to_px(tip)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]]) * NEEDLE_DIAMETER_MM * PPM / 2
    poly = np.array([a + n, b + n, b - n, a - n])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], needle, lineType=cv2.LINE_AA, shift=4)
    return cv2.GaussianBlur(img, (0, 0), 0.8), b, a


@pytest.mark.parametrize("theta", np.deg2rad([0.0, 37.0, 90.0, -128.0]))
def test_a_real_end_and_a_truncated_one(theta):
    img, tip, tail = frame_with_needle([3.0, -2.0], theta)
    out = (tip - tail) / np.linalg.norm(tip - tail)
    real = end_evidence(img, tip, out, PPM, NEEDLE_DIAMETER_MM)
    assert real.continuation < 0.15 and real.saturated == 0.0 and real.contrast > 50
    short = tip - 4.0 * PPM * out  # where a mask that lost the last 4 mm would end
    cut = end_evidence(img, short, out, PPM, NEEDLE_DIAMETER_MM)
    assert cut.continuation > 0.8
    (d_tail, d_tip), _ = doubtful_ends(img, np.stack([tail, short]), PPM, NEEDLE_DIAMETER_MM)
    assert (d_tail, d_tip) == (False, True)


def test_an_end_in_a_highlight_is_doubtful():
    theta = math.radians(20.0)
    img, tip, tail = frame_with_needle([0.0, 0.0], theta)
    out = (tip - tail) / np.linalg.norm(tip - tail)
    glare_at = tip - 2.0 * PPM * out
    cv2.circle(img, tuple(int(round(c)) for c in glare_at + 2.5 * PPM * out), int(3.5 * PPM), (255, 255, 255), -1)
    seen_tip = glare_at - 0.5 * PPM * out  # the mask stops where the highlight starts
    (d_tail, d_tip), (_, ev) = doubtful_ends(img, np.stack([tail, seen_tip]), PPM, NEEDLE_DIAMETER_MM)
    assert d_tip and not d_tail and ev.saturated > 0.5


def bits_for(theta):
    up, left = direction_bits(theta)
    return np.array([float(up), float(left), 1.0, 1.0])


def test_one_doubtful_end_places_the_centre_from_the_other():
    theta = math.radians(-50.0)
    center = np.array([1.0, 2.0])
    tip, tail = needle_endpoints(center, theta, L)
    h = np.array([math.cos(theta), math.sin(theta)])
    short_tail = tail + 3.0 * h
    pose = correct_pose(short_tail, tip, bits_for(theta), doubtful=(True, False))
    assert pose.basis == CenterBasis.TIP
    np.testing.assert_allclose(pose.center_mm, center, atol=1e-9)
    # The same ends given the other way round, the flags with them.
    pose = correct_pose(tip, short_tail, bits_for(theta), doubtful=(False, True))
    assert pose.basis == CenterBasis.TIP
    np.testing.assert_allclose(pose.center_mm, center, atol=1e-9)
    # Both doubtful, none doubtful, or a needle seen far too short: the midpoint.
    for flags in ((True, True), (False, False)):
        pose = correct_pose(short_tail, tip, bits_for(theta), doubtful=flags)
        assert pose.basis == CenterBasis.BOTH
        np.testing.assert_allclose(pose.center_mm, 0.5 * (short_tail + tip), atol=1e-9)
    half = tail + 0.5 * L * h
    pose = correct_pose(half, tip, bits_for(theta), doubtful=(True, False), max_shortfall_mm=8.0)
    assert pose.basis == CenterBasis.BOTH


def tail_true(center, theta):
    return needle_endpoints(center, theta, L)[1]


def test_the_pipeline_finds_the_centre_when_the_mask_loses_the_tail():
    rng = np.random.default_rng(0)
    center, theta = np.array([4.0, -6.0]), math.radians(28.0)
    img, _, _ = frame_with_needle(center, theta)
    h = np.array([math.cos(theta), math.sin(theta)])
    # The network's mask: the needle without its last 3.5 mm at the tail.
    seen_center, seen_len = center + 1.75 * h, L - 3.5
    tip, tail = needle_endpoints(seen_center, theta, seen_len)
    a, b = GEO.mm_to_net(tail), GEO.mm_to_net(tip)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]]) * GEO.length_mm_to_net_px(NEEDLE_DIAMETER_MM) / 2
    mask = np.zeros((256, 256), np.float32)
    cv2.fillPoly(mask, [np.round(np.array([a + n, b + n, b - n, a - n]) * 256).astype(np.int32)], 1.0, shift=8)
    no_trace = LocalizerConfig(input_size=256, end_trace=False)
    with_frame = analyse_mask(mask, bits_for(theta), GEO, no_trace, rng=rng, frame_bgr=img).estimate
    assert with_frame.basis == "tip" and "does not confirm the tail's end" in with_frame.reason
    assert np.linalg.norm(with_frame.center_mm - center) < 0.4
    # Following the bar in the frame finds the lost tail itself: both ends, the midpoint.
    traced = analyse_mask(mask, bits_for(theta), GEO, rng=rng, frame_bgr=img)
    assert traced.estimate.basis == "both" and np.linalg.norm(traced.estimate.center_mm - center) < 0.3
    assert np.linalg.norm(GEO.dish.px_to_mm(traced.estimate.seen_ends_px[0]) - tail_true(center, theta)) < 0.4
    blind = analyse_mask(mask, bits_for(theta), GEO, rng=rng).estimate  # no frame: the paper's midpoint
    assert blind.basis == "both" and np.linalg.norm(blind.center_mm - center) > 1.5
    off = analyse_mask(mask, bits_for(theta), GEO, LocalizerConfig(input_size=256, end_check=False, end_trace=False), rng=rng, frame_bgr=img).estimate
    assert off.basis == "both"
