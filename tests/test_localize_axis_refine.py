"""Refitting the mask's line on the bar in the frame: a turned and shifted line recovered, specks, refusals."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.frames import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration, needle_endpoints
from magsuture.localize.axis_refine import refine_axis

DISH = DishCalibration((640.0, 512.0), 500.0)  # 11.8 px/mm, the simulator's camera
PPM = DISH.px_per_mm
W = NEEDLE_DIAMETER_MM


def bar(img, a_px, b_px, width_mm, colour):
    """Draw an anti-aliased bar of ``width_mm`` from ``a_px`` to ``b_px``."""
    d = (b_px - a_px) / np.linalg.norm(b_px - a_px)
    n = np.array([-d[1], d[0]]) * width_mm * PPM / 2
    poly = np.array([a_px + n, b_px + n, b_px - n, a_px - n])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], colour, lineType=cv2.LINE_AA, shift=4)


def scene(center_mm, theta, *, off_centre_axis=0.0, specks_mm=(), background=(150, 120, 100)):
    """A grey needle with dark edges and a lighter core (``off_centre_axis`` widths off its middle).

    Returns (image, tip_px, tail_px)."""
    img = np.empty((1024, 1280, 3), np.uint8)
    img[:] = background
    tip, tail = needle_endpoints(np.asarray(center_mm, float), theta, NEEDLE_LENGTH_MM)
    a, b = DISH.mm_to_px(tail), DISH.mm_to_px(tip)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    bar(img, a, b, W, (60, 60, 60))
    core = off_centre_axis * W * PPM * n
    bar(img, a + core, b + core, 0.4 * W, (120, 125, 125))
    for s in specks_mm:  # a dark speck on the needle's edge, half a width across
        p = a + s * PPM * d + 0.45 * W * PPM * n
        cv2.circle(img, tuple(int(round(c)) for c in p), int(round(0.3 * W * PPM)), (20, 20, 20), -1)
    return cv2.GaussianBlur(img, (0, 0), 0.8), b, a


def line_error(ends_px, tip, tail):
    """(angle in degrees, largest distance of an end from the true axis in mm) of a fitted piece."""
    d_true = (tip - tail) / np.linalg.norm(tip - tail)
    n_true = np.array([-d_true[1], d_true[0]])
    d = (ends_px[1] - ends_px[0]) / np.linalg.norm(ends_px[1] - ends_px[0])
    angle = math.degrees(math.asin(abs(float(d @ n_true))))
    across = max(abs(float((e - tail) @ n_true)) for e in ends_px) / PPM
    return angle, across


def piece_on_wrong_line(tip, tail, from_mm, to_mm, turn_deg, shift_mm):
    """Ends of a piece of the needle, ``from_mm``-``to_mm`` from the tail, on a line turned and shifted."""
    d = (tip - tail) / np.linalg.norm(tip - tail)
    n = np.array([-d[1], d[0]])
    mid = 0.5 * (from_mm + to_mm)
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    d2 = c * d + s * n
    centre = tail + mid * PPM * d + shift_mm * PPM * n
    half = 0.5 * (to_mm - from_mm) * PPM
    return np.stack([centre - half * d2, centre + half * d2])


@pytest.mark.parametrize("theta_deg", [0.0, 31.0, 90.0, -147.0])
def test_a_short_piece_on_a_turned_line_is_put_back_on_the_axis(theta_deg):
    img, tip, tail = scene([1.0, -2.0], math.radians(theta_deg))
    ends = piece_on_wrong_line(tip, tail, 14.0, 21.0, turn_deg=1.8, shift_mm=0.12)
    assert line_error(ends, tip, tail)[0] > 1.7
    got, refit = refine_axis(img, ends, PPM, W)
    assert refit.refitted and refit.n_middles >= 6
    angle, across = line_error(got, tip, tail)
    assert angle < 0.3 and across < 0.04
    # The ends keep their places along the line: only moved across it.
    assert np.allclose(np.linalg.norm(got - ends, axis=1), np.abs((got - ends) @ np.array([[0, -1], [1, 0]]) @ (
        (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0]))), atol=1e-6)


def test_a_core_off_the_middle_does_not_turn_the_line():
    # The bright core of a needle lit from one side: the middle is taken between the edges.
    img, tip, tail = scene([0.0, 0.0], math.radians(12.0), off_centre_axis=0.1)
    ends = piece_on_wrong_line(tip, tail, 4.0, 12.0, turn_deg=-1.2, shift_mm=-0.1)
    got, refit = refine_axis(img, ends, PPM, W)
    angle, across = line_error(got, tip, tail)
    assert refit.refitted and angle < 0.3 and across < 0.04


def test_specks_on_the_needle_do_not_turn_the_line():
    img, tip, tail = scene([0.0, 0.0], math.radians(-60.0), specks_mm=(5.2, 9.7))
    ends = piece_on_wrong_line(tip, tail, 4.0, 11.0, turn_deg=1.0, shift_mm=0.0)
    got, refit = refine_axis(img, ends, PPM, W)
    angle, across = line_error(got, tip, tail)
    assert refit.refitted and angle < 0.3 and across < 0.05


def test_too_short_a_piece_is_left_alone():
    img, tip, tail = scene([0.0, 0.0], 0.4)
    ends = piece_on_wrong_line(tip, tail, 10.0, 13.5, turn_deg=2.0, shift_mm=0.0)
    got, refit = refine_axis(img, ends, PPM, W)
    assert not refit.refitted and "too short" in refit.reason
    assert np.array_equal(got, ends)


def test_a_blank_frame_is_left_alone():
    img = np.full((1024, 1280, 3), 140, np.uint8)
    ends = np.array([[500.0, 500.0], [600.0, 510.0]])
    got, refit = refine_axis(img, ends, PPM, W)
    assert not refit.refitted and "too few" in refit.reason
    assert np.array_equal(got, ends)


def test_a_bar_far_off_the_line_is_not_taken_for_the_needle():
    # The line crosses the needle at 6 degrees: the middles it finds would turn it by more than a
    # mask's error, so it is kept.
    img, tip, tail = scene([0.0, 0.0], 0.0)
    ends = piece_on_wrong_line(tip, tail, 6.0, 16.0, turn_deg=6.0, shift_mm=0.0)
    got, refit = refine_axis(img, ends, PPM, W)
    assert not refit.refitted and np.array_equal(got, ends)


@settings(max_examples=25, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), turn=st.floats(-2.5, 2.5), shift=st.floats(-0.25, 0.25),
       start=st.floats(0.5, 12.0), length=st.floats(5.0, 10.0))
def test_the_refit_lies_on_the_axis(theta, turn, shift, start, length):
    img, tip, tail = scene([0.5, 1.5], theta)
    ends = piece_on_wrong_line(tip, tail, start, start + length, turn_deg=turn, shift_mm=shift)
    got, refit = refine_axis(img, ends, PPM, W)
    assert refit.refitted
    angle, across = line_error(got, tip, tail)
    assert angle < 0.35 and across < 0.05
