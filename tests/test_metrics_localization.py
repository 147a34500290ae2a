"""Localization metrics on hand-computed cases (arrays only; files are in test_metrics_localization_eval)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import InputError
from magsuture.geometry import needle_endpoints, wrap_angle
from magsuture.metrics.localization import (
    LOCALIZATION_METRICS,
    LocalizationConfig,
    concat_errors,
    frame_errors,
    summarize_localization,
)


def truth(n: int, rng: np.random.Generator):
    center = rng.uniform(-20, 20, (n, 2))
    theta = rng.uniform(-math.pi, math.pi, n)
    tip, _ = needle_endpoints(center, theta)
    return center, theta, tip


def evaluate(center, theta, tip, t_center, t_theta, t_tip, *, detected=None, present=None, config=LocalizationConfig()):
    n = len(center)
    return frame_errors(
        detected=np.ones(n, bool) if detected is None else detected,
        center_mm=center,
        theta=theta,
        tip_mm=tip,
        present=np.ones(n, bool) if present is None else present,
        true_center_mm=t_center,
        true_theta=t_theta,
        true_tip_mm=t_tip,
        config=config,
    )


def test_constant_offset_across_the_needle_is_all_across_and_none_along():
    rng = np.random.default_rng(0)
    c, th, tip = truth(40, rng)
    normal = np.stack([-np.sin(th), np.cos(th)], axis=1)
    est = c + 1.5 * normal
    m = summarize_localization(evaluate(est, th, tip + 1.5 * normal, c, th, tip))
    assert m.rms_across_mm == pytest.approx(1.5)
    assert m.mean_across_mm == pytest.approx(1.5)
    assert m.rms_along_mm == pytest.approx(0.0, abs=1e-12)
    assert m.rms_center_mm == pytest.approx(1.5)
    assert m.rms_tip_mm == pytest.approx(1.5)
    assert m.correct_rate == 1.0 and m.no_detection_rate == 0.0 and m.incorrect_detection_rate == 0.0


def test_offset_along_the_needle_backwards_is_negative_along():
    rng = np.random.default_rng(1)
    c, th, tip = truth(30, rng)
    heading = np.stack([np.cos(th), np.sin(th)], axis=1)
    m = summarize_localization(evaluate(c - 2.0 * heading, th, tip, c, th, tip))
    assert m.rms_along_mm == pytest.approx(2.0)
    assert m.mean_along_mm == pytest.approx(-2.0)
    assert m.rms_across_mm == pytest.approx(0.0, abs=1e-12)
    assert m.p95_center_mm == pytest.approx(2.0)


def test_ten_percent_flipped_frames_give_a_flip_rate_of_a_tenth_and_no_corrected_error():
    rng = np.random.default_rng(2)
    c, th, tip = truth(50, rng)
    est = th.copy()
    flipped = rng.choice(50, 5, replace=False)
    est[flipped] = wrap_angle(est[flipped] + math.pi)
    m = summarize_localization(evaluate(c, est, tip, c, th, tip))
    assert m.flip_rate == pytest.approx(0.10)
    assert m.n_flipped == 5
    assert m.rms_heading_deg == pytest.approx(0.0, abs=1e-9)


def test_flip_corrected_heading_error_is_the_residual_after_adding_pi():
    rng = np.random.default_rng(3)
    c, th, tip = truth(20, rng)
    est = th + 0.02
    est[:4] = th[:4] + math.pi - 0.02  # flipped, then 0.02 rad short of exact
    m = summarize_localization(evaluate(c, wrap_angle(est), tip, c, th, tip))
    assert m.flip_rate == pytest.approx(0.2)
    assert m.rms_heading_deg == pytest.approx(math.degrees(0.02))


def test_no_detections_give_a_no_detection_rate_of_one():
    rng = np.random.default_rng(4)
    c, th, tip = truth(12, rng)
    nan = np.full((12, 2), np.nan)
    m = summarize_localization(evaluate(nan, np.full(12, np.nan), nan, c, th, tip, detected=np.zeros(12, bool)))
    assert m.no_detection_rate == 1.0
    assert m.incorrect_detection_rate == 0.0
    assert m.n_correct == 0
    assert math.isnan(m.rms_center_mm) and math.isnan(m.flip_rate) and math.isnan(m.rms_heading_deg)


def test_a_centre_beyond_the_threshold_is_incorrect_and_left_out_of_the_rms():
    rng = np.random.default_rng(5)
    c, th, tip = truth(10, rng)
    est = c.copy()
    est[:3, 0] += 6.0  # 6 mm off: incorrect at 5 mm, correct at 7 mm
    est[3:, 1] += 0.5
    m = summarize_localization(evaluate(est, th, tip, c, th, tip))
    assert m.incorrect_detection_rate == pytest.approx(0.3)
    assert m.rms_center_mm == pytest.approx(0.5)
    loose = summarize_localization(evaluate(est, th, tip, c, th, tip, config=LocalizationConfig(incorrect_threshold_mm=7.0)))
    assert loose.incorrect_detection_rate == 0.0
    assert loose.rms_center_mm == pytest.approx(math.sqrt((3 * 36 + 7 * 0.25) / 10))


def test_a_detection_where_the_needle_is_absent_is_incorrect_and_no_detection_there_is_neither():
    rng = np.random.default_rng(6)
    c, th, tip = truth(8, rng)
    present = np.array([True] * 4 + [False] * 4)
    t_c = np.where(present[:, None], c, np.nan)
    t_th = np.where(present, th, np.nan)
    t_tip = np.where(present[:, None], tip, np.nan)
    detected = np.array([True, True, True, False, True, True, False, False])
    m = summarize_localization(evaluate(c, th, tip, t_c, t_th, t_tip, detected=detected, present=present))
    assert m.n_incorrect == 2  # frames 4 and 5: detections of an absent needle
    assert m.n_no_detection == 1  # frame 3
    assert m.n_correct == 3
    assert m.incorrect_detection_rate == pytest.approx(2 / 8)
    assert m.no_detection_rate == pytest.approx(1 / 8)


def test_a_detection_with_nan_coordinates_counts_as_no_detection():
    rng = np.random.default_rng(7)
    c, th, tip = truth(4, rng)
    est = c.copy()
    est[0] = np.nan
    e = evaluate(est, th, tip, c, th, tip)
    assert not e.detected[0] and e.no_detection[0]


def test_pooled_rms_weights_frames_not_videos():
    rng = np.random.default_rng(8)
    c, th, tip = truth(30, rng)
    normal = np.stack([-np.sin(th), np.cos(th)], axis=1)
    a = evaluate(c[:10] + 1.0 * normal[:10], th[:10], tip[:10], c[:10], th[:10], tip[:10])
    b = evaluate(c[10:] + 2.0 * normal[10:], th[10:], tip[10:], c[10:], th[10:], tip[10:])
    m = summarize_localization(concat_errors([a, b]))
    assert m.n_frames == 30
    assert m.rms_across_mm == pytest.approx(math.sqrt((10 * 1 + 20 * 4) / 30))
    assert summarize_localization(concat_errors([])).n_frames == 0


def test_metric_names_are_the_summary_fields():
    rng = np.random.default_rng(9)
    c, th, tip = truth(3, rng)
    assert tuple(summarize_localization(evaluate(c, th, tip, c, th, tip)).as_dict()) == LOCALIZATION_METRICS


@pytest.mark.parametrize("kw", [{"incorrect_threshold_mm": 0.0}, {"incorrect_threshold_mm": math.nan}, {"flip_threshold_deg": 200.0}])
def test_bad_thresholds_are_refused(kw):
    with pytest.raises(InputError):
        LocalizationConfig(**kw)


def test_mismatched_shapes_are_refused_with_the_array_named():
    with pytest.raises(InputError, match="true_center_mm"):
        frame_errors(detected=np.ones(3, bool), center_mm=np.zeros((3, 2)), theta=np.zeros(3), tip_mm=np.zeros((3, 2)),
                     present=np.ones(3, bool), true_center_mm=np.zeros((2, 2)), true_theta=np.zeros(3), true_tip_mm=np.zeros((3, 2)))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    rotation=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
)
def test_components_add_up_and_metrics_do_not_depend_on_the_dish_frame(seed, rotation, shift):
    rng = np.random.default_rng(seed)
    c, th, tip = truth(15, rng)
    est = c + rng.normal(0, 1.5, c.shape)
    est_th = wrap_angle(th + rng.normal(0, 0.3, 15) + np.where(rng.random(15) < 0.2, math.pi, 0))
    est_tip, _ = needle_endpoints(est, est_th)
    e = evaluate(est, est_th, est_tip, c, th, tip)
    ok = e.correct
    assert np.allclose(e.along_mm[ok] ** 2 + e.across_mm[ok] ** 2, e.center_error_mm[ok] ** 2)
    rot = np.array([[math.cos(rotation), -math.sin(rotation)], [math.sin(rotation), math.cos(rotation)]])
    move = lambda p: p @ rot.T + np.asarray(shift)  # noqa: E731
    e2 = evaluate(move(est), wrap_angle(est_th + rotation), move(est_tip), move(c), wrap_angle(th + rotation), move(tip))
    a, b = summarize_localization(e).as_dict(), summarize_localization(e2).as_dict()
    for k in a:
        assert a[k] == pytest.approx(b[k], abs=1e-6, nan_ok=True), k
