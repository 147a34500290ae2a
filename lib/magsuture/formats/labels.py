"""``labels.h5``: per-frame needle labels of one video (``msx annotate`` and ``msx simulate``).

Layout (kind ``labels``, version 1)::

    /                 attrs: stamp, video, category ('A'-'D' or ''), fps, n_frames,
                             frame_width, frame_height, source ('annotate'|'simulate'|'import'),
                             needle_length_mm, needle_diameter_mm,
                             video_fingerprint (:func:`video_fingerprint`; '' = not recorded)
    /dish             attrs: center_px (2,), radius_px, diameter_mm, quality (or 'none'),
                             method ('simulated' = exact; absent in older files)
    /frames/frame        (N,)   int64   frame index in decode order, 0..N-1
    /frames/present      (N,)   bool    the needle is in the frame (labelled visible somewhere)
    /frames/center_px    (N,2)  float64 centre of the FULL needle, original frame pixels (NaN if absent)
    /frames/theta        (N,)   float64 heading tail->tip, dish frame, radians (NaN if absent)
    /frames/tip_px       (N,2)  float64 tip, pixels (NaN if absent)
    /frames/tail_px      (N,2)  float64 tail, pixels (NaN if absent)
    /frames/tip_visible  (N,)   bool
    /frames/tail_visible (N,)   bool
    /frames/keyframe     (N,)   bool    set by a person (annotate) or exact (simulate)
    /frames/origin       (N,)   int8    ORIGIN codes: how the row was made
    /tissue/vertices_px  (V,2)  float64 polygon vertices, all polygons concatenated
    /tissue/offsets      (P+1,) int64   polygon p is vertices_px[offsets[p]:offsets[p+1]]
    /tissue/first_frame  (P,)   int64   first frame the polygon applies to
    /tissue/last_frame   (P,)   int64   last frame (inclusive)

Frames with ``origin == UNLABELLED`` carry no information yet. Files written
before ``video_fingerprint`` and the dish's ``method`` existed stay readable: the
fingerprint reads as '' and the method as 'simulated' for ``source = 'simulate'``,
else 'manual'.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import h5py
import numpy as np

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import atomic_path
from magsuture.formats.h5common import open_h5, read_attrs, read_checked, write_stamp
from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration

__all__ = [
    "refuse_replacing_work",
    "KIND",
    "VERSION",
    "CATEGORIES",
    "ORIGIN",
    "TissuePolygon",
    "VideoLabels",
    "write_labels",
    "read_labels",
    "video_fingerprint",
    "EXACT_DISH_METHOD",
]

KIND = "labels"
VERSION = 1
CATEGORIES = ("A", "B", "C", "D")
"""Paper Sec. V-B: A no/low blood, no tissue; B heavy blood; C tissue; D heavy blood with tissue."""

ORIGIN = {"unlabelled": 0, "manual": 1, "interpolated": 2, "model": 3, "simulated": 4, "imported": 5}
"""How a label row was made."""
EXACT_DISH_METHOD = "simulated"
"""The dish ``method`` of a calibration known exactly (msx simulate drew the dish), never replaced by an estimate."""
_FINGERPRINT_CHUNK = 2**20


def refuse_replacing_work(path: os.PathLike | str, option: str) -> None:
    """Refuse to write simulated labels over a labels file that holds anything but simulated labels.

    A person's labels (``annotate``) and imported ones are work a simulation cannot give back;
    only an earlier simulation's exact labels (``source = 'simulate'``) are replaced.

    Raises
    ------
    InputError
        Naming the option, the file and where its labels came from.
    """
    path = Path(path)
    if not path.is_file():
        return
    try:
        with h5py.File(path, "r", locking=False) as f:
            source = f.attrs.get("source", "")
    except OSError:
        return  # not readable as HDF5: check_output judges it
    if isinstance(source, bytes):
        source = source.decode(errors="replace")
    if source != "simulate":
        raise InputError(f"{option} {path}: holds labels from {source or 'an unknown source'}, not from a simulation; "
                         "a simulation replaces only simulated labels (choose another name, or move them first)")


def video_fingerprint(path: os.PathLike | str) -> str:
    """A cheap identity of a video file: SHA-256 of its size, first MiB and last MiB.

    Tells a labels file's own video from another one (a moved or renamed copy
    keeps it; a re-encoded or another video does not) without reading the
    whole file. Written as ``"sha256:" + 64 hex digits``.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        h.update(size.to_bytes(8, "little"))
        h.update(f.read(_FINGERPRINT_CHUNK))
        if size > _FINGERPRINT_CHUNK:
            f.seek(max(size - _FINGERPRINT_CHUNK, _FINGERPRINT_CHUNK))
            h.update(f.read(_FINGERPRINT_CHUNK))
    return "sha256:" + h.hexdigest()


@dataclass(frozen=True)
class TissuePolygon:
    """A tissue region that hides the needle, in original frame pixels.

    Parameters
    ----------
    vertices_px : numpy.ndarray, shape (K, 2)
        Polygon vertices ``(u, v)``, K >= 3.
    first_frame, last_frame : int
        Inclusive frame range the polygon applies to.
    """

    vertices_px: np.ndarray
    first_frame: int = 0
    last_frame: int = 2**62

    def applies_to(self, frame: int) -> bool:
        return self.first_frame <= frame <= self.last_frame


@dataclass
class VideoLabels:
    """All labels of one video; arrays have one row per frame.

    Build an empty one with :meth:`empty`, fill rows, write with :func:`write_labels`.
    """

    video: str
    n_frames: int
    fps: float
    frame_size: tuple[int, int]
    category: str = ""
    dish: DishCalibration | None = None
    source: str = "annotate"
    present: np.ndarray = field(default=None)  # type: ignore[assignment]
    center_px: np.ndarray = field(default=None)  # type: ignore[assignment]
    theta: np.ndarray = field(default=None)  # type: ignore[assignment]
    tip_px: np.ndarray = field(default=None)  # type: ignore[assignment]
    tail_px: np.ndarray = field(default=None)  # type: ignore[assignment]
    tip_visible: np.ndarray = field(default=None)  # type: ignore[assignment]
    tail_visible: np.ndarray = field(default=None)  # type: ignore[assignment]
    keyframe: np.ndarray = field(default=None)  # type: ignore[assignment]
    origin: np.ndarray = field(default=None)  # type: ignore[assignment]
    tissue: list[TissuePolygon] = field(default_factory=list)
    needle_length_mm: float = NEEDLE_LENGTH_MM
    needle_diameter_mm: float = NEEDLE_DIAMETER_MM
    video_fingerprint: str = ""

    def __post_init__(self) -> None:
        n = int(self.n_frames)
        defaults = {
            "present": np.zeros(n, bool),
            "center_px": np.full((n, 2), np.nan),
            "theta": np.full(n, np.nan),
            "tip_px": np.full((n, 2), np.nan),
            "tail_px": np.full((n, 2), np.nan),
            "tip_visible": np.zeros(n, bool),
            "tail_visible": np.zeros(n, bool),
            "keyframe": np.zeros(n, bool),
            "origin": np.zeros(n, np.int8),
        }
        for name, default in defaults.items():
            value = getattr(self, name)
            setattr(self, name, default if value is None else np.asarray(value, dtype=default.dtype).copy())

    @classmethod
    def empty(cls, video: str, n_frames: int, fps: float, frame_size: tuple[int, int], **kw) -> "VideoLabels":
        """Labels with every frame unlabelled."""
        return cls(video=video, n_frames=n_frames, fps=fps, frame_size=frame_size, **kw)

    def set_frame(
        self,
        i: int,
        *,
        tip_px: np.ndarray | None,
        tail_px: np.ndarray | None,
        tip_visible: bool = True,
        tail_visible: bool = True,
        origin: str = "manual",
        keyframe: bool = False,
    ) -> None:
        """Set frame ``i`` from its tip and tail (pixels); ``None`` marks the needle absent.

        The centre is the midpoint and the heading follows from the points, so the
        row is self-consistent by construction.
        """
        from magsuture.geometry import heading_from_points_px

        if tip_px is None or tail_px is None:
            self.clear_pose(i)
        else:
            tip = np.asarray(tip_px, float)
            tail = np.asarray(tail_px, float)
            self.present[i] = True
            self.tip_px[i] = tip
            self.tail_px[i] = tail
            self.center_px[i] = (tip + tail) / 2.0
            self.theta[i] = heading_from_points_px(tail, tip)
            self.tip_visible[i] = bool(tip_visible)
            self.tail_visible[i] = bool(tail_visible)
        self.origin[i] = ORIGIN[origin]
        self.keyframe[i] = bool(keyframe)

    def clear_pose(self, rows) -> None:
        """Mark ``rows`` (an index, slice or index array) as without a needle: NaN pose, ends hidden.

        ``origin`` and ``keyframe`` are left to the caller.
        """
        self.present[rows] = False
        self.center_px[rows] = np.nan
        self.theta[rows] = np.nan
        self.tip_px[rows] = np.nan
        self.tail_px[rows] = np.nan
        self.tip_visible[rows] = False
        self.tail_visible[rows] = False

    def tissue_at(self, frame: int) -> list[np.ndarray]:
        """Vertices (K, 2) of every tissue polygon that applies to ``frame``."""
        return [p.vertices_px for p in self.tissue if p.applies_to(frame)]

    @property
    def labelled(self) -> np.ndarray:
        """(N,) bool: rows that carry a label (not ``unlabelled``)."""
        return self.origin != ORIGIN["unlabelled"]

    def copy(self) -> "VideoLabels":
        return replace(self, tissue=list(self.tissue))


def write_labels(path: os.PathLike | str, labels: VideoLabels) -> Path:
    """Write ``labels`` atomically (temporary file, then rename)."""
    n = labels.n_frames
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_stamp(
                f,
                KIND,
                VERSION,
                {
                    "video": str(labels.video),
                    "category": labels.category,
                    "fps": float(labels.fps),
                    "n_frames": int(n),
                    "frame_width": int(labels.frame_size[0]),
                    "frame_height": int(labels.frame_size[1]),
                    "source": labels.source,
                    "needle_length_mm": float(labels.needle_length_mm),
                    "needle_diameter_mm": float(labels.needle_diameter_mm),
                    "video_fingerprint": str(labels.video_fingerprint or ""),
                },
            )
            dish = f.create_group("dish")
            if labels.dish is not None:
                dish.attrs["center_px"] = np.asarray(labels.dish.center_px)
                dish.attrs["radius_px"] = labels.dish.radius_px
                dish.attrs["diameter_mm"] = labels.dish.diameter_mm
                dish.attrs["quality"] = "none" if labels.dish.quality is None else labels.dish.quality
                dish.attrs["method"] = str(labels.dish.method)
            frames = f.create_group("frames")
            kw = {"compression": "gzip", "shuffle": True} if n else {}
            frames.create_dataset("frame", data=np.arange(n, dtype=np.int64), **kw)
            for name in ("present", "center_px", "theta", "tip_px", "tail_px", "tip_visible", "tail_visible", "keyframe", "origin"):
                ds = frames.create_dataset(name, data=getattr(labels, name), **kw)
                if name.endswith("_px"):
                    ds.attrs["unit"] = "px (u, v), original frame"
                elif name == "theta":
                    ds.attrs["unit"] = "rad, dish frame, tail->tip"
            tissue = f.create_group("tissue")
            verts = [np.asarray(p.vertices_px, float).reshape(-1, 2) for p in labels.tissue]
            offsets = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
            tissue.create_dataset("vertices_px", data=np.concatenate(verts) if verts else np.zeros((0, 2)))
            tissue.create_dataset("offsets", data=offsets)
            tissue.create_dataset("first_frame", data=np.asarray([p.first_frame for p in labels.tissue], np.int64))
            tissue.create_dataset("last_frame", data=np.asarray([min(p.last_frame, 2**62) for p in labels.tissue], np.int64))
    return Path(path)


def _dataset(f: h5py.File, path, name: str, shape_tail: tuple[int, ...], kind: str, n: int | None) -> np.ndarray:
    if name not in f:
        raise FormatError(f"{path}: missing dataset '/{name}'; re-create it with msx annotate or msx simulate")
    ds = f[name]
    if ds.shape[1:] != shape_tail or (n is not None and ds.shape[0] != n):
        want = (n if n is not None else "N", *shape_tail)
        raise FormatError(f"{path}: '/{name}' has shape {ds.shape}; expected {want}")
    if ds.dtype.kind not in kind:
        raise FormatError(f"{path}: '/{name}' has dtype {ds.dtype}; expected kind '{kind}'")
    return ds[()]


def read_labels(path: os.PathLike | str) -> VideoLabels:
    """Read and validate a labels file.

    Raises
    ------
    FormatError
        Wrong kind or version, missing datasets, wrong shapes or dtypes, an
        unknown category, or a present frame without finite coordinates.
    """
    with open_h5(path, KIND) as f:
        read_checked(f, path, KIND, (VERSION,))
        attrs = read_attrs(f)
        n = int(attrs.get("n_frames", -1))
        if n < 0:
            raise FormatError(f"{path}: root attribute 'n_frames' is missing")
        category = attrs.get("category") or ""
        if category not in ("", *CATEGORIES):
            raise FormatError(f"{path}: category is '{category}'; expected one of A, B, C, D (or empty)")
        rows = {
            "present": _dataset(f, path, "frames/present", (), "b", n),
            "center_px": _dataset(f, path, "frames/center_px", (2,), "f", n),
            "theta": _dataset(f, path, "frames/theta", (), "f", n),
            "tip_px": _dataset(f, path, "frames/tip_px", (2,), "f", n),
            "tail_px": _dataset(f, path, "frames/tail_px", (2,), "f", n),
            "tip_visible": _dataset(f, path, "frames/tip_visible", (), "b", n),
            "tail_visible": _dataset(f, path, "frames/tail_visible", (), "b", n),
            "keyframe": _dataset(f, path, "frames/keyframe", (), "b", n),
            "origin": _dataset(f, path, "frames/origin", (), "iu", n),
        }
        bad = rows["present"] & ~(
            np.isfinite(rows["center_px"]).all(1)
            & np.isfinite(rows["theta"])
            & np.isfinite(rows["tip_px"]).all(1)
            & np.isfinite(rows["tail_px"]).all(1)
        )
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise FormatError(f"{path}: frame {i} is marked present but has NaN coordinates")
        source = str(attrs.get("source", ""))
        dish = None
        if "dish" in f and "center_px" in f["dish"].attrs:
            d = read_attrs(f["dish"])
            dish = DishCalibration(
                center_px=tuple(np.asarray(d["center_px"], float)),
                radius_px=float(d["radius_px"]),
                diameter_mm=float(d.get("diameter_mm", 85.0)),
                image_size=(int(attrs.get("frame_width", 0)), int(attrs.get("frame_height", 0))) if attrs.get("frame_width") else None,
                quality=None if d.get("quality") is None else float(d["quality"]),
                method=str(d.get("method") or (EXACT_DISH_METHOD if source == "simulate" else "manual")),
            )
        tissue: list[TissuePolygon] = []
        if "tissue" in f:
            verts = _dataset(f, path, "tissue/vertices_px", (2,), "f", None)
            offsets = _dataset(f, path, "tissue/offsets", (), "iu", None)
            first = _dataset(f, path, "tissue/first_frame", (), "iu", len(offsets) - 1)
            last = _dataset(f, path, "tissue/last_frame", (), "iu", len(offsets) - 1)
            if len(offsets) < 1 or offsets[0] != 0 or offsets[-1] != len(verts) or np.any(np.diff(offsets) < 3):
                raise FormatError(f"{path}: '/tissue/offsets' do not partition the vertices into polygons of >= 3 points")
            for p in range(len(offsets) - 1):
                tissue.append(TissuePolygon(verts[offsets[p]:offsets[p + 1]].copy(), int(first[p]), int(last[p])))
    return VideoLabels(
        video=str(attrs.get("video", "")),
        n_frames=n,
        fps=float(attrs.get("fps", 0.0)),
        frame_size=(int(attrs.get("frame_width", 0)), int(attrs.get("frame_height", 0))),
        category=category,
        dish=dish,
        source=source,
        tissue=tissue,
        needle_length_mm=float(attrs.get("needle_length_mm", NEEDLE_LENGTH_MM)),
        needle_diameter_mm=float(attrs.get("needle_diameter_mm", NEEDLE_DIAMETER_MM)),
        video_fingerprint=str(attrs.get("video_fingerprint") or ""),
        **rows,
    )
