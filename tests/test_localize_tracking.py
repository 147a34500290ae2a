"""Tracking: flip correction and the constant-velocity Kalman filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magsuture.errors import ConfigError
from magsuture.geometry import DishCalibration, angle_difference
from magsuture.localize.result import PoseEstimate, Status, TrackStatus
from magsuture.localize.paper.tracking import PoseKalman, Tracker, TrackerConfig

DISH = DishCalibration((640.0, 512.0), 512.0)
L = 23.5
DT = 1.0 / 60.0


def measured(center, theta) -> PoseEstimate:
    return PoseEstimate.from_mm(DISH, np.asarray(center, float), theta, needle_length_mm=L, bits=[1, 1, 1, 1], n_points=500)


def dropout() -> PoseEstimate:
    return PoseEstimate.failure(Status.NO_MASK_PIXELS, "no pixel above the mask threshold 0.5")


def straight_track(n: int, v=(6.0, -3.0), w=0.5):
    """Truth of a needle moving at constant velocity (mm/s) and turn rate (rad/s)."""
    t = np.arange(n) * DT
    centers = np.array([-10.0, 5.0]) + t[:, None] * np.asarray(v)
    thetas = 0.3 + w * t
    return t, centers, thetas


def test_smooths_noisy_measurements():
    rng = np.random.default_rng(0)
    n = 180
    t = np.arange(n) * DT
    centers = np.stack([10 * np.cos(0.5 * t), 10 * np.sin(0.5 * t)], axis=1)  # 5 mm/s on a circle
    thetas = 0.5 * t + math.pi / 2
    tracker = Tracker(DISH, TrackerConfig(position_std_mm=0.3, theta_std_deg=1.0), needle_length_mm=L)
    raw_err, filt_err, raw_th, filt_th = [], [], [], []
    for k in range(n):
        z = centers[k] + rng.normal(0, 0.3, 2)
        th = thetas[k] + math.radians(rng.normal(0, 1.0))
        out = tracker.update(measured(z, th), t[k])
        assert out.status == TrackStatus.MEASURED and not out.flipped
        if k >= 30:
            raw_err.append(np.linalg.norm(z - centers[k]))
            filt_err.append(np.linalg.norm(out.pose.center_mm - centers[k]))
            raw_th.append(angle_difference(th, thetas[k]))
            filt_th.append(angle_difference(out.pose.theta, thetas[k]))

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x))))

    assert rms(filt_err) < 0.7 * rms(raw_err)
    assert rms(filt_th) < 0.9 * rms(raw_th)
    assert np.max(np.abs(filt_th)) < math.radians(3.0)


def test_a_sudden_start_is_not_rejected():
    # From rest to 20 mm/s and 300 deg/s (the coils' fastest) in one frame.
    tracker = Tracker(DISH, TrackerConfig(), needle_length_mm=L)
    t = np.arange(120) * DT
    theta = np.where(t < 1, 0.0, math.radians(300.0) * (t - 1))
    x = np.where(t < 1, 0.0, 20.0 * (t - 1))
    for k in range(120):
        out = tracker.update(measured([x[k], 0.0], theta[k]), t[k])
        assert out.status == TrackStatus.MEASURED and not out.flipped


def test_coasts_through_a_three_frame_dropout():
    t, centers, thetas = straight_track(60)
    tracker = Tracker(DISH, TrackerConfig(), needle_length_mm=L)
    for k in range(60):
        gap = 40 <= k < 43
        out = tracker.update(dropout() if gap else measured(centers[k], thetas[k]), t[k])
        if gap:
            assert out.status == TrackStatus.COASTED and out.pose.detected
            np.testing.assert_allclose(out.pose.center_mm, centers[k], atol=0.05)
            assert abs(angle_difference(out.pose.theta, thetas[k])) < math.radians(0.5)
            np.testing.assert_allclose(out.pose.center_px, DISH.mm_to_px(out.pose.center_mm))
            assert "coasted" in out.pose.reason
        else:
            assert out.status == TrackStatus.MEASURED
    assert out.reseeded is False


def test_lost_after_max_coast_frames():
    cfg = TrackerConfig(max_coast_frames=4)
    tracker = Tracker(DISH, cfg, needle_length_mm=L)
    tracker.update(measured([0, 0], 0.0), 0.0)
    statuses = [tracker.update(dropout(), (k + 1) * DT).status for k in range(6)]
    assert statuses == [TrackStatus.COASTED] * 4 + [TrackStatus.LOST] * 2
    out = tracker.update(dropout(), 7 * DT)
    assert not out.pose.detected and np.all(np.isnan(out.pose.center_mm)) and math.isnan(out.pose.theta)
    first = Tracker(DISH, cfg).update(dropout(), 0.0)
    assert first.status == TrackStatus.LOST and "no track" in first.pose.reason


def test_kalman_gate_rejects_a_180_degree_flip():
    t, centers, thetas = straight_track(40)
    tracker = Tracker(DISH, TrackerConfig(flip_correction=False), needle_length_mm=L)
    for k in range(30):
        tracker.update(measured(centers[k], thetas[k]), t[k])
    out = tracker.update(measured(centers[30], thetas[30] + math.pi), t[30])
    assert out.status == TrackStatus.REJECTED and out.gate_d2 > 1000
    assert abs(angle_difference(out.pose.theta, thetas[30])) < math.radians(0.5)
    out = tracker.update(measured(centers[31], thetas[31]), t[31])
    assert out.status == TrackStatus.MEASURED


def test_flip_correction_turns_a_flipped_heading_back():
    t, centers, thetas = straight_track(40)
    tracker = Tracker(DISH, TrackerConfig(), needle_length_mm=L)
    for k in range(30):
        tracker.update(measured(centers[k], thetas[k]), t[k])
    wrong = measured(centers[30], thetas[30] + math.pi)
    out = tracker.update(wrong, t[30])
    assert out.flipped and out.status == TrackStatus.MEASURED
    assert abs(angle_difference(out.pose.theta, thetas[30])) < math.radians(0.5)
    right = measured(centers[30], thetas[30])
    np.testing.assert_allclose(out.pose.tip_mm, right.tip_mm, atol=0.05)
    np.testing.assert_allclose(wrong.flipped().tip_px, right.tip_px, atol=1e-9)
    np.testing.assert_allclose(wrong.flipped().center_mm, wrong.center_mm)


def test_implausible_jump_rejected_then_reseeded_when_it_persists():
    cfg = TrackerConfig(max_rejections=3)
    tracker = Tracker(DISH, cfg, needle_length_mm=L)
    for k in range(20):
        tracker.update(measured([0.0, 0.0], 0.2), k * DT)
    outs = [tracker.update(measured([10.0, 0.0], 0.2), (20 + k) * DT) for k in range(3)]
    assert [o.status for o in outs] == [TrackStatus.REJECTED, TrackStatus.REJECTED, TrackStatus.MEASURED]
    assert outs[0].pose.center_mm[0] == pytest.approx(0.0, abs=0.05)
    assert outs[2].reseeded and outs[2].pose.center_mm[0] == pytest.approx(10.0)


def test_persistent_disagreement_reseeds_the_heading():
    cfg = TrackerConfig(flip_max_consecutive=4)
    tracker = Tracker(DISH, cfg, needle_length_mm=L)
    tracker.update(measured([0, 0], math.pi), 0.0)  # a track started on a flipped frame
    outs = [tracker.update(measured([0, 0], 0.0), (k + 1) * DT) for k in range(5)]
    assert [o.flipped for o in outs] == [True, True, True, False, False]
    assert outs[3].reseeded
    assert abs(angle_difference(outs[4].pose.theta, 0.0)) < 1e-6


def test_flip_correction_without_kalman_uses_recent_headings():
    cfg = TrackerConfig(kalman=False, flip_memory_s=0.1)
    tracker = Tracker(DISH, cfg, needle_length_mm=L)
    assert tracker.update(measured([0, 0], 1.0), 0.0).status == TrackStatus.MEASURED
    out = tracker.update(measured([0, 0], 1.0 - math.pi), DT)
    assert out.flipped and out.pose.theta == pytest.approx(1.0)
    out = tracker.update(measured([0, 0], 1.0 + 0.9 * math.pi), 1.0)  # too long ago: no reference
    assert not out.flipped


def test_predict_is_constant_velocity():
    kf = PoseKalman(1.0, 1.0)
    kf.initialize([0.0, 0.0, 3.1], np.eye(3) * 0.01, np.ones(3))
    kf.x[3:] = [2.0, -1.0, 0.5]
    kf.predict(0.2)
    np.testing.assert_allclose(kf.x[:2], [0.4, -0.2])
    assert kf.x[2] == pytest.approx(3.2 - 2 * math.pi)  # wrapped
    _, _, d2 = kf.innovation([0.4, -0.2, 3.2], np.eye(3) * 0.01)
    assert d2 == pytest.approx(0.0, abs=1e-12)  # wrapping makes 3.2 and 3.2 - 2 pi the same


def test_refuses_bad_options():
    with pytest.raises(ConfigError, match="flip_threshold_deg"):
        TrackerConfig(flip_threshold_deg=45.0)
    with pytest.raises(ConfigError, match="position_std_mm"):
        TrackerConfig(position_std_mm=-1.0)


def test_a_track_started_flipped_gives_in_to_mostly_right_measurements():
    # The network names the right end in two frames of three, never 15 in a row:
    # a rule on flips in a row alone would keep the wrong track for ever.
    tracker = Tracker(DISH, TrackerConfig(flip_max_consecutive=15), needle_length_mm=L)
    tracker.update(measured([0, 0], math.pi), 0.0)  # started on a flipped frame
    outs = []
    for k in range(1, 80):
        theta = math.pi if k % 3 == 0 else 0.0
        outs.append(tracker.update(measured([0, 0], theta), k * DT))
    switched = next(i for i, o in enumerate(outs) if o.reseeded)
    # Net one disagreement per three frames: the balance reaches -15 after 15 triples.
    assert 40 <= switched <= 46
    assert all(abs(angle_difference(o.pose.theta, 0.0)) < 1e-6 for o in outs[switched:])
    assert not any(o.reseeded for o in outs[switched + 1 :])


def test_a_right_track_is_not_moved_by_occasional_flips():
    tracker = Tracker(DISH, TrackerConfig(), needle_length_mm=L)
    outs = [tracker.update(measured([0, 0], math.pi if k % 3 == 0 and k else 0.0), k * DT) for k in range(300)]
    assert not any(o.reseeded for o in outs[1:])
    assert all(abs(angle_difference(o.pose.theta, 0.0)) < 1e-6 for o in outs)


@pytest.mark.parametrize("block, gives_in", [(100, False), (140, True)])
def test_a_confirmed_track_outlasts_a_block_of_flipped_frames(block, gives_in):
    # 200 frames of agreement (support capped at 120), then the network names the
    # wrong end for a stretch: the track holds unless the stretch outweighs
    # support plus flip_max_consecutive (120 + 15 = 135 frames).
    tracker = Tracker(DISH, TrackerConfig(flip_support_cap=120, flip_max_consecutive=15), needle_length_mm=L)
    for k in range(200):
        tracker.update(measured([0, 0], 0.0), k * DT)
    outs = [tracker.update(measured([0, 0], math.pi), (200 + k) * DT) for k in range(block)]
    assert any(o.reseeded for o in outs) is gives_in
    if gives_in:
        assert next(i for i, o in enumerate(outs) if o.reseeded) == 134
    else:
        assert all(o.flipped and abs(angle_difference(o.pose.theta, 0.0)) < 1e-6 for o in outs)


def test_refuses_a_negative_support_cap():
    with pytest.raises(ConfigError, match="flip_support_cap"):
        TrackerConfig(flip_support_cap=-1)


def test_a_restored_state_continues_the_track_exactly():
    # Noise, flips, dropouts and a jump: every kind of state (coasting, balance, rejections) is in play.
    rng = np.random.default_rng(3)
    t, centers, thetas = straight_track(120)
    frames = []
    for k in range(120):
        if k % 17 == 5:
            frames.append(dropout())
            continue
        th = thetas[k] + (math.pi if 40 <= k < 48 else 0.0)
        c = centers[k] + rng.normal(0, 0.3, 2) + (np.array([6.0, 0.0]) if 70 <= k < 73 else 0.0)
        frames.append(measured(c, th))
    whole = Tracker(DISH, needle_length_mm=L)
    expected = [whole.update(f, t[k]) for k, f in enumerate(frames)]
    for cut in (0, 1, 44, 71, 119):
        first = Tracker(DISH, needle_length_mm=L)
        for k in range(cut):
            first.update(frames[k], t[k])
        resumed = Tracker(DISH, needle_length_mm=L)
        resumed.restore_state_vector(first.state_vector())
        for k in range(cut, 120):
            out = resumed.update(frames[k], t[k])
            assert out.status == expected[k].status and out.flipped == expected[k].flipped, (cut, k)
            np.testing.assert_array_equal(out.pose.center_mm, expected[k].pose.center_mm)
            assert out.pose.theta == expected[k].pose.theta or (math.isnan(out.pose.theta) and math.isnan(expected[k].pose.theta))
    with pytest.raises(ValueError, match="49"):
        Tracker(DISH).restore_state_vector(np.zeros(3))
