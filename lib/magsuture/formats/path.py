"""``path.yaml``: a reference path for the needle's tip (written by ``msx plan-path``).

Layout (kind ``path``, version 1)::

    msx_format: path
    msx_version: 1
    kind: running            # 'running' (a running suture) or 'waypoints'
    speed_mm_s: 0.2          # v_des, speed of the reference along the path
    waypoints_mm:            # q_0 .. q_m, tip positions in the dish frame
      - [-10.0, 0.0]
      - ...
    tissue:                  # optional: the band the suture crosses (for previews and servo scenes)
      center_mm: [0.0, 0.0]
      angle_deg: 90.0
      thickness_mm: 5.0
      length_mm: 30.0

Time parameterisation (paper Sec. IV-C): ``t_0 = 0``, ``t_i = t_{i-1} + |q_i - q_{i-1}| / v_des``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import FormatError
from magsuture.formats.common import as_float_array, read_yaml, reject_unknown_keys, require_keys, write_yaml

__all__ = ["KIND", "VERSION", "TissueBand", "SuturePath", "write_path", "read_path"]

KIND = "path"
VERSION = 1


@dataclass(frozen=True)
class TissueBand:
    """A straight band of tissue the suture crosses, dish frame."""

    center_mm: tuple[float, float] = (0.0, 0.0)
    angle_deg: float = 90.0
    thickness_mm: float = 5.0
    length_mm: float = 30.0


@dataclass(frozen=True)
class SuturePath:
    """Waypoints of a tip reference path and its speed.

    Parameters
    ----------
    waypoints_mm : numpy.ndarray, shape (m+1, 2)
    speed_mm_s : float
    kind : str
    tissue : TissueBand or None
    """

    waypoints_mm: np.ndarray
    speed_mm_s: float
    kind: str = "waypoints"
    tissue: TissueBand | None = None
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints_mm, dtype=float)
        object.__setattr__(self, "waypoints_mm", w)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2:
            raise FormatError(f"a path needs at least two (x, y) waypoints; got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise FormatError("path waypoints hold NaN or infinite values")
        if not (np.isfinite(self.speed_mm_s) and self.speed_mm_s > 0):
            raise FormatError(f"path speed must be positive; got {self.speed_mm_s} mm/s")

    @property
    def times_s(self) -> np.ndarray:
        """(m+1,) arrival time at each waypoint: ``t_i = t_{i-1} + |q_i - q_{i-1}| / v_des``."""
        seg = np.linalg.norm(np.diff(self.waypoints_mm, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg / self.speed_mm_s)])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.waypoints_mm, axis=0), axis=1).sum())


def write_path(path: os.PathLike | str, sp: SuturePath) -> Path:
    """Write a path file atomically."""
    body: dict[str, Any] = {
        "kind": sp.kind,
        "speed_mm_s": float(sp.speed_mm_s),
        "waypoints_mm": [[round(float(x), 4), round(float(y), 4)] for x, y in sp.waypoints_mm],
    }
    if sp.tissue is not None:
        t = sp.tissue
        body["tissue"] = {"center_mm": list(t.center_mm), "angle_deg": t.angle_deg, "thickness_mm": t.thickness_mm, "length_mm": t.length_mm}
    if sp.meta:
        body["meta"] = dict(sp.meta)
    return write_yaml(path, KIND, VERSION, body)


def read_path(path: os.PathLike | str) -> SuturePath:
    """Read and validate a path file."""
    _, body = read_yaml(path, KIND, (VERSION,))
    reject_unknown_keys(path, body, ("kind", "speed_mm_s", "waypoints_mm", "tissue", "meta"))
    require_keys(path, body, ("speed_mm_s", "waypoints_mm"))
    w = as_float_array(path, "waypoints_mm", body["waypoints_mm"], (None, 2))
    speed = float(as_float_array(path, "speed_mm_s", body["speed_mm_s"], ()))
    tissue = None
    if body.get("tissue") is not None:
        t = body["tissue"]
        if not isinstance(t, dict):
            raise FormatError(f"{path}: 'tissue' must be a mapping")
        reject_unknown_keys(path, t, ("center_mm", "angle_deg", "thickness_mm", "length_mm"), "tissue")
        c = as_float_array(path, "tissue.center_mm", t.get("center_mm", [0, 0]), (2,))
        tissue = TissueBand((float(c[0]), float(c[1])), float(t.get("angle_deg", 90.0)), float(t.get("thickness_mm", 5.0)), float(t.get("length_mm", 30.0)))
    try:
        return SuturePath(w, speed, str(body.get("kind", "waypoints")), tissue, dict(body.get("meta") or {}))
    except FormatError as exc:
        raise FormatError(f"{path}: {exc}") from None
