"""Turn labelled videos into a training set (``msx build-masks``).

For every labelled frame kept by the frame subsampling: the paper's
pre-processing of the frame (crop around the dish, circle mask, resize), the
ground-truth mask (:func:`magsuture.masks.needle_mask`) and the four bits. The
output streams into a temporary file renamed at the end, so tens of thousands
of frames never sit in memory and an interrupted run leaves nothing half-written.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from magsuture.errors import ConfigError, InputError
from magsuture.formats.common import atomic_path
from magsuture.formats.dataset import DatasetWriter
from magsuture.formats.labels import CATEGORIES, VideoLabels, read_labels
from magsuture.localize.paper.preprocess import Preprocessor
from magsuture.masks import label_bits, needle_mask, uncertain_mask_frames
from magsuture.video import VideoFileSource

__all__ = ["SIZE_RANGE", "BuildConfig", "BuildSummary", "resolve_video", "frame_stride", "build_dataset", "draw_sample_preview"]

log = logging.getLogger(__name__)

SIZE_RANGE = (32, 2048)
"""Network input sides build-masks accepts: at 2048 px a sample is 16 MB; far larger ones exhaust memory."""


@dataclass(frozen=True)
class BuildConfig:
    """Parameters of ``build-masks``.

    Attributes
    ----------
    size : int
        Network input side in pixels: a multiple of 32 within :data:`SIZE_RANGE`; the
        shipped model's 256 by default (the paper's network takes 512).
    fps : float or None
        Keep about this many frames per second of video (paper: 4); None or 0 keeps all.
    skip_bad : bool
        Warn and skip bad frames or videos instead of stopping.

    Raises
    ------
    ConfigError
        A size or frame rate out of range (NaN included).
    """

    size: int = 256
    fps: float | None = 4.0
    skip_bad: bool = False

    def __post_init__(self) -> None:
        lo, hi = SIZE_RANGE
        if isinstance(self.size, bool) or not isinstance(self.size, (int, np.integer)) or not lo <= self.size <= hi or self.size % 32:
            raise ConfigError(f"build-masks: size must be a multiple of 32 from {lo} to {hi} (the network input), got {self.size!r}")
        if self.fps is not None and not (isinstance(self.fps, (int, float)) and math.isfinite(self.fps) and self.fps >= 0):
            raise ConfigError(f"build-masks: fps must be a finite number >= 0 (0 or None keeps every frame), got {self.fps!r}")


@dataclass
class BuildSummary:
    samples: int = 0
    videos: int = 0
    skipped: list[str] = field(default_factory=list)
    per_category: dict[str, int] = field(default_factory=dict)


def resolve_video(labels: VideoLabels, labels_path: Path) -> Path:
    """The labels' video file: as recorded, else relative to the labels file, else beside it by name."""
    recorded = Path(labels.video)
    for candidate in (recorded, labels_path.parent / recorded, labels_path.parent / recorded.name):
        if candidate.is_file():
            return candidate
    raise InputError(f"{labels_path}: its video '{labels.video}' was not found (looked beside the labels file too)")


def frame_stride(video_fps: float, target_fps: float | None) -> int:
    """Keep every ``stride``-th frame for about ``target_fps`` frames per second."""
    if not target_fps or target_fps <= 0 or video_fps <= target_fps:
        return 1
    return max(1, int(round(video_fps / target_fps)))


def _check_pose(labels: VideoLabels, i: int, path: Path) -> str | None:
    """Why frame ``i`` cannot be used, or None."""
    if not labels.present[i]:
        return None
    xy = labels.dish.px_to_mm(labels.center_px[i])
    if np.hypot(*xy) > labels.dish.radius_mm:
        return f"{path}: frame {i}: the needle centre ({xy[0]:.1f}, {xy[1]:.1f}) mm lies outside the dish"
    return None


def build_dataset(
    label_files: Sequence[os.PathLike | str],
    out: os.PathLike | str,
    config: BuildConfig = BuildConfig(),
    *,
    progress: Callable[..., None] | None = None,
) -> BuildSummary:
    """Write ``out`` (dataset.h5) from ``label_files``.

    Raises
    ------
    InputError
        A missing video, labels without a dish calibration, an unknown category,
        a pose outside the dish, a frame count that does not match the video
        (unless ``config.skip_bad``: then warned, skipped and counted).
    """
    summary = BuildSummary()
    paths = [Path(p) for p in label_files]
    # Validate every input before the long work starts.
    jobs = []
    for p in paths:
        labels = read_labels(p)
        try:
            if labels.dish is None:
                raise InputError(f"{p}: has no dish calibration; run msx calibrate-dish and annotate with --dish")
            if labels.category not in CATEGORIES:
                raise InputError(f"{p}: category '{labels.category}' is not one of A, B, C, D; set it in msx annotate")
            video = resolve_video(labels, p)
        except InputError as exc:
            if not config.skip_bad:
                raise
            log.warning("skipping %s", exc)
            summary.skipped.append(str(exc))
            continue
        jobs.append((p, labels, video))
    total = 0
    for p, labels, _ in jobs:
        stride = frame_stride(labels.fps, config.fps)
        total += int(np.sum((labels.labelled & ~uncertain_mask_frames(labels))[::stride]))
    if progress:
        progress(0, total=total)
    with atomic_path(out) as tmp:
        writer = DatasetWriter(tmp, size=config.size, attrs={"label_files": [str(p) for p, _, _ in jobs], "fps": config.fps or 0.0, "n_videos": len(jobs)})
        try:
            for p, labels, video in jobs:
                _add_video(writer, p, labels, video, config, summary, progress)
        finally:
            writer.close()
    return summary


def _add_video(writer: DatasetWriter, path: Path, labels: VideoLabels, video: Path, config: BuildConfig, summary: BuildSummary, progress) -> None:
    pre = Preprocessor(labels.dish, config.size)
    stride = frame_stride(labels.fps, config.fps)
    video_index = writer.add_video(labels.video, str(path), labels.category)
    source = VideoFileSource(video, strict=False)
    if source.info.size != tuple(labels.frame_size):
        source.close()
        msg = f"{path}: labels are for {labels.frame_size[0]}x{labels.frame_size[1]} frames but {video} is {source.info.width}x{source.info.height}"
        if not config.skip_bad:
            raise InputError(msg)
        summary.skipped.append(msg)
        return
    n_seen = 0
    uncertain, n_uncertain = uncertain_mask_frames(labels), 0  # a hidden end no tissue polygon covers
    with source:
        for frame in source:
            n_seen = frame.index + 1
            i = frame.index
            if i >= labels.n_frames:
                break
            if i % stride or not labels.labelled[i]:
                continue
            if uncertain[i]:
                n_uncertain += 1
                continue
            reason = _check_pose(labels, i, path)
            if reason:
                if not config.skip_bad:
                    raise InputError(reason)
                summary.skipped.append(reason)
                continue
            rgb, _ = pre(frame.image)
            present = bool(labels.present[i])
            center_mm = labels.dish.px_to_mm(labels.center_px[i]) if present else None
            mask = needle_mask(pre.geometry, center_mm, float(labels.theta[i]), labels.tissue_at(i),
                               length_mm=labels.needle_length_mm, width_mm=labels.needle_diameter_mm)
            bits = label_bits(float(labels.theta[i]), bool(labels.tip_visible[i]), bool(labels.tail_visible[i]), present)
            writer.add_sample(image=rgb, mask=mask, bits=bits, theta=float(labels.theta[i]), present=present,
                              video_index=video_index, frame=i, category=labels.category)
            summary.samples += 1
            summary.per_category[labels.category] = summary.per_category.get(labels.category, 0) + 1
            if progress:
                progress(1)
    if n_seen != labels.n_frames:
        msg = f"{path}: labels cover {labels.n_frames} frames but {video} decodes {n_seen}"
        if not config.skip_bad:
            raise InputError(msg)
        log.warning(msg)
        summary.skipped.append(msg)
    if n_uncertain:
        msg = (f"{path}: {n_uncertain} frames left out: an end is marked hidden but no tissue polygon lies over it, "
               "so the mask would cover hidden needle (draw the tissue in msx annotate)")
        log.warning(msg)
        summary.skipped.append(msg)
    summary.videos += 1


def draw_sample_preview(sample: dict) -> np.ndarray:
    """A BGR image of a dataset sample with its mask overlaid and its bits written."""
    img = cv2.cvtColor(sample["image"], cv2.COLOR_RGB2BGR)
    overlay = img.copy()
    overlay[sample["mask"] > 0] = (0, 255, 0)
    img = cv2.addWeighted(overlay, 0.5, img, 0.5, 0)
    names = ("up", "left", "tip", "tail")
    text = " ".join(f"{n}={int(b)}" for n, b in zip(names, sample["bits"]))
    cat = sample["category"].decode() if isinstance(sample["category"], bytes) else sample["category"]
    scale = img.shape[0] / 512
    for color, thick in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(img, f"{cat} f{int(sample['frame'])} {text}", (6, int(18 * scale) + 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, color, thick, cv2.LINE_AA)
    if np.isfinite(sample["theta"]):
        s = img.shape[0]
        c = np.array([s / 2, s / 2])
        d = np.array([np.cos(sample["theta"]), -np.sin(sample["theta"])]) * s * 0.08
        cv2.arrowedLine(img, tuple(int(x) for x in c), tuple(int(x) for x in c + d), (0, 0, 255), 2, tipLength=0.3)
    return img
