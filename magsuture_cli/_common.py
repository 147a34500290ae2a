"""Helpers shared by the CLI modules: progress bars, path checks, summaries."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import click

__all__ = ["progress_bar", "echo_summary", "existing_path"]


@contextmanager
def progress_bar(description: str, total: int | None, *, unit: str = "frame") -> Iterator[Callable[..., None]]:
    """A rich progress bar on stderr (silent when stderr is not a terminal).

    Yields a callback ``advance(n=1, **fields)`` suitable as a library ``progress`` argument.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        yield lambda *a, **k: None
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


def existing_path() -> click.Path:
    return click.Path(exists=True, dir_okay=False, readable=True)


def stderr_is_terminal() -> bool:
    return sys.stderr.isatty()


def read_options_yaml(config_file: str | None, what: str) -> dict:
    """The options in ``config_file`` (an unstamped YAML mapping of ``what``), ``{}`` for None.

    Only the file's shape is checked here; the keys and values are checked by whoever takes
    them (:meth:`magsuture.localize.config.LocalizerConfig.from_mapping`, PlantConfig), naming the file.
    """
    if not config_file:
        return {}
    from pathlib import Path

    import yaml

    from magsuture.errors import InputError

    try:
        settings = yaml.safe_load(Path(config_file).read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"{config_file}: not valid YAML ({exc.__class__.__name__})") from None
    settings = settings or {}
    if not isinstance(settings, dict):
        raise InputError(f"{config_file}: expected a mapping of {what}, found {type(settings).__name__}")
    return settings
