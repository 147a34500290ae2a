"""``msx simulate``: synthetic trials (video + exact labels) from the plant and the scene renderer."""

from __future__ import annotations

from pathlib import Path

import click


def _size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"'{value}': expected WIDTHxHEIGHT, e.g. 1280x1024", param_hint="--size") from None
    if w < 64 or h < 64:
        raise click.BadParameter(f"'{value}': at least 64x64", param_hint="--size")
    return w, h


@click.group("simulate")
def command() -> None:
    """Render synthetic trials of the paper's bench with exact labels (labels.h5)."""


@command.command("video")
@click.option("--category", type=click.Choice(["A", "B", "C", "D"]), required=True, help="A clean, B heavy blood, C tissue, D both.")
@click.option("--seconds", type=float, default=5.0, help="Length of the trial, s.")
@click.option("--seed", type=int, default=0, help="Fixes scene, motion and noise.")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Video file (.mp4); labels go beside it as STEM.labels.h5.")
@click.option("--fps", type=float, default=60.0, help="Frame rate (the paper's camera: 60).")
@click.option("--size", "size", default="1280x1024", help="Frame size WIDTHxHEIGHT (the paper's camera: 1280x1024).")
@click.option("--plant-config", type=click.Path(dir_okay=False, exists=True), default=None, help="YAML of PlantConfig overrides (friction, mismatch, ...).")
def video(category: str, seconds: float, seed: int, out: str, fps: float, size: str, plant_config: str | None) -> None:
    """Render one trial: the needle driven by random coil currents through a randomised scene."""
    from magsuture.sim.video import simulate_video

    from magsuture_cli._common import progress_bar, read_options_yaml

    with progress_bar(Path(out).name, None) as advance:
        sim = simulate_video(out, category=category, seconds=seconds, seed=seed, fps=fps, image_size=_size(size),
                             plant=read_options_yaml(plant_config, "PlantConfig options"), progress=advance)
    click.echo(f"wrote {sim.video} ({sim.n_frames} frames, category {category}) and {sim.labels}")


@command.command("dataset")
@click.option("--recipe", type=click.Path(dir_okay=False, exists=True), required=True, help="Recipe YAML (see datasets/).")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Folder for the videos, labels and manifest.yaml.")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True, help="Videos rendered at once, in worker processes (same files for any value).")
def dataset(recipe: str, out: str, jobs: int) -> None:
    """Render every video of a RECIPE; an interrupted run resumes where it stopped."""
    from magsuture.formats.recipe import read_recipe
    from magsuture.sim.video import simulate_dataset

    from magsuture_cli._common import progress_bar

    r = read_recipe(recipe)
    with progress_bar(f"simulate {r.name}", None) as advance:
        done = simulate_dataset(r, out, progress=advance, jobs=jobs)
    click.echo(f"{out}: rendered {len(done)} new videos of recipe {r.name} ({len(r.jobs())} in all); manifest {Path(out) / 'manifest.yaml'}")
