"""``servo.h5``: the closed loop's log, one row per control tick, streamed and flushed as it runs.

Layout (kind ``servo_log``, version 1)::

    /        attrs: stamp, rig (name), rig_yaml (text), path_yaml (text), gains (JSON),
                    source, driver, localizer, rate_hz, stage_names, status_names (JSON), environment
    /log     one row per tick (``LOG_TABLE``): t_s, tip_ref_mm, tip_measured_mm, tip_true_mm (NaN on a rig),
             theta_measured, currents_cmd_A, currents_read_A, status, stage latencies ...
    /events  one row per safety stop or notable event: t_s, tick, code, reason

The last ``/log`` row of every run is the zeroing command.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from magsuture.formats.common import fit_utf8
from magsuture.formats.h5common import Field, StreamWriter, Table, open_h5, read_attrs, read_checked, read_table

__all__ = ["KIND", "VERSION", "log_table", "EVENTS_TABLE", "ServoLogWriter", "ServoLog", "read_servo_log"]

KIND = "servo_log"
VERSION = 1


def log_table(n_stages: int, n_coils: int = 4) -> Table:
    """The ``/log`` table with ``n_stages`` latency columns and ``n_coils`` current columns."""
    return Table(
        "log",
        (
            Field("tick", "i8", (), "", "control tick index"),
            Field("t_s", "f8", (), "s", "time since the loop started"),
            Field("tip_ref_mm", "f8", (2,), "mm", "reference tip position, dish frame"),
            Field("tip_measured_mm", "f8", (2,), "mm", "localized tip (NaN when localization failed)"),
            Field("tip_true_mm", "f8", (2,), "mm", "true tip (simulation only; NaN on a rig)"),
            Field("center_measured_mm", "f8", (2,), "mm", "localized centre"),
            Field("theta_measured", "f8", (), "rad", "localized heading"),
            Field("theta_true", "f8", (), "rad", "true heading (simulation only)"),
            Field("currents_cmd_A", "f8", (n_coils,), "A", "commanded coil currents"),
            Field("currents_read_A", "f8", (n_coils,), "A", "currents read back from the driver (NaN if none)"),
            Field("status", "i2", (), "", "tick status, see status_names"),
            Field("deadline_missed", "?", (), "", "the tick overran its period"),
            Field("stage_ms", "f4", (n_stages,), "ms", "per-stage latency, see stage_names"),
        ),
    )


EVENTS_TABLE = Table(
    "events",
    (
        Field("t_s", "f8", (), "s", "time of the event"),
        Field("tick", "i8", (), "", "tick of the event"),
        Field("code", "i2", (), "", "event code, see status_names"),
        Field("reason", "S200", (), "", "human-readable reason"),
    ),
)


class ServoLogWriter(StreamWriter):
    """Stream a servo run's log; call :meth:`tick` per control tick and :meth:`event` per stop."""

    def __init__(
        self,
        path: os.PathLike | str,
        *,
        stage_names: Sequence[str],
        status_names: Mapping[int, str],
        attrs: Mapping[str, Any] | None = None,
        n_coils: int = 4,
    ) -> None:
        extra = dict(attrs or {})
        extra["n_coils"] = int(n_coils)
        extra["stage_names"] = list(stage_names) if stage_names else ["total"]
        extra["status_names"] = json.dumps({int(k): v for k, v in status_names.items()})
        super().__init__(path, KIND, VERSION, [log_table(len(extra["stage_names"]), int(n_coils)), EVENTS_TABLE], attrs=extra)

    def tick(self, **row: Any) -> None:
        self.append("log", row)

    def event(self, *, t_s: float, tick: int, code: int, reason: str) -> None:
        self.append("events", {"t_s": t_s, "tick": tick, "code": code, "reason": fit_utf8(reason, 200)})
        # A safety stop must reach the disk now, not within a second.
        self.flush()


@dataclass
class ServoLog:
    """A servo log read back."""

    log: dict[str, np.ndarray]
    events: dict[str, np.ndarray]
    attrs: dict[str, Any]

    def __len__(self) -> int:
        return len(self.log["t_s"])

    @property
    def event_reasons(self) -> list[str]:
        return [r.decode() for r in self.events.get("reason", [])]


def read_servo_log(path: os.PathLike | str) -> ServoLog:
    """Read a servo log, including one left by a killed run."""
    with open_h5(path, KIND) as f:
        read_checked(f, path, KIND, (VERSION,))
        attrs = read_attrs(f)
        stages = attrs.get("stage_names") or ["total"]
        if isinstance(stages, str):
            stages = [stages]
        n_coils = int(attrs.get("n_coils", 4))
        log = read_table(f, path, log_table(len(stages), n_coils))
        events = read_table(f, path, EVENTS_TABLE)
    return ServoLog(log=log, events=events, attrs=attrs)
