"""Evaluation reports: ``metrics.json`` and ``metrics.csv`` with stable columns, read back, compared.

A report holds one kind of evaluation (``localization``, ``segmentation`` or
``control``) as rows; every row has the key columns ``scope`` (``video``,
``category``, ``overall``; for control ``run``, ``environment``, ``overall``),
``name``, ``category`` and ``pose`` (``raw`` / ``filtered`` for localization,
empty otherwise), then the kind's metric columns in a fixed order
(:func:`columns`). Scripts may rely on these names; new metrics are only ever
appended.

``metrics.json`` (kind ``eval_report``, version 1)::

    {"msx_format": "eval_report", "msx_version": 1, "msx_software_version": ..., "msx_command": ...,
     "kind": "localization", "columns": [...], "rows": [{column: value}], "config": {...},
     "notes": ["..."], "inputs": ["..."]}

NaN values are written as JSON ``null`` (and as empty cells in the CSV) and read back as NaN.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import atomic_path, check_stamp, stamp
from magsuture.metrics.control import CONTROL_METRICS
from magsuture.metrics.localization import LOCALIZATION_METRICS
from magsuture.metrics.paired import category_intervals
from magsuture.metrics.segmentation import SEGMENTATION_METRICS

__all__ = [
    "KIND",
    "VERSION",
    "KINDS",
    "KEY_COLUMNS",
    "JSON_NAME",
    "CSV_NAME",
    "Report",
    "Headline",
    "HEADLINES",
    "Difference",
    "Comparison",
    "columns",
    "direction",
    "write_report",
    "read_report",
    "write_metrics_csv",
    "read_metrics_csv",
    "compare_reports",
]

KIND = "eval_report"
VERSION = 1
JSON_NAME = "metrics.json"
CSV_NAME = "metrics.csv"
KEY_COLUMNS = ("scope", "name", "category", "pose")
_METRICS: dict[str, tuple[str, ...]] = {
    "localization": LOCALIZATION_METRICS,
    "segmentation": SEGMENTATION_METRICS,
    "control": CONTROL_METRICS,
}
KINDS = tuple(_METRICS)
_TEXT_COLUMNS = {*KEY_COLUMNS, "tip_source", "stop"}


def columns(kind: str) -> tuple[str, ...]:
    """Every column of a ``kind`` report, in file order."""
    if kind not in _METRICS:
        raise InputError(f"unknown report kind '{kind}'; expected one of {', '.join(KINDS)}")
    return (*KEY_COLUMNS, *_METRICS[kind])


def _is_count(column: str) -> bool:
    return column.startswith("n_")


@dataclass
class Report:
    """One evaluation's rows and what produced them."""

    kind: str
    rows: list[dict[str, Any]]
    config: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)

    def row(self, scope: str, name: str, pose: str = "") -> dict[str, Any] | None:
        """The row with these keys, or None."""
        for r in self.rows:
            if r["scope"] == scope and r["name"] == name and r.get("pose", "") == pose:
                return r
        return None


@dataclass(frozen=True)
class Headline:
    """How a table or plot shows one metric: ``value * scale`` with ``digits`` decimals."""

    metric: str
    header: str
    scale: float = 1.0
    digits: int = 2


HEADLINES: dict[str, tuple[Headline, ...]] = {
    "localization": (
        Headline("n_frames", "frames", 1, 0),
        Headline("no_detection_rate", "no det. %", 100, 1),
        Headline("incorrect_detection_rate", "incorrect %", 100, 1),
        # The RMS errors cover the correct detections only: their share stands beside them.
        Headline("correct_rate", "correct %", 100, 1),
        Headline("rms_center_mm", "RMS centre mm (correct det.)", 1, 2),
        Headline("rms_along_mm", "along mm", 1, 2),
        Headline("rms_across_mm", "across mm", 1, 2),
        Headline("rms_tip_mm", "tip mm", 1, 2),
        Headline("flip_rate", "flips %", 100, 1),
        Headline("rms_heading_deg", "heading deg", 1, 2),
    ),
    "segmentation": (
        Headline("n_frames", "frames", 1, 0),
        Headline("iou", "IoU %", 100, 1),
        Headline("precision", "precision %", 100, 1),
        Headline("recall", "recall %", 100, 1),
        Headline("angle_up_accuracy", "up acc. %", 100, 1),
        Headline("angle_left_accuracy", "left acc. %", 100, 1),
        Headline("tip_visible_accuracy", "tip vis. acc. %", 100, 1),
        Headline("tail_visible_accuracy", "tail vis. acc. %", 100, 1),
    ),
    "control": (
        Headline("n_ticks", "ticks", 1, 0),
        Headline("tip_rms_mm", "tip RMS mm", 1, 2),
        Headline("tip_max_mm", "tip max mm", 1, 2),
        Headline("settling_s", "settle s", 1, 2),
        Headline("current_rms_A", "I RMS A", 1, 2),
        Headline("current_peak_A", "I peak A", 1, 2),
        Headline("saturated_fraction", "saturated %", 100, 1),
        Headline("loop_p50_ms", "loop p50 ms", 1, 1),
        Headline("loop_p95_ms", "p95 ms", 1, 1),
        Headline("loop_max_ms", "max ms", 1, 1),
        Headline("deadline_missed_fraction", "missed %", 100, 1),
    ),
}
"""The metrics a person looks at first, per kind, in table order."""

_HIGHER_IS_BETTER = ("correct_rate", "iou", "precision", "recall", "accuracy", "tracked_fraction", "n_settled")
_NEUTRAL = ("n_", "mean_", "current_", "duration_s", "tip_source", "stop")


def direction(metric: str) -> int:
    """+1 when a larger value is better, -1 when smaller is, 0 when neither (counts, biases, currents)."""
    if metric == "n_settled":
        return 1
    if metric.startswith(_NEUTRAL):
        return 0
    if metric in _HIGHER_IS_BETTER or metric.endswith(("_accuracy", "_precision", "_recall", "iou_frame_mean")):
        return 1
    return -1


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):  # numpy scalars
        return _json_value(value.item())
    return value


def _typed(column: str, value: Any, where: str) -> Any:
    """A cell read back (JSON value or CSV text) as its column's type."""
    if column in _TEXT_COLUMNS:
        return "" if value is None else str(value)
    if value is None or value == "":
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise FormatError(f"{where}: column '{column}' holds '{value}'; expected a number") from None
    if _is_count(column) and math.isfinite(number):
        return int(number)
    return number


def _check_rows(kind: str, rows: Sequence[Mapping[str, Any]], where: str) -> list[str]:
    cols = columns(kind)
    for i, r in enumerate(rows):
        missing = [c for c in cols if c not in r]
        if missing:
            raise FormatError(f"{where}: row {i} lacks column(s) {', '.join(missing)}")
    return list(cols)


def write_metrics_csv(path: os.PathLike | str, report: Report) -> Path:
    """Write ``report``'s rows as CSV with the kind's stable columns (NaN as an empty cell)."""
    cols = _check_rows(report.kind, report.rows, str(path))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(cols)
            for r in report.rows:
                cells = []
                for c in cols:
                    v = _json_value(r[c])
                    cells.append("" if v is None else (repr(v) if isinstance(v, float) else v))
                writer.writerow(cells)
    return Path(path)


def read_metrics_csv(path: os.PathLike | str, kind: str) -> list[dict[str, Any]]:
    """Rows of a ``metrics.csv`` of ``kind``, typed like the report's rows.

    Raises
    ------
    FormatError
        When the header is not the kind's columns (a file of another kind or version).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a metrics.csv")
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        cols = list(columns(kind))
        if header[: len(cols)] != cols:
            raise FormatError(f"{path}: columns {header[:6]}... are not those of a '{kind}' report ({cols[:6]}...)")
        return [{c: _typed(c, v, str(path)) for c, v in zip(header, cells)} for cells in reader]


def write_report(out_dir: os.PathLike | str, report: Report) -> dict[str, Path]:
    """Write ``metrics.json`` and ``metrics.csv`` into ``out_dir`` (created); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = _check_rows(report.kind, report.rows, str(out / JSON_NAME))
    body = {
        **stamp(KIND, VERSION),
        "kind": report.kind,
        "columns": cols,
        "rows": [{c: _json_value(r[c]) for c in cols} for r in report.rows],
        "config": {k: _json_value(v) for k, v in report.config.items()},
        "notes": list(report.notes),
        "inputs": [str(p) for p in report.inputs],
    }
    json_path = out / JSON_NAME
    with atomic_path(json_path) as tmp:
        tmp.write_text(json.dumps(body, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    csv_path = write_metrics_csv(out / CSV_NAME, report)
    for p in (json_path, csv_path):
        # The temporary file behind an atomic write is private (0600); a report is for the whole lab.
        p.chmod(0o644)
    return {"json": json_path, "csv": csv_path}


def read_report(path: os.PathLike | str) -> Report:
    """Read a report from its ``metrics.json`` or the directory holding it.

    Raises
    ------
    InputError, FormatError
        No such file, not JSON, not an ``eval_report``, unknown version or kind, missing columns.
    """
    path = Path(path)
    if path.is_dir():
        path = path / JSON_NAME
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a report written by msx eval (metrics.json)")
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc}); expected a report written by msx eval") from None
    if not isinstance(body, dict):
        raise FormatError(f"{path}: holds a JSON {type(body).__name__}; expected an eval_report object")
    check_stamp(path, body, KIND, (VERSION,))
    kind = body.get("kind")
    if kind not in _METRICS:
        raise FormatError(f"{path}: report kind '{kind}'; expected one of {', '.join(KINDS)}")
    rows = body.get("rows")
    if not isinstance(rows, list):
        raise FormatError(f"{path}: 'rows' is missing or not a list")
    cols = _check_rows(kind, rows, str(path))
    typed = [{c: _typed(c, r[c], str(path)) for c in cols} for r in rows]
    return Report(kind=kind, rows=typed, config=dict(body.get("config") or {}), notes=list(body.get("notes") or []), inputs=list(body.get("inputs") or []))


@dataclass(frozen=True)
class Difference:
    """One metric of one row in two reports: ``delta = new - old``; ``verdict`` better/worse/same/''.

    For a localization report's category and overall rows, ``low`` and ``high``
    bound the change's 95% interval over the ``n_clips`` clips both reports
    scored (:mod:`magsuture.metrics.paired`), and the verdict is better or worse
    only when the interval excludes zero; elsewhere they are NaN and 0.
    """

    scope: str
    name: str
    pose: str
    metric: str
    old: float
    new: float
    delta: float
    verdict: str
    low: float = math.nan
    high: float = math.nan
    n_clips: int = 0


@dataclass
class Comparison:
    """What changed between two reports of the same kind."""

    kind: str
    differences: list[Difference]
    only_new: list[tuple[str, str, str]]
    only_old: list[tuple[str, str, str]]

    def verdicts(self, metric: str | None = None) -> dict[str, int]:
        """How many differences were better, worse or the same (for ``metric`` or all)."""
        out = {"better": 0, "worse": 0, "same": 0}
        for d in self.differences:
            if (metric is None or d.metric == metric) and d.verdict in out:
                out[d.verdict] += 1
        return out


def _verdict(metric: str, old: float, new: float, rel_tol: float, abs_tol: float) -> str:
    sign = direction(metric)
    if not math.isfinite(old) and not math.isfinite(new):
        return "same"
    if not (math.isfinite(old) and math.isfinite(new)):
        # A metric that becomes defined (e.g. the first correct detection) is progress.
        return "" if sign == 0 else ("better" if math.isfinite(new) else "worse")
    if math.isclose(old, new, rel_tol=rel_tol, abs_tol=abs_tol):
        return "same"
    if sign == 0:
        return ""
    return "better" if (new - old) * sign > 0 else "worse"


def compare_reports(
    new: Report, old: Report, *, metrics: Sequence[str] | None = None, rel_tol: float = 1e-9, abs_tol: float = 1e-9
) -> Comparison:
    """Differences of every shared row between ``new`` and ``old``.

    Parameters
    ----------
    new, old : Report
        Two reports of the same kind.
    metrics : sequence of str, optional
        Metrics to compare (default every numeric metric of the kind).
    rel_tol, abs_tol : float
        Relative and absolute differences below which a value counts as the same
        (round-off, e.g. 1e-15 mm, is no change).

    Localization reports' category and overall rows are judged on their clips
    (:mod:`magsuture.metrics.paired`): a change is better or worse only when its
    95% interval over the clips both reports scored excludes zero.

    Raises
    ------
    InputError
        When the reports are of different kinds.
    """
    if new.kind != old.kind:
        raise InputError(f"cannot compare a '{new.kind}' report with a '{old.kind}' report; compare reports of the same kind")
    names = list(metrics) if metrics is not None else [m for m in _METRICS[new.kind] if m not in _TEXT_COLUMNS]
    unknown = [m for m in names if m not in _METRICS[new.kind]]
    if unknown:
        raise InputError(f"unknown metric(s) {', '.join(unknown)} for a '{new.kind}' report")

    def key(r: Mapping[str, Any]) -> tuple[str, str, str]:
        return (r["scope"], r["name"], r.get("pose", ""))

    old_rows = {key(r): r for r in old.rows}
    new_keys = [key(r) for r in new.rows]
    chance = {}
    if new.kind == "localization":
        chance = category_intervals(new.rows, old.rows, {m: direction(m) for m in names})
    diffs = []
    for r in new.rows:
        o = old_rows.get(key(r))
        if o is None:
            continue
        for m in names:
            a, b = float(o[m]), float(r[m])
            delta = b - a if math.isfinite(a) and math.isfinite(b) else math.nan
            d = Difference(r["scope"], r["name"], r.get("pose", ""), m, a, b, delta, _verdict(m, a, b, rel_tol, abs_tol))
            interval = chance.get(key(r), {}).get(m)
            if interval is not None and interval.verdict and d.verdict in ("better", "worse"):
                d = replace(d, verdict=interval.verdict, low=interval.low, high=interval.high, n_clips=interval.n_clips)
            elif interval is not None and interval.verdict and d.verdict == "same":
                d = replace(d, low=interval.low, high=interval.high, n_clips=interval.n_clips)
            diffs.append(d)
    return Comparison(
        kind=new.kind,
        differences=diffs,
        only_new=[k for k in new_keys if k not in old_rows],
        only_old=[k for k in old_rows if k not in set(new_keys)],
    )
