"""What every file kind shares: the stamp, version checks, atomic writes, YAML I/O.

Every file msx writes carries ``msx_format`` (its kind), ``msx_version`` (the
format version of that kind), ``msx_software_version`` and ``msx_command`` (the
command line that made it). Readers refuse an unknown kind or version with a
message naming what was found and what is supported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from magsuture import __version__
from magsuture.errors import ConfigError, FormatError, InputError

__all__ = [
    "STAMP_KEYS",
    "command_line",
    "fit_utf8",
    "stamp",
    "check_stamp",
    "atomic_path",
    "write_yaml",
    "read_yaml",
    "require_keys",
    "reject_unknown_keys",
    "as_float_array",
]

STAMP_KEYS = ("msx_format", "msx_version", "msx_software_version", "msx_command")


def fit_utf8(text: str, max_bytes: int) -> bytes:
    """``text`` as UTF-8 cut to at most ``max_bytes`` bytes without splitting a character."""
    raw = str(text).encode("utf-8")
    if len(raw) <= max_bytes:
        return raw
    return raw[:max_bytes].decode("utf-8", errors="ignore").encode("utf-8")


def command_line() -> str:
    """The command line of this process, for provenance."""
    args = [Path(sys.argv[0]).name if sys.argv else "python", *sys.argv[1:]]
    return " ".join(args)


def stamp(kind: str, version: int) -> dict[str, Any]:
    """The provenance keys for a new file of ``kind`` at format ``version``."""
    return {
        "msx_format": kind,
        "msx_version": int(version),
        "msx_software_version": __version__,
        "msx_command": command_line(),
    }


def check_stamp(path: os.PathLike | str, found: Mapping[str, Any], kind: str, supported: tuple[int, ...]) -> int:
    """Check a file's kind and version; return the version.

    Raises
    ------
    FormatError
        Naming the file, what it holds and what is supported.
    """
    fkind = found.get("msx_format")
    if isinstance(fkind, bytes):
        fkind = fkind.decode()
    if fkind is None:
        raise FormatError(
            f"{path}: not an msx file (no 'msx_format' key); expected a '{kind}' file"
        )
    if fkind != kind:
        raise FormatError(f"{path}: holds a '{fkind}' file; expected a '{kind}' file")
    try:
        version = int(found.get("msx_version"))
    except (TypeError, ValueError):
        raise FormatError(f"{path}: '{kind}' file without a valid 'msx_version'") from None
    if version not in supported:
        raise FormatError(
            f"{path}: '{kind}' format version {version} is not supported; this msx "
            f"({__version__}) reads versions {', '.join(map(str, supported))}"
        )
    return version


@contextlib.contextmanager
def atomic_path(path: os.PathLike | str) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    A crash or an exception leaves ``path`` as it was (absent or the previous
    version) and removes the temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); give the result the usual umask-based mode.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _plain(value: Any) -> Any:
    """Numpy scalars and arrays to plain YAML-friendly Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def write_yaml(path: os.PathLike | str, kind: str, version: int, body: Mapping[str, Any]) -> Path:
    """Write a stamped YAML file atomically.

    Parameters
    ----------
    path : path-like
        Destination.
    kind, version : str, int
        The file kind and its format version.
    body : mapping
        The content; numpy values are converted to plain lists and numbers.
    """
    data = {**stamp(kind, version), **_plain(dict(body))}
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None)
    return Path(path)


def read_yaml(path: os.PathLike | str, kind: str, supported: tuple[int, ...]) -> tuple[int, dict[str, Any]]:
    """Read a stamped YAML file of ``kind``.

    Returns
    -------
    version : int
        The file's format version.
    body : dict
        The content without the stamp keys.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a '{kind}' YAML file")
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not valid YAML ({exc.__class__.__name__}: {exc}); expected a '{kind}' file") from None
    if not isinstance(data, dict):
        raise FormatError(f"{path}: holds a YAML {type(data).__name__}, expected a '{kind}' mapping")
    version = check_stamp(path, data, kind, supported)
    body = {k: v for k, v in data.items() if k not in STAMP_KEYS}
    return version, body


def require_keys(path: os.PathLike | str, body: Mapping[str, Any], keys: tuple[str, ...], where: str = "") -> None:
    """Refuse a mapping that lacks any of ``keys``."""
    missing = [k for k in keys if k not in body]
    if missing:
        loc = f" in '{where}'" if where else ""
        raise FormatError(f"{path}: missing key(s) {', '.join(missing)}{loc}")


def yaml_scalar(text: str) -> Any:
    """A value a person typed on the command line (``KEY=VALUE``), read as YAML: ``null``, flags, numbers, lists;
    anything that is not YAML stays the text itself."""
    if not text.strip():
        return None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def read_options_yaml(path: os.PathLike | str, what: str) -> dict[str, Any]:
    """A hand-written options file: a YAML mapping of ``what`` (no stamp needed; ``msx_*`` keys are left out).

    Only the file's shape is checked here; the keys and values are checked by whoever takes
    them, naming the file.

    Raises
    ------
    InputError
        No such file, not YAML, or not a mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a YAML mapping of {what}")
    try:
        loaded = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:  # a binary file is no YAML either
        raise InputError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    loaded = loaded or {}
    if not isinstance(loaded, dict):
        raise InputError(f"{path}: expected a mapping of {what}, found {type(loaded).__name__}")
    return {k: v for k, v in loaded.items() if not str(k).startswith("msx_")}


def reject_unknown_keys(path: os.PathLike | str, body: Mapping[str, Any], allowed: tuple[str, ...] | set[str], where: str = "") -> None:
    """Refuse a mapping with keys outside ``allowed`` (typos must not pass silently)."""
    unknown = sorted(set(body) - set(allowed))
    if unknown:
        loc = f" in '{where}'" if where else ""
        raise FormatError(
            f"{path}: unknown key(s) {', '.join(unknown)}{loc}; allowed: {', '.join(sorted(allowed))}"
        )


_SCALAR_TYPES = {"int": (int, "an integer"), "float": (float, "a number"), "str": (str, "a string"), "bool": (bool, "true or false")}


def typed_options(source: os.PathLike | str, cls, values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` for dataclass ``cls`` with each scalar field checked against its annotation.

    A YAML file gives strings where a person meant numbers (PyYAML reads ``1e-3`` as a
    string): a number written as a string is taken; anything else for a number, a flag
    or a string field is refused with one line naming the field, so a typo fails here
    rather than as a TypeError deep in the run. Fields of other types pass as they are.

    Raises
    ------
    ConfigError
        A value that is not of its field's type (``None`` only where the field allows it).
    """
    out = dict(values)
    for f in dataclasses.fields(cls):
        if f.name not in out:
            continue
        # A string under ``from __future__ import annotations``, else the type itself.
        value, annotation = out[f.name], getattr(f.type, "__name__", str(f.type))
        kind = annotation.split("|")[0].strip()
        if kind not in _SCALAR_TYPES or (value is None and "None" in annotation):
            continue
        want, words = _SCALAR_TYPES[kind]
        try:
            out[f.name] = _as_scalar(value, want)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: {f.name} must be {words}, got {value!r}") from None
    return out


def _as_scalar(value: Any, want: type) -> Any:
    """``value`` as ``want``: flags and strings as they are, numbers also from strings (never from a flag)."""
    if want in (bool, str) or isinstance(value, bool):
        if type(value) is want:
            return value
        raise TypeError(value)
    if isinstance(value, str):
        value = float(value.strip())
    if want is int:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        return int(value)
    return float(value)


def as_float_array(path: os.PathLike | str, name: str, value: Any, shape: tuple[int | None, ...], *, allow_nan: bool = False) -> np.ndarray:
    """Validate and convert a value to a float array of ``shape`` (None = any length)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(f"{path}: '{name}' is not numeric (found {value!r})") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = str(tuple("N" if s is None else s for s in shape)).replace("'", "")
        raise FormatError(f"{path}: '{name}' has shape {arr.shape}; expected {want}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        raise FormatError(f"{path}: '{name}' holds NaN or infinite values")
    return arr
