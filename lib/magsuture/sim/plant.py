"""The simulated needle: a ground-truth plant that is deliberately NOT the controller's model.

What differs from :mod:`magsuture.rig.dipole` (``docs/design.md``, "The simulated plant is not
the controller's model": a simulation that shows far less error than the paper's 2.6-3.7 mm
is missing friction and model error):

* **Finite coils** (``field_model="finite"``): each coil is a solenoid of the rig's
  radius, length and turns (:mod:`magsuture.sim.finite_coil`), not a point dipole.
  With the default rig the dipole's field is off by ~2 % at the dish centre and
  ~23 % at the rim nearest a coil, its gradient by ~3 % and ~50 %.
* **Extended magnet**: the needle's moment is spread over its 21 mm magnet column,
  sampled by ``magnet_samples`` point dipoles; force and torque are summed about
  the needle's centre.
* **Parameter mismatch**: ``m_k``, ``M``, ``c_t`` and ``c_r`` are multiplied by factors
  drawn once from ``1 + mismatch_scale * U(-1, 1)``.
* **Coulomb friction with stiction** on the axial, lateral and rotational motion:
  a stuck degree of freedom stays put while its driving force (torque) is at most
  the static level; a moving one feels the kinetic level against its motion and
  sticks again when the drive falls below it. The defaults are friction of a
  ~50 mg needle (net of buoyancy) on the dish floor with ``mu_k ~ 0.15`` (wet
  steel on polystyrene; the coils' vertical pull adds to the load):
  kinetic 6.7e-5 N (the force that drives 1.5 mm/s through ``c_t``), static 1.5x
  that; torques are the same forces times ``l/4`` (a rod pivoting about its
  middle on a uniform load). Calibrated so that the paper's proportional law
  (k = 1/s) lags its 0.2 mm/s running suture by about 2 mm before localization
  and model error add theirs. One coil at 10 A (3.8e-4 N at the centre) still drives ~7 mm/s, but a 0.2 mm/s
  feed-forward alone is far below breakaway: slow commands stick and slip
  until the feedback term has grown.
* **Lateral motion**: a drag ``lateral_drag_ratio`` times the axial one (default 10)
  and lateral friction ``lateral_friction_ratio`` times the axial one, instead of
  the model's hard constraint. Why: the constraint is the paper's *assumption*
  (a slender needle lying on the floor, where sideways motion means ploughing
  through the medium and rubbing along its whole length); in free fluid the
  slender-body ratio would be only ~2. A large finite ratio keeps the needle
  moving mostly along its axis, as observed, while the sideways component of
  the force still causes a small slip the controller does not expect. Set
  ``nonholonomic=True`` for the exact constraint.
* Optional slow drift (an Ornstein-Uhlenbeck force and torque, e.g. convection in
  the medium) and white process noise on the pose.
* **Wall contact**: the needle's tip and tail stay inside the dish (rim minus
  half the needle's diameter); an endpoint that would leave is projected back by
  translating the needle, which removes the outward velocity.
* Coil currents that can only change at the rig's slew limit and saturate at
  ``I_max`` coil by coil, as an amplifier does.

Integration: fixed substeps of ``substep_s`` (1 ms, 17-33x the 30-60 Hz control
rate). The motion is first order (no inertia, Reynolds number << 1), so each
substep is an explicit Euler step of ``x_dot = f(x, I)`` with the stick/slip
state machine deciding each velocity; at <= 0.03 mm and <= 0.3 degrees per
substep the O(dt) error is far below the field model's.

Units: SI (metres, radians, amperes, seconds, newtons).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import NEEDLE_DIAMETER_MM
from magsuture.rig.dipole import coil_field_per_ampere, cross2, heading_vector
from magsuture.rig import Rig
from magsuture.sim.finite_coil import solenoid_field_per_ampere

__all__ = ["FIELD_MODELS", "PlantConfig", "PlantState", "Plant", "magnet_sample_offsets"]

FIELD_MODELS = ("dipole", "finite")

# Kinetic friction force whose drag-equivalent speed is 1.5 mm/s with the default c_t.
_KINETIC_N = 6.7e-5
_QUARTER_NEEDLE_M = 0.0235 / 4.0


@dataclass(frozen=True)
class PlantConfig:
    """Every switch of the simulated plant; the defaults are the "honest" ground truth.

    Parameters
    ----------
    field_model : {"finite", "dipole"}
        Finite solenoids, or the controller's own point dipoles.
    coil_quadrature_points : int
        Current loops per solenoid (Gauss-Legendre nodes along the winding).
    magnet_samples : int
        Point dipoles along the magnet column (1 = a point dipole at the centre).
    mismatch_scale : float
        Half-width of the uniform relative perturbation of ``m_k``, ``M``, ``c_t``, ``c_r``.
    friction : bool
        Coulomb friction with stiction on or off.
    static_friction_N, kinetic_friction_N : float
        Axial breakaway and sliding friction forces.
    static_friction_torque_N_m, kinetic_friction_torque_N_m : float
        Rotational breakaway and sliding friction torques.
    nonholonomic : bool
        Forbid sideways motion exactly (the model's constraint) instead of the
        anisotropic drag below.
    lateral_drag_ratio : float
        Sideways drag over axial drag.
    lateral_friction_ratio : float
        Sideways friction (static and kinetic) over axial friction.
    drift_force_N, drift_torque_N_m : float
        Stationary standard deviation of a slow random disturbance force (per
        axis, dish frame) and torque; 0 disables.
    drift_time_constant_s : float
        Correlation time of the disturbance.
    position_noise_m_per_sqrt_s, heading_noise_rad_per_sqrt_s : float
        White process noise on the pose (random-walk intensity).
    wall_contact : bool
        Keep the needle's endpoints inside the dish.
    limit_currents : bool
        Apply the rig's slew limit and per-coil ``I_max`` saturation to the
        commanded currents (as an amplifier would).
    substep_s : float
        Integration step.
    gradient_step_m : float
        Central-difference step for the finite coils' field gradient.
    """

    field_model: str = "finite"
    coil_quadrature_points: int = 12
    magnet_samples: int = 7
    mismatch_scale: float = 0.1
    friction: bool = True
    static_friction_N: float = 1.5 * _KINETIC_N
    kinetic_friction_N: float = _KINETIC_N
    static_friction_torque_N_m: float = 1.5 * _KINETIC_N * _QUARTER_NEEDLE_M
    kinetic_friction_torque_N_m: float = _KINETIC_N * _QUARTER_NEEDLE_M
    nonholonomic: bool = False
    lateral_drag_ratio: float = 10.0
    lateral_friction_ratio: float = 3.0
    drift_force_N: float = 0.0
    drift_torque_N_m: float = 0.0
    drift_time_constant_s: float = 10.0
    position_noise_m_per_sqrt_s: float = 0.0
    heading_noise_rad_per_sqrt_s: float = 0.0
    wall_contact: bool = True
    limit_currents: bool = True
    substep_s: float = 1.0e-3
    gradient_step_m: float = 1.0e-5

    def __post_init__(self) -> None:
        if self.field_model not in FIELD_MODELS:
            raise InputError(f"plant: field_model must be one of {', '.join(FIELD_MODELS)}; got {self.field_model!r}")
        if int(self.magnet_samples) < 1 or int(self.coil_quadrature_points) < 1:
            raise InputError("plant: magnet_samples and coil_quadrature_points must be >= 1")
        for name in (
            "mismatch_scale", "static_friction_N", "kinetic_friction_N", "static_friction_torque_N_m",
            "kinetic_friction_torque_N_m", "drift_force_N", "drift_torque_N_m",
            "position_noise_m_per_sqrt_s", "heading_noise_rad_per_sqrt_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"plant: {name} must be a non-negative number; got {value}")
        if not self.mismatch_scale < 1:
            raise InputError(f"plant: mismatch_scale must be below 1 (factors stay positive); got {self.mismatch_scale}")
        for name in ("lateral_drag_ratio", "lateral_friction_ratio", "drift_time_constant_s", "substep_s", "gradient_step_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"plant: {name} must be a positive number; got {value}")
        if self.static_friction_N < self.kinetic_friction_N or self.static_friction_torque_N_m < self.kinetic_friction_torque_N_m:
            raise InputError("plant: static friction must be at least the kinetic friction")

    @classmethod
    def ideal(cls, rig: Rig | None = None) -> "PlantConfig":
        """The controller's own model: dipoles, point magnet, exact parameters, no noise.

        With ``rig``, the rig's own friction (its sliding level, and the breakaway at
        ``breakaway_ratio`` times it); without, or for a frictionless rig, none.
        """
        if rig is None or (rig.friction_force_N == 0 and rig.friction_torque_N_m == 0):
            return cls(
                field_model="dipole", magnet_samples=1, mismatch_scale=0.0, friction=False,
                nonholonomic=True, limit_currents=False,
            )
        ratio = rig.breakaway_ratio
        return cls(
            field_model="dipole", magnet_samples=1, mismatch_scale=0.0, friction=True,
            kinetic_friction_N=rig.friction_force_N, static_friction_N=ratio * rig.friction_force_N,
            kinetic_friction_torque_N_m=rig.friction_torque_N_m, static_friction_torque_N_m=ratio * rig.friction_torque_N_m,
            nonholonomic=True, limit_currents=False,
        )


@dataclass(frozen=True)
class PlantState:
    """A snapshot of the simulated needle (SI).

    Parameters
    ----------
    time_s : float
    centre_m : numpy.ndarray, shape (2,)
        Midpoint of the full needle, dish frame.
    theta : float
        Heading (tail to tip), radians, wrapped to (-pi, pi].
    currents_A : numpy.ndarray, shape (K,)
        Currents the coils actually carry (after slew and saturation).
    velocity_m_s : numpy.ndarray, shape (2,)
        Centre velocity over the last substep (after wall contact).
    angular_velocity_rad_s : float
    stuck : tuple of bool
        Whether axial, lateral and rotational motion were held by stiction.
    wall_contact : bool
        Whether an endpoint touched the rim in the last substep.
    needle_length_m : float
    """

    time_s: float
    centre_m: np.ndarray
    theta: float
    currents_A: np.ndarray
    velocity_m_s: np.ndarray
    angular_velocity_rad_s: float
    stuck: tuple[bool, bool, bool]
    wall_contact: bool
    needle_length_m: float = field(repr=False)

    @property
    def heading(self) -> np.ndarray:
        """(2,) unit vector tail to tip."""
        return heading_vector(self.theta)

    @property
    def tip_m(self) -> np.ndarray:
        """(2,) tip position."""
        return self.centre_m + 0.5 * self.needle_length_m * self.heading

    @property
    def tail_m(self) -> np.ndarray:
        """(2,) tail position."""
        return self.centre_m - 0.5 * self.needle_length_m * self.heading


def magnet_sample_offsets(column_length_m: float, samples: int) -> np.ndarray:
    """(N,) axial offsets from the centre of ``samples`` equal segments' midpoints, metres."""
    n = int(samples)
    return column_length_m * ((np.arange(n) + 0.5) / n - 0.5)


def _wrap(theta: float) -> float:
    """Radians into (-pi, pi] (scalar, fast path of :func:`magsuture.geometry.wrap_angle`)."""
    if -math.pi < theta <= math.pi:
        return theta
    return math.pi - (math.pi - theta) % (2.0 * math.pi)


class Plant:
    """The ground-truth needle in the dish, advanced by :meth:`step`.

    Parameters
    ----------
    rig : Rig
        The nominal rig (what the controller believes).
    config : PlantConfig
        Which effects to simulate.
    rng : numpy.random.Generator
        Draws the parameter mismatch once, then the drift and noise.
    centre_m : array_like, shape (2,)
        Initial needle centre.
    theta : float
        Initial heading, radians.

    Attributes
    ----------
    true_rig : Rig
        The rig with the perturbed ``m_k``, ``M``, ``c_t``, ``c_r`` the plant really has.
    """

    def __init__(
        self,
        rig: Rig,
        config: PlantConfig | None = None,
        *,
        rng: np.random.Generator,
        centre_m: np.ndarray | tuple[float, float] = (0.0, 0.0),
        theta: float = 0.0,
    ) -> None:
        self.rig = rig
        self.config = config = PlantConfig() if config is None else config
        self.rng = rng
        k = rig.n_coils
        s = config.mismatch_scale
        if s > 0:
            coil_f = 1.0 + s * rng.uniform(-1.0, 1.0, size=k)
            m_f, ct_f, cr_f = 1.0 + s * rng.uniform(-1.0, 1.0, size=3)
        else:
            coil_f, (m_f, ct_f, cr_f) = np.ones(k), (1.0, 1.0, 1.0)
        self.coil_factors = coil_f
        self.true_rig = replace(
            rig,
            coil_moments_T_m3_per_A=rig.coil_moments_T_m3_per_A * coil_f,
            needle_moment_A_m2=rig.needle_moment_A_m2 * m_f,
            drag_translation_N_s_per_m=rig.drag_translation_N_s_per_m * ct_f,
            drag_rotation_N_m_s_per_rad=rig.drag_rotation_N_m_s_per_rad * cr_f,
        )
        # Finite windings: centred at face + L/2 along each axis, on the axis line through p_k.
        axes = rig.coil_axes
        along = np.sum(rig.coil_positions_m * axes, axis=1)
        lateral = rig.coil_positions_m - along[:, None] * axes
        self._winding_centres = lateral + (rig.coil_face_distance_m + 0.5 * rig.coil_length_m) * axes
        self._turns = rig.coil_turns * coil_f
        self._offsets = magnet_sample_offsets(rig.magnet_column_length_m, config.magnet_samples)
        self._wall_radius = rig.dish_radius_m - 0.5 * NEEDLE_DIAMETER_MM * 1e-3
        self._drift = np.zeros(3)
        if config.drift_force_N > 0 or config.drift_torque_N_m > 0:
            self._drift = rng.standard_normal(3) * [config.drift_force_N, config.drift_force_N, config.drift_torque_N_m]
        self.reset(centre_m, theta)

    # -- state -----------------------------------------------------------------------------

    def reset(self, centre_m: np.ndarray | tuple[float, float], theta: float, *, time_s: float = 0.0) -> PlantState:
        """Put the needle at rest at a pose with the coils off; refuses a pose outside the dish."""
        c = np.array(centre_m, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)) or not math.isfinite(theta):
            raise InputError(f"plant: initial pose must be a finite (x, y) in metres and a heading; got {centre_m}, {theta}")
        half = 0.5 * self.rig.needle_length_m * heading_vector(theta)
        if max(np.linalg.norm(c + half), np.linalg.norm(c - half)) > self._wall_radius + 1e-12:
            raise InputError(
                f"plant: a needle at ({c[0] * 1e3:.2f}, {c[1] * 1e3:.2f}) mm, {math.degrees(theta):.1f} deg "
                f"does not fit in the {self.rig.dish_diameter_m * 1e3:.1f} mm dish"
            )
        self._centre = c
        self._theta = _wrap(float(theta))
        self._time = float(time_s)
        self._currents = np.zeros(self.rig.n_coils)
        self._stuck = [True, True, True]
        self._velocity = np.zeros(2)
        self._omega = 0.0
        self._contact = False
        return self.state

    @property
    def state(self) -> PlantState:
        """The current snapshot."""
        return PlantState(
            time_s=self._time,
            centre_m=self._centre.copy(),
            theta=self._theta,
            currents_A=self._currents.copy(),
            velocity_m_s=self._velocity.copy(),
            angular_velocity_rad_s=self._omega,
            stuck=(self._stuck[0], self._stuck[1], self._stuck[2]),
            wall_contact=self._contact,
            needle_length_m=self.rig.needle_length_m,
        )

    # -- physics ---------------------------------------------------------------------------

    def coil_field_per_ampere(self, points_m: np.ndarray) -> np.ndarray:
        """The plant's true field per coil per ampere at ``points_m`` (..., 2); shape (..., K, 2), T/A."""
        if self.config.field_model == "dipole":
            return coil_field_per_ampere(self.true_rig, points_m)
        return solenoid_field_per_ampere(
            points_m, self._winding_centres, self.rig.coil_axes,
            radius_m=self.rig.coil_radius_m, length_m=self.rig.coil_length_m, turns=self._turns,
            quadrature_points=self.config.coil_quadrature_points,
        )

    def wrench(self, currents_A: np.ndarray, centre_m: np.ndarray | None = None, theta: float | None = None) -> tuple[np.ndarray, float]:
        """Magnetic force (N, shape (2,)) and torque about the centre (N m) the plant applies.

        Each of the ``N`` samples at ``x_i = r + s_i h`` carries ``M/N h``; its force
        is ``(M/N) (h . grad) B(x_i)`` (equal to ``(M/N) grad(h . B)`` for a curl-free
        field) and its torque ``(M/N) h x B(x_i) + s_i h x F_i``.

        Parameters
        ----------
        currents_A : array_like, shape (K,)
            Coil currents.
        centre_m, theta : optional
            Pose; default the plant's current pose.
        """
        r = self._centre if centre_m is None else np.asarray(centre_m, dtype=float)
        th = self._theta if theta is None else float(theta)
        i = np.asarray(currents_A, dtype=float)
        h = np.array([math.cos(th), math.sin(th)])
        pts = r + self._offsets[:, None] * h  # (N, 2)
        m_each = self.true_rig.needle_moment_A_m2 / len(self._offsets)
        if self.config.field_model == "dipole":
            b, dir_deriv = self._dipole_field_and_derivative(pts, h, i)
        else:
            eps = self.config.gradient_step_m
            stacked = np.stack([pts, pts + eps * h, pts - eps * h])  # (3, N, 2)
            b_all = np.einsum("snkc,k->snc", self.coil_field_per_ampere(stacked), i)
            b = b_all[0]
            dir_deriv = (b_all[1] - b_all[2]) / (2.0 * eps)
        forces = m_each * dir_deriv
        total_force = forces.sum(axis=0)
        tau = m_each * cross2(h, b).sum() + float(np.sum(self._offsets * cross2(h, forces)))
        return total_force, float(tau)

    def _dipole_field_and_derivative(self, pts: np.ndarray, h: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dipole ``B`` and ``(h . grad) B`` at ``pts`` (N, 2) in one pass (the plant's hot loop).

        Same closed forms as :mod:`magsuture.rig.dipole`, contracted with ``h`` before
        summing over coils: ``J h = (3 m I / delta^4) [h (d^.a) + d^ (a.h) + a (d^.h) - 5 d^ (d^.h)(d^.a)]``.
        """
        rig = self.true_rig
        d = pts[:, None, :] - rig.coil_positions_m  # (N, K, 2)
        delta = np.sqrt(np.einsum("nkc,nkc->nk", d, d))
        dhat = d / delta[..., None]
        a = rig.coil_axes
        da = np.einsum("nkc,kc->nk", dhat, a)
        dh = dhat @ h
        ah = a @ h
        mi = rig.coil_moments_T_m3_per_A * i / delta**3  # (N, K)
        b = np.einsum("nk,nkc->nc", mi, 3.0 * dhat * da[..., None] - a)
        jh = (
            h * da[..., None]
            + dhat * ah[:, None]
            + a * dh[..., None]
            - 5.0 * dhat * (dh * da)[..., None]
        )
        return b, np.einsum("nk,nkc->nc", 3.0 * mi / delta, jh)

    # -- time ------------------------------------------------------------------------------

    def _slew(self, command: np.ndarray, dt: float) -> None:
        if not self.config.limit_currents:
            self._currents = command.copy()
            return
        target = np.clip(command, -self.rig.current_limit_A, self.rig.current_limit_A)
        max_change = self.rig.slew_limit_A_per_s * dt
        self._currents = self._currents + np.clip(target - self._currents, -max_change, max_change)

    def _friction_velocity(self, j: int, drive: float, drag: float, static: float, kinetic: float) -> float:
        if not self.config.friction:
            self._stuck[j] = False
            return drive / drag
        if self._stuck[j] and abs(drive) <= static:
            return 0.0
        excess = abs(drive) - kinetic
        if excess <= 0.0:
            self._stuck[j] = True
            return 0.0
        self._stuck[j] = False
        return math.copysign(excess / drag, drive)

    def _contain(self, centre: np.ndarray, theta: float) -> tuple[np.ndarray, bool]:
        half = 0.5 * self.rig.needle_length_m * np.array([math.cos(theta), math.sin(theta)])
        contact = False
        for _ in range(4):  # a tip pushed in may push the tail out; converges in 1-2 passes
            moved = False
            for end in (centre + half, centre - half):
                dist = math.hypot(end[0], end[1])
                if dist > self._wall_radius:
                    centre = centre - (dist - self._wall_radius) * end / dist
                    moved = contact = True
            if not moved:
                break
        return centre, contact

    def _substep(self, command: np.ndarray, dt: float) -> None:
        cfg, rig = self.config, self.true_rig
        self._slew(command, dt)
        force, tau = self.wrench(self._currents)
        if cfg.drift_force_N > 0 or cfg.drift_torque_N_m > 0:
            decay = math.exp(-dt / cfg.drift_time_constant_s)
            sigma = np.array([cfg.drift_force_N, cfg.drift_force_N, cfg.drift_torque_N_m])
            self._drift = self._drift * decay + sigma * math.sqrt(1.0 - decay * decay) * self.rng.standard_normal(3)
            force = force + self._drift[:2]
            tau = tau + self._drift[2]
        h = np.array([math.cos(self._theta), math.sin(self._theta)])
        h_perp = np.array([-h[1], h[0]])
        v_axial = self._friction_velocity(0, float(force @ h), rig.drag_translation_N_s_per_m, cfg.static_friction_N, cfg.kinetic_friction_N)
        if cfg.nonholonomic:
            v_lateral = 0.0
            self._stuck[1] = True
        else:
            v_lateral = self._friction_velocity(
                1, float(force @ h_perp), rig.drag_translation_N_s_per_m * cfg.lateral_drag_ratio,
                cfg.static_friction_N * cfg.lateral_friction_ratio, cfg.kinetic_friction_N * cfg.lateral_friction_ratio,
            )
        omega = self._friction_velocity(2, tau, rig.drag_rotation_N_m_s_per_rad, cfg.static_friction_torque_N_m, cfg.kinetic_friction_torque_N_m)
        new_centre = self._centre + (v_axial * h + v_lateral * h_perp) * dt
        new_theta = self._theta + omega * dt
        if cfg.position_noise_m_per_sqrt_s > 0:
            new_centre = new_centre + cfg.position_noise_m_per_sqrt_s * math.sqrt(dt) * self.rng.standard_normal(2)
        if cfg.heading_noise_rad_per_sqrt_s > 0:
            new_theta += cfg.heading_noise_rad_per_sqrt_s * math.sqrt(dt) * float(self.rng.standard_normal())
        new_theta = _wrap(new_theta)
        contact = False
        if cfg.wall_contact:
            new_centre, contact = self._contain(new_centre, new_theta)
        self._velocity = (new_centre - self._centre) / dt
        self._omega = omega
        self._contact = contact
        self._centre = new_centre
        self._theta = new_theta
        self._time += dt

    def step(self, currents_A: np.ndarray, dt_s: float) -> PlantState:
        """Hold ``currents_A`` (commanded, (K,) amperes) for ``dt_s`` seconds; return the new state.

        The interval is split into ``ceil(dt_s / substep_s)`` equal substeps.
        """
        command = np.asarray(currents_A, dtype=float)
        if command.shape != (self.rig.n_coils,) or not np.all(np.isfinite(command)):
            raise InputError(f"plant: currents must be {self.rig.n_coils} finite values in A; got {currents_A!r}")
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InputError(f"plant: dt_s must be a positive number of seconds; got {dt_s}")
        n = max(1, math.ceil(dt_s / self.config.substep_s - 1e-9))
        dt = dt_s / n
        for _ in range(n):
            self._substep(command, dt)
        return self.state
