"""``msx build-masks``: labelled videos -> dataset.h5 (images, masks, bits)."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

# The network input side: the shipped model's 256 by default; the paper's 512 fits; above 2048
# a frame is 12 MB before it is even a mask, which no CPU trains on.
MIN_SIZE, MAX_SIZE, DEFAULT_SIZE = 32, 2048, 256


@click.command("build-masks")
@click.argument("labels", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), default="dataset.h5", help="Output dataset file.")
@click.option("--size", type=Number(MIN_SIZE, MAX_SIZE, integer=True), default=DEFAULT_SIZE, show_default=True,
              help=f"Network input side, pixels: a multiple of 32 from {MIN_SIZE} to {MAX_SIZE}; the shipped model "
                   "(msx-fast-sim) takes 256, the paper's network 512.")
@click.option("--fps", type=Number(0), default=4.0, show_default=True, help="Frames kept per second of video (0 keeps every frame).")
@click.option("--skip-bad", is_flag=True, help="Warn about and skip bad frames or videos instead of stopping.")
@click.option("--preview", "n_preview", type=Number(0, integer=True), default=0,
              help="Write N random samples with mask and bits overlaid as PNGs.")
@click.option("--preview-dir", type=click.Path(file_okay=False), default=None, help="Where preview PNGs go [default: OUT stem + _preview/].")
@click.option("--seed", type=Number(0, integer=True), default=0, help="Seed of the preview's random choice.")
def command(labels: tuple[str, ...], out: str, size: int, fps: float, skip_bad: bool, n_preview: int, preview_dir: str | None, seed: int) -> None:
    """Turn LABELS files (labels.h5 from annotate or simulate) into one training set.

    Each kept frame is cropped around the dish, circle-masked and resized to
    SIZE; its mask is the labelled needle rectangle minus the tissue regions.
    With only --preview and an existing --out, just writes the previews.
    """
    from magsuture.build_dataset import BuildConfig, build_dataset
    from magsuture.errors import InputError
    from magsuture.formats.outputs import check_output

    from magsuture_cli._common import progress_bar

    if size % 32:
        raise InputError(f"--size {size}: must be a multiple of 32; nearest valid is {max(MIN_SIZE, min(MAX_SIZE, round(size / 32) * 32))}")
    if not labels and not n_preview:
        raise click.UsageError("give LABELS files to build from (or --preview N with an existing --out)")
    out_path = Path(out)
    if labels:
        check_output(out_path, "dataset", inputs=labels)
    pdir = (Path(preview_dir) if preview_dir else out_path.with_name(out_path.stem + "_preview")) if n_preview else None
    if pdir is not None:
        _check_preview_dir(pdir, [*labels, out_path], explicit=preview_dir is not None)
    if labels:
        with progress_bar("build-masks", None, unit="sample") as advance:
            summary = build_dataset(labels, out_path, BuildConfig(size=size, fps=fps or None, skip_bad=skip_bad), progress=advance)
        cats = ", ".join(f"{c}: {n}" for c, n in sorted(summary.per_category.items()))
        click.echo(f"wrote {out_path}: {summary.samples} samples from {summary.videos} videos ({cats})")
        if summary.skipped:
            click.echo(f"skipped {len(summary.skipped)} (see warnings above)", err=True)
    if pdir is not None:
        n = _write_previews(out_path, pdir, n_preview, seed)
        click.echo(f"wrote {n} previews to {pdir}", err=True)


def _check_preview_dir(pdir: Path, inputs: list, *, explicit: bool) -> None:
    """Refuse a preview folder that is an input or an existing file."""
    from magsuture.errors import InputError
    from magsuture.formats.outputs import check_output, check_writable, refuse_inputs

    option = "--preview-dir" if explicit else "--preview (its folder)"
    refuse_inputs(pdir, inputs, option, what="folder")
    if pdir.exists() and not pdir.is_dir():
        raise InputError(f"{option} {pdir}: exists and is a file; expected a folder")
    # Probed now, before the data set is built: a folder that cannot be written must not cost the build.
    check_writable(pdir, option, folder=True)
    if pdir.is_dir():  # the previews are sample_NNNNNN.png: each may replace only an image
        for png in pdir.glob("sample_*.png"):
            check_output(png, "image", inputs, option=option)


def _write_previews(dataset: Path, pdir: Path, n_preview: int, seed: int) -> int:
    """Write ``n_preview`` random samples of ``dataset`` as PNGs into ``pdir``; return how many."""
    import cv2
    import numpy as np

    from magsuture.build_dataset import draw_sample_preview
    from magsuture.formats.common import atomic_path
    from magsuture.formats.dataset import DatasetReader

    with DatasetReader(dataset) as reader:  # opened first: a missing dataset leaves no folder behind
        rng = np.random.default_rng(seed)
        picks = rng.choice(len(reader), size=min(n_preview, len(reader)), replace=False)
        pdir.mkdir(parents=True, exist_ok=True)
        for i in sorted(picks):
            ok, png = cv2.imencode(".png", draw_sample_preview(reader.sample(int(i))))
            with atomic_path(pdir / f"sample_{i:06d}.png") as tmp:
                tmp.write_bytes(png.tobytes())
    return len(picks)
