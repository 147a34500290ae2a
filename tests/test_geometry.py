"""Tests of :mod:`magsuture.geometry`: pixel <-> millimetre conversions, headings, bits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import InputError
from magsuture.geometry import (
    BIT_NAMES,
    DISH_DIAMETER_MM,
    NEEDLE_LENGTH_MM,
    DishCalibration,
    angle_difference,
    direction_bits,
    heading_consistent_with_bits,
    heading_dish_to_px,
    heading_from_points_mm,
    heading_from_points_px,
    heading_px_to_dish,
    needle_endpoints,
    wrap_angle,
)

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
angles = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@st.composite
def dishes(draw) -> DishCalibration:
    """Random but plausible dish calibrations (centre anywhere in a big image, any radius)."""
    cu = draw(st.floats(-2000, 4000, allow_nan=False))
    cv = draw(st.floats(-2000, 4000, allow_nan=False))
    radius = draw(st.floats(1.0, 5000.0, allow_nan=False))
    diameter = draw(st.floats(1.0, 500.0, allow_nan=False))
    return DishCalibration(center_px=(cu, cv), radius_px=radius, diameter_mm=diameter)


points = st.tuples(finite, finite).map(np.array)


def _same_angle(a, b, atol=1e-9):
    """Angles equal modulo 2 pi (robust at the +-pi seam)."""
    return abs(angle_difference(a, b)) <= atol


# -- DishCalibration ---------------------------------------------------------------

@settings(max_examples=200)
@given(dishes(), points)
def test_px_mm_round_trip(dish, uv):
    back = dish.mm_to_px(dish.px_to_mm(uv))
    # Rounding only: a few ulps of the largest magnitude involved.
    scale = 1.0 + np.abs(uv).max() + np.abs(dish.center_px).max()
    np.testing.assert_allclose(back, uv, rtol=0, atol=1e-13 * scale)


@settings(max_examples=200)
@given(dishes(), st.tuples(st.floats(-200, 200), st.floats(-200, 200)).map(np.array))
def test_mm_px_round_trip(dish, xy):
    back = dish.px_to_mm(dish.mm_to_px(xy))
    scale = 1.0 + np.abs(xy).max() + np.abs(dish.center_px).max() * dish.mm_per_px
    np.testing.assert_allclose(back, xy, rtol=0, atol=1e-13 * scale)


@given(dishes())
def test_dish_centre_is_origin(dish):
    np.testing.assert_allclose(dish.px_to_mm(dish.center_px), [0.0, 0.0], atol=0)
    np.testing.assert_allclose(dish.mm_to_px([0.0, 0.0]), dish.center_px, atol=0)


@given(dishes(), st.floats(0.5, 1000.0))
def test_axes_right_is_plus_x_top_is_plus_y(dish, d):
    cu, cv = dish.center_px
    right = dish.px_to_mm([cu + d, cv])
    top = dish.px_to_mm([cu, cv - d])  # v grows downward: the image's top is smaller v
    assert right[0] > 0 and right[1] == pytest.approx(0.0, abs=1e-12)
    assert top[1] > 0 and top[0] == pytest.approx(0.0, abs=1e-12)
    # The rim is at the dish's real radius in mm.
    np.testing.assert_allclose(np.linalg.norm(dish.px_to_mm([cu + dish.radius_px, cv])), dish.radius_mm, rtol=1e-12)


def test_scale_closed_form():
    dish = DishCalibration(center_px=(640.0, 512.0), radius_px=500.0)
    assert dish.diameter_mm == DISH_DIAMETER_MM
    assert dish.mm_per_px == pytest.approx(85.0 / 1000.0)
    assert dish.px_per_mm * dish.mm_per_px == pytest.approx(1.0)
    assert dish.length_mm_to_px(NEEDLE_LENGTH_MM) == pytest.approx(23.5 * 1000.0 / 85.0)
    np.testing.assert_allclose(dish.px_to_mm([[740.0, 412.0], [540.0, 612.0]]), [[8.5, 8.5], [-8.5, -8.5]])


def test_conversion_keeps_shape_and_nan():
    dish = DishCalibration(center_px=(10.0, 20.0), radius_px=5.0)
    uv = np.arange(24, dtype=float).reshape(3, 4, 2)
    assert dish.px_to_mm(uv).shape == (3, 4, 2)
    out = dish.px_to_mm([[np.nan, np.nan], [10.0, 20.0]])
    assert np.isnan(out[0]).all() and np.array_equal(out[1], [0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"radius_px": 0.0}, "radius"),
        ({"radius_px": -3.0}, "radius"),
        ({"radius_px": float("nan")}, "radius"),
        ({"radius_px": float("inf")}, "radius"),
        ({"diameter_mm": 0.0}, "diameter"),
        ({"diameter_mm": -85.0}, "diameter"),
        ({"diameter_mm": float("nan")}, "diameter"),
        ({"center_px": (float("nan"), 3.0)}, "centre"),
        ({"center_px": (1.0, float("inf"))}, "centre"),
    ],
)
def test_dish_refuses_bad_values(kwargs, word):
    args = {"center_px": (100.0, 100.0), "radius_px": 50.0, **kwargs}
    with pytest.raises(InputError, match=word):
        DishCalibration(**args)


def test_fits_image():
    dish = DishCalibration(center_px=(640.0, 512.0), radius_px=480.0)
    assert dish.fits_image(1280, 1024)
    assert not DishCalibration(center_px=(1300.0, 512.0), radius_px=480.0).fits_image(1280, 1024)
    assert not DishCalibration(center_px=(640.0, -1.0), radius_px=480.0).fits_image(1280, 1024)


# -- headings -------------------------------------------------------------------------

@settings(max_examples=200)
@given(dishes(), points, st.floats(0, 2 * math.pi), st.floats(1.0, 300.0))
def test_heading_px_matches_mm(dish, tail_px, phi, length_px):
    tip_px = tail_px + length_px * np.array([math.cos(phi), math.sin(phi)])
    th_px = heading_from_points_px(tail_px, tip_px)
    th_mm = heading_from_points_mm(dish.px_to_mm(tail_px), dish.px_to_mm(tip_px))
    assert _same_angle(th_px, th_mm, 1e-6)
    # An image direction angle atan2(dv, du) is the dish heading with its sign flipped.
    assert _same_angle(heading_px_to_dish(phi), th_px, 1e-6)
    assert _same_angle(heading_dish_to_px(th_px), phi, 1e-6)


@pytest.mark.parametrize(
    "d_uv, theta",
    [((1, 0), 0.0), ((0, -1), math.pi / 2), ((-1, 0), math.pi), ((0, 1), -math.pi / 2), ((1, -1), math.pi / 4)],
)
def test_heading_from_points_px_closed_form(d_uv, theta):
    tail = np.array([100.0, 200.0])
    assert heading_from_points_px(tail, tail + d_uv) == pytest.approx(theta)


def test_heading_from_points_vectorised():
    tail = np.zeros((3, 2))
    tip = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])
    np.testing.assert_allclose(heading_from_points_mm(tail, tip), [0.0, math.pi / 2, -3 * math.pi / 4])


# -- wrap_angle ---------------------------------------------------------------------

@settings(max_examples=300)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert isinstance(w, float)
    assert -math.pi < w <= math.pi
    # Same direction as the input (cos/sin agree), up to rounding of large inputs.
    tol = 1e-12 * max(1.0, abs(a))
    assert abs(math.cos(w) - math.cos(a)) <= tol and abs(math.sin(w) - math.sin(a)) <= tol


@settings(max_examples=300)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_idempotent(a):
    w = wrap_angle(a)
    ww = wrap_angle(w)
    assert -math.pi < ww <= math.pi
    assert _same_angle(ww, w, 1e-12)
    # Away from the seam, wrapping a wrapped angle moves it by rounding only.
    if abs(abs(w) - math.pi) > 1e-9:
        assert ww == pytest.approx(w, abs=1e-12)


@given(angles, st.integers(-20, 20))
def test_wrap_angle_periodic(a, k):
    assert _same_angle(wrap_angle(a + 2 * math.pi * k), wrap_angle(a), 1e-9)


def test_wrap_angle_seam_and_arrays():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)  # -pi is outside (-pi, pi]
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(2 * math.pi) == pytest.approx(0.0, abs=1e-15)
    out = wrap_angle(np.array([0.0, 1.5 * math.pi, -1.5 * math.pi]))
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, [0.0, -0.5 * math.pi, 0.5 * math.pi])


def test_wrap_angle_just_above_pi_stays_in_range():
    w = wrap_angle(float(np.nextafter(math.pi, 4.0)))
    assert -math.pi < w <= math.pi


@given(angles, angles)
def test_angle_difference(a, b):
    d = angle_difference(a, b)
    assert -math.pi < d <= math.pi
    assert _same_angle(b + d, a, 1e-9)


# -- needle geometry ---------------------------------------------------------------

@given(st.tuples(st.floats(-50, 50), st.floats(-50, 50)).map(np.array), angles, st.floats(0.1, 100.0))
def test_needle_endpoints_length_midpoint_heading(center, theta, length):
    tip, tail = needle_endpoints(center, theta, length)
    np.testing.assert_allclose(np.linalg.norm(tip - tail), length, rtol=1e-12)
    np.testing.assert_allclose((tip + tail) / 2, center, atol=1e-12)
    if length > 1e-6:
        assert _same_angle(heading_from_points_mm(tail, tip), theta, 1e-9)


def test_needle_endpoints_default_length_and_vectorised():
    tip, tail = needle_endpoints([0.0, 0.0], 0.0)
    np.testing.assert_allclose(tip, [NEEDLE_LENGTH_MM / 2, 0.0])
    np.testing.assert_allclose(tail, [-NEEDLE_LENGTH_MM / 2, 0.0])
    centers = np.array([[0.0, 0.0], [1.0, 2.0], [-3.0, 4.0]])
    thetas = np.array([0.0, math.pi / 2, math.pi])
    tip, tail = needle_endpoints(centers, thetas, 2.0)
    np.testing.assert_allclose(tip, [[1.0, 0.0], [1.0, 3.0], [-4.0, 4.0]], atol=1e-12)
    np.testing.assert_allclose(tail, [[-1.0, 0.0], [1.0, 1.0], [-2.0, 4.0]], atol=1e-12)


def test_needle_endpoints_in_pixels_via_dish():
    """The recipe in the docstring: a needle pointing to dish +y has its tip above its tail in the image."""
    dish = DishCalibration(center_px=(320.0, 240.0), radius_px=200.0)
    tip_mm, tail_mm = needle_endpoints(dish.px_to_mm([300.0, 250.0]), math.pi / 2)
    tip, tail = dish.mm_to_px(tip_mm), dish.mm_to_px(tail_mm)
    assert tip[1] < tail[1]
    np.testing.assert_allclose(np.linalg.norm(tip - tail), dish.length_mm_to_px(NEEDLE_LENGTH_MM))
    np.testing.assert_allclose((tip + tail) / 2, [300.0, 250.0])


# -- class bits ----------------------------------------------------------------------

def test_bit_names_order():
    assert BIT_NAMES == ("angle_up", "angle_left", "tip_visible", "tail_visible")


@given(angles)
def test_direction_bits_definition(theta):
    up, left = direction_bits(theta)
    assert bool(up) == (math.sin(theta) > 0)
    assert bool(left) == (math.cos(theta) < 0)


def test_direction_bits_image_meaning():
    """angle_up = tip above tail in the image; angle_left = tip left of tail (pixel points)."""
    tail = np.array([100.0, 100.0])
    for tip, want_up, want_left in [
        ((110.0, 95.0), True, False),   # right and up in the image
        ((90.0, 95.0), True, True),
        ((90.0, 105.0), False, True),
        ((110.0, 105.0), False, False),
    ]:
        up, left = direction_bits(heading_from_points_px(tail, np.array(tip)))
        assert (bool(up), bool(left)) == (want_up, want_left), tip
    up, left = direction_bits(np.array([0.3, 2.0, -2.0, -0.3]))
    np.testing.assert_array_equal(up, [True, True, False, False])
    np.testing.assert_array_equal(left, [False, True, True, False])


@settings(max_examples=300)
@given(st.floats(-math.pi, math.pi), st.booleans())
def test_heading_consistent_with_true_bits(theta, flip):
    """Given the line in either direction and the true heading's bits, the true heading comes back."""
    up, left = direction_bits(theta)
    line = wrap_angle(theta + math.pi) if flip else theta
    # Soft network outputs on the right side of 0.5 decide the same way as bools.
    got = heading_consistent_with_bits(line, 0.9 if up else 0.1, 0.8 if left else 0.3)
    assert _same_angle(float(got), theta, 1e-9)
    got_bool = heading_consistent_with_bits(line, bool(up), bool(left))
    assert _same_angle(float(got_bool), theta, 1e-9)


@pytest.mark.parametrize("theta", [0.2, -0.3, math.pi - 0.4, -math.pi + 0.1, 0.7])
def test_near_horizontal_line_uses_angle_left(theta):
    up, left = direction_bits(theta)
    # angle_up deliberately contradicts: it must be ignored for a near-horizontal line.
    for line in (theta, wrap_angle(theta + math.pi)):
        got = heading_consistent_with_bits(line, not bool(up), bool(left))
        assert _same_angle(float(got), theta, 1e-12)


@pytest.mark.parametrize("theta", [math.pi / 2, math.pi / 2 + 0.3, -math.pi / 2 - 0.5, -math.pi / 2 + 0.2, 0.9])
def test_near_vertical_line_uses_angle_up(theta):
    up, left = direction_bits(theta)
    # angle_left deliberately contradicts: it must be ignored for a near-vertical line.
    for line in (theta, wrap_angle(theta + math.pi)):
        got = heading_consistent_with_bits(line, bool(up), not bool(left))
        assert _same_angle(float(got), theta, 1e-12)


def test_heading_consistent_with_bits_vectorised():
    theta = np.array([0.1, 2.0, -2.5, -1.4])
    up, left = direction_bits(theta)
    got = heading_consistent_with_bits(wrap_angle(theta + np.pi), up.astype(float), left.astype(float))
    assert got.shape == (4,)
    np.testing.assert_allclose(np.cos(got - theta), 1.0, atol=1e-12)
    assert np.all((got > -np.pi) & (got <= np.pi))
