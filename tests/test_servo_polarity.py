"""The polarity monitor: which end is the tip, from the needle's response to the currents."""

import math

import numpy as np
import pytest

from magsuture.control.controller import TipController, predict_pose
from magsuture.errors import ConfigError
from magsuture.rig import Rig
from magsuture.servo.polarity import PolarityConfig, PolarityMonitor

RIG = Rig()
C0, TH0 = np.array([2.0, -1.0]), 0.4
DT = 1 / 30


def _currents_for(v_mm_s=2.0, w_deg_s=20.0):
    return TipController(RIG).allocate(C0, TH0, v_mm_s * 1e-3, math.radians(w_deg_s))


def test_a_move_as_predicted_speaks_for_the_tracked_polarity_and_its_reverse_against():
    currents = _currents_for()
    center, theta = predict_pose(RIG, C0, TH0, currents, DT)
    monitor = PolarityMonitor(RIG, PolarityConfig(max_tick_evidence=1e9))
    forward = monitor.tick_evidence((C0, TH0), currents, DT, (center, theta))
    backward = monitor.tick_evidence((C0, TH0), currents, DT, (2 * C0 - center, 2 * TH0 - theta))
    # Symmetric up to the model's nonlinearity over one tick (the reversed needle turns the other way).
    assert forward > 0 and backward == pytest.approx(-forward, rel=0.03)
    # The closed form for a pure prediction-sized move d with turn a: LLR = 2 |d|^2 / s^2 + 2 a^2 / s_t^2.
    d, a = center - C0, theta - TH0
    expected = 2 * np.sum(d**2) / 0.15**2 + 2 * a**2 / math.radians(1.0) ** 2
    assert forward == pytest.approx(expected, rel=0.03)


def test_a_needle_that_does_not_move_gives_no_evidence():
    monitor = PolarityMonitor(RIG)
    currents = _currents_for()
    center, theta = predict_pose(RIG, C0, TH0, currents, DT)
    moving = monitor.tick_evidence((C0, TH0), currents, DT, (center, theta))
    still = monitor.tick_evidence((C0, TH0), currents, DT, (C0, TH0))
    assert abs(still) < 0.01 * moving


def test_one_tick_is_capped():
    monitor = PolarityMonitor(RIG, PolarityConfig(max_tick_evidence=0.5))
    # 2.5 mm and 25 deg in the tick: far beyond the cap, and within the model's near-linear range.
    currents = _currents_for(v_mm_s=5.0, w_deg_s=50.0)
    center, theta = predict_pose(RIG, C0, TH0, currents, 0.5)
    assert monitor.tick_evidence((C0, TH0), currents, 0.5, (2 * C0 - center, 2 * TH0 - theta)) == -0.5


def test_consistent_contrary_moves_reverse_once_and_then_count_for_the_new_polarity():
    monitor = PolarityMonitor(RIG, PolarityConfig(threshold=5.0))
    currents = _currents_for()
    center, theta = predict_pose(RIG, C0, TH0, currents, DT)
    contrary = (2 * C0 - center, 2 * TH0 - theta)
    verdicts = [monitor.update((C0, TH0), currents, DT, contrary) for _ in range(200)]
    first = next(i for i, v in enumerate(verdicts) if v.reverse)
    assert 0 < first < 200 and verdicts[first].total == 5.0
    assert verdicts[first - 1].total > -5.0 > verdicts[first - 1].total + verdicts[first].tick_llr
    assert monitor.reversals >= 1


def test_disabled_never_reverses_and_bad_settings_are_refused():
    monitor = PolarityMonitor(RIG, PolarityConfig(enabled=False))
    currents = _currents_for()
    center, theta = predict_pose(RIG, C0, TH0, currents, DT)
    assert not any(monitor.update((C0, TH0), currents, DT, (2 * C0 - center, 2 * TH0 - theta)).reverse for _ in range(500))
    assert not monitor.start_reversed(C0, TH0, C0 - 11.75 * np.array([math.cos(TH0), math.sin(TH0)]), 11.75)
    with pytest.raises(ConfigError, match="threshold"):
        PolarityConfig(threshold=0.0)


def test_the_start_prior_picks_the_end_nearest_the_paths_start():
    monitor = PolarityMonitor(RIG)
    h = 11.75 * np.array([math.cos(TH0), math.sin(TH0)])
    assert not monitor.start_reversed(C0, TH0, C0 + h + 0.5, 11.75)
    assert monitor.start_reversed(C0, TH0, C0 - h, 11.75)


def test_a_pose_that_never_moves_under_moving_currents_is_unresponsive():
    monitor = PolarityMonitor(RIG, PolarityConfig(static_threshold=10.0))
    currents = _currents_for(v_mm_s=4.0, w_deg_s=30.0)
    verdicts = [monitor.update((C0, TH0), currents, DT, (C0, TH0)) for _ in range(300)]
    first = next(i for i, v in enumerate(verdicts) if v.unresponsive)
    assert 5 < first < 300 and not any(v.reverse for v in verdicts)
    # The needle that moves as predicted gives no such evidence, whichever end it has as the tip.
    moving = PolarityMonitor(RIG, PolarityConfig(static_threshold=10.0))
    center, theta = predict_pose(RIG, C0, TH0, currents, DT)
    assert all(moving.update((C0, TH0), currents, DT, (center, theta)).static_total == 0.0 for _ in range(300))
    assert not PolarityMonitor(RIG, PolarityConfig(static_threshold=None)).update((C0, TH0), currents, DT, (C0, TH0)).unresponsive


def test_a_network_failure_reaches_the_log_with_its_status_name_and_reason():
    from types import SimpleNamespace

    from magsuture.localize.result import Status as LocStatus
    from magsuture.servo.sensors import LocalizerSensor

    est = SimpleNamespace(detected=False, status=LocStatus.NO_CLUSTER, reason="12 mask pixels: 12 DBSCAN noise")
    localizer = SimpleNamespace(process=lambda image, index, t: SimpleNamespace(filtered=est))
    m = LocalizerSensor(localizer).measure(SimpleNamespace(image=np.zeros((4, 4, 3), np.uint8), index=0), 0.0)
    assert not m.ok and m.reason == "no_cluster: 12 mask pixels: 12 DBSCAN noise"
