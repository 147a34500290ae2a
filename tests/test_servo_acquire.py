"""Acquiring the needle at the path's start: steady, near the start pose, within the timeout."""

import math

import numpy as np
import pytest

from magsuture.servo.acquire import StartAcquisition, axis_angle_deg
from magsuture.servo.safety import SafetyConfig, Status
from magsuture.servo.sensors import Measurement, missing

START = np.array([-17.25, -5.0])


def _m(dx=0.0, dy=0.0, theta=0.0):
    return Measurement(START + np.array([dx, dy]), theta, True)


def test_axis_angle_ignores_which_end_is_the_tip():
    assert axis_angle_deg(0.1, 0.1 + math.pi) == pytest.approx(0.0, abs=1e-9)
    assert axis_angle_deg(math.radians(10), math.radians(-170)) == pytest.approx(0.0, abs=1e-9)
    assert axis_angle_deg(0.0, math.radians(100)) == pytest.approx(80.0)


def test_five_steady_frames_near_the_start_acquire_the_needle():
    acq = StartAcquisition(SafetyConfig(acquire_frames=5), START, 0.0)
    assert acq.expectation.radius_mm == 5.0 and acq.expectation.max_angle_deg == 30.0
    steps = [acq.offer(_m(0.3, 0.1, math.pi), k / 30) for k in range(5)]  # reversed heading: still the needle's axis
    assert [s.done for s in steps] == [False] * 4 + [True]
    assert "acquired after 5 frames" in steps[-1].note and "0.3 mm" in steps[-1].note


@pytest.mark.parametrize("bad, why", [
    (missing("no mask pixel near the expected pose"), "no mask pixel"),
    (_m(6.0, 0.0), "6.0 mm / 0 deg from the start pose"),
    (_m(0.0, 0.0, math.radians(40)), "40 deg from the start pose"),
])
def test_a_missing_or_far_frame_restarts_the_count(bad, why):
    acq = StartAcquisition(SafetyConfig(acquire_frames=3), START, 0.0)
    acq.offer(_m(), 0.0)
    acq.offer(_m(), 1 / 30)
    step = acq.offer(bad, 2 / 30)
    assert not step.done and why in step.note
    assert not acq.offer(_m(), 3 / 30).done and not acq.offer(_m(), 4 / 30).done
    assert acq.offer(_m(), 5 / 30).done


def test_a_localization_that_moves_with_the_coils_off_is_not_steady():
    acq = StartAcquisition(SafetyConfig(acquire_frames=3, acquire_still_mm=1.5), START, 0.0)
    acq.offer(_m(0.0), 0.0)
    acq.offer(_m(0.5), 1 / 30)
    step = acq.offer(_m(2.5), 2 / 30)  # 2 mm in a tick: a look-alike flickering with the needle
    assert not step.done and "moved 2.0 mm" in step.note
    assert acq.offer(_m(2.6), 3 / 30).note == "steady (2 of 3)"
    assert acq.offer(_m(2.6), 4 / 30).done


def test_no_steady_needle_within_the_timeout_is_a_stop_that_says_what_was_seen():
    acq = StartAcquisition(SafetyConfig(acquire_timeout_s=1.0), START, 0.0)
    for k in range(30):
        step = acq.offer(_m(9.0, 0.0) if k % 2 else missing("blood over the needle"), k / 30)
        assert step.stop is None
    step = acq.offer(_m(9.0), 1.0)
    assert step.stop is not None and step.stop.code == Status.ACQUISITION_FAILED
    assert "not found at the path's start" in step.stop.reason and "31 frames" in step.stop.reason
    assert "9.0 mm / 0 deg from the start pose" in step.stop.reason


def test_a_hold_looks_within_the_recover_limits_and_its_timeout_is_the_stop_it_stood_in_for():
    from magsuture.servo.safety import Stop

    lost = Stop(Status.STALE_LOCALIZATION, "no trusted localization for 2.1 s")
    cfg = SafetyConfig(acquire_frames=3, recover_radius_mm=8.0, recover_max_deg=20.0, recover_timeout_s=0.5)
    acq = StartAcquisition(cfg, START, 0.0, recovering=lost)
    assert acq.expectation.radius_mm == 8.0 and acq.expectation.max_angle_deg == 20.0
    assert "7.0 mm" not in acq.offer(_m(7.0), 0.0).note  # 7 mm off: still near enough for a hold (5 mm at the start)
    assert acq.offer(_m(7.0), 1 / 30).note == "steady (2 of 3)"
    step = acq.offer(_m(7.0), 2 / 30)
    assert step.done and "acquired again" in step.note and "pose it was lost at" in step.note
    late = StartAcquisition(cfg, START, 0.0, recovering=lost)
    for k in range(30):
        step = late.offer(missing("no mask pixel"), k / 30)
        if step.stop is not None:
            break
    assert step.stop.code == Status.STALE_LOCALIZATION
    assert step.stop.reason.startswith("no trusted localization for 2.1 s; held with the coils off, the needle was not found again")


def test_a_hold_after_a_look_alike_does_not_take_it_again():
    cfg = SafetyConfig(acquire_frames=2)
    acq = StartAcquisition(cfg, START, 0.0, recovering=None, avoid_center_mm=START + np.array([0.5, 0.0]), avoid_mm=1.0)
    for k in range(5):
        step = acq.offer(_m(0.3), k / 30)
        assert not step.done and "did not move with the currents" in step.note
    acq.offer(_m(2.0), 5 / 30)
    assert acq.offer(_m(2.0), 6 / 30).done
