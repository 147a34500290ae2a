"""Helpers shared by the CLI modules: progress bars, path checks, summaries."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import click

__all__ = ["progress_bar", "ProgressLines", "progress_interval_s", "echo_summary", "existing_path", "Number"]

PROGRESS_INTERVAL_S = 60.0
"""Seconds between progress lines when stderr is not a terminal (``MSX_PROGRESS_S`` overrides)."""


def progress_interval_s() -> float:
    """Seconds between progress lines on a non-terminal stderr: ``MSX_PROGRESS_S`` or :data:`PROGRESS_INTERVAL_S`."""
    try:
        value = float(os.environ.get("MSX_PROGRESS_S", PROGRESS_INTERVAL_S))
    except ValueError:
        return PROGRESS_INTERVAL_S
    return value if math.isfinite(value) and value >= 0 else PROGRESS_INTERVAL_S


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


class ProgressLines:
    """Progress as a plain line on stderr every ``interval_s`` (a log file, nohup, CI: no bar to redraw).

    Call it as ``advance(n=1, total=..., info=...)``, like :func:`progress_bar`'s callback.
    Each line: done / total, the rate, the time left and the latest ``info``.
    """

    def __init__(self, description: str, total: int | None, unit: str, interval_s: float | None = None,
                 write: Callable[[str], None] | None = None) -> None:
        self.description, self.total, self.unit = description, total, unit
        self.interval_s = progress_interval_s() if interval_s is None else interval_s
        self.done = 0
        self.info = ""
        self._t0 = self._last = time.monotonic()
        self._write = write or (lambda line: click.echo(line, err=True))

    def __call__(self, n: int = 1, **fields: object) -> None:
        self.done += n
        if fields.get("total") is not None:
            self.total = int(fields["total"])  # type: ignore[arg-type]
        if fields.get("info") is not None:
            self.info = str(fields["info"])
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            self._last = now
            self._write(self.line(now - self._t0))

    def line(self, elapsed_s: float) -> str:
        """The progress line after ``elapsed_s`` seconds."""
        rate = self.done / elapsed_s if elapsed_s > 0 else 0.0
        parts = [f"{self.description}: {self.done}" + (f"/{self.total} {self.unit}s" if self.total else f" {self.unit}s")]
        if self.total:
            parts[0] += f" ({100.0 * self.done / self.total:.1f}%)"
        parts.append(f"{rate:.2f} {self.unit}s/s")
        parts.append(f"elapsed {_duration(elapsed_s)}")
        if self.total and rate > 0:
            parts.append(f"ETA {_duration(max(self.total - self.done, 0) / rate)}")
        if self.info:
            parts.append(self.info)
        return ", ".join(parts)


@contextmanager
def progress_bar(description: str, total: int | None, *, unit: str = "frame") -> Iterator[Callable[..., None]]:
    """A rich progress bar on stderr; a line every minute or so when stderr is not a terminal.

    Yields a callback ``advance(n=1, **fields)`` suitable as a library ``progress`` argument.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        yield ProgressLines(description, total, unit)
        return
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
    ]
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task(description, total=total, rate="", info="")

        def advance(n: int = 1, **fields: object) -> None:
            info = fields.pop("info", None)
            task_obj = progress.tasks[0]
            speed = task_obj.speed
            extra = {"rate": f"{speed:.1f} {unit}/s" if speed else ""}
            if info is not None:
                extra["info"] = str(info)
            total_new = fields.pop("total", None)
            if total_new is not None:
                progress.update(task, total=total_new)
            progress.update(task, advance=n, **extra)

        yield advance


def echo_summary(lines: list[str]) -> None:
    """Print a short summary block to stderr (data goes to stdout)."""
    for line in lines:
        click.echo(line, err=True)


class Number(click.ParamType):
    """A finite number within bounds: NaN and infinities are refused, since they pass every comparison.

    ``click.FloatRange`` lets ``nan`` through (``nan < 0`` is false), which quietly
    switches off any check written as a comparison; every numeric option uses this.

    Parameters
    ----------
    min, max : float or None
        Bounds (None: unbounded).
    min_open, max_open : bool
        Exclude the bound itself.
    integer : bool
        Only whole numbers (returned as int).
    """

    name = "number"

    def __init__(self, min: float | None = None, max: float | None = None, *, min_open: bool = False,
                 max_open: bool = False, integer: bool = False) -> None:
        self.min, self.max, self.min_open, self.max_open, self.integer = min, max, min_open, max_open, integer
        if integer:
            self.name = "integer"

    def _range(self) -> str:
        lo = "" if self.min is None else f"{self.min:g} {'<' if self.min_open else '<='} "
        hi = "" if self.max is None else f" {'<' if self.max_open else '<='} {self.max:g}"
        return f"{lo}x{hi}"

    def convert(self, value, param, ctx):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            x = value
        else:
            try:
                x = int(value) if self.integer else float(value)
            except (TypeError, ValueError):
                self.fail(f"{value!r} is not {'a whole number' if self.integer else 'a number'}", param, ctx)
        try:
            as_float = float(x)
        except OverflowError:  # an integer beyond any float: beyond every bound too
            as_float = math.inf
        if not math.isfinite(as_float):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        if self.integer and as_float != int(x):
            self.fail(f"{value!r} is not a whole number", param, ctx)
        if self.min is not None and (x < self.min or (self.min_open and x == self.min)):
            self.fail(f"{value!r} is out of range; expected {self._range()}", param, ctx)
        if self.max is not None and (x > self.max or (self.max_open and x == self.max)):
            self.fail(f"{value!r} is out of range; expected {self._range()}", param, ctx)
        return int(x) if self.integer else float(x)


def existing_path() -> click.Path:
    return click.Path(exists=True, dir_okay=False, readable=True)


def stderr_is_terminal() -> bool:
    return sys.stderr.isatty()


def read_options_yaml(config_file: str | None, what: str) -> dict:
    """The options in ``config_file`` (an unstamped YAML mapping of ``what``), ``{}`` for None.

    Only the file's shape is checked here (:func:`magsuture.formats.common.read_options_yaml`); the
    keys and values are checked by whoever takes them, naming the file.
    """
    if not config_file:
        return {}
    from magsuture.formats.common import read_options_yaml as read

    return read(config_file, what)

