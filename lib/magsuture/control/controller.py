"""Tip-tracking control (paper Sec. IV-B): from a measured pose and the reference to coil currents.

One control step, in this order::

    e      = r_des - r_tip                          tip error, r_tip = r + (l/2) h
    u      = sat(k e + k_i z, feedback_limit) + r_des_dot   desired tip velocity (z = integral of e)
    u      = sat(u, tip_speed_limit)                speed cap
    [v; w] = T(th)^-1 u                             tip kinematics, T^-1 = [[c, s], [-(2/l) s, (2/l) c]]
    I      = g(r, th)^+ [v; w]                      damped minimum-norm currents (dipole model)
    I      = I * min(1, I_max / max|I_k|)           scale the whole vector: keeps the motion's direction
    I      = I_prev + a (I - I_prev)                slew limit, a = min(1, S dt / max|dI_k|)

The integral term ``k_i z`` is not in the paper. Coulomb friction makes a
proportional law lag a moving reference by ``(F_kinetic / c_t) / k`` (friction
as a speed, over the gain), which is most of the paper's 2.6-3.7 mm on
hardware; an integral of the tip error removes that steady lag. It is
conditionally integrated (anti-windup): ``z`` stops growing while the
feedback term is saturated, and ``|k_i z|`` is kept below the feedback limit.
``integral_gain_per_s2 = 0`` gives the paper's law exactly.

``sat(x, c)`` shrinks a vector to length ``c`` without turning it, so a jump in
the localization (a flipped heading moves the tip estimate by a needle length)
moves the currents by a bounded amount rather than by a spike.

The needle is nonholonomic: its centre moves only along its axis and it turns.
The tip, ``l/2`` ahead of the centre, is nonetheless fully actuated, because
``det T = l/2 != 0``: a sideways tip velocity becomes a pure turn ``w = (2/l) h x u``
toward the side the path lies on, a forward one a push ``v = h . u``. The body
heading is not controlled; with the angle ``phi`` from ``h`` to ``u`` it obeys
``phi_dot = -(2/l) |u| sin(phi)`` for a steady ``u``, so it swings into line
behind a tip that leads (``phi -> 0``) and away from one that must go backwards
(``phi = pi`` is unstable). What happens when the tip must go backwards is the
paper's unstated choice, made here by :attr:`ControllerConfig.reverse`:

``"allow"`` (the paper's law, exact inversion)
    The needle backs up tail first while it slowly swings round; the tip
    follows the path exactly.
``"turn"``
    The needle never moves tail first (``v >= 0``): it turns toward the path
    at the demanded tip speed, and pushes again once the path lies ahead. The
    tip leaves the path during the turn (up to a needle length at a full
    reversal), which is what a real needle in tissue would have to do.

Inputs are in the dish frame in millimetres (as localizers and paths give
them); the physics (:mod:`magsuture.rig.dipole`) is evaluated in SI.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from magsuture.control.reference import ReferenceSample
from magsuture.errors import ConfigError
from magsuture.geometry import wrap_angle
from magsuture.rig.dipole import heading_vector, min_norm_currents, motion_matrix, scale_to_limit, tip_to_body_matrix
from magsuture.rig import Rig

__all__ = ["ControllerConfig", "ControlOutput", "TipController", "saturate", "predict_pose", "REVERSE_POLICIES"]

_MM = 1e-3
REVERSE_POLICIES = ("allow", "turn")


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and limits of the tip-tracking controller.

    Parameters
    ----------
    gain_per_s : float
        ``k`` of ``u = k e + r_des_dot``, 1/s. With a 30 Hz loop ``k dt = 0.067``:
        well inside the discrete loop's stability bound ``k dt < 2``, and it
        passes localization noise with a gain of about ``sqrt(k dt / 2) = 0.18``.
    feedback_limit_mm_s : float
        Largest ``|k e|``: the feedback term saturates at this tip speed.
    tip_speed_limit_mm_s : float
        Largest commanded tip speed ``|u|`` (feedforward plus feedback).
    reverse : {"allow", "turn"}
        What to do when the tip must move backwards (see the module docstring).
    integral_gain_per_s2 : float
        ``k_i`` of the integral term against friction's steady lag, 1/s^2
        (0, with ``gain_per_s`` 1 and ``friction_compensation`` 0: the paper's
        proportional-plus-feedforward law, ``configs/paper-law.yaml``).
    friction_compensation : float
        Fraction of the rig's sliding friction added to the asked body velocities
        (Coulomb feedforward: ``v + c f / c_t sat(v / ramp)``, likewise ``w``), so that
        the dipole model's currents move a sliding needle as asked; 0: none (the paper).
    friction_ramp_mm_s : float
        Axial speed (tip speed for the turn) over which the feedforward grows to its full
        value: a smooth sign, so that noise about a zero command does not chatter the currents.
    damping : float
        Largest damping ``lambda`` of the pseudo-inverse, (m/s)/A of tip speed.
    damping_threshold : float
        Smallest singular value of ``g`` (tip units) below which damping starts.
    current_limit_A : float or None
        ``I_max``; None takes the rig's.
    slew_limit_A_per_s : float or None
        Largest change of any coil current per second; None takes the rig's.
    """

    gain_per_s: float = 2.0
    feedback_limit_mm_s: float = 4.0
    tip_speed_limit_mm_s: float = 6.0
    reverse: str = "allow"
    integral_gain_per_s2: float = 1.0
    friction_compensation: float = 1.0
    friction_ramp_mm_s: float = 0.2
    damping: float = 2.0e-5
    damping_threshold: float = 5.0e-5
    current_limit_A: float | None = None
    slew_limit_A_per_s: float | None = None

    def __post_init__(self) -> None:
        if self.reverse not in REVERSE_POLICIES:
            raise ConfigError(f"controller: reverse must be one of {REVERSE_POLICIES}; got {self.reverse!r}")
        for name in ("gain_per_s", "feedback_limit_mm_s", "tip_speed_limit_mm_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"controller: {name} must be a positive number; got {value}")
        for name in ("current_limit_A", "slew_limit_A_per_s"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ConfigError(f"controller: {name} must be positive or None; got {value}")
        if not (np.isfinite(self.integral_gain_per_s2) and self.integral_gain_per_s2 >= 0):
            raise ConfigError(f"controller: integral_gain_per_s2 must be >= 0; got {self.integral_gain_per_s2}")
        if not (np.isfinite(self.friction_compensation) and self.friction_compensation >= 0):
            raise ConfigError(f"controller: friction_compensation must be >= 0; got {self.friction_compensation}")
        if not (np.isfinite(self.friction_ramp_mm_s) and self.friction_ramp_mm_s > 0):
            raise ConfigError(f"controller: friction_ramp_mm_s must be positive; got {self.friction_ramp_mm_s}")
        if self.damping < 0 or self.damping_threshold < 0:
            raise ConfigError("controller: damping and damping_threshold must be non-negative")

    def to_dict(self) -> dict:
        """Plain mapping (for the servo log's ``gains`` attribute)."""
        return asdict(self)


@dataclass(frozen=True)
class ControlOutput:
    """One control step's result.

    Attributes
    ----------
    currents_A : numpy.ndarray, shape (K,)
        Currents to command, after current scaling and slew limiting.
    tip_mm, tip_error_mm : numpy.ndarray, shape (2,)
        Tip position used and ``r_des - r_tip``.
    tip_velocity_mm_s : numpy.ndarray, shape (2,)
        Commanded tip velocity ``u`` after both caps.
    v_m_s, w_rad_s : float
        Body velocities asked of the allocation (with the friction feedforward, before current scaling).
    feedback_saturated, speed_capped, reversing : bool
        Whether ``|k e|`` hit its limit, ``|u|`` hit the speed cap, and the
        ``"turn"`` policy replaced a backwards push by a turn.
    current_scale : float
        Factor in (0, 1] that the current limit applied to the whole vector.
    slew_limited : bool
        Whether the slew limit shortened the step.
    """

    currents_A: np.ndarray
    tip_mm: np.ndarray
    tip_error_mm: np.ndarray
    tip_velocity_mm_s: np.ndarray
    v_m_s: float
    w_rad_s: float
    feedback_saturated: bool
    speed_capped: bool
    reversing: bool
    current_scale: float
    slew_limited: bool

    @property
    def saturated(self) -> bool:
        """True when any limit changed the command (feedback, speed, current or slew)."""
        return self.feedback_saturated or self.speed_capped or self.current_scale < 1.0 or self.slew_limited


def saturate(vector: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    """Shrink ``vector`` (shape (n,)) to length ``limit`` if longer, keeping its direction."""
    vector = np.asarray(vector, dtype=float)
    norm = float(np.linalg.norm(vector))
    if norm > limit:
        return vector * (limit / norm), True
    return vector, False


def predict_pose(
    rig: Rig, center_mm: np.ndarray, theta: float, currents_A: np.ndarray, dt_s: float, *, friction_scale: float = 1.0
) -> tuple[np.ndarray, float]:
    """Where the dipole model says currents ``currents_A`` take the needle in ``dt_s`` (midpoint rule).

    Used to coast through frames without a localization, to judge whether a new
    measurement jumped implausibly, and to tell a needle from a still look-alike.
    The rig's Coulomb friction is a deadzone on the drive: the axial speed is
    ``sign(v) max(|v| - f / c_t, 0)`` with ``v = h.F / c_t`` and ``f`` the friction
    force, the angular speed likewise with the friction torque. Without it the
    model runs ahead of a needle held by stiction (a slow command that only the
    integral action lifts past the breakaway moves the needle not at all).

    Parameters
    ----------
    rig : Rig
    center_mm : array_like, shape (2,)
    theta : float
        Heading, radians.
    currents_A : array_like, shape (K,)
    dt_s : float
    friction_scale : float
        Multiplies the rig's sliding friction: 1 the best estimate of a moving needle,
        ``rig.breakaway_ratio`` the least motion a resting one certainly makes, 0 none.

    Returns
    -------
    center_mm : numpy.ndarray, shape (2,)
    theta : float
    """
    r = np.asarray(center_mm, dtype=float) * _MM
    i = np.asarray(currents_A, dtype=float)
    v_stick = friction_scale * rig.friction_force_N / rig.drag_translation_N_s_per_m
    w_stick = friction_scale * rig.friction_torque_N_m / rig.drag_rotation_N_m_s_per_rad

    def rates(r_m: np.ndarray, th: float) -> tuple[np.ndarray, float]:
        v, w = motion_matrix(rig, r_m, th) @ i
        v = math.copysign(max(abs(float(v)) - v_stick, 0.0), v)
        w = math.copysign(max(abs(float(w)) - w_stick, 0.0), w)
        return heading_vector(th) * v, w

    dr1, dth1 = rates(r, theta)
    dr2, dth2 = rates(r + 0.5 * dt_s * dr1, theta + 0.5 * dt_s * dth1)
    return (r + dt_s * dr2) / _MM, float(wrap_angle(theta + dt_s * dth2))


class TipController:
    """The paper's tip-tracking law with saturations, on the rig's dipole model.

    Parameters
    ----------
    rig : Rig
        Coils, needle and limits (the controller's model; the plant may differ).
    config : ControllerConfig
    """

    def __init__(self, rig: Rig, config: ControllerConfig | None = None) -> None:
        self.rig = rig
        self.config = config or ControllerConfig()
        self.current_limit_A = float(self.config.current_limit_A or rig.current_limit_A)
        self.slew_limit_A_per_s = float(self.config.slew_limit_A_per_s or rig.slew_limit_A_per_s)
        self.half_length_mm = rig.needle_length_m / _MM / 2.0
        self._last = np.zeros(rig.n_coils)
        self._integral = np.zeros(2)

    @property
    def last_currents_A(self) -> np.ndarray:
        """The currents of the latest step (zero after :meth:`reset`)."""
        return self._last.copy()

    def reset(self, currents_A: np.ndarray | None = None) -> None:
        """Forget the slew state; the next step ramps from ``currents_A`` (default zero)."""
        self._last = np.zeros(self.rig.n_coils) if currents_A is None else np.asarray(currents_A, dtype=float).copy()
        self._integral = np.zeros(2)

    def tip_of(self, center_mm: np.ndarray, theta: float) -> np.ndarray:
        """``r_tip = r + (l/2) h`` in mm."""
        return np.asarray(center_mm, dtype=float) + self.half_length_mm * heading_vector(theta)

    def allocate(self, center_mm: np.ndarray, theta: float, v_m_s: float, w_rad_s: float) -> np.ndarray:
        """Damped minimum-norm currents for body velocities ``(v, w)`` at a pose (not limited)."""
        g = motion_matrix(self.rig, np.asarray(center_mm, dtype=float) * _MM, theta)
        return min_norm_currents(
            g,
            np.array([v_m_s, w_rad_s]),
            half_length_m=self.rig.needle_length_m / 2.0,
            damping=self.config.damping,
            threshold=self.config.damping_threshold,
        )

    def body_velocity(self, theta: float, tip_velocity_mm_s: np.ndarray) -> tuple[float, float, bool]:
        """``(v m/s, w rad/s, reversing)`` for a tip velocity, applying the reverse policy."""
        u = np.asarray(tip_velocity_mm_s, dtype=float) * _MM
        v, w = tip_to_body_matrix(theta, self.rig.needle_length_m) @ u
        if self.config.reverse == "turn" and v < 0:
            speed = float(np.linalg.norm(u))
            cross = float(np.cos(theta) * u[1] - np.sin(theta) * u[0])
            # At an exact reversal h x u = 0 and either way round is as short; turn CCW.
            side = 1.0 if cross >= 0 else -1.0
            return 0.0, side * speed / (self.rig.needle_length_m / 2.0), True
        return float(v), float(w), False

    def compensate_friction(self, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
        """Body velocities to ask of the frictionless allocation so that a sliding needle moves at ``(v, w)``."""
        c = self.config.friction_compensation
        if c <= 0:
            return v_m_s, w_rad_s
        rig, half = self.rig, self.rig.needle_length_m / 2.0
        ramp_v = self.config.friction_ramp_mm_s * _MM
        v_f = c * rig.friction_force_N / rig.drag_translation_N_s_per_m
        w_f = c * rig.friction_torque_N_m / rig.drag_rotation_N_m_s_per_rad
        v = v_m_s + v_f * float(np.clip(v_m_s / ramp_v, -1.0, 1.0))
        w = w_rad_s + w_f * float(np.clip(w_rad_s * half / ramp_v, -1.0, 1.0))
        return v, w

    def max_tip_speed_mm_s(self, center_mm: np.ndarray, theta: float, direction: np.ndarray) -> float:
        """Fastest tip speed along ``direction`` the allocation reaches within ``I_max`` at a pose, mm/s.

        The allocation is linear in the tip velocity, so one unit solve gives it:
        ``I_max / max_k |I_k(unit tip velocity)|``.
        """
        d = np.asarray(direction, dtype=float)
        d = d / np.linalg.norm(d)
        v, w = tip_to_body_matrix(theta, self.rig.needle_length_m) @ (d * _MM)
        unit = self.allocate(center_mm, theta, float(v), float(w))  # currents per mm/s
        peak = float(np.max(np.abs(unit)))
        return np.inf if peak == 0 else self.current_limit_A / peak

    def step(self, center_mm: np.ndarray, theta: float, reference: ReferenceSample, dt_s: float) -> ControlOutput:
        """One control step from a pose (measured or predicted) and the reference.

        Parameters
        ----------
        center_mm : array_like, shape (2,)
            Needle centre, dish frame.
        theta : float
            Heading tail -> tip, radians.
        reference : ReferenceSample
        dt_s : float
            Time since the previous step (for the slew limit).
        """
        cfg = self.config
        tip = self.tip_of(center_mm, theta)
        error = np.asarray(reference.position_mm, dtype=float) - tip
        ki = cfg.integral_gain_per_s2
        if ki > 0:
            # Conditional integration: no growth while the proportional term alone saturates.
            if np.linalg.norm(cfg.gain_per_s * error) < cfg.feedback_limit_mm_s:
                self._integral = self._integral + error * max(float(dt_s), 0.0)
            self._integral, _ = saturate(self._integral, cfg.feedback_limit_mm_s / ki)
        feedback, fb_sat = saturate(cfg.gain_per_s * error + ki * self._integral, cfg.feedback_limit_mm_s)
        u, capped = saturate(feedback + np.asarray(reference.velocity_mm_s, dtype=float), cfg.tip_speed_limit_mm_s)
        v, w, reversing = self.body_velocity(theta, u)
        v, w = self.compensate_friction(v, w)
        raw = self.allocate(center_mm, theta, v, w)
        scaled = scale_to_limit(raw, self.current_limit_A)
        peak = float(np.max(np.abs(raw)))
        scale = self.current_limit_A / peak if peak > self.current_limit_A else 1.0
        step = scaled - self._last
        max_step = self.slew_limit_A_per_s * max(float(dt_s), 0.0)
        biggest = float(np.max(np.abs(step)))
        slew_limited = biggest > max_step
        # One factor for every coil: each respects its slew limit and the change keeps its direction.
        currents = self._last + step * (max_step / biggest) if slew_limited else scaled
        self._last = currents.copy()
        return ControlOutput(
            currents_A=currents,
            tip_mm=tip,
            tip_error_mm=error,
            tip_velocity_mm_s=u,
            v_m_s=v,
            w_rad_s=w,
            feedback_saturated=fb_sat,
            speed_capped=capped,
            reversing=reversing,
            current_scale=scale,
            slew_limited=slew_limited,
        )
