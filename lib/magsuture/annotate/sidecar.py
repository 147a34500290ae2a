"""``LABELS.h5.session.json``: where a person left off, and the model's review order, beside the labels file.

Neither belongs in ``labels.h5`` (they describe the work, not the video), but a
restart must find them: the current frame so the page opens where the person
stopped, and the unsureness scores from ``--init`` so the review order survives
a restart without ``--init``. The file is a convenience: an unreadable one is
ignored with a warning, never an error.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.formats.common import atomic_path

__all__ = ["sidecar_path_for", "write_sidecar", "read_sidecar"]

log = logging.getLogger(__name__)


def sidecar_path_for(labels_path: os.PathLike | str) -> Path:
    """``LABELS.h5.session.json``: where the session keeps its place and the review order."""
    p = Path(labels_path)
    return p.with_name(p.name + ".session.json")


def write_sidecar(path: os.PathLike | str, *, labels_name: str, n_frames: int, current_frame: int,
                  unsure: np.ndarray | None) -> None:
    """Write the side file atomically.

    Parameters
    ----------
    unsure : numpy.ndarray, shape (n_frames,), optional
        Unsureness scores in [0, 1]; NaN is written as null.
    """
    body = {
        "labels": labels_name,
        "n_frames": int(n_frames),
        "current_frame": int(current_frame),
        "unsure": None if unsure is None else [None if not np.isfinite(u) else round(float(u), 4) for u in unsure],
    }
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(body), encoding="utf-8")


def read_sidecar(path: os.PathLike | str, n_frames: int) -> dict[str, Any]:
    """What a side file says that still fits a video of ``n_frames``: ``current_frame``, ``unsure``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        log.warning("%s: unreadable session file (%s); starting at the last keyframe", path, exc)
        return {}
    if not isinstance(data, dict):
        return {}
    out: dict[str, Any] = {}
    cur = data.get("current_frame")
    if isinstance(cur, int) and 0 <= cur < n_frames:
        out["current_frame"] = cur
    unsure = data.get("unsure")
    if isinstance(unsure, list) and len(unsure) == n_frames:
        out["unsure"] = np.asarray([np.nan if u is None else float(u) for u in unsure])
    return out
