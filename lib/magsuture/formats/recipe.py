"""``datasets/<name>.yaml``: a recipe that regenerates a simulated data set (``msx simulate dataset``).

Layout (kind ``recipe``, version 1)::

    msx_format: recipe
    msx_version: 1
    name: tiny
    seed: 7                     # base seed; video k uses seed + k
    fps: 60                     # frame rate of the rendered videos
    image_size: [1280, 1024]    # (width, height)
    seconds: 2.0                # length of each video
    videos:                     # how many videos of each category
      A: 1
      B: 1
      C: 1
      D: 1
    plant: {}                   # optional PlantConfig overrides (friction, mismatch...)
    appearance: train           # optional: train (default) or shift, a held-out look
                                # (magsuture.sim.scene.sample_scene; datasets/sim-shift.yaml)

The manifest ``DIR/manifest.yaml`` (kind ``sim_manifest``) lists each finished
video with its category, seed and files, so an interrupted run resumes; a
recipe of another appearance than ``train`` records it there too, and a run
of the other appearance into the same folder is refused.

Limits (:func:`trial_problem`, shared with ``msx simulate video``): fps in
(0, 1000], seconds in (0, 3600], each side of image_size in [64, 4096], at
most 216,000 frames per video (an hour at 60 fps) and at most that hour's
pixels at 1280 x 1024; at most 10,000 videos. The name becomes part of every
file name, so it is letters, digits, ``_``, ``-`` and ``.`` only.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from magsuture.errors import FormatError
from magsuture.formats.common import as_float_array, read_yaml, reject_unknown_keys, require_keys, write_yaml
from magsuture.formats.labels import CATEGORIES

__all__ = ["APPEARANCES", "KIND", "VERSION", "Recipe", "VideoJob", "read_recipe", "write_recipe", "read_manifest",
           "write_manifest", "trial_problem", "recipe_problem", "MAX_FPS", "MAX_SECONDS", "MIN_SIDE", "MAX_SIDE", "MAX_FRAMES", "MAX_VIDEOS"]

KIND = "recipe"
VERSION = 1
MANIFEST_KIND = "sim_manifest"

# What one rendered trial may ask for: a camera's plausible range, and about as much
# rendering as finishes in an afternoon (a frame of 1280 x 1024 takes some 50 ms).
MAX_FPS = 1000.0
"""Frames per second, at most (a fast lab camera)."""
MAX_SECONDS = 3600.0
"""Length of one video, at most."""
MIN_SIDE, MAX_SIDE = 64, 4096
"""Frame width and height, pixels."""
MAX_FRAMES = 216_000
"""Frames of one video, at most: an hour at the paper's 60 fps."""
MAX_PIXEL_FRAMES = MAX_FRAMES * 1280 * 1024
"""Pixels rendered for one video, at most: that hour at the paper's 1280 x 1024."""
MAX_VIDEOS = 10_000
"""Videos of one recipe, at most."""
APPEARANCES = ("train", "shift")
"""Values of a recipe's ``appearance`` (:data:`magsuture.sim.scene.APPEARANCES`)."""
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def trial_problem(seconds: float, fps: float, image_size: tuple[int, int]) -> str | None:
    """What is wrong with a trial of ``seconds`` at ``fps`` and ``image_size``, or None when it is fine.

    NaN fails every check (each is written so that NaN does not pass).

    Returns
    -------
    str or None
        A phrase naming the value and the limit, e.g. ``"fps 1e+09 is not in (0, 1000]"``.
    """
    if not (0 < fps <= MAX_FPS):
        return f"fps {fps:g} is not in (0, {MAX_FPS:g}] (a camera's range)"
    if not (0 < seconds <= MAX_SECONDS):
        return f"seconds {seconds:g} is not in (0, {MAX_SECONDS:g}]"
    w, h = image_size
    if not (MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE):
        return f"size {w}x{h} is not within {MIN_SIDE}x{MIN_SIDE} to {MAX_SIDE}x{MAX_SIDE}"
    n = max(1, round(seconds * fps))
    if n > MAX_FRAMES:
        return f"{seconds:g} s at {fps:g} fps is {n} frames; at most {MAX_FRAMES} per video (an hour at 60 fps)"
    if n * w * h > MAX_PIXEL_FRAMES:
        return (f"{n} frames of {w}x{h} is {n * w * h / 1e9:.0f} Gpx to render; at most {MAX_PIXEL_FRAMES / 1e9:.0f} Gpx "
                f"per video (an hour of 1280x1024 at 60 fps)")
    return None


@dataclass(frozen=True)
class VideoJob:
    """One video of a recipe."""

    name: str
    category: str
    seed: int
    seconds: float


@dataclass(frozen=True)
class Recipe:
    name: str
    seed: int = 0
    fps: float = 60.0
    image_size: tuple[int, int] = (1280, 1024)
    seconds: float = 2.0
    videos: dict[str, int] = field(default_factory=lambda: {c: 1 for c in CATEGORIES})
    plant: dict[str, Any] = field(default_factory=dict)
    appearance: str = "train"

    def jobs(self) -> list[VideoJob]:
        """Every video, interleaving categories so a partial run covers all four."""
        out: list[VideoJob] = []
        counts = {c: int(self.videos.get(c, 0)) for c in CATEGORIES}
        k = 0
        for i in range(max(counts.values(), default=0)):
            for c in CATEGORIES:
                if i < counts[c]:
                    out.append(VideoJob(f"{self.name}_{c}_{i:03d}", c, self.seed + k, self.seconds))
                    k += 1
        return out


def read_recipe(path: os.PathLike | str) -> Recipe:
    """Read and validate a recipe."""
    _, body = read_yaml(path, KIND, (VERSION,))
    reject_unknown_keys(path, body, ("name", "seed", "fps", "image_size", "seconds", "videos", "plant", "appearance"))
    require_keys(path, body, ("name", "videos"))
    videos = body["videos"]
    if not isinstance(videos, dict) or not set(videos) <= set(CATEGORIES):
        raise FormatError(f"{path}: 'videos' must map categories A-D to counts; found {videos!r}")
    if any(not isinstance(v, int) or v < 0 for v in videos.values()):
        raise FormatError(f"{path}: 'videos' counts must be non-negative integers; found {videos!r}")
    seed = body.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise FormatError(f"{path}: 'seed' is {seed!r}; expected a whole number of at least 0")
    size = as_float_array(path, "image_size", body.get("image_size", [1280, 1024]), (2,))
    if any(float(v) != int(v) for v in size):
        raise FormatError(f"{path}: 'image_size' is {size.tolist()}; expected whole numbers of pixels")
    seconds = float(as_float_array(path, "seconds", body.get("seconds", 2.0), ()))
    fps = float(as_float_array(path, "fps", body.get("fps", 60.0), ()))
    plant = body.get("plant") or {}
    if not isinstance(plant, dict):
        raise FormatError(f"{path}: 'plant' must be a mapping of PlantConfig fields")
    appearance = body.get("appearance", "train")
    if appearance not in APPEARANCES:
        raise FormatError(f"{path}: 'appearance' is {appearance!r}; expected one of {', '.join(APPEARANCES)}")
    recipe = Recipe(str(body["name"]), seed, fps, (int(size[0]), int(size[1])), seconds, dict(videos), dict(plant),
                    appearance)
    problem = recipe_problem(recipe)
    if problem:
        raise FormatError(f"{path}: {problem}")
    return recipe


def recipe_problem(recipe: Recipe) -> str | None:
    """What is wrong with ``recipe``'s values (see the limits above), or None when it can be rendered."""
    if not _NAME.fullmatch(recipe.name):
        # The name starts every file name in the output folder: no folders, no hidden files.
        return f"'name' {recipe.name!r}: expected letters, digits, '_', '-' and '.' (it names the files)"
    if recipe.seed < 0:
        return f"'seed' is {recipe.seed}; expected a whole number of at least 0"
    if recipe.appearance not in APPEARANCES:
        return f"'appearance' is {recipe.appearance!r}; expected one of {', '.join(APPEARANCES)}"
    counts = list(recipe.videos.values())
    if any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in counts):
        return f"'videos' counts must be non-negative integers; found {recipe.videos!r}"
    if sum(counts) > MAX_VIDEOS:
        return f"'videos' asks for {sum(counts)} videos; at most {MAX_VIDEOS}"
    return trial_problem(recipe.seconds, recipe.fps, recipe.image_size)


def write_recipe(path: os.PathLike | str, recipe: Recipe) -> Path:
    body = {
        "name": recipe.name, "seed": recipe.seed, "fps": recipe.fps, "image_size": list(recipe.image_size),
        "seconds": recipe.seconds, "videos": dict(recipe.videos), "plant": dict(recipe.plant),
    }
    if recipe.appearance != "train":  # the default is left out: older readers read the file
        body["appearance"] = recipe.appearance
    return write_yaml(path, KIND, VERSION, body)


def read_manifest(path: os.PathLike | str) -> dict[str, Any]:
    """The manifest of a data set directory: {'recipe': name, 'videos': [{name, category, seed, video, labels}]}."""
    _, body = read_yaml(path, MANIFEST_KIND, (VERSION,))
    body.setdefault("videos", [])
    videos = body["videos"]
    fine = isinstance(videos, list) and all(
        isinstance(v, dict) and all(isinstance(v.get(k), str) for k in ("name", "video", "labels")) for v in videos)
    if not fine:
        raise FormatError(f"{path}: 'videos' must list entries with 'name', 'video' and 'labels' file names")
    return body


def write_manifest(path: os.PathLike | str, body: dict[str, Any]) -> Path:
    return write_yaml(path, MANIFEST_KIND, VERSION, body)
