"""Frame sources (video files, cameras, still images) and a video writer.

Frames come in decode order with their index and a timestamp ``index / fps``;
nothing relies on seeking, which is inexact for most codecs. Images are OpenCV
BGR ``uint8`` arrays of shape (H, W, 3).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# FFmpeg's own log lines ("moov atom not found") would stand above msx's one-line error for a file
# that is no video; msx says what went wrong itself. Set before OpenCV first opens a capture.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from magsuture.errors import DeviceError, InputError

__all__ = [
    "Frame",
    "VideoInfo",
    "FrameSource",
    "VideoFileSource",
    "ImageSource",
    "CameraSource",
    "open_source",
    "VideoWriter",
    "IMAGE_SUFFIXES",
    "prefetch",
]

log = logging.getLogger(__name__)
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        Position in decode order, from 0.
    time_s : float
        ``index / fps`` for files; wall-clock time since opening for cameras.
    image : numpy.ndarray, shape (H, W, 3), uint8, BGR
    """

    index: int
    time_s: float
    image: np.ndarray


@dataclass(frozen=True)
class VideoInfo:
    """What a source says about itself: ``n_frames`` is the container's count (-1 if unknown)."""

    path: str
    fps: float
    width: int
    height: int
    n_frames: int

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)


class FrameSource:
    """Base of every frame source: iterate for :class:`Frame` objects; close when done."""

    info: VideoInfo

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - interface
        raise NotImplementedError

    def read(self) -> Frame | None:
        """The next frame, or None at the end (for frame-by-frame loops such as servo)."""
        if not hasattr(self, "_iter"):
            self._iter = iter(self)
        return next(self._iter, None)

    def close(self) -> None:
        pass

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class VideoFileSource(FrameSource):
    """Frames of a video file, in decode order.

    Parameters
    ----------
    path : path-like
    start, stop : int
        Yield frames with ``start <= index < stop`` (earlier frames are decoded and
        skipped, never seeked to); ``stop=None`` reads to the end.
    strict : bool
        Raise :class:`InputError` when the stream ends more than one frame before the
        container's frame count (a truncated file), after yielding every frame it had.

    Raises
    ------
    InputError
        Missing file, a file OpenCV cannot open as video, or a video without frames.
    """

    def __init__(self, path: os.PathLike | str, *, start: int = 0, stop: int | None = None, strict: bool = True) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such file; expected a video file")
        if self.path.is_dir():
            raise InputError(f"{self.path}: is a directory; expected a video file")
        if self.path.stat().st_size == 0:
            raise InputError(f"{self.path}: the file is empty; expected a video file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputError(f"{self.path}: OpenCV cannot open it as a video (is it a video file? codec supported?)")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or -1)
        if width <= 0 or height <= 0:
            self._cap.release()
            raise InputError(f"{self.path}: holds no video stream (frame size {width}x{height})")
        if not (fps > 0 and np.isfinite(fps)):
            log.warning("%s: no frame rate in the container; assuming 60 FPS", self.path)
            fps = 60.0
        self.info = VideoInfo(str(self.path), fps, width, height, count)
        self.start = int(start)
        self.stop = None if stop is None else int(stop)
        self.strict = strict
        self.frames_decoded = 0

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        while self.stop is None or index < self.stop:
            ok, image = self._cap.read()
            if not ok or image is None:
                break
            self.frames_decoded = index + 1
            if index >= self.start:
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                yield Frame(index, index / self.info.fps, image)
            index += 1
        if index == 0 and self.stop != 0:
            raise InputError(f"{self.path}: no frame could be decoded; the file is empty or not a video")
        expected = self.info.n_frames if self.stop is None else min(self.stop, self.info.n_frames)
        if self.strict and self.info.n_frames > 0 and index < expected - 1:
            raise InputError(
                f"{self.path}: stopped after {index} frames; the container says {self.info.n_frames} "
                "(truncated or damaged file)"
            )

    def close(self) -> None:
        self._cap.release()


class ImageSource(FrameSource):
    """A still image as a one-frame source (for ``calibrate-dish`` on a photo)."""

    def __init__(self, path: os.PathLike | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file; expected an image or a video")
        image = cv2.imread(str(self.path), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"{self.path}: OpenCV cannot read it as an image")
        self._image = image
        h, w = image.shape[:2]
        self.info = VideoInfo(str(self.path), 1.0, w, h, 1)

    def __iter__(self) -> Iterator[Frame]:
        yield Frame(0, 0.0, self._image)


class CameraSource(FrameSource):
    """Live frames from an OpenCV camera (index or device path), timestamped by the wall clock.

    Parameters
    ----------
    device : int or str
        Camera index (``0``) or device path / GStreamer pipeline.
    width, height, fps : optional
        Requested capture format (the driver may refuse; ``info`` tells what it gave).
    timeout_s : float
        A camera that delivers no frame for this long raises :class:`DeviceError`.
    """

    def __init__(self, device: int | str = 0, *, width: int | None = None, height: int | None = None, fps: float | None = None, timeout_s: float = 2.0) -> None:
        self._cap = cv2.VideoCapture(device)
        if not self._cap.isOpened():
            raise DeviceError(f"camera {device!r}: cannot be opened (connected? permissions? index right?)")
        if width:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            self._cap.set(cv2.CAP_PROP_FPS, fps)
        self.timeout_s = timeout_s
        self.device = device
        self.info = VideoInfo(
            f"camera:{device}",
            float(self._cap.get(cv2.CAP_PROP_FPS) or fps or 60.0),
            int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            -1,
        )
        self._t0 = time.monotonic()

    def __iter__(self) -> Iterator[Frame]:
        index = 0
        while True:
            t_start = time.monotonic()
            ok, image = self._cap.read()
            if not ok or image is None:
                if time.monotonic() - t_start >= self.timeout_s or not self._cap.isOpened():
                    raise DeviceError(f"camera {self.device!r}: no frame for {self.timeout_s} s")
                continue
            yield Frame(index, time.monotonic() - self._t0, image)
            index += 1

    def close(self) -> None:
        self._cap.release()


def prefetch(frames, depth: int = 4):
    """Iterate ``frames`` with a thread decoding up to ``depth`` items ahead.

    OpenCV releases the GIL while it decodes, so decoding the next frame overlaps
    the work done on this one (the network, post-processing). Order is kept; an
    exception in the decoder is raised here, at the item where it happened.
    Closing the returned generator stops the thread.
    """
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    done = object()

    def work() -> None:
        try:
            for item in frames:
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(done)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    thread = threading.Thread(target=work, name="msx-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is done:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join(timeout=2.0)


def open_source(spec: os.PathLike | str | int, **kw) -> FrameSource:
    """Open a video file, a still image, or (an int, or ``camera:N``) a camera."""
    if isinstance(spec, int):
        return CameraSource(spec)
    s = str(spec)
    if s.startswith("camera:"):
        dev = s.split(":", 1)[1]
        return CameraSource(int(dev) if dev.isdigit() else dev)
    if Path(s).suffix.lower() in IMAGE_SUFFIXES:
        return ImageSource(s)
    return VideoFileSource(s, **kw)


class VideoWriter:
    """Write BGR frames to a video file (``mp4v`` in ``.mp4``, MJPG in ``.avi``), atomically.

    Frames go to a temporary file beside ``path`` that is renamed on :meth:`close`;
    :meth:`abort` (or an exception inside ``with``) removes it instead.
    """

    def __init__(self, path: os.PathLike | str, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        suffix = self.path.suffix.lower()
        fourcc = {".mp4": "mp4v", ".avi": "MJPG", ".mkv": "mp4v"}.get(suffix)
        if fourcc is None:
            raise InputError(f"{self.path}: unsupported video suffix '{suffix}'; use .mp4 or .avi")
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{suffix}")
        self.size = (int(size[0]), int(size[1]))
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*fourcc), float(fps), self.size)
        if not self._writer.isOpened():
            raise InputError(f"{self.path}: OpenCV cannot write {fourcc} video here")
        self.frames_written = 0

    def write(self, image: np.ndarray) -> None:
        """Append one BGR frame of the writer's size."""
        if image.shape[1::-1] != self.size:
            raise ValueError(f"frame of size {image.shape[1::-1]}; this writer takes {self.size}")
        self._writer.write(np.ascontiguousarray(image))
        self.frames_written += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None or exc_type is KeyboardInterrupt:
            self.close()
        else:
            self.abort()
