"""JPEG copies of every frame of a video, decoded once, in order, in a background thread.

Seeking is inexact for most codecs (a seek lands on a keyframe and the frame
index drifts), so the annotator never seeks: the video is decoded from the first
frame to the last exactly once and every frame is kept as a JPEG. The first
``max_memory_bytes`` of JPEGs stay in memory; the rest go to an anonymous
temporary file (deleted when the process ends), so a long video costs disk,
not memory. Frames can be read while decoding goes on; a reader asking for a
frame not decoded yet waits for it.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import cv2

from magsuture.errors import InputError
from magsuture.video import VideoFileSource, VideoInfo

__all__ = ["FrameCache"]

log = logging.getLogger(__name__)


class FrameCache:
    """Every frame of a video file as JPEG bytes, by decode-order index.

    Parameters
    ----------
    path : path-like
        The video file.
    jpeg_quality : int
        JPEG quality 1-100 of the cached frames (90 keeps edges crisp for clicking).
    max_memory_bytes : int
        JPEG bytes kept in memory before the cache spills to a temporary file.
    spill_dir : path-like, optional
        Where the temporary file goes (default: the system's temporary directory).
    progress : callable, optional
        Called as ``progress(n_decoded)`` from the decoding thread every 100 frames.

    Raises
    ------
    InputError
        When the video cannot be opened (raised here, not in the thread).
    """

    def __init__(
        self,
        path: os.PathLike | str,
        *,
        jpeg_quality: int = 90,
        max_memory_bytes: int = 512 * 2**20,
        spill_dir: os.PathLike | str | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        if not 1 <= int(jpeg_quality) <= 100:
            raise InputError(f"jpeg_quality is {jpeg_quality}; expected 1-100")
        self.path = Path(path)
        self._source = VideoFileSource(self.path, strict=False)
        self.info: VideoInfo = self._source.info
        self.jpeg_quality = int(jpeg_quality)
        self.max_memory_bytes = int(max_memory_bytes)
        self._spill_dir = spill_dir
        self._progress = progress
        self._memory: list[bytes] = []
        self._spilled: list[tuple[int, int]] = []  # (offset, length) in the spill file
        self._memory_bytes = 0
        self._spill_file = None
        self._spill_end = 0
        self._cond = threading.Condition()
        self._done = False
        self._stop = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"decode:{self.path.name}", daemon=True)

    def start(self) -> "FrameCache":
        """Start decoding in the background; returns self."""
        self._thread.start()
        return self

    @property
    def n_decoded(self) -> int:
        """Frames decoded so far."""
        with self._cond:
            return len(self._memory) + len(self._spilled)

    @property
    def done(self) -> bool:
        """Whether the whole video has been decoded (or decoding failed or was stopped)."""
        with self._cond:
            return self._done

    @property
    def n_frames(self) -> int | None:
        """The exact frame count once decoding is done, else None."""
        with self._cond:
            return len(self._memory) + len(self._spilled) if self._done else None

    @property
    def spilled_frames(self) -> int:
        """Frames held in the temporary file rather than in memory."""
        with self._cond:
            return len(self._spilled)

    def wait_done(self, timeout: float | None = None) -> bool:
        """Block until decoding ends; returns whether it did within ``timeout`` seconds."""
        with self._cond:
            return self._cond.wait_for(lambda: self._done, timeout)

    def jpeg(self, index: int, timeout: float | None = 10.0) -> bytes | None:
        """The JPEG of frame ``index``, waiting up to ``timeout`` s for it to be decoded.

        Returns None when the frame is not decoded within the timeout, and when
        the index lies past the end of a fully decoded video.
        """
        if index < 0:
            return None
        with self._cond:
            self._cond.wait_for(lambda: self._count() > index or self._done, timeout)
            if index < len(self._memory):
                return self._memory[index]
            k = index - len(self._memory)
            if k >= len(self._spilled):
                return None
            offset, length = self._spilled[k]
            fd = self._spill_file.fileno()
        return os.pread(fd, length, offset)

    def _count(self) -> int:
        return len(self._memory) + len(self._spilled)

    def _run(self) -> None:
        params = [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        try:
            for frame in self._source:
                if self._stop:
                    break
                ok, buf = cv2.imencode(".jpg", frame.image, params)
                if not ok:
                    raise InputError(f"{self.path}: frame {frame.index} could not be encoded as JPEG")
                data = buf.tobytes()
                self._store(data)
                if self._progress is not None and frame.index % 100 == 99:
                    self._progress(frame.index + 1)
        except BaseException as exc:  # noqa: BLE001 - reported to the readers, not lost in a thread
            log.error("%s: decoding stopped after %d frames: %s", self.path, self.n_decoded, exc)
            self.error = exc
        finally:
            self._source.close()
            with self._cond:
                self._done = True
                self._cond.notify_all()
        expected = self.info.n_frames
        if expected > 0 and self.n_decoded != expected and not self._stop:
            log.warning("%s: decoded %d frames; the container says %d", self.path, self.n_decoded, expected)
        if self._progress is not None:
            self._progress(self.n_decoded)

    def _store(self, data: bytes) -> None:
        if self._memory_bytes + len(data) <= self.max_memory_bytes and not self._spilled:
            with self._cond:
                self._memory.append(data)
                self._memory_bytes += len(data)
                self._cond.notify_all()
            return
        if self._spill_file is None:
            self._spill_file = tempfile.TemporaryFile(prefix="msx-frames-", dir=self._spill_dir)
            log.info("%s: frame cache spills to a temporary file after %d frames", self.path, len(self._memory))
        os.pwrite(self._spill_file.fileno(), data, self._spill_end)
        with self._cond:
            self._spilled.append((self._spill_end, len(data)))
            self._spill_end += len(data)
            self._cond.notify_all()

    def close(self) -> None:
        """Stop decoding and free the cache."""
        self._stop = True
        if self._thread.ident is None:
            self._source.close()  # never started: the thread would have closed it
        elif self._thread.is_alive():
            self._thread.join()
        with self._cond:
            self._memory = []
            self._spilled = []
            self._done = True
            self._cond.notify_all()
            if self._spill_file is not None:
                self._spill_file.close()
                self._spill_file = None

    def __enter__(self) -> "FrameCache":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
