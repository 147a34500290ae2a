"""Open a labels file for annotation: lock it, check it is this video's, load or create it, pre-fill, resume."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import CATEGORIES, EXACT_DISH_METHOD, VideoLabels, read_labels
from magsuture.formats.poses import Poses
from magsuture.geometry import DishCalibration
from magsuture.annotate.lock import LabelsLock
from magsuture.annotate.refine import UnsureConfig, prefill_from_poses, review_order, unsure_scores
from magsuture.annotate.session import AnnotationSession
from magsuture.annotate.sidecar import read_sidecar, sidecar_path_for

__all__ = ["open_session", "check_same_video"]

log = logging.getLogger(__name__)


def _short(fingerprint: str) -> str:
    return fingerprint[:19] + "..." if len(fingerprint) > 19 else fingerprint


def check_same_video(
    labels: VideoLabels,
    labels_path: os.PathLike | str,
    *,
    video: str,
    n_frames: int,
    frame_size: tuple[int, int],
    fingerprint: str = "",
    decoded_frames: Callable[[], int] | None = None,
) -> bool:
    """Refuse ``labels`` when they were made for another video than ``video``.

    The fingerprint decides when both the file and the video have one
    (:func:`magsuture.formats.labels.video_fingerprint`); files without one are
    compared by frame size and frame count. A container's frame count can be
    wrong, so a count that differs is checked against the decoded count
    (``decoded_frames()``, which may decode the whole video) before refusing.

    Returns
    -------
    bool
        Whether the fingerprint matched (then a different frame count is the
        container's error, fixed once the video is decoded).

    Raises
    ------
    InputError
        One line naming the labels file, the video and what differs.
    """
    made_for = f"{labels_path}: holds the labels of another video (made for {labels.video}"

    def refuse(theirs: str, ours: str) -> None:
        raise InputError(f"{made_for}, {theirs}; {video} {ours}); give --out this video's labels file, or a new name")

    if labels.video_fingerprint and fingerprint:
        if labels.video_fingerprint != fingerprint:
            refuse(f"fingerprint {_short(labels.video_fingerprint)}", f"has fingerprint {_short(fingerprint)}")
        return True
    size = (int(frame_size[0]), int(frame_size[1]))
    if labels.frame_size != (0, 0) and labels.frame_size != size:
        refuse(f"{labels.frame_size[0]}x{labels.frame_size[1]} frames", f"has {size[0]}x{size[1]} frames")
    if labels.n_frames != n_frames:
        if decoded_frames is not None:
            log.info("%s: %d frames in the labels, %d in the container of %s; decoding it to count them",
                     labels_path, labels.n_frames, n_frames, video)
            n_frames = int(decoded_frames())
        if labels.n_frames != n_frames:
            refuse(f"{labels.n_frames} frames", f"has {n_frames} frames" if n_frames > 0 else "has no frame count")
    return False


def _apply_dish(labels: VideoLabels, dish: DishCalibration, size: tuple[int, int], path: Path) -> bool:
    """Give ``labels`` the calibration ``dish`` unless theirs is exact; returns whether they changed."""
    if dish.image_size is not None and tuple(dish.image_size) != size:
        raise InputError(f"dish calibration for {dish.image_size[0]}x{dish.image_size[1]} frames; the video has "
                         f"{size[0]}x{size[1]} frames (wrong --dish?)")
    if labels.dish == dish:
        return False
    if labels.dish is not None and labels.dish.method == EXACT_DISH_METHOD:
        # A simulated video's dish is known exactly; a detected or typed one is an estimate of it.
        log.warning("%s: keeps its exact dish from the simulation (centre %.1f, %.1f px, radius %.1f px); the dish "
                    "calibration given (centre %.1f, %.1f px, radius %.1f px) is not used", path, *labels.dish.center_px,
                    labels.dish.radius_px, *dish.center_px, dish.radius_px)
        return False
    labels.dish = dish
    return True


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
    video_fingerprint: str = "",
    decoded_frames: Callable[[], int] | None = None,
) -> AnnotationSession:
    """Lock ``labels_path``, load it (or start empty labels) and resume where the person left off.

    Opening an existing file writes nothing: it is saved at once only when the
    options change it (``category``, ``dish``, ``init``), else with the first
    edit. A new file is written at once.

    Parameters
    ----------
    labels_path : path-like
        The labels file, created if missing; a symbolic link stands for its target.
    video : str
        The video's path, recorded in the file.
    n_frames, fps, frame_size
        What the video says; ``n_frames`` is corrected later with
        :meth:`AnnotationSession.resize` once the whole video is decoded.
    dish : DishCalibration, optional
        Recorded in the file (unless the file's own dish is exact, from
        simulation: that one is kept); its scale fixes the needle length in
        pixels for snapping and interpolation.
    category : str, optional
        Sets the video's category (A-D).
    init : Poses, optional
        A model's output: pre-fills unlabelled frames and ranks frames by unsureness.
    force_unlock : bool
        Break a lock held by another annotator.
    video_fingerprint : str
        The video's :func:`~magsuture.formats.labels.video_fingerprint`;
        recorded in the file, and compared with the one it records.
    decoded_frames : callable, optional
        Returns the video's decoded frame count (decoding it); used only when
        the container's count disagrees with an existing file's.

    Raises
    ------
    LockHeldError
        Another live annotator holds the file (under this or another name).
    InputError, FormatError
        The labels file belongs to another video (:func:`check_same_video`), or is invalid.
    """
    shown = Path(labels_path)
    path = Path(os.path.realpath(labels_path))
    size = (int(frame_size[0]), int(frame_size[1]))
    cat = (category or "").strip().upper()
    if cat and cat not in CATEGORIES:
        raise InputError(f"--category is {category!r}; expected one of {', '.join(CATEGORIES)}")
    lock = LabelsLock(path, force=force_unlock).acquire()
    try:
        new = not path.exists()
        changed = False
        if not new:
            labels = read_labels(path)
            same = check_same_video(labels, shown, video=video, n_frames=int(n_frames), frame_size=size,
                                    fingerprint=video_fingerprint, decoded_frames=decoded_frames)
            if not same and video_fingerprint:
                labels.video_fingerprint = video_fingerprint  # recorded with the first save
            if Path(labels.video).name != Path(video).name:
                log.warning("%s: was made for %s; now annotating %s", shown, labels.video, video)
            log.info("%s: resuming (%d labelled frames)", shown, int(labels.labelled.sum()))
        else:
            if n_frames <= 0:
                raise InputError(f"{video}: no frame count known; decode the video before opening a session")
            labels = VideoLabels.empty(str(video), int(n_frames), float(fps), size, source="annotate",
                                       video_fingerprint=video_fingerprint)
        if dish is not None:
            changed |= _apply_dish(labels, dish, size, shown)
        if cat and cat != labels.category:
            labels.category = cat
            changed = True
        side = read_sidecar(sidecar_path_for(path), labels.n_frames)
        unsure = side.get("unsure")
        if init is not None:
            filled = prefill_from_poses(labels, init, source=init_source)
            unsure = unsure_scores(init, labels.n_frames, unsure_config)
            changed = True  # the scores go to the side file, the rows to the labels
            log.info("%s: %d frames pre-filled from the model", init_source, filled)
        if labels.keyframe.any():
            default_frame = int(np.flatnonzero(labels.keyframe)[-1])
        else:  # a fresh refine session starts with the frame the model was least sure of
            default_frame = review_order(labels.n_frames, unsure)[0] if unsure is not None and labels.n_frames else 0
        session = AnnotationSession(labels, path, lock=lock, unsure=unsure,
                                    current_frame=side.get("current_frame", default_frame), unsure_config=unsure_config)
        if new or changed:
            session.save_now()
        return session
    except BaseException:
        lock.release()
        raise
