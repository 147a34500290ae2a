"""``msx build-masks``: labelled videos -> dataset.h5 (images, masks, bits)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("build-masks")
@click.argument("labels", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), default="dataset.h5", help="Output dataset file.")
@click.option("--size", type=int, default=512, help="Network input side, pixels (multiple of 32).")
@click.option("--fps", type=float, default=4.0, help="Frames kept per second of video (0 keeps every frame).")
@click.option("--skip-bad", is_flag=True, help="Warn about and skip bad frames or videos instead of stopping.")
@click.option("--preview", "n_preview", type=int, default=0, help="Write N random samples with mask and bits overlaid as PNGs.")
@click.option("--preview-dir", type=click.Path(file_okay=False), default=None, help="Where preview PNGs go [default: OUT stem + _preview/].")
@click.option("--seed", type=int, default=0, help="Seed of the preview's random choice.")
def command(labels: tuple[str, ...], out: str, size: int, fps: float, skip_bad: bool, n_preview: int, preview_dir: str | None, seed: int) -> None:
    """Turn LABELS files (labels.h5 from annotate or simulate) into one training set.

    Each kept frame is cropped around the dish, circle-masked and resized to
    SIZE; its mask is the labelled needle rectangle minus the tissue regions.
    With only --preview and an existing --out, just writes the previews.
    """
    import cv2
    import numpy as np

    from magsuture.build_dataset import BuildConfig, build_dataset, draw_sample_preview
    from magsuture.errors import InputError
    from magsuture.formats.dataset import DatasetReader

    from magsuture_cli._common import progress_bar

    if size % 32:
        raise InputError(f"--size {size}: must be a multiple of 32; nearest valid is {max(32, round(size / 32) * 32)}")
    out_path = Path(out)
    if labels:
        with progress_bar("build-masks", None, unit="sample") as advance:
            summary = build_dataset(labels, out_path, BuildConfig(size=size, fps=fps or None, skip_bad=skip_bad), progress=advance)
        cats = ", ".join(f"{c}: {n}" for c, n in sorted(summary.per_category.items()))
        click.echo(f"wrote {out_path}: {summary.samples} samples from {summary.videos} videos ({cats})")
        if summary.skipped:
            click.echo(f"skipped {len(summary.skipped)} (see warnings above)", err=True)
    elif not n_preview:
        raise click.UsageError("give LABELS files to build from (or --preview N with an existing --out)")
    if n_preview:
        pdir = Path(preview_dir) if preview_dir else out_path.with_name(out_path.stem + "_preview")
        pdir.mkdir(parents=True, exist_ok=True)
        with DatasetReader(out_path) as reader:
            rng = np.random.default_rng(seed)
            picks = rng.choice(len(reader), size=min(n_preview, len(reader)), replace=False)
            for i in sorted(picks):
                cv2.imwrite(str(pdir / f"sample_{i:06d}.png"), draw_sample_preview(reader.sample(int(i))))
        click.echo(f"wrote {len(picks)} previews to {pdir}", err=True)
