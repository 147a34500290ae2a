"""What the localizer returns per frame: status codes and pose estimates.

Every coordinate in pixels is in the ORIGINAL video frame, not the network's
input; coordinates of a frame without a detection are NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from magsuture.geometry import DishCalibration, needle_endpoints, wrap_angle

__all__ = ["Status", "TrackStatus", "STAGE_NAMES", "PoseEstimate", "LocalizationResult", "status_names"]


class Status(IntEnum):
    """Why a frame has (no) detection; stored as the ``status`` column of ``poses.h5``."""

    OK = 0
    """A needle was found, at least one end visible."""
    NO_MASK_PIXELS = 1
    """The network marked no pixel (or the bias map removed them all)."""
    NO_CLUSTER = 2
    """Every mask pixel was DBSCAN noise or in a cluster smaller than N_min."""
    RANSAC_FAILED = 3
    """No line could be fitted (degenerate points)."""
    TOO_FEW_INLIERS = 4
    """The best line had fewer than N_min inliers."""
    BOTH_ENDS_HIDDEN_GUESS = 5
    """Found, but neither end is visible: the centre is the midpoint of the visible part (detected, flagged)."""
    FRAME_ERROR = 6
    """The frame could not be read or pre-processed."""

    @property
    def detected(self) -> bool:
        return self in (Status.OK, Status.BOTH_ENDS_HIDDEN_GUESS)


class TrackStatus(IntEnum):
    """State of the tracking filter's output; codes equal ``magsuture.formats.poses.TRACK_STATUS``."""

    OFF = 0
    """No tracking: the filtered pose is the raw one."""
    MEASURED = 1
    """The frame's measurement was accepted (or started a track)."""
    COASTED = 2
    """No measurement: the pose is the filter's prediction."""
    LOST = 3
    """No track (never started, or coasted too long): NaN pose."""
    REJECTED = 4
    """The measurement failed the plausibility gate: the pose is the prediction."""


STAGE_NAMES = (
    "preprocess",
    "network",
    "threshold",
    "debias",
    "cluster",
    "ransac",
    "needle_points",
    "correction",
    "tracking",
    "total",
)
"""Per-stage timing keys, in pipeline order (``stage_ms`` columns of ``poses.h5``)."""


def status_names() -> dict[int, str]:
    """``{code: name}`` of :class:`Status`, for a file's ``status_names`` attribute."""
    return {int(s): s.name for s in Status}


def _frozen(a: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(a, dtype=float).reshape(shape)
    arr.flags.writeable = False
    return arr


_NAN2 = (math.nan, math.nan)


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """The needle's pose in one frame (or why there is none).

    Attributes
    ----------
    detected : bool
        A needle was found (true also for ``BOTH_ENDS_HIDDEN_GUESS``).
    status : Status
    reason : str
        Explanation of the status, for people.
    center_px, tip_px, tail_px : numpy.ndarray, shape (2,)
        Centre and ends of the FULL needle, original frame pixels (NaN if not detected).
    center_mm, tip_mm, tail_mm : numpy.ndarray, shape (2,)
        The same in the dish frame, mm.
    theta : float
        Heading tail -> tip in the dish frame, radians in (-pi, pi] (NaN if not detected).
    bits : numpy.ndarray, shape (4,)
        The network's outputs ``angle_up, angle_left, tip_visible, tail_visible`` (NaN if not run).
    n_points : int
        Needle points the pose was computed from.
    seen_ends_px : numpy.ndarray, shape (2, 2)
        The visible ends ``[tail side, tip side]``, frame pixels.
    basis : str
        How the centre was computed (:class:`magsuture.localize.paper.correction.CenterBasis`), ``""`` if not detected.
    timings_ms : mapping of str to float
        Milliseconds per stage (keys from :data:`STAGE_NAMES`).
    """

    detected: bool
    status: Status
    reason: str = ""
    center_px: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    tip_px: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    tail_px: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    center_mm: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    tip_mm: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    tail_mm: np.ndarray = field(default_factory=lambda: _frozen(_NAN2, (2,)))
    theta: float = math.nan
    bits: np.ndarray = field(default_factory=lambda: _frozen((math.nan,) * 4, (4,)))
    n_points: int = 0
    seen_ends_px: np.ndarray = field(default_factory=lambda: _frozen((math.nan,) * 4, (2, 2)))
    basis: str = ""
    timings_ms: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))
        for name, shape in (
            ("center_px", (2,)),
            ("tip_px", (2,)),
            ("tail_px", (2,)),
            ("center_mm", (2,)),
            ("tip_mm", (2,)),
            ("tail_mm", (2,)),
            ("bits", (4,)),
            ("seen_ends_px", (2, 2)),
        ):
            object.__setattr__(self, name, _frozen(getattr(self, name), shape))
        object.__setattr__(self, "theta", float(self.theta))
        object.__setattr__(self, "n_points", int(self.n_points))
        object.__setattr__(self, "detected", bool(self.detected))

    def __bool__(self) -> bool:
        return self.detected

    @classmethod
    def failure(
        cls,
        status: Status,
        reason: str,
        *,
        bits: np.ndarray | Sequence[float] | None = None,
        n_points: int = 0,
        timings_ms: Mapping[str, float] | None = None,
    ) -> "PoseEstimate":
        """A frame without detection."""
        return cls(
            detected=False,
            status=status,
            reason=reason,
            bits=(math.nan,) * 4 if bits is None else bits,
            n_points=n_points,
            timings_ms=dict(timings_ms or {}),
        )

    @classmethod
    def from_mm(
        cls,
        dish: DishCalibration,
        center_mm: np.ndarray,
        theta: float,
        *,
        needle_length_mm: float,
        status: Status = Status.OK,
        reason: str = "",
        bits: np.ndarray | Sequence[float] | None = None,
        n_points: int = 0,
        seen_ends_px: np.ndarray | None = None,
        basis: str = "",
        timings_ms: Mapping[str, float] | None = None,
    ) -> "PoseEstimate":
        """A detection from its centre (mm) and heading; ends and pixels derived."""
        theta = float(wrap_angle(theta))
        center = np.asarray(center_mm, dtype=float)
        tip, tail = needle_endpoints(center, theta, needle_length_mm)
        return cls(
            detected=True,
            status=status,
            reason=reason,
            center_px=dish.mm_to_px(center),
            tip_px=dish.mm_to_px(tip),
            tail_px=dish.mm_to_px(tail),
            center_mm=center,
            tip_mm=tip,
            tail_mm=tail,
            theta=theta,
            bits=(math.nan,) * 4 if bits is None else bits,
            n_points=n_points,
            seen_ends_px=np.full((2, 2), np.nan) if seen_ends_px is None else seen_ends_px,
            basis=basis,
            timings_ms=dict(timings_ms or {}),
        )

    def flipped(self, reason: str | None = None) -> "PoseEstimate":
        """The same needle the other way round: heading + pi, tip and tail swapped.

        The centre stays: it was placed from the end judged visible, and that end
        is the same point whichever name it gets.
        """
        if not self.detected:
            return self
        return PoseEstimate(
            detected=True,
            status=self.status,
            reason=self.reason if reason is None else reason,
            center_px=self.center_px,
            tip_px=self.tail_px,
            tail_px=self.tip_px,
            center_mm=self.center_mm,
            tip_mm=self.tail_mm,
            tail_mm=self.tip_mm,
            theta=float(wrap_angle(self.theta + math.pi)),
            bits=self.bits,
            n_points=self.n_points,
            seen_ends_px=self.seen_ends_px[::-1],
            basis={"tip": "tail", "tail": "tip"}.get(self.basis, self.basis),
            timings_ms=self.timings_ms,
        )


@dataclass(frozen=True, eq=False)
class LocalizationResult:
    """One processed frame: the raw estimate, the tracked one and the timings.

    Attributes
    ----------
    frame_index : int
    time_s : float
    raw : PoseEstimate
        The single-frame estimate (paper Sec. III).
    filtered : PoseEstimate
        After flip correction and the Kalman filter; equal to ``raw`` when tracking is off.
    track_status : TrackStatus
    flip_corrected : bool
        Tracking turned the raw heading by 180 degrees in this frame.
    timings_ms : mapping of str to float
        Milliseconds per stage, keys from :data:`STAGE_NAMES`.
    """

    frame_index: int
    time_s: float
    raw: PoseEstimate
    filtered: PoseEstimate
    track_status: TrackStatus
    flip_corrected: bool
    timings_ms: Mapping[str, float]

    @property
    def pose(self) -> PoseEstimate:
        """The estimate to act on: the filtered one (the raw one when tracking is off)."""
        return self.filtered

    def as_row(self, stage_names: Sequence[str] = STAGE_NAMES) -> dict[str, Any]:
        """The frame as a ``poses.h5`` row (columns of ``magsuture.formats.poses.POSES_TABLE``).

        The ``center_px``/``tip_px``/``tail_px``/``center_mm``/``theta``/``detected``
        columns hold the raw estimate; ``*_filtered`` the tracked one.
        """
        r, f = self.raw, self.filtered
        return {
            "frame": int(self.frame_index),
            "time_s": float(self.time_s),
            "detected": bool(r.detected),
            "status": int(r.status),
            "center_px": np.array(r.center_px),
            "tip_px": np.array(r.tip_px),
            "tail_px": np.array(r.tail_px),
            "center_mm": np.array(r.center_mm),
            "theta": float(r.theta),
            "bits": np.array(r.bits, dtype=np.float32),
            "n_points": int(r.n_points),
            "center_mm_filtered": np.array(f.center_mm),
            "theta_filtered": float(f.theta),
            "track_status": int(self.track_status),
            "stage_ms": np.array([self.timings_ms.get(k, math.nan) for k in stage_names], dtype=np.float32),
        }
