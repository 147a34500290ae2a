"""Reading state_dicts from files people bring: unwrap, strip prefixes, compare (internal)."""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from magsuture.errors import FormatError, InputError

__all__ = ["sha256_file", "load_tensor_file", "unwrap_state_dict", "strip_prefix", "check_against"]

# Where training scripts commonly nest the weights inside a checkpoint (Lightning, plain loops).
_NEST_KEYS = ("state_dict", "model_state_dict", "model", "net", "weights")


def sha256_file(path: os.PathLike | str) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_tensor_file(path: Path, *, what: str, allow_pickle: bool = False) -> dict[str, torch.Tensor]:
    """Load a ``torch.save`` file and return the flat name -> tensor mapping inside it.

    ``weights_only`` loading (no code execution) unless ``allow_pickle``.
    """
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected {what}")
    _refuse_non_torch_file(path, what)
    try:
        with warnings.catch_warnings():
            # torch warns of pickles it did not write (protocol 4 ...); whatever fails is said below, in one line.
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            obj = torch.load(path, map_location="cpu", weights_only=not allow_pickle)
    except Exception as exc:  # noqa: BLE001 - unpickling a damaged file raises anything (KeyError, IndexError, struct.error ...)
        hint = "" if allow_pickle else (
            " (msx reads weights-only files: save model.state_dict() with torch.save, "
            "or pass allow_pickle if you trust the file)"
        )
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise FormatError(f"{path}: cannot be read as {what}: {exc.__class__.__name__}: {first}{hint}") from None
    return unwrap_state_dict(obj, path, what=what)


# How torch.save files begin: a zip archive (torch >= 1.6) or a pickle (the legacy format, protocol 2+).
_ZIP_MAGIC = b"PK\x03\x04"
_PICKLE_MAGIC = b"\x80"
_KNOWN_OTHERS = ((b"\x89HDF\r\n\x1a\n", "an HDF5 file"), (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
                 (b"msx_format", "an msx YAML file"), (b"\x08", "an ONNX model or other protobuf"))


def _refuse_non_torch_file(path: Path, what: str) -> None:
    """Refuse, naming what it is, a file that cannot be a ``torch.save`` file by its first bytes."""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError:
        return  # torch.load reports it
    if head.startswith(_ZIP_MAGIC) or head.startswith(_PICKLE_MAGIC):
        return
    found = next((name for magic, name in _KNOWN_OTHERS if head.startswith(magic)), None)
    if found is None:
        found = "an empty file" if not head else ("a text file" if _is_text(head) else f"bytes {head[:4].hex()}...")
    raise FormatError(f"{path}: is {found}, not a torch.save file; expected {what}")


def _is_text(head: bytes) -> bool:
    return all(32 <= b < 127 or b in b"\t\r\n" or b >= 0x80 for b in head)


def unwrap_state_dict(obj: Any, path: os.PathLike | str, *, what: str) -> dict[str, torch.Tensor]:
    """Find the name -> tensor mapping in a checkpoint (plain, or under 'state_dict', 'model', ...)."""
    if isinstance(obj, torch.nn.Module):
        obj = obj.state_dict()
    for _ in range(3):  # Lightning nests once; some loops nest twice ({'model': {'state_dict': ...}})
        if not isinstance(obj, Mapping):
            break
        if any(isinstance(v, torch.Tensor) for v in obj.values()):
            return {str(k): v for k, v in obj.items() if isinstance(v, torch.Tensor)}
        inner = next((obj[k] for k in _NEST_KEYS if k in obj), None)
        if inner is None:
            break
        obj = inner.state_dict() if isinstance(inner, torch.nn.Module) else inner
    found = sorted(obj)[:6] if isinstance(obj, Mapping) else type(obj).__name__
    raise FormatError(f"{path}: holds no tensors where {what} was expected (found {found})")


def strip_prefix(state: Mapping[str, torch.Tensor], *, anchor: str, path: os.PathLike | str) -> dict[str, torch.Tensor]:
    """Drop the prefix ('module.', 'model.', '_orig_mod.', ...) in front of ``anchor``'s name.

    Keys that do not carry that prefix are dropped too (a training module's loss buffers and
    the like); the caller's strict comparison then catches anything missing.
    """
    hits = [k for k in state if k == anchor or k.endswith("." + anchor)]
    if not hits:
        raise FormatError(f"{path}: no '{anchor}' tensor; not the expected network (first keys: {', '.join(list(state)[:4])})")
    prefix = min(hits, key=len)[: -len(anchor)]
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def check_against(
    expected: Mapping[str, torch.Tensor],
    found: Mapping[str, torch.Tensor],
    path: os.PathLike | str,
    *,
    what: str,
    optional_suffix: str | None = None,
) -> None:
    """Refuse a state_dict whose names or shapes differ from ``expected``, listing the first differences."""
    missing = [k for k in expected if k not in found and not (optional_suffix and k.endswith(optional_suffix))]
    unexpected = [k for k in found if k not in expected]
    wrong = [
        f"{k} {tuple(found[k].shape)} (expected {tuple(expected[k].shape)})"
        for k in expected
        if k in found and tuple(found[k].shape) != tuple(expected[k].shape)
    ]
    problems = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("wrong shape", wrong)):
        if items:
            more = f" and {len(items) - 3} more" if len(items) > 3 else ""
            problems.append(f"{len(items)} {label}: {', '.join(items[:3])}{more}")
    if problems:
        raise FormatError(f"{path}: does not match the {what}: " + "; ".join(problems))
