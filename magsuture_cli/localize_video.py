"""``msx localize-video``: needle pose in every frame of recorded videos -> poses.h5."""

from __future__ import annotations

import os
from pathlib import Path

import click

from magsuture_cli._common import Number

_OVERLAY_SUFFIXES = (".mp4", ".avi", ".mkv")


def _model_fingerprint(card) -> str:
    """The model's identity for --resume: the SHA-256 of its weights that its card records, else a cheap fingerprint."""
    from magsuture.formats.labels import video_fingerprint

    sha = getattr(card, "weights_sha256", None)
    return str(sha) if sha else video_fingerprint(card.weights_file)


def _dish_beside(video: Path) -> Path:
    """The dish calibration msx calibrate-dish writes for a video (and msx annotate reads): VIDEO stem + .dish.yaml."""
    return video.with_name(video.stem + ".dish.yaml")


def _plan_outputs(videos, out, out_dir, overlay, debug_dir, inputs) -> list[tuple[Path, Path, Path | None]]:
    """(video, poses file, overlay) per video, every output checked before any work starts.

    Raises
    ------
    InputError
        An output that is an input, a folder or a file of another kind, one that
        cannot be written, or two videos that would write the same file.
    """
    from magsuture.errors import InputError
    from magsuture.formats.outputs import check_output, check_writable

    plan = []
    seen: dict[Path, Path] = {}
    for video in videos:
        vpath = Path(video)
        if out:
            out_path, option = Path(out), "--out"
        elif out_dir:
            out_path, option = Path(out_dir) / (vpath.stem + ".poses.h5"), "--out-dir"
        else:
            out_path, option = vpath.with_name(vpath.stem + ".poses.h5"), "the default output"
        ov = None
        if overlay:
            ov = Path(overlay) if len(videos) == 1 else Path(overlay) / (vpath.stem + ".overlay.mp4")
        for path, kind, opt in ((out_path, "poses", option), (ov, "video", "--overlay")):
            if path is None:
                continue
            check_output(path, kind, inputs, option=opt)
            if kind == "video" and path.suffix.lower() not in _OVERLAY_SUFFIXES:
                raise InputError(f"--overlay {path}: unsupported video suffix '{path.suffix}'; use .mp4 or .avi")
            key = Path(os.path.realpath(path))
            if key in seen:
                raise InputError(f"{opt} {path}: written twice (for {seen[key]} and {vpath}); give the videos different names")
            seen[key] = vpath
        plan.append((vpath, out_path, ov))
    if debug_dir:
        check_writable(Path(debug_dir), "--debug-dir", folder=True)
    return plan


def _parse_frames(spec: str | None) -> tuple[int, int | None]:
    if not spec:
        return 0, None
    try:
        a, _, b = spec.partition("-")
        start = int(a) if a else 0
        stop = int(b) + 1 if b else None
    except ValueError:
        raise click.BadParameter(f"'{spec}': expected a range like 0-500, 100- or -500", param_hint="--frames") from None
    if stop is not None and stop <= start:
        raise click.BadParameter(f"'{spec}': the range is empty", param_hint="--frames")
    return start, stop


@click.command("localize-video")
@click.argument("videos", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="poses.h5 to write (one video) [default: VIDEO stem + .poses.h5].")
@click.option("--out-dir", type=click.Path(file_okay=False), default=None, help="Folder for one poses file per video (several videos).")
@click.option("--dish", type=click.Path(dir_okay=False, exists=True), default=None,
              help="dish.yaml from calibrate-dish [default: VIDEO stem + .dish.yaml when it exists, else calibrate automatically, with a warning].")
@click.option("--model", default=None, help="Model directory or name under models/ [default: the project's (msx.yaml here), else the shipped model].")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, exists=True), default=None, help="YAML of localizer options (LocalizerConfig keys).")
@click.option("--frames", default=None, help="Frame range, e.g. 0-500 (inclusive), 100- or -500.")
@click.option("--resume", is_flag=True, help="Continue an interrupted poses file after its last frame (same video, dish, model, options and first frame).")
@click.option("--overlay", type=click.Path(), default=None, help="Annotated video (mask, line, tip/tail, status); with several videos, a folder.")
@click.option("--debug-dir", type=click.Path(file_okay=False), default=None, help="Save each stage's image for the --debug-frames.")
@click.option("--debug-frames", default="0", help="Comma-separated frames (or 'all') for --debug-dir.")
@click.option("--backend", type=click.Choice(["auto", "torch", "onnx"]), default="auto", help="Inference runtime.")
@click.option("--device", default="auto", help="auto, cpu, cuda, cuda:N.")
@click.option("--threads", type=Number(1, 1024, integer=True), default=None, help="Inference threads [default: all cores].")
@click.option("--no-tracking", is_flag=True, help="Raw per-frame poses only (no flip correction or Kalman filter).")
@click.option("--roi", "roi_px", type=Number(32, 4096, integer=True), default=None,
              help="Region of interest: once the needle is tracked, run the network on a ROI x ROI window (network pixels, a multiple of 32) around it; the whole dish when it is lost.")
@click.option("--batch", "batch_size", type=Number(1, 256, integer=True), default=1, show_default=True,
              help="Frames per network call (same poses up to inference round-off; 1.2x offline at 4 on 2 CPU cores, see BENCHMARKS.md). 1 with --overlay/--debug-dir.")
def command(videos, out, out_dir, dish, model, config_file, frames, resume, overlay, debug_dir, debug_frames, backend, device, threads, no_tracking,
            batch_size, roi_px) -> None:
    """Localize the needle in every frame of VIDEOS and write poses.h5 files.

    Pipeline (paper Sec. III): crop and mask the dish, the network's mask and
    bits, debiasing, DBSCAN, RANSAC, Algorithm 1, tip/tail correction, then
    flip correction and a Kalman filter across frames. Rows are written as
    they are computed; an interrupted run keeps every frame done, and
    --resume goes on from there with the same result as an uninterrupted run.
    """
    import logging

    from magsuture.calib import detect_dish, median_frame
    from magsuture.formats.dish import read_dish
    from magsuture.localize.offline import localize_video
    from magsuture.localize.runtime import open_localizer
    from magsuture.models_dir import resolve_model_dir
    from magsuture.video import VideoFileSource

    from magsuture_cli._common import progress_bar, read_options_yaml

    log = logging.getLogger("msx.localize-video")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if len(videos) > 1 and out:
        raise click.UsageError("--out takes one video; use --out-dir for several")
    start, stop = _parse_frames(frames)
    dbg = _parse_debug_frames(debug_frames)
    if model is None:
        from magsuture.project import find_project

        model = find_project().model
    model_dir = resolve_model_dir(model)
    dishes = {Path(v): Path(dish) if dish else (_dish_beside(Path(v)) if _dish_beside(Path(v)).is_file() else None) for v in videos}
    model_files = [p for p in model_dir.iterdir() if p.is_file()]
    inputs = [*map(Path, videos), *(d for d in dishes.values() if d is not None), *([Path(config_file)] if config_file else []), *model_files]
    plan = _plan_outputs(videos, out, out_dir, overlay, debug_dir, inputs)
    settings = read_options_yaml(config_file, "localizer options")
    if no_tracking:
        settings["tracking"] = False
    if roi_px is not None:
        settings["roi_px"] = roi_px
    opened = open_localizer(model_dir, settings, backend=backend, threads=threads, device=device, source=config_file or "options")
    config = opened.config
    click.echo(opened.description, err=True)
    fingerprint = _model_fingerprint(opened.card)
    for vpath, out_path, ov in plan:
        dish_file = dishes[vpath]
        if dish_file is not None:
            dish_cal = read_dish(dish_file)
            if not dish:
                click.echo(f"{vpath.name}: using the dish calibration {dish_file} beside it", err=True)
        else:
            with VideoFileSource(vpath, strict=False) as src:
                image = median_frame((f.image for f in src), n_total=src.info.n_frames if src.info.n_frames > 0 else None)
            dish_cal = detect_dish(image).dish
            log.warning("%s: no --dish given and no %s; calibrated automatically: centre (%.1f, %.1f) px, radius %.1f px, quality %.2f",
                        vpath, _dish_beside(vpath).name, *dish_cal.center_px, dish_cal.radius_px, dish_cal.quality or 0)
        with progress_bar(vpath.name, None) as advance:
            summary = localize_video(vpath, out_path, dish=dish_cal, runner=opened.runner, config=config, start=start, stop=stop, resume=resume,
                                     overlay=ov, debug_dir=debug_dir, debug_frames=dbg, model_name=str(model_dir),
                                     model_fingerprint=fingerprint, progress=advance, batch_size=batch_size, roi_runner=opened.roi_runner)
        if resume and summary.frames == 0:
            click.echo(f"{vpath.name}: nothing left to do; {out_path} holds every frame asked for", err=True)
            continue
        rate = summary.frames / max(sum(summary.stage_ms.get("total", [0])) / 1e3, 1e-9)
        fails = ", ".join(f"{k} {v}" for k, v in sorted(summary.status_counts.items()) if k != "OK")
        click.echo(f"{vpath.name}: {summary.detected}/{summary.frames} frames detected ({fails or 'no failures'}), "
                   f"{rate:.1f} frames/s in the localizer"
                   + (f", {summary.roi_frames} from the region of interest" if config.roi_px else "") + f" -> {out_path}")


def _parse_debug_frames(spec: str) -> set[int] | None:
    """The --debug-frames: None for 'all', else the set of frame numbers."""
    if spec.strip() == "all":
        return None
    try:
        frames = {int(x) for x in spec.split(",") if x.strip()}
    except ValueError:
        raise click.BadParameter(f"'{spec}': expected comma-separated frame numbers or 'all'", param_hint="--debug-frames") from None
    if any(f < 0 for f in frames):
        raise click.BadParameter(f"'{spec}': frame numbers are 0 or more", param_hint="--debug-frames")
    return frames
