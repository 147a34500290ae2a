"""Open a labels file for annotation: lock it, load or create it, pre-fill from a model, resume."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import CATEGORIES, VideoLabels, read_labels
from magsuture.formats.poses import Poses
from magsuture.frames import DishCalibration
from magsuture.annotate.lock import LabelsLock
from magsuture.annotate.refine import UnsureConfig, prefill_from_poses, review_order, unsure_scores
from magsuture.annotate.session import AnnotationSession
from magsuture.annotate.sidecar import read_sidecar, sidecar_path_for

__all__ = ["open_session"]

log = logging.getLogger(__name__)


def open_session(
    labels_path: os.PathLike | str,
    *,
    video: str,
    n_frames: int,
    fps: float,
    frame_size: tuple[int, int],
    dish: DishCalibration | None = None,
    category: str | None = None,
    init: Poses | None = None,
    init_source: str = "poses.h5",
    force_unlock: bool = False,
    unsure_config: UnsureConfig = UnsureConfig(),
) -> AnnotationSession:
    """Lock ``labels_path``, load it (or start empty labels) and resume where the person left off.

    Parameters
    ----------
    labels_path : path-like
        The labels file, created if missing.
    video : str
        The video's path, recorded in the file.
    n_frames, fps, frame_size
        What the video says; ``n_frames`` is corrected later with
        :meth:`AnnotationSession.resize` once the whole video is decoded.
    dish : DishCalibration, optional
        Recorded in the file; its scale fixes the needle length in pixels for
        snapping and interpolation.
    category : str, optional
        Sets the video's category (A-D).
    init : Poses, optional
        A model's output: pre-fills unlabelled frames and ranks frames by unsureness.
    force_unlock : bool
        Break a lock held by another annotator.

    Raises
    ------
    LockHeldError
        Another live annotator holds the file.
    InputError, FormatError
        The labels file belongs to a video of another frame size, or is invalid.
    """
    path = Path(labels_path)
    lock = LabelsLock(path, force=force_unlock).acquire()
    try:
        size = (int(frame_size[0]), int(frame_size[1]))
        if path.exists():
            labels = read_labels(path)
            if labels.frame_size != size and labels.frame_size != (0, 0):
                raise InputError(f"{path}: labels of {labels.frame_size[0]}x{labels.frame_size[1]} frames; the video "
                                 f"{video} has {size[0]}x{size[1]} frames (wrong --out for this video?)")
            if Path(labels.video).name != Path(video).name:
                log.warning("%s: was made for %s; now annotating %s", path, labels.video, video)
            log.info("%s: resuming (%d labelled frames)", path, int(labels.labelled.sum()))
        else:
            if n_frames <= 0:
                raise InputError(f"{video}: no frame count known; decode the video before opening a session")
            labels = VideoLabels.empty(str(video), int(n_frames), float(fps), size, source="annotate")
        if dish is not None:
            if dish.image_size is not None and tuple(dish.image_size) != size:
                raise InputError(f"dish calibration for {dish.image_size[0]}x{dish.image_size[1]} frames; the video has "
                                 f"{size[0]}x{size[1]} frames (wrong --dish?)")
            labels.dish = dish
        side = read_sidecar(sidecar_path_for(path), labels.n_frames)
        unsure = side.get("unsure")
        if init is not None:
            filled = prefill_from_poses(labels, init, source=init_source)
            unsure = unsure_scores(init, labels.n_frames, unsure_config)
            log.info("%s: %d frames pre-filled from the model", init_source, filled)
        if labels.keyframe.any():
            default_frame = int(np.flatnonzero(labels.keyframe)[-1])
        else:  # a fresh refine session starts with the frame the model was least sure of
            default_frame = review_order(labels.n_frames, unsure)[0] if unsure is not None and labels.n_frames else 0
        session = AnnotationSession(labels, path, lock=lock, unsure=unsure,
                                    current_frame=side.get("current_frame", default_frame), unsure_config=unsure_config)
        if category:
            cat = category.strip().upper()
            if cat not in CATEGORIES:
                raise InputError(f"--category is {category!r}; expected one of {', '.join(CATEGORIES)}")
            session.labels.category = cat
        session.save_now()
        return session
    except BaseException:
        lock.release()
        raise
