"""Localization metrics (paper Sec. VI-B, Fig. 7): detection rates, position and heading errors.

Every frame that carries a label falls in exactly one class:

* **correct**: detected, the needle is present, and the centre is within
  ``incorrect_threshold_mm`` of the true centre;
* **incorrect**: detected, but the centre is further off, or the labels say the
  needle is absent (a detection of nothing is wrong);
* **no detection**: the needle is present and nothing was detected;
* **true negative**: the needle is absent and nothing was detected.

Rates are fractions of the evaluated frames, so no-detection + incorrect is the
paper's "misdetection" rate. Position errors are over correct detections: the
centre's error ``e = c - c_true`` splits into ``along = e . h_true`` and
``across = e . h_perp_true`` with ``h_true = (cos theta_true, sin theta_true)``
and ``h_perp_true = (-sin theta_true, cos theta_true)``. A heading more than
``flip_threshold_deg`` off the true one is a flip (tip and tail swapped); the
flip rate is over correct detections and the heading error is taken after
adding pi to flipped headings. The tip error is ``|tip - tip_true|`` without
flip correction (a flipped tip really is at the other end).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import angle_difference, wrap_angle

__all__ = [
    "LocalizationConfig",
    "FrameErrors",
    "LocalizationMetrics",
    "LOCALIZATION_METRICS",
    "frame_errors",
    "concat_errors",
    "summarize_localization",
]


@dataclass(frozen=True)
class LocalizationConfig:
    """What counts as a wrong detection.

    Parameters
    ----------
    incorrect_threshold_mm : float
        A detection whose centre is further than this from the true centre is
        incorrect (default 5 mm).
    flip_threshold_deg : float
        A heading further than this from the true one is a flip (default 90 deg).
    """

    incorrect_threshold_mm: float = 5.0
    flip_threshold_deg: float = 90.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.incorrect_threshold_mm) and self.incorrect_threshold_mm > 0):
            raise InputError(f"incorrect-detection threshold must be a positive number of mm, got {self.incorrect_threshold_mm}")
        if not (0 < self.flip_threshold_deg <= 180):
            raise InputError(f"flip threshold must lie in (0, 180] degrees, got {self.flip_threshold_deg}")


@dataclass(frozen=True)
class FrameErrors:
    """Per-frame classification and errors of one or more videos; arrays of length N.

    Attributes
    ----------
    frame : (N,) int
        Frame index in its video.
    time_s : (N,) float
        Frame time (NaN when unknown).
    present, detected, correct, incorrect, no_detection, flipped : (N,) bool
        See the module docstring; ``flipped`` is False where not correct.
    error_mm : (N, 2) float
        Centre error ``c - c_true`` in the dish frame (NaN unless detected and present).
    center_error_mm, along_mm, across_mm, tip_error_mm : (N,) float
        ``|e|``, ``e . h_true``, ``e . h_perp_true`` and ``|tip - tip_true|`` (NaN unless
        detected and present).
    heading_error_rad, heading_error_corrected_rad : (N,) float
        ``theta - theta_true`` wrapped, before and after flip correction (NaN unless
        detected and present).
    """

    frame: np.ndarray
    time_s: np.ndarray
    present: np.ndarray
    detected: np.ndarray
    correct: np.ndarray
    incorrect: np.ndarray
    no_detection: np.ndarray
    flipped: np.ndarray
    error_mm: np.ndarray
    center_error_mm: np.ndarray
    along_mm: np.ndarray
    across_mm: np.ndarray
    tip_error_mm: np.ndarray
    heading_error_rad: np.ndarray
    heading_error_corrected_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)


def _points(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n, 2):
        raise InputError(f"'{name}' has shape {arr.shape}; expected ({n}, 2)")
    return arr


def _vector(name: str, value, n: int, dtype=float) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype)
    if arr.shape != (n,):
        raise InputError(f"'{name}' has shape {arr.shape}; expected ({n},)")
    return arr


def frame_errors(
    *,
    detected: np.ndarray,
    center_mm: np.ndarray,
    theta: np.ndarray,
    tip_mm: np.ndarray,
    present: np.ndarray,
    true_center_mm: np.ndarray,
    true_theta: np.ndarray,
    true_tip_mm: np.ndarray,
    frame: np.ndarray | None = None,
    time_s: np.ndarray | None = None,
    config: LocalizationConfig = LocalizationConfig(),
) -> FrameErrors:
    """Classify each frame and measure its errors.

    Parameters
    ----------
    detected : (N,) bool
        The localizer reported a needle (rows with NaN coordinates count as not detected).
    center_mm, tip_mm : (N, 2) float
        Estimated centre and tip, dish frame, mm.
    theta : (N,) float
        Estimated heading, radians.
    present : (N,) bool
        The labels say the needle is in the frame.
    true_center_mm, true_tip_mm : (N, 2) float
        Labelled centre and tip, mm.
    true_theta : (N,) float
        Labelled heading, radians.
    frame, time_s : (N,), optional
        Carried through for plots (default ``arange(N)`` and NaN).
    config : LocalizationConfig

    Returns
    -------
    FrameErrors
    """
    n = len(np.asarray(detected))
    center = _points("center_mm", center_mm, n)
    tip = _points("tip_mm", tip_mm, n)
    t_center = _points("true_center_mm", true_center_mm, n)
    t_tip = _points("true_tip_mm", true_tip_mm, n)
    th = _vector("theta", theta, n)
    t_th = _vector("true_theta", true_theta, n)
    present = _vector("present", present, n, bool)
    detected = _vector("detected", detected, n, bool) & np.isfinite(center).all(1) & np.isfinite(th)
    frame = np.arange(n) if frame is None else _vector("frame", frame, n, np.int64)
    time_s = np.full(n, np.nan) if time_s is None else _vector("time_s", time_s, n)

    both = detected & present
    nan = np.full(n, np.nan)
    error = np.where(both[:, None], center - t_center, np.nan)
    heading = np.stack([np.cos(t_th), np.sin(t_th)], axis=1)
    normal = np.stack([-np.sin(t_th), np.cos(t_th)], axis=1)
    along = np.where(both, np.einsum("ij,ij->i", error, heading), nan)
    across = np.where(both, np.einsum("ij,ij->i", error, normal), nan)
    dist = np.where(both, np.hypot(error[:, 0], error[:, 1]), nan)
    tip_err = np.where(both, np.hypot(*(tip - t_tip).T), nan)

    # NaN distances compare False, so a present frame detected without finite truth is never "correct".
    close = both & (dist <= config.incorrect_threshold_mm)
    incorrect = detected & ~close
    no_detection = present & ~detected

    raw = np.where(both, np.asarray(angle_difference(th, t_th), dtype=float), nan)
    flipped = close & (np.abs(raw) > math.radians(config.flip_threshold_deg))
    corrected = np.where(both, np.asarray(angle_difference(np.asarray(wrap_angle(th + np.where(flipped, np.pi, 0.0))), t_th), dtype=float), nan)
    return FrameErrors(
        frame=frame,
        time_s=time_s,
        present=present,
        detected=detected,
        correct=close,
        incorrect=incorrect,
        no_detection=no_detection,
        flipped=flipped,
        error_mm=error,
        center_error_mm=dist,
        along_mm=along,
        across_mm=across,
        tip_error_mm=tip_err,
        heading_error_rad=raw,
        heading_error_corrected_rad=corrected,
    )


def concat_errors(parts: list[FrameErrors]) -> FrameErrors:
    """Pool the frames of several videos (the paper's per-category statistics pool frames)."""
    if not parts:
        empty = {f.name: np.zeros((0, 2) if f.name == "error_mm" else 0) for f in fields(FrameErrors)}
        for name in ("present", "detected", "correct", "incorrect", "no_detection", "flipped"):
            empty[name] = empty[name].astype(bool)
        empty["frame"] = empty["frame"].astype(np.int64)
        return FrameErrors(**empty)
    return FrameErrors(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(FrameErrors)})


@dataclass(frozen=True)
class LocalizationMetrics:
    """Summary of a set of frames; rates are fractions in [0, 1], NaN when undefined.

    Attributes
    ----------
    n_frames : int
        Evaluated (labelled) frames.
    n_present, n_detected, n_correct, n_incorrect, n_no_detection, n_flipped : int
    no_detection_rate, incorrect_detection_rate, correct_rate : float
        Fractions of ``n_frames``.
    rms_center_mm, rms_along_mm, rms_across_mm, rms_tip_mm : float
        RMS over correct detections, mm.
    mean_along_mm, mean_across_mm : float
        Signed mean (bias) over correct detections, mm.
    p95_center_mm : float
        95th percentile of the centre error over correct detections, mm.
    flip_rate : float
        Flipped fraction of correct detections.
    rms_heading_deg : float
        RMS flip-corrected heading error over correct detections, degrees.
    """

    n_frames: int
    n_present: int
    n_detected: int
    n_correct: int
    n_incorrect: int
    n_no_detection: int
    n_flipped: int
    no_detection_rate: float
    incorrect_detection_rate: float
    correct_rate: float
    rms_center_mm: float
    rms_along_mm: float
    rms_across_mm: float
    mean_along_mm: float
    mean_across_mm: float
    p95_center_mm: float
    rms_tip_mm: float
    flip_rate: float
    rms_heading_deg: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


LOCALIZATION_METRICS: tuple[str, ...] = tuple(f.name for f in fields(LocalizationMetrics))
"""Metric names of :class:`LocalizationMetrics`, in column order."""


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def _ratio(count: int, total: int) -> float:
    return count / total if total else math.nan


def summarize_localization(errors: FrameErrors) -> LocalizationMetrics:
    """Rates and RMS errors of a set of frames (see the module docstring for each definition)."""
    n = len(errors)
    ok = errors.correct
    n_correct = int(ok.sum())
    center = errors.center_error_mm[ok]
    return LocalizationMetrics(
        n_frames=n,
        n_present=int(errors.present.sum()),
        n_detected=int(errors.detected.sum()),
        n_correct=n_correct,
        n_incorrect=int(errors.incorrect.sum()),
        n_no_detection=int(errors.no_detection.sum()),
        n_flipped=int(errors.flipped.sum()),
        no_detection_rate=_ratio(int(errors.no_detection.sum()), n),
        incorrect_detection_rate=_ratio(int(errors.incorrect.sum()), n),
        correct_rate=_ratio(n_correct, n),
        rms_center_mm=_rms(center),
        rms_along_mm=_rms(errors.along_mm[ok]),
        rms_across_mm=_rms(errors.across_mm[ok]),
        mean_along_mm=float(np.mean(errors.along_mm[ok])) if n_correct else math.nan,
        mean_across_mm=float(np.mean(errors.across_mm[ok])) if n_correct else math.nan,
        p95_center_mm=float(np.percentile(center, 95)) if n_correct else math.nan,
        rms_tip_mm=_rms(errors.tip_error_mm[ok]),
        flip_rate=_ratio(int(errors.flipped.sum()), n_correct),
        rms_heading_deg=math.degrees(_rms(errors.heading_error_corrected_rad[ok])) if n_correct else math.nan,
    )
