"""The stillness check: a localized needle must slide at least as far as the currents certainly slide one."""

import math

import numpy as np
import pytest

from magsuture.control.controller import TipController, predict_pose
from magsuture.rig import Rig
from magsuture.servo.safety import Status
from magsuture.servo.stillness import StillnessCheck

RIG = Rig()
DT = 1 / 30
C0, TH0 = np.array([2.0, -1.0]), 0.4
V_SLIDE = RIG.friction_force_N / RIG.drag_translation_N_s_per_m  # m/s the sliding friction is worth
W_SLIDE = RIG.friction_torque_N_m / RIG.drag_rotation_N_m_s_per_rad


def _currents(v_m_s, w_rad_s=0.0):
    # The frictionless model's currents for these speeds, held for the whole run.
    return TipController(RIG).allocate(C0, TH0, v_m_s, w_rad_s)


def _run(check, currents, poses, dt=DT):
    """Feed consecutive trusted ticks; (tick index, stop) of the first stop, or (None, None)."""
    previous = None
    for k, (center, theta) in enumerate(poses):
        stop = check.update(k * dt, previous, (center, theta))
        if stop is not None:
            return k, stop
        previous = (center, theta, currents, k * dt)
    return None, None


def _still(n):
    return [(C0, TH0)] * n


def test_a_still_pose_under_currents_that_slide_a_needle_stops_once_the_window_is_full():
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    # 5 times the sliding friction: the least motion (2.25 times it resists) is 2.75 x 1.5 = 4.1 mm/s.
    currents = _currents(5.0 * V_SLIDE)
    k, stop = _run(check, currents, _still(200))
    assert k == 60  # the first tick whose window spans 2 s
    assert stop.code == Status.LOCALIZATION_UNRESPONSIVE and "moved 0.00 mm" in stop.reason
    # The reason gives the least predicted slide over the window: 2 s at (5 - 2.25) x 1.5 mm/s.
    predicted = float(stop.reason.split("at least ")[1].split(" mm")[0])
    assert predicted == pytest.approx(2.0 * 2.75 * V_SLIDE * 1e3, rel=0.05)


def test_a_needle_that_slides_as_the_model_says_is_never_stopped():
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    currents = _currents(5.0 * V_SLIDE)
    poses, center, theta = [], C0, TH0
    for _ in range(300):
        poses.append((center, theta))
        center, theta = predict_pose(RIG, center, theta, currents, DT)  # the best estimate: sliding friction only
    assert _run(check, currents, poses) == (None, None)


def test_a_command_below_the_margin_on_the_breakaway_judges_nothing():
    # 2 times the sliding friction: a needle may still be held (its friction 1.5 times the rig's says 2.25).
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    assert _run(check, _currents(2.0 * V_SLIDE), _still(300)) == (None, None)
    # Without the margin the same command would call the still pose a look-alike.
    strict = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=0.2, max_fraction=0.3, friction_margin=1.0)
    assert _run(strict, _currents(2.0 * V_SLIDE), _still(300))[0] == 60


def test_a_turn_alone_is_not_judged():
    # The model's torque is too uncertain away from the centre: a command to turn, however strong, does not count.
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    assert _run(check, _currents(0.0, 10.0 * W_SLIDE), _still(300)) == (None, None)


def test_untrusted_ticks_between_trusted_ones_do_not_restart_the_window():
    # A look-alike whose track is broken now and then by a rejected view (every 4th tick): the
    # window runs on through them and the still pose is stopped as if every tick were trusted.
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    currents = _currents(5.0 * V_SLIDE)
    previous, stopped = None, None
    for k in range(200):
        observed = None if k % 4 == 3 else (C0, TH0)
        stop = check.update(k * DT, previous, observed)
        if stop is not None:
            stopped = k
            break
        previous = (C0, TH0, currents, k * DT)  # the pose steered by: the trusted one, or the same predicted
    assert stopped == 60 and "moved 0.00 mm" in stop.reason


def test_a_gap_longer_than_the_window_restarts_it():
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    currents = _currents(5.0 * V_SLIDE)
    previous = None
    for k in range(40):
        assert check.update(k * DT, previous, (C0, TH0)) is None
        previous = (C0, TH0, currents, k * DT)
    for k in range(40, 105):  # 65 ticks without a trusted one (the loop's stale timeout would have stopped it)
        assert check.update(k * DT, previous, None) is None
        previous = (C0, TH0, currents, k * DT)
    stops = [k for k in range(105, 200) if check.update(k * DT, (C0, TH0, currents, (k - 1) * DT), (C0, TH0)) is not None]
    assert stops[0] == 105 + 60


def test_no_pose_before_restarts_the_window():
    check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
    currents = _currents(5.0 * V_SLIDE)
    previous = None
    for k in range(50):
        assert check.update(k * DT, previous, (C0, TH0)) is None
        previous = (C0, TH0, currents, k * DT)
    # Tick 50 had no pose to steer by: tick 51 starts a new window, full 2 s later.
    previous, stops = None, []
    for k in range(51, 200):
        stop = check.update(k * DT, previous, (C0, TH0))
        if stop is not None:
            stops.append(k)
            break
        previous = (C0, TH0, currents, k * DT)
    assert stops == [51 + 60]


def test_a_partly_moving_pose_is_judged_by_the_fraction():
    currents = _currents(5.0 * V_SLIDE)
    least_mm_s = 2.75 * V_SLIDE * 1e3
    u = np.array([math.cos(TH0), math.sin(TH0)])
    for fraction, stopped in ((0.2, True), (0.4, False)):
        check = StillnessCheck(RIG, window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, friction_margin=1.5)
        poses = [(C0 + fraction * least_mm_s * k * DT * u, TH0) for k in range(90)]
        assert (_run(check, currents, poses)[0] is not None) == stopped
