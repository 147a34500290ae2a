"""One person's annotation session on one labels file: every edit applied, interpolated and saved at once.

Rules the session keeps (:func:`magsuture.annotate.resume.open_session` makes one):

* A label a person makes (two clicks, a nudge, "not visible") is a keyframe with
  origin ``manual``; the frames between keyframes are re-interpolated after
  every edit (:mod:`magsuture.annotate.interpolate`).
* Every edit is written to the labels file before the call returns
  (:func:`magsuture.formats.labels.write_labels` is atomic); an edit that cannot
  be saved is not applied, so what the page shows is what is on disk.
* The labels file is locked for the session (:class:`LabelsLock`). Before each
  save the session checks that it still holds the lock and that nobody replaced
  the file since its last write; otherwise it refuses with :class:`ConflictError`
  rather than overwrite someone else's work.
* Opening a file writes nothing (:func:`~magsuture.annotate.resume.open_session`
  saves at once only a new file or a change asked for on the command line);
  the first edit saves the whole file, re-interpolated.
* Every frame index must be an integer inside the video, every coordinate
  finite and within :data:`COORDINATE_REACH` image sizes; anything else is an
  :class:`InputError` (400 from the server), and nothing is saved.
* Where the person is (the current frame) and the model's unsureness scores are
  kept in a small side file, ``LABELS.h5.session.json``, so a restart resumes
  where the person left off.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import InputError, MsxError
from magsuture.formats.labels import CATEGORIES, ORIGIN, TissuePolygon, VideoLabels, write_labels
from magsuture.annotate.interpolate import interpolate_keyframes, label_lengths_px, needle_length_px, snap_to_length
from magsuture.annotate.lock import LabelsLock
from magsuture.annotate.refine import UnsureConfig, review_order
from magsuture.annotate.sidecar import sidecar_path_for, write_sidecar

__all__ = ["ConflictError", "AnnotationSession", "ROW_FIELDS", "WHOLE_VIDEO", "COORDINATE_REACH", "as_integer", "as_flag"]

log = logging.getLogger(__name__)

ROW_FIELDS = ("present", "tail_u", "tail_v", "tip_u", "tip_v", "tip_visible", "tail_visible", "keyframe", "origin")
"""Order of the values in a row as :meth:`AnnotationSession.row` gives it (NaN as None)."""
WHOLE_VIDEO = 2**62
"""``last_frame`` of a tissue polygon that applies to the end of the video."""
_ARRAYS = ("present", "center_px", "theta", "tip_px", "tail_px", "tip_visible", "tail_visible", "keyframe", "origin")


class ConflictError(MsxError):
    """The labels file changed under the session (lock broken, file replaced); nothing was saved."""


def _file_signature(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def _changed_rows(a: VideoLabels, b: VideoLabels) -> np.ndarray:
    changed = np.zeros(b.n_frames, bool)
    if a.n_frames != b.n_frames:
        return ~changed
    for name in _ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        eq = (x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else x == y
        changed |= ~(eq.all(axis=1) if eq.ndim > 1 else eq)
    return changed


COORDINATE_REACH = 10.0
"""Pixel coordinates are accepted within this many image sizes of the origin (|u| <= 10 * width, |v| <= 10 * height).

Ends may lie outside the image (a needle half out of view), but not arbitrarily
far: a coordinate like 1e308 is a mistake, and would overflow every later sum.
"""


def as_integer(name: str, value: Any) -> int:
    """``value`` as an int when it is a whole number (an int, or a float like 3.0); else InputError.

    Strings, booleans and fractions are refused: a request's frame ``1.5`` or
    ``"2"`` is a broken client, not a frame.
    """
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} is {value!r}; expected an integer")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    raise InputError(f"{name} is {value!r}; expected an integer")


def as_flag(name: str, value: Any) -> bool:
    """``value`` as a bool when it is one (true/false, or 0/1); else InputError."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)) and value in (0, 1):
        return bool(value)
    raise InputError(f"{name} is {value!r}; expected true or false")


def _reach(frame_size: tuple[int, int]) -> np.ndarray:
    w, h = (int(x) for x in frame_size)
    return COORDINATE_REACH * np.array([w if w > 0 else 10_000, h if h > 0 else 10_000], float)


def _check_point(name: str, value: Any, frame_size: tuple[int, int]) -> np.ndarray:
    try:
        p = np.asarray(value, float).reshape(2)
    except (TypeError, ValueError):
        raise InputError(f"{name} is {value!r}; expected [u, v] in pixels") from None
    if not np.isfinite(p).all():
        raise InputError(f"{name} is {value!r}; expected finite pixel coordinates")
    reach = _reach(frame_size)
    if (np.abs(p) > reach).any():
        raise InputError(f"{name} is {p.tolist()}; expected a point within {COORDINATE_REACH:g} times the image "
                         f"({frame_size[0]}x{frame_size[1]} px) of its corner, |u| <= {reach[0]:g}, |v| <= {reach[1]:g}")
    return p


class AnnotationSession:
    """Labels of one video being edited, saved after every change.

    Build one with :func:`magsuture.annotate.resume.open_session`. Every editing method is thread-safe,
    returns the indices of the rows whose values changed (the edited frame and
    the interpolated frames around it) and raises :class:`InputError` for a bad
    request or :class:`ConflictError` when the file may not be written.

    Parameters
    ----------
    labels : VideoLabels
    path : path-like
        The labels file.
    lock : LabelsLock or None
        The held lock (None only in tests of the session without a file guard).
    unsure : numpy.ndarray, shape (N,), optional
        Unsureness of the model's rows (see :mod:`magsuture.annotate.refine`).
    current_frame : int
        The frame the person is at.
    undo_depth : int
        Edits that can be undone.
    """

    def __init__(
        self,
        labels: VideoLabels,
        path: os.PathLike | str,
        *,
        lock: LabelsLock | None = None,
        unsure: np.ndarray | None = None,
        current_frame: int = 0,
        undo_depth: int = 200,
        unsure_config: UnsureConfig = UnsureConfig(),
    ) -> None:
        self.labels = labels
        # The resolved file: a save through a symbolic link must replace its target, not the link.
        self.path = Path(os.path.realpath(path))
        self.sidecar_path = sidecar_path_for(self.path)
        self.lock = lock
        self.unsure = None if unsure is None else np.asarray(unsure, float).copy()
        self.unsure_config = unsure_config
        self.current_frame = int(np.clip(current_frame, 0, max(labels.n_frames - 1, 0)))
        self.undo_depth = int(undo_depth)
        self.version = 0
        self._undo: list[VideoLabels] = []
        self._redo: list[VideoLabels] = []
        self._signature: tuple[int, int, int] | None = _file_signature(self.path)
        self._opened_at = self.current_frame
        self._mutex = threading.RLock()

    @property
    def n_frames(self) -> int:
        return self.labels.n_frames

    @property
    def length_px(self) -> float | None:
        """Full needle length in pixels from the dish calibration, None without one."""
        return needle_length_px(self.labels.dish, self.labels.needle_length_mm)

    @property
    def snap_length_px(self) -> float | None:
        """Length the second click snaps to: the dish's, else the median of the manual keyframes'."""
        if self.length_px is not None:
            return self.length_px
        manual = self.labels.keyframe & self.labels.present
        if not manual.any():
            return None
        return float(np.median(label_lengths_px(self.labels)[manual]))

    def _frame(self, frame: Any) -> int:
        i = as_integer("frame", frame)
        if not 0 <= i < self.n_frames:
            raise InputError(f"frame {i} lies outside the video's {self.n_frames} frames (0..{self.n_frames - 1})")
        return i

    def _save(self, labels: VideoLabels) -> None:
        if self.lock is not None and not self.lock.owned():
            raise ConflictError(
                f"{self.path}: this annotator no longer holds the lock {self.lock.path} (someone broke it with "
                "--force-unlock); nothing was saved. Restart the annotator to see that annotator's work."
            )
        current = _file_signature(self.path)
        if self._signature is not None and current is not None and current != self._signature:
            raise ConflictError(
                f"{self.path}: the file was replaced by another program since this annotator last saved it; "
                "nothing was saved, so as not to overwrite it. Restart the annotator to load it."
            )
        write_labels(self.path, labels)
        self._signature = _file_signature(self.path)
        self.version += 1

    def _reinterpolate(self, labels: VideoLabels) -> None:
        interpolate_keyframes(labels, length_px=self.length_px)

    def _edit(self, frame: int | None, change: Callable[[VideoLabels], None]) -> list[int]:
        with self._mutex:
            new = self.labels.copy()
            change(new)
            self._reinterpolate(new)
            self._save(new)
            old, self.labels = self.labels, new
            self._undo.append(old)
            del self._undo[: -self.undo_depth]
            self._redo.clear()
            if frame is not None:
                self._set_current(frame)
            return [int(i) for i in np.flatnonzero(_changed_rows(old, new))]

    def label(
        self,
        frame: int,
        tail_px: Sequence[float],
        tip_px: Sequence[float],
        *,
        tip_visible: bool = True,
        tail_visible: bool = True,
        snap: bool = False,
    ) -> list[int]:
        """Label ``frame`` from its tail and tip (pixels) as a manual keyframe.

        ``snap`` puts the tip at the snapping length from the tail, in the
        clicked direction (:func:`snap_to_length`).
        """
        i = self._frame(frame)
        tail = _check_point("tail", tail_px, self.labels.frame_size)
        tip = _check_point("tip", tip_px, self.labels.frame_size)
        tip_visible, tail_visible = as_flag("tip_visible", tip_visible), as_flag("tail_visible", tail_visible)
        if snap:
            tip = snap_to_length(tail, tip, self.snap_length_px)
        if np.hypot(*(tip - tail)) < 1e-6:
            raise InputError(f"frame {i}: tail and tip are the same point {tail.tolist()}; click two different points")
        return self._edit(i, lambda L: L.set_frame(i, tip_px=tip, tail_px=tail, tip_visible=tip_visible,
                                                   tail_visible=tail_visible, origin="manual", keyframe=True))

    def mark_absent(self, frame: int) -> list[int]:
        """Mark ``frame`` as "needle not visible" (a manual keyframe)."""
        i = self._frame(frame)
        return self._edit(i, lambda L: L.set_frame(i, tip_px=None, tail_px=None, origin="manual", keyframe=True))

    def clear(self, frame: int) -> list[int]:
        """Remove the label of ``frame``; it becomes unlabelled (or interpolated, between keyframes)."""
        i = self._frame(frame)

        def change(L: VideoLabels) -> None:
            L.set_frame(i, tip_px=None, tail_px=None, origin="unlabelled", keyframe=False)

        return self._edit(i, change)

    def set_keyframe(self, frame: int, keyframe: bool) -> list[int]:
        """Accept a frame's label as a keyframe, or let interpolation redo it.

        Accepting turns an interpolated or model row into a manual keyframe.
        Releasing a keyframe hands the frame to interpolation, which needs a
        keyframe on each side; without them the request is refused (use
        :meth:`clear` to remove the label).
        """
        i = self._frame(frame)
        L = self.labels
        if keyframe:
            if L.origin[i] == ORIGIN["unlabelled"]:
                raise InputError(f"frame {i} has no label to make a keyframe of; click the tail and the tip first")

            def accept(M: VideoLabels) -> None:
                M.keyframe[i] = True
                M.origin[i] = ORIGIN["manual"]

            return self._edit(i, accept)
        if not L.keyframe[i]:
            return []
        anchors = np.flatnonzero(L.keyframe)
        if not (anchors.min() < i < anchors.max()):
            raise InputError(f"frame {i}: no keyframe on both sides to interpolate from; use clear to remove its label")

        def release(M: VideoLabels) -> None:
            M.keyframe[i] = False
            M.origin[i] = ORIGIN["interpolated"]

        return self._edit(i, release)

    def set_visibility(self, frame: int, *, tip_visible: bool | None = None, tail_visible: bool | None = None) -> list[int]:
        """Say whether the tip / tail of ``frame``'s needle is hidden by tissue; makes it a keyframe."""
        i = self._frame(frame)
        tip_visible = None if tip_visible is None else as_flag("tip_visible", tip_visible)
        tail_visible = None if tail_visible is None else as_flag("tail_visible", tail_visible)
        if not self.labels.present[i]:
            raise InputError(f"frame {i}: the needle is not labelled there; label it before setting tip/tail visibility")

        def change(L: VideoLabels) -> None:
            if tip_visible is not None:
                L.tip_visible[i] = bool(tip_visible)
            if tail_visible is not None:
                L.tail_visible[i] = bool(tail_visible)
            L.keyframe[i] = True
            L.origin[i] = ORIGIN["manual"]

        return self._edit(i, change)

    def set_category(self, category: str) -> list[int]:
        """Set the video's category (A-D, paper Sec. V-B; '' for none)."""
        category = (category or "").strip().upper()
        if category not in ("", *CATEGORIES):
            raise InputError(f"category is {category!r}; expected one of {', '.join(CATEGORIES)}")
        return self._edit(None, lambda L: setattr(L, "category", category))

    def _polygon(self, vertices: Any, first_frame: Any, last_frame: Any) -> TissuePolygon:
        try:
            v = np.asarray(vertices, float).reshape(-1, 2)
        except (TypeError, ValueError):
            raise InputError(f"tissue vertices {str(vertices)[:80]!r}; expected [[u, v], ...]") from None
        if len(v) < 3 or not np.isfinite(v).all():
            raise InputError(f"a tissue polygon needs at least 3 finite vertices; got {len(v)}")
        reach = _reach(self.labels.frame_size)
        if (np.abs(v) > reach).any():
            w, h = self.labels.frame_size
            raise InputError(f"a tissue vertex lies beyond {COORDINATE_REACH:g} times the image ({w}x{h} px): "
                             f"expected |u| <= {reach[0]:g}, |v| <= {reach[1]:g}")
        first = 0 if first_frame is None else self._frame(first_frame)
        if last_frame is None:
            last = WHOLE_VIDEO
        else:
            last = as_integer("last_frame", last_frame)
            last = WHOLE_VIDEO if last >= self.n_frames - 1 else self._frame(last)
        if last < first:
            raise InputError(f"tissue polygon ends (frame {last}) before it starts (frame {first})")
        return TissuePolygon(v, first, last)

    def _tissue_index(self, index: Any) -> int:
        k = as_integer("tissue polygon index", index)
        if not 0 <= k < len(self.labels.tissue):
            raise InputError(f"no tissue polygon {k}; there are {len(self.labels.tissue)}")
        return k

    def add_tissue(self, vertices: Any, *, first_frame: int | None = None, last_frame: int | None = None) -> int:
        """Add a tissue polygon (pixels) for frames ``first_frame..last_frame`` (default: the whole video).

        Returns
        -------
        int
            The new polygon's index.
        """
        poly = self._polygon(vertices, first_frame, last_frame)
        with self._mutex:
            self._edit(None, lambda L: L.tissue.append(poly))
            return len(self.labels.tissue) - 1

    def update_tissue(self, index: int, *, vertices: Any = None, first_frame: Any = None, last_frame: Any = "keep") -> None:
        """Change a polygon's vertices or frame range (``last_frame=None``: to the end of the video)."""
        with self._mutex:
            k = self._tissue_index(index)
            old = self.labels.tissue[k]
            poly = self._polygon(
                old.vertices_px if vertices is None else vertices,
                old.first_frame if first_frame is None else first_frame,
                old.last_frame if isinstance(last_frame, str) and last_frame == "keep" else last_frame,
            )
            self._edit(None, lambda L: L.tissue.__setitem__(k, poly))

    def delete_tissue(self, index: int) -> None:
        """Remove tissue polygon ``index``."""
        with self._mutex:
            k = self._tissue_index(index)
            self._edit(None, lambda L: L.tissue.pop(k))

    def split_tissue(self, index: int, frame: int) -> int:
        """End polygon ``index`` before ``frame`` and start a copy of it at ``frame`` (tissue that shifts).

        Returns
        -------
        int
            The index of the copy, whose vertices can then be moved.
        """
        with self._mutex:
            k = self._tissue_index(index)
            i = self._frame(frame)
            old = self.labels.tissue[k]
            if not (old.first_frame < i <= old.last_frame):
                raise InputError(f"frame {i} is not inside polygon {k}'s frames {old.first_frame}..{old.last_frame} (past its first)")
            head = TissuePolygon(old.vertices_px.copy(), old.first_frame, i - 1)
            tail = TissuePolygon(old.vertices_px.copy(), i, old.last_frame)

            def change(L: VideoLabels) -> None:
                L.tissue[k] = head
                L.tissue.insert(k + 1, tail)

            self._edit(i, change)
            return k + 1

    def _restore(self, source: list[VideoLabels], target: list[VideoLabels]) -> list[int]:
        with self._mutex:
            if not source:
                return []
            previous = source[-1]
            if previous.n_frames != self.n_frames:
                source.clear()
                return []
            self._save(previous)
            source.pop()
            old, self.labels = self.labels, previous
            target.append(old)
            return [int(i) for i in np.flatnonzero(_changed_rows(old, previous))]

    def undo(self) -> list[int]:
        """Undo the last edit (and save); returns the rows that changed back."""
        return self._restore(self._undo, self._redo)

    def redo(self) -> list[int]:
        """Redo the last undone edit (and save)."""
        return self._restore(self._redo, self._undo)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def _set_current(self, frame: int) -> None:
        self.current_frame = int(frame)
        self.write_sidecar()

    def set_current_frame(self, frame: int) -> None:
        """Remember where the person is (saved in the side file, not the labels)."""
        with self._mutex:
            self._set_current(self._frame(frame))

    def write_sidecar(self) -> None:
        """Write the side file (current frame, unsureness scores), atomically."""
        write_sidecar(self.sidecar_path, labels_name=self.path.name, n_frames=self.n_frames,
                      current_frame=self.current_frame, unsure=self.unsure)

    def save_now(self) -> None:
        """Interpolate, save the labels and the side file (after opening, or after changing ``labels`` directly)."""
        with self._mutex:
            self._reinterpolate(self.labels)
            self._save(self.labels)
            self.write_sidecar()

    @property
    def mutex(self) -> threading.RLock:
        """Held by every edit; hold it to read a consistent state from another thread."""
        return self._mutex

    def resize(self, n_frames: int) -> None:
        """Match the frame count found by decoding the whole video.

        Extra frames are added unlabelled. Frames past the end are dropped only
        when none of them carries a label; otherwise they are kept (and a
        warning logged) because nothing a person made is ever thrown away.
        """
        with self._mutex:
            n_old, n_new = self.n_frames, int(n_frames)
            if n_new == n_old or n_new <= 0:
                return
            if n_new < n_old and self.labels.labelled[n_new:].any():
                log.warning("%s: the video has %d frames but frames past %d carry labels; keeping all %d rows",
                            self.path, n_new, n_new - 1, n_old)
                return
            L = self.labels
            new = VideoLabels.empty(L.video, n_new, L.fps, L.frame_size, category=L.category, dish=L.dish, source=L.source,
                                    tissue=list(L.tissue), needle_length_mm=L.needle_length_mm,
                                    needle_diameter_mm=L.needle_diameter_mm, video_fingerprint=L.video_fingerprint)
            m = min(n_old, n_new)
            for name in _ARRAYS:
                getattr(new, name)[:m] = getattr(L, name)[:m]
            self._reinterpolate(new)
            self._save(new)
            self.labels = new
            self._undo.clear()
            self._redo.clear()
            if self.unsure is not None:
                u = np.full(n_new, np.nan)
                u[:m] = self.unsure[:m]
                self.unsure = u
            log.info("%s: frame count corrected from %d to %d after decoding the whole video", self.path, n_old, n_new)
            self._set_current(min(self.current_frame, n_new - 1))

    def row(self, i: int) -> list[Any]:
        """Frame ``i`` as the values named by :data:`ROW_FIELDS` (NaN as None)."""
        L = self.labels

        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return [bool(L.present[i]), num(L.tail_px[i, 0]), num(L.tail_px[i, 1]), num(L.tip_px[i, 0]), num(L.tip_px[i, 1]),
                bool(L.tip_visible[i]), bool(L.tail_visible[i]), bool(L.keyframe[i]), int(L.origin[i])]

    def rows(self, indices: Sequence[int] | None = None) -> dict[int, list[Any]] | list[list[Any]]:
        """Rows for ``indices`` as a dict, or every row as a list."""
        with self._mutex:
            if indices is None:
                return [self.row(i) for i in range(self.n_frames)]
            return {int(i): self.row(int(i)) for i in indices}

    def review_order(self) -> list[int]:
        """Frames in review order: the model's most unsure first when ``--init`` gave scores."""
        return review_order(self.n_frames, self.unsure)

    def tissue_json(self) -> list[dict[str, Any]]:
        """The tissue polygons as plain data (``last_frame`` None = to the end of the video)."""
        return [
            {"vertices": np.asarray(p.vertices_px).tolist(), "first_frame": int(p.first_frame),
             "last_frame": None if p.last_frame >= self.n_frames - 1 else int(p.last_frame)}
            for p in self.labels.tissue
        ]

    def summary(self) -> dict[str, int]:
        """Counts of rows by kind, for the page and for the command's closing line."""
        L = self.labels
        out = {name: int((L.origin == code).sum()) for name, code in ORIGIN.items()}
        out["keyframes"] = int(L.keyframe.sum())
        out["not_visible"] = int((L.labelled & ~L.present).sum())
        if self.unsure is not None:
            out["unsure"] = int((np.nan_to_num(self.unsure, nan=0.0) >= self.unsure_config.threshold).sum())
        return out

    def close(self) -> None:
        """Write the side file and release the lock (every edit is already saved).

        A session that saved nothing and did not move writes nothing: opening a
        file and closing it leaves it, and the folder, as they were.
        """
        with self._mutex:
            try:
                if self.version or self.current_frame != self._opened_at:
                    self.write_sidecar()
            finally:
                if self.lock is not None:
                    self.lock.release()
