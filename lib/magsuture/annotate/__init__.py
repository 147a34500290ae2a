"""Manual needle labelling: a local web annotator that writes ``labels.h5`` after every edit.

Modules, one concern each:

* :mod:`~magsuture.annotate.frame_cache` decodes the video once, in order, into JPEGs;
* :mod:`~magsuture.annotate.interpolate` fills frames between keyframes, snaps lengths;
* :mod:`~magsuture.annotate.lock` keeps two annotators off one file;
* :mod:`~magsuture.annotate.refine` pre-fills from a model's ``poses.h5`` and ranks unsure frames;
* :mod:`~magsuture.annotate.exchange` reads and writes keypoint CSV and JSON;
* :mod:`~magsuture.annotate.session` applies, interpolates and saves every edit;
* :mod:`~magsuture.annotate.resume` locks, loads or creates the labels file and resumes;
* :mod:`~magsuture.annotate.sidecar` keeps where the person left off beside the labels;
* :mod:`~magsuture.annotate.server` serves the page (``static/index.html``) and the JSON API;
* :mod:`~magsuture.annotate.app` ties them together for ``msx annotate``.
"""

from __future__ import annotations

from magsuture.annotate.app import Annotator, count_frames, export_labels, import_labels, start_annotator
from magsuture.annotate.exchange import (
    KeypointRow,
    apply_keypoints,
    read_keypoints,
    read_keypoints_csv,
    read_keypoints_json,
    write_keypoints_csv,
    write_keypoints_json,
)
from magsuture.annotate.frame_cache import FrameCache
from magsuture.annotate.interpolate import interpolate_keyframes, needle_length_px, snap_to_length
from magsuture.annotate.lock import LabelsLock, LockHeldError, lock_path_for
from magsuture.annotate.refine import UnsureConfig, prefill_from_poses, review_order, unsure_scores
from magsuture.annotate.server import AnnotationServer
from magsuture.annotate.resume import open_session
from magsuture.annotate.session import AnnotationSession, ConflictError
from magsuture.annotate.sidecar import sidecar_path_for

__all__ = [
    "Annotator",
    "start_annotator",
    "import_labels",
    "export_labels",
    "count_frames",
    "KeypointRow",
    "apply_keypoints",
    "read_keypoints",
    "read_keypoints_csv",
    "read_keypoints_json",
    "write_keypoints_csv",
    "write_keypoints_json",
    "FrameCache",
    "interpolate_keyframes",
    "needle_length_px",
    "snap_to_length",
    "LabelsLock",
    "LockHeldError",
    "lock_path_for",
    "UnsureConfig",
    "prefill_from_poses",
    "review_order",
    "unsure_scores",
    "AnnotationServer",
    "AnnotationSession",
    "ConflictError",
    "open_session",
    "sidecar_path_for",
]
