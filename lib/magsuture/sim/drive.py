"""Joystick-like random driving of the needle around the dish, to generate motion for videos.

A person with a joystick watches the needle and pushes its tip toward a spot,
lets go for a moment, twists it round, picks another spot. :class:`JoystickDriver`
does that with random legs:

* ``move``: drive the tip toward a random target (chosen so that the whole
  needle can sit there) at a random speed, slowing as it arrives;
* ``turn``: turn in place toward a random heading, only where the whole needle
  can swing round inside the workspace;
* ``rest``: all coils off for a while (the needle sits still).

The deflection (a tip velocity in the dish frame, and a turn rate) is low-pass
filtered like a hand on a stick, turned into ``[v; w]`` by the tip kinematics,
into currents by the model's minimum-norm solution, scaled to ``I_max`` and
slew-limited. :func:`random_drive` closes the loop with a :class:`~magsuture.sim.plant.Plant`
and records every tick. Units: SI inside; the config's speeds and distances in mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import angle_difference
from magsuture.rig.dipole import min_norm_currents, motion_matrix, scale_to_limit, tip_to_body_matrix
from magsuture.rig import Rig
from magsuture.sim.plant import Plant, PlantConfig

__all__ = ["DriveConfig", "JoystickDriver", "DriveRecord", "random_drive", "random_start_pose"]


@dataclass(frozen=True)
class DriveConfig:
    """How the simulated joystick driver behaves.

    Parameters
    ----------
    control_rate_hz : float
        Ticks per second (the camera's frame rate in ``msx simulate video``).
    speed_mm_s : tuple of float
        Range of the tip's commanded speed per ``move`` leg.
    turn_rate_deg_s : tuple of float
        Range of the commanded turn rate per ``turn`` leg.
    rest_s : tuple of float
        Range of a ``rest`` leg's length.
    leg_probabilities : tuple of float
        Chances of ``move``, ``turn``, ``rest`` for each new leg.
    arrive_mm : float
        A ``move`` leg ends when the tip is this close to its target.
    approach_gain_per_s : float
        Near the target the speed is ``gain * distance`` (smooth arrival).
    leg_timeout_s : float
        Longest leg (a stuck needle gets a new target).
    smoothing_s : float
        Time constant of the hand's low-pass on the deflection.
    edge_margin_mm : float
        Extra distance kept from the workspace edge when picking targets.
    max_effort : float
        How many times the planned deflection the hand pushes, at most, while the
        needle lags behind (friction, model error).
    effort_time_s : float
        Time for the push to grow by a factor e while the needle lags.
    """

    control_rate_hz: float = 30.0
    speed_mm_s: tuple[float, float] = (2.0, 6.0)
    turn_rate_deg_s: tuple[float, float] = (20.0, 60.0)
    rest_s: tuple[float, float] = (0.5, 2.0)
    leg_probabilities: tuple[float, float, float] = (0.7, 0.2, 0.1)
    arrive_mm: float = 1.5
    approach_gain_per_s: float = 1.0
    leg_timeout_s: float = 20.0
    smoothing_s: float = 0.4
    edge_margin_mm: float = 2.0
    max_effort: float = 8.0
    effort_time_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.control_rate_hz > 0:
            raise InputError(f"drive: control_rate_hz must be positive; got {self.control_rate_hz}")
        for name in ("speed_mm_s", "turn_rate_deg_s", "rest_s"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise InputError(f"drive: {name} must be a range (low, high) with 0 <= low <= high; got {(lo, hi)}")
        p = np.asarray(self.leg_probabilities, dtype=float)
        if p.shape != (3,) or np.any(p < 0) or not p.sum() > 0:
            raise InputError(f"drive: leg_probabilities must be three non-negative weights; got {self.leg_probabilities}")


def _target_radius_m(rig: Rig, config: DriveConfig) -> float:
    """Radius within which the needle's centre (or a tip target) keeps the whole needle inside."""
    return max(rig.workspace_radius_m - 0.5 * rig.needle_length_m - config.edge_margin_mm * 1e-3, 0.0)


def _uniform_in_disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    rho = radius * math.sqrt(rng.uniform())
    phi = rng.uniform(-math.pi, math.pi)
    return np.array([rho * math.cos(phi), rho * math.sin(phi)])


def random_start_pose(rng: np.random.Generator, rig: Rig, config: DriveConfig | None = None) -> tuple[np.ndarray, float]:
    """A random centre (m) and heading (rad) with the whole needle inside the workspace."""
    config = DriveConfig() if config is None else config
    return _uniform_in_disc(rng, _target_radius_m(rig, config)), float(rng.uniform(-math.pi, math.pi))


class JoystickDriver:
    """Closed-loop random driving: call :meth:`currents` once per tick with the observed pose.

    Parameters
    ----------
    rig : Rig
        The nominal rig (the driver uses the controller's dipole model).
    config : DriveConfig
    rng : numpy.random.Generator
    """

    def __init__(self, rig: Rig, config: DriveConfig | None = None, *, rng: np.random.Generator) -> None:
        self.rig = rig
        self.config = DriveConfig() if config is None else config
        self.rng = rng
        self._radius = _target_radius_m(rig, self.config)
        self._leg = "rest"
        self._leg_end = 0.0
        self._target = np.zeros(2)
        self._speed = 0.0
        self._turn_to = 0.0
        self._turn_rate = 0.0
        self._deflection = np.zeros(3)  # filtered (tip vx, tip vy in m/s, turn rate in rad/s)
        self._currents = np.zeros(rig.n_coils)
        self._effort = 1.0
        self._last_tip: np.ndarray | None = None
        self._last_theta = 0.0

    @property
    def leg(self) -> str:
        """The current leg: ``move``, ``turn`` or ``rest``."""
        return self._leg

    def _new_leg(self, t: float, centre: np.ndarray, theta: float) -> None:
        cfg = self.config
        p = np.asarray(cfg.leg_probabilities, dtype=float)
        kind = ("move", "turn", "rest")[int(self.rng.choice(3, p=p / p.sum()))]
        if kind == "turn" and np.linalg.norm(centre) > self._radius:
            kind = "move"  # too near the rim to swing the needle round
        self._leg = kind
        if kind == "move":
            self._target = _uniform_in_disc(self.rng, self._radius)
            self._speed = self.rng.uniform(*cfg.speed_mm_s) * 1e-3
            self._leg_end = t + cfg.leg_timeout_s
        elif kind == "turn":
            self._turn_to = float(self.rng.uniform(-math.pi, math.pi))
            self._turn_rate = math.radians(self.rng.uniform(*cfg.turn_rate_deg_s))
            self._leg_end = t + cfg.leg_timeout_s
        else:
            self._leg_end = t + self.rng.uniform(*cfg.rest_s)

    def _leg_done(self, t: float, tip: np.ndarray, theta: float) -> bool:
        if t >= self._leg_end:
            return True
        if self._leg == "move":
            return bool(np.linalg.norm(self._target - tip) < self.config.arrive_mm * 1e-3)
        if self._leg == "turn":
            return abs(angle_difference(self._turn_to, theta)) < math.radians(3.0)
        return False

    def _update_effort(self, tip: np.ndarray, theta: float, dt: float) -> None:
        # A person pushes the stick further while the needle lags what they asked for
        # (stiction, a weak spot of the field) and eases off once it follows.
        cfg = self.config
        if self._last_tip is not None and self._leg != "rest":
            seen = np.linalg.norm(tip - self._last_tip) / dt
            wanted = float(np.linalg.norm(self._deflection[:2]))
            if self._leg == "turn":
                seen = abs(angle_difference(theta, self._last_theta)) / dt * 0.5 * self.rig.needle_length_m
                wanted = abs(self._deflection[2]) * 0.5 * self.rig.needle_length_m
            grow = math.exp(dt / cfg.effort_time_s)
            if seen < 0.5 * wanted:
                self._effort = min(self._effort * grow, cfg.max_effort)
            else:
                self._effort = max(self._effort / grow, 1.0)
        else:
            self._effort = 1.0
        self._last_tip, self._last_theta = tip, theta

    def currents(self, t_s: float, centre_m: np.ndarray, theta: float) -> np.ndarray:
        """Coil currents (K,) in amperes for this tick, given the pose seen now.

        Parameters
        ----------
        t_s : float
            Time of the tick.
        centre_m : array_like, shape (2,)
            Observed needle centre.
        theta : float
            Observed heading, radians.
        """
        rig, cfg = self.rig, self.config
        centre = np.asarray(centre_m, dtype=float)
        half = 0.5 * rig.needle_length_m
        tip = centre + half * np.array([math.cos(theta), math.sin(theta)])
        if self._leg_done(t_s, tip, theta):
            self._new_leg(t_s, centre, theta)
        raw = np.zeros(3)
        if self._leg == "move":
            to_target = self._target - tip
            dist = float(np.linalg.norm(to_target))
            speed = min(self._speed, cfg.approach_gain_per_s * dist)
            if dist > 0:
                raw[:2] = speed * to_target / dist
        elif self._leg == "turn":
            error = angle_difference(self._turn_to, theta)
            raw[2] = math.copysign(min(self._turn_rate, cfg.approach_gain_per_s * abs(error)), error)
        dt = 1.0 / cfg.control_rate_hz
        alpha = 1.0 - math.exp(-dt / cfg.smoothing_s)
        self._deflection = self._deflection + alpha * (raw - self._deflection)
        self._update_effort(tip, theta, dt)
        if self._leg == "rest":
            target_currents = np.zeros(rig.n_coils)
            self._deflection[:] = 0.0
        else:
            v_w = tip_to_body_matrix(theta, rig.needle_length_m) @ self._deflection[:2]
            if self._leg == "turn":
                v_w = np.array([0.0, self._deflection[2]])
            v_w = self._effort * v_w
            g = motion_matrix(rig, centre, theta)
            target_currents = scale_to_limit(
                min_norm_currents(g, v_w, half_length_m=half), rig.current_limit_A
            )
        step = rig.slew_limit_A_per_s * dt
        self._currents = self._currents + np.clip(target_currents - self._currents, -step, step)
        return self._currents.copy()


@dataclass(frozen=True)
class DriveRecord:
    """What :func:`random_drive` did, one row per tick (SI).

    ``centre_m``/``theta``/``tip_m``/``tail_m`` are the true pose at ``t_s``;
    ``currents_A`` is what was commanded during ``[t_s, t_s + 1/rate)`` and
    ``leg`` which kind of leg the driver was in.
    """

    t_s: np.ndarray
    centre_m: np.ndarray
    theta: np.ndarray
    tip_m: np.ndarray
    tail_m: np.ndarray
    currents_A: np.ndarray
    wall_contact: np.ndarray
    leg: np.ndarray


def random_drive(
    rng: np.random.Generator,
    rig: Rig,
    *,
    duration_s: float,
    config: DriveConfig | None = None,
    plant: Plant | None = None,
    plant_config: PlantConfig | None = None,
    centre_m: np.ndarray | None = None,
    theta: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DriveRecord:
    """Drive the simulated needle around the dish like a lab's joystick, and record it.

    Parameters
    ----------
    rng : numpy.random.Generator
        Drives every random choice (start pose, legs, and a new plant's mismatch).
    rig : Rig
    duration_s : float
        Length of the recording; ``round(duration_s * rate)`` ticks.
    config : DriveConfig, optional
    plant : Plant, optional
        An existing plant to drive (its pose is the start pose); by default a new
        one with ``plant_config`` (default :class:`PlantConfig`) at ``centre_m``,
        ``theta`` or a random pose.
    progress : callable, optional
        Called as ``progress(done, total)`` after each tick.

    Returns
    -------
    DriveRecord
    """
    config = DriveConfig() if config is None else config
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"random_drive: duration_s must be positive; got {duration_s}")
    if plant is None:
        start_c, start_th = random_start_pose(rng, rig, config)
        plant = Plant(
            rig, plant_config, rng=rng,
            centre_m=start_c if centre_m is None else centre_m,
            theta=start_th if theta is None else float(theta),
        )
    driver = JoystickDriver(rig, config, rng=rng)
    n = max(1, int(round(duration_s * config.control_rate_hz)))
    dt = 1.0 / config.control_rate_hz
    k = rig.n_coils
    t = np.empty(n)
    centre = np.empty((n, 2))
    th = np.empty(n)
    tips = np.empty((n, 2))
    tails = np.empty((n, 2))
    cur = np.empty((n, k))
    contact = np.empty(n, dtype=bool)
    legs = np.empty(n, dtype="U4")
    state = plant.state
    for i in range(n):
        t[i], centre[i], th[i] = state.time_s, state.centre_m, state.theta
        tips[i], tails[i], contact[i] = state.tip_m, state.tail_m, state.wall_contact
        cur[i] = driver.currents(state.time_s, state.centre_m, state.theta)
        legs[i] = driver.leg
        state = plant.step(cur[i], dt)
        if progress is not None:
            progress(i + 1, n)
    return DriveRecord(t, centre, th, tips, tails, cur, contact, legs)
