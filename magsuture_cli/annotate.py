"""``msx annotate``: label the needle by hand in a local web page; import and export keypoint files."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from magsuture_cli._common import Number, echo_summary, existing_path


def _open_browser(url: str) -> bool:
    """Open ``url`` in a graphical browser when there is one (never a console browser that takes the terminal)."""
    import webbrowser

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        return bool(webbrowser.get().open(url, new=2))
    except webbrowser.Error:
        return False


def _check_export(path: str, option: str, inputs: list[Path | str | None]) -> None:
    """Refuse an export over an input or over a file that is not a keypoint file an export wrote."""
    from magsuture.annotate.exchange import is_keypoint_file
    from magsuture.formats.outputs import check_output, refuse_inputs

    refuse_inputs(path, inputs, option)
    if Path(path).is_file() and is_keypoint_file(path):
        return  # an earlier export: a rerun replaces it
    check_output(path, "keypoints", inputs, option=option)


def _summary_line(summary: dict[str, int]) -> str:
    return (f"{summary['keyframes']} keyframes, {summary['interpolated']} interpolated, {summary['model']} from the model, "
            f"{summary['imported']} imported, {summary['not_visible']} not visible, {summary['unlabelled']} unlabelled")


@click.command("annotate")
@click.argument("video", type=existing_path())
@click.option("--dish", "dish_path", type=existing_path(), default=None,
              help="dish.yaml from msx calibrate-dish; gives the needle's length in px for snapping and interpolation "
                   "[default: VIDEO stem + .dish.yaml when it exists].")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Labels file, resumed when it exists [default: VIDEO stem + .labels.h5].")
@click.option("--init", "init", type=existing_path(), default=None,
              help="poses.h5 from msx localize-video: pre-fill unlabelled frames and list the model's unsure frames first.")
@click.option("--port", type=Number(0, 65535, integer=True), default=0, help="Port on 127.0.0.1; 0 picks a free one.")
@click.option("--no-browser", is_flag=True, help="Only print the URL; do not open a browser.")
@click.option("--import", "import_path", type=existing_path(), default=None,
              help="Make --out from a keypoint CSV (frame,tail_u,tail_v,tip_u,tip_v[,tip_visible,tail_visible]) "
                   "or JSON file instead of starting the page.")
@click.option("--interpolate", is_flag=True, help="With --import: fill the frames between imported rows by interpolation.")
@click.option("--export-csv", "export_csv", type=click.Path(dir_okay=False), default=None,
              help="Write the labelled frames of --out as keypoint CSV and exit.")
@click.option("--export-json", "export_json", type=click.Path(dir_okay=False), default=None,
              help="Write the labelled frames of --out as keypoint JSON and exit.")
@click.option("--category", type=click.Choice(["A", "B", "C", "D"], case_sensitive=False), default=None, metavar="A|B|C|D",
              help="The video's category (A no/low blood, B heavy blood, C tissue, D blood and tissue).")
@click.option("--force-unlock", is_flag=True, help="Break another annotator's lock on --out (only when it is gone).")
@click.option("--jpeg-quality", type=Number(1, 100, integer=True), default=90, help="JPEG quality of the cached frames.")
@click.option("--cache-mb", type=Number(0, 2**20), default=512.0,
              help="Frame cache kept in memory, MiB; the rest goes to a temporary file.")
def command(video: str, dish_path: str | None, out: str | None, init: str | None, port: int, no_browser: bool,
            import_path: str | None, interpolate: bool, export_csv: str | None, export_json: str | None,
            category: str | None, force_unlock: bool, jpeg_quality: int, cache_mb: float) -> None:
    """Label the needle's TAIL and TIP in VIDEO in a local web page, saving every edit to labels.h5.

    Prints the page's URL (127.0.0.1 only) and serves until Ctrl-C; every edit is
    already saved then, and running it again resumes where you left off. With
    --import it builds the labels file from a keypoint CSV or JSON instead; with
    --export-csv/--export-json it writes the labels file's frames out.
    """
    from magsuture.annotate import export_labels, import_labels, start_annotator
    from magsuture.formats.dish import read_dish
    from magsuture.formats.labels import ORIGIN
    from magsuture.formats.outputs import check_output, same_file

    video_path = Path(video)
    out_path = Path(out) if out else video_path.with_name(video_path.stem + ".labels.h5")
    exporting = export_csv is not None or export_json is not None
    if import_path and exporting:
        raise click.UsageError("--import and --export-csv/--export-json do not go together; run them one after the other")
    if init and (import_path or exporting):
        raise click.UsageError("--init only goes with the annotation page, not with --import or --export-*")
    if interpolate and not import_path:
        raise click.UsageError("--interpolate goes with --import")
    if export_csv and export_json and same_file(export_csv, export_json):
        raise click.UsageError("--export-csv and --export-json name the same file; give two names")

    default_dish = video_path.with_name(video_path.stem + ".dish.yaml")
    dish_file = Path(dish_path) if dish_path else (default_dish if default_dish.is_file() else None)
    # Outputs never destroy inputs: checked before any work starts.
    inputs = [video_path, dish_file, import_path, init]
    if exporting:
        for option, target in (("--export-csv", export_csv), ("--export-json", export_json)):
            if target:
                _check_export(target, option, [*inputs, out_path])
    else:
        check_output(out_path, "labels", inputs, option="--out")

    if exporting:
        labels = export_labels(out_path, csv_path=export_csv, json_path=export_json)
        n = int(labels.labelled.sum())
        echo_summary([f"wrote {n} labelled frames of {out_path} to " + " and ".join(p for p in (export_csv, export_json) if p)])
        return

    dish = read_dish(dish_file) if dish_file is not None else None
    # Said once the work has started, so that a refusal stays one line.
    found_dish = [f"using the dish calibration {default_dish}"] if dish is not None and not dish_path else []

    if import_path:
        labels = import_labels(video_path, import_path, out_path, category=category, dish=dish,
                               interpolate=interpolate, force_unlock=force_unlock)
        n_imported = int((labels.origin == ORIGIN["imported"]).sum())
        echo_summary(found_dish + [f"wrote {out_path}: {labels.n_frames} frames, {n_imported} imported"
                      + (f", category {labels.category}" if labels.category else "")])
        return

    annotator = start_annotator(video_path, out_path, dish=dish, init=init, category=category, port=port,
                                force_unlock=force_unlock, jpeg_quality=jpeg_quality, cache_memory_mb=cache_mb)
    # Any stop signal ends like Ctrl-C (magsuture_cli.main.install_stop_handlers): lock released, side file written.
    try:
        click.echo(annotator.url)
        echo_summary(found_dish + [f"annotating {video_path} -> {out_path} ({annotator.session.n_frames} frames); "
                      "every edit is saved at once; Ctrl-C stops"])
        if not no_browser and not _open_browser(annotator.url):
            echo_summary(["no browser opened: open the URL above"])
        annotator.server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        summary = annotator.session.summary()
        annotator.close()
    echo_summary([f"stopped; {out_path}: {_summary_line(summary)}"])
