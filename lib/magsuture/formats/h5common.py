"""HDF5 plumbing shared by every ``.h5`` file kind: stamps, checked reads, atomic and streaming writes.

Streams (poses, servo logs) are written in HDF5's single-writer/multiple-reader
(SWMR) mode: every table is created up front, rows are appended in chunks and
the file is flushed at least once a second. SWMR orders its metadata writes so
that a process killed at any instant leaves a file that opens (with
``swmr=True``, which :func:`open_h5` does for you) and holds every row flushed
before the kill. A run that ends normally, by Ctrl-C included, closes the file
and leaves an ordinary HDF5 file.
"""

from __future__ import annotations

import functools
import os
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import check_stamp, stamp

__all__ = [
    "open_h5",
    "open_swmr",
    "superblock_eof",
    "h5_truncation",
    "write_stamp",
    "read_attrs",
    "read_checked",
    "Field",
    "Table",
    "StreamWriter",
    "read_table",
    "compression_kwargs",
]


def compression_kwargs(shape_tail: tuple[int, ...] = (), chunk_rows: int = 256) -> dict[str, Any]:
    """Chunked, gzip-compressed dataset options for a table with rows of ``shape_tail``."""
    return {"chunks": (chunk_rows, *shape_tail), "compression": "gzip", "compression_opts": 4, "shuffle": True}


def open_h5(path: os.PathLike | str, kind: str) -> h5py.File:
    """Open an msx HDF5 file for reading, including one left by a killed stream writer.

    A file shorter than its superblock says (an interrupted copy or download) is
    refused before HDF5 sees it: opened in SWMR mode, which skips HDF5's own
    end-of-file check, its reads would retry a failing checksum with doubling
    sleeps, in C, for hours and deaf to Ctrl-C. Only a file whose "open for
    write" flag is set (a writer killed mid-stream) is retried in SWMR mode,
    and then with few metadata read attempts, so a corrupt one fails at once.

    Raises
    ------
    InputError
        When the file is missing, is not HDF5, or is truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a '{kind}' HDF5 file")
    _refuse_truncated(path)
    try:
        return h5py.File(path, "r")
    except OSError as first:
        message = str(first)
        if "truncated" in message:
            raise InputError(f"{path}: truncated or corrupt HDF5 file ({_sizes_of(message, path)})") from None
        if not _left_open_for_write(message):
            raise InputError(f"{path}: not a readable HDF5 file ({first}); expected a '{kind}' file") from None
        try:
            # A writer killed in SWMR mode leaves the "open for write" flag set;
            # SWMR readers are allowed past it and see every flushed row.
            return open_swmr(path)
        except OSError as second:
            raise InputError(f"{path}: truncated or corrupt HDF5 file ({second}); expected a '{kind}' file") from None


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# Metadata reads in SWMR mode retry a bad checksum (a writer may be mid-write) with doubling
# sleeps; a handful of attempts covers a live writer, and a dead file fails in microseconds.
SWMR_READ_ATTEMPTS = 8


def _sizes_of(message: str, path: Path) -> str:
    """'N bytes, expected M' from HDF5's "truncated file: ..., stored_eof = M" error (else its message)."""
    import re

    found = re.search(r"stored_eof = (\d+)", message)
    if not found:
        return message
    try:
        size = path.stat().st_size  # HDF5's own "eof" counts from the base address, after any user block
    except OSError:
        return message
    return f"{size} bytes, expected {found.group(1)}"


def _left_open_for_write(message: str) -> bool:
    """Whether HDF5's open error says the file's consistency flags are set (its writer never closed it)."""
    return "already open for write" in message or "consistency flags" in message


def superblock_eof(path: os.PathLike | str) -> int | None:
    """The end-of-file address recorded in an HDF5 file's superblock, or None (not HDF5, unknown version).

    HDF5 looks for its signature at byte 0, then 512, 1024, 2048 ... (after a user block).
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        offset = 0
        while offset + 8 <= size:
            f.seek(offset)
            head = f.read(64)
            if head[:8] == _HDF5_SIGNATURE:
                break
            offset = 512 if offset == 0 else 2 * offset
        else:
            return None
    version = head[8] if len(head) > 8 else None
    # Superblock layout (HDF5 file format spec, II.A): versions 0/1 keep the sizes at bytes 13/14
    # and the addresses from byte 24 (28 for version 1); versions 2/3 at 9/10 and from byte 12.
    if version in (0, 1):
        offsets_size, first = (head[13] if len(head) > 13 else 0), 24 + 4 * version
    elif version in (2, 3):
        offsets_size, first = (head[9] if len(head) > 9 else 0), 12
    else:
        return None
    fmt = {2: "<H", 4: "<I", 8: "<Q"}.get(offsets_size)
    at = first + 2 * offsets_size  # base address, then free-space (v0/1) or extension (v2/3), then end of file
    if fmt is None or len(head) < at + offsets_size:
        return None
    return int(struct.unpack_from(fmt, head, at)[0])


def h5_truncation(path: os.PathLike | str) -> tuple[int, int] | None:
    """``(size, expected)`` bytes when ``path`` is shorter than its superblock's end-of-file address, else None.

    None too for a file that cannot be read or holds no HDF5 superblock (the open reports those).
    """
    try:
        size, eof = Path(path).stat().st_size, superblock_eof(path)
    except OSError:
        return None
    return (size, eof) if eof is not None and size < eof else None


def _refuse_truncated(path: Path) -> None:
    """Refuse a file shorter than the end-of-file address its superblock records."""
    cut = h5_truncation(path)
    if cut is not None:
        raise InputError(f"{path}: truncated or corrupt HDF5 file ({cut[0]} bytes, expected {cut[1]})")


def open_swmr(path: os.PathLike | str, *, locking: bool | None = None) -> h5py.File:
    """Open ``path`` read-only in SWMR mode with few metadata read attempts (see :data:`SWMR_READ_ATTEMPTS`).

    SWMR mode skips HDF5's end-of-file check: call it on a file :func:`h5_truncation`
    passed (:func:`open_h5` does). ``locking`` False opens without HDF5's file lock.

    Raises
    ------
    OSError
        As h5py does.
    """
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_EARLIEST, h5py.h5f.LIBVER_LATEST)
    if locking is False:
        fapl.set_file_locking(False, True)
    setter = _metadata_read_attempts_setter()
    if setter is not None:
        setter(fapl.id, SWMR_READ_ATTEMPTS)
    fid = h5py.h5f.open(os.fsencode(str(path)), h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ, fapl=fapl)
    return h5py.File(fid)


@functools.lru_cache(maxsize=None)
def _metadata_read_attempts_setter():
    """``H5Pset_metadata_read_attempts`` of the HDF5 library h5py runs on, or None where it cannot be found.

    h5py does not wrap it; the library is already loaded in this process, so
    ctypes reaches the same copy (found in /proc/self/maps) and its property lists.
    """
    import ctypes
    import re

    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if re.search(r"/libhdf5(-[0-9a-f]+)?\.so", line)}
    except OSError:
        return None
    for lib_path in sorted(paths):
        try:
            fn = ctypes.CDLL(lib_path).H5Pset_metadata_read_attempts
        except (OSError, AttributeError):
            continue
        fn.argtypes, fn.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
        return fn
    return None


def write_stamp(f: h5py.File, kind: str, version: int, extra: Mapping[str, Any] | None = None) -> None:
    """Write the provenance stamp (and ``extra`` attributes) on the root of ``f``."""
    for key, value in {**stamp(kind, version), **(extra or {})}.items():
        f.attrs[key] = _attr_value(value)


def _attr_value(value: Any) -> Any:
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        arr = np.asarray(value)
        if arr.dtype.kind in "US":
            return np.asarray([str(v) for v in value], dtype=h5py.string_dtype())
        return arr
    return value


def read_attrs(obj: h5py.HLObject) -> dict[str, Any]:
    """Attributes as plain Python values (bytes decoded, arrays kept)."""
    out: dict[str, Any] = {}
    for key, value in obj.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        elif isinstance(value, np.ndarray) and value.dtype.kind == "O":
            value = [v.decode() if isinstance(v, bytes) else v for v in value]
        elif isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, str) and value == "none":
            value = None
        out[key] = value
    return out


def read_checked(f: h5py.File, path: os.PathLike | str, kind: str, supported: tuple[int, ...]) -> int:
    """Check the root stamp of an open file; return its format version."""
    return check_stamp(path, read_attrs(f), kind, supported)


@dataclass(frozen=True)
class Field:
    """One column of a table.

    Parameters
    ----------
    name : str
        Dataset name.
    dtype : str
        numpy dtype string (``"f8"``, ``"i8"``, ``"?"``, ``"S64"``...).
    shape : tuple of int
        Shape of one row's value (``()`` for scalars, ``(2,)`` for points).
    unit : str
        Unit or frame, stored as the dataset's ``unit`` attribute.
    doc : str
        One line stored as the dataset's ``doc`` attribute.
    """

    name: str
    dtype: str
    shape: tuple[int, ...] = ()
    unit: str = ""
    doc: str = ""
    chunk_rows: int | None = None
    """Rows per chunk; None takes the writer's default (use a few rows for images)."""

    def fill(self) -> Any:
        """The value of an absent entry: NaN for floats, -1 for ints, False, empty bytes."""
        kind = np.dtype(self.dtype).kind
        if kind == "f":
            return np.nan
        if kind in "iu":
            return -1
        if kind == "b":
            return False
        return b""


@dataclass(frozen=True)
class Table:
    """A group of equal-length columns, one row per frame or tick."""

    group: str
    fields: tuple[Field, ...]

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(name)


class StreamWriter:
    """Append rows to one or more tables of a new HDF5 file, crash-safely.

    Parameters
    ----------
    path : path-like
        File to create (an existing file is replaced, unless ``resume_rows``).
    kind, version : str, int
        The file kind and format version stamped on the root.
    tables : sequence of Table
        Every table the file will hold (SWMR forbids creating more later).
    attrs : mapping
        Root attributes (written before streaming starts; fixed afterwards).
    flush_interval_s : float
        Upper bound on the time between flushes to disk.
    resume_rows : mapping of group -> dict of arrays, optional
        Rows carried over from an earlier, interrupted file (see :func:`read_table`).
    """

    def __init__(
        self,
        path: os.PathLike | str,
        kind: str,
        version: int,
        tables: tuple[Table, ...] | list[Table],
        *,
        attrs: Mapping[str, Any] | None = None,
        flush_interval_s: float = 1.0,
        chunk_rows: int = 256,
        resume_rows: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tables = {t.group: t for t in tables}
        self.flush_interval_s = float(flush_interval_s)
        self._file = h5py.File(self.path, "w", libver="latest")
        write_stamp(self._file, kind, version, attrs)
        self._datasets: dict[str, dict[str, h5py.Dataset]] = {}
        self._buffers: dict[str, list[dict[str, Any]]] = {}
        self._rows: dict[str, int] = {}
        for table in tables:
            group = self._file.require_group(table.group)
            dsets = {}
            for fld in table.fields:
                ds = group.create_dataset(
                    fld.name,
                    shape=(0, *fld.shape),
                    maxshape=(None, *fld.shape),
                    dtype=np.dtype(fld.dtype),
                    **compression_kwargs(fld.shape, fld.chunk_rows or chunk_rows),
                )
                if fld.unit:
                    ds.attrs["unit"] = fld.unit
                if fld.doc:
                    ds.attrs["doc"] = fld.doc
                dsets[fld.name] = ds
            self._datasets[table.group] = dsets
            self._buffers[table.group] = []
            self._rows[table.group] = 0
        if resume_rows:
            for group, columns in resume_rows.items():
                self._write_columns(group, columns)
        self._file.swmr_mode = True
        self._file.flush()
        self._last_flush = time.monotonic()
        self._closed = False

    # -- appending ---------------------------------------------------------
    def append(self, group: str, row: Mapping[str, Any]) -> None:
        """Queue one row for ``group``; missing fields get their fill value.

        Raises
        ------
        KeyError
            For a field the table does not define (a programming error).
        """
        table = self.tables[group]
        unknown = set(row) - {f.name for f in table.fields}
        if unknown:
            raise KeyError(f"table '{group}' has no field(s) {sorted(unknown)}")
        # Rows wait in memory until the next flush: copy arrays so a caller's reused buffer cannot change them.
        self._buffers[group].append({k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in row.items()})
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def rows(self, group: str) -> int:
        """Rows written or queued so far in ``group``."""
        return self._rows[group] + len(self._buffers[group])

    def _write_columns(self, group: str, columns: Mapping[str, np.ndarray]) -> None:
        table = self.tables[group]
        n = len(next(iter(columns.values()))) if columns else 0
        if n == 0:
            return
        start = self._rows[group]
        for fld in table.fields:
            ds = self._datasets[group][fld.name]
            ds.resize((start + n, *fld.shape))
            if fld.name in columns:
                ds[start:start + n] = np.asarray(columns[fld.name], dtype=np.dtype(fld.dtype))
            else:
                ds[start:start + n] = np.full((n, *fld.shape), fld.fill(), dtype=np.dtype(fld.dtype))
        self._rows[group] = start + n

    def flush(self) -> None:
        """Write queued rows and flush the file to disk."""
        for group, buffer in self._buffers.items():
            if not buffer:
                continue
            table = self.tables[group]
            columns = {}
            for fld in table.fields:
                values = [r.get(fld.name) for r in buffer]
                columns[fld.name] = np.asarray(
                    [np.full(fld.shape, fld.fill()) if v is None else v for v in values],
                    dtype=np.dtype(fld.dtype),
                ).reshape(len(buffer), *fld.shape)
            self._write_columns(group, columns)
            buffer.clear()
        self._file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._file.close()
            self._closed = True

    def __enter__(self) -> "StreamWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_table(
    f: h5py.File, path: os.PathLike | str, table: Table, *, required: tuple[str, ...] | None = None
) -> dict[str, np.ndarray]:
    """Read a table's columns, checking dtype kind and row shape.

    A file left by a killed writer may hold columns of unequal length (the kill
    fell between two resizes); every column is cut to the shortest.

    Raises
    ------
    FormatError
        Naming the file, the dataset, what was found and what was expected.
    """
    if table.group not in f:
        raise FormatError(f"{path}: missing group '/{table.group}'")
    group = f[table.group]
    names = required if required is not None else tuple(fl.name for fl in table.fields)
    out: dict[str, np.ndarray] = {}
    for fld in table.fields:
        if fld.name not in group:
            if fld.name in names:
                raise FormatError(f"{path}: missing dataset '/{table.group}/{fld.name}'")
            continue
        ds = group[fld.name]
        if ds.shape[1:] != fld.shape:
            raise FormatError(
                f"{path}: '/{table.group}/{fld.name}' has rows of shape {ds.shape[1:]}; expected {fld.shape}"
            )
        want = np.dtype(fld.dtype).kind
        got = ds.dtype.kind
        compatible = want == got or (want in "iu" and got in "iu") or (want in "SO" and got in "SO")
        if not compatible:
            raise FormatError(
                f"{path}: '/{table.group}/{fld.name}' has dtype {ds.dtype}; expected {np.dtype(fld.dtype)}"
            )
        try:
            out[fld.name] = ds[()]
        except OSError as exc:  # a bad checksum, a chunk that does not decompress
            raise FormatError(f"{path}: '/{table.group}/{fld.name}' cannot be read ({exc}): truncated or corrupt HDF5 file") from None
    if out:
        n = min(len(v) for v in out.values())
        out = {k: v[:n] for k, v in out.items()}
    return out
