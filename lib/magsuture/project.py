"""A lab's project file, ``msx.yaml``: the defaults of its rig, so that commands read as a person says them.

In the working directory (or given with ``--project FILE``)::

    rig: rigs/bench2.yaml            # the controller's model of the rig (a name or a rig YAML)
    source: camera:0                 # the servo's frames
    driver: serial:/dev/ttyUSB0      # the servo's coils
    driver_options: {baud: 115200}   # a plugin driver's keyword arguments
    dish: bench2.dish.yaml           # msx calibrate-dish of the rig's camera
    model: models/bench2             # the network, for localize-video and servo
    localizer: network               # the servo's pose sensor
    servo: servo.yaml                # msx servo --config

With it, ``msx servo --path running.yaml --log run.h5`` runs the rig's loop with the network. A
command-line option wins over the file, and ``--sim`` over its source and driver. Paths in the
file are relative to the file's folder.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from magsuture.errors import ConfigError
from magsuture.formats.common import read_options_yaml, reject_unknown_keys

__all__ = ["PROJECT_FILE", "Project", "find_project", "read_project"]

PROJECT_FILE = "msx.yaml"
"""The project file's name, looked for in the working directory."""

_PATH_KEYS = ("dish", "model", "servo")


@dataclass(frozen=True)
class Project:
    """A lab's defaults (see the module docstring); None where the file does not say.

    Parameters
    ----------
    path : Path or None
        The file read (None: no project file).
    rig, source, driver, dish, model, localizer, servo : str or None
        As the ``msx servo`` options ``--rig``, ``--source``, ``--driver``, ``--dish``,
        ``--model``, ``--localizer`` and ``--config``; ``dish``, ``model`` and ``servo`` (and a
        ``rig`` that names a file) resolved against the file's folder.
    driver_options : mapping
        As ``--driver-option KEY=VALUE``.
    """

    path: Path | None = None
    rig: str | None = None
    source: str | None = None
    driver: str | None = None
    driver_options: Mapping[str, Any] = field(default_factory=dict)
    dish: str | None = None
    model: str | None = None
    localizer: str | None = None
    servo: str | None = None

    def describe(self) -> str:
        """One line for a person: which file, and what it set."""
        said = [f"{f.name} {getattr(self, f.name)}" for f in fields(self) if f.name not in ("path", "driver_options") and getattr(self, f.name)]
        return f"project {self.path}: " + (", ".join(said) if said else "no defaults")


def read_project(path: os.PathLike | str) -> Project:
    """The project file at ``path``.

    Raises
    ------
    InputError
        Missing, not YAML, not a mapping, an unknown key, or a value that is not a string.
    """
    path = Path(path)
    body = read_options_yaml(path, "project defaults (rig, source, driver, driver_options, dish, model, localizer, servo)")
    names = tuple(f.name for f in fields(Project) if f.name != "path")
    reject_unknown_keys(path, body, names)
    values: dict[str, Any] = {}
    for name, value in body.items():
        if name == "driver_options":
            if not isinstance(value, Mapping):
                raise ConfigError(f"{path}: driver_options must be a mapping of keyword arguments; got {value!r}")
            values[name] = dict(value)
            continue
        if value is None:
            continue
        if not isinstance(value, str):
            raise ConfigError(f"{path}: {name} must be a string; got {value!r}")
        resolve = name in _PATH_KEYS or (name == "rig" and value.endswith((".yaml", ".yml")))
        values[name] = str(path.parent / value) if resolve and not Path(value).is_absolute() else value
    if values.get("localizer") not in (None, "network", "truth"):
        raise ConfigError(f"{path}: localizer must be network or truth; got {values['localizer']!r}")
    return Project(path=path, **values)


def find_project(given: os.PathLike | str | None = None, cwd: os.PathLike | str | None = None) -> Project:
    """``given`` (``--project``), else ``msx.yaml`` in ``cwd`` (the working directory), else no project."""
    if given is not None:
        return read_project(given)
    candidate = Path(cwd or os.getcwd()) / PROJECT_FILE
    return read_project(candidate) if candidate.is_file() else Project()
