"""``msx servo``'s configuration as one file: the loop, the controller, the safety limits, the localizer.

A lab writes the options it changes into a YAML file, one section each, and gives it with
``msx servo --config FILE``; ``--set section.key=value`` overrides one value for one run.
Everything not named keeps its default, so ``{}`` is a complete configuration::

    controller:                  # magsuture.control.controller.ControllerConfig
      gain_per_s: 1.0
    safety:                      # magsuture.servo.safety.SafetyConfig
      max_carry_mm: null         # null: without bound
    localizer:                   # magsuture.localize.config.LocalizerConfig (network localizer)
      bar_search_below_mm: 20.5

Every key, its meaning and its default: ``docs/options.md`` (generated from the classes'
docstrings by :mod:`magsuture.options_doc`). The resolved values are written into the
servo log (its ``gains`` and ``localizer_options`` attributes).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from magsuture.control.controller import ControllerConfig
from magsuture.errors import ConfigError
from magsuture.formats.common import read_options_yaml, reject_unknown_keys, typed_options, yaml_scalar
from magsuture.servo.loop import LoopConfig
from magsuture.servo.polarity import PolarityConfig
from magsuture.servo.safety import SafetyConfig

__all__ = ["SECTIONS", "ServoConfig", "SimConfig", "config_source", "parse_overrides", "read_servo_config"]


@dataclass(frozen=True)
class SimConfig:
    """The simulation's side of a servo run (``msx servo --sim``).

    Parameters
    ----------
    plant : {"finite", "ideal"}
        The simulated plant: finite coils with friction and a 10% parameter mismatch
        (the honest test of a dipole-model controller), or the controller's own model
        (dipoles and the rig's friction).
    plant_options : mapping
        :class:`~magsuture.sim.plant.PlantConfig` fields over the preset (``friction``,
        ``mismatch_scale``, ``substep_s`` ...).
    noise_mm : float
        Ideal localizer (``--localizer truth``): gaussian noise per centre coordinate, mm.
    noise_deg : float
        Ideal localizer: gaussian heading noise, degrees.
    latency_s : float
        Ideal localizer: age of each pose, s.
    dropout : float
        Ideal localizer: probability of a frame without a pose, in [0, 1).
    """

    plant: str = "finite"
    plant_options: Mapping[str, Any] = field(default_factory=dict)
    noise_mm: float = 0.0
    noise_deg: float = 0.0
    latency_s: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.plant not in ("finite", "ideal"):
            raise ConfigError(f"sim: plant must be finite or ideal; got {self.plant!r}")
        if not isinstance(self.plant_options, Mapping):
            raise ConfigError(f"sim: plant_options must be a mapping of PlantConfig fields; got {self.plant_options!r}")
        for name in ("noise_mm", "noise_deg", "latency_s"):
            if not (getattr(self, name) >= 0 and getattr(self, name) < float("inf")):
                raise ConfigError(f"sim: {name} must be a number >= 0; got {getattr(self, name)}")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"sim: dropout must lie in [0, 1); got {self.dropout}")


SECTIONS: dict[str, type] = {
    "loop": LoopConfig,
    "controller": ControllerConfig,
    "safety": SafetyConfig,
    "polarity": PolarityConfig,
    "sim": SimConfig,
}
"""The sections of a servo configuration and the dataclass each one fills (``localizer`` aside)."""


@dataclass(frozen=True)
class ServoConfig:
    """Everything ``msx servo`` runs with but the path, the parts (source, driver, localizer) and the scene.

    Parameters
    ----------
    loop : LoopConfig
    controller : ControllerConfig
    safety : SafetyConfig
    polarity : PolarityConfig
    sim : SimConfig
    localizer : mapping
        :class:`~magsuture.localize.config.LocalizerConfig` keys for the network localizer
        (the video tracker stays off in the loop: the supervisor tracks).
    """

    loop: LoopConfig = field(default_factory=LoopConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    polarity: PolarityConfig = field(default_factory=PolarityConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    localizer: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, *, source: str = "servo config") -> "ServoConfig":
        """A configuration from ``{section: {key: value}}``; unknown sections, keys and ill-typed values refused.

        Raises
        ------
        ConfigError
            Naming ``source``, the section and the key.
        """
        mapping = dict(mapping or {})
        reject_unknown_keys(source, mapping, (*SECTIONS, "localizer"))
        sections: dict[str, Any] = {}
        for name, cls_ in SECTIONS.items():
            body = mapping.get(name) or {}
            if not isinstance(body, Mapping):
                raise ConfigError(f"{source}: {name} must be a mapping of {cls_.__name__} keys; got {body!r}")
            where = f"{source}, {name}"
            reject_unknown_keys(where, body, tuple(f.name for f in dataclasses.fields(cls_)))
            values = typed_options(where, cls_, body)
            try:
                sections[name] = cls_(**values)
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
        localizer = mapping.get("localizer") or {}
        if not isinstance(localizer, Mapping):
            raise ConfigError(f"{source}: localizer must be a mapping of LocalizerConfig keys; got {localizer!r}")
        if localizer:
            from magsuture.localize.config import LocalizerConfig

            LocalizerConfig.from_mapping(localizer, source=f"{source}, localizer")  # refused here, before a scene is built
        return cls(**sections, localizer=dict(localizer))

    def to_dict(self) -> dict[str, Any]:
        """``{section: {key: value}}``, every value resolved (what :meth:`from_mapping` reads back)."""
        out = {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}
        out["localizer"] = dict(self.localizer)
        return out


def parse_overrides(pairs: Iterable[str], *, option: str = "--set") -> dict[str, dict[str, Any]]:
    """``["safety.max_carry_mm=2", ...]`` as ``{"safety": {"max_carry_mm": 2}}``; values read as YAML scalars.

    ``null`` is None, ``true``/``false`` flags, numbers numbers, anything else a string.

    Raises
    ------
    ConfigError
        A pair without ``=`` or without ``section.key``.
    """
    out: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        key, eq, text = pair.partition("=")
        section, dot, name = key.strip().partition(".")
        if not eq or not dot or not section or not name:
            raise ConfigError(f"{option} {pair!r}: expected SECTION.KEY=VALUE, e.g. safety.max_carry_mm=2 (sections: "
                              f"{', '.join((*SECTIONS, 'localizer'))})")
        out.setdefault(section, {})[name] = yaml_scalar(text)
    return out


def config_source(path: os.PathLike | str | None, overrides: Iterable[str] = ()) -> str:
    """Where a configuration's values came from, for messages: ``FILE``, ``--set``, ``FILE with --set`` or ``""``."""
    return " with ".join(([str(path)] if path is not None else []) + (["--set"] if list(overrides) else []))


def read_servo_config(path: os.PathLike | str | None, overrides: Iterable[str] = ()) -> ServoConfig:
    """The configuration of ``path`` (None: the defaults) with ``overrides`` (:func:`parse_overrides`) on top.

    Raises
    ------
    InputError
        The file is missing, not YAML or not a mapping.
    ConfigError
        Unknown sections or keys, ill-typed values (naming the file or ``--set``).
    """
    body = _read_sections(Path(path)) if path is not None else {}
    overrides = list(overrides)
    source = config_source(path, overrides) or "defaults"
    for section, values in parse_overrides(overrides).items():
        if section in body and not isinstance(body[section], Mapping):
            raise ConfigError(f"{source}: {section} must be a mapping; got {body[section]!r}")
        body[section] = {**(body.get(section) or {}), **values}
    return ServoConfig.from_mapping(body, source=source)


def _read_sections(path: Path) -> dict[str, Any]:
    """A hand-written configuration file: a YAML mapping of sections (stamp keys, where msx wrote one, ignored)."""
    return read_options_yaml(path, f"sections ({', '.join((*SECTIONS, 'localizer'))})")
