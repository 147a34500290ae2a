"""What ``msx annotate`` does, as library calls: start the annotator, import labels, export them."""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

from magsuture.errors import InputError
from magsuture.formats.labels import CATEGORIES, ORIGIN, VideoLabels, read_labels, video_fingerprint, write_labels
from magsuture.formats.outputs import check_output
from magsuture.formats.poses import read_poses
from magsuture.geometry import DishCalibration
from magsuture.masks import uncertain_mask_frames
from magsuture.video import VideoFileSource
from magsuture.annotate.exchange import apply_keypoints, read_keypoints, write_keypoints_csv, write_keypoints_json
from magsuture.annotate.frame_cache import FrameCache
from magsuture.annotate.interpolate import interpolate_keyframes, needle_length_px
from magsuture.annotate.lock import LabelsLock
from magsuture.annotate.server import AnnotationServer
from magsuture.annotate.resume import check_same_video, open_session
from magsuture.annotate.session import AnnotationSession

__all__ = ["Annotator", "start_annotator", "import_labels", "export_labels", "count_frames", "warn_hidden_ends"]

log = logging.getLogger(__name__)


@dataclass
class Annotator:
    """A running annotator: frame cache, session and server, closed together."""

    frames: FrameCache
    session: AnnotationSession
    server: AnnotationServer

    @property
    def url(self) -> str:
        return self.server.url

    def close(self) -> None:
        """Stop the server, release the labels file, free the cache (every edit is already saved)."""
        try:
            self.server.shutdown()
        finally:
            try:
                self.session.close()
            finally:
                self.frames.close()


def start_annotator(
    video: os.PathLike | str,
    labels_path: os.PathLike | str,
    *,
    dish: DishCalibration | None = None,
    init: os.PathLike | str | None = None,
    category: str | None = None,
    port: int = 0,
    force_unlock: bool = False,
    jpeg_quality: int = 90,
    cache_memory_mb: float = 512.0,
    background: bool = False,
) -> Annotator:
    """Decode ``video`` into a frame cache, open the labels session and bind the server.

    Parameters
    ----------
    video : path-like
    labels_path : path-like
        Created when missing, resumed when present.
    dish : DishCalibration, optional
    init : path-like, optional
        A ``poses.h5`` to pre-fill from.
    category : str, optional
    port : int
        0 picks a free port.
    force_unlock : bool
        Break another annotator's lock.
    jpeg_quality, cache_memory_mb
        Frame cache settings (:class:`FrameCache`).
    background : bool
        Serve in a background thread (tests); otherwise call
        ``annotator.server.serve_forever()``.

    Raises
    ------
    InputError
        ``labels_path`` is the video or ``init``, a file of another kind, or
        the labels of another video (:func:`~magsuture.annotate.resume.check_same_video`);
        another annotator holds it.
    """
    check_output(labels_path, "labels", inputs=(video, init))
    if not (math.isfinite(cache_memory_mb) and cache_memory_mb >= 0):
        raise InputError(f"--cache-mb is {cache_memory_mb!r}; expected a finite number of MiB >= 0")
    fingerprint = video_fingerprint(video)
    frames = FrameCache(video, jpeg_quality=jpeg_quality, max_memory_bytes=int(cache_memory_mb * 2**20)).start()

    def decoded_frames() -> int:
        frames.wait_done()
        return frames.n_decoded

    try:
        n = frames.info.n_frames
        if n <= 0 and not Path(labels_path).exists():
            log.info("%s: the container does not say how many frames it has; decoding it all first", video)
            n = decoded_frames()
        poses = read_poses(init) if init is not None else None
        session = open_session(labels_path, video=str(video), n_frames=n, fps=frames.info.fps, frame_size=frames.info.size,
                               dish=dish, category=category, init=poses, init_source=str(init), force_unlock=force_unlock,
                               video_fingerprint=fingerprint, decoded_frames=decoded_frames)
    except BaseException:
        frames.close()
        raise
    try:
        server = AnnotationServer(session, frames, port=port)
    except BaseException:
        session.close()
        frames.close()
        raise
    annotator = Annotator(frames, session, server)
    if background:
        server.start()
    return annotator


def count_frames(video: os.PathLike | str) -> tuple[int, float, tuple[int, int]]:
    """Frames of ``video`` counted by decoding it (container counts can be wrong); with fps and size."""
    with VideoFileSource(video, strict=False) as src:
        n = sum(1 for _ in src)
        return n, src.info.fps, src.info.size


def _check_replaceable(out: Path, existing: VideoLabels) -> None:
    """Refuse to replace what an import cannot give back: frames labelled by hand, simulated frames, tissue polygons."""
    counts = {name: int((existing.origin == ORIGIN[name]).sum()) for name in ("manual", "simulated")}
    if counts["manual"]:
        raise InputError(f"--out {out}: holds {_frames(counts['manual'])} labelled by hand; importing would replace "
                         "them. Choose another --out for the import, or remove the file first")
    if counts["simulated"]:
        raise InputError(f"--out {out}: holds {_frames(counts['simulated'])} of exact labels from msx simulate; "
                         "importing would replace them. Choose another --out for the import")
    if existing.tissue:
        k = len(existing.tissue)
        raise InputError(f"--out {out}: holds {k} tissue polygon{'s' if k != 1 else ''} drawn in the annotator; "
                         "importing would replace them. Choose another --out for the import, or remove the file first")


def _frames(n: int) -> str:
    return f"{n} frame" if n == 1 else f"{n} frames"


def warn_hidden_ends(labels: VideoLabels, out: os.PathLike | str, video: os.PathLike | str) -> int:
    """Warn, in one line, of frames whose hidden end no tissue polygon covers; returns how many.

    Their masks would cover needle that tissue hides, so ``build-masks``
    leaves them out (:func:`magsuture.masks.uncertain_mask_frames`) until a
    tissue polygon is drawn over the hidden end.
    """
    k = int(uncertain_mask_frames(labels).sum())
    if k:
        log.warning("%s: %s with an end marked hidden (tip_visible or tail_visible 0) but no tissue polygon over "
                    "it, so msx build-masks leaves them out; to keep them, draw the tissue: msx annotate %s --out %s, "
                    "press T, click around the tissue, Enter", out, _frames(k), video, out)
    return k


def import_labels(
    video: os.PathLike | str,
    source: os.PathLike | str,
    out: os.PathLike | str,
    *,
    category: str | None = None,
    dish: DishCalibration | None = None,
    interpolate: bool = False,
    force_unlock: bool = False,
) -> VideoLabels:
    """Make a labels file for ``video`` from a keypoint CSV or JSON (:mod:`magsuture.annotate.exchange`).

    An existing ``out`` is replaced only when it holds labels of the same
    video that an import can give back (imported, interpolated, model rows):
    frames labelled by hand or simulated, and tissue polygons, are never replaced. The file is
    written atomically, under the annotator's lock.

    Parameters
    ----------
    interpolate : bool
        Fill the frames between imported rows by keyframe interpolation.

    Raises
    ------
    InputError
        ``out`` is an input, a file of another kind, holds hand-labelled or
        simulated frames, or the labels of another video; a frame lies outside
        the video; a bad category. FormatError for a malformed file.
    """
    out = check_output(out, "labels", inputs=(video, source))
    rows, file_category = read_keypoints(source)
    cat = (category or file_category or "").strip().upper()
    if cat not in ("", *CATEGORIES):
        raise InputError(f"--category is {cat!r}; expected one of {', '.join(CATEGORIES)}")
    with LabelsLock(out, force=force_unlock):
        existing = read_labels(out) if out.exists() else None
        if existing is not None:
            _check_replaceable(out, existing)
        n, fps, size = count_frames(video)
        fingerprint = video_fingerprint(video)
        if existing is not None:
            check_same_video(existing, out, video=str(video), n_frames=n, frame_size=size, fingerprint=fingerprint)
            log.info("%s: replacing its %d imported or interpolated rows", out, int(existing.labelled.sum()))
        labels = VideoLabels.empty(str(video), n, fps, size, category=cat, dish=dish, source="import",
                                   video_fingerprint=fingerprint)
        apply_keypoints(labels, rows, source=source)
        if interpolate:
            interpolate_keyframes(labels, length_px=needle_length_px(dish, labels.needle_length_mm))
        write_labels(out, labels)
    log.info("%s: %d frames imported from %s", out, len(rows), source)
    warn_hidden_ends(labels, out, video)
    return labels


def export_labels(labels_path: os.PathLike | str, *, csv_path: os.PathLike | str | None = None,
                  json_path: os.PathLike | str | None = None) -> VideoLabels:
    """Write the labelled frames of ``labels_path`` as keypoint CSV and/or JSON."""
    if csv_path is None and json_path is None:
        raise InputError("nothing to export: give --export-csv and/or --export-json")
    labels = read_labels(labels_path)
    if csv_path is not None:
        write_keypoints_csv(csv_path, labels)
    if json_path is not None:
        write_keypoints_json(json_path, labels)
    return labels
