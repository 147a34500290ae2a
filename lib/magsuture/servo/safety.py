"""The safety supervisor: which measurements to trust, and when to stop and zero the coils.

A wrong current moves a needle in a patient, so every check errs toward
stopping. Per tick the loop asks the supervisor to :meth:`~SafetySupervisor.assess`
the localization against the pose the dipole model predicts from the last
trusted one; the answer is the pose to control on and a status:

* a measurement whose heading is ~180 degrees from the prediction (within
  ``max_jump_deg`` of the reversed heading) is the localizer naming the other
  end the tip: the needle cannot turn that far in a tick, so it is **flipped**
  back (heading + pi, the centre kept: it was placed from the end seen, which is
  the same point whatever it is called). A swapped tip and tail makes the plant
  look like ``-g`` and the loop run away, so such a frame must never reach the
  controller as it is; whether the *track* has the right end is judged from the
  needle's response to the currents (:mod:`magsuture.servo.polarity`);
* a measurement is **rejected** when it jumps implausibly from the prediction
  (more than ``max_jump_mm`` or ``max_jump_deg``, after the flip above), unless
  ``reseed_frames`` rejected measurements in a row agree with each other: then
  the prediction is the one that went wrong (a few bad frames drew it away) and
  the track is **re-seeded** on the measurements;
* without a trusted measurement the loop **coasts** on the prediction;
* without one for ``stale_timeout_s``, or once the coasted tip has travelled
  ``max_coast_mm`` from the last trusted pose (a slow needle may coast longer
  than a fast one: what matters is how far it went unseen), it **stops**;
* over a 2 s window of trusted ticks, a localized centre that slid less than
  ``still_max_fraction`` of what the currents certainly slide a needle (the model
  with the rig's breakaway friction and a margin) **stops**: the localizer follows
  a look-alike (:mod:`magsuture.servo.stillness`, run by the loop);
* a view placed from an end that stays put in the dish while the model (its best
  estimate, the rig's sliding friction) slides the needle 1 mm toward it is a **partial view**
  from then on: the end is the edge of something over the needle, and the model
  carries the place along the axis (:mod:`magsuture.servo.endmotion`, run by the loop);
* a trusted pose with either needle end outside the workspace (dish radius
  minus the rig's margin) **stops**, as does a tip error above
  ``max_tracking_error_mm`` (a runaway), a non-finite or over-limit command,
  a driver that fails or does not answer within ``driver_timeout_s``, and a
  read-back that disagrees with the command for ``readback_bad_ticks`` ticks.

A stop for a lost localization (stale, or a pose that does not move with the
currents: :data:`RECOVERABLE`) may instead be a **hold**, ``recover_attempts``
times in a run: the coils are zeroed at once (the same command as a stop's) and
stay off, the path's clock stands still, and the needle, which does not move
without a field, is acquired again near where the loop last put it (the
``recover_*`` limits, as at the start); then the path goes on from where it
stood. A hold that finds no needle within ``recover_timeout_s`` is the stop it
stood in for. A hold takes only views that place the needle themselves (a partial
view would be placed from the estimate that lost it), and after a second stop for
a localization that did not move with the currents not the view judged so (the
first may be the needle held by the tissue, which the model does not know).

Before any of that, the loop acquires the needle at the path's start with the
coils off (:mod:`magsuture.servo.acquire`, the ``acquire_*`` limits), and a run
whose needle is not found there **stops** before any current flows.

Every stop zeroes the currents (:mod:`magsuture.servo.loop`), and is logged in
``/events`` with its reason. Status codes below 100 describe a running tick;
100 and above are stops (the status of the final, zeroing row).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from enum import IntEnum

import numpy as np

from magsuture.errors import ConfigError
from magsuture.geometry import angle_difference, needle_endpoints, wrap_angle
from magsuture.rig import Rig
from magsuture.servo.sensors import Measurement

__all__ = ["Status", "STATUS_NAMES", "RECOVERABLE", "SafetyConfig", "Stop", "Assessment", "SafetySupervisor"]

_MM = 1e-3


class Status(IntEnum):
    """Tick statuses (``/log/status``) and event codes (``/events/code``)."""

    OK = 0
    SATURATED = 1  # any controller limit (ControlOutput.saturated), not only a coil at I_max
    COASTING = 2
    REJECTED_JUMP = 3
    FLIPPED = 4
    ACQUIRING = 5
    HOLDING = 6  # the coils off after the localization was given up, the needle looked for again
    # events that are not stops
    STARTED = 50
    DRIVER_READY = 51
    LOCALIZATION_LOST = 52
    LOCALIZATION_REGAINED = 53
    ZEROING_FAILED = 54
    POLARITY_REVERSED = 55
    NEEDLE_ACQUIRED = 56
    LOCALIZATION_RESEEDED = 57
    END_HELD = 58
    HOLD_STARTED = 59
    NEEDLE_REACQUIRED = 60
    # stops
    END_OF_PATH = 100
    TIME_LIMIT = 101
    INTERRUPTED = 102
    EXCEPTION = 103
    STALE_LOCALIZATION = 104
    OUTSIDE_WORKSPACE = 105
    DRIVER_ERROR = 106
    READBACK_MISMATCH = 107
    TRACKING_LOST = 108
    STARTUP_CHECK_FAILED = 109
    INVALID_COMMAND = 110
    SOURCE_ENDED = 111
    LOCALIZATION_UNRESPONSIVE = 112
    ACQUISITION_FAILED = 113

    @property
    def is_stop(self) -> bool:
        return self.value >= 100

    @property
    def is_fault(self) -> bool:
        """A stop that is not a normal end (path done, time limit)."""
        return self.value >= 100 and self not in (Status.END_OF_PATH, Status.TIME_LIMIT)


STATUS_NAMES: dict[int, str] = {int(s): s.name.lower() for s in Status}

RECOVERABLE = (Status.STALE_LOCALIZATION, Status.LOCALIZATION_UNRESPONSIVE)
"""Stops a hold may take instead (``recover_attempts``): the localizer lost the needle, nothing else failed."""


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the supervisor; defaults after ``docs/design.md``, "Safety".

    Parameters
    ----------
    stale_timeout_s : float
        Longest time without a trusted localization before a stop.
    max_coast_mm : float or None
        Longest distance the predicted tip may travel from the last trusted pose
        without a trusted localization before a stop (None: time only), and, when
        ``max_carry_mm`` is None, the most a partial view may be carried along the axis
        by the prediction (both None: partial views without bound).
    max_carry_mm : float or None
        The most the model's prediction may carry a partial view along the needle's axis
        since a view fixed the needle's place on it. A partial view measures the axis
        (across it, and the heading) every tick, which a coasted tick does not: only the
        slide along it is the model's, so it may go further than a coast (3 mm: in servo
        scene D seed 1 the needle slid 1.9 mm through a still window between a film of
        blood over its tail and the tissue over its tip, and the carried estimate stayed
        0.82-0.89 mm from the truth, its error when the window began). None: ``max_coast_mm``.
    max_jump_mm, max_jump_deg : float
        Largest plausible difference between a measurement and the predicted pose.
    workspace_margin_mm : float or None
        How far inside the rim both needle ends must stay; None takes the rig's.
    max_tracking_error_mm : float
        Largest tip error before the run is judged lost.
    driver_timeout_s : float
        Longest a driver call may take.
    zero_timeout_s : float
        How long the zeroing command at a stop may take (a driver that was hung
        gets this long to recover).
    readback_tolerance_A, readback_relative : float
        A read-back disagrees when ``|read - cmd| > tolerance + relative |cmd|`` on any coil.
    readback_bad_ticks : int
        Consecutive disagreeing ticks before a stop (amplifiers lag a little).
    startup_zero_tolerance_A : float
        At start-up the driver must read back within this of zero.
    acquire_frames : int
        Before the path starts, the coils stay off until this many consecutive
        localizations agree with each other and with the path's start pose (0: no
        acquisition; the first localization is trusted wherever it is).
    acquire_timeout_s : float
        Longest the acquisition may take before a stop.
    acquire_radius_mm, acquire_max_deg : float
        How far the needle may lie from the path's start pose (centre distance, and
        the angle between the axes); the localizer looks no further than
        ``acquire_radius_mm`` from the expected needle.
    acquire_still_mm, acquire_still_deg : float
        How much two consecutive localizations of the acquisition may differ (the
        coils are off: the needle does not move).
    search_radius_mm : float or None
        While tracking, the localizer looks for the needle only this close to the
        pose the dipole model predicts (None: the whole dish).
    reseed_frames : int
        Rejected measurements in a row, each within the jump limits of the one before,
        after which the track is re-seeded on them (0: never; the stale timeout stops the run).
        Partial views placed from the prediction between them do not break the row.
    reseed_max_mm, reseed_max_deg : float
        A re-seed moves the track at most this far from the prediction; measurements
        further off are another object, however steady.
    partial_view_slack_mm : float or None
        A localization that saw at most the needle's length minus this, without
        knowing which part, fixes the axis but not the place along it: its centre is
        placed along the axis from the prior (:func:`~magsuture.servo.sensors.contain_in_needle`),
        the start pose while acquiring and the model's prediction while tracking, and
        the latter only for ``max_coast_mm`` of predicted travel along the axis since a
        view that fixed it (then the frame counts as no localization). None: a partial
        view is taken as it is.
    occluder_tolerance_mm : float or None
        A partly seen needle placed from an end that lies within this of a known
        occluder (the path's tissue band) is taken as a partial view instead
        (:func:`~magsuture.servo.sensors.distrust_occluded_end`); None: occluders are ignored.
    end_match_mm : float or None
        A partial view with an end within this of where the prior puts that end of the
        needle is placed from it, and fixes the place along the axis
        (:func:`~magsuture.servo.sensors.place_from_agreeing_end`); None: never.
    still_window_s : float or None
        Window of consecutive trusted ticks over which the localized needle must move
        at least ``still_max_fraction`` of what the currents certainly move a needle
        (the model's prediction with the rig's breakaway friction), once that is
        ``still_min_predicted_mm`` or more; else the localizer follows something that
        is not the needle, and the loop stops (:mod:`magsuture.servo.stillness`).
        None: no such check.
    still_min_predicted_mm, still_max_fraction : float
    still_friction_margin : float
        How much stronger than the rig says the friction may be: the least motion is
        predicted with ``breakaway_ratio`` times this times the rig's sliding friction.
    stuck_end_window_s : float or None
        Window over which the end a view is placed from must move at least
        ``stuck_end_max_fraction`` of the slide toward it the model predicts (its best
        estimate, the rig's sliding friction), once that is ``stuck_end_min_predicted_mm`` or more;
        else the end is the edge of something over the needle and the view a partial one,
        as are later views placed from an end within ``stuck_end_hold_mm`` of that edge
        (:mod:`magsuture.servo.endmotion`). None: no such check.
    stuck_end_min_predicted_mm, stuck_end_max_fraction, stuck_end_hold_mm : float
    stuck_end_wrong_way : bool
        With the check, also take a view whose end goes the other way than the model slides
        the needle for a partial one (``--wrong-way-ends``, the default; ``--no-wrong-way-ends``
        judges only an end that stays put).
    recover_attempts : int
        How many times a run may hold instead of stopping for a lost localization
        (:data:`RECOVERABLE`): the coils off, the path's clock stopped, the needle acquired
        again (0: every such loss stops the run). A hold acquires the needle as the start
        does, so without an acquisition (``acquire_frames`` 0) there are no holds.
    recover_timeout_s : float
        Longest a hold may look for the needle before it is the stop it stood in for.
    recover_radius_mm, recover_max_deg : float
        How far from where the loop last put it the needle may be found again (centre
        distance; the angle between the axes); the localizer looks no further.
    """

    stale_timeout_s: float = 2.0
    max_coast_mm: float | None = 1.0
    max_carry_mm: float | None = 3.0
    max_jump_mm: float = 2.0
    max_jump_deg: float = 8.0
    workspace_margin_mm: float | None = None
    max_tracking_error_mm: float = 10.0
    driver_timeout_s: float = 0.25
    zero_timeout_s: float = 2.0
    readback_tolerance_A: float = 0.3
    readback_relative: float = 0.05
    readback_bad_ticks: int = 3
    startup_zero_tolerance_A: float = 0.05
    acquire_frames: int = 5
    acquire_timeout_s: float = 3.0
    acquire_radius_mm: float = 5.0
    acquire_max_deg: float = 30.0
    acquire_still_mm: float = 1.5
    acquire_still_deg: float = 6.0
    search_radius_mm: float | None = 5.0
    partial_view_slack_mm: float | None = 3.0
    reseed_frames: int = 5
    reseed_max_mm: float = 5.0
    reseed_max_deg: float = 25.0
    occluder_tolerance_mm: float | None = 1.5
    end_match_mm: float | None = 1.0
    still_window_s: float | None = 2.0
    still_min_predicted_mm: float = 1.0
    still_max_fraction: float = 0.3
    still_friction_margin: float = 1.5
    stuck_end_window_s: float | None = 2.0
    stuck_end_min_predicted_mm: float = 1.0
    stuck_end_max_fraction: float = 0.3
    stuck_end_hold_mm: float = 0.5
    stuck_end_wrong_way: bool = True
    recover_attempts: int = 3
    recover_timeout_s: float = 5.0
    recover_radius_mm: float = 8.0
    recover_max_deg: float = 30.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if value is None:
                continue
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"safety: {name} must be a non-negative number; got {value}")
        positive = ("stale_timeout_s", "max_jump_mm", "max_jump_deg", "max_tracking_error_mm", "driver_timeout_s", "zero_timeout_s",
                    "acquire_timeout_s", "acquire_radius_mm", "acquire_max_deg", "acquire_still_mm", "acquire_still_deg",
                    "still_min_predicted_mm", "still_max_fraction", "still_friction_margin", "stuck_end_min_predicted_mm",
                    "stuck_end_max_fraction", "stuck_end_hold_mm", "recover_timeout_s", "recover_radius_mm", "recover_max_deg")
        optional = tuple(n for n in ("search_radius_mm", "max_coast_mm", "max_carry_mm", "still_window_s", "stuck_end_window_s") if getattr(self, n) is not None)
        for name in positive + optional:
            if getattr(self, name) <= 0:
                raise ConfigError(f"safety: {name} must be positive; got {getattr(self, name)}")
        if int(self.readback_bad_ticks) < 1:
            raise ConfigError("safety: readback_bad_ticks must be >= 1")
        if int(self.reseed_frames) != self.reseed_frames:
            raise ConfigError(f"safety: reseed_frames must be a whole number; got {self.reseed_frames}")
        if int(self.acquire_frames) != self.acquire_frames:
            raise ConfigError(f"safety: acquire_frames must be a whole number; got {self.acquire_frames}")
        if int(self.recover_attempts) != self.recover_attempts:
            raise ConfigError(f"safety: recover_attempts must be a whole number; got {self.recover_attempts}")

    @property
    def carry_limit_mm(self) -> float | None:
        """How far a partial view may be carried along the axis (None: without bound)."""
        return self.max_carry_mm if self.max_carry_mm is not None else self.max_coast_mm

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Stop:
    """A reason to stop: a status code (>= 100) and a sentence for people."""

    code: Status
    reason: str


@dataclass(frozen=True)
class Assessment:
    """The supervisor's verdict on one tick's localization.

    Attributes
    ----------
    center_mm : numpy.ndarray, shape (2,) or None
        The pose to control on (measured or predicted); None before any trusted pose.
    theta : float or None
    status : Status
        ``OK``, ``FLIPPED`` (trusted after turning it 180 degrees), ``COASTING`` or ``REJECTED_JUMP``.
    stop : Stop or None
    events : list of (Status, str)
        Notable changes (localization lost or regained) to log.
    """

    center_mm: np.ndarray | None
    theta: float | None
    status: Status
    stop: Stop | None
    events: list[tuple[Status, str]]

    @property
    def trusted(self) -> bool:
        """The pose is this tick's measurement (``OK`` or ``FLIPPED``), not a prediction."""
        return self.status in (Status.OK, Status.FLIPPED)

    def turned(self, **changes) -> "Assessment":
        """The same verdict with the heading turned by 180 degrees (tip and tail swapped)."""
        return replace(self, theta=float(wrap_angle(float(self.theta) + math.pi)), **changes)


class SafetySupervisor:
    """Stateful checks of one run (create one per run).

    Parameters
    ----------
    rig : Rig
    config : SafetyConfig
    """

    def __init__(self, rig: Rig, config: SafetyConfig | None = None) -> None:
        self.rig = rig
        self.config = config or SafetyConfig()
        margin_mm = rig.workspace_margin_m / _MM if self.config.workspace_margin_mm is None else self.config.workspace_margin_mm
        self.workspace_radius_mm = rig.dish_radius_m / _MM - margin_mm
        self.half_length_mm = rig.needle_length_m / _MM / 2.0
        self.current_limit_A = rig.current_limit_A
        self._last_trusted_t: float | None = None
        self._start_t: float | None = None
        self._lost = False
        self._bad_readbacks = 0
        self._rejected: list[tuple[np.ndarray, float]] = []
        self._last_trusted: tuple[np.ndarray, float] | None = None  # the last trusted pose (centre, heading)

    def _tip(self, center: np.ndarray, theta: float) -> np.ndarray:
        return needle_endpoints(center, theta, 2.0 * self.half_length_mm)[0]

    def outside_workspace(self, center_mm: np.ndarray, theta: float) -> str | None:
        """Why a pose leaves the workspace (naming the end and its distance), or None."""
        h = self.half_length_mm * np.array([math.cos(theta), math.sin(theta)])
        for end, point in (("tip", center_mm + h), ("tail", center_mm - h)):
            dist = float(np.linalg.norm(point))
            if dist > self.workspace_radius_mm:
                return (
                    f"needle {end} at ({point[0]:.1f}, {point[1]:.1f}) mm is {dist:.1f} mm from the dish centre; "
                    f"the workspace ends at {self.workspace_radius_mm:.1f} mm"
                )
        return None

    def assess(
        self,
        measurement: Measurement,
        t_s: float,
        predicted: tuple[np.ndarray, float] | None,
        *,
        anchored: bool = True,
    ) -> Assessment:
        """Trust, reject or miss this tick's measurement, and decide on a stop.

        Parameters
        ----------
        measurement : Measurement
        t_s : float
            Loop time of the tick.
        predicted : (center_mm, theta) or None
            The model's prediction from the last trusted pose (None before the first).
        anchored : bool
            Whether the measurement places the needle along its axis on its own. One that
            does not (a partial view placed from the prediction) cannot contradict the
            prediction there: trusted, it does not end a streak of rejected views that do
            agree with each other (a needle that slid on while partial views held the
            estimate back is re-seeded on the views that see it whole).
        """
        cfg = self.config
        if self._start_t is None:
            self._start_t = t_s
        events: list[tuple[Status, str]] = []
        status = Status.OK
        center: np.ndarray | None = None
        theta: float | None = None
        if measurement.ok:
            center, theta = np.asarray(measurement.center_mm, dtype=float), float(measurement.theta)
            if predicted is not None:
                jump_mm = float(np.linalg.norm(center - predicted[0]))
                jump_deg = abs(math.degrees(float(angle_difference(theta, predicted[1]))))
                if 180.0 - jump_deg <= cfg.max_jump_deg:
                    theta = float(wrap_angle(theta + math.pi))
                    jump_deg = 180.0 - jump_deg
                    status = Status.FLIPPED
                if jump_mm > cfg.max_jump_mm or jump_deg > cfg.max_jump_deg:
                    reason = f"localization jumped {jump_mm:.2f} mm / {jump_deg:.1f} deg from the predicted pose"
                    near = jump_mm <= cfg.reseed_max_mm and jump_deg <= cfg.reseed_max_deg
                    if self._consistent_rejection(center, theta, near):
                        events.append((Status.LOCALIZATION_RESEEDED, (
                            f"track re-seeded: {len(self._rejected)} rejected measurements in a row agree with each other, "
                            f"{jump_mm:.2f} mm / {jump_deg:.1f} deg from the prediction")))
                        self._rejected = []
                    else:
                        status = Status.REJECTED_JUMP
                        center, theta = None, None
        else:
            status = Status.COASTING
            reason = measurement.reason or "no localization"
        if status != Status.REJECTED_JUMP and (anchored or center is None):
            self._rejected = []
        if center is not None:
            self._last_trusted_t = t_s
            self._last_trusted = (center, float(theta))
            if self._lost:
                events.append((Status.LOCALIZATION_REGAINED, "localization regained"))
                self._lost = False
            why = self.outside_workspace(center, theta)
            if why:
                return Assessment(center, theta, status, Stop(Status.OUTSIDE_WORKSPACE, why), events)
            return Assessment(center, theta, status, None, events)
        if not self._lost:
            events.append((Status.LOCALIZATION_LOST, f"localization lost: {reason}"))
            self._lost = True
        since = self._last_trusted_t if self._last_trusted_t is not None else self._start_t
        stale_for = t_s - since
        if stale_for > cfg.stale_timeout_s:
            what = "no trusted localization" if self._last_trusted_t is not None else "no localization since the start"
            stop = Stop(Status.STALE_LOCALIZATION, f"{what} for {stale_for:.2f} s (timeout {cfg.stale_timeout_s:g} s); last: {reason}")
            return Assessment(None, None, status, stop, events)
        if predicted is not None and cfg.max_coast_mm is not None and self._last_trusted is not None:
            travel = float(np.linalg.norm(self._tip(np.asarray(predicted[0], dtype=float), float(predicted[1])) - self._tip(*self._last_trusted)))
            if travel > cfg.max_coast_mm:
                stop = Stop(Status.STALE_LOCALIZATION, (
                    f"the tip travelled {travel:.2f} mm unseen ({stale_for:.2f} s without a trusted localization; "
                    f"limit {cfg.max_coast_mm:g} mm); last: {reason}"))
                return Assessment(None, None, status, stop, events)
        if predicted is None:
            return Assessment(None, None, status, None, events)
        return Assessment(np.asarray(predicted[0], dtype=float), float(predicted[1]), status, None, events)

    def restart(self) -> None:
        """Forget the track (after a hold the needle was acquired again): the next measurement is trusted as the first."""
        self._last_trusted_t = None
        self._start_t = None
        self._lost = False
        self._rejected = []
        self._last_trusted = None

    def turn_track(self) -> None:
        """The loop turned the track by 180 degrees (tip and tail swapped): remember its poses turned too.

        Without this the coast check measured the predicted tip against the other end of the
        last trusted pose, a needle's length away, and stopped the run on the next missed view.
        """
        if self._last_trusted is not None:
            self._last_trusted = (self._last_trusted[0], float(wrap_angle(self._last_trusted[1] + math.pi)))
        self._rejected = []

    def _consistent_rejection(self, center: np.ndarray, theta: float, near: bool) -> bool:
        """Remember a rejected measurement; whether the last ``reseed_frames`` of them agree with each other.

        One too far from the prediction to re-seed on (``near`` False) ends the streak.
        """
        cfg = self.config
        if int(cfg.reseed_frames) <= 0 or not near:
            self._rejected = []
            return False
        if self._rejected:
            c0, th0 = self._rejected[-1]
            turn = abs(math.degrees(float(angle_difference(theta, th0))))
            if float(np.linalg.norm(center - c0)) > cfg.max_jump_mm or turn > cfg.max_jump_deg:
                self._rejected = []
        self._rejected.append((center, theta))
        return len(self._rejected) >= int(cfg.reseed_frames)

    def check_tracking(self, tip_error_mm: float) -> Stop | None:
        """A stop when the tip is further from the reference than ``max_tracking_error_mm``."""
        if tip_error_mm > self.config.max_tracking_error_mm:
            return Stop(
                Status.TRACKING_LOST,
                f"tip is {tip_error_mm:.1f} mm from the reference (limit {self.config.max_tracking_error_mm:g} mm)",
            )
        return None

    def check_command(self, currents_A: np.ndarray) -> Stop | None:
        """A stop for a non-finite command or one beyond the current limit (a controller fault)."""
        i = np.asarray(currents_A, dtype=float)
        if not np.all(np.isfinite(i)):
            return Stop(Status.INVALID_COMMAND, f"controller produced non-finite currents {i.tolist()}")
        if np.max(np.abs(i)) > self.current_limit_A + 1e-9:
            return Stop(Status.INVALID_COMMAND, f"controller asked {np.max(np.abs(i)):.3f} A, beyond the {self.current_limit_A:g} A limit")
        return None

    def check_readback(self, commanded_A: np.ndarray, read_A: np.ndarray | None) -> Stop | None:
        """A stop when the driver's read-back disagrees with the command for too many ticks."""
        if read_A is None:
            return None
        cfg = self.config
        read = np.asarray(read_A, dtype=float)
        cmd = np.asarray(commanded_A, dtype=float)
        bad = (~np.isfinite(read)) | (np.abs(read - cmd) > cfg.readback_tolerance_A + cfg.readback_relative * np.abs(cmd))
        if not np.any(bad):
            self._bad_readbacks = 0
            return None
        self._bad_readbacks += 1
        if self._bad_readbacks >= cfg.readback_bad_ticks:
            k = int(np.argmax(bad))
            return Stop(
                Status.READBACK_MISMATCH,
                f"coil {k + 1} reads {read[k]:.3f} A for a command of {cmd[k]:.3f} A "
                f"({self._bad_readbacks} ticks in a row); the driver or its current sensor is wrong",
            )
        return None

    def check_startup_readback(self, read_A: np.ndarray | None) -> Stop | None:
        """At start-up the coils must read back zero."""
        if read_A is None:
            return None
        read = np.asarray(read_A, dtype=float)
        if not np.all(np.isfinite(read)) or np.max(np.abs(read)) > self.config.startup_zero_tolerance_A:
            return Stop(
                Status.STARTUP_CHECK_FAILED,
                f"the driver reads back {np.round(read, 3).tolist()} A before any command; expected zero "
                f"(within {self.config.startup_zero_tolerance_A:g} A)",
            )
        return None
