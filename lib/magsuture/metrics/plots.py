"""PNG plots: bars per category beside the paper's, errors over time, servo runs, a planned path over the dish.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg
canvas (not pyplot), so plotting needs no display and never changes the
process's matplotlib backend.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch, Polygon

from magsuture.control.planning import PathCheck, tissue_band_polygon
from magsuture.errors import InputError
from magsuture.formats.path import SuturePath
from magsuture.metrics.control import ServoSeries
from magsuture.metrics.localization import FrameErrors
from magsuture.metrics.paper import paper_value
from magsuture.metrics.report import HEADLINES, Report
from magsuture.metrics.spans import true_runs
from magsuture.rig import Rig

__all__ = ["category_bars", "draw_path_preview", "error_timeline", "servo_run_plot", "true_runs"]

_OURS = "#2b6cb0"
_PAPER = "#bbbbbb"
_GROUP_SCOPES = ("category", "environment", "overall")


def _save(fig: Figure, path: os.PathLike | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def category_bars(report: Report, path: os.PathLike | str, *, pose: str | None = None, metrics: Sequence[str] | None = None) -> Path:
    """Bars of the report's headline metrics per category (and overall), the paper's value beside each.

    Parameters
    ----------
    report : Report
        A report with ``category``/``environment`` and ``overall`` rows.
    path : path-like
        PNG to write.
    pose : str, optional
        Which pose variant's rows (default ``raw`` for localization, ``''`` otherwise).
    metrics : sequence of str, optional
        Metrics to plot (default the kind's headlines without counts).

    Returns
    -------
    Path
    """
    pose = pose if pose is not None else ("raw" if report.kind == "localization" else "")
    rows = [r for r in report.rows if r["scope"] in _GROUP_SCOPES and r.get("pose", "") == pose]
    if not rows:
        raise InputError(f"{path}: the {report.kind} report has no category or overall rows to plot")
    heads = [h for h in HEADLINES[report.kind] if not h.metric.startswith("n_")]
    if metrics is not None:
        heads = [h for h in heads if h.metric in metrics]
    ncols = min(3, len(heads))
    nrows = math.ceil(len(heads) / ncols)
    fig = Figure(figsize=(4.2 * ncols, 3.2 * nrows), layout="constrained")
    labels = [r["name"] if r["scope"] != "overall" else "all" for r in rows]
    x = np.arange(len(rows))
    width = 0.38
    for k, head in enumerate(heads):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        ours = np.asarray([float(r[head.metric]) * head.scale for r in rows])
        ax.bar(x - width / 2, np.nan_to_num(ours), width, color=_OURS, label="ours")
        for xi, v in zip(x, ours):
            ax.annotate("n/a" if not math.isfinite(v) else f"{v:.{head.digits}f}", (xi - width / 2, 0 if not math.isfinite(v) else v),
                        ha="center", va="bottom", fontsize=7, xytext=(0, 1), textcoords="offset points")
        for xi, r in zip(x, rows):
            pv = paper_value(report.kind, head.metric, r["category"] if r["scope"] != "overall" else "all")
            if pv is None:
                continue
            lo = pv.value * head.scale
            hi = (pv.high if pv.high is not None else pv.value) * head.scale
            if pv.relation == "range":
                ax.bar(xi + width / 2, hi - lo, width, bottom=lo, color=_PAPER, hatch="//", edgecolor="#666666")
            else:
                ax.bar(xi + width / 2, lo, width, color=_PAPER, hatch="//" if pv.relation != "=" else None, edgecolor="#666666")
            ax.annotate(pv.text(head.scale, head.digits), (xi + width / 2, hi), ha="center", va="bottom", fontsize=7,
                        color="#444444", xytext=(0, 1), textcoords="offset points")
        ax.set_xticks(x, labels)
        ax.set_title(head.header, fontsize=10)
        # Every headline is >= 0; a floor on the scale keeps round-off (1e-15) from filling the axes.
        top = max((p.get_y() + p.get_height() for p in ax.patches), default=0.0)
        ax.set_ylim(0, max(top * 1.18, 10.0 ** (1 - head.digits)))
        ax.grid(axis="y", alpha=0.3)
    handles = [Patch(color=_OURS, label="ours"),
               Patch(facecolor=_PAPER, edgecolor="#666666", label="paper"),
               Patch(facecolor=_PAPER, edgecolor="#666666", hatch="//", label="paper: approximately, upper bound or range")]
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    kind_title = {"localization": "Localization per category", "segmentation": "Segmentation and classification per category",
                  "control": "Tip-tracking control per environment"}
    fig.suptitle(kind_title[report.kind] + (f" ({pose} pose)" if pose else ""), fontsize=11)
    return _save(fig, path)


def _time_axis(errors: FrameErrors) -> tuple[np.ndarray, str]:
    t = np.asarray(errors.time_s, float)
    if len(t) and np.isfinite(t).all():
        return t, "time (s)"
    return errors.frame.astype(float), "frame"


def error_timeline(errors: FrameErrors, path: os.PathLike | str, *, title: str = "", threshold_mm: float | None = None) -> Path:
    """Centre and heading error over time, frames without a detection shaded, incorrect ones marked.

    Parameters
    ----------
    errors : FrameErrors
        One video's frames (in time order).
    path : path-like
        PNG to write.
    title : str
    threshold_mm : float, optional
        The incorrect-detection threshold, drawn as a line.
    """
    t, xlabel = _time_axis(errors)
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax_pos, ax_head = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    ax_head.sharex(ax_pos)
    ok = errors.correct
    shown = lambda v: np.where(ok, v, np.nan)  # noqa: E731 - errors of correct detections only, gaps elsewhere
    ax_pos.plot(t, shown(errors.center_error_mm), color="black", lw=1.0, label="|centre error|")
    ax_pos.plot(t, shown(errors.along_mm), color=_OURS, lw=0.8, label="along needle")
    ax_pos.plot(t, shown(errors.across_mm), color="#c05621", lw=0.8, label="across needle")
    bad = errors.incorrect & np.isfinite(errors.center_error_mm)
    if bad.any():
        top = threshold_mm * 1.5 if threshold_mm else np.nanmax(errors.center_error_mm)
        ax_pos.scatter(t[bad], np.minimum(errors.center_error_mm[bad], top), marker="x", color="#c53030", s=14, label="incorrect", zorder=3)
    if threshold_mm:
        ax_pos.axhline(threshold_mm, color="#c53030", ls="--", lw=0.8, label=f"{threshold_mm:g} mm threshold")
    heading = np.degrees(shown(errors.heading_error_corrected_rad))
    ax_head.plot(t, heading, color="black", lw=0.8, label="heading error (flip-corrected)")
    if errors.flipped.any():
        ax_head.scatter(t[errors.flipped], heading[errors.flipped], color="#d69e2e", s=12, label="flipped", zorder=3)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    for ax in (ax_pos, ax_head):
        for k, (a, b) in enumerate(true_runs(errors.no_detection)):
            ax.axvspan(t[a] - step / 2, t[b - 1] + step / 2, color="#a0aec0", alpha=0.35, lw=0, label="no detection" if k == 0 else None)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncols=3)
    # Room above the threshold line for the legend; a floor on the scales hides round-off.
    magnitudes = np.abs(np.concatenate([shown(errors.center_error_mm), shown(errors.along_mm), shown(errors.across_mm)]))
    low = float(np.nanmin(shown(np.minimum(errors.along_mm, errors.across_mm)))) if ok.any() else 0.0
    high = max(float(np.nanmax(magnitudes)) if ok.any() else 0.0, threshold_mm or 0.0, 0.1)
    ax_pos.set_ylim(min(low * 1.2, 0.0) - 0.05 * high, high * 1.4)
    span = max(float(np.nanmax(np.abs(heading))) if ok.any() else 0.0, 1.0)
    ax_head.set_ylim(-span * 1.3, span * 1.5)
    ax_pos.set_ylabel("centre error (mm)")
    ax_head.set_ylabel("heading error (deg)")
    ax_head.set_xlabel(xlabel)
    rate = errors.no_detection.mean() if len(errors) else math.nan
    fig.suptitle(f"{title}  (no detection {rate:.1%}, shaded)" if title else f"no detection {rate:.1%} (shaded)", fontsize=11)
    return _save(fig, path)


def _servo_view(ref_mm: np.ndarray, tip_mm: np.ndarray, dish_radius_mm: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """A square view (x, y limits, mm) around the path and the tip, so that millimetres show.

    The whole dish when no point is known; never more than the dish.
    """
    pts = np.concatenate([np.asarray(ref_mm, float).reshape(-1, 2), np.asarray(tip_mm, float).reshape(-1, 2)])
    pts = pts[np.isfinite(pts).all(1)]
    whole = dish_radius_mm * 1.05
    if not len(pts):
        return (-whole, whole), (-whole, whole)
    lo, hi = pts.min(0), pts.max(0)
    centre = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2 * 1.15, 3.0)
    if half >= whole:
        return (-whole, whole), (-whole, whole)
    return (float(centre[0] - half), float(centre[0] + half)), (float(centre[1] - half), float(centre[1] + half))


def servo_run_plot(series: ServoSeries, path: os.PathLike | str, *, dish_radius_mm: float = 42.5, threshold_mm: float | None = None) -> Path:
    """A servo run: the tip's path against the reference in the dish, and the tip error over time.

    Ticks without a known tip (localization failed on a rig) are shaded, and so, in
    another colour, are holds (the coils off while the needle was looked for again).

    Parameters
    ----------
    series : ServoSeries
    path : path-like
        PNG to write.
    dish_radius_mm : float
        Drawn as the dish rim (the view shows the path and the tip, zoomed in).
    threshold_mm : float, optional
        The settling threshold, drawn as a line.
    """
    fig = Figure(figsize=(11, 4.8), layout="constrained")
    ax_xy = fig.add_subplot(1, 2, 1)
    ax_err = fig.add_subplot(1, 2, 2)
    ax_xy.add_patch(Circle((0, 0), dish_radius_mm, fill=False, color="#999999", lw=1))
    ref, tip = series.tip_ref_mm, series.tip_mm
    ax_xy.plot(ref[:, 0], ref[:, 1], color="#c53030", ls="--", lw=1.2, label="reference")
    ax_xy.plot(tip[:, 0], tip[:, 1], color=_OURS, lw=1.0, label=f"tip ({series.tip_source})")
    if len(tip) and np.isfinite(tip).all(1).any():
        first = np.flatnonzero(np.isfinite(tip).all(1))[0]
        ax_xy.plot(*tip[first], "o", color=_OURS, ms=4, label="start")
    ax_xy.set_aspect("equal")
    (x0, x1), (y0, y1) = _servo_view(ref, tip, dish_radius_mm)
    ax_xy.set_xlim(x0, x1)
    ax_xy.set_ylim(y0, y1)
    ax_xy.set_xlabel("x (mm)")
    ax_xy.set_ylabel("y (mm)")
    ax_xy.grid(alpha=0.3)
    ax_xy.legend(fontsize=7, loc="upper right")
    t = series.t_s
    ax_err.plot(t, series.error_mm, color="black", lw=0.9, label="|tip - reference|")
    if threshold_mm:
        ax_err.axhline(threshold_mm, color="#c53030", ls="--", lw=0.8, label=f"{threshold_mm:g} mm")
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for k, (a, b) in enumerate(true_runs(~np.isfinite(series.error_mm))):
        ax_err.axvspan(t[a] - step / 2, t[b - 1] + step / 2, color="#a0aec0", alpha=0.35, lw=0, label="no localization" if k == 0 else None)
    for k, (a, b) in enumerate(series.hold_spans_s):
        ax_err.axvspan(a - step / 2, b + step / 2, color="#dd6b20", alpha=0.3, lw=0)
        # A hold of a fraction of a second is narrower than a pixel on a 200 s axis: its start is marked too.
        ax_err.axvline(a, color="#dd6b20", lw=1.0, ls=":", label="hold (coils off)" if k == 0 else None)
    peak = max(float(np.nanmax(series.error_mm)) if np.isfinite(series.error_mm).any() else 0.0, threshold_mm or 0.0)
    ax_err.set_ylim(0, max(peak * 1.2, 0.1))
    ax_err.set_xlabel("time (s)")
    ax_err.set_ylabel("tip error (mm)")
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize=7, loc="upper right")
    known = series.error_mm[np.isfinite(series.error_mm)]
    rms = float(np.sqrt(np.mean(known**2))) if len(known) else math.nan
    fig.suptitle(f"{series.name} (environment {series.environment}): tip RMS {rms:.2f} mm", fontsize=11)
    return _save(fig, path)


def draw_path_preview(
    out_png: Path | str,
    path: SuturePath,
    rig: Rig,
    check: PathCheck | None = None,
    *,
    needles: int = 8,
    size_px: int = 800,
) -> Path:
    """Draw the path over the dish, the tissue band and the workspace limit; write a PNG.

    Parameters
    ----------
    out_png : path-like
    path : SuturePath
    rig : Rig
    check : PathCheck or None
        Draws the predicted needle at ``needles`` instants and marks problems in red.
    needles : int
    size_px : int
        Width and height of the image.
    """
    out_png = Path(out_png)
    dish_r = rig.dish_radius_m / 1e-3
    dpi = 100
    fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    ax = fig.add_subplot()
    ax.add_patch(Circle((0, 0), dish_r, fill=True, facecolor="#f4f4f0", edgecolor="black", lw=1.5, label="dish"))
    if check is not None:
        ax.add_patch(Circle((0, 0), check.workspace_radius_mm, fill=False, ls="--", edgecolor="grey", lw=1, label="workspace"))
    if path.tissue is not None:
        ax.add_patch(Polygon(tissue_band_polygon(path.tissue), closed=True, facecolor="#e8a0a0", edgecolor="#a04040", alpha=0.7, label="tissue"))
    w = path.waypoints_mm
    ax.plot(w[:, 0], w[:, 1], "-", color="#1f4fbf", lw=1.5, label=f"tip path, {path.speed_mm_s:g} mm/s")
    ax.plot(w[:, 0], w[:, 1], "o", color="#1f4fbf", ms=3)
    label_every = max(1, math.ceil(len(w) / 12))
    for i in range(0, len(w), label_every):
        ax.annotate(str(i), w[i], textcoords="offset points", xytext=(4, 4), fontsize=7, color="#1f4fbf")
    if check is not None:
        body = check.body
        picks = np.linspace(0, len(body.t_s) - 1, max(2, needles)).astype(int)
        for n, k in enumerate(picks):
            ax.plot(*zip(body.tail_mm[k], body.tip_mm[k]), "-", color="0.2" if n == 0 else "0.55", lw=2 if n == 0 else 1)
            ax.plot(*body.tip_mm[k], ">", color="0.2", ms=3)
        for p in check.problems:
            ax.plot(*p.waypoint_mm, "x", color="red", ms=10, mew=2)
            ax.annotate(p.kind, p.waypoint_mm, textcoords="offset points", xytext=(6, -10), color="red", fontsize=8)
    ax.set_aspect("equal")
    lim = dish_r + 3
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    title = f"{path.kind} path: {len(w)} waypoints, {path.length_mm:.1f} mm, {path.duration_s:.0f} s"
    if check is not None:
        title += "  OK" if check.ok else f"  {len(check.problems)} problem(s)"
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out_png)
    return out_png
