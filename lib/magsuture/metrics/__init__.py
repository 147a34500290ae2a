"""The paper's evaluation metrics (Sec. V-VI, Figs. 6-8), per category, and their reports.

Modules:

* :mod:`~magsuture.metrics.localization`: per-frame classification and errors of poses, summaries.
* :mod:`~magsuture.metrics.localization_eval`: poses files against labels files (pairing, dish, rows).
* :mod:`~magsuture.metrics.segmentation`: mask IoU/precision/recall and per-bit accuracy of a model.
* :mod:`~magsuture.metrics.control`: tip tracking, currents and loop timing of servo logs, per category.
* :mod:`~magsuture.metrics.servo`: the numbers of one ``servo.h5`` (tracking error, timing, how it ended).
* :mod:`~magsuture.metrics.report`: ``metrics.json`` / ``metrics.csv`` with stable columns, comparison.
* :mod:`~magsuture.metrics.paper`: the paper's numbers to set beside ours.
* :mod:`~magsuture.metrics.plots`: PNG plots (matplotlib, Agg); import it explicitly.
"""

from __future__ import annotations

from magsuture.metrics.control import ControlConfig, ServoSeries, control_rows, servo_series, settling_time, summarize_control
from magsuture.metrics.localization import (
    FrameErrors,
    LocalizationConfig,
    LocalizationMetrics,
    concat_errors,
    frame_errors,
    summarize_localization,
)
from magsuture.metrics.localization_eval import LocalizationResult, evaluate_localization, pair_poses_with_labels
from magsuture.metrics.paper import PAPER, PaperValue, paper_value
from magsuture.metrics.report import Report, columns, compare_reports, read_report, write_report
from magsuture.metrics.segmentation import (
    SegmentationCounts,
    bit_counts,
    evaluate_segmentation,
    mask_counts,
    segmentation_rows,
    summarize_segmentation,
)

__all__ = [
    "ControlConfig",
    "FrameErrors",
    "LocalizationConfig",
    "LocalizationMetrics",
    "LocalizationResult",
    "PAPER",
    "PaperValue",
    "Report",
    "SegmentationCounts",
    "ServoSeries",
    "bit_counts",
    "columns",
    "compare_reports",
    "concat_errors",
    "control_rows",
    "evaluate_localization",
    "evaluate_segmentation",
    "frame_errors",
    "mask_counts",
    "pair_poses_with_labels",
    "paper_value",
    "read_report",
    "segmentation_rows",
    "servo_series",
    "settling_time",
    "summarize_control",
    "summarize_localization",
    "summarize_segmentation",
    "write_report",
]
