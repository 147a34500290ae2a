"""Recording what the servo loop saw: its frames as a video, and in simulation their labels.

A lab records its servo runs to label them later (``msx annotate``) and to
fine-tune the network on its own rig; a simulated run records the same way, with
the exact labels of every recorded frame beside the video (the true pose in image
pixels, as ``msx simulate`` writes them), so the loop's own scenes become training
data for ``msx build-masks`` and ``msx train``.

:class:`RecordingSource` wraps the loop's frame source. Every ``every``-th frame
that has an image is appended to the video; the video is written to a temporary
file and renamed, and the labels written, when the source is closed, which the
loop does whatever ends the run (Ctrl-C included), so an interrupted run keeps
what it recorded.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import InputError
from magsuture.formats.labels import TissuePolygon, VideoLabels, video_fingerprint, write_labels
from magsuture.geometry import NEEDLE_LENGTH_MM, needle_endpoints
from magsuture.sim.render import end_hidden_by_tissue
from magsuture.sim.video import labels_path_for
from magsuture.video import VideoWriter

__all__ = ["RecordingSource"]


class RecordingSource:
    """The loop's frame source, recording every ``every``-th frame it returns.

    Parameters
    ----------
    source : object
        The source to wrap (``read(t_s)``, ``name``, ``close()``); its frames carry an
        ``image`` (BGR uint8, or None: not recorded).
    path : path-like
        The video to write (``.mp4`` or ``.avi``).
    fps : float
        Frame rate written into the video (the loop's rate over ``every``).
    every : int
        Record one frame in this many.
    scene : magsuture.sim.scene.Scene or None
        In simulation, the rendered scene: its true dish calibration and tissue turn
        each frame's true pose (``true_center_mm``, ``true_theta``) into labels,
        written beside the video (:func:`magsuture.sim.video.labels_path_for`).
    category : str
        The labels' category.
    needle_length_mm : float
    end_radius_mm : float
        An end within this of the tissue is labelled hidden (as the renderer labels it).
    """

    def __init__(self, source: Any, path: os.PathLike | str, *, fps: float, every: int = 1, scene: Any = None,
                 category: str = "", needle_length_mm: float = NEEDLE_LENGTH_MM, end_radius_mm: float = 0.5) -> None:
        if int(every) != every or every < 1:
            raise InputError(f"--record-every must be a whole number >= 1; got {every}")
        if not fps > 0:
            raise InputError(f"recording: the frame rate must be positive; got {fps}")
        self.source = source
        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".avi"):
            raise InputError(f"--record-video {self.path}: unsupported video suffix '{self.path.suffix}'; use .mp4 or .avi")
        self.fps = float(fps)
        self.every = int(every)
        self.scene = scene
        self.category = category
        self.length_mm = float(needle_length_mm)
        self.end_radius_mm = float(end_radius_mm)
        self.name = getattr(source, "name", type(source).__name__)
        self._writer: VideoWriter | None = None
        self._read = 0
        self._poses: list[tuple[np.ndarray, float]] = []
        self.frames_written = 0

    def __getattr__(self, item: str) -> Any:
        # Anything else (``driver``, ``plant``, ``renderer``...) is the wrapped source's.
        if item == "source":
            raise AttributeError(item)
        return getattr(self.source, item)

    def read(self, t_s: float) -> Any:
        """The wrapped source's next frame, recorded when it is an ``every``-th one with an image."""
        frame = self.source.read(t_s)
        if frame is None:
            return None
        image = getattr(frame, "image", None)
        if image is not None and self._read % self.every == 0:
            if self._writer is None:
                self._writer = VideoWriter(self.path, self.fps, image.shape[1::-1])
            self._writer.write(image)
            self.frames_written += 1
            if self.scene is not None:
                self._poses.append((np.asarray(frame.true_center_mm, dtype=float).copy(), float(frame.true_theta)))
        self._read += 1
        return frame

    def _labels(self, size: tuple[int, int]) -> VideoLabels:
        n = len(self._poses)
        dish = self.scene.dish
        tissue_mm = self.scene.tissue_polygons_mm()
        labels = VideoLabels.empty(self.path.name, n, self.fps, size, category=self.category, dish=dish, source="simulate")
        labels.tissue = [TissuePolygon(p, 0, n - 1) for p in self.scene.tissue_polygons_px()] if n else []
        r = self.end_radius_mm
        for i, (center, theta) in enumerate(self._poses):
            tip, tail = needle_endpoints(center, theta, self.length_mm)
            tip_px, tail_px = dish.mm_to_px(np.array([tip, tail]))
            labels.set_frame(i, tip_px=tip_px, tail_px=tail_px, tip_visible=not end_hidden_by_tissue(tip, tissue_mm, r),
                             tail_visible=not end_hidden_by_tissue(tail, tissue_mm, r), origin="simulated", keyframe=True)
            labels.center_px[i] = dish.mm_to_px(center[None])[0]
            labels.theta[i] = theta
        return labels

    def close(self) -> None:
        """Finish the video (and its labels), then close the wrapped source."""
        try:
            if self._writer is not None:
                size = self._writer.size
                self._writer.close()
                if self.scene is not None:
                    labels = self._labels(size)
                    labels.video_fingerprint = video_fingerprint(self.path)  # as msx simulate's: eval refuses another clip
                    write_labels(labels_path_for(self.path), labels)
        finally:
            self.source.close()
