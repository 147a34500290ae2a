"""Localize a whole recorded video into ``poses.h5`` (``msx localize-video``).

Frames stream from the decoder through the :class:`~magsuture.localize.pipeline.Localizer`
into the poses file one row at a time, so memory stays flat in the video's
length and an interrupted run leaves a valid file; ``resume`` carries its rows
over and continues after the last frame done.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.formats.poses import PosesWriter, read_poses
from magsuture.frames import DishCalibration
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.overlay import debug_images, draw_overlay
from magsuture.localize.pipeline import Localizer
from magsuture.localize.result import STAGE_NAMES, Status, status_names
from magsuture.video import VideoFileSource, VideoWriter, prefetch

__all__ = ["OfflineSummary", "localize_video"]

log = logging.getLogger(__name__)


@dataclass
class OfflineSummary:
    """What a run did: frames processed, detections, per-status counts, per-stage timings (ms)."""

    frames: int = 0
    detected: int = 0
    resumed_from: int = 0
    roi_frames: int = 0
    status_counts: dict[str, int] = field(default_factory=dict)
    stage_ms: dict[str, list[float]] = field(default_factory=dict)

    def stage_percentiles(self) -> dict[str, tuple[float, float]]:
        return {k: (float(np.percentile(v, 50)), float(np.percentile(v, 95))) for k, v in self.stage_ms.items() if v}


class _RecordingRunner:
    """Wraps a runner to keep its last mask (for debug images)."""

    def __init__(self, runner) -> None:
        self.runner = runner
        self.last_mask: np.ndarray | None = None

    def __call__(self, batch):
        mask, bits = self.runner(batch)
        self.last_mask = mask
        return mask, bits


def _chunks(items, n: int):
    """Lists of up to ``n`` consecutive items of an iterable."""
    chunk = []
    for item in items:
        chunk.append(item)
        if len(chunk) == n:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def localize_video(
    video: os.PathLike | str,
    out: os.PathLike | str,
    *,
    dish: DishCalibration,
    runner: Callable,
    config: LocalizerConfig = LocalizerConfig(),
    start: int = 0,
    stop: int | None = None,
    resume: bool = False,
    overlay: os.PathLike | str | None = None,
    debug_dir: os.PathLike | str | None = None,
    debug_frames: set[int] | None = None,
    model_name: str = "",
    rng: np.random.Generator | None = None,
    progress: Callable[..., None] | None = None,
    batch_size: int = 1,
    roi_runner: Callable | None = None,
) -> OfflineSummary:
    """Localize frames ``start <= i < stop`` of ``video`` and stream them to ``out``.

    Parameters
    ----------
    video : path-like
    out : path-like
        The poses file to write.
    dish : DishCalibration
        Must fit the video's frame size.
    runner : callable
        The network (see :class:`~magsuture.localize.pipeline.Localizer`).
    resume : bool
        Keep the rows of an existing (possibly interrupted) ``out`` and continue after them.
    overlay : path-like, optional
        Write an annotated video of the processed frames.
    debug_dir, debug_frames : optional
        Save every stage's image of the chosen frames as PNGs.
    batch_size : int
        Frames per network call (the poses are the same; with an overlay or
        debug images, 1).
    roi_runner : callable, optional
        The network for ``config.roi_px`` windows (see :class:`~magsuture.localize.pipeline.Localizer`).

    Raises
    ------
    InputError
        The video cannot be read or stops mid-way, or the dish does not fit it.
    """
    out = Path(out)
    source = VideoFileSource(video, strict=True)
    info = source.info
    if dish.image_size is not None and tuple(dish.image_size) != info.size:
        source.close()
        raise InputError(f"the dish calibration is for {dish.image_size[0]}x{dish.image_size[1]} frames but {video} is {info.width}x{info.height}; re-run msx calibrate-dish on it")
    if not dish.fits_image(info.width, info.height):
        source.close()
        raise InputError(f"the dish centre {dish.center_px} lies outside the {info.width}x{info.height} frames of {video}")
    previous = None
    if resume and out.exists():
        previous = read_poses(out)
        if previous.attrs.get("video") not in (str(video), Path(video).name) and Path(str(previous.attrs.get("video"))).name != Path(video).name:
            source.close()
            raise InputError(f"--resume: {out} holds poses of '{previous.attrs.get('video')}', not of {video}")
        if len(previous):
            start = max(start, int(previous["frame"][-1]) + 1)
    source.start, source.stop = start, stop
    summary = OfflineSummary(resumed_from=start if previous is not None else 0)
    recorder = _RecordingRunner(runner)
    localizer = Localizer(dish, recorder, config, rng=rng or np.random.default_rng(0), roi_runner=roi_runner)
    attrs = {
        "video": str(video), "n_frames_video": info.n_frames, "fps": info.fps, "frame_width": info.width, "frame_height": info.height,
        "dish_center_px": list(dish.center_px), "dish_radius_px": dish.radius_px, "dish_diameter_mm": dish.diameter_mm,
        "model": model_name, "config": json.dumps(config.to_mapping(), default=str),
    }
    writer = PosesWriter(out, status_names=status_names(), stage_names=STAGE_NAMES, attrs=attrs, resume=previous)
    overlay_writer = VideoWriter(overlay, info.fps, info.size) if overlay else None
    debug_path = Path(debug_dir) if debug_dir else None
    total = (min(stop, info.n_frames) if stop is not None and info.n_frames > 0 else (stop or info.n_frames)) - start
    if progress:
        progress(0, total=max(total, 0) if info.n_frames > 0 or stop else None)
    try:
        frames = prefetch(source)
        batch = 1 if (overlay_writer is not None or debug_path is not None) else max(1, int(batch_size))
        for chunk in _chunks(frames, batch):
            for frame, result in zip(chunk, localizer.process_batch([(f.image, f.index, f.time_s) for f in chunk])):
                writer.write(**result.as_row())
                summary.frames += 1
                summary.detected += int(result.raw.detected)
                name = Status(result.raw.status).name
                summary.status_counts[name] = summary.status_counts.get(name, 0) + 1
                for k, v in result.timings_ms.items():
                    summary.stage_ms.setdefault(k, []).append(v)
                if overlay_writer is not None:
                    overlay_writer.write(draw_overlay(frame.image, result, localizer.geometry, localizer.last_analysis))
                if debug_path is not None and (debug_frames is None or frame.index in debug_frames):
                    debug_path.mkdir(parents=True, exist_ok=True)
                    rgb = localizer.preprocessor(frame.image).rgb
                    mask = None if recorder.last_mask is None else np.asarray(recorder.last_mask)[0]
                    bias = None if localizer.bias is None else localizer.bias.values
                    for stage, img in debug_images(rgb, mask, localizer.last_analysis, bias).items():
                        cv2.imwrite(str(debug_path / f"frame{frame.index:06d}_{stage}.png"), img)
                    cv2.imwrite(str(debug_path / f"frame{frame.index:06d}_7_overlay.png"), draw_overlay(frame.image, result, localizer.geometry, localizer.last_analysis))
                if progress:
                    progress(1, info=f"{summary.detected}/{summary.frames} detected")
        summary.roi_frames = localizer.roi_frames
    finally:
        if "frames" in locals():
            frames.close()  # stop the decoding thread before the decoder is released
        writer.close()
        if overlay_writer is not None:
            overlay_writer.close()
        source.close()
    return summary
