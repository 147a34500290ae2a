"""Error correction: heading from angle_up/angle_left, centre from the visible end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magsuture.geometry import DishCalibration, direction_bits, needle_endpoints
from magsuture.localize.paper.correction import CenterBasis, correct_pose

L = 23.5


def bits_for(theta: float, tip: float = 1.0, tail: float = 1.0) -> np.ndarray:
    up, left = direction_bits(theta)
    return np.array([float(up), float(left), tip, tail])


@pytest.mark.parametrize("theta", np.deg2rad([0.0, 30.0, 89.0, 91.0, 150.0, 180.0, -20.0, -100.0, -170.0]))
def test_bits_pick_the_direction_whatever_the_end_order(theta):
    tip, tail = needle_endpoints(np.array([3.0, -2.0]), theta, L)
    for a, b in ((tail, tip), (tip, tail)):
        pose = correct_pose(a, b, bits_for(theta))
        assert math.isclose(math.cos(pose.theta - theta), 1.0, abs_tol=1e-9)
        np.testing.assert_allclose(pose.center_mm, [3.0, -2.0], atol=1e-9)
        np.testing.assert_allclose(pose.tip_mm, tip, atol=1e-9)
        assert pose.basis == CenterBasis.BOTH and not pose.guessed
    # Flipped bits: the heading follows the bits.
    wrong = bits_for(theta + math.pi)
    pose = correct_pose(tail, tip, wrong)
    assert math.isclose(math.cos(pose.theta - theta), -1.0, abs_tol=1e-9) and pose.flipped
    np.testing.assert_allclose(pose.tip_mm, tail, atol=1e-9)


def test_image_up_is_dish_up():
    dish = DishCalibration((100.0, 100.0), 50.0)
    # Tip drawn ABOVE the tail in the image (smaller v): heading +90 degrees.
    tail_px, tip_px = np.array([100.0, 120.0]), np.array([100.0, 80.0])
    pose = correct_pose(dish.px_to_mm(tail_px), dish.px_to_mm(tip_px), [1.0, 0.0, 1.0, 1.0])
    assert pose.theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(dish.mm_to_px(pose.seen_tip_mm), tip_px)


def test_one_visible_end_places_the_centre_by_the_known_length():
    theta = math.radians(35.0)
    center = np.array([-4.0, 7.0])
    tip, tail = needle_endpoints(center, theta, L)
    h = np.array([math.cos(theta), math.sin(theta)])
    hidden_tip = center + 0.1 * L * h  # the needle vanishes under tissue here
    pose = correct_pose(tail, hidden_tip, bits_for(theta, tip=0.0, tail=1.0))
    assert pose.basis == CenterBasis.TAIL
    np.testing.assert_allclose(pose.center_mm, center, atol=1e-9)
    np.testing.assert_allclose(pose.tip_mm, tip, atol=1e-9)
    hidden_tail = center - 0.2 * L * h
    pose = correct_pose(tip, hidden_tail, bits_for(theta, tip=0.9, tail=0.1))
    assert pose.basis == CenterBasis.TIP
    np.testing.assert_allclose(pose.center_mm, center, atol=1e-9)
    pose = correct_pose(hidden_tail, hidden_tip, bits_for(theta, tip=0.2, tail=0.3))
    assert pose.basis == CenterBasis.GUESS and pose.guessed
    np.testing.assert_allclose(pose.center_mm, 0.5 * (hidden_tail + hidden_tip), atol=1e-9)
