"""The loop's track of the needle: the pose the model predicts from, which end is the tip, what it trusts.

Between two ticks the loop believes three things about the needle, and :class:`Track`
holds them: the last pose it acted on (the dipole model predicts the next one from it and
the currents sent), which end the localizer's "tip" really is (``reversed``: the track's
tip is the localizer's tail), and how far partial views have been carried along the axis
by the model alone since a view fixed the needle's place (``blind_mm``).

Polarity is owned here, because turning the track touches everything that remembers an
end: the supervisor's poses, the stuck-end check's ends, the controller's integral and the
stillness window (``docs/design.md``, "Physics": a swapped tip makes the loop run away).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from magsuture.control.controller import TipController, predict_pose
from magsuture.localize.expectation import Expectation
from magsuture.rig import Rig
from magsuture.servo.endmotion import StuckEndCheck
from magsuture.servo.polarity import PolarityConfig, PolarityMonitor
from magsuture.servo.safety import Assessment, SafetySupervisor, Status, Stop
from magsuture.servo.sensors import Measurement
from magsuture.servo.stillness import StillnessCheck

__all__ = ["Anchor", "Prediction", "Track"]


class Anchor(NamedTuple):
    """A pose the loop acted on: the model predicts the needle from it and the currents sent then."""

    center_mm: np.ndarray
    theta: float
    currents_A: np.ndarray
    t_s: float


class Prediction(NamedTuple):
    """The dipole model's pose now, from the anchor, and its slide along the axis since (signed, mm)."""

    pose: tuple[np.ndarray, float]
    slide_mm: float


class Track:
    """What the loop believes about the needle between ticks, and the checks that turn or drop it.

    Parameters
    ----------
    rig : Rig
    supervisor : SafetySupervisor
    monitor : PolarityMonitor
    polarity : PolarityConfig
    controller : TipController
    stuck_ends : StuckEndCheck or None
    stillness : StillnessCheck or None
    """

    def __init__(self, rig: Rig, supervisor: SafetySupervisor, monitor: PolarityMonitor, polarity: PolarityConfig,
                 controller: TipController, stuck_ends: StuckEndCheck | None, stillness: StillnessCheck | None) -> None:
        self.rig = rig
        self.supervisor = supervisor
        self.monitor = monitor
        self.polarity = polarity
        self.controller = controller
        self.stuck_ends = stuck_ends
        self.stillness = stillness
        self.reversed = False
        """The localizer names the track's tail its tip: its frames are turned before anything looks at them."""
        self.anchor: Anchor | None = None
        """The pose the model predicts from (None before the first pose, and in a hold)."""
        self.trusted_anchor: Anchor | None = None
        """The anchor when it was a trusted measurement (the polarity monitor compares two of them)."""
        self.blind_mm = 0.0
        """Predicted travel along the axis since a view that fixed the needle's place on it."""

    def predict(self, t_s: float) -> Prediction | None:
        """The model's pose at ``t_s`` from the anchor and its currents (None without an anchor)."""
        if self.anchor is None:
            return None
        c0, th0, i0, tp = self.anchor
        pose = predict_pose(self.rig, c0, th0, i0, t_s - tp)
        axis = np.array([math.cos(float(pose[1])), math.sin(float(pose[1]))])
        return Prediction(pose, float((np.asarray(pose[0]) - c0) @ axis))

    def in_localizer_sense(self, expect: Expectation | None) -> Expectation | None:
        """Where to look, in the localizer's own sense (its heading is the track's turned when ``reversed``).

        A needle found in the frame itself takes the expectation's sense.
        """
        if self.reversed and expect is not None:
            return replace(expect, theta=float(expect.theta) + math.pi, turned=True)
        return expect

    def in_track_sense(self, measurement: Measurement) -> Measurement:
        """The localizer's measurement with the track's tip."""
        return measurement.reversed() if self.reversed else measurement

    def _turn(self, verdict: Assessment, measurement: Measurement) -> tuple[Assessment, Measurement]:
        """Swap tip and tail: the verdict, the measurement and everything that remembers an end."""
        verdict = verdict.turned()
        self.supervisor.turn_track()
        if self.stuck_ends is not None:
            self.stuck_ends.reset()
        self.reversed = not self.reversed
        return verdict, measurement.reversed()

    def check_start(self, verdict: Assessment, measurement: Measurement, path_start_mm: np.ndarray,
                    half_mm: float) -> tuple[Assessment, Measurement, str | None]:
        """The first pose of a run: the end nearer the path's start is the tip (the path starts at the tip).

        Returns the verdict and measurement, turned if need be, and the event's text when turned.
        """
        if not self.monitor.start_reversed(verdict.center_mm, float(verdict.theta), path_start_mm, half_mm):
            return verdict, measurement, None
        verdict, measurement = self._turn(verdict, measurement)
        return verdict, measurement, ("at start: the localizer's tail is nearer the path's start than its tip; "
                                      "heading turned by 180 deg (the path starts at the tip)")

    def check_motion(self, verdict: Assessment, measurement: Measurement, t_s: float) -> tuple[Assessment, Measurement, str | None]:
        """Judge this tick's pose by how the needle moved under the currents since the anchor.

        The stillness check (a needle that does not slide as the currents certainly slide
        one) and, between two trusted ticks, the polarity monitor: a pose that does not move
        with the currents stops the run, one that moves against them turns the track.
        Returns the verdict (with a stop, or turned), the measurement and a polarity event's text.
        """
        still_stop = None
        if self.stillness and verdict.stop is None and verdict.center_mm is not None:
            # Every tick adds the motion its currents cause; only trusted ones are judged.
            seen = (verdict.center_mm, float(verdict.theta)) if verdict.trusted else None
            still_stop = self.stillness.update(t_s, self.anchor, seen)
        if self.trusted_anchor is None or verdict.stop is not None or not verdict.trusted:
            if still_stop is not None:
                verdict = replace(verdict, stop=still_stop)
            return verdict, measurement, None
        # Only between two trusted ticks: a coasted pose is the model's own guess.
        c0, th0, i0, tp = self.trusted_anchor
        evidence = self.monitor.update((c0, th0), i0, t_s - tp, (verdict.center_mm, float(verdict.theta)))
        if still_stop is not None:
            return replace(verdict, stop=still_stop), measurement, None
        if evidence.unresponsive:
            return replace(verdict, stop=Stop(
                Status.LOCALIZATION_UNRESPONSIVE,
                f"the localized pose does not move with the currents (evidence {evidence.static_total:.0f} >= "
                f"{self.polarity.static_threshold:g}): the localizer follows something that is not the needle")), measurement, None
        if not evidence.reverse:
            return verdict, measurement, None
        verdict, measurement = self._turn(verdict, measurement)
        # The old integral was built on the wrong end; keep the slew state (no current step).
        self.controller.reset(self.controller.last_currents_A)
        if self.stillness:
            self.stillness.update(t_s, None, (verdict.center_mm, float(verdict.theta)))
        return verdict, measurement, (f"tip and tail swapped: the needle moved against the currents' prediction "
                                      f"(evidence {-self.polarity.threshold:g} reached); heading turned by 180 deg")

    def remember(self, verdict: Assessment | None, currents_A: np.ndarray, t_s: float) -> None:
        """After the tick's currents went out: the pose acted on is the next prediction's anchor."""
        if verdict is not None and verdict.center_mm is not None:
            self.anchor = Anchor(verdict.center_mm, float(verdict.theta), currents_A.copy(), t_s)
        self.trusted_anchor = self.anchor if verdict is not None and verdict.trusted else None

    def lose(self) -> None:
        """A hold begins: nothing to predict from, the controller, the polarity evidence and the ends forgotten."""
        self.anchor = None
        self.trusted_anchor = None
        self.controller.reset()
        self.monitor.restart()
        if self.stuck_ends is not None:
            self.stuck_ends.reset()

    def regain(self) -> None:
        """The needle was acquired again after a hold: the checks start afresh from the found pose."""
        self.supervisor.restart()
        self.blind_mm = 0.0
        if self.stillness:
            self.stillness.reset()
