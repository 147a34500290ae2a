"""The fixed-rate servo loop: source -> sensor -> supervisor -> controller -> driver -> log.

Before the path starts, the loop acquires the needle with the coils off
(:mod:`magsuture.servo.acquire`): it looks near the path's start pose only, and
the path's ``t = 0`` is the tick at which enough steady localizations were
found there (``ACQUIRING`` rows precede it in the log).

One tick at time ``t`` (seconds since the loop started):

1. ``source``:   ``frame = source.read(t)`` (the simulated camera first advances the plant to ``t``);
2. ``localize``: ``measurement = sensor.measure(frame, t)``, searched near the pose the dipole
   model predicts (``search_radius_mm``); the supervisor trusts it (turning a
   180-degree flip back), rejects a jump, or coasts on the dipole model's prediction from the
   last trusted pose; the polarity monitor compares the observed move with the one the
   currents should have caused and reverses the track when tip and tail are swapped, and the
   stillness check (:mod:`magsuture.servo.stillness`) stops a localized needle that does not
   slide as far as the currents certainly slide one (a look-alike). Before that the view is
   judged along its axis: an end at a known occluder (the tissue) is where the tissue hides the
   rest, so the view is placed from its other end (or, shorter than the needle by more than
   10 mm or with both ends at tissue, taken as a partial view); a view longer than the needle is
   placed from the end the prediction agrees with, a shorter one with an end where the
   prediction puts that end from that end; a view placed from an end that stays put while
   the model slides the needle toward it is a partial view (:mod:`magsuture.servo.endmotion`: the end
   is the edge of a film over the needle); any other partial view is placed from the
   prediction, for at most ``max_carry_mm`` of predicted travel along the axis since a trusted
   view fixed the needle's place (``max_coast_mm`` when that is None);
3. ``control``:  ``currents = controller.step(pose, reference(t), dt)``, then the tracking and
   command checks;
4. ``driver``:   ``set_currents`` and ``read_currents`` (each bounded by a timeout), the read-back check;
5. ``log``:      one ``/log`` row (``stage_ms[log]`` holds the previous row's write time, the
   only one known when a row is written).

In simulation the clock is simulated: ticks fall at exactly ``k / rate_hz`` and
run as fast as the computer allows (``realtime=True`` paces them at the wall
clock instead, as on a rig). A tick whose computation took longer than the
period is marked ``deadline_missed``; at the wall clock late ticks are skipped,
never bunched.

With ``recover_attempts`` (``msx servo --recover``) a stop for a lost localization
is a *hold* instead, that many times a run: the coils are zeroed at once, the
path's clock stands still, and the needle is acquired again with the coils off
near where the loop last put it (``HOLDING`` rows); then the path goes on from
where it stood, the model and the checks started afresh from the found pose.

Whatever ends the run (the path done, a safety stop, Ctrl-C, an exception) the
coils are commanded to zero, that command is the log's last row, and the
reason is an ``/events`` row; Ctrl-C and exceptions are re-raised afterwards.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import logging
import math
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from magsuture.control.controller import TipController, predict_pose
from magsuture.control.planning import start_pose
from magsuture.control.reference import Reference
from magsuture.errors import ConfigError, DeviceError, interruption_name
from magsuture.formats.path import SuturePath, write_path
from magsuture.formats.servo_log import ServoLogWriter
from magsuture.geometry import angle_difference
from magsuture.rig import Rig
from magsuture.localize.expectation import Expectation
from magsuture.servo.acquire import StartAcquisition
from magsuture.servo.drivers import GuardedDriver
from magsuture.servo.endmotion import StuckEndCheck
from magsuture.servo.polarity import PolarityConfig, PolarityMonitor
from magsuture.servo.safety import RECOVERABLE, STATUS_NAMES, SafetyConfig, SafetySupervisor, Status, Stop
from magsuture.servo.sensors import (contain_in_needle, distrust_occluded_end, is_partial_view, missing, place_from_agreeing_end,
                                     place_long_view)
from magsuture.servo.stillness import StillnessCheck

__all__ = ["STAGES", "LoopConfig", "ServoResult", "run_servo", "path_yaml_text", "rig_yaml_text"]

log = logging.getLogger(__name__)

STAGES = ("source", "localize", "control", "driver", "log")
"""Names of the ``stage_ms`` columns, in order."""


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop.

    Parameters
    ----------
    rate_hz : float
        Ticks per second.
    realtime : bool
        Pace ticks at the wall clock (always so on a rig; in simulation the
        default is simulated time, as fast as possible).
    max_seconds : float or None
        Stop after this long (loop time) even if the path is not done.
    settle_s : float
        Keep holding the last waypoint this long after the path ends.
    progress_interval_s : float
        Wall time between progress callbacks.
    """

    rate_hz: float = 30.0
    realtime: bool = False
    max_seconds: float | None = None
    settle_s: float = 2.0
    progress_interval_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ConfigError(f"--rate must be a positive number of Hz; got {self.rate_hz}")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ConfigError(f"--seconds must be positive; got {self.max_seconds}")
        if not self.settle_s >= 0:
            raise ConfigError(f"settle_s must be >= 0; got {self.settle_s}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class ServoResult:
    """How a run ended, with a few numbers for the summary line.

    Attributes
    ----------
    code : Status
        The stop's status code (``END_OF_PATH`` for a completed path).
    reason : str
    ticks : int
        Control ticks run (the zeroing row not counted).
    t_s : float
        Loop time at the stop.
    log_path : Path
    tip_rms_true_mm, tip_rms_measured_mm : float
        RMS of ``|tip - reference|`` over the ticks with a true (simulation) or
        trusted measured tip; NaN without any.
    deadline_misses : int
    zeroed : bool
        Whether the zeroing command was acknowledged by the driver.
    holds : int
        Holds the run took instead of a stop for a lost localization.
    held_s : float
        Loop time spent in them.
    """

    code: Status
    reason: str
    ticks: int
    t_s: float
    log_path: Path
    tip_rms_true_mm: float
    tip_rms_measured_mm: float
    deadline_misses: int
    zeroed: bool
    events: list[tuple[float, str]] = field(default_factory=list)
    holds: int = 0
    held_s: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the run ended normally (path done or time limit)."""
        return not self.code.is_fault


def path_yaml_text(path: SuturePath) -> str:
    """The text :func:`magsuture.formats.path.write_path` would write for ``path``."""
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "path.yaml"
        write_path(target, path)
        return target.read_text()


def rig_yaml_text(rig: Rig) -> str:
    """The rig's file body as YAML text (for the log's ``rig_yaml`` attribute)."""
    return yaml.safe_dump(rig.to_yaml_body(), sort_keys=False)


class _Clock:
    """Tick times: simulated (``k * period``) or the wall clock (``time.monotonic``)."""

    def __init__(self, period_s: float, realtime: bool) -> None:
        self.period = period_s
        self.realtime = realtime
        self.t0 = time.monotonic()

    def now(self, k: int) -> float:
        return time.monotonic() - self.t0 if self.realtime else k * self.period

    def next_tick(self, k: int) -> tuple[int, bool]:
        """Wait for the next tick after ``k``; return it and whether ticks were skipped."""
        if not self.realtime:
            return k + 1, False
        elapsed = time.monotonic() - self.t0
        nxt = k + 1
        skipped = False
        if elapsed > nxt * self.period:
            nxt = int(elapsed / self.period) + 1
            skipped = True
        delay = nxt * self.period - (time.monotonic() - self.t0)
        if delay > 0:
            time.sleep(delay)
        return nxt, skipped


def run_servo(
    path: SuturePath,
    rig: Rig,
    *,
    source: Any,
    sensor: Any,
    controller: TipController,
    driver: Any,
    log_path: Path | str,
    safety: SafetyConfig | None = None,
    loop: LoopConfig | None = None,
    polarity: PolarityConfig | None = None,
    attrs: Mapping[str, Any] | None = None,
    progress: Callable[[dict], None] | None = None,
    occluders_mm: list[np.ndarray] | None = None,
) -> ServoResult:
    """Run the closed loop until the path is done or something stops it; log every tick.

    Parameters
    ----------
    path : SuturePath
        The tip's reference (its ``t = 0`` is the loop's start).
    rig : Rig
        The controller's and supervisor's model of the hardware.
    source : object
        ``read(t_s)`` returning a frame (or None at the end); ``name``; ``close()``.
    sensor : PoseSensor
        ``measure(frame, t_s)`` returning a :class:`~magsuture.servo.sensors.Measurement`; ``name``.
    controller : TipController
    driver : CoilDriver
        Wrapped in a :class:`~magsuture.servo.drivers.GuardedDriver` (timeouts) unless it is one;
        a ``simulated`` driver in simulated time is called inline, without timeouts.
    log_path : path-like
        The ``servo.h5`` to write (replaced if it exists).
    safety : SafetyConfig
    loop : LoopConfig
    polarity : PolarityConfig
        The check of tip/tail identity from the needle's response (default on).
    attrs : mapping
        Extra or overriding root attributes of the log (``environment``, ``rig_yaml`` from the file...).
    occluders_mm : list of numpy.ndarray (P, 2) or None
        Where the needle may be hidden, dish mm (the tissue: on a rig the path's band): a
        view placed from an end that lies there is taken as a partial view.
    progress : callable or None
        Called about every ``progress_interval_s`` with a dict: ``t_s``, ``duration_s``,
        ``tip_error_mm``, ``tip_rms_mm``, ``rate_hz``, ``status``, ``ticks``.

    Returns
    -------
    ServoResult

    Raises
    ------
    KeyboardInterrupt, Exception
        Re-raised after the coils were zeroed and the log closed.
    """
    safety = safety or SafetyConfig()
    loop = loop or LoopConfig()
    polarity = polarity or PolarityConfig()
    n = rig.n_coils
    # A simulated amplifier in simulated time cannot hang, and a busy computer must not make it look hung.
    inline = bool(getattr(driver, "simulated", False)) and not loop.realtime
    guard = driver if isinstance(driver, GuardedDriver) else GuardedDriver(driver, safety.driver_timeout_s, inline=inline)
    supervisor = SafetySupervisor(rig, safety)
    monitor = PolarityMonitor(rig, polarity)
    stillness = (StillnessCheck(rig, safety.still_window_s, safety.still_min_predicted_mm, safety.still_max_fraction,
                                 safety.still_friction_margin)
                 if safety.still_window_s is not None else None)
    stuck_ends = (StuckEndCheck(safety.stuck_end_window_s, safety.stuck_end_min_predicted_mm, safety.stuck_end_max_fraction,
                                safety.stuck_end_hold_mm, wrong_way=safety.stuck_end_wrong_way)
                  if safety.stuck_end_window_s is not None else None)
    reference = Reference(path)
    half_mm = rig.needle_length_m * 1e3 / 2.0
    acquisition = StartAcquisition(safety, *start_pose(path, 2.0 * half_mm)) if int(safety.acquire_frames) > 0 else None
    measure = _measure_function(sensor)
    occluders = [np.asarray(p, dtype=float) for p in occluders_mm or []]
    gains = {
        "controller": controller.config.to_dict(),
        "current_limit_A": controller.current_limit_A,
        "slew_limit_A_per_s": controller.slew_limit_A_per_s,
        "safety": safety.to_dict(),
        "polarity": polarity.to_dict(),
        "loop": asdict(loop),
    }
    all_attrs: dict[str, Any] = {
        "rig": rig.name,
        "rig_yaml": rig_yaml_text(rig),
        "path_yaml": path_yaml_text(path),
        "gains": json.dumps(gains),
        "source": str(getattr(source, "name", type(source).__name__)),
        "driver": guard.name,
        "localizer": str(getattr(sensor, "name", type(sensor).__name__)),
        "rate_hz": float(loop.rate_hz),
        "realtime": bool(loop.realtime),
        "environment": "none",
    }
    all_attrs.update(dict(attrs or {}))
    writer = ServoLogWriter(log_path, stage_names=STAGES, status_names=STATUS_NAMES, attrs=all_attrs, n_coils=rig.n_coils)
    clock = _Clock(loop.period_s, loop.realtime)

    zeros = np.zeros(n)
    nan2 = np.full(2, np.nan)
    last = {"ref": nan2, "meas_tip": nan2, "true_tip": nan2, "meas_center": nan2, "theta_meas": np.nan, "theta_true": np.nan}
    stage_ms = np.zeros(len(STAGES), dtype=np.float32)
    events: list[tuple[float, str]] = []
    sums = {"true": 0.0, "n_true": 0, "meas": 0.0, "n_meas": 0}
    counters = {"ticks": 0, "misses": 0}
    holds = 0  # holds taken instead of a stop for a lost localization
    held_s = 0.0  # loop time spent in finished holds
    recovery: StartAcquisition | None = None  # while holding: the acquisition that looks for the needle again
    hold_t0 = 0.0  # when the current hold began
    unresponsive_holds = 0  # holds for a localization that did not move with the currents
    t = 0.0
    k = 0
    stop: Stop | None = None
    pending: BaseException | None = None
    stage = "startup"

    def event(code: Status, reason: str, at: float) -> None:
        events.append((at, reason))
        writer.event(t_s=at, tick=k, code=int(code), reason=reason)
        (log.warning if code.is_fault or code == Status.ZEROING_FAILED else log.info)("servo t=%.3f s: %s", at, reason)

    try:
        event(Status.STARTED, f"servo started: {len(reference.waypoints_mm)} waypoints, {reference.duration_s:.1f} s at {loop.rate_hz:g} Hz", 0.0)
        try:
            identity = guard.open()
            stop = supervisor.check_startup_readback(guard.read_currents())
            if stop is None:
                guard.enable()
                guard.set_currents(zeros)
                stop = supervisor.check_startup_readback(guard.read_currents())
        except DeviceError as exc:
            stop = Stop(Status.STARTUP_CHECK_FAILED, f"driver start-up check failed: {exc}")
        if stop is None:
            event(Status.DRIVER_READY, f"driver ready: {identity}", 0.0)
        controller.reset()
        clock = _Clock(loop.period_s, loop.realtime)
        pose_for_prediction: tuple[np.ndarray, float, np.ndarray, float] | None = None
        trusted_before: tuple[np.ndarray, float, np.ndarray, float] | None = None
        t_prev: float | None = None
        last_progress = time.monotonic()
        last_progress_ticks = 0
        end_t = reference.duration_s + loop.settle_s
        t_path0: float | None = None if acquisition is not None else 0.0
        # The localizer names the track's tail its tip (the start prior or the polarity monitor said so):
        # its frames are turned before anything else looks at them.
        track_reversed = False
        along_blind_mm = 0.0  # predicted travel along the axis since a view that fixed the needle's place on it
        while stop is None:
            t = clock.now(k)
            tick_start = time.perf_counter()
            stage = "source"
            try:
                frame = source.read(t)
            except DeviceError as exc:
                stop = Stop(Status.SOURCE_ENDED, f"frame source failed: {exc}")
                break
            if frame is None:
                stop = Stop(Status.SOURCE_ENDED, "the frame source ended")
                break
            t1 = time.perf_counter()
            stage = "localize"
            predicted = None
            slide_mm = 0.0  # the model's slide along the predicted axis since the pose it predicts from (signed)
            if pose_for_prediction is not None:
                c0, th0, i0, tp = pose_for_prediction
                predicted = predict_pose(rig, c0, th0, i0, t - tp)
                axis = np.array([math.cos(float(predicted[1])), math.sin(float(predicted[1]))])
                slide_mm = float((np.asarray(predicted[0]) - c0) @ axis)
            # At the start, and in a hold, the needle is looked for with the coils off near where it should lie.
            acquirer = acquisition if t_path0 is None else recovery
            expect = None
            if acquirer is not None:
                expect = acquirer.expectation
            elif predicted is not None and safety.search_radius_mm is not None:
                # Lines at twice the jump limit to the predicted axis are looked past (a crossing look-alike).
                expect = Expectation(np.asarray(predicted[0], dtype=float), float(predicted[1]), safety.search_radius_mm,
                                     min(90.0, 2.0 * safety.max_jump_deg))
            if track_reversed and expect is not None:
                # The localizer's heading is the loop's turned by 180 deg: tell it where to look in its own sense
                # (a needle found in the frame itself takes the expectation's sense).
                expect = replace(expect, theta=float(expect.theta) + math.pi, turned=True)
            measurement = measure(frame, t, expect)
            if track_reversed:
                measurement = measurement.reversed()
            slack = safety.partial_view_slack_mm
            prior = acquirer.start_center_mm if acquirer is not None else (None if predicted is None else predicted[0])
            if occluders and safety.occluder_tolerance_mm is not None and slack is not None:
                # An unconfirmed end further off the prediction than a jump may go fixes nothing (a mask
                # that stopped short of a hidden tail): a partial view, not a jump that may start a re-seed.
                demoted = distrust_occluded_end(measurement, occluders, 2.0 * half_mm, tolerance_mm=safety.occluder_tolerance_mm,
                                                prior_center_mm=prior, max_unconfirmed_off_mm=safety.max_jump_mm)
                if demoted is not measurement:
                    # Hidden at the tissue: more than a mask's shortfall missing, the place along the axis is unknown.
                    measurement, slack = demoted, min(slack, safety.occluder_tolerance_mm)
            if slack is not None and prior is not None:
                # Longer than the needle: something in line with one end; the end where the prior puts one is the needle's.
                measurement = place_long_view(measurement, prior, 2.0 * half_mm)
                if safety.end_match_mm is not None:
                    # Shorter: an end where the prior puts one is that end (the tail of a needle whose tip fades).
                    measurement = place_from_agreeing_end(measurement, prior, 2.0 * half_mm, slack_mm=slack, tolerance_mm=safety.end_match_mm)
            if stuck_ends is not None:
                if predicted is None or acquirer is not None:
                    stuck_ends.reset()
                else:
                    stuck_ends.advance(slide_mm)
                    judged, found = stuck_ends.judge(t, measurement, predicted[0], float(predicted[1]))
                    if judged is not measurement:
                        # The view's end is an edge over the needle: only the visible part is known to be needle.
                        measurement, slack = judged, (None if slack is None else 0.0)
                    if found is not None:
                        event(Status.END_HELD, found, t)
            partial = slack is not None and is_partial_view(measurement, 2.0 * half_mm, slack_mm=slack)
            if partial:
                if acquirer is not None and acquirer.recovering is not None:
                    # In a hold the prior is the estimate the loop lost the needle with: a view placed from it
                    # would find the needle again where the estimate already was (held-out D seed 6 at 26 s).
                    measurement = missing("only part of the needle seen: in a hold its place along the axis is unknown")
                elif acquirer is not None:
                    # At the start the prior is where the needle physically lies (coils off, placed there).
                    measurement = contain_in_needle(measurement, acquirer.start_center_mm, 2.0 * half_mm, slack_mm=slack)
                elif predicted is not None:
                    # While tracking the prior is the model's prediction, and a view placed from it cannot
                    # contradict it along the axis: the model may carry it only max_carry_mm.
                    along_blind_mm += abs(slide_mm)
                    carry = safety.carry_limit_mm
                    if carry is None or along_blind_mm <= carry:
                        measurement = contain_in_needle(measurement, predicted[0], 2.0 * half_mm, slack_mm=slack)
                    else:
                        measurement = missing(f"only part of the needle seen while the model moved it {along_blind_mm:.2f} mm "
                                              f"along its axis (limit {carry:g} mm): its place along the axis is unknown")
                else:
                    measurement = missing("only part of the needle seen, and no prediction to place it from")
            # A view that fixes the needle's place along its axis ends the partial-view carry, but
            # only once the supervisor trusts it (a wrong tip-placed scrap is a rejected jump).
            fixes_place = measurement.ok and not partial
            acquiring = False
            if acquirer is not None:
                step = acquirer.offer(measurement, t)
                if step.stop is not None:
                    stop = step.stop
                    break
                if step.done and t_path0 is None:
                    t_path0 = t
                    event(Status.NEEDLE_ACQUIRED, step.note, t)
                elif step.done:
                    # The path goes on from where it stood; nothing judged before the hold carries over.
                    if abs(float(angle_difference(measurement.theta, acquirer.start_theta))) > math.pi / 2:
                        # The coils were off: the tip is where the track had it, whichever end the frame names so.
                        measurement = measurement.reversed()
                    t_path0 += t - hold_t0
                    held_s += t - hold_t0
                    recovery = None
                    supervisor.restart()
                    along_blind_mm = 0.0
                    if stillness:
                        stillness.reset()
                    event(Status.NEEDLE_REACQUIRED, f"{step.note}; the path goes on", t)
                else:
                    acquiring = True
            verdict = supervisor.assess(measurement, t, predicted, anchored=fixes_place) if not acquiring else None
            if verdict is not None and verdict.trusted and fixes_place:
                along_blind_mm = 0.0
            for code, why in verdict.events if verdict is not None else ():
                event(code, why, t)
            if verdict is not None and pose_for_prediction is None and verdict.center_mm is not None and verdict.stop is None and not holds:
                if monitor.start_reversed(verdict.center_mm, float(verdict.theta), reference(0.0).position_mm, half_mm):
                    verdict = verdict.turned()
                    supervisor.turn_track()
                    if stuck_ends is not None:
                        stuck_ends.reset()
                    measurement = measurement.reversed()
                    track_reversed = not track_reversed
                    event(Status.POLARITY_REVERSED, "at start: the localizer's tail is nearer the path's start than its tip; "
                          "heading turned by 180 deg (the path starts at the tip)", t)
            still_stop = None
            if stillness and verdict is not None and verdict.stop is None and verdict.center_mm is not None:
                # Every tick adds the motion its currents cause; only trusted ones are judged.
                seen = (verdict.center_mm, float(verdict.theta)) if verdict.trusted else None
                still_stop = stillness.update(t, pose_for_prediction, seen)
            if verdict is not None and trusted_before is not None and verdict.stop is None and verdict.trusted:
                # Only between two trusted ticks: a coasted pose is the model's own guess.
                c0, th0, i0, tp = trusted_before
                evidence = monitor.update((c0, th0), i0, t - tp, (verdict.center_mm, float(verdict.theta)))
                if still_stop is not None:
                    verdict = replace(verdict, stop=still_stop)
                elif evidence.unresponsive:
                    verdict = replace(verdict, stop=Stop(
                        Status.LOCALIZATION_UNRESPONSIVE,
                        f"the localized pose does not move with the currents (evidence {evidence.static_total:.0f} >= "
                        f"{polarity.static_threshold:g}): the localizer follows something that is not the needle"))
                elif evidence.reverse:
                    verdict = verdict.turned()
                    supervisor.turn_track()
                    if stuck_ends is not None:
                        stuck_ends.reset()
                    measurement = measurement.reversed()
                    track_reversed = not track_reversed
                    # The old integral was built on the wrong end; keep the slew state (no current step).
                    controller.reset(controller.last_currents_A)
                    if stillness:
                        stillness.update(t, None, (verdict.center_mm, float(verdict.theta)))
                    event(Status.POLARITY_REVERSED,
                          f"tip and tail swapped: the needle moved against the currents' prediction "
                          f"(evidence {-polarity.threshold:g} reached); heading turned by 180 deg", t)
            elif still_stop is not None:
                verdict = replace(verdict, stop=still_stop)
            if (verdict is not None and verdict.stop is not None and verdict.stop.code in RECOVERABLE
                    and holds < int(safety.recover_attempts) and (predicted is not None or pose_for_prediction is not None)):
                # Hold instead of stopping: coils off now, the needle looked for again where the loop last put it.
                holds += 1
                lost_at = predicted if predicted is not None else (pose_for_prediction[0], pose_for_prediction[1])
                # A localization that did not move with the currents followed a look-alike, or the needle held
                # by something the model does not know (the tissue: held-out C seed 4 at 103 s). With the coils
                # off both are steady; the first such hold may take the view again, a later one does not.
                unresponsive = verdict.stop.code == Status.LOCALIZATION_UNRESPONSIVE
                look_alike = verdict.center_mm if unresponsive and unresponsive_holds and verdict.center_mm is not None else None
                unresponsive_holds += int(unresponsive)
                recovery = StartAcquisition(safety, np.asarray(lost_at[0], dtype=float), float(lost_at[1]), recovering=verdict.stop,
                                            avoid_center_mm=look_alike, avoid_mm=safety.still_min_predicted_mm)
                hold_t0 = t
                c = recovery.start_center_mm
                event(Status.HOLD_STARTED, (
                    f"hold {holds} of {int(safety.recover_attempts)} instead of a stop ({verdict.stop.reason}): coils zeroed, "
                    f"the path's clock stopped, the needle looked for within {safety.recover_radius_mm:g} mm of "
                    f"({c[0]:.1f}, {c[1]:.1f}) mm"), t)
                pose_for_prediction, trusted_before, verdict, acquiring = None, None, None, True
                controller.reset()
                monitor.restart()
                if stuck_ends is not None:
                    stuck_ends.reset()
            path_t = 0.0 if t_path0 is None else (hold_t0 if recovery is not None else t) - t_path0
            ref = reference(path_t)
            last["ref"] = ref.position_mm
            true_center = getattr(frame, "true_center_mm", None)
            if true_center is not None:
                th_true = float(frame.true_theta)
                last["true_tip"] = np.asarray(true_center) + half_mm * np.array([math.cos(th_true), math.sin(th_true)])
                last["theta_true"] = th_true
            # Logged in the track's polarity: a frame that named the other end the tip is logged turned.
            shown = measurement.reversed() if verdict is not None and verdict.status == Status.FLIPPED else measurement
            if shown.ok:
                last["meas_center"] = np.asarray(shown.center_mm, dtype=float)
                last["meas_tip"] = shown.tip_mm(2 * half_mm)
                last["theta_meas"] = float(shown.theta)
            else:
                last["meas_center"], last["meas_tip"], last["theta_meas"] = nan2, nan2, np.nan
            t2 = time.perf_counter()
            if verdict is not None and verdict.stop is not None:
                stop = verdict.stop
                break
            stage = "control"
            if verdict is None:
                status = Status.ACQUIRING if recovery is None else Status.HOLDING
                currents = zeros  # the coils stay off until the needle is found (at the start, or again in a hold)
            elif verdict.center_mm is None:
                status = verdict.status
                currents = zeros  # nothing trusted yet: hold still until the first localization
            else:
                status = verdict.status
                dt = loop.period_s if t_prev is None else t - t_prev
                out = controller.step(verdict.center_mm, verdict.theta, ref, dt)
                currents = out.currents_A
                stop = supervisor.check_tracking(float(np.linalg.norm(out.tip_error_mm))) or supervisor.check_command(currents)
                if stop is not None:
                    break
                if status == Status.OK and out.saturated:
                    status = Status.SATURATED
            t3 = time.perf_counter()
            stage = "driver"
            try:
                guard.set_currents(currents)
                read = guard.read_currents()
            except DeviceError as exc:
                stop = Stop(Status.DRIVER_ERROR, f"driver failed: {exc}")
                break
            readback_stop = supervisor.check_readback(currents, read)
            t4 = time.perf_counter()
            stage = "log"
            if verdict is not None and verdict.center_mm is not None:
                pose_for_prediction = (verdict.center_mm, float(verdict.theta), currents.copy(), t)
            trusted_before = pose_for_prediction if verdict is not None and verdict.trusted else None
            elapsed = t4 - tick_start
            missed = elapsed > loop.period_s or (loop.realtime and clock.now(k) - k * loop.period_s > loop.period_s)
            stage_ms[:4] = np.array([t1 - tick_start, t2 - t1, t3 - t2, t4 - t3], dtype=np.float32) * 1e3
            writer.tick(
                tick=k, t_s=t, tip_ref_mm=ref.position_mm, tip_measured_mm=last["meas_tip"], tip_true_mm=last["true_tip"],
                center_measured_mm=last["meas_center"], theta_measured=last["theta_meas"], theta_true=last["theta_true"],
                currents_cmd_A=currents, currents_read_A=np.full(n, np.nan) if read is None else read,
                status=int(status), deadline_missed=bool(missed), stage_ms=stage_ms.copy(),
            )
            stage_ms[4] = (time.perf_counter() - t4) * 1e3
            counters["ticks"] += 1
            counters["misses"] += int(missed)
            if not acquiring and np.all(np.isfinite(last["true_tip"])):
                sums["true"] += float(np.sum((last["true_tip"] - ref.position_mm) ** 2))
                sums["n_true"] += 1
            if verdict is not None and verdict.trusted:
                tip_trusted = controller.tip_of(verdict.center_mm, verdict.theta)
                sums["meas"] += float(np.sum((tip_trusted - ref.position_mm) ** 2))
                sums["n_meas"] += 1
            if readback_stop is not None:
                stop = readback_stop
                break
            if progress is not None and time.monotonic() - last_progress >= loop.progress_interval_s:
                now = time.monotonic()
                err_tip = last["true_tip"] if np.all(np.isfinite(last["true_tip"])) else last["meas_tip"]
                key, nkey = ("true", "n_true") if sums["n_true"] else ("meas", "n_meas")
                progress({
                    "t_s": t, "duration_s": end_t + (t_path0 or 0.0), "ticks": counters["ticks"], "status": STATUS_NAMES[int(status)],
                    "tip_error_mm": float(np.linalg.norm(err_tip - ref.position_mm)),
                    "tip_rms_mm": math.sqrt(sums[key] / sums[nkey]) if sums[nkey] else float("nan"),
                    "rate_hz": (counters["ticks"] - last_progress_ticks) / (now - last_progress),
                })
                last_progress, last_progress_ticks = now, counters["ticks"]
            t_prev = t
            if t_path0 is not None and recovery is None and t - t_path0 >= end_t:
                stop = Stop(Status.END_OF_PATH, f"path done at t = {t:.2f} s (path started at {t_path0:.2f} s)")
                break
            if loop.max_seconds is not None and t >= loop.max_seconds:
                stop = Stop(Status.TIME_LIMIT, f"time limit of {loop.max_seconds:g} s reached")
                break
            k, _ = clock.next_tick(k)
    except KeyboardInterrupt as exc:  # Ctrl-C, or any stop signal the CLI turned into one (errors.Interrupted)
        name = interruption_name(exc)
        stop = Stop(Status.INTERRUPTED, f"interrupted by {name}{' (Ctrl-C)' if name == 'SIGINT' else ''} during {stage}")
        pending = exc
    except Exception as exc:  # noqa: BLE001 - any failure must still zero the coils
        stop = Stop(Status.EXCEPTION, f"{type(exc).__name__} during {stage}: {exc}")
        pending = exc
    finally:
        if stop is None:  # e.g. SystemExit or GeneratorExit
            stop = Stop(Status.EXCEPTION, f"loop left during {stage}")
        with _stop_signals_deferred():
            zeroed = _shutdown(guard, writer, stop, k, clock.now(k) if loop.realtime else t, last, event, safety)
        try:
            source.close()
        except Exception:  # noqa: BLE001 - closing a source must not mask the stop
            log.exception("closing the frame source failed")
    if pending is not None:
        raise pending
    return ServoResult(
        code=stop.code,
        reason=stop.reason,
        ticks=counters["ticks"],
        t_s=t,
        log_path=Path(log_path),
        tip_rms_true_mm=math.sqrt(sums["true"] / sums["n_true"]) if sums["n_true"] else float("nan"),
        tip_rms_measured_mm=math.sqrt(sums["meas"] / sums["n_meas"]) if sums["n_meas"] else float("nan"),
        deadline_misses=counters["misses"],
        zeroed=zeroed,
        events=events,
        holds=holds,
        held_s=held_s + (t - hold_t0 if recovery is not None else 0.0),
    )


def _measure_function(sensor: Any) -> Callable[[Any, float, Expectation | None], Any]:
    """``measure(frame, t, expect)`` for ``sensor``, whether or not its ``measure`` takes ``expect``."""
    try:
        takes_expect = "expect" in inspect.signature(sensor.measure).parameters
    except (TypeError, ValueError):  # a builtin or C-implemented sensor
        takes_expect = False
    if takes_expect:
        return lambda frame, t, expect: sensor.measure(frame, t, expect=expect)
    return lambda frame, t, expect: sensor.measure(frame, t)


@contextlib.contextmanager
def _stop_signals_deferred():
    """Hold back stop signals (a second Ctrl-C, a SIGTERM after a SIGHUP) while the coils are zeroed and logged.

    A signal that arrives meanwhile is delivered when the block ends, after the
    zeroing row and the stop event are written and the log is closed.
    """
    import signal
    import threading

    names = ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
    signums = {getattr(signal, n) for n in names if hasattr(signal, n)}
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, signums)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _shutdown(
    guard: GuardedDriver,
    writer: ServoLogWriter,
    stop: Stop,
    k: int,
    t: float,
    last: dict,
    event: Callable[[Status, str, float], None],
    safety: SafetyConfig,
) -> bool:
    """Zero the coils, log the zeroing row and the stop, disable and close the driver and the log."""
    n = guard.n_coils
    zeros = np.zeros(n)
    read = None
    failure = None
    try:
        guard.set_currents(zeros, timeout_s=safety.zero_timeout_s)
        try:
            read = guard.read_currents(timeout_s=safety.driver_timeout_s)
        except DeviceError:
            read = None
    except (DeviceError, KeyboardInterrupt) as exc:
        failure = exc
    try:
        writer.tick(
            tick=k, t_s=t, tip_ref_mm=last["ref"], tip_measured_mm=last["meas_tip"], tip_true_mm=last["true_tip"],
            center_measured_mm=last["meas_center"], theta_measured=last["theta_meas"], theta_true=last["theta_true"],
            currents_cmd_A=zeros, currents_read_A=np.full(n, np.nan) if read is None else read,
            status=int(stop.code), deadline_missed=False, stage_ms=np.zeros(len(STAGES), dtype=np.float32),
        )
        event(stop.code, stop.reason, t)
        if failure is not None:
            event(Status.ZEROING_FAILED, f"the zeroing command was not confirmed: {failure}", t)
        for method in ("disable", "close"):
            try:
                getattr(guard, method)(timeout_s=safety.driver_timeout_s)
            except (DeviceError, KeyboardInterrupt) as exc:
                if failure is None:
                    event(Status.ZEROING_FAILED, f"driver {method} failed after zeroing: {exc}", t)
    finally:
        writer.close()
    return failure is None
