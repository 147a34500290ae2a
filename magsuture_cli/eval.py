"""``msx eval``: the paper's metrics per category, as a table, metrics.json/metrics.csv and PNG plots.

One command, three evaluations chosen by the inputs (each file's ``msx_format``):
poses files with ``--labels`` (localization), ``--model`` with ``--dataset``
(segmentation and classification), or servo logs (control). A report directory
(or its metrics.json) as the only input prints that report again.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import click

from magsuture_cli._common import Number


def _file_kind(path: Path) -> str:
    """The msx file kind of ``path``: an eval report, or the ``msx_format`` of an HDF5 file."""
    from magsuture.errors import InputError
    from magsuture.formats.h5common import open_h5, read_attrs
    from magsuture.metrics.report import JSON_NAME

    if path.is_dir() or path.suffix == ".json":
        if (path / JSON_NAME).is_file() if path.is_dir() else path.is_file():
            return "eval_report"
        raise InputError(f"{path}: not a report directory (no {JSON_NAME} in it)")
    with open_h5(path, "poses, servo_log") as f:
        kind = read_attrs(f).get("msx_format")
    if kind is None:
        raise InputError(f"{path}: not an msx file (no 'msx_format' attribute); expected poses.h5 or servo.h5 files")
    return str(kind)


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}-{seen[n]}")
    return out


def _cell(row: dict, head, kind: str, with_paper: bool) -> str:
    from magsuture.metrics.paper import paper_value

    v = row[head.metric]
    text = "-" if isinstance(v, float) and not math.isfinite(v) else f"{float(v) * head.scale:.{head.digits}f}"
    if with_paper:
        pv = paper_value(kind, head.metric, row["category"] if row["scope"] != "overall" else "all")
        if pv is not None:
            text += f" [dim]({pv.text(head.scale, head.digits)})[/dim]"
    return text


def _console():
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=220, soft_wrap=False)


def print_report(report) -> None:
    """Tables of the report's headline metrics; group rows carry the paper's value in brackets."""
    from rich.table import Table

    from magsuture.metrics.report import HEADLINES

    console = _console()
    heads = HEADLINES[report.kind]
    for pose in dict.fromkeys(r.get("pose", "") for r in report.rows):
        rows = [r for r in report.rows if r.get("pose", "") == pose]
        title = f"{report.kind}" + (f", {pose} pose" if pose else "")
        caption = "(grey) the paper's value: ~ approximately, < upper bound"
        if report.kind == "localization":
            caption += "; the RMS and heading errors cover the correct detections only (correct %)"
        table = Table(title=title, caption=caption, caption_justify="left")
        table.add_column("name")
        table.add_column("cat", justify="center")
        for h in heads:
            table.add_column(h.header, justify="right")
        for k, r in enumerate(rows):
            group = r["scope"] not in ("video", "run")
            last_of_scope = k + 1 == len(rows) or rows[k + 1]["scope"] != r["scope"]
            style = "bold" if r["scope"] == "overall" else None
            table.add_row(r["name"], r["category"], *(_cell(r, h, report.kind, group) for h in heads), style=style, end_section=last_of_scope)
        console.print(table)
    for note in report.notes:
        console.print(f"[dim]- {note}[/dim]", highlight=False)


def print_comparison(comparison, old_label: str) -> None:
    """The headline metrics of the new report, each with its change against the old one."""
    from rich.table import Table

    from magsuture.metrics.report import HEADLINES

    console = _console()
    heads = [h for h in HEADLINES[comparison.kind] if not h.metric.startswith("n_")]
    by_key: dict[tuple, dict] = {}
    for d in comparison.differences:
        by_key.setdefault((d.scope, d.name, d.pose), {})[d.metric] = d
    table = Table(title=f"change against {old_label} (green: better, red: worse)")
    table.add_column("name")
    table.add_column("pose")
    for h in heads:
        table.add_column(h.header, justify="right")
    for (scope, name, pose), diffs in by_key.items():
        cells = []
        for h in heads:
            d = diffs.get(h.metric)
            if d is None or not math.isfinite(d.new):
                cells.append("-")
                continue
            delta = "" if not math.isfinite(d.delta) else f" ({d.delta * h.scale:+.{h.digits}f})"
            cells.append(_coloured(f"{d.new * h.scale:.{h.digits}f}{delta}", d.verdict))
        table.add_row(name if scope != "overall" else "[bold]all[/bold]", pose, *cells)
    console.print(table)
    print_chance(by_key, heads)
    counts = {"better": 0, "worse": 0}
    for d in comparison.differences:
        if d.metric in {h.metric for h in heads} and d.verdict in counts:
            counts[d.verdict] += 1
    console.print(f"headline values better: {counts['better']}, worse: {counts['worse']}", highlight=False)
    for label, keys in (("only in the new report", comparison.only_new), ("only in the old report", comparison.only_old)):
        if keys:
            console.print(f"[dim]{label}: {', '.join('/'.join(k for k in key if k) for key in keys)}[/dim]", highlight=False)


def _coloured(text: str, verdict: str) -> str:
    """``text`` in green where better, red where worse (rich markup)."""
    colour = {"better": "green", "worse": "red"}.get(verdict)
    return f"[{colour}]{text}[/{colour}]" if colour else text


def print_chance(by_key: dict, heads) -> None:
    """Each category's change with its 95% interval over the clips both reports scored (where there are two or more)."""
    from rich.table import Table

    shown = [h for h in heads if h.metric in ("correct_rate", "no_detection_rate", "incorrect_detection_rate", "rms_center_mm", "flip_rate")]
    rows = [(key, diffs) for key, diffs in by_key.items() if any(d.n_clips for d in diffs.values())]
    if not rows or not shown:
        return
    table = Table(title="a category's change and its 95% interval over its clips: better or worse only where the interval excludes 0")
    for name in ("name", "pose", "clips", *(h.header for h in shown)):
        table.add_column(name, justify="left" if name in ("name", "pose") else "right")
    for (scope, name, pose), diffs in rows:
        cells = []
        for h in shown:
            d = diffs.get(h.metric)
            if d is None or not (d.n_clips and math.isfinite(d.delta) and math.isfinite(d.low)):
                cells.append("-")
                continue
            cells.append(_coloured(f"{d.delta * h.scale:+.{h.digits}f} [{d.low * h.scale:+.{h.digits}f}, {d.high * h.scale:+.{h.digits}f}]",
                                   d.verdict))
        n = max(d.n_clips for d in diffs.values())
        table.add_row(name if scope != "overall" else "[bold]all[/bold]", pose, str(n), *cells)
    _console().print(table)


def _model_predict_fn(model_dir: Path, backend: str, threads: int):
    """``predict_fn`` for :func:`magsuture.metrics.segmentation.evaluate_segmentation` from a model directory."""
    import numpy as np

    from magsuture.errors import InputError

    try:
        from magsuture.localize.runtime import open_localizer
        from magsuture.nn.augment import normalize_array
    except ImportError as exc:
        raise InputError(f"--model {model_dir}: the network code is not available ({exc})") from None
    runner = open_localizer(model_dir, backend=backend, threads=threads).runner

    def predict(images):
        mask, bits = runner(normalize_array(images))
        return np.asarray(mask, dtype=np.float32), np.asarray(bits, dtype=np.float32)

    return predict


def _dataset_indices(reader, videos: tuple[str, ...]):
    import numpy as np

    from magsuture.errors import InputError
    from magsuture.metrics.localization_eval import same_video

    wanted = [v.strip() for item in videos for v in item.split(",") if v.strip()]
    if not wanted:
        return None
    chosen = []
    for w in wanted:
        hits = [i for i, name in enumerate(reader.videos) if same_video(w, name)]
        if not hits and w.isdigit() and int(w) < len(reader.videos):
            hits = [int(w)]
        if not hits:
            raise InputError(f"--videos {w}: no such video in {reader.path}; it holds {', '.join(reader.videos) or 'none'}")
        chosen.extend(hits)
    return np.flatnonzero(np.isin(reader.video_index, chosen))


@click.command("eval")
@click.argument("inputs", nargs=-1, type=click.Path(exists=True))
@click.option("--labels", multiple=True, type=click.Path(exists=True, dir_okay=False), help="labels.h5 of the poses files' videos (repeat; paired by video name, else by order).")
@click.option("--model", type=click.Path(exists=True, file_okay=False), default=None, help="Model directory to evaluate on --dataset.")
@click.option("--dataset", type=click.Path(exists=True, dir_okay=False), default=None, help="dataset.h5 for --model.")
@click.option("--videos", multiple=True, help="Dataset videos to evaluate: name, stem or index (repeat or comma-separate) [default: all].")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="report", help="Directory for metrics.json, metrics.csv and the plots.")
@click.option("--compare", "compare_to", type=click.Path(exists=True), default=None, help="An earlier report (directory or metrics.json): print the change against it.")
@click.option("--incorrect-threshold-mm", type=Number(0, min_open=True), default=5.0, help="A detection further than this from the true centre is incorrect, mm.")
@click.option("--flip-threshold-deg", type=Number(0, 180, min_open=True), default=90.0, help="A heading further off than this is a flip, degrees.")
@click.option("--settle-threshold-mm", type=Number(0, min_open=True), default=5.0, help="Servo runs settle once the tip error stays below this, mm.")
@click.option("--saturation-fraction", type=Number(0, 1, min_open=True), default=0.99, help="A coil is saturated at |I| >= this fraction of I_max.")
@click.option("--batch-size", type=Number(1, 4096, integer=True), default=8, help="Frames per network call (--model).")
@click.option("--backend", default="auto", help="Inference backend for --model (see msx system).")
@click.option("--threads", type=Number(1, 1024, integer=True), default=2, help="CPU threads for --model.")
@click.option("--plots/--no-plots", default=True, help="Write PNG plots beside the metrics.")
def command(inputs, labels, model, dataset, videos, out_dir, compare_to, incorrect_threshold_mm, flip_threshold_deg,
            settle_threshold_mm, saturation_fraction, batch_size, backend, threads, plots) -> None:
    """Evaluate localization (POSES.h5... --labels LABELS.h5...), a model (--model M --dataset D) or servo runs (SERVO.h5...).

    Prints per video/run, per category A-D and overall the paper's metrics, with
    the paper's values beside ours, and writes metrics.json, metrics.csv and PNG
    plots to --out. A report directory as the only input prints it again.
    """
    from magsuture.errors import InputError
    from magsuture.metrics import plots as mplots
    from magsuture.metrics.report import Report, compare_reports, read_report, write_report

    from magsuture_cli._common import echo_summary, progress_bar

    paths = [Path(p) for p in inputs]
    kinds = {p: _file_kind(p) for p in paths}
    out = Path(out_dir)
    alone = len(paths) == 1 and kinds[paths[0]] == "eval_report" and not labels and not (model or dataset)
    if not alone:
        from magsuture.metrics.report import JSON_NAME

        compared = None if not compare_to else (Path(compare_to) / JSON_NAME if Path(compare_to).is_dir() else Path(compare_to))
        report_inputs = [*paths, *map(Path, labels), *([Path(dataset)] if dataset else []), *([compared] if compared else [])]
        if model:
            report_inputs += [p for p in Path(model).iterdir() if p.is_file()]
        check_report_outputs(out, report_inputs, plots)
    # Read before anything is written: a report compared with the one it replaces is read first.
    old_report = read_report(compare_to) if compare_to else None
    written: list[Path] = []
    figures: list = []
    if model or dataset:
        if not (model and dataset):
            raise click.UsageError("--model and --dataset go together")
        if paths:
            raise click.UsageError("--model/--dataset evaluate a model; give no other input files with them")
        from magsuture.formats.dataset import DatasetReader
        from magsuture.metrics.segmentation import evaluate_segmentation, segmentation_rows

        with DatasetReader(dataset) as reader:
            indices = _dataset_indices(reader, videos)
            n = len(reader) if indices is None else len(indices)
            if n == 0:
                which = f" of --videos {', '.join(videos)}" if indices is not None else ""
                raise InputError(f"--dataset {dataset}: holds no samples{which}; nothing to evaluate")
            predict = _model_predict_fn(Path(model), backend, threads)
            with progress_bar("segmenting", n) as advance:
                counts = evaluate_segmentation(reader, predict, indices, batch_size, advance)
        report = Report("segmentation", segmentation_rows(counts), {"model": str(model), "dataset": str(dataset), "videos": list(videos)},
                        ["Mask metrics pool pixel counts over a group's frames; bit metrics are over frames with the needle present."],
                        [str(model), str(dataset)])
    elif alone:
        report = read_report(paths[0])
        out = None
    else:
        if videos:
            raise click.UsageError("--videos selects dataset videos for --model")
        if labels:
            # `--labels a.labels.h5 b.labels.h5 ...` (a shell glob after --labels): the files after the
            # first land among the inputs; labels files there are labels, as the user meant.
            extra = [p for p, k in kinds.items() if k == "labels"]
            labels = [*labels, *map(str, extra)]
            paths = [p for p in paths if kinds[p] != "labels"]
            kinds = {p: k for p, k in kinds.items() if k != "labels"}
        for p, k in kinds.items():
            if k not in ("poses", "servo_log"):
                hint = {"labels": "; pass labels files with --labels", "dataset": "; evaluate a model with --model M --dataset D"}.get(k, "")
                raise InputError(f"{p}: holds a '{k}' file; expected poses.h5 (with --labels) or servo.h5 files{hint}")
        found = set(kinds.values())
        if not paths:
            raise click.UsageError("give poses.h5 files with --labels, servo.h5 files, or --model with --dataset")
        if len(found) > 1:
            raise InputError("poses and servo logs given together; evaluate one kind at a time (" + ", ".join(f"{p}: {k}" for p, k in kinds.items()) + ")")
        if "poses" in found:
            report, figures = _localization(paths, [Path(x) for x in labels], incorrect_threshold_mm, flip_threshold_deg, progress_bar)
        else:
            if labels:
                raise click.UsageError("--labels go with poses files, not servo logs")
            report, figures = _control(paths, settle_threshold_mm, saturation_fraction)
    if out is not None:
        files = write_report(out, report)
        written += [files["json"], files["csv"]]
        if plots:
            written.append(mplots.category_bars(report, out / f"{report.kind}_bars.png"))
            if report.kind == "localization" and any(r["pose"] == "filtered" for r in report.rows):
                written.append(mplots.category_bars(report, out / "localization_bars_filtered.png", pose="filtered"))
            if report.kind != "segmentation":
                for name, draw in figures:
                    written.append(draw(out / name))
    print_report(report)
    if old_report is not None:
        print_comparison(compare_reports(report, old_report), str(compare_to))
    if written:
        echo_summary([f"wrote {len(written)} files to {out}: " + ", ".join(p.name for p in written[:4]) + (" ..." if len(written) > 4 else "")])


def check_report_outputs(out: Path, inputs, plots: bool) -> None:
    """Refuse, before any work, a report folder whose files would replace an input or a file msx did not write.

    ``metrics.json`` may replace only an eval report; ``metrics.csv`` only the one beside such a
    report; the plots only images. None of them may be one of the command's inputs.
    """
    from magsuture.errors import InputError
    from magsuture.formats.outputs import check_output, file_kind, refuse_inputs
    from magsuture.metrics.report import CSV_NAME, KIND, JSON_NAME

    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; expected a folder for metrics.json, metrics.csv and the plots")
    json_path, csv_path = out / JSON_NAME, out / CSV_NAME
    for path in (json_path, csv_path):
        refuse_inputs(path, inputs)
    json_kind = file_kind(json_path) if json_path.is_file() else None
    if json_path.is_dir() or (json_path.exists() and json_kind != KIND):
        holds = f"a '{json_kind}' file" if json_kind else "a file msx did not write"
        raise InputError(f"--out {json_path}: exists and holds {holds}; msx replaces only an eval report there "
                         "(choose another --out, or remove it first)")
    if csv_path.is_dir() or (csv_path.exists() and json_kind != KIND):
        raise InputError(f"--out {csv_path}: exists beside no eval report; msx replaces a metrics.csv only in a report folder "
                         "(choose another --out, or remove it first)")
    if plots and out.is_dir():
        for png in out.glob("*.png"):
            check_output(png, "image", inputs, option="--out")


def _localization(poses, labels, incorrect_threshold_mm, flip_threshold_deg, progress_bar):
    from magsuture.metrics import plots as mplots
    from magsuture.metrics.localization import LocalizationConfig
    from magsuture.metrics.localization_eval import evaluate_localization, pair_poses_with_labels
    from magsuture.metrics.report import Report

    config = LocalizationConfig(incorrect_threshold_mm=incorrect_threshold_mm, flip_threshold_deg=flip_threshold_deg)
    pairs = pair_poses_with_labels(poses, labels)
    with progress_bar("evaluating", len(pairs), unit="video") as advance:
        result = evaluate_localization(pairs, config=config, progress=advance)
    report = Report("localization", result.rows, asdict(config), result.notes,
                    [str(p) for pair in pairs for p in (pair.poses_path, pair.labels_path)])
    names = _unique_names([v.name for v in result.videos])
    figures = [
        (f"errors_{n}.png", lambda path, v=v: mplots.error_timeline(v.errors["raw"], path, title=f"{v.name} (category {v.category})",
                                                                 threshold_mm=config.incorrect_threshold_mm))
        for n, v in zip(names, result.videos)
    ]
    return report, figures


def _control(paths, settle_threshold_mm, saturation_fraction):
    from magsuture.formats.servo_log import read_servo_log
    from magsuture.metrics import plots as mplots
    from magsuture.metrics.control import ControlConfig, control_notes, control_rows, current_limit, run_name, servo_series
    from magsuture.metrics.report import Report

    config = ControlConfig(settle_threshold_mm=settle_threshold_mm, saturation_fraction=saturation_fraction)
    names = _unique_names([run_name(p) for p in paths])
    logs = [read_servo_log(p) for p in paths]
    series = [servo_series(lg, name=n) for lg, n in zip(logs, names)]
    limits = [(n, *current_limit(lg.attrs)) for n, lg in zip(names, logs)]
    report = Report("control", control_rows(series, config), asdict(config), control_notes(series, config, limits), [str(p) for p in paths])
    figures = [
        (f"servo_{s.name}.png", lambda path, s=s: mplots.servo_run_plot(s, path, dish_radius_mm=s.dish_radius_mm, threshold_mm=config.settle_threshold_mm))
        for s in series
    ]
    return report, figures
