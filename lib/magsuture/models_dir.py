"""Where the shipped model lives, so ``localize-video`` and ``servo`` work out of the box."""

from __future__ import annotations

import os
from pathlib import Path

from magsuture.errors import InputError

__all__ = ["DEFAULT_MODEL_NAME", "models_root", "resolve_model_dir"]

DEFAULT_MODEL_NAME = "msx-fast-sim"
"""The default model shipped under ``models/`` (see its model card)."""


def models_root() -> Path:
    """``$MSX_MODELS``, or the shipped models: the repository's ``models/`` folder, installed with the package.

    ``magsuture/data/models`` is a link to the repository's ``models/`` in a checkout (and an
    editable install); a wheel copies what it links to, so ``pip install .`` ships the model too.
    """
    env = os.environ.get("MSX_MODELS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "data" / "models"


def resolve_model_dir(spec: str | os.PathLike | None) -> Path:
    """A model directory from a path or a name under :func:`models_root` (None: the default model)."""
    if spec is None:
        spec = os.environ.get("MSX_MODEL", DEFAULT_MODEL_NAME)
    p = Path(spec)
    if p.is_dir():
        return p
    named = models_root() / str(spec)
    if named.is_dir():
        return named
    raise InputError(f"model '{spec}': no such directory (nor under {models_root()}); train one with msx train or give --model DIR")
