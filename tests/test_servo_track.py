"""The loop's track: prediction from the pose acted on, the tip found at the start, turning and losing it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magsuture.control.controller import TipController, predict_pose
from magsuture.geometry import wrap_angle
from magsuture.localize.expectation import Expectation
from magsuture.rig import Rig
from magsuture.servo.endmotion import StuckEndCheck
from magsuture.servo.polarity import PolarityConfig, PolarityMonitor
from magsuture.servo.safety import SafetyConfig, SafetySupervisor, Status
from magsuture.servo.sensors import Measurement, missing
from magsuture.servo.track import Track
from magsuture.servo.views import judge_view

RIG = Rig()
HALF = RIG.needle_length_m * 1e3 / 2


def _track(**polarity) -> Track:
    controller = TipController(RIG)
    supervisor = SafetySupervisor(RIG, SafetyConfig())
    config = PolarityConfig(**polarity)
    return Track(RIG, supervisor, PolarityMonitor(RIG, config), config, controller, StuckEndCheck(2.0, 1.0, 0.3, 0.5), None)


def _verdict(track: Track, center, theta, t=0.0):
    return track.supervisor.assess(Measurement(np.asarray(center, float), float(theta), True), t, None)


def test_nothing_is_predicted_before_a_pose_was_acted_on_and_the_model_predicts_after():
    track = _track()
    assert track.predict(0.1) is None
    currents = TipController(RIG).allocate(np.zeros(2), 0.3, 2e-3, 0.0)
    verdict = _verdict(track, [0.0, 0.0], 0.3)
    track.remember(verdict, currents, 0.0)
    assert track.trusted_anchor == track.anchor
    prediction = track.predict(0.5)
    expected = predict_pose(RIG, np.zeros(2), 0.3, currents, 0.5)
    np.testing.assert_allclose(prediction.pose[0], expected[0])
    axis = np.array([math.cos(expected[1]), math.sin(expected[1])])
    assert prediction.slide_mm == pytest.approx(float(np.asarray(expected[0]) @ axis))
    assert prediction.slide_mm > 0  # pushed tip first


def test_the_end_nearer_the_paths_start_is_the_tip_and_turning_swaps_every_sense():
    track = _track()
    start = np.array([HALF + 5.0, 0.0])  # the path starts beyond the +x end
    verdict, measurement, note = track.check_start(_verdict(track, [0.0, 0.0], math.pi), Measurement(np.zeros(2), math.pi, True), start, HALF)
    assert note is not None and "turned by 180" in note
    assert verdict.theta == pytest.approx(0.0, abs=1e-12) and measurement.theta == pytest.approx(0.0, abs=1e-12)
    assert track.reversed
    # From now on the localizer's heading is the track's turned: where to look, and what it says.
    expect = track.in_localizer_sense(Expectation(np.zeros(2), 0.2, 5.0, 30.0))
    assert float(wrap_angle(expect.theta - 0.2)) == pytest.approx(math.pi) and expect.turned
    assert track.in_track_sense(Measurement(np.zeros(2), math.pi, True)).theta == pytest.approx(0.0, abs=1e-12)
    assert not track.in_track_sense(missing("nothing")).ok


def test_a_start_already_on_the_tip_is_left_alone_and_so_is_a_start_with_the_check_off():
    start = np.array([HALF + 5.0, 0.0])
    for track, theta in ((_track(), 0.0), (_track(enabled=False), math.pi)):
        verdict, _, note = track.check_start(_verdict(track, [0.0, 0.0], theta), Measurement(np.zeros(2), theta, True), start, HALF)
        assert note is None and not track.reversed and verdict.theta == pytest.approx(theta)


def test_a_pose_that_does_not_move_with_the_currents_stops_the_run():
    track = _track()
    currents = TipController(RIG).allocate(np.zeros(2), 0.0, 5e-3, 0.0)  # a firm push along +x
    for k in range(200):
        verdict = _verdict(track, [0.0, 0.0], 0.0, t=k / 30)
        verdict, _, _ = track.check_motion(verdict, Measurement(np.zeros(2), 0.0, True), k / 30)
        if verdict.stop is not None:
            break
        track.remember(verdict, currents, k / 30)
    assert verdict.stop is not None and verdict.stop.code == Status.LOCALIZATION_UNRESPONSIVE


def test_losing_the_track_forgets_the_anchor_and_a_partial_view_is_then_not_placed():
    track = _track()
    track.remember(_verdict(track, [0.0, 0.0], 0.0), np.zeros(4), 0.0)
    track.lose()
    assert track.anchor is None and track.trusted_anchor is None and track.predict(1.0) is None
    short = Measurement(np.zeros(2), 0.0, True, visible_mm=np.array([[-3.0, 0.0], [3.0, 0.0]]), basis="both")
    view = judge_view(short, 1.0, safety=SafetyConfig(), needle_mm=2 * HALF, occluders=[], acquirer=None, prediction=None,
                      stuck_ends=track.stuck_ends, track=track)
    assert view.partial and not view.measurement.ok and "no prediction" in view.measurement.reason
    assert not view.fixes_place


def test_a_partial_view_is_carried_by_the_prediction_only_as_far_as_the_limit():
    track = _track()
    currents = TipController(RIG).allocate(np.zeros(2), 0.0, 5e-3, 0.0)
    track.remember(_verdict(track, [0.0, 0.0], 0.0), currents, 0.0)
    safety = SafetyConfig()
    short = Measurement(np.zeros(2), 0.0, True, visible_mm=np.array([[-3.0, 0.0], [3.0, 0.0]]), basis="both")
    placed = []
    for k in range(1, 400):
        prediction = track.predict(k / 30)
        view = judge_view(short, k / 30, safety=safety, needle_mm=2 * HALF, occluders=[], acquirer=None, prediction=prediction,
                          stuck_ends=None, track=track)
        assert view.partial
        placed.append(view.measurement.ok)
        if not view.measurement.ok:
            break
    assert placed[0] and not placed[-1]
    assert track.blind_mm > safety.carry_limit_mm
    assert "along its axis" in view.measurement.reason
