"""Finding the needle at the path's start before the coils may move it.

The first localization of a run decides everything after it: the supervisor
judges every later one against the pose predicted from it, and a look-alike
taken for the needle at the start (a tissue plate's cut edge, a strand of
thread) is followed until the tracking error stops the run. A lab places the
needle at the path's start (tip on ``q_0``, axis along the first segment;
:func:`magsuture.control.planning.start_pose`), so the loop first *acquires*
it with the coils off: it looks near the start pose only (an
:class:`~magsuture.localize.expectation.Expectation`), and begins the path
when ``acquire_frames`` consecutive localizations lie near the start pose and
agree with each other (the needle does not move while the coils are off). If
none does within ``acquire_timeout_s``, the run stops before any current flows,
and says what it saw last.

A hold (``recover_attempts``: the localization lost while tracking, the coils
zeroed) acquires the needle again the same way, near where the loop last put it
and within the ``recover_*`` limits; what it fails with is the stop it stood in for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.geometry import wrap_angle
from magsuture.localize.expectation import Expectation
from magsuture.servo.safety import SafetyConfig, Status, Stop
from magsuture.servo.sensors import Measurement

__all__ = ["AcquisitionStep", "StartAcquisition", "axis_angle_deg"]


def axis_angle_deg(a: float, b: float) -> float:
    """Angle between two needle axes in degrees, in [0, 90] (which end is the tip does not matter)."""
    d = abs(float(wrap_angle(a - b)))
    return math.degrees(min(d, math.pi - d))


@dataclass(frozen=True)
class AcquisitionStep:
    """The acquisition's verdict on one tick.

    Attributes
    ----------
    done : bool
        The needle is acquired: this tick's measurement is the run's first pose.
    stop : Stop or None
        The acquisition timed out.
    note : str
        What was seen (why the tick did not count, or where the needle was found).
    """

    done: bool
    stop: Stop | None
    note: str


class StartAcquisition:
    """Counts consecutive, steady localizations near the start pose.

    Parameters
    ----------
    config : SafetyConfig
        ``acquire_*`` fields.
    start_center_mm : numpy.ndarray, shape (2,)
        The needle's expected centre at the start (dish mm).
    start_theta : float
        Its expected heading, radians.
    recovering : Stop or None
        None at the path's start (the ``acquire_*`` limits); in a hold, the stop it stands in
        for: the ``recover_*`` limits apply, and a timeout is that stop.
    avoid_center_mm : numpy.ndarray, shape (2,), or None
        A view whose centre lies within ``avoid_mm`` of this is not the needle: in a hold for
        a localization that did not move with the currents, the look-alike it followed (with
        the coils off it is as steady as the needle).
    avoid_mm : float
    """

    def __init__(self, config: SafetyConfig, start_center_mm: np.ndarray, start_theta: float, *, recovering: Stop | None = None,
                 avoid_center_mm: np.ndarray | None = None, avoid_mm: float = 1.0) -> None:
        self.config = config
        self.start_center_mm = np.asarray(start_center_mm, dtype=float)
        self.start_theta = float(start_theta)
        self.recovering = recovering
        if recovering is None:
            self.radius_mm, self.max_deg, self.timeout_s = config.acquire_radius_mm, config.acquire_max_deg, config.acquire_timeout_s
        else:
            self.radius_mm, self.max_deg, self.timeout_s = config.recover_radius_mm, config.recover_max_deg, config.recover_timeout_s
        self.avoid_center_mm = None if avoid_center_mm is None else np.asarray(avoid_center_mm, dtype=float)
        self.avoid_mm = float(avoid_mm)
        self.expectation = Expectation(self.start_center_mm, self.start_theta, self.radius_mm, self.max_deg)
        self._t0: float | None = None
        self._streak: list[Measurement] = []
        self.frames = 0

    def offer(self, measurement: Measurement, t_s: float) -> AcquisitionStep:
        """Take one tick's measurement; say whether the needle is acquired or the time is up."""
        cfg = self.config
        if self._t0 is None:
            self._t0 = t_s
        self.frames += 1
        note = self._judge(measurement)
        if len(self._streak) >= int(cfg.acquire_frames):
            c = self._streak[-1].center_mm
            return AcquisitionStep(True, None, (
                f"needle {'acquired' if self.recovering is None else 'acquired again'} after {self.frames} frames "
                f"({t_s - self._t0:.2f} s): centre ({c[0]:.1f}, {c[1]:.1f}) mm, "
                f"{np.linalg.norm(c - self.start_center_mm):.1f} mm and "
                f"{axis_angle_deg(self._streak[-1].theta, self.start_theta):.0f} deg from the {self._pose_name}"))
        if t_s - self._t0 >= self.timeout_s:
            missed = (f"no {int(cfg.acquire_frames)} steady localizations within {self.radius_mm:g} mm / {self.max_deg:g} deg "
                      f"of the {self._pose_name} in {self.timeout_s:g} s ({self.frames} frames); last: {note}")
            if self.recovering is None:
                stop = Stop(Status.ACQUISITION_FAILED, f"the needle was not found at the path's start: {missed}")
            else:
                stop = Stop(self.recovering.code, f"{self.recovering.reason}; held with the coils off, the needle was not found again: {missed}")
            return AcquisitionStep(False, stop, note)
        return AcquisitionStep(False, None, note)

    @property
    def _pose_name(self) -> str:
        return "start pose" if self.recovering is None else "pose it was lost at"

    def _judge(self, m: Measurement) -> str:
        """Extend or restart the streak with ``m``; return what was wrong with it (or "steady")."""
        cfg = self.config
        if not m.ok:
            self._streak = []
            return m.reason or "no localization"
        off_mm = float(np.linalg.norm(np.asarray(m.center_mm) - self.start_center_mm))
        off_deg = axis_angle_deg(m.theta, self.start_theta)
        if off_mm > self.radius_mm or off_deg > self.max_deg:
            self._streak = []
            return f"a needle {off_mm:.1f} mm / {off_deg:.0f} deg from the {self._pose_name}"
        if self.avoid_center_mm is not None and float(np.linalg.norm(np.asarray(m.center_mm) - self.avoid_center_mm)) <= self.avoid_mm:
            self._streak = []
            return f"the view that did not move with the currents, {self.avoid_mm:g} mm or less from where it stood"
        if self._streak:
            last = self._streak[-1]
            moved_mm = float(np.linalg.norm(np.asarray(m.center_mm) - last.center_mm))
            moved_deg = axis_angle_deg(m.theta, last.theta)
            if moved_mm > cfg.acquire_still_mm or moved_deg > cfg.acquire_still_deg:
                self._streak = [m]
                return f"the localization moved {moved_mm:.1f} mm / {moved_deg:.0f} deg with the coils off"
        self._streak.append(m)
        return f"steady ({len(self._streak)} of {int(cfg.acquire_frames)})"
