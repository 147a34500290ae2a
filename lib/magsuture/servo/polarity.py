"""Which end is the tip? Polarity from the needle's response to the currents, not from the image.

A localizer that swaps tip and tail makes the plant look like ``-g``: the
force on the magnet and its torque both reverse, the needle moves and turns
the opposite way to the command, and the loop runs away (``docs/design.md``,
"Physics"). Frame-to-frame continuity (the supervisor) keeps a track's polarity
from flipping, but it cannot tell whether the track *started* on the wrong end,
and a network that names the wrong end consistently passes every jump check.

The currents can tell. Over one tick the dipole model predicts the move of
the needle from the last trusted pose ``(c0, theta0)`` under the applied
currents; the same currents on the reversed needle ``theta0 + pi`` predict the
opposite move (the force ``M grad(h.B)`` and the torque ``M h x B`` change sign
with ``h``). The observed move (centre shift and turn of the needle's axis, both
independent of which end is called the tip) is compared with both predictions
under gaussian measurement noise; the log-likelihood ratio of "as tracked"
against "reversed" is summed over ticks with exponential forgetting. When it
falls below ``-threshold`` the track's polarity is wrong and the loop reverses
it. A needle held by friction, or one the coils do not move, gives no evidence
either way, as it should.

A third hypothesis catches a localizer that follows something else (a
look-alike edge, a strand of thread): the observed pose does not move at all
while the currents should move the needle. Its evidence is summed the same way
with a higher threshold, and the loop stops when it is reached: a real needle
held by friction breaks free as the integral action raises the command, a
static look-alike never does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from magsuture.control.controller import predict_pose
from magsuture.errors import ConfigError
from magsuture.geometry import angle_difference, needle_endpoints
from magsuture.rig import Rig

__all__ = ["PolarityConfig", "PolarityEvidence", "PolarityMonitor"]


@dataclass(frozen=True)
class PolarityConfig:
    """Parameters of :class:`PolarityMonitor`.

    Parameters
    ----------
    enabled : bool
        Off: the localizer's polarity is never questioned.
    start_prior : bool
        At the first trusted pose, call the end nearer the path's first waypoint the
        tip (a path starts at the needle's tip); the evidence then confirms or
        reverses it.
    position_std_mm : float
        Noise of one tick's observed centre shift (two localizations differenced).
    theta_std_deg : float
        Noise of one tick's observed turn.
    threshold : float
        Summed log-likelihood ratio at which the track counts as reversed
        (e^8 ~ 3000 : 1 against the tracked polarity).
    memory_s : float
        Time constant of the forgetting: old evidence fades so that a track that
        went wrong later is caught as fast as one that started wrong.
    max_tick_evidence : float
        Cap of one tick's contribution, so a single bad localization that passed
        the jump check cannot decide on its own.
    static_threshold : float or None
        Summed log-likelihood ratio of "the measured pose does not move" against the
        better polarity at which the loop stops (None: never).
    """

    enabled: bool = True
    start_prior: bool = True
    position_std_mm: float = 0.15
    theta_std_deg: float = 1.0
    threshold: float = 8.0
    memory_s: float = 5.0
    max_tick_evidence: float = 1.5
    static_threshold: float | None = 25.0

    def __post_init__(self) -> None:
        names = ["position_std_mm", "theta_std_deg", "threshold", "memory_s", "max_tick_evidence"]
        for name in names + (["static_threshold"] if self.static_threshold is not None else []):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"polarity: {name} must be a positive number; got {value}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PolarityEvidence:
    """One tick's verdict.

    Attributes
    ----------
    tick_llr : float
        This tick's log-likelihood ratio, tracked polarity against reversed (positive: as tracked).
    total : float
        The forgetting sum after this tick (reset to ``+threshold`` after a reversal).
    reverse : bool
        The track's polarity is wrong: turn its heading by 180 degrees.
    static_total : float
        The forgetting sum of "the measured pose does not respond to the currents".
    unresponsive : bool
        ``static_total`` reached ``static_threshold``: the localizer follows something
        that is not the needle; stop.
    """

    tick_llr: float
    total: float
    reverse: bool
    static_total: float = 0.0
    unresponsive: bool = False


class PolarityMonitor:
    """Accumulates, tick by tick, whether the tracked heading has tip and tail the right way round.

    Parameters
    ----------
    rig : Rig
        The dipole model that predicts the response to the currents.
    config : PolarityConfig
    """

    def __init__(self, rig: Rig, config: PolarityConfig | None = None) -> None:
        self.rig = rig
        self.config = config or PolarityConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the evidence (a new run)."""
        self.total = 0.0
        self.static_total = 0.0
        self.reversals = 0

    def restart(self) -> None:
        """Forget the evidence gathered on the track before a hold (its reversals still count)."""
        self.total = 0.0
        self.static_total = 0.0

    def start_reversed(self, center_mm: np.ndarray, theta: float, start_mm: np.ndarray, half_length_mm: float) -> bool:
        """Whether the first pose has its tail nearer the path's start than its tip (so it is reversed)."""
        if not (self.config.enabled and self.config.start_prior):
            return False
        tip, tail = needle_endpoints(np.asarray(center_mm, dtype=float), theta, 2.0 * half_length_mm)
        start = np.asarray(start_mm, dtype=float)
        return bool(np.linalg.norm(tail - start) < np.linalg.norm(tip - start))

    def tick_evidence(
        self,
        previous: tuple[np.ndarray, float],
        currents_A: np.ndarray,
        dt_s: float,
        observed: tuple[np.ndarray, float],
    ) -> float:
        """Log-likelihood ratio of one tick: the tracked polarity against the reversed one.

        Parameters
        ----------
        previous : (center_mm (2,), theta)
            The last trusted pose, with the tracked polarity.
        currents_A : numpy.ndarray, shape (K,)
            Currents applied since then.
        dt_s : float
            Time since then.
        observed : (center_mm (2,), theta)
            This tick's trusted pose, its heading continuous with ``previous``.

        Returns
        -------
        float
            Positive when the observed move agrees with the tracked polarity (capped).
        """
        return self._evidence(previous, currents_A, dt_s, observed)[0]

    def _evidence(self, previous, currents_A, dt_s, observed) -> tuple[float, float]:
        """(tracked vs reversed, static vs the better polarity) log-likelihood ratios of one tick, capped."""
        cfg = self.config
        c0 = np.asarray(previous[0], dtype=float)
        th0 = float(previous[1])
        c1 = np.asarray(observed[0], dtype=float)
        turn_obs = float(angle_difference(float(observed[1]), th0))
        move_obs = c1 - c0
        sig_c2 = cfg.position_std_mm**2
        sig_t2 = math.radians(cfg.theta_std_deg) ** 2

        def misfit(theta_assumed: float) -> float:
            pc, pth = predict_pose(self.rig, c0, theta_assumed, currents_A, dt_s)
            move = np.asarray(pc) - c0
            turn = float(angle_difference(pth, theta_assumed))
            return float(np.sum((move_obs - move) ** 2)) / sig_c2 + (turn_obs - turn) ** 2 / sig_t2

        forward, reverse = misfit(th0), misfit(th0 + math.pi)
        still = float(np.sum(move_obs**2)) / sig_c2 + turn_obs**2 / sig_t2
        cap = cfg.max_tick_evidence
        return float(np.clip(0.5 * (reverse - forward), -cap, cap)), float(np.clip(0.5 * (min(forward, reverse) - still), -cap, cap))

    def update(
        self,
        previous: tuple[np.ndarray, float],
        currents_A: np.ndarray,
        dt_s: float,
        observed: tuple[np.ndarray, float],
    ) -> PolarityEvidence:
        """Add one tick's evidence (see :meth:`tick_evidence`); say whether to reverse the track."""
        cfg = self.config
        if not cfg.enabled or not dt_s > 0:
            return PolarityEvidence(0.0, self.total, False)
        llr, static = self._evidence(previous, currents_A, dt_s, observed)
        fade = math.exp(-dt_s / cfg.memory_s)
        self.total = self.total * fade + llr
        # Evidence for "static" may not go below zero: a needle that moved well does not buy credit for later.
        self.static_total = max(0.0, self.static_total * fade + static)
        unresponsive = cfg.static_threshold is not None and self.static_total >= cfg.static_threshold
        if self.total < -cfg.threshold:
            # After reversing, the same evidence speaks for the new polarity.
            self.total = cfg.threshold
            self.reversals += 1
            return PolarityEvidence(llr, self.total, True, self.static_total, unresponsive)
        return PolarityEvidence(llr, self.total, False, self.static_total, unresponsive)
