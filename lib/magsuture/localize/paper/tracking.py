"""Temporal consistency: flip correction and a constant-velocity Kalman filter on (x, y, theta).

Flip correction (paper Sec. V-B): the heading cannot turn by anything close to
180 degrees between two frames (the coils turn the needle at most ~300 deg/s,
5 deg per frame at 60 frames/s), so a measured heading more than
``flip_threshold_deg`` (default 120) away from the track's is the network
naming the wrong end, and is turned back; the centre stays, tip and tail swap.
The track keeps a balance of evidence: each measurement that agrees with it
adds one (up to ``flip_support_cap``, default 120), each that disagrees takes one
away. When the balance falls to ``-flip_max_consecutive`` (default 15) the track
is the one that is wrong (it was started on a flipped frame): the measurement is
believed and the track re-seeded. A new track thus gives in after 15 flipped
frames in a row, or more slowly to measurements that are right most of the time;
a track confirmed for two seconds outlasts a block of up to ~135 wrong frames,
which is how the network errs (its heading bits go wrong for a stretch of
headings, not at random frames).

The Kalman filter works in the dish frame (mm, rad) with state
``[x, y, theta, vx, vy, omega]``, white-noise acceleration, the heading
innovation wrapped into (-pi, pi]. A measurement whose squared Mahalanobis
distance exceeds ``gate_chi2`` (default 16.27, the chi-square 99.9% point with
3 degrees of freedom: with the default noises a jump of ~2.4 mm or ~10 degrees
in one frame) is rejected; ``max_rejections`` rejections in a row re-seed the
track on the measurement. Without measurements the filter coasts on its
prediction for ``max_coast_frames`` frames, then reports the track lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import ConfigError
from magsuture.geometry import NEEDLE_LENGTH_MM, DishCalibration, angle_difference, wrap_angle
from magsuture.localize.result import PoseEstimate, Status, TrackStatus

__all__ = ["TrackerConfig", "PoseKalman", "TrackOutput", "Tracker", "TRACKER_STATE_SIZE"]

TRACKER_STATE_SIZE = 49
"""Length of :meth:`Tracker.state_vector`: initialized, x (6), P (36), three times/headings, three counters."""


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of flip correction and the Kalman filter.

    Attributes
    ----------
    flip_correction : bool
        Turn back headings ~180 degrees from the track.
    flip_threshold_deg : float
        Heading change beyond which a measurement counts as flipped.
    flip_memory_s : float
        Without a Kalman track, how long the last heading serves as reference.
    flip_max_consecutive : int
        Flips in a row after which a new track (no support) believes the measurement instead.
    flip_support_cap : int
        Most support (agreeing measurements net of disagreeing ones) a track keeps;
        a track needs ``flip_support_cap + flip_max_consecutive`` net flips to give in.
    kalman : bool
        Run the Kalman filter.
    position_std_mm, theta_std_deg : float
        Measurement noise of the centre (per axis) and of the heading.
    accel_std_mm_s2, angular_accel_std_deg_s2 : float
        White-noise acceleration densities of the motion model.
    gate_chi2 : float
        Squared Mahalanobis distance above which a measurement is rejected.
    max_coast_frames : int
        Frames without an accepted measurement before the track is lost.
    max_rejections : int
        Rejections in a row that re-seed the track on the measurement.
    guess_std_factor : float
        Position noise multiplier for ``BOTH_ENDS_HIDDEN_GUESS`` measurements.
    initial_speed_std_mm_s, initial_turn_rate_std_deg_s : float
        Velocity uncertainty of a new track (it starts at rest).
    default_dt_s : float
        Frame interval used when timestamps do not increase.
    """

    flip_correction: bool = True
    flip_threshold_deg: float = 120.0
    flip_memory_s: float = 0.5
    flip_max_consecutive: int = 15
    flip_support_cap: int = 120
    kalman: bool = True
    position_std_mm: float = 0.5
    theta_std_deg: float = 2.0
    accel_std_mm_s2: float = 200.0
    angular_accel_std_deg_s2: float = 3000.0
    gate_chi2: float = 16.27
    max_coast_frames: int = 10
    max_rejections: int = 5
    guess_std_factor: float = 4.0
    initial_speed_std_mm_s: float = 20.0
    initial_turn_rate_std_deg_s: float = 120.0
    default_dt_s: float = 1.0 / 60.0

    def __post_init__(self) -> None:
        positive = (
            "flip_memory_s",
            "position_std_mm",
            "theta_std_deg",
            "accel_std_mm_s2",
            "angular_accel_std_deg_s2",
            "gate_chi2",
            "guess_std_factor",
            "initial_speed_std_mm_s",
            "initial_turn_rate_std_deg_s",
            "default_dt_s",
        )
        for name in positive:
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"tracking option {name} must be a positive number, got {getattr(self, name)!r}")
        if not (90.0 <= float(self.flip_threshold_deg) < 180.0):
            raise ConfigError(f"flip_threshold_deg must lie in [90, 180), got {self.flip_threshold_deg!r}")
        if int(self.flip_support_cap) < 0:
            raise ConfigError(f"tracking option flip_support_cap must be at least 0, got {self.flip_support_cap!r}")
        for name in ("flip_max_consecutive", "max_coast_frames", "max_rejections"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"tracking option {name} must be at least 1, got {getattr(self, name)!r}")


class PoseKalman:
    """Constant-velocity Kalman filter on ``(x, y, theta)`` with a wrapped heading.

    Parameters
    ----------
    accel_std_mm_s2 : float
        Position white-noise acceleration (mm/s^2).
    angular_accel_std_rad_s2 : float
        Heading white-noise acceleration (rad/s^2).
    """

    _H = np.hstack([np.eye(3), np.zeros((3, 3))])

    def __init__(self, accel_std_mm_s2: float, angular_accel_std_rad_s2: float) -> None:
        self.q = np.array([accel_std_mm_s2, accel_std_mm_s2, angular_accel_std_rad_s2], dtype=float) ** 2
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.initialized = False

    def initialize(self, z: np.ndarray, R: np.ndarray, velocity_std: np.ndarray) -> None:
        """Start at measurement ``z`` = (x, y, theta) with covariance ``R`` (3, 3), at rest."""
        self.x = np.concatenate([np.asarray(z, dtype=float), np.zeros(3)])
        self.x[2] = wrap_angle(self.x[2])
        self.P = np.zeros((6, 6))
        self.P[:3, :3] = R
        self.P[3:, 3:] = np.diag(np.asarray(velocity_std, dtype=float) ** 2)
        self.initialized = True

    def reset(self) -> None:
        self.initialized = False

    def predict(self, dt: float) -> None:
        """Advance the state by ``dt`` seconds."""
        F = np.eye(6)
        F[:3, 3:] = np.eye(3) * dt
        g = np.array([[0.25 * dt**4, 0.5 * dt**3], [0.5 * dt**3, dt**2]])
        Q = np.zeros((6, 6))
        for k in range(3):
            idx = np.ix_([k, k + 3], [k, k + 3])
            Q[idx] = g * self.q[k]
        self.x = F @ self.x
        self.x[2] = wrap_angle(self.x[2])
        self.P = F @ self.P @ F.T + Q

    def innovation(self, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation ``y`` (3,), its covariance ``S`` (3, 3) and the squared Mahalanobis distance."""
        z = np.asarray(z, dtype=float)
        y = z - self.x[:3]
        y[2] = angle_difference(z[2], self.x[2])
        S = self._H @ self.P @ self._H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        return y, S, d2

    def update(self, z: np.ndarray, R: np.ndarray, *, gate_chi2: float = math.inf) -> tuple[bool, float]:
        """Fold in measurement ``z`` unless its distance exceeds ``gate_chi2``.

        Returns
        -------
        accepted : bool
        d2 : float
            Squared Mahalanobis distance of the innovation.
        """
        y, S, d2 = self.innovation(z, R)
        if not (d2 <= gate_chi2):
            return False, d2
        K = np.linalg.solve(S, self._H @ self.P).T  # P H^T S^-1 (S symmetric)
        self.x = self.x + K @ y
        self.x[2] = wrap_angle(self.x[2])
        I_KH = np.eye(6) - K @ self._H
        # Joseph form keeps P symmetric positive definite.
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        return True, d2

    @property
    def pose(self) -> tuple[np.ndarray, float]:
        """Centre (2,) in mm and heading in rad."""
        return self.x[:2].copy(), float(self.x[2])


@dataclass(frozen=True, eq=False)
class TrackOutput:
    """What the tracker made of one frame.

    Attributes
    ----------
    pose : PoseEstimate
        The filtered pose (not detected, NaN, when the track is lost).
    status : TrackStatus
    flipped : bool
        The measurement was turned by 180 degrees.
    gate_d2 : float
        Squared Mahalanobis distance of the measurement (NaN when not gated).
    reseeded : bool
        The track was (re)started on this frame's measurement.
    """

    pose: PoseEstimate
    status: TrackStatus
    flipped: bool
    gate_d2: float
    reseeded: bool


class Tracker:
    """Flip correction and Kalman filtering of per-frame estimates.

    Parameters
    ----------
    dish : DishCalibration
        Converts the filtered pose to frame pixels.
    config : TrackerConfig
    needle_length_mm : float
        Full needle length (tip and tail of the filtered pose).
    """

    def __init__(self, dish: DishCalibration, config: TrackerConfig = TrackerConfig(), *, needle_length_mm: float = NEEDLE_LENGTH_MM) -> None:
        self.dish = dish
        self.config = config
        self.needle_length_mm = float(needle_length_mm)
        self.kf = PoseKalman(config.accel_std_mm_s2, math.radians(config.angular_accel_std_deg_s2))
        self.reset()

    def reset(self) -> None:
        """Forget the track (a new video)."""
        self.kf.reset()
        self._last_time: float | None = None
        self._last_theta: float | None = None
        self._last_theta_time: float | None = None
        self._balance = 0
        self._coast = 0
        self._rejections = 0

    def state_vector(self) -> np.ndarray:
        """Everything the next :meth:`update` depends on, as float64 (:data:`TRACKER_STATE_SIZE`,).

        With :meth:`restore_state_vector` a resumed video continues the track exactly
        where an interrupted run left it (``msx localize-video --resume``). Unknown
        times and headings are NaN.
        """

        def opt(v: float | None) -> float:
            return math.nan if v is None else float(v)

        return np.concatenate([
            [1.0 if self.kf.initialized else 0.0],
            self.kf.x,
            self.kf.P.reshape(-1),
            [opt(self._last_time), opt(self._last_theta), opt(self._last_theta_time)],
            [self._balance, self._coast, self._rejections],
        ]).astype(np.float64)

    def restore_state_vector(self, state: np.ndarray) -> None:
        """Take up the state saved by :meth:`state_vector`.

        Raises
        ------
        ValueError
            When ``state`` has not :data:`TRACKER_STATE_SIZE` values.
        """
        v = np.asarray(state, dtype=np.float64).reshape(-1)
        if v.shape != (TRACKER_STATE_SIZE,):
            raise ValueError(f"tracker state has {v.size} values; expected {TRACKER_STATE_SIZE}")

        def opt(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        self.kf.initialized = bool(v[0])
        self.kf.x = v[1:7].copy()
        self.kf.P = v[7:43].reshape(6, 6).copy()
        self._last_time, self._last_theta, self._last_theta_time = (opt(x) for x in v[43:46])
        self._balance, self._coast, self._rejections = (int(x) for x in v[46:49])

    def _measurement_noise(self, estimate: PoseEstimate) -> np.ndarray:
        c = self.config
        pos = c.position_std_mm * (c.guess_std_factor if estimate.status == Status.BOTH_ENDS_HIDDEN_GUESS else 1.0)
        return np.diag([pos**2, pos**2, math.radians(c.theta_std_deg) ** 2])

    def _velocity_std(self) -> np.ndarray:
        c = self.config
        return np.array([c.initial_speed_std_mm_s, c.initial_speed_std_mm_s, math.radians(c.initial_turn_rate_std_deg_s)])

    def _reference_heading(self, time_s: float) -> float | None:
        if self.config.kalman and self.kf.initialized:
            return float(self.kf.x[2])
        if self._last_theta is not None and self._last_theta_time is not None:
            if abs(time_s - self._last_theta_time) <= self.config.flip_memory_s:
                return self._last_theta
        return None

    def _filtered(self, raw: PoseEstimate, reason: str) -> PoseEstimate:
        center, theta = self.kf.pose
        return PoseEstimate.from_mm(
            self.dish,
            center,
            theta,
            needle_length_mm=self.needle_length_mm,
            status=raw.status if raw.detected else Status.OK,
            reason=reason,
            bits=raw.bits,
            n_points=raw.n_points,
            seen_ends_px=raw.seen_ends_px,
            basis=raw.basis,
        )

    def update(self, estimate: PoseEstimate, time_s: float) -> TrackOutput:
        """Fold in one frame's raw estimate.

        Parameters
        ----------
        estimate : PoseEstimate
            The frame's raw estimate (not detected = a dropout).
        time_s : float
            The frame's timestamp; frame intervals come from successive timestamps.

        Returns
        -------
        TrackOutput
        """
        c = self.config
        time_s = float(time_s)
        dt = c.default_dt_s if self._last_time is None or not (time_s > self._last_time) else time_s - self._last_time
        self._last_time = time_s
        if c.kalman and self.kf.initialized:
            self.kf.predict(dt)

        meas, flipped, reseed = (None, False, False) if not estimate.detected else self._correct_flip(estimate, time_s)

        if not c.kalman:
            status = TrackStatus.MEASURED if c.flip_correction else TrackStatus.OFF
            if meas is None:
                lost = PoseEstimate.failure(estimate.status, estimate.reason, bits=estimate.bits)
                return TrackOutput(lost, TrackStatus.LOST if c.flip_correction else TrackStatus.OFF, False, math.nan, False)
            self._last_theta, self._last_theta_time = meas.theta, time_s
            return TrackOutput(meas, status, flipped, math.nan, False)

        if meas is None:
            if not self.kf.initialized:
                return self._lost(estimate, "no track: " + estimate.reason)
            self._coast += 1
            if self._coast > c.max_coast_frames:
                return self._lost(estimate, f"track lost after {c.max_coast_frames} frames without a measurement")
            return TrackOutput(self._filtered(estimate, f"coasted ({estimate.reason})"), TrackStatus.COASTED, False, math.nan, False)

        z = np.array([meas.center_mm[0], meas.center_mm[1], meas.theta])
        R = self._measurement_noise(meas)
        if not self.kf.initialized or reseed:
            why = "track re-seeded: measurements disagreed with its heading" if reseed else "track started"
            return self._seed(meas, z, R, time_s, why, flipped, math.nan)
        accepted, d2 = self.kf.update(z, R, gate_chi2=c.gate_chi2)
        if accepted:
            self._coast = self._rejections = 0
            self._last_theta, self._last_theta_time = float(self.kf.x[2]), time_s
            return TrackOutput(self._filtered(meas, meas.reason), TrackStatus.MEASURED, flipped, d2, False)
        self._rejections += 1
        self._coast += 1
        if self._rejections >= c.max_rejections:
            return self._seed(meas, z, R, time_s, f"track re-seeded after {c.max_rejections} rejected measurements", flipped, d2)
        if self._coast > c.max_coast_frames:
            return self._lost(estimate, "track lost: measurements rejected", flipped=flipped, d2=d2)
        why = f"measurement rejected (distance^2 {d2:.1f} > {c.gate_chi2:g})"
        return TrackOutput(self._filtered(estimate, why), TrackStatus.REJECTED, flipped, d2, False)

    def _correct_flip(self, meas: PoseEstimate, time_s: float) -> tuple[PoseEstimate, bool, bool]:
        """Flip ``meas`` back if it points against the track; returns (estimate, flipped, reseed)."""
        c = self.config
        if not c.flip_correction:
            return meas, False, False
        ref = self._reference_heading(time_s)
        if ref is None:
            self._balance = 0
            return meas, False, False
        if abs(angle_difference(meas.theta, ref)) <= math.radians(c.flip_threshold_deg):
            self._balance = min(self._balance + 1, int(c.flip_support_cap))
            return meas, False, False
        self._balance -= 1
        if self._balance <= -int(c.flip_max_consecutive):
            # The measurements have outweighed the track: it is the wrong one.
            self._balance = 0
            return meas, False, True
        note = (meas.reason + "; " if meas.reason else "") + "heading flipped back by tracking"
        return meas.flipped(reason=note), True, False

    def _seed(
        self, meas: PoseEstimate, z: np.ndarray, R: np.ndarray, time_s: float, why: str, flipped: bool, d2: float
    ) -> TrackOutput:
        self.kf.initialize(z, R, self._velocity_std())
        self._coast = self._rejections = 0
        self._last_theta, self._last_theta_time = meas.theta, time_s
        return TrackOutput(self._filtered(meas, why), TrackStatus.MEASURED, flipped, d2, True)

    def _lost(self, estimate: PoseEstimate, why: str, *, flipped: bool = False, d2: float = math.nan) -> TrackOutput:
        self.kf.reset()
        return TrackOutput(PoseEstimate.failure(estimate.status, why, bits=estimate.bits), TrackStatus.LOST, flipped, d2, False)
