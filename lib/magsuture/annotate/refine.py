"""Pre-fill labels from a model's ``poses.h5`` and rank the frames it was unsure of.

The refine loop (as in DeepLabCut): a model labels every frame, a person
corrects it. Rows the model detected become ``model`` rows (not keyframes);
frames it did not detect stay unlabelled. Each frame gets an unsureness score in
[0, 1] so the page can list the frames that most need a person first:

* 1.0 when the model found no needle;
* ``1 - |2 b - 1|`` for the least decided of its four class outputs ``b``
  (0.5 is a coin toss: angle bits near 0.5 mean the tip/tail identity is a guess);
* ``flip_score`` when the heading turned by more than ``flip_angle_deg`` since the
  previous detected frame (a likely tip/tail swap, 3-8% of frames in the paper);
* ``filter_score`` when a tracking filter coasted, lost or rejected the frame.

The score is the largest of these; frames the model never reached (an
interrupted run) have NaN and are listed last.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import ORIGIN, VideoLabels
from magsuture.formats.poses import TRACK_STATUS, Poses
from magsuture.geometry import angle_difference

__all__ = ["UnsureConfig", "unsure_scores", "prefill_from_poses", "review_order"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UnsureConfig:
    """How unsure a model row is taken to be (see the module docstring)."""

    flip_angle_deg: float = 90.0
    flip_score: float = 0.9
    filter_score: float = 0.8
    threshold: float = 0.5
    """Frames scoring at least this are "unsure" (counted in summaries)."""


def _bits(poses: Poses) -> np.ndarray:
    bits = np.asarray(poses["bits"], float)
    return bits[:, None] if bits.ndim == 1 else bits


def unsure_scores(poses: Poses, n_frames: int, config: UnsureConfig = UnsureConfig()) -> np.ndarray:
    """(n_frames,) unsureness in [0, 1] of every frame, NaN where the model has no row."""
    scores = np.full(n_frames, np.nan)
    frames = np.asarray(poses["frame"], np.int64)
    keep = (frames >= 0) & (frames < n_frames)
    if not keep.all():
        log.warning("poses: %d rows lie outside the video's %d frames; ignored", int((~keep).sum()), n_frames)
    frames = frames[keep]
    detected = np.asarray(poses["detected"], bool)[keep]
    bits = _bits(poses)[keep]
    theta = np.asarray(poses["theta"], float)[keep]
    doubt = np.where(np.isfinite(bits), 1.0 - np.abs(2.0 * np.nan_to_num(bits) - 1.0), 0.0)
    bit_doubt = doubt.max(axis=1) if doubt.shape[1] else np.zeros(len(frames))
    score = np.where(detected, np.clip(bit_doubt, 0.0, 1.0), 1.0)
    flip = np.zeros(len(frames), bool)
    det_idx = np.flatnonzero(detected & np.isfinite(theta))
    if det_idx.size > 1:
        turn = np.abs(np.asarray(angle_difference(theta[det_idx[1:]], theta[det_idx[:-1]])))
        flip[det_idx[1:]] = turn > math.radians(config.flip_angle_deg)
    score = np.where(flip, np.maximum(score, config.flip_score), score)
    if "track_status" in poses.columns:
        status = np.asarray(poses["track_status"])[keep]
        doubtful = np.isin(status, [TRACK_STATUS["coasted"], TRACK_STATUS["lost"], TRACK_STATUS["rejected"]])
        score = np.where(detected & doubtful, np.maximum(score, config.filter_score), score)
    scores[frames] = score
    return scores


def prefill_from_poses(labels: VideoLabels, poses: Poses, *, source: str = "poses.h5") -> int:
    """Fill unlabelled rows of ``labels`` with the model's detections (origin ``model``).

    Rows a person made, imported or interpolated are never overwritten, so
    giving ``--init`` again on resume is harmless.

    Returns
    -------
    int
        Rows filled.

    Raises
    ------
    InputError
        The poses belong to frames of another size.
    """
    w, h = poses.attrs.get("frame_width"), poses.attrs.get("frame_height")
    if w and h and (int(w), int(h)) != tuple(labels.frame_size):
        raise InputError(f"{source}: made on {int(w)}x{int(h)} frames; this video's frames are "
                         f"{labels.frame_size[0]}x{labels.frame_size[1]} (wrong --init file?)")
    frames = np.asarray(poses["frame"], np.int64)
    detected = np.asarray(poses["detected"], bool)
    bits = _bits(poses)
    tip, tail = np.asarray(poses["tip_px"], float), np.asarray(poses["tail_px"], float)
    filled = 0
    for k, i in enumerate(frames):
        if not (0 <= i < labels.n_frames) or not detected[k]:
            continue
        if labels.keyframe[i] or labels.origin[i] != ORIGIN["unlabelled"]:
            continue
        if not (np.isfinite(tip[k]).all() and np.isfinite(tail[k]).all()):
            continue
        tip_vis = bool(bits[k, 2] > 0.5) if bits.shape[1] > 2 and np.isfinite(bits[k, 2]) else True
        tail_vis = bool(bits[k, 3] > 0.5) if bits.shape[1] > 3 and np.isfinite(bits[k, 3]) else True
        labels.set_frame(int(i), tip_px=tip[k], tail_px=tail[k], tip_visible=tip_vis, tail_visible=tail_vis,
                         origin="model", keyframe=False)
        filled += 1
    return filled


def review_order(n_frames: int, scores: np.ndarray | None) -> list[int]:
    """Frame indices in the order to review: most unsure first, unscored last, ties by index."""
    if scores is None:
        return list(range(n_frames))
    s = np.asarray(scores, float)
    key = np.where(np.isfinite(s), -s, np.inf)
    return [int(i) for i in np.lexsort((np.arange(n_frames), key))]
