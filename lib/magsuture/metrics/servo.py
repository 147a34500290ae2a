"""Numbers from a ``servo.h5``: tip-tracking error and loop timing.

Tracking statistics use the control ticks only (the final zeroing row is
excluded). ``true`` errors compare the simulation's true tip with the
reference (NaN on a rig); ``measured`` errors the localized tip (what a rig
can report); their difference, ``localization``, compares the localized tip
with the true one. Running the same path with the ideal (ground-truth)
localizer and with the network localizer separates control error from
localization error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magsuture.formats.servo_log import ServoLog
from magsuture.servo.safety import Status

__all__ = ["TrackingSummary", "TimingSummary", "tracking_summary", "timing_summary", "status_names_of", "holds_of", "end_of",
           "NO_END_EVENT"]

NO_END_EVENT = "no end event"
"""The ``stop`` of a log without a stop row or stop event: the run was killed (SIGKILL) or crashed."""


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


@dataclass(frozen=True)
class TrackingSummary:
    """Tip tracking of one run (mm).

    Attributes
    ----------
    ticks : int
        Ticks of the path (the acquisition's not counted).
    duration_s : float
    rms_true_mm, max_true_mm : float
        ``|tip_true - tip_ref|`` (NaN on a rig).
    rms_measured_mm : float
        ``|tip_measured - tip_ref|`` over ticks with a localization.
    localization_rms_mm : float
        ``|tip_measured - tip_true|`` (simulation only).
    detected_fraction : float
        Ticks with a localization.
    status_counts : dict
        Ticks per status name.
    stop : str
        Name of the final row's status.
    acquisition_s : float
        Time from the first tick to the path's start (the needle acquired at the
        start pose with the coils off); NaN when the path never started.
    holds : int
        Holds instead of a stop for a lost localization (coils off, the needle
        acquired again); their rows are not tracking ticks either.
    held_s : float
        Time spent holding (its ticks times the period).
    """

    ticks: int
    duration_s: float
    rms_true_mm: float
    max_true_mm: float
    rms_measured_mm: float
    localization_rms_mm: float
    detected_fraction: float
    status_counts: dict
    stop: str
    acquisition_s: float = float("nan")
    holds: int = 0
    held_s: float = 0.0


def tracking_summary(log: ServoLog) -> TrackingSummary:
    """Tracking statistics of a run read with :func:`~magsuture.formats.servo_log.read_servo_log`."""
    rows = log.log
    status = rows["status"]
    # The acquisition's rows precede the path: their reference is the start, their coils off; a hold's
    # rows (coils off, the path's clock stopped) are no tracking either.
    holding = status == int(Status.HOLDING)
    running = (status < 100) & (status != int(Status.ACQUIRING)) & ~holding
    ref = rows["tip_ref_mm"][running]
    true = rows["tip_true_mm"][running]
    meas = rows["tip_measured_mm"][running]
    err_true = np.linalg.norm(true - ref, axis=1)
    err_meas = np.linalg.norm(meas - ref, axis=1)
    err_loc = np.linalg.norm(meas - true, axis=1)
    names = {int(k): v for k, v in status_names_of(log).items()}
    counts: dict[str, int] = {}
    for code in np.unique(status):
        counts[names.get(int(code), str(int(code)))] = int(np.sum(status == code))
    t = rows["t_s"][running]
    holds, held_s = holds_of(log)
    finite_true = err_true[np.isfinite(err_true)]
    return TrackingSummary(
        ticks=int(running.sum()),
        duration_s=float(t[-1] - t[0]) if len(t) else 0.0,
        rms_true_mm=_rms(err_true),
        max_true_mm=float(finite_true.max()) if len(finite_true) else float("nan"),
        rms_measured_mm=_rms(err_meas),
        localization_rms_mm=_rms(err_loc),
        detected_fraction=float(np.mean(np.all(np.isfinite(meas), axis=1))) if len(meas) else float("nan"),
        status_counts=counts,
        stop=end_of(log) if len(status) else "none",
        acquisition_s=float(t[0] - rows["t_s"][0]) if len(t) else float("nan"),
        holds=holds,
        held_s=held_s,
    )


def holds_of(log: ServoLog) -> tuple[int, float]:
    """Holds a run took instead of a stop (its ``hold_started`` events) and the time held (its ``holding`` rows), s."""
    n = int(np.sum(np.asarray(log.events.get("code", []), dtype=int) == int(Status.HOLD_STARTED)))
    status = log.log.get("status")
    held_ticks = 0 if status is None else int(np.count_nonzero(status == int(Status.HOLDING)))
    return n, held_ticks / float(log.attrs.get("rate_hz") or 30.0)


def end_of(log: ServoLog) -> str:
    """How a run ended: the name of its stop (the last row's stop status, else its last stop event), or :data:`NO_END_EVENT`.

    Every run the loop ends, by a signal included, writes a stop row (status >= 100)
    and a stop event; a log with neither was cut off by SIGKILL, a crash or a power loss.
    """
    names = {int(k): v for k, v in status_names_of(log).items()}
    status = log.log.get("status")
    if status is not None and len(status) and int(status[-1]) >= 100:
        return str(names.get(int(status[-1]), int(status[-1])))
    codes = [int(c) for c in np.asarray(log.events.get("code", []), dtype=int) if int(c) >= 100]
    if codes:
        return str(names.get(codes[-1], codes[-1]))
    return NO_END_EVENT


def status_names_of(log: ServoLog) -> dict:
    """``{code: name}`` of a log's ``status`` column (the file's own table, else this version's)."""
    import json

    raw = log.attrs.get("status_names")
    if isinstance(raw, str):
        return json.loads(raw)
    return {int(s): s.name.lower() for s in Status}


@dataclass(frozen=True)
class TimingSummary:
    """Loop timing of one run.

    Attributes
    ----------
    stage_names : list of str
    p50_ms, p95_ms, max_ms : dict
        Per stage, and ``"total"`` for the sum of the stages.
    deadline_misses : int
    ticks : int
    period_ms : float
    """

    stage_names: list
    p50_ms: dict
    p95_ms: dict
    max_ms: dict
    deadline_misses: int
    ticks: int
    period_ms: float


def timing_summary(log: ServoLog) -> TimingSummary:
    """Per-stage latency percentiles and missed deadlines of a run."""
    rows = log.log
    running = rows["status"] < 100
    stages = list(log.attrs.get("stage_names") or [])
    ms = np.asarray(rows["stage_ms"][running], dtype=float)
    columns = {name: ms[:, i] for i, name in enumerate(stages)}
    columns["total"] = ms.sum(axis=1) if ms.size else np.zeros(0)

    def pct(q: float) -> dict:
        return {k: float(np.percentile(v, q)) if len(v) else float("nan") for k, v in columns.items()}

    rate = float(log.attrs.get("rate_hz") or float("nan"))
    return TimingSummary(
        stage_names=stages,
        p50_ms=pct(50),
        p95_ms=pct(95),
        max_ms={k: float(v.max()) if len(v) else float("nan") for k, v in columns.items()},
        deadline_misses=int(np.sum(rows["deadline_missed"][running])),
        ticks=int(running.sum()),
        period_ms=1e3 / rate if math.isfinite(rate) and rate > 0 else float("nan"),
    )
