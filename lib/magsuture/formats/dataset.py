"""``dataset.h5``: the training set written by ``msx build-masks``.

Layout (kind ``dataset``, version 1)::

    /          attrs: stamp, size (S), label_files (list), fps (subsampling), n_videos
    /samples/image        (N,S,S,3) uint8  pre-processed frame, RGB (crop, circle mask, resize)
    /samples/mask         (N,S,S)   uint8  1 = needle pixel (labelled rectangle minus tissue)
    /samples/bits         (N,4)     uint8  angle_up, angle_left, tip_visible, tail_visible
    /samples/theta        (N,)      float64 heading tail->tip in the dish frame (NaN: no needle)
    /samples/present      (N,)      bool
    /samples/video_index  (N,)      int32  row of /videos
    /samples/frame        (N,)      int64  frame index in its video
    /samples/category     (N,)      S1     'A'..'D' ('' when unknown)
    /videos/name          (V,)      S256   video path as recorded in its labels
    /videos/label_file    (V,)      S512
    /videos/category      (V,)      S1

Images are stored one per chunk, compressed, so a reader can fetch samples in
random order without decompressing neighbours.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import FormatError
from magsuture.formats.common import fit_utf8
from magsuture.formats.h5common import Field, StreamWriter, Table, open_h5, read_attrs, read_checked, read_table

__all__ = ["KIND", "VERSION", "sample_table", "VIDEOS_TABLE", "DatasetWriter", "DatasetReader"]

KIND = "dataset"
VERSION = 1
FLUSH_BYTES = 64 << 20
"""Bytes of queued image and mask rows after which :class:`DatasetWriter` writes them out."""

VIDEOS_TABLE = Table(
    "videos",
    (
        Field("name", "S256", (), "", "video path as recorded in its labels"),
        Field("label_file", "S512", (), "", "labels file the samples came from"),
        Field("category", "S1", (), "", "A-D"),
    ),
)


def sample_table(size: int) -> Table:
    """The ``/samples`` table for images of ``size`` x ``size``."""
    return Table(
        "samples",
        (
            Field("image", "u1", (size, size, 3), "", "pre-processed RGB frame", chunk_rows=1),
            Field("mask", "u1", (size, size), "", "1 = needle", chunk_rows=1),
            Field("bits", "u1", (4,), "", "angle_up, angle_left, tip_visible, tail_visible"),
            Field("theta", "f8", (), "rad", "heading tail->tip, dish frame"),
            Field("present", "?", (), "", "needle present"),
            Field("video_index", "i4", (), "", "row of /videos"),
            Field("frame", "i8", (), "", "frame index in its video"),
            Field("category", "S1", (), "", "A-D"),
        ),
    )


class DatasetWriter(StreamWriter):
    """Stream samples into a new dataset file (write it to a temporary path, then rename)."""

    def __init__(self, path: os.PathLike | str, *, size: int, attrs: dict[str, Any] | None = None) -> None:
        self.size = int(size)
        super().__init__(path, KIND, VERSION, [sample_table(self.size), VIDEOS_TABLE], attrs={**(attrs or {}), "size": self.size}, flush_interval_s=5.0, chunk_rows=1024)

    def add_video(self, name: str, label_file: str, category: str) -> int:
        """Register a video; returns its ``video_index``."""
        index = self.rows("videos")
        self.append("videos", {"name": fit_utf8(name, 256), "label_file": fit_utf8(label_file, 512), "category": category.encode()})
        return index

    def add_sample(self, *, image: np.ndarray, mask: np.ndarray, bits: np.ndarray, theta: float, present: bool, video_index: int, frame: int, category: str) -> None:
        """Append one sample; ``image`` (S,S,3) uint8 RGB, ``mask`` (S,S) uint8."""
        if image.shape != (self.size, self.size, 3) or mask.shape != (self.size, self.size):
            raise ValueError(f"sample of shape {image.shape}/{mask.shape}; expected ({self.size}, {self.size}, 3)")
        # Copies: callers pass reused buffers (the Preprocessor's), and rows wait in a queue until flushed.
        self.append("samples", {
            "image": np.array(image, copy=True), "mask": np.array(mask, copy=True), "bits": np.asarray(bits, np.uint8), "theta": theta, "present": present,
            "video_index": video_index, "frame": frame, "category": category.encode(),
        })
        # Image rows are large: write them out in small batches, not once a second, and
        # in fewer rows the larger they are, so the queue stays near FLUSH_BYTES whatever the size.
        if len(self._buffers["samples"]) >= max(1, min(32, FLUSH_BYTES // (4 * self.size * self.size))):
            self.flush()


class DatasetReader:
    """Random access to a dataset file's samples.

    The small columns are loaded at once; images and masks are read on demand.

    Parameters
    ----------
    path : path-like
    """

    def __init__(self, path: os.PathLike | str) -> None:
        self.path = Path(path)
        self._f = open_h5(self.path, KIND)
        try:
            read_checked(self._f, self.path, KIND, (VERSION,))
            self.attrs = read_attrs(self._f)
            self.size = int(self.attrs.get("size", 0))
            if "samples" not in self._f or "image" not in self._f["samples"]:
                raise FormatError(f"{self.path}: missing '/samples/image'; re-run msx build-masks")
            shape = self._f["samples/image"].shape
            if len(shape) != 4 or shape[1:] != (self.size, self.size, 3):
                raise FormatError(
                    f"{self.path}: '/samples/image' has shape {shape}; expected (N, {self.size}, {self.size}, 3); re-run msx build-masks"
                )
            small = Table("samples", tuple(f for f in sample_table(self.size).fields if f.name not in ("image", "mask")))
            self.columns = read_table(self._f, self.path, small)
            if "mask" not in self._f["samples"]:
                raise FormatError(f"{self.path}: missing '/samples/mask'; re-run msx build-masks")
            mshape = self._f["samples/mask"].shape
            if mshape != (shape[0], self.size, self.size):
                raise FormatError(f"{self.path}: '/samples/mask' has shape {mshape}; expected ({shape[0]}, {self.size}, {self.size})")
            videos = read_table(self._f, self.path, VIDEOS_TABLE)
            self.videos = [v.decode() for v in videos["name"]]
            self.video_categories = [c.decode() for c in videos["category"]]
            self.label_files = [v.decode() for v in videos["label_file"]]
            self._n = min(shape[0], len(self.columns["bits"]))
            vi = self.columns["video_index"][: self._n]
            if self._n and (vi.min() < 0 or vi.max() >= len(self.videos)):
                raise FormatError(f"{self.path}: '/samples/video_index' refers to videos outside '/videos' ({len(self.videos)} rows)")
        except Exception:
            self._f.close()
            raise

    def __len__(self) -> int:
        return self._n

    def sample(self, i: int) -> dict[str, Any]:
        """Sample ``i``: image (S,S,3) uint8 RGB, mask (S,S) uint8, bits (4,), theta, present, video_index, frame, category.

        Raises
        ------
        FormatError
            The sample's image or mask cannot be read (a damaged file), naming the file and the sample.
        """
        try:
            image, mask = self._f["samples/image"][i], self._f["samples/mask"][i]
        except OSError as exc:  # a chunk with a bad checksum or that does not decompress
            raise FormatError(f"{self.path}: sample {i} cannot be read ({exc}): truncated or corrupt HDF5 file; "
                              "re-run msx build-masks") from None
        return {"image": image, "mask": mask, **{k: v[i] for k, v in self.columns.items()}}

    @property
    def categories(self) -> np.ndarray:
        """(N,) str: category of each sample."""
        return np.asarray([c.decode() for c in self.columns["category"][: self._n]])

    @property
    def video_index(self) -> np.ndarray:
        return self.columns["video_index"][: self._n]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "DatasetReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
