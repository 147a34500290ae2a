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
import enum
import inspect
import json
import logging
import math
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from magsuture.control.controller import TipController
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
from magsuture.servo.safety import RECOVERABLE, STATUS_NAMES, Assessment, SafetyConfig, SafetySupervisor, Status, Stop
from magsuture.servo.sensors import Measurement
from magsuture.servo.stillness import StillnessCheck
from magsuture.servo.track import Track
from magsuture.servo.views import judge_view

__all__ = ["STAGES", "LoopConfig", "Phase", "ServoResult", "run_servo", "path_yaml_text", "rig_yaml_text"]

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
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ConfigError(f"loop: rate_hz must be a number of Hz in (0, 1000] (no camera gives more frames); got {self.rate_hz}")
        if self.max_seconds is not None and not (math.isfinite(self.max_seconds) and self.max_seconds > 0):
            raise ConfigError(f"loop: max_seconds must be positive; got {self.max_seconds}")
        if not (math.isfinite(self.progress_interval_s) and self.progress_interval_s > 0):
            raise ConfigError(f"loop: progress_interval_s must be positive; got {self.progress_interval_s}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ConfigError(f"loop: settle_s must be >= 0; got {self.settle_s}")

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


class Phase(enum.Enum):
    """Where a run stands: ``ACQUIRE -> TRACK <-> HOLD``, and from any of them ``STOP``.

    ACQUIRE
        Before the path's clock starts: the coils off, the needle looked for near the path's
        start pose (skipped when ``acquire_frames`` is 0).
    TRACK
        The path's clock runs; each trusted pose drives the controller.
    HOLD
        The localization was lost: the coils off, the path's clock stopped, the needle looked
        for again near where the loop last put it (``recover_attempts`` times a run at most).
    STOP
        The coils are being zeroed; the reason is the log's last event.
    """

    ACQUIRE = "acquire"
    TRACK = "track"
    HOLD = "hold"
    STOP = "stop"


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
    run = _Run(path, rig, source=source, sensor=sensor, controller=controller, driver=driver, log_path=log_path,
               safety=safety or SafetyConfig(), loop=loop or LoopConfig(), polarity=polarity or PolarityConfig(),
               attrs=attrs, progress=progress, occluders_mm=occluders_mm)
    return run.execute()


class _Run:
    """One run of the loop: its parts, its phase, and what it has logged so far (see :func:`run_servo`)."""

    def __init__(self, path: SuturePath, rig: Rig, *, source: Any, sensor: Any, controller: TipController, driver: Any,
                 log_path: Path | str, safety: SafetyConfig, loop: LoopConfig, polarity: PolarityConfig,
                 attrs: Mapping[str, Any] | None, progress: Callable[[dict], None] | None,
                 occluders_mm: list[np.ndarray] | None) -> None:
        self.rig, self.source, self.controller = rig, source, controller
        self.safety, self.loop, self.polarity, self.progress = safety, loop, polarity, progress
        self.log_path = Path(log_path)
        # A simulated amplifier in simulated time cannot hang, and a busy computer must not make it look hung.
        inline = bool(getattr(driver, "simulated", False)) and not loop.realtime
        self.guard = driver if isinstance(driver, GuardedDriver) else GuardedDriver(driver, safety.driver_timeout_s, inline=inline)
        self.supervisor = SafetySupervisor(rig, safety)
        stillness = (StillnessCheck(rig, safety.still_window_s, safety.still_min_predicted_mm, safety.still_max_fraction,
                                    safety.still_friction_margin)
                     if safety.still_window_s is not None else None)
        self.stuck_ends = (StuckEndCheck(safety.stuck_end_window_s, safety.stuck_end_min_predicted_mm, safety.stuck_end_max_fraction,
                                         safety.stuck_end_hold_mm, wrong_way=safety.stuck_end_wrong_way)
                           if safety.stuck_end_window_s is not None else None)
        self.track = Track(rig, self.supervisor, PolarityMonitor(rig, polarity), polarity, controller, self.stuck_ends, stillness)
        self.reference = Reference(path)
        self.half_mm = rig.needle_length_m * 1e3 / 2.0
        self.acquisition = StartAcquisition(safety, *start_pose(path, 2.0 * self.half_mm)) if int(safety.acquire_frames) > 0 else None
        self.measure = _measure_function(sensor)
        self.occluders = [np.asarray(p, dtype=float) for p in occluders_mm or []]
        self.writer = ServoLogWriter(log_path, stage_names=STAGES, status_names=STATUS_NAMES, n_coils=rig.n_coils,
                                     attrs=_log_attrs(path, rig, source, sensor, controller, self.guard, safety, loop, polarity, attrs))
        self.clock = _Clock(loop.period_s, loop.realtime)
        n = rig.n_coils
        self.zeros = np.zeros(n)
        nan2 = np.full(2, np.nan)
        self.last = {"ref": nan2, "meas_tip": nan2, "true_tip": nan2, "meas_center": nan2, "theta_meas": np.nan, "theta_true": np.nan}
        self.stage_ms = np.zeros(len(STAGES), dtype=np.float32)
        self.events: list[tuple[float, str]] = []
        self.sums = {"true": 0.0, "n_true": 0, "meas": 0.0, "n_meas": 0}
        self.counters = {"ticks": 0, "misses": 0}
        self.stopping = False  # the run has ended: the coils are being zeroed
        self.holds = 0  # holds taken instead of a stop for a lost localization
        self.held_s = 0.0  # loop time spent in finished holds
        self.recovery: StartAcquisition | None = None  # while holding: the acquisition that looks for the needle again
        self.hold_t0 = 0.0  # when the current hold began
        self.unresponsive_holds = 0  # holds for a localization that did not move with the currents
        self.t_path0: float | None = None if self.acquisition is not None else 0.0
        self.t_prev: float | None = None
        self.t = 0.0
        self.k = 0
        self.stage = "startup"

    @property
    def phase(self) -> Phase:
        """Where the run stands: before the path's clock starts, in a hold, tracking, or stopping."""
        if self.stopping:
            return Phase.STOP
        if self.t_path0 is None:
            return Phase.ACQUIRE
        return Phase.HOLD if self.recovery is not None else Phase.TRACK

    def event(self, code: Status, reason: str, at: float) -> None:
        self.events.append((at, reason))
        self.writer.event(t_s=at, tick=self.k, code=int(code), reason=reason)
        (log.warning if code.is_fault or code == Status.ZEROING_FAILED else log.info)("servo t=%.3f s: %s", at, reason)

    def execute(self) -> ServoResult:
        """Start the driver, tick until a stop, then zero the coils and close everything, whatever happened."""
        stop: Stop | None = None
        pending: BaseException | None = None
        try:
            self.event(Status.STARTED, f"servo started: {len(self.reference.waypoints_mm)} waypoints, "
                                       f"{self.reference.duration_s:.1f} s at {self.loop.rate_hz:g} Hz", 0.0)
            stop = self._start_driver()
            self.controller.reset()
            self.clock = _Clock(self.loop.period_s, self.loop.realtime)
            self.last_progress = time.monotonic()
            self.last_progress_ticks = 0
            self.end_t = self.reference.duration_s + self.loop.settle_s
            while stop is None:
                stop = self._tick()
                if stop is None:
                    self.k, _ = self.clock.next_tick(self.k)
        except KeyboardInterrupt as exc:  # Ctrl-C, or any stop signal the CLI turned into one (errors.Interrupted)
            name = interruption_name(exc)
            stop = Stop(Status.INTERRUPTED, f"interrupted by {name}{' (Ctrl-C)' if name == 'SIGINT' else ''} during {self.stage}")
            pending = exc
        except Exception as exc:  # noqa: BLE001 - any failure must still zero the coils
            stop = Stop(Status.EXCEPTION, f"{type(exc).__name__} during {self.stage}: {exc}")
            pending = exc
        finally:
            if stop is None:  # e.g. SystemExit or GeneratorExit
                stop = Stop(Status.EXCEPTION, f"loop left during {self.stage}")
            self.stopping = True
            with _stop_signals_deferred():
                at = self.clock.now(self.k) if self.loop.realtime else self.t
                zeroed = _shutdown(self.guard, self.writer, stop, self.k, at, self.last, self.event, self.safety)
            try:
                self.source.close()
            except Exception:  # noqa: BLE001 - closing a source must not mask the stop
                log.exception("closing the frame source failed")
        if pending is not None:
            raise pending
        return self._result(stop, zeroed)

    def _start_driver(self) -> Stop | None:
        """Open the driver and check that the coils read back zero before and after enabling it."""
        guard = self.guard
        try:
            identity = guard.open()
            stop = self.supervisor.check_startup_readback(guard.read_currents())
            if stop is None:
                guard.enable()
                guard.set_currents(self.zeros)
                stop = self.supervisor.check_startup_readback(guard.read_currents())
        except DeviceError as exc:
            stop = Stop(Status.STARTUP_CHECK_FAILED, f"driver start-up check failed: {exc}")
        if stop is None:
            self.event(Status.DRIVER_READY, f"driver ready: {identity}", 0.0)
        return stop

    def _tick(self) -> Stop | None:
        """One tick: source, localize, control, driver, log (module docstring). A stop ends the run."""
        t = self.t = self.clock.now(self.k)
        tick_start = time.perf_counter()
        self.stage = "source"
        try:
            frame = self.source.read(t)
        except DeviceError as exc:
            return Stop(Status.SOURCE_ENDED, f"frame source failed: {exc}")
        if frame is None:
            return Stop(Status.SOURCE_ENDED, "the frame source ended")
        t1 = time.perf_counter()
        self.stage = "localize"
        stop, verdict, measurement, acquiring = self._localize(frame, t)
        if stop is not None:
            return stop
        path_t = 0.0 if self.t_path0 is None else (self.hold_t0 if self.phase is Phase.HOLD else t) - self.t_path0
        ref = self.reference(path_t)
        self._note(frame, ref, verdict, measurement)
        t2 = time.perf_counter()
        if verdict is not None and verdict.stop is not None:
            return verdict.stop
        self.stage = "control"
        status, currents, stop = self._control(verdict, ref, t)
        if stop is not None:
            return stop
        t3 = time.perf_counter()
        self.stage = "driver"
        try:
            self.guard.set_currents(currents)
            read = self.guard.read_currents()
        except DeviceError as exc:
            return Stop(Status.DRIVER_ERROR, f"driver failed: {exc}")
        readback_stop = self.supervisor.check_readback(currents, read)
        t4 = time.perf_counter()
        self.stage = "log"
        self.track.remember(verdict, currents, t)
        self.stage_ms[:4] = np.array([t1 - tick_start, t2 - t1, t3 - t2, t4 - t3], dtype=np.float32) * 1e3
        self._log_tick(t, ref, currents, read, status, verdict, acquiring, missed=t4 - tick_start > self.loop.period_s)
        self.stage_ms[4] = (time.perf_counter() - t4) * 1e3
        if readback_stop is not None:
            return readback_stop
        self._report_progress(t, ref, status)
        self.t_prev = t
        return self._end_of_run(t)

    def _localize(self, frame: Any, t: float) -> tuple[Stop | None, Assessment | None, Measurement, bool]:
        """Look for the needle, judge the view, offer it to an acquisition or the supervisor, check polarity.

        Returns a stop, the supervisor's verdict (None while acquiring or holding), the
        measurement in the track's sense, and whether the tick is an acquisition's.
        """
        prediction = self.track.predict(t)
        predicted = None if prediction is None else prediction.pose
        # At the start, and in a hold, the needle is looked for with the coils off near where it should lie.
        acquirer = self.acquisition if self.phase is Phase.ACQUIRE else self.recovery
        expect = None
        if acquirer is not None:
            expect = acquirer.expectation
        elif predicted is not None and self.safety.search_radius_mm is not None:
            # Lines at twice the jump limit to the predicted axis are looked past (a crossing look-alike).
            expect = Expectation(np.asarray(predicted[0], dtype=float), float(predicted[1]), self.safety.search_radius_mm,
                                 min(90.0, 2.0 * self.safety.max_jump_deg))
        measurement = self.track.in_track_sense(self.measure(frame, t, self.track.in_localizer_sense(expect)))
        view = judge_view(measurement, t, safety=self.safety, needle_mm=2.0 * self.half_mm, occluders=self.occluders,
                          acquirer=acquirer, prediction=prediction, stuck_ends=self.stuck_ends, track=self.track)
        if view.end_held is not None:
            self.event(Status.END_HELD, view.end_held, t)
        measurement = view.measurement
        acquiring = False
        if acquirer is not None:
            stop, measurement, acquiring = self._offer(acquirer, measurement, t)
            if stop is not None:
                return stop, None, measurement, acquiring
        if acquiring:
            return None, None, measurement, True
        # A view that fixes the needle's place along its axis ends the partial-view carry, but
        # only once the supervisor trusts it (a wrong tip-placed scrap is a rejected jump).
        verdict = self.supervisor.assess(measurement, t, predicted, anchored=view.fixes_place)
        if verdict.trusted and view.fixes_place:
            self.track.blind_mm = 0.0
        for code, why in verdict.events:
            self.event(code, why, t)
        if self.track.anchor is None and verdict.center_mm is not None and verdict.stop is None and not self.holds:
            verdict, measurement, note = self.track.check_start(verdict, measurement, self.reference(0.0).position_mm, self.half_mm)
            if note is not None:
                self.event(Status.POLARITY_REVERSED, note, t)
        verdict, measurement, note = self.track.check_motion(verdict, measurement, t)
        if note is not None:
            self.event(Status.POLARITY_REVERSED, note, t)
        if self._hold_instead(verdict, predicted, t):
            return None, None, measurement, True
        return None, verdict, measurement, False

    def _offer(self, acquirer: StartAcquisition, measurement: Measurement, t: float) -> tuple[Stop | None, Measurement, bool]:
        """An acquisition's tick: a stop, the found needle (ACQUIRE or HOLD -> TRACK), or still looking."""
        step = acquirer.offer(measurement, t)
        if step.stop is not None:
            return step.stop, measurement, False
        if not step.done:
            return None, measurement, True
        if self.phase is Phase.ACQUIRE:
            self.t_path0 = t
            self.event(Status.NEEDLE_ACQUIRED, step.note, t)
            return None, measurement, False
        # The path goes on from where it stood; nothing judged before the hold carries over.
        if abs(float(angle_difference(measurement.theta, acquirer.start_theta))) > math.pi / 2:
            # The coils were off: the tip is where the track had it, whichever end the frame names so.
            measurement = measurement.reversed()
        self.t_path0 += t - self.hold_t0
        self.held_s += t - self.hold_t0
        self.recovery = None
        self.track.regain()
        self.event(Status.NEEDLE_REACQUIRED, f"{step.note}; the path goes on", t)
        return None, measurement, False

    def _hold_instead(self, verdict: Assessment, predicted: tuple[np.ndarray, float] | None, t: float) -> bool:
        """TRACK -> HOLD instead of a stop for a lost localization, while holds are left: coils off, the needle looked for again."""
        safety = self.safety
        # A hold acquires the needle again as the start does: without an acquisition there are none.
        if (verdict.stop is None or verdict.stop.code not in RECOVERABLE or self.holds >= int(safety.recover_attempts)
                or not int(safety.acquire_frames) or (predicted is None and self.track.anchor is None)):
            return False
        self.holds += 1
        anchor = self.track.anchor
        lost_at = predicted if predicted is not None else (anchor[0], anchor[1])
        # A localization that did not move with the currents followed a look-alike, or the needle held
        # by something the model does not know (the tissue: held-out C seed 4 at 103 s). With the coils
        # off both are steady; the first such hold may take the view again, a later one does not.
        unresponsive = verdict.stop.code == Status.LOCALIZATION_UNRESPONSIVE
        look_alike = verdict.center_mm if unresponsive and self.unresponsive_holds and verdict.center_mm is not None else None
        self.unresponsive_holds += int(unresponsive)
        self.recovery = StartAcquisition(safety, np.asarray(lost_at[0], dtype=float), float(lost_at[1]), recovering=verdict.stop,
                                         avoid_center_mm=look_alike, avoid_mm=safety.still_min_predicted_mm)
        self.hold_t0 = t
        c = self.recovery.start_center_mm
        self.event(Status.HOLD_STARTED, (
            f"hold {self.holds} of {int(safety.recover_attempts)} instead of a stop ({verdict.stop.reason}): coils zeroed, "
            f"the path's clock stopped, the needle looked for within {safety.recover_radius_mm:g} mm of "
            f"({c[0]:.1f}, {c[1]:.1f}) mm"), t)
        self.track.lose()
        return True

    def _note(self, frame: Any, ref: Any, verdict: Assessment | None, measurement: Measurement) -> None:
        """What this tick's log row shows: the reference, the true pose (simulation), the measured one."""
        last = self.last
        last["ref"] = ref.position_mm
        true_center = getattr(frame, "true_center_mm", None)
        if true_center is not None:
            th_true = float(frame.true_theta)
            last["true_tip"] = np.asarray(true_center) + self.half_mm * np.array([math.cos(th_true), math.sin(th_true)])
            last["theta_true"] = th_true
        # Logged in the track's polarity: a frame that named the other end the tip is logged turned.
        shown = measurement.reversed() if verdict is not None and verdict.status == Status.FLIPPED else measurement
        if shown.ok:
            last["meas_center"] = np.asarray(shown.center_mm, dtype=float)
            last["meas_tip"] = shown.tip_mm(2 * self.half_mm)
            last["theta_meas"] = float(shown.theta)
        else:
            nan2 = np.full(2, np.nan)
            last["meas_center"], last["meas_tip"], last["theta_meas"] = nan2, nan2, np.nan

    def _control(self, verdict: Assessment | None, ref: Any, t: float) -> tuple[Status, np.ndarray, Stop | None]:
        """The tick's status and currents: zero while acquiring, holding or before a first pose, else the controller's."""
        if verdict is None:
            # The coils stay off until the needle is found (at the start, or again in a hold).
            return (Status.ACQUIRING if self.phase is not Phase.HOLD else Status.HOLDING), self.zeros, None
        if verdict.center_mm is None:
            return verdict.status, self.zeros, None  # nothing trusted yet: hold still until the first localization
        status = verdict.status
        dt = self.loop.period_s if self.t_prev is None else t - self.t_prev
        out = self.controller.step(verdict.center_mm, verdict.theta, ref, dt)
        stop = self.supervisor.check_tracking(float(np.linalg.norm(out.tip_error_mm))) or self.supervisor.check_command(out.currents_A)
        if status == Status.OK and out.saturated:
            status = Status.SATURATED
        return status, out.currents_A, stop

    def _log_tick(self, t: float, ref: Any, currents: np.ndarray, read: np.ndarray | None, status: Status,
                  verdict: Assessment | None, acquiring: bool, *, missed: bool) -> None:
        """The tick's ``/log`` row and the running sums of the summary."""
        loop, last, n = self.loop, self.last, self.rig.n_coils
        missed = missed or (loop.realtime and self.clock.now(self.k) - self.k * loop.period_s > loop.period_s)
        self.writer.tick(
            tick=self.k, t_s=t, tip_ref_mm=ref.position_mm, tip_measured_mm=last["meas_tip"], tip_true_mm=last["true_tip"],
            center_measured_mm=last["meas_center"], theta_measured=last["theta_meas"], theta_true=last["theta_true"],
            currents_cmd_A=currents, currents_read_A=np.full(n, np.nan) if read is None else read,
            status=int(status), deadline_missed=bool(missed), stage_ms=self.stage_ms.copy(),
        )
        self.counters["ticks"] += 1
        self.counters["misses"] += int(missed)
        if not acquiring and np.all(np.isfinite(last["true_tip"])):
            self.sums["true"] += float(np.sum((last["true_tip"] - ref.position_mm) ** 2))
            self.sums["n_true"] += 1
        if verdict is not None and verdict.trusted:
            tip_trusted = self.controller.tip_of(verdict.center_mm, verdict.theta)
            self.sums["meas"] += float(np.sum((tip_trusted - ref.position_mm) ** 2))
            self.sums["n_meas"] += 1

    def _report_progress(self, t: float, ref: Any, status: Status) -> None:
        if self.progress is None or time.monotonic() - self.last_progress < self.loop.progress_interval_s:
            return
        now = time.monotonic()
        last, sums, ticks = self.last, self.sums, self.counters["ticks"]
        err_tip = last["true_tip"] if np.all(np.isfinite(last["true_tip"])) else last["meas_tip"]
        key, nkey = ("true", "n_true") if sums["n_true"] else ("meas", "n_meas")
        self.progress({
            "t_s": t, "duration_s": self.end_t + (self.t_path0 or 0.0), "ticks": ticks, "status": STATUS_NAMES[int(status)],
            "tip_error_mm": float(np.linalg.norm(err_tip - ref.position_mm)),
            "tip_rms_mm": math.sqrt(sums[key] / sums[nkey]) if sums[nkey] else float("nan"),
            "rate_hz": (ticks - self.last_progress_ticks) / (now - self.last_progress),
        })
        self.last_progress, self.last_progress_ticks = now, ticks

    def _end_of_run(self, t: float) -> Stop | None:
        """The normal ends: the path done (and settled), or the time limit."""
        if self.t_path0 is not None and self.phase is not Phase.HOLD and t - self.t_path0 >= self.end_t:
            return Stop(Status.END_OF_PATH, f"path done at t = {t:.2f} s (path started at {self.t_path0:.2f} s)")
        if self.loop.max_seconds is not None and t >= self.loop.max_seconds:
            return Stop(Status.TIME_LIMIT, f"time limit of {self.loop.max_seconds:g} s reached")
        return None

    def _result(self, stop: Stop, zeroed: bool) -> ServoResult:
        sums, t = self.sums, self.t
        return ServoResult(
            code=stop.code,
            reason=stop.reason,
            ticks=self.counters["ticks"],
            t_s=t,
            log_path=self.log_path,
            tip_rms_true_mm=math.sqrt(sums["true"] / sums["n_true"]) if sums["n_true"] else float("nan"),
            tip_rms_measured_mm=math.sqrt(sums["meas"] / sums["n_meas"]) if sums["n_meas"] else float("nan"),
            deadline_misses=self.counters["misses"],
            zeroed=zeroed,
            events=self.events,
            holds=self.holds,
            held_s=self.held_s + (t - self.hold_t0 if self.recovery is not None else 0.0),
        )


def _log_attrs(path: SuturePath, rig: Rig, source: Any, sensor: Any, controller: TipController, guard: GuardedDriver,
               safety: SafetyConfig, loop: LoopConfig, polarity: PolarityConfig, attrs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The log's root attributes: the rig, the path, the resolved configuration, the parts' names."""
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
    return all_attrs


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
