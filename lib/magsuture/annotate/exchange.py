"""Needle labels made elsewhere, in and out: a keypoint CSV and a keypoint JSON.

CSV (``--import FILE.csv``, ``--export-csv``)
    A header row, then one row per labelled frame::

        frame,tail_u,tail_v,tip_u,tip_v[,tip_visible,tail_visible]
        0,101.5,80.25,160.0,92.0,1,1
        1,,,,,            <- empty (or NaN) coordinates: needle not visible

    ``frame`` is the decode-order index from 0; coordinates are original-frame
    pixels ``(u, v)`` (column, row; v down). ``tip_visible``/``tail_visible``
    take 1/0, true/false or yes/no and default to 1 when empty or absent. Other
    columns are refused (so a typo cannot pass silently).

JSON (``--import FILE.json``, ``export_keypoints_json``)
    The frame/coordinates layout of browser keypoint annotators. Accepted:

    * a list of records ``{"frame": i, "coords": POINTS}`` (``"keypoints"`` or
      ``"points"`` instead of ``"coords"``), optionally with ``"tip_visible"``,
      ``"tail_visible"`` (booleans) and ``"present": false``;
    * an object ``{"frames": [records...]}`` (or ``"annotations"``/``"labels"``),
      which may also carry ``"category": "A".."D"``;
    * an object mapping frame indices to POINTS or records, ``{"12": POINTS}``.

    POINTS is, with the TAIL first and the TIP second (the order a person clicks):
    ``[[tail_u, tail_v], [tip_u, tip_v]]``; ``{"tail": [u, v], "tip": [u, v]}``;
    a flat ``[tail_u, tail_v, tip_u, tip_v]``; or COCO-style
    ``[tail_u, tail_v, vis, tip_u, tip_v, vis]`` with vis 0 = not labelled,
    1 = labelled but hidden, 2 = visible. ``null``, ``[]`` or NaN coordinates mean
    "needle not visible".

Imported rows become keyframes with origin ``imported``; frames the file does
not mention stay unlabelled (or are interpolated when asked).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import atomic_path
from magsuture.formats.labels import CATEGORIES, ORIGIN, VideoLabels

__all__ = [
    "CSV_COLUMNS",
    "CSV_OPTIONAL_COLUMNS",
    "KeypointRow",
    "read_keypoints_csv",
    "read_keypoints_json",
    "read_keypoints",
    "apply_keypoints",
    "write_keypoints_csv",
    "write_keypoints_json",
    "is_keypoint_file",
]

CSV_COLUMNS = ("frame", "tail_u", "tail_v", "tip_u", "tip_v")
CSV_OPTIONAL_COLUMNS = ("tip_visible", "tail_visible")
_TRUE = {"1", "true", "yes", "y", "t"}
_FALSE = {"0", "false", "no", "n", "f"}


@dataclass(frozen=True)
class KeypointRow:
    """One imported frame: both ends, or None for "needle not visible"."""

    frame: int
    tail_px: tuple[float, float] | None
    tip_px: tuple[float, float] | None
    tip_visible: bool = True
    tail_visible: bool = True

    @property
    def present(self) -> bool:
        return self.tail_px is not None


def _cell_float(path, where: str, column: str, text: str) -> float:
    text = text.strip()
    if text == "" or text.lower() in ("nan", "none", "null"):
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise FormatError(f"{path}: {where}: '{column}' is '{text}'; expected a number of pixels or empty") from None


def _cell_bool(path, where: str, column: str, text: str | None) -> bool:
    if text is None or text.strip() == "":
        return True
    t = text.strip().lower()
    if t in _TRUE:
        return True
    if t in _FALSE:
        return False
    try:
        return float(t) != 0.0
    except ValueError:
        raise FormatError(f"{path}: {where}: '{column}' is '{text}'; expected 1/0, true/false or yes/no") from None


def _frame_index(path, where: str, value: Any) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise FormatError(f"{path}: {where}: frame is {value!r}; expected an integer >= 0") from None
    if not math.isfinite(f) or f != int(f) or f < 0:
        raise FormatError(f"{path}: {where}: frame is {value!r}; expected an integer >= 0")
    return int(f)


def _make_row(path, where: str, frame: int, tail: Sequence[float], tip: Sequence[float], tip_visible: bool, tail_visible: bool) -> KeypointRow:
    values = [float(tail[0]), float(tail[1]), float(tip[0]), float(tip[1])]
    finite = [math.isfinite(v) for v in values]
    if not any(finite):
        return KeypointRow(frame, None, None, False, False)
    if not all(finite):
        raise FormatError(
            f"{path}: {where}: only some of tail_u, tail_v, tip_u, tip_v are given ({values}); "
            "give all four, or none for 'needle not visible'"
        )
    return KeypointRow(frame, (values[0], values[1]), (values[2], values[3]), bool(tip_visible), bool(tail_visible))


def _check_unique(path, rows: list[KeypointRow]) -> list[KeypointRow]:
    seen: set[int] = set()
    for r in rows:
        if r.frame in seen:
            raise FormatError(f"{path}: frame {r.frame} appears more than once; expected one row per frame")
        seen.add(r.frame)
    return sorted(rows, key=lambda r: r.frame)


def read_keypoints_csv(path: os.PathLike | str) -> list[KeypointRow]:
    """Read the keypoint CSV (layout in the module docstring), sorted by frame; a file that is no text is refused."""
    try:
        return _read_keypoints_csv(path)
    except UnicodeDecodeError:
        raise FormatError(f"{path}: not a text file (not UTF-8); expected a keypoint CSV") from None


def _read_keypoints_csv(path: os.PathLike | str) -> list[KeypointRow]:
    """Read the keypoint CSV (layout in the module docstring), sorted by frame.

    Raises
    ------
    FormatError
        Missing or unknown columns, non-numeric cells, partial coordinates,
        duplicate frames.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a keypoint CSV")
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in (reader.fieldnames or [])]
        reader.fieldnames = header
        missing = [c for c in CSV_COLUMNS if c not in header]
        if missing:
            raise FormatError(f"{path}: missing column(s) {', '.join(missing)}; found {', '.join(header) or 'no header'}; "
                              f"expected {','.join(CSV_COLUMNS)}[,{','.join(CSV_OPTIONAL_COLUMNS)}]")
        unknown = [c for c in header if c not in CSV_COLUMNS + CSV_OPTIONAL_COLUMNS]
        if unknown:
            raise FormatError(f"{path}: unknown column(s) {', '.join(unknown)}; allowed: {', '.join(CSV_COLUMNS + CSV_OPTIONAL_COLUMNS)}")
        rows = []
        for line_no, rec in enumerate(reader, start=2):
            if all((v or "").strip() == "" for v in rec.values()):
                continue
            where = f"line {line_no}"
            frame = _frame_index(path, where, (rec.get("frame") or "").strip())
            where = f"line {line_no} (frame {frame})"
            tail = [_cell_float(path, where, c, rec.get(c) or "") for c in ("tail_u", "tail_v")]
            tip = [_cell_float(path, where, c, rec.get(c) or "") for c in ("tip_u", "tip_v")]
            rows.append(_make_row(path, where, frame, tail, tip,
                                  _cell_bool(path, where, "tip_visible", rec.get("tip_visible")),
                                  _cell_bool(path, where, "tail_visible", rec.get("tail_visible"))))
    return _check_unique(path, rows)


def _json_number(path, where: str, v: Any) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise FormatError(f"{path}: {where}: coordinate {v!r} is not a number")
    try:
        return float(v)
    except ValueError:
        raise FormatError(f"{path}: {where}: coordinate {v!r} is not a number") from None


def _json_point(path, where: str, p: Any) -> list[float]:
    if p is None or (isinstance(p, (list, tuple)) and len(p) == 0):
        return [math.nan, math.nan]
    if isinstance(p, dict):
        p = [p.get("u", p.get("x")), p.get("v", p.get("y"))]
    if not isinstance(p, (list, tuple)) or len(p) < 2:
        raise FormatError(f"{path}: {where}: point {p!r}; expected [u, v]")
    return [_json_number(path, where, p[0]), _json_number(path, where, p[1])]


def _json_points(path, where: str, pts: Any) -> tuple[list[float], list[float], bool | None, bool | None]:
    """Tail, tip and, from COCO visibility flags, tail/tip visibility (None when not given)."""
    nan2 = [math.nan, math.nan]
    if pts is None or (isinstance(pts, (list, tuple)) and len(pts) == 0):
        return nan2, nan2, None, None
    if isinstance(pts, dict):
        unknown = set(pts) - {"tail", "tip"}
        if unknown or not pts:
            raise FormatError(f"{path}: {where}: points object has keys {sorted(pts)}; expected 'tail' and 'tip'")
        return _json_point(path, where, pts.get("tail")), _json_point(path, where, pts.get("tip")), None, None
    if not isinstance(pts, (list, tuple)):
        raise FormatError(f"{path}: {where}: coordinates {pts!r}; expected [[tail_u, tail_v], [tip_u, tip_v]]")
    if all(isinstance(p, (list, tuple, dict)) or p is None for p in pts):
        if len(pts) != 2:
            raise FormatError(f"{path}: {where}: {len(pts)} points; expected 2 (tail first, then tip)")
        return _json_point(path, where, pts[0]), _json_point(path, where, pts[1]), None, None
    flat = [_json_number(path, where, v) for v in pts]
    if len(flat) == 4:
        return flat[0:2], flat[2:4], None, None
    if len(flat) == 6:
        tail, tip = flat[0:2], flat[3:5]
        tail_flag, tip_flag = flat[2], flat[5]
        if tail_flag == 0 and tip_flag == 0:
            return nan2, nan2, None, None
        if tail_flag == 0 or tip_flag == 0:
            raise FormatError(f"{path}: {where}: one end is marked 'not labelled' (vis 0); label both ends or neither")
        return tail, tip, tail_flag >= 2, tip_flag >= 2
    raise FormatError(f"{path}: {where}: {len(flat)} numbers; expected 4 (tail_u, tail_v, tip_u, tip_v) or 6 (COCO u, v, vis)")


def _json_record(path, where: str, frame: int, rec: Any) -> KeypointRow:
    if isinstance(rec, dict):
        keys = [k for k in ("coords", "keypoints", "points") if k in rec]
        if len(keys) > 1:
            raise FormatError(f"{path}: {where}: both {keys[0]!r} and {keys[1]!r}; give one")
        pts = rec.get(keys[0]) if keys else None
        tail, tip, tail_vis, tip_vis = _json_points(path, where, pts)
        if rec.get("present") is False:
            tail, tip = [math.nan] * 2, [math.nan] * 2
        tip_visible = bool(rec.get("tip_visible", True if tip_vis is None else tip_vis))
        tail_visible = bool(rec.get("tail_visible", True if tail_vis is None else tail_vis))
    else:
        tail, tip, tail_vis, tip_vis = _json_points(path, where, rec)
        tip_visible = True if tip_vis is None else tip_vis
        tail_visible = True if tail_vis is None else tail_vis
    return _make_row(path, where, frame, tail, tip, tip_visible, tail_visible)


def read_keypoints_json(path: os.PathLike | str) -> tuple[list[KeypointRow], str | None]:
    """Read keypoint JSON (layouts in the module docstring).

    Returns
    -------
    rows : list of KeypointRow
        Sorted by frame.
    category : str or None
        The file's ``"category"`` when it has one.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a keypoint JSON file")
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    category = None
    records: Iterable[tuple[int, Any]]
    if isinstance(data, dict):
        category = data.get("category")
        if category is not None and category not in CATEGORIES and category != "":
            raise FormatError(f"{path}: category is {category!r}; expected one of {', '.join(CATEGORIES)}")
        wrapper = [k for k in ("frames", "annotations", "labels") if k in data]
        if wrapper:
            data = data[wrapper[0]]
        else:
            meta = {"category", "video"}
            items = [(k, v) for k, v in data.items() if k not in meta]
            records = [(_frame_index(path, f"key {k!r}", k), v) for k, v in items]
            data = None
    if data is not None:
        if not isinstance(data, list):
            raise FormatError(f"{path}: holds a JSON {type(data).__name__}; expected a list of {{\"frame\": i, \"coords\": ...}} records")
        records = []
        for k, rec in enumerate(data):
            if not isinstance(rec, dict) or "frame" not in rec:
                raise FormatError(f"{path}: record {k} is {str(rec)[:60]!r}; expected an object with a 'frame' key")
            records.append((_frame_index(path, f"record {k}", rec["frame"]), rec))
    rows = [_json_record(path, f"frame {frame}", frame, rec) for frame, rec in records]
    return _check_unique(path, rows), (category or None)


def read_keypoints(path: os.PathLike | str) -> tuple[list[KeypointRow], str | None]:
    """Read a ``.csv`` or ``.json`` keypoint file by its suffix; returns rows and the file's category."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return read_keypoints_csv(path), None
    if suffix == ".json":
        return read_keypoints_json(path)
    raise InputError(f"{path}: unknown keypoint file suffix '{suffix}'; expected .csv or .json")


def apply_keypoints(labels: VideoLabels, rows: Sequence[KeypointRow], *, source: os.PathLike | str = "") -> int:
    """Write imported rows into ``labels`` as keyframes with origin ``imported``.

    Returns
    -------
    int
        Rows applied.

    Raises
    ------
    InputError
        A frame index outside the video.
    """
    w, h = labels.frame_size
    reach = (10.0 * w if w > 0 else 1e5, 10.0 * h if h > 0 else 1e5)  # as the annotator's page (session.COORDINATE_REACH)
    for r in rows:
        if not 0 <= r.frame < labels.n_frames:
            raise InputError(f"{source}: frame {r.frame} lies outside the video's {labels.n_frames} frames (0..{labels.n_frames - 1})")
        for name, p in (("tail", r.tail_px), ("tip", r.tip_px)):
            if p is not None and (abs(p[0]) > reach[0] or abs(p[1]) > reach[1]):
                raise InputError(f"{source}: frame {r.frame}: {name} ({p[0]:g}, {p[1]:g}) lies beyond 10 times the "
                                 f"{w}x{h} image; expected pixel coordinates of the video's frames")
    for r in rows:
        labels.set_frame(
            r.frame,
            tip_px=None if r.tip_px is None else np.asarray(r.tip_px),
            tail_px=None if r.tail_px is None else np.asarray(r.tail_px),
            tip_visible=r.tip_visible,
            tail_visible=r.tail_visible,
            origin="imported",
            keyframe=True,
        )
    return len(rows)


def _labelled_rows(labels: VideoLabels) -> Iterable[int]:
    return (int(i) for i in np.flatnonzero(labels.origin != ORIGIN["unlabelled"]))


def write_keypoints_csv(path: os.PathLike | str, labels: VideoLabels) -> Path:
    """Write every labelled frame of ``labels`` as the keypoint CSV, atomically.

    Coordinates are written with ``repr`` so that reading the file back gives
    the same floats; frames without the needle have empty coordinates.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS + CSV_OPTIONAL_COLUMNS)
            for i in _labelled_rows(labels):
                if labels.present[i]:
                    tail, tip = labels.tail_px[i], labels.tip_px[i]
                    w.writerow([i, repr(float(tail[0])), repr(float(tail[1])), repr(float(tip[0])), repr(float(tip[1])),
                                int(labels.tip_visible[i]), int(labels.tail_visible[i])])
                else:
                    w.writerow([i, "", "", "", "", "", ""])
    return Path(path)


def write_keypoints_json(path: os.PathLike | str, labels: VideoLabels) -> Path:
    """Write every labelled frame as ``{"video", "category", "frames": [{"frame", "coords", ...}]}``, atomically."""
    frames = []
    for i in _labelled_rows(labels):
        if labels.present[i]:
            coords = [[float(labels.tail_px[i, 0]), float(labels.tail_px[i, 1])], [float(labels.tip_px[i, 0]), float(labels.tip_px[i, 1])]]
            frames.append({"frame": i, "coords": coords, "tip_visible": bool(labels.tip_visible[i]), "tail_visible": bool(labels.tail_visible[i])})
        else:
            frames.append({"frame": i, "coords": None})
    body = {"video": labels.video, "category": labels.category or None, "frames": frames}
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(body, indent=1) + "\n", encoding="utf-8")
    return Path(path)


def is_keypoint_file(path: os.PathLike | str) -> bool:
    """Whether ``path`` holds what :func:`write_keypoints_csv` or :func:`write_keypoints_json` writes.

    Used to let an export replace an earlier export (these files carry no
    ``msx_format`` stamp) and nothing else.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".csv":
            with open(path, newline="", encoding="utf-8-sig") as f:
                header = [h.strip() for h in next(csv.reader(f), [])]
            return tuple(header[: len(CSV_COLUMNS)]) == CSV_COLUMNS and all(
                h in CSV_COLUMNS + CSV_OPTIONAL_COLUMNS for h in header)
        if path.suffix.lower() == ".json":
            if path.stat().st_size > 2**30:
                return False
            data = json.loads(path.read_text(encoding="utf-8-sig"))
            return isinstance(data, dict) and isinstance(data.get("frames"), list) and "video" in data
    except (OSError, ValueError, UnicodeDecodeError, csv.Error):
        return False
    return False
