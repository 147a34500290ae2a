"""Does the localized needle move as much as the currents certainly move a needle?

A look-alike the localizer follows (a tissue plate's cut edge, a strand of
thread, a reflection seen whole on the needle's line) does not move, whatever
the coils do. The loop then sees a needle that lags its reference, raises the
command, and still sees it stand: a real needle would have broken free long
before. Per tick the dipole model cannot tell: the needle moves a few hundredths
of a millimetre per tick, far below the localization noise, and friction holds
it for a while after a slow command. Over a window of a couple of seconds it
can. This check sums, over a window that begins and ends on trusted ticks (the
ticks between may be rejected views or misses), the motion of the needle's
centre that the model predicts for the applied currents with the
rig's *breakaway* friction, times a margin for a rig whose friction is stronger
than calibrated (``friction_scale = breakaway_ratio * friction_margin``: the least
a needle at rest certainly does; a command below that predicts nothing),
and compares it with how far the localized centre actually went. When the model
says at least ``min_predicted_mm`` and the localized needle went less than
``max_fraction`` of it, the localizer is not following the needle: stop.

Only the sliding along the axis is judged, not the turn: the dipole model's
torque is its weakest part. The finite coils and the 21 mm magnet column give
torques off by half or more away from the centre (a needle the model turns at
7 deg/s turned at 0.8 deg/s in a simulated run), while its axial force stays
within the margin.

The margin (``max_fraction``, 0.3 by default) absorbs the model's error: coil
constants, needle moment and drag off by 10 % each, and a field gradient the
dipole model underestimates by up to half near a coil, still leave a real
needle well above it.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from magsuture.control.controller import predict_pose
from magsuture.rig import Rig
from magsuture.servo.safety import Status, Stop

__all__ = ["StillnessCheck"]


class StillnessCheck:
    """Windowed comparison of the localized needle's motion with the least the currents cause.

    Parameters
    ----------
    rig : Rig
        The dipole model and its friction.
    window_s : float
        Length of the window, seconds, from one trusted tick to another.
    min_predicted_mm : float
        Least predicted motion of the centre over the window for the check to judge.
    max_fraction : float
        The localized centre must go at least this fraction of the predicted motion.
    friction_margin : float
        How much stronger than the rig says the friction may be (>= 1).
    """

    def __init__(self, rig: Rig, window_s: float, min_predicted_mm: float, max_fraction: float, friction_margin: float = 1.0) -> None:
        self.rig = rig
        self.friction_scale = rig.breakaway_ratio * float(friction_margin)
        self.window_s = float(window_s)
        self.min_predicted_mm = float(min_predicted_mm)
        self.max_fraction = float(max_fraction)
        # Per tick: (time, its trusted centre (2,) or None, the model's least move of the centre since the tick before (2,)).
        self._ticks: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._moved_predicted = np.zeros(2)  # the sum of the moves of every tick after the window's first
        self._last_seen_t: float | None = None  # the latest trusted tick's time

    def reset(self) -> None:
        """Start a new window (after a long gap in the trusted ticks, or when the track's polarity changed)."""
        self._ticks.clear()
        self._moved_predicted = np.zeros(2)
        self._last_seen_t = None

    def update(
        self,
        t_s: float,
        previous: tuple[np.ndarray, float, np.ndarray, float] | None,
        observed: tuple[np.ndarray, float] | None,
    ) -> Stop | None:
        """Add a tick; a stop when the window shows a needle that does not move as it must.

        Parameters
        ----------
        t_s : float
            This tick's loop time.
        previous : (center_mm (2,), theta, currents_A (K,), t_s) or None
            The pose the loop steered by on the tick before (trusted or predicted) and the
            currents applied since; None when there was none (the window restarts here).
        observed : (center_mm (2,), theta) or None
            This tick's trusted pose, its polarity continuous with ``previous``; None when
            the tick was not trusted (a rejected jump, a missed frame). Such ticks add the
            motion the currents cause but are not judged: a look-alike whose track is broken
            now and then by rejected views is still judged over the trusted ticks around
            them. A gap without a trusted tick longer than the window restarts it.
        """
        center = None if observed is None else np.asarray(observed[0], dtype=float)
        if previous is None or not self._ticks:
            self.reset()
            if center is not None:
                self._ticks.append((float(t_s), center, np.zeros(2)))
                self._last_seen_t = float(t_s)
            return None
        c0, th0, currents, t0 = previous
        predicted, _ = predict_pose(self.rig, c0, th0, currents, float(t_s) - float(t0), friction_scale=self.friction_scale)
        step = np.asarray(predicted, dtype=float) - np.asarray(c0, dtype=float)
        self._ticks.append((float(t_s), center, step))
        self._moved_predicted = self._moved_predicted + step
        full = self.window_s - 1e-6  # loop times are sums of float periods
        if center is None:
            if t_s - self._last_seen_t > self.window_s:
                self.reset()
            return None
        self._last_seen_t = float(t_s)
        while True:
            # The window starts at a trusted tick: drop what lies before the next one while that still spans it.
            nxt = next((j for j in range(1, len(self._ticks)) if self._ticks[j][1] is not None), None)
            if nxt is None or t_s - self._ticks[nxt][0] < full:
                break
            for _ in range(nxt):
                self._ticks.popleft()
                self._moved_predicted = self._moved_predicted - self._ticks[0][2]  # the new first tick's move is before the window
        t_first, center_first, _ = self._ticks[0]
        span = t_s - t_first
        if span < full:
            return None
        moved_predicted = float(np.linalg.norm(self._moved_predicted))
        moved = float(np.linalg.norm(center - center_first))
        if moved_predicted >= self.min_predicted_mm and moved < self.max_fraction * moved_predicted:
            return Stop(Status.LOCALIZATION_UNRESPONSIVE, (
                f"the localized pose does not move with the currents: in {span:.1f} s they slide a needle at least "
                f"{moved_predicted:.1f} mm past the breakaway friction, and the localized needle moved {moved:.2f} mm: "
                "the localizer follows something that is not the needle"))
        return None
