"""The servo loop end to end in simulation: tracking, every safety stop, the log's last row."""

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace

import numpy as np
import pytest

from magsuture.control.controller import ControllerConfig, TipController
from magsuture.errors import DeviceError
from magsuture.formats.path import SuturePath
from magsuture.formats.servo_log import read_servo_log
from magsuture.rig import Rig
from magsuture.servo.drivers import SerialDriver, SimDriver
from magsuture.servo.emulator import open_pty_emulator
from magsuture.servo.loop import STAGES, LoopConfig, run_servo
from magsuture.servo.polarity import PolarityConfig
from magsuture.metrics.servo import timing_summary, tracking_summary
from magsuture.servo.safety import SafetyConfig, Status
from magsuture.servo.sensors import GroundTruthSensor, Measurement, missing
from magsuture.servo.simcam import simulated_rig
from magsuture.sim.plant import PlantConfig

RIG = Rig()
FAST = replace(PlantConfig.ideal(), substep_s=1 / 60)
PATH = SuturePath(np.array([[-4.0, -1.0], [3.0, -1.0], [3.0, 2.0]]), 1.0)
# The controller `msx servo` runs: integral action and the rig's friction fed forward.
MSX_CONTROL = ControllerConfig()  # msx's law: integral action, the rig's friction fed forward
PAPER_CONTROL = ControllerConfig(integral_gain_per_s2=0.0, friction_compensation=0.0)  # the paper's law


def _safety(**changes) -> SafetyConfig:
    """The supervisor without holds unless a test asks for them: most tests below judge the stop a hold would replace."""
    return SafetyConfig(**{"recover_attempts": 0, **changes})


def _run(tmp_path, *, sensor=None, driver_cls=SimDriver, path=PATH, safety=None, loop=None, plant=FAST, polarity=None, controller=None, **driver_kw):
    camera, sim_driver, plant_obj = simulated_rig(path, RIG, plant_config=plant, rng=np.random.default_rng(0))
    driver = sim_driver
    if driver_cls is not SimDriver:
        driver = driver_cls(**driver_kw)
        camera.driver = driver
    result = run_servo(
        path, RIG, source=camera, sensor=sensor or GroundTruthSensor(), controller=controller or TipController(RIG, PAPER_CONTROL), driver=driver,
        log_path=tmp_path / "servo.h5", safety=safety or _safety(), loop=loop or LoopConfig(settle_s=0.5), polarity=polarity,
    )
    return result, read_servo_log(tmp_path / "servo.h5"), driver, plant_obj


def _assert_zeroed_last(log, code):
    last = {k: v[-1] for k, v in log.log.items()}
    np.testing.assert_array_equal(last["currents_cmd_A"], 0.0)
    assert last["status"] == int(code)
    assert int(code) in log.events["code"].tolist()


def test_a_full_run_tracks_the_path_and_ends_with_zero(tmp_path):
    result, log, driver, plant = _run(tmp_path)
    assert result.code == Status.END_OF_PATH and result.zeroed
    assert result.tip_rms_true_mm < 0.05
    _assert_zeroed_last(log, Status.END_OF_PATH)
    np.testing.assert_array_equal(driver.applied_A, 0.0)
    n = result.ticks
    assert len(log) == n + 1
    np.testing.assert_allclose(np.diff(log.log["t_s"][:-1]), 1 / 30, rtol=1e-9)
    path_rows = log.log["status"][:-1] != Status.ACQUIRING
    # The needle is acquired in the first acquire_frames ticks, with the coils off.
    assert np.count_nonzero(~path_rows) == SafetyConfig().acquire_frames - 1
    np.testing.assert_array_equal(log.log["currents_cmd_A"][:-1][~path_rows], 0.0)
    err = np.linalg.norm(log.log["tip_true_mm"] - log.log["tip_ref_mm"], axis=1)[:-1][path_rows]
    assert np.sqrt(np.mean(err**2)) == pytest.approx(result.tip_rms_true_mm, rel=1e-6)
    assert log.log["stage_ms"].shape == (n + 1, len(STAGES))
    np.testing.assert_allclose(log.log["currents_read_A"][:-1], log.log["currents_cmd_A"][:-1])
    assert log.attrs["rig"] == "default" and "waypoints_mm" in log.attrs["path_yaml"]
    assert '"gain_per_s": 2.0' in log.attrs["gains"] and log.attrs["rate_hz"] == 30.0
    assert log.event_reasons[0].startswith("servo started") and "path done" in log.event_reasons[-1]
    summary = tracking_summary(log)
    assert summary.ticks == np.count_nonzero(path_rows) and summary.stop == "end_of_path"
    assert summary.acquisition_s == pytest.approx((SafetyConfig().acquire_frames - 1) / 30)
    assert summary.rms_true_mm == pytest.approx(result.tip_rms_true_mm, rel=1e-9)
    assert summary.localization_rms_mm == 0.0 and summary.detected_fraction == 1.0
    timing = timing_summary(log)
    assert set(timing.p50_ms) == {*STAGES, "total"} and timing.ticks == n
    assert timing.period_ms == pytest.approx(1000 / 30)
    assert timing.p50_ms["total"] <= timing.p95_ms["total"] <= timing.max_ms["total"]


class _StaleAfter(GroundTruthSensor):
    def measure(self, frame, t_s):
        return missing("blood over the needle") if t_s > 1.0 else super().measure(frame, t_s)


def test_stale_localization_zeroes(tmp_path):
    result, log, driver, _ = _run(tmp_path, sensor=_StaleAfter(), safety=_safety(stale_timeout_s=0.5, max_coast_mm=None))
    assert result.code == Status.STALE_LOCALIZATION
    assert 1.5 < result.t_s <= 1.6
    _assert_zeroed_last(log, Status.STALE_LOCALIZATION)
    np.testing.assert_array_equal(driver.applied_A, 0.0)
    coasting = log.log["status"] == int(Status.COASTING)
    assert coasting.sum() == 15  # ticks between 1.0 s and the 0.5 s timeout
    assert any("localization lost: blood" in r for r in log.event_reasons)


@pytest.mark.parametrize("speed_mm_s, stop_after_s, why", [(1.0, 0.5, "travelled 0.5"), (0.1, 2.0, "for 2.0")])
def test_a_blind_needle_stops_after_the_coast_distance_or_the_timeout_whichever_first(tmp_path, speed_mm_s, stop_after_s, why):
    # At 1 mm/s the coasted tip has gone 0.5 mm after 0.5 s; at 0.1 mm/s the 2 s timeout comes first.
    # The prediction has the rig's friction, and so has the controller's feedforward: the model moves the needle as asked.
    path = SuturePath(PATH.waypoints_mm, speed_mm_s)
    result, log, driver, _ = _run(tmp_path, sensor=_StaleAfter(), path=path, safety=_safety(stale_timeout_s=2.0, max_coast_mm=0.5),
                                  controller=TipController(RIG, MSX_CONTROL), plant=replace(PlantConfig.ideal(RIG), substep_s=1 / 60))
    assert result.code == Status.STALE_LOCALIZATION and why in result.reason
    lost = log.events["t_s"][log.events["code"] == int(Status.LOCALIZATION_LOST)][0]
    assert result.t_s - lost == pytest.approx(stop_after_s, abs=0.05)
    _assert_zeroed_last(log, Status.STALE_LOCALIZATION)


def test_leaving_the_workspace_zeroes(tmp_path):
    path = SuturePath(np.array([[7.0, 0.0], [20.0, 0.0]]), 2.0)
    safety = _safety(workspace_margin_mm=25.0)  # workspace radius 17.5 mm
    result, log, driver, _ = _run(tmp_path, path=path, safety=safety)
    assert result.code == Status.OUTSIDE_WORKSPACE and "needle tip" in result.reason
    acquired = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_ACQUIRED)][0]
    assert result.t_s - acquired == pytest.approx((17.5 - 7.0) / 2.0, abs=0.1)
    _assert_zeroed_last(log, Status.OUTSIDE_WORKSPACE)
    np.testing.assert_array_equal(driver.applied_A, 0.0)


class _Flipped(GroundTruthSensor):
    """A localizer that swaps tip and tail: the plant looks like -g."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        return Measurement(m.center_mm, m.theta + np.pi, True)


def test_a_polarity_swap_runs_away_and_is_stopped(tmp_path):
    # Without the polarity check (the paper's loop), a swapped localizer is only caught by the runaway.
    path = SuturePath(np.array([[0.0, 0.0], [10.0, 0.0]]), 1.0)
    result, log, driver, _ = _run(
        tmp_path, path=path, sensor=_Flipped(), safety=_safety(max_tracking_error_mm=3.0), polarity=PolarityConfig(enabled=False)
    )
    assert result.code in (Status.TRACKING_LOST, Status.OUTSIDE_WORKSPACE)
    _assert_zeroed_last(log, result.code)
    np.testing.assert_array_equal(driver.applied_A, 0.0)


def test_a_swapped_localizer_is_caught_by_the_needles_response_to_the_currents(tmp_path):
    # No start prior: the track starts on the wrong end and the loop first pushes the needle away.
    path = SuturePath(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]), 1.0)
    sensor = _Flipped(noise_mm=0.2, noise_deg=1.0, rng=np.random.default_rng(1))
    result, log, driver, _ = _run(
        tmp_path, path=path, sensor=sensor, safety=_safety(max_tracking_error_mm=30.0), polarity=PolarityConfig(start_prior=False)
    )
    assert result.code == Status.END_OF_PATH and result.zeroed
    reversals = log.events["t_s"][log.events["code"] == int(Status.POLARITY_REVERSED)]
    assert len(reversals) == 1 and 0.0 < reversals[0] < 1.5
    assert result.tip_rms_true_mm < 1.5
    late = log.log["t_s"][:-1] > 3.0
    err = np.linalg.norm(log.log["tip_true_mm"] - log.log["tip_ref_mm"], axis=1)[:-1]
    assert np.sqrt(np.mean(err[late] ** 2)) < 0.3
    # From then on the track is reversed: every frame is turned before it is judged (none counts as flipped),
    # and the log holds the track's tip, the true one within the sensor's noise.
    assert np.all(np.isin(log.log["status"][:-1][late], [int(Status.OK), int(Status.SATURATED)]))
    loc = np.linalg.norm(log.log["tip_measured_mm"] - log.log["tip_true_mm"], axis=1)[:-1][late]
    assert np.sqrt(np.mean(loc**2)) < 0.5


def test_a_correct_localizer_is_never_reversed(tmp_path):
    sensor = GroundTruthSensor(noise_mm=0.3, noise_deg=2.0, rng=np.random.default_rng(2))
    result, log, _, _ = _run(tmp_path, sensor=sensor, plant=PlantConfig(), polarity=PolarityConfig(start_prior=False))
    assert result.code == Status.END_OF_PATH
    assert int(Status.POLARITY_REVERSED) not in log.events["code"].tolist()


def test_the_start_prior_names_the_end_at_the_paths_start_the_tip(tmp_path):
    result, log, _, _ = _run(tmp_path, sensor=_Flipped())
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.05
    codes = log.events["code"].tolist()
    assert codes.count(int(Status.POLARITY_REVERSED)) == 1
    assert int(Status.FLIPPED) not in log.log["status"].tolist()
    rows = log.log["status"][:-1] != int(Status.ACQUIRING)
    np.testing.assert_allclose(log.log["tip_measured_mm"][:-1][rows], log.log["tip_true_mm"][:-1][rows], atol=1e-9)
    # At the first trusted pose: the tick that acquired the needle.
    acquired = log.events["t_s"][codes.index(int(Status.NEEDLE_ACQUIRED))]
    assert log.events["t_s"][codes.index(int(Status.POLARITY_REVERSED))] == acquired > 0.0


class _FlippedLooking(GroundTruthSensor):
    """A swapped localizer that notes where it is told to look, and says the needle's heading in its own sense."""

    def measure(self, frame, t_s, expect=None):
        m = super().measure(frame, t_s)
        self.pairs.append((expect, m.theta + np.pi))
        return Measurement(m.center_mm, m.theta + np.pi, True)


def test_a_reversed_track_tells_the_localizer_where_to_look_in_its_own_sense(tmp_path):
    # A needle found in the frame itself (the bar search) takes the expectation's heading: in the loop's
    # sense, a reversed track would turn it once more.
    sensor = _FlippedLooking()
    sensor.pairs = []
    result, log, _, _ = _run(tmp_path, sensor=sensor)
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.05
    acquired = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_ACQUIRED)][0]
    later = [(e, th) for (e, th), t in zip(sensor.pairs, log.log["t_s"]) if t > acquired + 0.1 and e is not None]
    assert len(later) > 100
    assert max(abs(math.remainder(e.theta - th, 2 * math.pi)) for e, th in later) < math.radians(2.0)
    # And it says so: the needle's thread and bevel lie at the other ends of that heading.
    assert all(e.turned for e, _ in later)
    before = [e for (e, _), t in zip(sensor.pairs, log.log["t_s"]) if t < acquired and e is not None]
    assert before and not any(e.turned for e in before)


class _StaticLookAlike(GroundTruthSensor):
    """A localizer locked on a still edge 15 mm from the needle."""

    def measure(self, frame, t_s):
        return Measurement(np.array([-4.0, 14.0]), 0.3, True)


def test_a_look_alike_away_from_the_start_is_never_acquired(tmp_path):
    result, log, driver, _ = _run(tmp_path, sensor=_StaticLookAlike())
    assert result.code == Status.ACQUISITION_FAILED
    assert "not found at the path's start" in result.reason and "from the start pose" in result.reason
    assert result.t_s == pytest.approx(SafetyConfig().acquire_timeout_s, abs=1 / 30)
    # No current flowed: every row is the acquisition's (coils off), then the zeroing row.
    np.testing.assert_array_equal(log.log["currents_cmd_A"], 0.0)
    assert np.all(log.log["status"][:-1] == int(Status.ACQUIRING))
    _assert_zeroed_last(log, Status.ACQUISITION_FAILED)
    assert tracking_summary(log).ticks == 0


class _SettlesLate(GroundTruthSensor):
    """The needle's localization wanders for the first second (the operator's hand), then holds."""

    def measure(self, frame, t_s, expect=None):
        self.expects.append(expect)
        m = super().measure(frame, t_s)
        if t_s < 1.0:
            return Measurement(m.center_mm + np.array([3.0 * np.sin(20 * t_s), 0.0]), m.theta, True)
        return m


def test_the_path_starts_once_the_needle_is_steady_near_the_start_and_the_search_follows_it(tmp_path):
    sensor = _SettlesLate()
    sensor.expects = []
    result, log, _, _ = _run(tmp_path, sensor=sensor)
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.05
    acquired = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_ACQUIRED)]
    assert len(acquired) == 1 and 1.0 <= acquired[0] <= 1.0 + 5 / 30
    # Before: the start pose's gate; after: the dipole model's prediction with the search radius.
    first, later = sensor.expects[0], sensor.expects[-1]
    assert first.radius_mm == SafetyConfig().acquire_radius_mm and later.radius_mm == SafetyConfig().search_radius_mm
    tip = first.center_mm + 0.5 * RIG.needle_length_m * 1e3 * np.array([np.cos(first.theta), np.sin(first.theta)])
    np.testing.assert_allclose(tip, PATH.waypoints_mm[0], atol=1e-9)
    np.testing.assert_allclose(later.center_mm, log.log["center_measured_mm"][-2], atol=0.1)
    # The reference waits at the start until then.
    np.testing.assert_allclose(log.log["tip_ref_mm"][log.log["t_s"] < acquired[0]], np.tile(PATH.waypoints_mm[0], (int(np.sum(log.log["t_s"] < acquired[0])), 1)))


@pytest.mark.parametrize("polarity", [PolarityConfig(), PolarityConfig(static_threshold=None)], ids=["", "window-only"])
def test_a_localization_that_does_not_move_with_the_currents_stops_the_loop(tmp_path, polarity):
    # Acquisition off (the first localization is trusted wherever it is): the 2 s window of the
    # stillness check catches it, with or without the polarity monitor's per-tick evidence.
    safety = _safety(max_tracking_error_mm=40.0, acquire_frames=0)
    result, log, driver, _ = _run(tmp_path, sensor=_StaticLookAlike(), safety=safety, plant=PlantConfig(), polarity=polarity,
                                  controller=TipController(RIG, MSX_CONTROL))
    assert result.code == Status.LOCALIZATION_UNRESPONSIVE and "does not move with the currents" in result.reason
    assert result.t_s == pytest.approx(safety.still_window_s, abs=1.5 / 30)
    assert "moved 0.00 mm" in result.reason
    _assert_zeroed_last(log, Status.LOCALIZATION_UNRESPONSIVE)
    np.testing.assert_array_equal(driver.applied_A, 0.0)


class _BrokenStaticLookAlike(_StaticLookAlike):
    """The still edge, with every 5th view 4 mm off it (rejected as a jump: the track is broken now and then)."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        if int(round(t_s * 30)) % 5 == 4:
            return replace(m, center_mm=m.center_mm + np.array([4.0, 0.0]))
        return m


def test_a_look_alike_whose_track_is_broken_by_rejected_views_is_still_caught(tmp_path):
    # The stillness window runs on through the rejected views (in servo scene D seed 3 such a track,
    # broken every few ticks, followed the tissue's edge for 10 s while the needle went 20 mm on).
    safety = _safety(max_tracking_error_mm=40.0, acquire_frames=0, reseed_frames=0)
    result, log, driver, _ = _run(tmp_path, sensor=_BrokenStaticLookAlike(), safety=safety, plant=PlantConfig(),
                                  polarity=PolarityConfig(static_threshold=None), controller=TipController(RIG, MSX_CONTROL))
    assert result.code == Status.LOCALIZATION_UNRESPONSIVE and "moved 0.00 mm" in result.reason
    assert result.t_s == pytest.approx(safety.still_window_s, abs=2.5 / 30)
    assert np.any(log.log["status"][:-1] == int(Status.REJECTED_JUMP))
    _assert_zeroed_last(log, Status.LOCALIZATION_UNRESPONSIVE)


def _stronger_friction(factor):
    base = PlantConfig()
    return replace(base, **{name: factor * getattr(base, name) for name in (
        "kinetic_friction_N", "static_friction_N", "kinetic_friction_torque_N_m", "static_friction_torque_N_m")})


@pytest.mark.parametrize("factor", [0.6, 1.4])
def test_a_needle_with_other_friction_than_calibrated_is_not_taken_for_a_look_alike(tmp_path, factor):
    # Stick and slip at the paper's 0.2 mm/s, with the plant's friction 40 % off the rig's value either way.
    path = SuturePath(np.array([[-4.0, -1.0], [-1.0, -1.0], [-1.0, 0.0]]), 0.2)
    result, log, _, _ = _run(tmp_path, path=path, plant=_stronger_friction(factor), controller=TipController(RIG, MSX_CONTROL),
                             loop=LoopConfig(settle_s=0.5, max_seconds=12.0))
    assert result.code == Status.TIME_LIMIT, result.reason
    assert result.tip_rms_true_mm < 0.3


class _FlipsEveryOtherFrame(GroundTruthSensor):
    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        return Measurement(m.center_mm, m.theta + np.pi * (frame.index % 2), True)


def test_frame_to_frame_flips_are_turned_back_not_rejected(tmp_path):
    result, log, _, _ = _run(tmp_path, sensor=_FlipsEveryOtherFrame())
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.05
    status = log.log["status"][:-1]
    assert not np.any(status == int(Status.REJECTED_JUMP))
    assert 0.4 < np.mean(status == int(Status.FLIPPED)) < 0.6


class _HangsOnce(SimDriver):
    simulated = False  # plays a real amplifier: judged by the wall clock

    def __init__(self, at_call=20, hang_s=0.6):
        super().__init__()
        self.calls, self.at_call, self.hang_s = 0, at_call, hang_s

    def set_currents(self, currents_A):
        self.calls += 1
        if self.calls == self.at_call:
            time.sleep(self.hang_s)
        super().set_currents(currents_A)


def test_a_hanging_driver_stops_and_the_zero_still_arrives(tmp_path):
    result, log, driver, _ = _run(tmp_path, driver_cls=_HangsOnce, safety=_safety(driver_timeout_s=0.1, zero_timeout_s=2.0))
    assert result.code == Status.DRIVER_ERROR and "did not answer within 0.1 s" in result.reason
    assert result.zeroed
    _assert_zeroed_last(log, Status.DRIVER_ERROR)
    np.testing.assert_array_equal(driver.applied_A, 0.0)
    np.testing.assert_array_equal(driver.history[-1], 0.0)


class _Disconnects(SimDriver):
    def __init__(self, after=15):
        super().__init__()
        self.calls, self.after, self.attempts = 0, after, []

    def set_currents(self, currents_A):
        self.calls += 1
        self.attempts.append(np.asarray(currents_A).copy())
        if self.calls > self.after:
            raise DeviceError("serial port /dev/ttyUSB0: cable pulled")
        super().set_currents(currents_A)


def test_a_disconnected_driver_stops_and_reports_the_unconfirmed_zero(tmp_path):
    result, log, driver, _ = _run(tmp_path, driver_cls=_Disconnects)
    assert result.code == Status.DRIVER_ERROR and "cable pulled" in result.reason
    assert not result.zeroed
    _assert_zeroed_last(log, Status.DRIVER_ERROR)
    np.testing.assert_array_equal(driver.attempts[-1], 0.0)  # the zero was tried last
    assert int(Status.ZEROING_FAILED) in log.events["code"].tolist()
    assert np.all(np.isnan(log.log["currents_read_A"][-1]))


class _Lies(SimDriver):
    def __init__(self, after_reads=20):
        super().__init__()
        self.reads, self.after = 0, after_reads

    def read_currents(self):
        self.reads += 1
        out = super().read_currents()
        return out + 1.0 if self.reads > self.after and np.any(self.applied_A) else out


def test_a_lying_readback_stops(tmp_path):
    result, log, driver, _ = _run(tmp_path, driver_cls=_Lies)
    assert result.code == Status.READBACK_MISMATCH and "3 ticks in a row" in result.reason
    _assert_zeroed_last(log, Status.READBACK_MISMATCH)
    np.testing.assert_array_equal(driver.applied_A, 0.0)


class _NotZeroAtStart(SimDriver):
    def read_currents(self):
        return super().read_currents() + 0.5


def test_startup_check_refuses_a_driver_not_reading_zero(tmp_path):
    result, log, driver, _ = _run(tmp_path, driver_cls=_NotZeroAtStart)
    assert result.code == Status.STARTUP_CHECK_FAILED and result.ticks == 0
    _assert_zeroed_last(log, Status.STARTUP_CHECK_FAILED)
    assert len(log) == 1


class _Raises(GroundTruthSensor):
    def __init__(self, error, at_s=0.5):
        super().__init__()
        self.error, self.at_s = error, at_s

    def measure(self, frame, t_s):
        if t_s >= self.at_s:
            raise self.error
        return super().measure(frame, t_s)


def test_an_exception_zeroes_then_propagates(tmp_path):
    with pytest.raises(RuntimeError, match="network exploded"):
        _run(tmp_path, sensor=_Raises(RuntimeError("network exploded")))
    log = read_servo_log(tmp_path / "servo.h5")
    _assert_zeroed_last(log, Status.EXCEPTION)
    assert "RuntimeError during localize: network exploded" in log.event_reasons[-1]


def test_ctrl_c_zeroes_then_propagates(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, sensor=_Raises(KeyboardInterrupt()))
    log = read_servo_log(tmp_path / "servo.h5")
    _assert_zeroed_last(log, Status.INTERRUPTED)
    assert "interrupted by SIGINT (Ctrl-C) during localize" in log.event_reasons[-1]


def test_a_stop_signal_is_named_in_the_stop(tmp_path):
    import signal

    from magsuture.errors import Interrupted

    with pytest.raises(Interrupted):
        _run(tmp_path, sensor=_Raises(Interrupted(signal.SIGHUP)))
    log = read_servo_log(tmp_path / "servo.h5")
    _assert_zeroed_last(log, Status.INTERRUPTED)
    assert "interrupted by SIGHUP during localize" in log.event_reasons[-1]


class _StillSource:
    """A camera looking at a needle that does not move (no plant): frames without truth."""

    name = "still"

    def __init__(self):
        self.index = 0

    def read(self, t_s):
        self.index += 1
        return type("F", (), {"index": self.index, "time_s": t_s, "image": None})()

    def close(self):
        pass


class _FixedSensor:
    name = "fixed"

    def measure(self, frame, t_s):
        return Measurement(np.array([-4.0 - 11.75, -1.0]), 0.0, True)


def test_serial_driver_in_the_loop_over_a_pty(tmp_path):
    emulator, port = open_pty_emulator()
    try:
        result = run_servo(
            PATH, RIG, source=_StillSource(), sensor=_FixedSensor(), controller=TipController(RIG, PAPER_CONTROL),
            driver=SerialDriver(port, timeout_s=0.5), log_path=tmp_path / "servo.h5",
            loop=LoopConfig(max_seconds=0.5),
        )
    finally:
        time.sleep(0.05)
        emulator.stop()
    assert result.code == Status.TIME_LIMIT and result.zeroed
    log = read_servo_log(tmp_path / "servo.h5")
    assert np.any(log.log["currents_cmd_A"][:-1] != 0)
    np.testing.assert_allclose(log.log["currents_read_A"][:-1], log.log["currents_cmd_A"][:-1], atol=1e-4)
    assert emulator.log[:4] == ["PING", "GET", "WDOG 500", "EN 1"]
    assert emulator.log[-3:] == ["SET 0.0000 0.0000 0.0000 0.0000", "GET", "EN 0"]
    assert not emulator.enabled
    np.testing.assert_array_equal(emulator.outputs_A, 0.0)
    assert np.all(np.isnan(log.log["tip_true_mm"]))


def test_a_killed_run_leaves_a_readable_log(tmp_path):
    script = textwrap.dedent(f"""
        from dataclasses import replace
        import numpy as np
        from magsuture.control.controller import ControllerConfig, TipController
        from magsuture.formats.path import SuturePath
        from magsuture.rig import Rig
        from magsuture.servo.loop import LoopConfig, run_servo
        from magsuture.servo.sensors import GroundTruthSensor
        from magsuture.servo.simcam import simulated_rig
        from magsuture.sim.plant import PlantConfig
        rig = Rig()
        path = SuturePath(np.array([[-4.0, 0.0], [4.0, 0.0]]), 0.2)
        cam, drv, _ = simulated_rig(path, rig, plant_config=replace(PlantConfig.ideal(), substep_s=1 / 60), rng=np.random.default_rng(0))
        run_servo(path, rig, source=cam, sensor=GroundTruthSensor(), controller=TipController(rig, ControllerConfig(integral_gain_per_s2=0.0, friction_compensation=0.0)), driver=drv,
                  log_path={str(tmp_path / "servo.h5")!r}, loop=LoopConfig(realtime=True))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 30.0
        rows = 0
        while time.monotonic() < deadline and rows < 40:
            time.sleep(0.3)
            if (tmp_path / "servo.h5").exists():
                try:
                    rows = len(read_servo_log(tmp_path / "servo.h5"))
                except Exception:  # noqa: BLE001 - the file may be mid-creation
                    rows = 0
        assert rows >= 40, "the run never flushed rows"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    log = read_servo_log(tmp_path / "servo.h5")
    assert len(log) >= rows
    assert np.all(np.diff(log.log["t_s"]) > 0)
    assert np.all(np.isfinite(log.log["tip_true_mm"]))
    assert log.event_reasons[0].startswith("servo started")


class _PartialStaticLookAlike(GroundTruthSensor):
    """A localizer that sees 6 mm of something lying still where the needle started, and not the needle."""

    def measure(self, frame, t_s, expect=None):
        if self.start is None:
            self.start = super().measure(frame, t_s)
        c, th = self.start.center_mm, self.start.theta
        u = np.array([np.cos(th), np.sin(th)])
        seen = np.array([c - 3.0 * u, c + 3.0 * u])
        return Measurement(c, th, True, "", 0.0, seen, "both")


def test_a_partly_seen_static_look_alike_is_carried_along_only_as_far_as_max_carry(tmp_path):
    # A partial view placed from the model's prediction moves as the model says and passes every check
    # built on it: left unbounded, the loop completed the path on this look-alike while the needle slid
    # away. The model may carry it only max_carry_mm (3 mm) along the axis, then the loop coasts 1 mm
    # (max_coast_mm) and stops: at the path's 1 mm/s, after about 4 s of the path's 10.
    sensor = _PartialStaticLookAlike()
    sensor.start = None
    safety = _safety(max_tracking_error_mm=40.0, max_coast_mm=1.0)
    result, log, driver, _ = _run(tmp_path, sensor=sensor, safety=safety, plant=PlantConfig())
    assert result.code == Status.STALE_LOCALIZATION and result.t_s < 6.0
    assert any("only part of the needle seen while the model moved it" in r and "(limit 3 mm)" in r for r in log.event_reasons)
    np.testing.assert_array_equal(driver.applied_A, 0.0)
    # Unbounded (max_coast_mm and max_carry_mm None), the same run ends the path on the look-alike, the needle unseen.
    unbounded = _safety(max_tracking_error_mm=40.0, max_coast_mm=None, max_carry_mm=None)
    sensor.start = None
    assert _run(tmp_path, sensor=sensor, safety=unbounded, plant=PlantConfig())[0].code == Status.END_OF_PATH


class _LookAlikeWithWrongScraps(_PartialStaticLookAlike):
    """:class:`_PartialStaticLookAlike`, and twice a second a short view placed from an 'end' 15 mm away."""

    def measure(self, frame, t_s, expect=None):
        m = super().measure(frame, t_s, expect)
        if int(round(t_s * 30)) % 15:
            return m
        u = np.array([np.cos(m.theta), np.sin(m.theta)])
        c = m.center_mm - 15.0 * u
        return Measurement(c, m.theta, True, "", 0.0, np.array([c + 5.0 * u, c + 11.75 * u]), "tip")


def test_a_rejected_view_does_not_renew_the_partial_view_carry(tmp_path):
    # A wrong tip-placed scrap fixes a place along the axis, but the supervisor rejects it as a jump:
    # it must not reset the 3 mm the model may carry the partial views between them (it did, and in
    # servo scene D seed 2 the estimate crept on for 26 s ahead of a needle stuck at the tissue).
    sensor = _LookAlikeWithWrongScraps()
    sensor.start = None
    safety = _safety(max_tracking_error_mm=40.0, max_coast_mm=1.0)
    result, log, driver, _ = _run(tmp_path, sensor=sensor, safety=safety, plant=PlantConfig())
    assert int(Status.REJECTED_JUMP) in log.log["status"].tolist()
    assert result.code == Status.STALE_LOCALIZATION and result.t_s < 6.0
    np.testing.assert_array_equal(driver.applied_A, 0.0)


class _PartlySeenFor(GroundTruthSensor):
    """The true pose, but from ``t0`` to ``t1`` only part of the needle is seen (both ends called visible).

    Subclasses say which part: ``seen(m, u)`` gives its ends, shape (2, 2), for the true measurement
    ``m`` and its unit heading ``u``; the centre reported is their midpoint.
    """

    def __init__(self, t0, t1):
        super().__init__()
        self.t0, self.t1 = t0, t1

    def measure(self, frame, t_s, expect=None):
        m = super().measure(frame, t_s)
        if not (self.t0 <= t_s < self.t1):
            return m
        seen = self.seen(m, np.array([np.cos(m.theta), np.sin(m.theta)]))
        return Measurement(seen.mean(axis=0), m.theta, True, "", 0.0, seen, "both")


class _TailOnlyFor(_PartlySeenFor):
    """For a while only 8 mm by the tail are seen."""

    def seen(self, m, u):
        tail = m.center_mm - 11.75 * u
        return np.array([tail, tail + 8.0 * u])


def test_a_short_partial_stretch_is_bridged_by_the_prediction(tmp_path):
    # 0.5 s of tail-only views at 1 mm/s: 0.5 mm along the axis, within the 3 mm the model may carry.
    result, log, _, _ = _run(tmp_path, sensor=_TailOnlyFor(1.0, 1.5))
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.1
    # Taken as they are (midpoints 7.9 mm short), the same views are jumps the supervisor rejects.
    result, log, _, _ = _run(tmp_path, sensor=_TailOnlyFor(1.0, 1.5), safety=_safety(partial_view_slack_mm=None))
    assert int(Status.REJECTED_JUMP) in log.log["status"].tolist()


def test_a_long_tail_only_stretch_is_placed_from_the_tail_where_the_prediction_puts_it(tmp_path):
    # 5 s of tail-only views at 1 mm/s (a crest fading toward the tip under blood): 5 mm along the axis,
    # more than the 3 mm the model may carry a partial view. The tail is seen where the model predicts
    # it, so it places the needle.
    result, log, _, _ = _run(tmp_path, sensor=_TailOnlyFor(1.0, 6.0))
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.1
    # Without that, the views are partial: carried 3 mm, then no localization, and the loop stops.
    result, log, _, _ = _run(tmp_path, sensor=_TailOnlyFor(1.0, 6.0), safety=_safety(end_match_mm=None))
    assert result.code == Status.STALE_LOCALIZATION and 3.0 < result.t_s < 6.0


class _ThroughAWindow(_PartlySeenFor):
    """For a while the needle is seen only through a still window, 10 mm wide across the path at x = -20..-10 mm.

    The window's ends are not the needle's, so the view fixes the axis but not the place along
    it; the needle slides through it as a film of blood over the tail and the tissue's edge at
    the tip would show it.
    """

    def seen(self, m, u):
        # Where the needle's axis crosses x = -20 and x = -10 (the path runs along +x here, the tail behind the tip).
        s0, s1 = ((np.array([-20.0, -10.0]) - m.center_mm[0]) / u[0])
        return m.center_mm + np.outer(np.clip([s0, s1], -11.75, 11.75), u)


def test_a_needle_seen_through_a_still_window_is_carried_as_far_as_max_carry(tmp_path):
    # 3 s through the window at 1 mm/s: the model carries the place along the axis 3 mm while the
    # views keep the axis. Allowed 4 mm, the run follows the path (the plant is the model, its
    # friction included); allowed only the coast's 1 mm, the views fix nothing after 1 mm, the loop
    # coasts and stops.
    kw = dict(plant=replace(PlantConfig.ideal(RIG), substep_s=1 / 60), controller=TipController(RIG, MSX_CONTROL))
    result, log, _, _ = _run(tmp_path, sensor=_ThroughAWindow(1.0, 4.0), safety=_safety(max_coast_mm=1.0, max_carry_mm=4.0), **kw)
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.1
    err = np.linalg.norm(log.log["tip_measured_mm"] - log.log["tip_true_mm"], axis=1)[:-1]
    assert err.max() < 0.1 and int(Status.COASTING) not in log.log["status"].tolist()
    result, log, _, _ = _run(tmp_path, sensor=_ThroughAWindow(1.0, 4.0), safety=_safety(max_coast_mm=1.0, max_carry_mm=None), **kw)
    assert result.code == Status.STALE_LOCALIZATION and 2.0 < result.t_s < 4.5
    assert any("(limit 1 mm)" in r for r in log.event_reasons)
    # A carry limit shorter than the window's stretch stops the run as well, after that far.
    result, log, _, _ = _run(tmp_path, sensor=_ThroughAWindow(1.0, 4.0), safety=_safety(max_coast_mm=1.0, max_carry_mm=2.0), **kw)
    assert result.code == Status.STALE_LOCALIZATION and any("(limit 2 mm)" in r for r in log.event_reasons)


def test_the_carry_limit_falls_back_to_the_coast_limit():
    assert _safety(max_coast_mm=1.5, max_carry_mm=None).carry_limit_mm == 1.5
    assert SafetyConfig().carry_limit_mm == 3.0
    assert _safety(max_coast_mm=1.5, max_carry_mm=5.0).carry_limit_mm == 5.0
    assert _safety(max_coast_mm=None, max_carry_mm=None).carry_limit_mm is None
    with pytest.raises(Exception, match="max_carry_mm"):
        _safety(max_carry_mm=0.0)


class _StopsAtTheTissue(GroundTruthSensor):
    """Sees the needle up to the band's edge only, and takes that edge for the tip (as the network does in C)."""

    EDGE_X = -2.5

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        u = np.array([math.cos(m.theta), math.sin(m.theta)])
        half = RIG.needle_length_m * 500
        tail, tip = m.center_mm - half * u, m.center_mm + half * u
        if tip[0] <= self.EDGE_X:
            return Measurement(m.center_mm, m.theta, True, "", 0.0, np.array([tail, tip]), "tip")
        edge = tail + (self.EDGE_X - tail[0]) / u[0] * u
        return Measurement(edge - half * u, m.theta, True, "centre placed from the tip", 0.0, np.array([tail, edge]), "tip")


@pytest.mark.parametrize("occluded, stuck_ends", [(True, True), (False, True), (False, False)],
                         ids=["band known", "band unknown", "band unknown, no stuck-end check"])
def test_a_needle_sliding_into_the_tissue_is_not_held_at_its_edge(tmp_path, occluded, stuck_ends):
    # The tip starts 2 mm short of the band and the path takes it 4 mm in, while the localizer takes the
    # band's edge for the tip. Knowing the band, the loop places the needle from its tail instead and
    # follows the path into the tissue. Not knowing it, the loop holds the needle at the edge until the
    # model slid it 1 mm while that "tip" stayed put; from then on the views are partial and the model
    # carries the needle on, 3 mm, then the loop stops with the needle in the tissue. Without that check
    # the loop holds the needle at the edge, pushes it on, and stops only when the stillness check sees
    # a needle that does not move with the currents.
    path = SuturePath(np.array([[-4.5, 0.0], [1.5, 0.0]]), 1.0)
    camera, driver, _ = simulated_rig(path, RIG, plant_config=replace(PlantConfig.ideal(RIG), substep_s=1 / 60), rng=np.random.default_rng(0))
    result = run_servo(path, RIG, source=camera, sensor=_StopsAtTheTissue(), controller=TipController(RIG, MSX_CONTROL), driver=driver,
                       log_path=tmp_path / "servo.h5", loop=LoopConfig(settle_s=0.5),
                       safety=_safety(stuck_end_window_s=2.0 if stuck_ends else None),
                       occluders_mm=[np.array([[-2.5, -15.0], [2.5, -15.0], [2.5, 15.0], [-2.5, 15.0]])] if occluded else None)
    log = read_servo_log(tmp_path / "servo.h5")
    err = np.linalg.norm(log.log["tip_true_mm"] - log.log["tip_ref_mm"], axis=1)[:-1]
    held = [r for c, r in zip(log.events["code"], log.event_reasons) if c == Status.END_HELD]
    if occluded:
        # (The band's edge is taken as the tip while less than 1.5 mm of the needle is hidden; the
        # stuck-end check may take those views as partial ones.)
        assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.2
        assert log.log["tip_true_mm"][-2][0] > 1.0
    elif stuck_ends:
        assert result.code == Status.STALE_LOCALIZATION and len(held) == 1 and "place along the axis the model's" in held[0]
        assert any("(limit 3 mm)" in r for r in log.event_reasons)
        assert log.log["tip_true_mm"][-2][0] > 0.0 and err[-1] < 1.5
    else:
        assert result.code == Status.LOCALIZATION_UNRESPONSIVE
        assert err[-1] > 2.0
    _assert_zeroed_last(log, result.code)


class _TailRunsBack(GroundTruthSensor):
    """Sees the needle's tail and 15 mm of it, placed from the tail; from 1.0 s on the tail end runs back
    along something in line behind it at 4 mm/s (as under heavy blood), for 1 s."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        u = np.array([math.cos(m.theta), math.sin(m.theta)])
        half = RIG.needle_length_m * 500
        tail = m.center_mm - half * u - 4.0 * min(max(t_s - 1.0, 0.0), 1.0) * u
        return Measurement(tail + half * u, m.theta, True, "centre placed from the tail", 0.0, np.array([tail, tail + 15.0 * u]), "tail")


@pytest.mark.parametrize("wrong_way", [True, False], ids=["default", "--no-wrong-way-ends"])
def test_a_tail_that_runs_back_while_the_model_slides_the_needle_on_is_judged(tmp_path, wrong_way):
    # The estimate follows the tail back and the controller drives the needle on after it, so the tail's
    # run in the dish is slow; once it went 1 mm back while the model slid the needle 1 mm on, the
    # rule takes the views for partial ones (the drift stops; what had drifted stays until a view corrects it).
    result, log, _, _ = _run(tmp_path, sensor=_TailRunsBack(), loop=LoopConfig(max_seconds=2.4),
                             safety=_safety(stuck_end_wrong_way=wrong_way))
    held = [(t, r) for t, c, r in zip(log.events["t_s"], log.events["code"], log.event_reasons) if c == Status.END_HELD]
    if wrong_way:
        assert held and all("the other way" in r for _, r in held) and all(1.0 < t <= 2.05 for t, _ in held)
    else:
        assert not held
    assert result.code == Status.TIME_LIMIT


class _BothEndsToTheTissue(_StopsAtTheTissue):
    """Sees the needle up to the band's edge and calls both visible ends its ends (midpoint placed)."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        return replace(m, center_mm=np.asarray(m.visible_mm).mean(axis=0), basis="both")


def test_a_needle_seen_to_the_tissue_from_its_tail_is_tracked_into_it(tmp_path):
    # The same slide into the band with both visible ends called ends: knowing the band, the loop places
    # the needle from its tail (the end away from the tissue) and follows the path into the tissue.
    path = SuturePath(np.array([[-4.5, 0.0], [1.5, 0.0]]), 1.0)
    camera, driver, _ = simulated_rig(path, RIG, plant_config=replace(PlantConfig.ideal(RIG), substep_s=1 / 60), rng=np.random.default_rng(0))
    result = run_servo(path, RIG, source=camera, sensor=_BothEndsToTheTissue(), controller=TipController(RIG, MSX_CONTROL), driver=driver,
                       log_path=tmp_path / "servo.h5", loop=LoopConfig(settle_s=0.5),
                       occluders_mm=[np.array([[-2.5, -15.0], [2.5, -15.0], [2.5, 15.0], [-2.5, 15.0]])])
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.2
    log = read_servo_log(tmp_path / "servo.h5")
    assert log.log["tip_true_mm"][-2][0] > 1.0  # the tip went 3.5 mm into the band


class _FibreBeyondTheTail(GroundTruthSensor):
    """The needle seen whole, and a still fibre in line behind it: the view runs from the fibre's end to the tip."""

    def measure(self, frame, t_s, expect=None):
        m = super().measure(frame, t_s)
        u = np.array([math.cos(m.theta), math.sin(m.theta)])
        tip = m.center_mm + 11.75 * u
        fibre_end = np.array([-5.5 - 23.5 - 3.0, 0.0])  # 3 mm behind the tail's start position, fixed in the dish
        seen = np.array([fibre_end, tip])
        return Measurement(seen.mean(axis=0), m.theta, True, "", 0.0, seen, "both")


def test_a_still_fibre_in_line_behind_the_needle_does_not_hold_it(tmp_path):
    # The view grows from 26.5 mm as the needle slides away from the fibre: its midpoint lags by half the
    # fibre. Placed from the end the prediction agrees with (the tip), the loop follows the path.
    path = SuturePath(np.array([[-5.5, 0.0], [-1.5, 0.0]]), 1.0)
    camera, driver, _ = simulated_rig(path, RIG, plant_config=replace(PlantConfig.ideal(RIG), substep_s=1 / 60), rng=np.random.default_rng(0))
    result = run_servo(path, RIG, source=camera, sensor=_FibreBeyondTheTail(), controller=TipController(RIG, MSX_CONTROL), driver=driver,
                       log_path=tmp_path / "servo.h5", loop=LoopConfig(settle_s=0.5))
    assert result.code == Status.END_OF_PATH and result.tip_rms_true_mm < 0.2


class _TailIntoAFilm(GroundTruthSensor):
    """A film over x < -28 mm hides the tail; the view ends at the film's edge and is placed from it as the tail.

    So the network's end check places a needle that backs tail first into a dark film: the bar
    stops at the film's edge, which it takes for the tail. On ``BACK_PATH`` the tail goes from
    x = -27.5 to -23.5 mm and back to -29.5 mm: under the film from about 8.5 s on.
    """

    EDGE_X = -28.0

    def measure(self, frame, t_s, expect=None):
        m = super().measure(frame, t_s)
        u = np.array([np.cos(m.theta), np.sin(m.theta)])
        tail, tip = m.center_mm - 11.75 * u, m.center_mm + 11.75 * u
        if tail[0] >= self.EDGE_X:
            return replace(m, visible_mm=np.array([tail, tip]), basis="both")
        edge = tail + (self.EDGE_X - tail[0]) / u[0] * u
        return Measurement(edge + 11.75 * u, m.theta, True, "", 0.0, np.array([edge, tip]), "tail")


# Forward 4 mm, then back 6 mm along the same line (the needle backs up tail first).
BACK_PATH = SuturePath(np.array([[-4.0, -1.0], [0.0, -1.0], [-6.0, -1.0]]), 1.0)


def test_a_view_placed_from_an_edge_that_stays_put_is_carried_by_the_model(tmp_path):
    kw = dict(path=BACK_PATH, plant=replace(PlantConfig.ideal(RIG), substep_s=1 / 60), controller=TipController(RIG, MSX_CONTROL))
    result, log, _, _ = _run(tmp_path, sensor=_TailIntoAFilm(), **kw)
    assert result.code == Status.END_OF_PATH
    held = [(float(t), r) for t, c, r in zip(log.events["t_s"], log.events["code"], log.event_reasons) if c == Status.END_HELD]
    assert len(held) == 1 and "the tail views are placed from stays put" in held[0][1]
    # Found within a second of the tail going under the film (8.5 s), once the model slid the needle 1 mm.
    assert 8.6 < held[0][0] < 9.6
    t = log.log["t_s"][:-1]
    err = np.linalg.norm(log.log["tip_measured_mm"] - log.log["tip_true_mm"], axis=1)[:-1]
    # From then on the model carries the estimate with the needle: the error found stays about what it was.
    at_found = err[np.searchsorted(t, held[0][0])]
    assert err[t > held[0][0]].max() < at_found + 0.5
    # Without the check the views hold the estimate at the film's edge while the needle runs back under it,
    # 4 mm off within a second, until the stillness check stops the run.
    result, log, _, _ = _run(tmp_path, sensor=_TailIntoAFilm(), safety=_safety(stuck_end_window_s=None), **kw)
    assert result.code == Status.LOCALIZATION_UNRESPONSIVE
    err = np.linalg.norm(log.log["tip_measured_mm"] - log.log["tip_true_mm"], axis=1)[:-1]
    assert err.max() > 3.0


class _BlindBetween(GroundTruthSensor):
    """The true pose, but nothing in the given windows of loop time (blood over the needle)."""

    def __init__(self, *windows):
        super().__init__()
        self.windows = windows

    def measure(self, frame, t_s):
        if any(a < t_s < b for a, b in self.windows):
            return missing("blood over the needle")
        return super().measure(frame, t_s)


def _hold_rows(log):
    return log.log["status"] == int(Status.HOLDING)


def test_a_lost_localization_holds_with_the_coils_off_and_the_path_goes_on_once_the_needle_is_found_again(tmp_path):
    safety = _safety(stale_timeout_s=0.5, max_coast_mm=None, recover_attempts=1)
    result, log, driver, _ = _run(tmp_path, sensor=_BlindBetween((1.0, 2.5)), safety=safety)
    assert result.code == Status.END_OF_PATH and result.holds == 1
    codes = log.events["code"].tolist()
    assert int(Status.HOLD_STARTED) in codes and int(Status.NEEDLE_REACQUIRED) in codes
    t_hold = log.events["t_s"][log.events["code"] == int(Status.HOLD_STARTED)][0]
    t_found = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_REACQUIRED)][0]
    assert 1.5 < t_hold <= 1.6  # the stale timeout, as without a hold
    # Found again once acquire_frames steady views followed the blind stretch.
    assert t_found == pytest.approx(2.5 + (safety.acquire_frames - 1) / 30, abs=1.5 / 30)
    assert result.held_s == pytest.approx(t_found - t_hold, abs=1e-9)
    held = _hold_rows(log)
    assert held.sum() == pytest.approx((t_found - t_hold) * 30, abs=1)
    # Coils off at once, the reference stands still and so does the needle (no field, no motion).
    np.testing.assert_array_equal(log.log["currents_cmd_A"][held], 0.0)
    ref = log.log["tip_ref_mm"][held]
    np.testing.assert_allclose(ref, np.tile(ref[0], (len(ref), 1)))
    true_tip = log.log["tip_true_mm"][held]
    assert np.max(np.linalg.norm(true_tip[1:] - true_tip[1], axis=1)) < 1e-6
    # The path takes its whole length after the hold: the run is longer by the time held.
    summary = tracking_summary(log)
    assert summary.holds == 1 and summary.held_s == pytest.approx(held.sum() / 30)
    assert summary.ticks == np.count_nonzero((log.log["status"] < 100) & (log.log["status"] != int(Status.ACQUIRING)) & ~held)
    assert result.tip_rms_true_mm < 0.1 and summary.rms_true_mm == pytest.approx(result.tip_rms_true_mm, rel=1e-6)


def test_a_hold_that_does_not_find_the_needle_is_the_stop_it_stood_in_for(tmp_path):
    safety = _safety(stale_timeout_s=0.5, max_coast_mm=None, recover_attempts=3, recover_timeout_s=1.0)
    result, log, driver, _ = _run(tmp_path, sensor=_BlindBetween((1.0, 99.0)), safety=safety)
    assert result.code == Status.STALE_LOCALIZATION and "not found again" in result.reason
    assert result.holds == 1
    t_hold = log.events["t_s"][log.events["code"] == int(Status.HOLD_STARTED)][0]
    assert result.t_s - t_hold == pytest.approx(safety.recover_timeout_s, abs=2.5 / 30)  # counted from the hold's first look
    _assert_zeroed_last(log, Status.STALE_LOCALIZATION)
    np.testing.assert_array_equal(driver.applied_A, 0.0)


def test_holds_are_counted_and_the_last_loss_stops(tmp_path):
    safety = _safety(stale_timeout_s=0.5, max_coast_mm=None, recover_attempts=1)
    result, log, driver, _ = _run(tmp_path, sensor=_BlindBetween((1.0, 2.0), (3.5, 99.0)), safety=safety)
    assert result.code == Status.STALE_LOCALIZATION and "not found again" not in result.reason
    assert result.holds == 1 and (log.events["code"] == int(Status.HOLD_STARTED)).sum() == 1
    _assert_zeroed_last(log, Status.STALE_LOCALIZATION)


def test_without_holds_a_lost_localization_stops_as_before(tmp_path):
    result, log, _, _ = _run(tmp_path, sensor=_BlindBetween((1.0, 2.5)), safety=_safety(stale_timeout_s=0.5, max_coast_mm=None))
    assert result.code == Status.STALE_LOCALIZATION and result.holds == 0 and not _hold_rows(log).any()


class _LockedOnAnEdge(GroundTruthSensor):
    """The true pose, but from 1 s to ``until_s`` the view stays where the needle was at 1 s (an edge it was seen by)."""

    def __init__(self, until_s):
        super().__init__()
        self.until_s = until_s

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        if t_s <= 1.0:
            self.held = m
        elif t_s < self.until_s:
            return self.held
        return m


def test_a_view_that_does_not_move_with_the_currents_holds_and_is_taken_again_only_once(tmp_path):
    # The first hold may take the judged view again (the needle may be held by the tissue, which the
    # model does not know); judged again, it is not the needle, and the second hold waits for another.
    # Unseen through two stillness windows the needle slides 9 mm on: the hold looks within 12 mm.
    safety = _safety(max_tracking_error_mm=40.0, recover_attempts=3, recover_radius_mm=12.0)
    result, log, driver, _ = _run(tmp_path, sensor=_LockedOnAnEdge(until_s=7.0), safety=safety, plant=PlantConfig(),
                                  controller=TipController(RIG, MSX_CONTROL))
    codes = log.events["code"]
    holds = log.events["t_s"][codes == int(Status.HOLD_STARTED)]
    found = log.events["t_s"][codes == int(Status.NEEDLE_REACQUIRED)]
    reasons = [r for r, c in zip(log.event_reasons, codes) if c == int(Status.HOLD_STARTED)]
    assert len(holds) >= 2 and all("does not move with the currents" in r for r in reasons[:2])
    assert found[0] - holds[0] < 0.5  # the same view, taken again at once
    assert found[1] > 7.0  # the second hold waited for the needle itself
    row = int(np.flatnonzero(log.log["t_s"] >= found[1])[0])
    np.testing.assert_allclose(log.log["tip_measured_mm"][row], log.log["tip_true_mm"][row], atol=1e-6)
    assert result.code == Status.END_OF_PATH
    np.testing.assert_array_equal(log.log["currents_cmd_A"][log.log["status"] == int(Status.HOLDING)], 0.0)


class _BlindThenSwapped(_BlindBetween):
    """Blind from 1 s to 2.5 s, then naming the other end the tip in every frame."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        return m.reversed() if t_s >= 2.5 else m


def test_a_needle_found_again_keeps_the_tip_the_track_had(tmp_path):
    # The coils were off during the hold: the needle's tip is where it was, whatever the frames call it.
    safety = _safety(stale_timeout_s=0.5, max_coast_mm=None, recover_attempts=1)
    result, log, _, _ = _run(tmp_path, sensor=_BlindThenSwapped((1.0, 2.5)), safety=safety)
    assert result.code == Status.END_OF_PATH and result.holds == 1 and result.tip_rms_true_mm < 0.1
    found = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_REACQUIRED)][0]
    row = int(np.flatnonzero(log.log["t_s"] >= found)[0])
    np.testing.assert_allclose(log.log["tip_measured_mm"][row], log.log["tip_true_mm"][row], atol=1e-6)


class _BlindThenPartial(_BlindBetween):
    """Blind from 1 s to 2.5 s, then only the tip's half of the needle until 3.5 s, then the whole needle."""

    def measure(self, frame, t_s):
        m = super().measure(frame, t_s)
        if m.ok and 2.5 <= t_s < 3.5:
            c, th = np.asarray(m.center_mm), m.theta
            u = np.array([math.cos(th), math.sin(th)])
            half = RIG.needle_length_m * 1e3 / 2
            visible = np.array([c, c + half * u])  # tail end first
            return Measurement(c + 0.5 * half * u, th, True, visible_mm=visible, basis="guess")
        return m


def test_a_hold_does_not_place_the_needle_from_a_partial_view(tmp_path):
    # A partial view placed from the estimate the loop lost the needle with would put it back there.
    safety = _safety(stale_timeout_s=0.5, max_coast_mm=None, recover_attempts=1)
    result, log, _, _ = _run(tmp_path, sensor=_BlindThenPartial((1.0, 2.5)), safety=safety)
    assert result.code == Status.END_OF_PATH and result.holds == 1
    found = log.events["t_s"][log.events["code"] == int(Status.NEEDLE_REACQUIRED)][0]
    assert found >= 3.5 + (safety.acquire_frames - 1) / 30 - 1e-9
    row = int(np.flatnonzero(log.log["t_s"] >= found)[0])
    np.testing.assert_allclose(log.log["tip_measured_mm"][row], log.log["tip_true_mm"][row], atol=1e-6)
