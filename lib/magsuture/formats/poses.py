"""``poses.h5``: the localizer's output, one row per frame, streamed as it goes.

Layout (kind ``poses``, version 1)::

    /        attrs: stamp, video, n_frames_video, fps, frame_width, frame_height,
                    dish_center_px (2,), dish_radius_px, dish_diameter_mm, model,
                    config (JSON of the localizer configuration),
                    status_names (JSON {code: name}), stage_names (names of stage_ms columns),
                    video_bytes, video_fingerprint (the labels' one:
                    :func:`magsuture.formats.labels.video_fingerprint`),
                    model_fingerprint (of the model's weights), frames_start (first frame asked for),
                    batch (frames per network call; --resume batches alike)
    /poses   one row per processed frame (see ``POSES_TABLE`` for every column, unit and meaning)
    /resume_state  a few rows: the localizer's state after frame ``frame`` (random
                   generator, tracker, bias map), so that ``--resume`` continues
                   exactly as an uninterrupted run would (see ``resume_state_table``)

Coordinates of frames without a detection are NaN. Pixel coordinates are in the
ORIGINAL video frame, not the network's input. ``*_filtered`` columns hold the
tracking filter's pose (equal to the raw one when no filter runs) and
``track_status`` says whether a row was measured, coasted or lost.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import FormatError
from magsuture.formats.h5common import Field, StreamWriter, Table, open_h5, read_attrs, read_checked, read_table

__all__ = ["KIND", "VERSION", "POSES_TABLE", "PosesWriter", "Poses", "read_poses", "TRACK_STATUS", "resume_state_table"]

KIND = "poses"
VERSION = 1
TRACK_STATUS = {"off": 0, "measured": 1, "coasted": 2, "lost": 3, "rejected": 4}
"""Tracking filter status codes of the ``track_status`` column."""


def _table(n_stages: int) -> Table:
    return Table(
        "poses",
        (
            Field("frame", "i8", (), "", "frame index in decode order"),
            Field("time_s", "f8", (), "s", "frame timestamp"),
            Field("detected", "?", (), "", "a needle was found in this frame"),
            Field("status", "i2", (), "", "why (not) detected: see root attribute status_names"),
            Field("center_px", "f8", (2,), "px", "centre of the full needle, original frame"),
            Field("tip_px", "f8", (2,), "px", "tip, original frame"),
            Field("tail_px", "f8", (2,), "px", "tail, original frame"),
            Field("center_mm", "f8", (2,), "mm", "centre, dish frame"),
            Field("theta", "f8", (), "rad", "heading tail->tip, dish frame"),
            Field("bits", "f4", (4,), "", "network outputs angle_up, angle_left, tip_visible, tail_visible"),
            Field("n_points", "i4", (), "", "needle points used by the line fit"),
            Field("center_mm_filtered", "f8", (2,), "mm", "tracking filter's centre"),
            Field("theta_filtered", "f8", (), "rad", "tracking filter's heading"),
            Field("track_status", "i2", (), "", "TRACK_STATUS code of the filtered pose"),
            Field("stage_ms", "f4", (n_stages,), "ms", "per-stage latency, see root attribute stage_names"),
        ),
    )


def resume_state_table(state_size: int, bias_size: int) -> Table:
    """The ``/resume_state`` table: one row per checkpoint of the localizer's state.

    Parameters
    ----------
    state_size : int
        Length of the tracker's state vector.
    bias_size : int
        Side of the (square) bias map, the network's input size.
    """
    return Table(
        "resume_state",
        (
            Field("frame", "i8", (), "", "the state is the one after this frame's row"),
            Field("rng", "u8", (6,), "", "PCG64 state: state hi/lo, inc hi/lo, has_uint32, uinteger (all 0: none)"),
            Field("has_rng", "?", (), "", "the localizer's random generator is a PCG64 whose state is in 'rng'"),
            Field("tracker", "f8", (state_size,), "", "Tracker.state_vector() (NaN: no tracker)"),
            Field("roi_center_net", "f8", (2,), "px", "centre of the next region of interest, network pixels (NaN: none)"),
            Field("bias", "f4", (bias_size, bias_size), "", "bias map (0 without debiasing)", chunk_rows=1),
            Field("bias_updates", "i8", (), "", "frames folded into the bias map"),
        ),
    )


POSES_TABLE = _table(1)
"""The table's columns (``stage_ms`` has one column per stage named in ``stage_names``)."""


class PosesWriter(StreamWriter):
    """Stream poses to ``path``; see :class:`magsuture.formats.h5common.StreamWriter`.

    Parameters
    ----------
    path : path-like
    status_names : mapping int -> str
        Meaning of the ``status`` codes.
    stage_names : sequence of str
        Names of the ``stage_ms`` columns.
    attrs : mapping
        Root attributes (video, dish, model, config...).
    resume : Poses, optional
        Rows of an interrupted earlier run to carry over.
    """

    def __init__(
        self,
        path: os.PathLike | str,
        *,
        status_names: Mapping[int, str],
        stage_names: Sequence[str],
        attrs: Mapping[str, Any] | None = None,
        resume: "Poses | None" = None,
        flush_interval_s: float = 1.0,
        state_table: Table | None = None,
    ) -> None:
        extra = dict(attrs or {})
        extra["status_names"] = json.dumps({int(k): str(v) for k, v in status_names.items()})
        extra["stage_names"] = list(stage_names) if stage_names else ["total"]
        tables = [_table(len(extra["stage_names"]))] + ([state_table] if state_table is not None else [])
        resume_rows = {}
        if resume is not None and len(resume):
            resume_rows["poses"] = resume.columns
        if resume is not None and state_table is not None and resume.state and len(resume.state.get("frame", ())):
            resume_rows["resume_state"] = resume.state
        super().__init__(path, KIND, VERSION, tables, attrs=extra, resume_rows=resume_rows or None, flush_interval_s=flush_interval_s)

    def write(self, **row: Any) -> None:
        """Append one frame's row (columns of ``POSES_TABLE``)."""
        self.append("poses", row)

    def write_state(self, **row: Any) -> None:
        """Append a checkpoint of the localizer's state (columns of :func:`resume_state_table`)."""
        self.append("resume_state", row)


@dataclass
class Poses:
    """A poses file read back: its columns and root attributes."""

    columns: dict[str, np.ndarray]
    attrs: dict[str, Any]
    state: dict[str, np.ndarray] | None = None
    """The ``/resume_state`` rows (None in a file without them)."""

    def __len__(self) -> int:
        return len(self.columns["frame"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def status_names(self) -> dict[int, str]:
        return {int(k): v for k, v in json.loads(self.attrs.get("status_names", "{}")).items()}

    @property
    def has_filtered(self) -> bool:
        """Whether a tracking filter ran (some row's track status is not ``off``)."""
        return bool(np.any(self.columns["track_status"] != TRACK_STATUS["off"]))


def read_poses(path: os.PathLike | str) -> Poses:
    """Read a poses file, including one left by an interrupted run.

    Raises
    ------
    FormatError
        Wrong kind or version, missing columns, wrong shapes or dtypes.
    """
    with open_h5(path, KIND) as f:
        read_checked(f, path, KIND, (VERSION,))
        attrs = read_attrs(f)
        stage_names = attrs.get("stage_names") or ["total"]
        if isinstance(stage_names, str):
            stage_names = [stage_names]
        columns = read_table(f, path, _table(len(stage_names)))
        state = _read_state(f, path)
    frames = columns["frame"]
    if len(frames) and np.any(np.diff(frames) <= 0):
        raise FormatError(f"{path}: '/poses/frame' is not strictly increasing")
    return Poses(columns=columns, attrs=attrs, state=state)


def _read_state(f, path) -> dict[str, np.ndarray] | None:
    """The ``/resume_state`` rows, or None when the file has none (an older file) or they do not read."""
    if "resume_state" not in f or "tracker" not in f["resume_state"] or "bias" not in f["resume_state"]:
        return None
    group = f["resume_state"]
    bias_shape = group["bias"].shape[1:]
    if len(bias_shape) != 2 or bias_shape[0] != bias_shape[1]:
        return None
    try:
        return read_table(f, path, resume_state_table(group["tracker"].shape[1], bias_shape[0]))
    except FormatError:
        # The state only makes a resume exact; a file whose state does not read still resumes.
        return None
