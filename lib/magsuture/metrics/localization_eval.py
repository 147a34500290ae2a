"""Evaluate ``poses.h5`` files against ``labels.h5`` files: pairing, alignment and report rows.

Each poses file is paired with the labels of its video: by the video name both
record (the same path, file name or stem), or, when that does not decide and as
many labels as poses files are given, by order. A pair is refused when the
videos differ (name, frame count, frame size, or the file fingerprint both record)
or the poses hold frames the labels do not have. Pixels become
millimetres with the labels' dish calibration (the poses file's dish when the
labels have none); raw and filtered poses go through the same calibration.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import CATEGORIES, VideoLabels, read_labels
from magsuture.formats.poses import Poses, read_poses
from magsuture.geometry import DishCalibration, needle_endpoints
from magsuture.metrics.localization import FrameErrors, LocalizationConfig, concat_errors, frame_errors, summarize_localization

__all__ = [
    "PosesLabelsPair",
    "VideoResult",
    "LocalizationResult",
    "same_video",
    "pair_poses_with_labels",
    "dish_for_pair",
    "pair_errors",
    "evaluate_localization",
    "localization_notes",
    "coverage_notes",
]

log = logging.getLogger(__name__)

UNCATEGORIZED = "?"
"""Category name of videos whose labels carry none."""


@dataclass
class PosesLabelsPair:
    """A poses file and the labels of the same video."""

    poses_path: Path
    labels_path: Path
    poses: Poses
    labels: VideoLabels

    @property
    def name(self) -> str:
        """Short name of the video (its file stem), for tables and file names."""
        video = self.labels.video or str(self.poses.attrs.get("video") or "") or self.poses_path.name
        return Path(video).stem or Path(video).name


def same_video(a: str | None, b: str | None) -> bool:
    """Whether two recorded video names refer to the same video (same path, file name or stem)."""
    if not a or not b:
        return False
    pa, pb = Path(str(a)), Path(str(b))
    return str(a) == str(b) or pa.name == pb.name or pa.stem == pb.stem


FINGERPRINT_KEYS = ("video_fingerprint", "video_bytes")
"""Root attributes, of poses and labels files alike, that identify the video's file (see
:func:`magsuture.formats.poses.video_fingerprint`); compared where both files record one."""


def _video_identity(path: Path) -> dict:
    """The fingerprint attributes a labels file records (none in files written before they existed)."""
    from magsuture.formats.h5common import open_h5, read_attrs

    with open_h5(path, "labels") as f:
        attrs = read_attrs(f)
    return {k: attrs[k] for k in FINGERPRINT_KEYS if attrs.get(k) not in (None, "")}


def _check_same_recording(poses_path: Path, poses: Poses, labels_path: Path, labels: VideoLabels, identity: dict) -> None:
    """Refuse a pair whose videos differ in frame count or file fingerprint (two recordings with one name)."""
    n_poses = int(poses.attrs.get("n_frames_video") or 0)
    if n_poses > 0 and labels.n_frames > 0 and n_poses != labels.n_frames:
        raise InputError(
            f"{poses_path} holds poses of a video of {n_poses} frames but {labels_path} labels a video of {labels.n_frames} "
            "frames; they are of different recordings: pass the labels of the same video"
        )
    for key in FINGERPRINT_KEYS:
        mine, theirs = poses.attrs.get(key), identity.get(key)
        if mine not in (None, "") and theirs not in (None, "") and str(mine) != str(theirs):
            raise InputError(
                f"{poses_path} and {labels_path} are of different recordings ({key} {mine} vs {theirs}); "
                "pass the labels of the same video"
            )


def _check_pair(poses_path: Path, poses: Poses, labels_path: Path, labels: VideoLabels, identity: dict | None = None) -> None:
    video = str(poses.attrs.get("video") or "")
    if video and labels.video and not same_video(video, labels.video):
        raise InputError(
            f"{poses_path} holds poses of video '{video}' but {labels_path} labels video '{labels.video}'; "
            "pass the labels of the same video"
        )
    if len(poses):
        last = int(poses["frame"].max())
        first = int(poses["frame"].min())
        if first < 0 or last >= labels.n_frames:
            raise InputError(
                f"{poses_path} holds frame {last if last >= labels.n_frames else first} but {labels_path} labels frames "
                f"0..{labels.n_frames - 1}; are they of the same video?"
            )
    _check_same_recording(poses_path, poses, labels_path, labels, identity or {})
    w, h = int(poses.attrs.get("frame_width") or 0), int(poses.attrs.get("frame_height") or 0)
    lw, lh = labels.frame_size
    if w and h and lw and lh and (w, h) != (lw, lh):
        raise InputError(
            f"{poses_path} is of {w}x{h} frames but {labels_path} of {lw}x{lh} frames; pass the labels of the same video"
        )


def pair_poses_with_labels(
    poses_paths: Sequence[os.PathLike | str], labels_paths: Sequence[os.PathLike | str]
) -> list[PosesLabelsPair]:
    """Read and pair each poses file with the labels of its video.

    Parameters
    ----------
    poses_paths, labels_paths : sequence of path-like
        Poses files and labels files; more labels than poses are allowed when
        names decide.

    Returns
    -------
    list of PosesLabelsPair
        In the order of ``poses_paths``.

    Raises
    ------
    InputError
        No poses or labels given, a poses file whose video no labels file is of,
        a labels file claimed twice, or a pair that disagrees (video name, the
        video's frame count or file fingerprint, frame size); the message names both files.
    """
    if not poses_paths:
        raise InputError("no poses files given; pass one or more poses.h5 files")
    if not labels_paths:
        raise InputError("poses files need labels: pass --labels LABELS.h5 (one per video)")
    poses = [(Path(p), read_poses(p)) for p in poses_paths]
    labels = [(Path(p), read_labels(p)) for p in labels_paths]
    matches = [
        [j for j, (_, lab) in enumerate(labels) if same_video(str(pz.attrs.get("video") or ""), lab.video)]
        for _, pz in poses
    ]
    chosen = [m[0] if len(m) == 1 else None for m in matches]
    by_name = all(c is not None for c in chosen) and len(set(chosen)) == len(chosen)
    if not by_name:
        if len(poses) != len(labels):
            for (path, pz), m in zip(poses, matches):
                if len(m) != 1:
                    video = pz.attrs.get("video") or "(no video recorded)"
                    found = "none" if not m else ", ".join(str(labels[j][0]) for j in m)
                    raise InputError(
                        f"{path} (video '{video}'): expected exactly one labels file of that video among "
                        f"{', '.join(str(p) for p, _ in labels)}; found {found}. Pass as many --labels as poses "
                        "files, in the same order, to pair them by position"
                    )
            dup = next(j for j in chosen if chosen.count(j) > 1)
            raise InputError(f"{labels[dup][0]} is the labels of several poses files; pass one poses file per video")
        chosen = list(range(len(poses)))
    pairs = []
    for (ppath, pz), j in zip(poses, chosen):
        lpath, lab = labels[j]
        _check_pair(ppath, pz, lpath, lab, _video_identity(lpath))
        pairs.append(PosesLabelsPair(ppath, lpath, pz, lab))
    return pairs


def _dish_from_attrs(attrs: dict) -> DishCalibration | None:
    center, radius = attrs.get("dish_center_px"), attrs.get("dish_radius_px")
    if center is None or radius is None:
        return None
    center = np.asarray(center, dtype=float).reshape(-1)
    if center.shape != (2,) or not np.isfinite(center).all() or not math.isfinite(float(radius)) or float(radius) <= 0:
        return None
    diameter = attrs.get("dish_diameter_mm")
    return DishCalibration(center_px=tuple(center), radius_px=float(radius), **({"diameter_mm": float(diameter)} if diameter else {}))


def dish_for_pair(pair: PosesLabelsPair) -> tuple[DishCalibration, str]:
    """The calibration that turns the pair's pixels into mm, and where it came from.

    Raises
    ------
    InputError
        When neither the labels nor the poses file carries a dish calibration.
    """
    if pair.labels.dish is not None:
        return pair.labels.dish, str(pair.labels_path)
    dish = _dish_from_attrs(pair.poses.attrs)
    if dish is None:
        raise InputError(
            f"{pair.labels_path} has no dish calibration and {pair.poses_path} no dish_center_px/dish_radius_px "
            "attributes; cannot convert pixels to mm. Re-create the labels with a dish.yaml (msx calibrate-dish)"
        )
    return dish, str(pair.poses_path)


def pair_errors(pair: PosesLabelsPair, *, filtered: bool = False, config: LocalizationConfig = LocalizationConfig()) -> tuple[FrameErrors, int]:
    """Per-frame errors of the pair's raw (or filtered) poses on its labelled frames.

    Returns
    -------
    errors : FrameErrors
        One row per poses row whose frame carries a label.
    n_unlabelled : int
        Poses rows skipped because their frame is not labelled.
    """
    dish, _ = dish_for_pair(pair)
    poses, labels = pair.poses, pair.labels
    frames = poses["frame"].astype(np.int64)
    keep = labels.labelled[frames]
    frames = frames[keep]
    if filtered:
        # The filtered centre is only stored in mm, in the poses file's own calibration:
        # back to pixels with that one, then into mm with the evaluation's.
        own = _dish_from_attrs(poses.attrs) or dish
        center = dish.px_to_mm(own.mm_to_px(poses["center_mm_filtered"][keep]))
        theta = poses["theta_filtered"][keep]
        tip = needle_endpoints(center, theta, labels.needle_length_mm)[0]
        detected = np.isfinite(center).all(1) & np.isfinite(theta)
    else:
        center = dish.px_to_mm(poses["center_px"][keep])
        theta = poses["theta"][keep]
        tip = dish.px_to_mm(poses["tip_px"][keep])
        detected = poses["detected"][keep].astype(bool)
    time_s = poses["time_s"][keep].astype(float)
    if not np.isfinite(time_s).any() and labels.fps > 0:
        time_s = frames / labels.fps
    errors = frame_errors(
        detected=detected,
        center_mm=center,
        theta=theta,
        tip_mm=tip,
        present=labels.present[frames],
        true_center_mm=dish.px_to_mm(labels.center_px[frames]),
        true_theta=labels.theta[frames],
        true_tip_mm=dish.px_to_mm(labels.tip_px[frames]),
        frame=frames,
        time_s=time_s,
        config=config,
    )
    return errors, int((~keep).sum())


@dataclass
class VideoResult:
    """The errors of one video, per pose variant (``raw``, and ``filtered`` when a filter ran)."""

    name: str
    category: str
    poses_path: Path
    labels_path: Path
    dish_source: str
    n_unlabelled: int
    errors: dict[str, FrameErrors]


@dataclass
class LocalizationResult:
    """Per-video errors and the report rows (per video, per category, overall; per pose variant)."""

    videos: list[VideoResult]
    rows: list[dict]
    config: LocalizationConfig
    notes: list[str] = field(default_factory=list)


def localization_notes(config: LocalizationConfig) -> list[str]:
    """The definitions a reader of the report needs, with the thresholds used."""
    return [
        f"A detection whose centre is more than {config.incorrect_threshold_mm:g} mm from the labelled centre, "
        "or any detection on a frame where the labels say the needle is absent, counts as incorrect.",
        "No-detection and incorrect-detection rates are fractions of the evaluated (labelled) frames; "
        "their sum is the paper's misdetection rate.",
        "Position and heading errors are RMS over correct detections; along/across are the centre error's "
        "components parallel/perpendicular to the labelled heading.",
        f"A heading more than {config.flip_threshold_deg:g} deg off is a flip; the flip rate is over correct "
        "detections and the heading RMS is after flip correction. The tip error is not flip-corrected.",
        "Category and overall rows pool the frames of their videos.",
    ]


def coverage_notes(rows: Sequence[dict], config: LocalizationConfig) -> list[str]:
    """What the RMS errors cover, in numbers: the overall rows' shares of correct, incorrect and undetected frames.

    The RMS stands beside the paper's value in the table and the plots; over 20% of
    the frames it means something else than over 99%, so the report says which.
    """
    out = []
    overall = [r for r in rows if r["scope"] == "overall"]
    for r in overall:
        if not r["n_frames"]:
            continue
        pose = f" of the {r['pose']} pose" if len(overall) > 1 and r.get("pose") else ""
        out.append(
            f"The RMS errors{pose} cover correct detections only: {100 * r['correct_rate']:.1f}% of the {r['n_frames']} frames; "
            f"{100 * r['incorrect_detection_rate']:.1f}% were incorrect (> {config.incorrect_threshold_mm:g} mm or on an empty frame) "
            f"and {100 * r['no_detection_rate']:.1f}% had no detection."
        )
    return out


def _row(scope: str, name: str, category: str, pose: str, errors: FrameErrors) -> dict:
    return {"scope": scope, "name": name, "category": category, "pose": pose, **summarize_localization(errors).as_dict()}


def evaluate_localization(
    pairs: Sequence[PosesLabelsPair],
    *,
    config: LocalizationConfig = LocalizationConfig(),
    progress: Callable[..., None] | None = None,
) -> LocalizationResult:
    """Errors of every pair and the summary rows.

    Parameters
    ----------
    pairs : sequence of PosesLabelsPair
        From :func:`pair_poses_with_labels`.
    config : LocalizationConfig
    progress : callable, optional
        Called with ``progress(1, info=name)`` after each video.

    Returns
    -------
    LocalizationResult
        Rows in order: every video, every category present (A-D, then
        uncategorized), overall; raw rows first, then filtered ones when any
        poses file holds a filtered pose.
    """
    videos: list[VideoResult] = []
    with_filter = any(p.poses.has_filtered for p in pairs)
    for pair in pairs:
        _, source = dish_for_pair(pair)
        raw, skipped = pair_errors(pair, config=config)
        errs = {"raw": raw}
        if with_filter:
            errs["filtered"] = pair_errors(pair, filtered=True, config=config)[0]
        if skipped:
            log.info("%s: %d poses rows on unlabelled frames skipped", pair.poses_path, skipped)
        videos.append(VideoResult(pair.name, pair.labels.category or UNCATEGORIZED, pair.poses_path, pair.labels_path, source, skipped, errs))
        if progress is not None:
            progress(1, info=pair.name)
    notes = localization_notes(config)
    if with_filter:
        notes.append("Rows with pose 'filtered' evaluate the tracking filter's pose (centre_mm_filtered, theta_filtered).")
    rows: list[dict] = []
    poses_kinds = ["raw", "filtered"] if with_filter else ["raw"]
    categories = [c for c in (*CATEGORIES, UNCATEGORIZED) if any(v.category == c for v in videos)]
    for pose in poses_kinds:
        for v in videos:
            rows.append(_row("video", v.name, v.category, pose, v.errors[pose]))
        for c in categories:
            rows.append(_row("category", c, c, pose, concat_errors([v.errors[pose] for v in videos if v.category == c])))
        rows.append(_row("overall", "all", "", pose, concat_errors([v.errors[pose] for v in videos])))
    notes.extend(coverage_notes(rows, config))
    for v in videos:
        if v.dish_source == str(v.poses_path):
            notes.append(f"{v.labels_path} has no dish calibration; used the one recorded in {v.poses_path}.")
    return LocalizationResult(videos=videos, rows=rows, config=config, notes=notes)
