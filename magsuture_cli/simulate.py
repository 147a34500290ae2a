"""``msx simulate``: synthetic trials (video + exact labels) from the plant and the scene renderer."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

# The limits of magsuture.formats.recipe (MAX_FPS, MAX_SECONDS, MIN_SIDE, MAX_SIDE), written out so that
# `msx simulate --help` need not import h5py; tests/test_cli_calibrate_simulate.py checks they agree.
MAX_FPS = 1000.0
MAX_SECONDS = 3600.0
MIN_SIDE, MAX_SIDE = 64, 4096


def _size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"'{value}': expected WIDTHxHEIGHT, e.g. 1280x1024", param_hint="--size") from None
    if not (MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE):
        raise click.BadParameter(f"'{value}': each side must be in [{MIN_SIDE}, {MAX_SIDE}] pixels", param_hint="--size")
    return w, h


@click.group("simulate")
def command() -> None:
    """Render synthetic trials of the paper's bench with exact labels (labels.h5)."""


@command.command("video")
@click.option("--category", type=click.Choice(["A", "B", "C", "D"]), required=True, help="A clean, B heavy blood, C tissue, D both.")
@click.option("--seconds", type=Number(0, MAX_SECONDS, min_open=True), default=5.0, help="Length of the trial, s.")
@click.option("--seed", type=click.IntRange(min=0), default=0, help="Fixes scene, motion and noise.")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Video file (.mp4); labels go beside it as STEM.labels.h5.")
@click.option("--fps", type=Number(0, MAX_FPS, min_open=True), default=60.0, help="Frame rate (the paper's camera: 60).")
@click.option("--size", "size", default="1280x1024", help=f"Frame size WIDTHxHEIGHT, each side {MIN_SIDE}-{MAX_SIDE} (the paper's camera: 1280x1024).")
@click.option("--plant-config", type=click.Path(dir_okay=False, exists=True), default=None, help="YAML of PlantConfig overrides (friction, mismatch, ...).")
def video(category: str, seconds: float, seed: int, out: str, fps: float, size: str, plant_config: str | None) -> None:
    """Render one trial: the needle driven by random coil currents through a randomised scene.

    At most an hour of 1280x1024 video at 60 fps (216,000 frames) per trial.
    """
    from magsuture.errors import InputError
    from magsuture.formats.recipe import trial_problem
    from magsuture.sim.video import check_trial_outputs, simulate_video

    from magsuture_cli._common import progress_bar, read_options_yaml

    image_size = _size(size)
    # Everything is checked before the plant runs: a refused trial costs nothing.
    problem = trial_problem(seconds, fps, image_size)
    if problem:
        raise InputError(f"--seconds {seconds:g} --fps {fps:g} --size {size}: {problem}")
    check_trial_outputs(out, [plant_config])  # the video and the labels beside it, writable, neither an input
    plant = read_options_yaml(plant_config, "PlantConfig options")
    with progress_bar(Path(out).name, None) as advance:
        sim = simulate_video(out, category=category, seconds=seconds, seed=seed, fps=fps, image_size=image_size,
                             plant=plant, progress=advance, inputs=[plant_config])
    click.echo(f"wrote {sim.video} ({sim.n_frames} frames, category {category}) and {sim.labels}")


@command.command("dataset")
@click.option("--recipe", type=click.Path(dir_okay=False, exists=True), required=True, help="Recipe YAML (see datasets/).")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Folder for the videos, labels and manifest.yaml.")
@click.option("--jobs", "-j", type=click.IntRange(1, 256), default=1, show_default=True, help="Videos rendered at once, in worker processes (same files for any value).")
def dataset(recipe: str, out: str, jobs: int) -> None:
    """Render every video of a RECIPE; an interrupted run resumes where it stopped.

    Videos already listed in the folder's manifest are kept; each new one is
    listed as soon as it is complete.
    """
    from magsuture.formats.recipe import read_recipe
    from magsuture.formats.outputs import check_writable
    from magsuture.sim.video import simulate_dataset

    from magsuture_cli._common import progress_bar

    r = read_recipe(recipe)
    check_writable(Path(out) / "manifest.yaml", option="--out")
    with progress_bar(f"simulate {r.name}", None) as advance:
        done = simulate_dataset(r, out, progress=advance, jobs=jobs, inputs=[recipe])
    click.echo(f"{out}: rendered {len(done)} new videos of recipe {r.name} ({len(r.jobs())} in all); manifest {Path(out) / 'manifest.yaml'}")
