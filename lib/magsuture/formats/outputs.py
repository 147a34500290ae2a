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

__all__ = ["VIDEO_SUFFIXES", "file_kind", "check_output", "check_writable", "refuse_inputs", "same_file"]

VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm"}
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_video(head: bytes) -> bool:
    """An MP4/MOV, AVI, Matroska/WebM or MPEG container, by its first bytes."""
    return (head[4:8] == b"ftyp" or (head[:4] == b"RIFF" and head[8:12] == b"AVI ") or head[:4] == b"\x1a\x45\xdf\xa3"
            or head[:4] in (b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3"))


def _is_image(head: bytes) -> bool:
    """A PNG, JPEG, BMP or TIFF file, by its first bytes."""
    return (head[:8] == b"\x89PNG\r\n\x1a\n" or head[:3] == b"\xff\xd8\xff" or head[:2] == b"BM"
            or head[:4] in (b"II*\x00", b"MM\x00*"))


def file_kind(path: os.PathLike | str) -> str | None:
    """What an existing file holds: its msx kind (``poses``, ``labels`` ...), ``video``, ``image``, or None.

    Videos and images are told by their content, not their name: a text file called
    ``v.mp4`` is not a video to replace. None means a file msx did not write (or
    cannot tell): a CSV, a text file, an HDF5 or YAML file without an ``msx_format``
    stamp, an unreadable file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError:
        return None
    if suffix in VIDEO_SUFFIXES:
        return "video" if _is_video(head) else None
    if suffix in _IMAGE_SUFFIXES:
        return "image" if _is_image(head) else None
    if head[:8] == _HDF5_SIGNATURE:
        return _h5_kind(path)
    if suffix in {".yaml", ".yml"}:
        return _yaml_kind(path)
    if suffix == ".json":
        return _json_kind(path)
    return None


def _json_kind(path: Path) -> str | None:
    import json

    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    kind = body.get("msx_format") if isinstance(body, dict) else None
    return str(kind) if kind is not None else None


def _h5_kind(path: Path) -> str | None:
    from magsuture.formats.h5common import open_h5

    try:
        # open_h5 reads a killed stream writer's file too, and refuses a cut one without HDF5's retries.
        with open_h5(path, "any") as f:
            kind = f.attrs.get("msx_format")
    except (InputError, OSError, ValueError):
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


def refuse_inputs(path: os.PathLike | str, inputs: Iterable[os.PathLike | str | None], option: str = "--out", *,
                  what: str = "output") -> None:
    """Refuse an output (``what``: ``output`` or ``folder``) that is the same file as one of ``inputs`` (None skipped)."""
    for inp in inputs:
        if inp is not None and same_file(path, inp):
            raise InputError(f"{option} {path}: is also an input of this command ({inp}); choose another {what}")


def check_writable(path: os.PathLike | str, option: str = "--out", *, folder: bool = False) -> None:
    """Refuse, before any work, an output this process cannot write.

    The nearest existing folder at or above ``path`` (``path`` itself, when ``folder``
    and it exists) must be a folder in which a file can be made: a probe file is created
    and removed there, the one test that a read-only file system or a root shell (for
    which ``os.access`` says yes to everything) cannot fool. Missing folders below it
    are made when the output is written.

    Raises
    ------
    InputError
        Naming the option, the output and the folder.
    """
    import tempfile

    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: is a file; expected a folder")
    place = path if folder and path.is_dir() else path.absolute().parent
    while not place.exists() and place != place.parent:
        place = place.parent
    if not place.is_dir():
        raise InputError(f"{option} {path}: {place} is a file, not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=place, prefix=".msx-probe-"):
            pass
    except OSError as exc:
        raise InputError(f"{option} {path}: cannot write in {place} ({exc.strerror or exc})") from None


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
        Naming the option, the file and what it holds, or the folder it cannot be written in.
    """
    path = Path(path)
    refuse_inputs(path, inputs, option)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder; expected a file name")
    check_writable(path, option)
    if not path.exists():
        return path
    found = file_kind(path)
    if found != kind:
        holds = f"a '{found}' file" if found else "a file msx did not write"
        raise InputError(f"{option} {path}: exists and holds {holds}; msx replaces only a '{kind}' file there "
                         "(choose another name, or remove it first)")
    return path
