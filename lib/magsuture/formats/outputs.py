"""The overwrite policy: what an msx output may replace (docs/formats.md, "Outputs and overwriting").

1. An output is never the same file as one of the command's inputs (compared by
   inode where both exist, else by resolved path), so ``--out v.mp4`` cannot
   replace the video it reads, nor a link to it.
2. An existing output is replaced only when it holds the same kind of file: a
   ``poses`` file over a ``poses`` file (a rerun), a video over a video. A file of
   another msx kind (labels, path, dataset ...) or one msx did not write is
   never replaced; the error names what it holds.
3. Outputs written at once go to a temporary file beside the destination and are
   renamed over it when complete (:func:`magsuture.formats.common.atomic_path`);
   streamed outputs (poses.h5, servo.h5, recorded video) keep every row written.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from magsuture.errors import InputError

__all__ = ["VIDEO_SUFFIXES", "file_kind", "check_output", "same_file"]

VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm"}
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def file_kind(path: os.PathLike | str) -> str | None:
    """What an existing file holds: its msx kind (``poses``, ``labels`` ...), ``video``, ``image``, or None.

    None means a file msx did not write (or cannot tell): a CSV, a text file, an
    HDF5 or YAML file without an ``msx_format`` stamp, an unreadable file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return "video"
    if suffix in _IMAGE_SUFFIXES:
        return "image"
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return None
    if head == _HDF5_SIGNATURE:
        return _h5_kind(path)
    if suffix in {".yaml", ".yml"}:
        return _yaml_kind(path)
    return None


def _h5_kind(path: Path) -> str | None:
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            kind = f.attrs.get("msx_format")
    except (OSError, ValueError):
        return None
    if isinstance(kind, bytes):
        kind = kind.decode(errors="replace")
    return str(kind) if kind is not None else None


def _yaml_kind(path: Path) -> str | None:
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    kind = data.get("msx_format") if isinstance(data, dict) else None
    return str(kind) if kind is not None else None


def same_file(a: os.PathLike | str, b: os.PathLike | str) -> bool:
    """Whether ``a`` and ``b`` name one file: the same inode (links included) or the same resolved path."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def check_output(
    path: os.PathLike | str,
    kind: str,
    inputs: Iterable[os.PathLike | str | None] = (),
    *,
    option: str = "--out",
) -> Path:
    """Refuse an output that would destroy an input or a file of another kind; return it as a Path.

    Parameters
    ----------
    path : path-like
        The output the command is about to write.
    kind : str
        What it will hold: an msx kind (``poses``, ``labels``, ``dataset`` ...), ``video`` or ``image``.
    inputs : iterable of path-like or None
        Every file the command reads (None entries are skipped).
    option : str
        The option that named ``path``, for the message.

    Raises
    ------
    InputError
        Naming the option, the file and what it holds.
    """
    path = Path(path)
    for inp in inputs:
        if inp is not None and same_file(path, inp):
            raise InputError(f"{option} {path}: is also an input of this command ({inp}); choose another output")
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder; expected a file name")
    if not path.exists():
        return path
    found = file_kind(path)
    if found != kind:
        holds = f"a '{found}' file" if found else "a file msx did not write"
        raise InputError(f"{option} {path}: exists and holds {holds}; msx replaces only a '{kind}' file there "
                         "(choose another name, or remove it first)")
    return path
