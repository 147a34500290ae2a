"""Closed-loop metrics of servo runs (paper Sec. VI-C, Fig. 8): tip tracking, currents, loop timing.

The tracking error of a tick is ``|tip - tip_ref|`` with the TRUE tip in a
simulation. On a rig there is no ground truth (``tip_true_mm`` is NaN) and the
localized tip is used instead, which hides localization error; the report says
which one a run used. The settling time is the time from the run's first tick
to the first tick after which the error stays below ``settle_threshold_mm``.
A coil counts as saturated at ``|I| >= saturation_fraction * I_max``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from magsuture.errors import InputError
from magsuture.formats.servo_log import ServoLog
from magsuture.metrics.spans import true_runs
from magsuture.metrics.servo import NO_END_EVENT, end_of, holds_of
from magsuture.servo.safety import Status

__all__ = [
    "ControlConfig",
    "CONTROL_METRICS",
    "ServoSeries",
    "current_limit",
    "servo_series",
    "settling_time",
    "summarize_control",
    "control_rows",
    "control_notes",
    "run_name",
]

DEFAULT_CURRENT_LIMIT_A = 10.0
"""``I_max`` of the default rig, used when a log does not name its rig's limit."""

CONTROL_METRICS: tuple[str, ...] = (
    "n_runs",
    "n_ticks",
    "duration_s",
    "tracked_fraction",
    "tip_rms_mm",
    "tip_max_mm",
    "tip_rms_settled_mm",
    "settling_s",
    "n_settled",
    "current_rms_A",
    "current_peak_A",
    "saturated_fraction",
    "loop_p50_ms",
    "loop_p95_ms",
    "loop_max_ms",
    "deadline_missed_fraction",
    "n_holds",
    "held_s",
    "n_events",
    "tip_source",
    "stop",
)
"""Metric names of a control row, in column order."""


@dataclass(frozen=True)
class ControlConfig:
    """Thresholds of the control metrics.

    Parameters
    ----------
    settle_threshold_mm : float
        The run has settled once the tip error stays below this (default 5 mm,
        above the paper's 2.6-3.7 mm RMS so that a hardware run can settle).
    saturation_fraction : float
        A coil is saturated at ``|I| >= saturation_fraction * I_max`` (default 0.99).
    """

    settle_threshold_mm: float = 5.0
    saturation_fraction: float = 0.99

    def __post_init__(self) -> None:
        if not (math.isfinite(self.settle_threshold_mm) and self.settle_threshold_mm > 0):
            raise InputError(f"settling threshold must be a positive number of mm, got {self.settle_threshold_mm}")
        if not (0 < self.saturation_fraction <= 1):
            raise InputError(f"saturation fraction must lie in (0, 1], got {self.saturation_fraction}")


@dataclass
class ServoSeries:
    """One run's per-tick series, ready for metrics and plots.

    Attributes
    ----------
    name, environment : str
        Run name (file stem) and category A-D (``'?'`` when the log names none).
    t_s : (N,) float
        Tick times.
    tip_ref_mm, tip_mm : (N, 2) float
        Reference and evaluated tip (true in simulation, measured on a rig).
    error_mm : (N,) float
        ``|tip - tip_ref|`` (NaN where either is unknown).
    tip_source : str
        ``'true'`` or ``'measured'``.
    currents_A : (N, 4) float
        Commanded currents.
    current_limit_A : float
        ``I_max`` used for saturation.
    loop_ms : (N,) float
        Total latency of each tick.
    deadline_missed : (N,) bool
    n_events : int
        Safety stops and other events logged.
    dish_radius_mm : float
        The rig's dish radius (for plots).
    stop : str
        How the run ended (the final row's status name, e.g. ``end_of_path``).
    n_holds : int
        Holds the run took instead of a stop for a lost localization (``msx servo --recover``).
    held_s : float
        Time spent in them (their rows are dropped from the series).
    held_between_s : float
        The part of it between the series' first and last ticks (``duration_s`` leaves it out).
    hold_spans_s : list of (float, float)
        Loop time of each hold's first and last row (for plots).
    """

    name: str
    environment: str
    t_s: np.ndarray
    tip_ref_mm: np.ndarray
    tip_mm: np.ndarray
    error_mm: np.ndarray
    tip_source: str
    currents_A: np.ndarray
    current_limit_A: float
    loop_ms: np.ndarray
    deadline_missed: np.ndarray
    n_events: int
    dish_radius_mm: float = 42.5
    stop: str = ""
    n_holds: int = 0
    held_s: float = 0.0
    held_between_s: float = 0.0
    hold_spans_s: list = field(default_factory=list)


def _rig(attrs: dict) -> dict:
    text = attrs.get("rig_yaml")
    if not text:
        return {}
    try:
        rig = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    return rig if isinstance(rig, dict) else {}


def current_limit(attrs: dict) -> tuple[float, str]:
    """``I_max`` of a log's rig and where it came from (an attribute, ``rig_yaml``, or the default)."""
    value = attrs.get("current_limit_A")
    if value is not None:
        return float(value), "attribute current_limit_A"
    rig = _rig(attrs)
    if rig.get("current_limit_A") is not None:
        return float(rig["current_limit_A"]), "rig_yaml"
    return DEFAULT_CURRENT_LIMIT_A, "default"


def _loop_ms(servo: ServoLog) -> np.ndarray:
    stages = servo.log.get("stage_ms")
    n = len(servo)
    if stages is None or stages.ndim != 2 or stages.shape[1] == 0:
        return np.full(n, np.nan)
    names = servo.attrs.get("stage_names") or []
    names = [names] if isinstance(names, str) else list(names)
    if "total" in names:
        return stages[:, names.index("total")].astype(float)
    # Without a total column, stages in series sum to the tick's time.
    return np.nansum(stages.astype(float), axis=1)


def servo_series(servo: ServoLog, *, name: str = "") -> ServoSeries:
    """The per-tick series of one run.

    Parameters
    ----------
    servo : ServoLog
        From :func:`magsuture.formats.servo_log.read_servo_log`.
    name : str
        Run name for tables and plots.
    """
    logd = servo.log
    # A simulation has a true tip in its rows (a run stopped at the acquisition too, before its rows are dropped).
    simulated = bool(np.isfinite(logd["tip_true_mm"]).all(1).any())
    status = logd.get("status")
    stop = ""
    held_between = 0
    spans: list[tuple[float, float]] = []
    if status is not None and len(status):
        stop = end_of(servo)
        # The acquisition's rows come before the path (coils off, reference at the start): not tracking;
        # a run that never started its path has no tracking row at all (not even its zeroing row).
        # A hold's rows (coils off, the path's clock stopped, the needle looked for again) are no tracking either.
        keep = (status != int(Status.ACQUIRING)) & (status != int(Status.HOLDING))
        if len(status) > 1 and status[-2] == int(Status.HOLDING):
            keep[-1] = False  # the zeroing row of a hold that found no needle: the hold's state, not a tracking tick
        t_all = servo.log["t_s"].astype(float)
        spans = [(float(t_all[a]), float(t_all[b - 1])) for a, b in true_runs(status == int(Status.HOLDING))]
        kept = np.flatnonzero(keep)
        if len(kept):
            held_between = int(np.count_nonzero(status[kept[0]:kept[-1]] == int(Status.HOLDING)))
        if not keep[:-1].any():
            keep[:] = False
        if not keep.all():
            logd = {k: v[keep] for k, v in logd.items()}
    true = logd["tip_true_mm"]
    if simulated:
        tip, source = true, "true"
    else:
        tip, source = logd["tip_measured_mm"], "measured"
    ref = logd["tip_ref_mm"]
    error = np.hypot(*(tip - ref).T) if len(ref) else np.zeros(0)
    env = str(servo.attrs.get("environment") or "").strip().upper() or "?"
    limit, _ = current_limit(servo.attrs)
    n_holds, held_s = holds_of(servo)
    rate_hz = float(servo.attrs.get("rate_hz") or 30.0)
    return ServoSeries(
        name=name,
        environment=env if env in ("A", "B", "C", "D") else "?",
        t_s=logd["t_s"].astype(float),
        tip_ref_mm=ref,
        tip_mm=tip,
        error_mm=error,
        tip_source=source,
        currents_A=logd["currents_cmd_A"].astype(float),
        current_limit_A=limit,
        # The loop's timing covers every tick it ran, the acquisition's included (it localizes the same way).
        loop_ms=_loop_ms(servo),
        deadline_missed=servo.log["deadline_missed"].astype(bool),
        n_events=len(servo.events.get("t_s", [])),
        dish_radius_mm=float(_rig(servo.attrs).get("dish_diameter_mm", 85.0)) / 2.0,
        stop=stop,
        n_holds=n_holds,
        held_s=held_s,
        held_between_s=held_between / rate_hz,
        hold_spans_s=spans,
    )


def settling_time(t_s: np.ndarray, error_mm: np.ndarray, threshold_mm: float) -> float:
    """Time from ``t_s[0]`` to the first tick after which the error stays below ``threshold_mm``.

    Ticks with an unknown (NaN) error are ignored. Returns 0 when the error is
    below the threshold throughout and NaN when the run never settles (its last
    known error is at or above the threshold, or no error is known).
    """
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(error_mm, dtype=float)
    known = np.isfinite(e)
    if not known.any():
        return math.nan
    above = np.flatnonzero(known & (e >= threshold_mm))
    if not len(above):
        return 0.0
    later = np.flatnonzero(known & (np.arange(len(e)) > above[-1]))
    if not len(later):
        return math.nan
    return float(t[later[0]] - t[0])


def _percentile(values: np.ndarray, q: float) -> float:
    v = values[np.isfinite(values)]
    return float(np.percentile(v, q)) if len(v) else math.nan


def summarize_control(runs: Sequence[ServoSeries], config: ControlConfig = ControlConfig()) -> dict[str, float | int | str]:
    """Metrics of one or more runs; ticks are pooled, the settling time is the slowest run's.

    ``settling_s`` is NaN when any run never settles; ``n_settled`` counts the
    runs that did.
    """
    if not runs:
        raise InputError("no servo runs to summarize")
    err = np.concatenate([r.error_mm for r in runs])
    known = err[np.isfinite(err)]
    settles = [settling_time(r.t_s, r.error_mm, config.settle_threshold_mm) for r in runs]
    after = []
    for r, s in zip(runs, settles):
        if math.isfinite(s):
            after.append(r.error_mm[(r.t_s - r.t_s[0] >= s) & np.isfinite(r.error_mm)])
    after_err = np.concatenate(after) if after else np.zeros(0)
    currents = np.concatenate([r.currents_A for r in runs])
    finite_currents = np.isfinite(currents).all(1)
    currents = currents[finite_currents]
    saturated = np.concatenate(
        [np.any(np.abs(r.currents_A) >= config.saturation_fraction * r.current_limit_A, axis=1) for r in runs]
    )[finite_currents]
    loop = np.concatenate([r.loop_ms for r in runs])
    missed = np.concatenate([r.deadline_missed for r in runs])
    n = len(err)
    sources = sorted({r.tip_source for r in runs})
    return {
        "n_runs": len(runs),
        "n_ticks": n,
        "duration_s": float(sum(r.t_s[-1] - r.t_s[0] - r.held_between_s for r in runs if len(r.t_s))),
        "tracked_fraction": len(known) / n if n else math.nan,
        "tip_rms_mm": float(np.sqrt(np.mean(known**2))) if len(known) else math.nan,
        "tip_max_mm": float(known.max()) if len(known) else math.nan,
        "tip_rms_settled_mm": float(np.sqrt(np.mean(after_err**2))) if len(after_err) else math.nan,
        "settling_s": max(settles) if all(math.isfinite(s) for s in settles) else math.nan,
        "n_settled": sum(math.isfinite(s) for s in settles),
        "current_rms_A": float(np.sqrt(np.mean(currents**2))) if currents.size else math.nan,
        "current_peak_A": float(np.abs(currents).max()) if currents.size else math.nan,
        "saturated_fraction": float(saturated.mean()) if len(saturated) else math.nan,
        "loop_p50_ms": _percentile(loop, 50),
        "loop_p95_ms": _percentile(loop, 95),
        "loop_max_ms": float(np.nanmax(loop)) if np.isfinite(loop).any() else math.nan,
        "deadline_missed_fraction": float(missed.mean()) if len(missed) else math.nan,
        "n_holds": sum(r.n_holds for r in runs),
        "held_s": float(sum(r.held_s for r in runs)),
        "n_events": sum(r.n_events for r in runs),
        "tip_source": "+".join(sources),
        "stop": "+".join(sorted({r.stop for r in runs if r.stop})),
    }


def control_rows(runs: Sequence[ServoSeries], config: ControlConfig = ControlConfig()) -> list[dict]:
    """Report rows: one per run, one per environment present (A-D, then ``?``), overall."""
    rows = [{"scope": "run", "name": r.name, "category": r.environment, "pose": "", **summarize_control([r], config)} for r in runs]
    for env in ("A", "B", "C", "D", "?"):
        group = [r for r in runs if r.environment == env]
        if group:
            rows.append({"scope": "environment", "name": env, "category": env, "pose": "", **summarize_control(group, config)})
    rows.append({"scope": "overall", "name": "all", "category": "", "pose": "", **summarize_control(runs, config)})
    return rows


def control_notes(runs: Sequence[ServoSeries], config: ControlConfig, limits: Sequence[tuple[str, float, str]] = ()) -> list[str]:
    """What the control report's numbers mean, with the thresholds and sources used."""
    notes = [
        "Tip error = |tip - tip_ref|: the true tip in simulation; the localized tip on a rig (tip_source 'measured').",
        f"Settling: time to the first tick after which the tip error stays below {config.settle_threshold_mm:g} mm "
        "(NaN: never settled); environment rows give the slowest run's.",
        f"Saturated: a tick where some coil's commanded |I| >= {config.saturation_fraction:g} I_max; currents are the "
        "commanded ones.",
        "Loop time: the 'total' stage latency of each tick (the sum of the stages when there is no total); it and the "
        "missed deadlines cover every tick the loop ran, the acquisition's included (ticks counts the path's only).",
    ]
    held = [f"{r.name} {r.n_holds} ({r.held_s:.1f} s)" for r in runs if r.n_holds]
    if held:
        notes.append("Holds (a lost localization held with the coils off and the needle looked for again; their ticks are "
                     f"not tracking, n_holds and held_s in metrics.csv): {', '.join(held)}.")
    for r in runs:
        if r.stop == NO_END_EVENT:
            last = f"; its last row is at t = {r.t_s[-1]:.2f} s" if len(r.t_s) else ""
            notes.append(f"{r.name}: no end event: the run was killed or crashed (no stop row, no stop event){last}.")
    measured = [r.name for r in runs if r.tip_source == "measured"]
    if measured:
        notes.append(f"No ground truth in {', '.join(measured)}: their error is against the localized tip.")
    for name, value, source in limits:
        if source == "default":
            notes.append(f"{name}: no current limit recorded; assumed I_max = {value:g} A.")
    return notes


def run_name(path: str | Path) -> str:
    """A run's display name: its file stem without a ``.servo`` suffix."""
    stem = Path(path).stem
    return stem[: -len(".servo")] if stem.endswith(".servo") else stem
