"""Synthetic trials: a driven needle, rendered, with exact labels (``msx simulate``).

The needle moves as a driven needle does: the ground-truth plant
(:mod:`magsuture.sim.plant`) integrates it under a joystick-like sequence of
coil currents (:mod:`magsuture.sim.drive`), and :mod:`magsuture.sim.render`
draws each frame of a randomised scene of the paper's bench. The labels file
has exactly the layout ``msx annotate`` writes.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import ConfigError, InputError
from magsuture.formats.common import atomic_path
from magsuture.formats.labels import (CATEGORIES, ORIGIN, TissuePolygon, VideoLabels, refuse_replacing_work, video_fingerprint,
                                      write_labels)
from magsuture.formats.outputs import check_output
from magsuture.formats.recipe import MANIFEST_KIND, Recipe, read_manifest, recipe_problem, trial_problem, write_manifest
from magsuture.rig import Rig, load_rig
from magsuture.sim.drive import DriveConfig, random_drive
from magsuture.sim.plant import PlantConfig
from magsuture.sim.render import SceneRenderer
from magsuture.sim.scene import APPEARANCES, sample_scene, scene_to_dict
from magsuture.video import VideoWriter

__all__ = ["SimulatedVideo", "plant_config_from", "simulate_video", "simulate_dataset", "labels_path_for",
           "check_trial", "check_trial_outputs", "VIDEO_SUFFIXES"]

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv")
"""What :class:`~magsuture.video.VideoWriter` writes."""


@dataclass
class SimulatedVideo:
    video: Path
    labels: Path
    n_frames: int
    category: str
    seed: int


def labels_path_for(video: os.PathLike | str) -> Path:
    """``trial.mp4`` -> ``trial.labels.h5`` beside it."""
    v = Path(video)
    return v.with_name(v.stem + ".labels.h5")


# Plant options that set the integration's work: a frame costs substeps x coil loops x magnet samples.
# Their bounds keep a rendered trial to at most ~10x the defaults' work per substep and 100x the substeps.
_PLANT_WORK_LIMITS = {"substep_s": (1e-5, 0.1), "coil_quadrature_points": (1, 64), "magnet_samples": (1, 64)}


def _plant_value_problem(name: str, value: Any, default: Any) -> str | None:
    """What is wrong with ``value`` for the PlantConfig field ``name`` (whose default is ``default``), or None."""
    if isinstance(default, bool):
        return None if isinstance(value, bool) else f"'{name}' is {value!r}; expected true or false"
    if isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            # YAML reads 1e-3 (no dot) as a string: say so, since the file looks right.
            return f"'{name}' is {value!r} ({type(value).__name__}); expected a number (write 1.0e-3, not 1e-3)"
        if isinstance(default, int) and float(value) != int(value):
            return f"'{name}' is {value!r}; expected a whole number"
        lo, hi = _PLANT_WORK_LIMITS.get(name, (None, None))
        if lo is not None and not (lo <= value <= hi):
            return f"'{name}' is {value!r}; expected {lo:g} to {hi:g} (it sets the simulation's work)"
        return None
    if isinstance(default, str) and not isinstance(value, str):
        return f"'{name}' is {value!r}; expected a name"
    return None


def plant_config_from(overrides: dict[str, Any] | None) -> PlantConfig:
    """A PlantConfig with ``overrides``; unknown keys, values of the wrong type and absurd work are refused."""
    overrides = dict(overrides or {})
    allowed = {f.name for f in fields(PlantConfig)}
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ConfigError(f"plant options: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    defaults = PlantConfig()
    for name, value in overrides.items():
        problem = _plant_value_problem(name, value, getattr(defaults, name))
        if problem:
            raise ConfigError(f"plant options: {problem}")
    try:
        return PlantConfig(**overrides)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"plant options: {exc}") from None


def check_trial(*, category: str, seconds: float, fps: float, image_size: tuple[int, int], seed: int) -> None:
    """Refuse, before any work, a trial that is malformed or asks for more than a video's worth of rendering.

    Raises
    ------
    InputError
        Naming the value and the limit (:func:`magsuture.formats.recipe.trial_problem`).
    """
    if category not in CATEGORIES:
        raise InputError(f"--category '{category}': expected one of A, B, C, D")
    problem = trial_problem(seconds, fps, tuple(image_size))
    if problem:
        raise InputError(f"cannot simulate this trial: {problem}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"--seed {seed!r}: expected a whole number of at least 0")


def check_trial_outputs(out: os.PathLike | str, inputs: Iterable[os.PathLike | str | None] = (), *,
                        option: str = "--out") -> None:
    """Refuse a video ``out`` (and its labels beside it) that would replace an input or a file of another kind.

    Raises
    ------
    InputError
        A suffix :class:`~magsuture.video.VideoWriter` cannot write, or what
        :func:`~magsuture.formats.outputs.check_output` refuses.
    """
    out = Path(out)
    inputs = [i for i in inputs if i is not None]
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(f"{option} {out}: expected a video file name ({', '.join(VIDEO_SUFFIXES)}; found suffix '{out.suffix}')")
    check_output(out, "video", inputs, option=option)  # by content: a text file named v.mp4 is kept
    labels = check_output(labels_path_for(out), "labels", [*inputs, out], option=f"{option} (labels beside the video)")
    refuse_replacing_work(labels, option=f"{option} (labels beside the video)")


def simulate_video(
    out: os.PathLike | str,
    *,
    category: str,
    seconds: float,
    seed: int,
    fps: float = 60.0,
    image_size: tuple[int, int] = (1280, 1024),
    rig: Rig | None = None,
    plant: dict[str, Any] | None = None,
    progress: Callable[..., None] | None = None,
    inputs: Iterable[os.PathLike | str | None] = (),
    appearance: str = "train",
) -> SimulatedVideo:
    """Render one synthetic trial to ``out`` (mp4) and its labels beside it.

    Both files appear together or not at all: the labels are renamed into place
    right after the video, and an error or an interruption leaves neither.

    Parameters
    ----------
    out : path-like
        The video file (``.mp4`` or ``.avi``); the labels go to :func:`labels_path_for`.
    category : {"A", "B", "C", "D"}
    seconds, fps : float
    seed : int
        Fixes the scene, the motion and the sensor noise: same seed, same frames and labels.
    image_size : (width, height)
    rig : Rig, optional
        Default: the shipped default rig.
    plant : mapping, optional
        :class:`PlantConfig` overrides (friction, mismatch...).
    inputs : iterable of path-like
        Files the caller read (a plant config, a recipe): neither output may be one of them.
    appearance : {"train", "shift"}
        The scene's appearance distribution (:func:`magsuture.sim.scene.sample_scene`); ``train``,
        the default, gives the same frames as before the option existed.

    Raises
    ------
    InputError
        What :func:`check_trial` and :func:`check_trial_outputs` refuse, before any work.
    """
    check_trial(category=category, seconds=seconds, fps=fps, image_size=image_size, seed=seed)
    if appearance not in APPEARANCES:
        raise InputError(f"appearance {appearance!r}: expected one of {', '.join(APPEARANCES)}")
    check_trial_outputs(out, inputs)
    plant_config = plant_config_from(plant)
    out = Path(out)
    rig = rig or load_rig("default")
    seeds = np.random.SeedSequence(seed).spawn(3)
    scene_rng, drive_rng, render_rng = (np.random.default_rng(s) for s in seeds)
    scene = sample_scene(category, scene_rng, image_size=image_size, appearance=appearance)
    renderer = SceneRenderer(scene, render_rng)
    record = random_drive(drive_rng, rig, duration_s=seconds, config=DriveConfig(control_rate_hz=fps), plant_config=plant_config)
    n = len(record.t_s)
    labels = VideoLabels.empty(out.name, n, fps, image_size, category=category, dish=scene.dish, source="simulate")
    labels.tissue = [TissuePolygon(p, 0, n - 1) for p in scene.tissue_polygons_px()]
    centre_mm = record.centre_m * 1e3
    # Per-frame velocity for motion blur: central differences of the true motion.
    vel = np.gradient(centre_mm, axis=0) * fps if n > 1 else np.zeros_like(centre_mm)
    omega = np.gradient(np.unwrap(record.theta)) * fps if n > 1 else np.zeros(n)
    if progress:
        progress(0, total=n)
    labels_file = labels_path_for(out)
    video_existed = out.exists()
    try:
        with atomic_path(labels_file) as tmp_labels:
            writer = VideoWriter(out, fps, image_size)
            try:
                for i in range(n):
                    frame = renderer.render(centre_mm[i], float(record.theta[i]), velocity_mm_s=vel[i], omega=float(omega[i]),
                                            dt_s=1.0 / fps)
                    writer.write(frame.frame_bgr)
                    labels.set_frame(i, tip_px=frame.tip_px, tail_px=frame.tail_px, tip_visible=frame.tip_visible,
                                     tail_visible=frame.tail_visible, origin="simulated", keyframe=True)
                    # The exact pose, not the one recomputed from rounded endpoints.
                    labels.center_px[i] = frame.center_px
                    labels.theta[i] = frame.theta
                    if progress:
                        progress(1)
            except BaseException:
                # Ctrl-C included: a partial video without its labels is no trial (VideoWriter keeps one on Ctrl-C).
                writer.abort()
                raise
            writer.close()
            # The labels name their video by its bytes, as annotate's do: eval and annotate refuse another clip.
            labels.video_fingerprint = video_fingerprint(out)
            write_labels(tmp_labels, labels)
            # The labels are renamed into place as this block ends.
    except BaseException:
        # Only a failed labels rename gets here with a new video in place: take it back.
        if not video_existed:
            out.unlink(missing_ok=True)
        raise
    return SimulatedVideo(out, labels_file, n, category, seed)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _render_indexed(args: tuple[Path, Any, Recipe, list]) -> tuple[Any, SimulatedVideo]:
    """One recipe video in a worker process: ``(job, result)``."""
    out_dir, job, recipe, inputs = args
    sim = simulate_video(out_dir / f"{job.name}.mp4", category=job.category, seconds=job.seconds, seed=job.seed, fps=recipe.fps,
                         image_size=recipe.image_size, plant=recipe.plant, inputs=inputs,
                         appearance=recipe.appearance)
    return job, sim


def simulate_dataset(
    recipe: Recipe,
    out_dir: os.PathLike | str,
    *,
    progress: Callable[..., None] | None = None,
    jobs: int = 1,
    inputs: Iterable[os.PathLike | str | None] = (),
) -> list[SimulatedVideo]:
    """Render every video of ``recipe`` into ``out_dir`` with a manifest; resumes an interrupted run.

    A video counts as done once it is listed in ``out_dir/manifest.yaml``; the
    manifest is rewritten (atomically) after each video, so an interruption
    loses at most the videos in progress.

    Parameters
    ----------
    recipe : Recipe
    out_dir : path-like
    progress : callable, optional
        ``progress(n, total=...)`` in frames.
    jobs : int
        Worker processes. Every video has its own seeds, so the files are the
        same for any ``jobs``; only the order they finish in differs (the
        manifest lists them in recipe order).
    inputs : iterable of path-like
        Files the caller read (the recipe file): no output may be one of them.

    Returns
    -------
    list of SimulatedVideo
        The videos rendered by this call, in recipe order.
    """
    if jobs < 1:
        raise InputError(f"jobs must be at least 1, got {jobs}")
    problem = recipe_problem(recipe)
    if problem:
        raise InputError(f"recipe {recipe.name!r}: {problem}")
    plant_config_from(recipe.plant)  # refused here, not after the first videos
    inputs = [i for i in inputs if i is not None]
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir}: is a file; expected a folder for the videos, labels and manifest")
    manifest_path = check_output(out_dir / "manifest.yaml", MANIFEST_KIND, inputs, option="--out (its manifest)")
    manifest: dict[str, Any] = {"recipe": recipe.name, "videos": []}
    if recipe.appearance != "train":  # the default is left out: manifests as before
        manifest = {"recipe": recipe.name, "appearance": recipe.appearance, "videos": []}
    if manifest_path.exists():
        manifest = read_manifest(manifest_path)
        if manifest.get("recipe") != recipe.name:
            raise InputError(f"{manifest_path}: belongs to recipe '{manifest.get('recipe')}', not '{recipe.name}'; use another --out")
        if manifest.get("appearance", "train") != recipe.appearance:
            raise InputError(f"{manifest_path}: holds videos of appearance '{manifest.get('appearance', 'train')}', "
                             f"not '{recipe.appearance}'; use another --out")
    done = {v["name"] for v in manifest["videos"] if (out_dir / v["video"]).exists() and (out_dir / v["labels"]).exists()}
    all_jobs = recipe.jobs()
    order = {j.name: i for i, j in enumerate(all_jobs)}
    frames_per_video = max(1, int(round(recipe.seconds * recipe.fps)))  # as random_drive counts them
    todo = [j for j in all_jobs if j.name not in done]
    for job in todo:
        # Every output is checked before the first video is rendered.
        check_trial_outputs(out_dir / f"{job.name}.mp4", [*inputs, manifest_path], option="--out")
    out_dir.mkdir(parents=True, exist_ok=True)
    if progress:
        progress(0, total=len(todo) * frames_per_video)
    results: list[SimulatedVideo] = []

    def record(job: Any, sim: SimulatedVideo) -> None:
        entries = [v for v in manifest["videos"] if v["name"] != job.name] + [
            {"name": job.name, "category": job.category, "seed": job.seed, "video": sim.video.name, "labels": sim.labels.name, "frames": sim.n_frames}
        ]
        manifest["videos"] = sorted(entries, key=lambda v: order.get(v["name"], len(order)))
        write_manifest(manifest_path, manifest)
        results.append(sim)

    if jobs == 1 or len(todo) <= 1:
        for job in todo:
            sim = simulate_video(out_dir / f"{job.name}.mp4", category=job.category, seconds=job.seconds, seed=job.seed, fps=recipe.fps,
                                 image_size=recipe.image_size, plant=recipe.plant, inputs=inputs, appearance=recipe.appearance,
                                 progress=(lambda n=1, **kw: progress(n, **{k: v for k, v in kw.items() if k != "total"})) if progress else None)
            record(job, sim)
    else:
        import multiprocessing as mp

        # spawn, not fork: the parent may hold threads (a progress bar, BLAS) that a fork would copy mid-state.
        # Workers ignore SIGINT: Ctrl-C reaches the whole process group, and only this process decides.
        with mp.get_context("spawn").Pool(min(jobs, len(todo)), initializer=_ignore_sigint) as pool:
            try:
                for job, sim in pool.imap_unordered(_render_indexed, [(out_dir, job, recipe, inputs) for job in todo]):
                    record(job, sim)
                    if progress:
                        progress(frames_per_video)
            except BaseException:
                # Ctrl-C, SIGTERM or a failed video: what is done is in the manifest; the videos in
                # progress are dropped (never listed, so a resumed run renders them again).
                pool.terminate()
                raise
    results.sort(key=lambda s: order.get(s.video.stem, len(order)))
    return results
