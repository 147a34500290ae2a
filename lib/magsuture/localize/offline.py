"""Localize a whole recorded video into ``poses.h5`` (``msx localize-video``).

Frames stream from the decoder through the :class:`~magsuture.localize.pipeline.Localizer`
into the poses file one row at a time, so memory stays flat in the video's
length and an interrupted run leaves a valid file; ``resume`` carries its rows
over and continues after the last frame done.

A resumed run writes the same rows as an uninterrupted one: every
``checkpoint_frames`` frames (and when the run ends) the localizer's state (the
random generator of RANSAC, the tracker, the bias map, the region of interest) is
saved in ``/resume_state`` beside the rows, and a resume takes up the last saved
state, recomputing the few rows written after it. A resume whose settings (video,
dish, model, localizer options, first frame) differ from the file's is refused.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import video_fingerprint
from magsuture.formats.poses import Poses, PosesWriter, read_poses, resume_state_table
from magsuture.geometry import DishCalibration
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.overlay import debug_images, draw_overlay
from magsuture.localize.pipeline import Localizer
from magsuture.localize.rescue.polarity import endnet_fingerprint
from magsuture.localize.result import STAGE_NAMES, Status, status_names
from magsuture.localize.paper.tracking import TRACKER_STATE_SIZE
from magsuture.video import VideoFileSource, VideoWriter, prefetch

__all__ = ["OfflineSummary", "localize_video", "run_attrs", "resume_conflicts", "CHECKPOINT_FRAMES"]

CHECKPOINT_FRAMES = 300
"""Frames between two saved localizer states: at most this many rows are recomputed after a kill."""

RESUME_KEYS = ("video_fingerprint", "n_frames_video", "frame_width", "frame_height", "dish_center_px", "dish_radius_px",
               "dish_diameter_mm", "model_fingerprint", "endnet_fingerprint", "frames_start", "batch")
"""Root attributes that must agree for ``--resume`` (besides every key of ``config``)."""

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


def run_attrs(video: os.PathLike | str, info, dish: DishCalibration, config: LocalizerConfig, *, model_name: str = "",
              model_fingerprint: str = "", start: int = 0) -> dict:
    """The root attributes of a run's poses file: what was localized, and how (compared by ``--resume``)."""
    path = Path(video)
    return {
        "video": str(video), "video_bytes": path.stat().st_size, "video_fingerprint": video_fingerprint(path),
        "n_frames_video": info.n_frames, "fps": info.fps, "frame_width": info.width, "frame_height": info.height,
        "dish_center_px": list(dish.center_px), "dish_radius_px": dish.radius_px, "dish_diameter_mm": dish.diameter_mm,
        "model": model_name, "model_fingerprint": model_fingerprint, "endnet_fingerprint": endnet_fingerprint(),
        "frames_start": int(start),
        "config": json.dumps(config.to_mapping(), default=str),
    }


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple, np.ndarray)) or isinstance(b, (list, tuple, np.ndarray)):
        try:
            return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0, atol=1e-9))
        except (TypeError, ValueError):
            return False
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=0, abs_tol=1e-9)
    return a == b


def _missing(value) -> bool:
    return value is None or (isinstance(value, str) and value == "")


def _short(value) -> str:
    if isinstance(value, (list, tuple, np.ndarray)):
        return "(" + ", ".join(f"{float(v):g}" for v in np.asarray(value).reshape(-1)) + ")"
    text = str(value)
    return text if len(text) <= 20 else text[:8] + "..."


def resume_conflicts(recorded: dict, now: dict) -> list[str]:
    """The settings of a run that differ from those recorded in its poses file, as ``'key (old -> new)'``.

    Keys a file does not record (written by an older msx) are not compared; the
    localizer options are compared one by one (``config.tracking``...).
    """
    out = []
    for key in RESUME_KEYS:
        old, new = recorded.get(key), now.get(key)
        if _missing(old) or _missing(new):
            continue
        if not _same(old, new):
            out.append(f"{key} ({_short(old)} -> {_short(new)})")
    if not recorded.get("model_fingerprint") and recorded.get("model") and now.get("model") \
            and os.path.realpath(str(recorded["model"])) != os.path.realpath(str(now["model"])):
        out.append(f"model ({recorded['model']} -> {now['model']})")
    try:
        old_cfg = json.loads(recorded.get("config") or "{}")
    except (TypeError, ValueError):
        old_cfg = {}
    new_cfg = json.loads(now.get("config") or "{}")
    for key in sorted(set(old_cfg) | set(new_cfg)):
        if key in old_cfg and key in new_cfg and not _same(old_cfg[key], new_cfg[key]):
            out.append(f"config.{key} ({_short(old_cfg[key])} -> {_short(new_cfg[key])})")
    return out


def _rng_words(rng: np.random.Generator) -> tuple[np.ndarray, bool]:
    state = rng.bit_generator.state
    if state.get("bit_generator") != "PCG64":
        return np.zeros(6, np.uint64), False
    mask = (1 << 64) - 1
    s, inc = int(state["state"]["state"]), int(state["state"]["inc"])
    return np.array([s >> 64, s & mask, inc >> 64, inc & mask, int(state["has_uint32"]), int(state["uinteger"])], np.uint64), True


def _restore_rng(rng: np.random.Generator, words: np.ndarray) -> None:
    w = [int(x) for x in np.asarray(words, dtype=np.uint64)]
    rng.bit_generator.state = {"bit_generator": "PCG64", "state": {"state": (w[0] << 64) | w[1], "inc": (w[2] << 64) | w[3]},
                               "has_uint32": w[4], "uinteger": w[5]}


def _capture_state(localizer: Localizer, frame: int) -> dict:
    """A ``/resume_state`` row: what the localizer's next frame depends on, after ``frame``."""
    words, has_rng = _rng_words(localizer.rng)
    s = int(localizer.config.input_size)
    roi = getattr(localizer, "_roi_center_net", None)
    return {
        "frame": int(frame),
        "rng": words,
        "has_rng": has_rng,
        "tracker": localizer.tracker.state_vector() if localizer.tracker is not None else np.full(TRACKER_STATE_SIZE, np.nan),
        "roi_center_net": np.full(2, np.nan) if roi is None else np.asarray(roi, dtype=float),
        "bias": np.array(localizer.bias.values) if localizer.bias is not None else np.zeros((s, s), np.float32),
        "bias_updates": 0 if localizer.bias is None else int(localizer.bias.n_updates),
    }


def _restore_state(localizer: Localizer, state: dict, k: int) -> None:
    """Take up row ``k`` of the ``/resume_state`` columns ``state``."""
    if bool(state["has_rng"][k]):
        _restore_rng(localizer.rng, state["rng"][k])
    if localizer.tracker is not None:
        localizer.tracker.restore_state_vector(state["tracker"][k])
    roi = np.asarray(state["roi_center_net"][k], dtype=float)
    # The Localizer keeps no public setter: the window's centre follows the last filtered pose.
    localizer._roi_center_net = roi if np.all(np.isfinite(roi)) else None
    if localizer.bias is not None:
        localizer.bias.restore(state["bias"][k], int(state["bias_updates"][k]))


def _resume_point(out: Path, previous: Poses, localizer: Localizer, first: int) -> tuple[Poses, int]:
    """The rows to keep and the frame to go on from; restores ``localizer`` to its state there.

    Rows after the last saved state are dropped (they are recomputed, the same). A
    file with a ``/resume_state`` table but no state yet (killed within its first
    checkpoint) starts again at ``first``; a file without one (an older msx) goes on
    after its last row with a fresh state, which a warning says.
    """
    frames = previous["frame"]
    if not len(frames):
        return Poses({k: v[:0] for k, v in previous.columns.items()}, previous.attrs, previous.state), first
    last = int(frames[-1])
    if previous.state is None:
        log.warning("%s: written without a saved localizer state (an older msx); the rows after frame %d start from a "
                    "fresh bias map and track, so they may differ slightly from an uninterrupted run's", out, last)
        return previous, last + 1
    saved = np.flatnonzero(previous.state["frame"] <= last)
    at = int(previous.state["frame"][saved[-1]]) if len(saved) else first - 1
    if len(saved):
        _restore_state(localizer, previous.state, int(saved[-1]))
    keep = frames <= at
    state_keep = previous.state["frame"] <= at
    if not keep.all():
        log.info("%s: recomputing the %d rows after frame %d, the last saved state", out, int((~keep).sum()), at)
    columns = {k: v[keep] for k, v in previous.columns.items()}
    return Poses(columns, previous.attrs, {k: v[state_keep] for k, v in previous.state.items()}), at + 1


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
    model_fingerprint: str = "",
    rng: np.random.Generator | None = None,
    progress: Callable[..., None] | None = None,
    batch_size: int = 1,
    roi_runner: Callable | None = None,
    checkpoint_frames: int = CHECKPOINT_FRAMES,
) -> OfflineSummary:
    """Localize frames ``start <= i < stop`` of ``video`` and stream them to ``out``.

    Parameters
    ----------
    video : path-like
    out : path-like
        The poses file to write; it is created with the first row, so a run that
        fails before any row leaves no file (and an existing one as it was).
    dish : DishCalibration
        Must fit the video's frame size.
    runner : callable
        The network (see :class:`~magsuture.localize.pipeline.Localizer`).
    resume : bool
        Keep the rows of an existing (possibly interrupted) ``out`` and continue after them,
        with the localizer's state saved there: the rows are those of an uninterrupted run.
    overlay : path-like, optional
        Write an annotated video of the processed frames.
    debug_dir, debug_frames : optional
        Save every stage's image of the chosen frames as PNGs.
    model_name, model_fingerprint : str
        Recorded in the file; ``--resume`` refuses another model.
    batch_size : int
        Frames per network call (the poses are the same; with an overlay or
        debug images, 1).
    roi_runner : callable, optional
        The network for ``config.roi_px`` windows (see :class:`~magsuture.localize.pipeline.Localizer`).
    checkpoint_frames : int
        Frames between saved localizer states.

    Raises
    ------
    InputError
        The video cannot be read or stops mid-way, the dish does not fit it, the
        frame range selects no frame of it, or ``resume`` meets a file written with
        other settings (the message names them).
    """
    out = Path(out)
    source = VideoFileSource(video, strict=True)
    try:
        return _localize(source, video, out, dish=dish, runner=runner, config=config, start=start, stop=stop, resume=resume,
                         overlay=overlay, debug_dir=debug_dir, debug_frames=debug_frames, model_name=model_name,
                         model_fingerprint=model_fingerprint, rng=rng, progress=progress, batch_size=batch_size,
                         roi_runner=roi_runner, checkpoint_frames=max(1, int(checkpoint_frames)))
    finally:
        source.close()


def _check_selection(video, n_frames: int, start: int, stop: int | None) -> None:
    """Refuse a frame range that selects no frame of the video (one line, naming its frame count)."""
    if (n_frames > 0 and start >= n_frames) or (stop is not None and stop <= start):
        last = "-" if stop is None else f"-{stop - 1}"
        has = f"{video} has {n_frames} frames (0-{n_frames - 1})" if n_frames > 0 else f"{video} (frame count unknown)"
        raise InputError(f"frames {start}{last}: {has}; the range selects none of them")


def _localize(source, video, out: Path, *, dish, runner, config, start, stop, resume, overlay, debug_dir, debug_frames, model_name,
              model_fingerprint, rng, progress, batch_size, roi_runner, checkpoint_frames) -> OfflineSummary:
    info = source.info
    if dish.image_size is not None and tuple(dish.image_size) != info.size:
        raise InputError(f"the dish calibration is for {dish.image_size[0]}x{dish.image_size[1]} frames but {video} is {info.width}x{info.height}; re-run msx calibrate-dish on it")
    if not dish.fits_image(info.width, info.height):
        raise InputError(f"the dish centre {dish.center_px} lies outside the {info.width}x{info.height} frames of {video}")
    recorder = _RecordingRunner(runner)
    localizer = Localizer(dish, recorder, config, rng=rng or np.random.default_rng(0), roi_runner=roi_runner)
    attrs = run_attrs(video, info, dish, config, model_name=model_name, model_fingerprint=model_fingerprint, start=start)
    # Batched inference differs from single frames by round-off, which can tip a mask pixel: a resumed run
    # batches the frames as the first one did (same size, same grid from the first frame), or it would differ.
    batch = 1 if (overlay or debug_dir) else max(1, int(batch_size))
    attrs["batch"] = batch
    previous = None
    if resume and out.exists():
        previous = read_poses(out)
        recorded = str(previous.attrs.get("video"))
        if previous.attrs.get("video") not in (str(video), Path(video).name) and Path(recorded).name != Path(video).name:
            raise InputError(f"--resume: {out} holds poses of '{recorded}', not of {video}")
        conflicts = resume_conflicts(previous.attrs, attrs)
        if conflicts:
            raise InputError(f"--resume: {out} was written with other settings: {'; '.join(conflicts)}; "
                             "resume with the same ones, or run without --resume to replace it")
        attrs["frames_start"] = int(previous.attrs.get("frames_start", start) or 0)
        previous, start = _resume_point(out, previous, localizer, start)
        if info.n_frames > 0 and start >= (info.n_frames if stop is None else min(stop, info.n_frames)):
            log.info("%s: every frame asked for is done already (frames %d-%d)", out, attrs["frames_start"], start - 1)
            return OfflineSummary(resumed_from=start)
    else:
        _check_selection(video, info.n_frames, start, stop)
    source.start, source.stop = start, stop
    summary = OfflineSummary(resumed_from=start if previous is not None else 0)
    s = int(config.input_size)
    state_table = resume_state_table(TRACKER_STATE_SIZE, s)
    writer: PosesWriter | None = None

    def open_writer() -> PosesWriter:
        # Created with the first row: a run that fails before leaves no file (and a resumed one as it was).
        return PosesWriter(out, status_names=status_names(), stage_names=STAGE_NAMES, attrs=attrs, resume=previous,
                           state_table=state_table)

    overlay_writer = VideoWriter(overlay, info.fps, info.size) if overlay else None
    debug_path = Path(debug_dir) if debug_dir else None
    total = (min(stop, info.n_frames) if stop is not None and info.n_frames > 0 else (stop or info.n_frames)) - start
    if progress:
        progress(0, total=max(total, 0) if info.n_frames > 0 or stop else None)
    saved_at: int | None = start - 1 if previous is not None else None  # a resumed file holds the state it goes on from
    since_saved = 0
    # The state after the last whole batch (on the grid a resume batches on); a run that ends within a
    # batch (its range ended, or it failed) saves that one, and a resume recomputes the rows after it.
    on_grid = _capture_state(localizer, start - 1)
    failure: BaseException | None = None
    try:
        frames = prefetch(source)
        for chunk in _chunks(frames, batch):
            results = localizer.process_batch([(f.image, f.index, f.time_s) for f in chunk])
            if writer is None:
                writer = open_writer()
            for frame, result in zip(chunk, results):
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
                    _write_debug(debug_path, frame, result, localizer, recorder)
                if progress:
                    progress(1, info=f"{summary.detected}/{summary.frames} detected")
            if len(chunk) < batch:
                break  # the last frames: not a whole batch, so no state on the grid after them
            on_grid = _capture_state(localizer, int(chunk[-1].index))
            since_saved += len(chunk)
            if since_saved >= checkpoint_frames:
                writer.write_state(**on_grid)
                saved_at, since_saved = on_grid["frame"], 0
        summary.roi_frames = localizer.roi_frames
        if summary.frames == 0 and previous is None:
            raise InputError(f"{video}: no frame decoded from frame {start} on (the video reports {info.n_frames} frames); nothing to localize")
    except BaseException as exc:
        failure = exc
        raise
    finally:
        if "frames" in locals():
            frames.close()  # stop the decoding thread before the decoder is released
        if writer is not None:
            try:
                if on_grid["frame"] >= int(attrs["frames_start"]) and on_grid["frame"] != saved_at:
                    writer.write_state(**on_grid)
            finally:
                writer.close()
        if overlay_writer is not None:
            # An interrupted run keeps the frames done, as the poses file does; a failed one leaves nothing.
            if overlay_writer.frames_written and (failure is None or isinstance(failure, KeyboardInterrupt)):
                overlay_writer.close()
            else:
                overlay_writer.abort()
    return summary


def _write_debug(debug_path: Path, frame, result, localizer: Localizer, recorder: _RecordingRunner) -> None:
    """Every stage's image of one frame, as PNGs named by frame and stage."""
    debug_path.mkdir(parents=True, exist_ok=True)
    rgb = localizer.preprocessor(frame.image).rgb
    mask = None if recorder.last_mask is None else np.asarray(recorder.last_mask)[0]
    bias = None if localizer.bias is None else localizer.bias.values
    for stage, img in debug_images(rgb, mask, localizer.last_analysis, bias).items():
        cv2.imwrite(str(debug_path / f"frame{frame.index:06d}_{stage}.png"), img)
    cv2.imwrite(str(debug_path / f"frame{frame.index:06d}_7_overlay.png"), draw_overlay(frame.image, result, localizer.geometry, localizer.last_analysis))
