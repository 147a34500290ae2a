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

The manifest ``DIR/manifest.yaml`` (kind ``sim_manifest``) lists each finished
video with its category, seed and files, so an interrupted run resumes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from magsuture.errors import FormatError
from magsuture.formats.common import as_float_array, read_yaml, reject_unknown_keys, require_keys, write_yaml
from magsuture.formats.labels import CATEGORIES

__all__ = ["KIND", "VERSION", "Recipe", "VideoJob", "read_recipe", "write_recipe", "read_manifest", "write_manifest"]

KIND = "recipe"
VERSION = 1
MANIFEST_KIND = "sim_manifest"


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
    reject_unknown_keys(path, body, ("name", "seed", "fps", "image_size", "seconds", "videos", "plant"))
    require_keys(path, body, ("name", "videos"))
    videos = body["videos"]
    if not isinstance(videos, dict) or not set(videos) <= set(CATEGORIES):
        raise FormatError(f"{path}: 'videos' must map categories A-D to counts; found {videos!r}")
    if any(not isinstance(v, int) or v < 0 for v in videos.values()):
        raise FormatError(f"{path}: 'videos' counts must be non-negative integers; found {videos!r}")
    size = as_float_array(path, "image_size", body.get("image_size", [1280, 1024]), (2,))
    seconds = float(as_float_array(path, "seconds", body.get("seconds", 2.0), ()))
    fps = float(as_float_array(path, "fps", body.get("fps", 60.0), ()))
    if seconds <= 0 or fps <= 0 or (size <= 0).any():
        raise FormatError(f"{path}: 'seconds', 'fps' and 'image_size' must be positive")
    plant = body.get("plant") or {}
    if not isinstance(plant, dict):
        raise FormatError(f"{path}: 'plant' must be a mapping of PlantConfig fields")
    return Recipe(str(body["name"]), int(body.get("seed", 0)), fps, (int(size[0]), int(size[1])), seconds, dict(videos), dict(plant))


def write_recipe(path: os.PathLike | str, recipe: Recipe) -> Path:
    return write_yaml(path, KIND, VERSION, {
        "name": recipe.name, "seed": recipe.seed, "fps": recipe.fps, "image_size": list(recipe.image_size),
        "seconds": recipe.seconds, "videos": dict(recipe.videos), "plant": dict(recipe.plant),
    })


def read_manifest(path: os.PathLike | str) -> dict[str, Any]:
    """The manifest of a data set directory: {'recipe': name, 'videos': [{name, category, seed, video, labels}]}."""
    _, body = read_yaml(path, MANIFEST_KIND, (VERSION,))
    body.setdefault("videos", [])
    return body


def write_manifest(path: os.PathLike | str, body: dict[str, Any]) -> Path:
    return write_yaml(path, MANIFEST_KIND, VERSION, body)
