"""Root of the ``msx`` command: a click group that imports each subcommand only when it runs.

Exit codes: 0 ok, 1 an error the user can fix (one line on stderr), 2 usage,
128 + the signal's number when a signal stopped it (130 Ctrl-C, 143 SIGTERM,
129 SIGHUP, 131 SIGQUIT). An unexpected error prints one line and the path of
a file holding the full traceback.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
import tempfile
import time
import traceback

import click

from magsuture import __version__
import errno

from magsuture.errors import Interrupted, MsxError

# name -> (module, one-line help). Only commands that work are listed.
COMMANDS: dict[str, tuple[str, str]] = {
    "calibrate-dish": ("magsuture_cli.calibrate_dish", "Find the Petri dish in a video or image; write dish.yaml."),
    "annotate": ("magsuture_cli.annotate", "Label the needle by hand in a local web page (or import/export CSV/JSON); writes labels.h5."),
    "build-masks": ("magsuture_cli.build_masks", "Turn labels.h5 files into a training set (dataset.h5)."),
    "train": ("magsuture_cli.train", "Train the needle network on dataset.h5, cross-validated by video."),
    "eval": ("magsuture_cli.eval", "Score poses against labels, a model on a data set, or servo runs, the paper's way."),
    "localize-video": ("magsuture_cli.localize_video", "Localize the needle in every frame of videos; write poses.h5."),
    "plan-path": ("magsuture_cli.plan_path", "Plan the needle tip's reference path (running suture or waypoints); write path.yaml."),
    "servo": ("magsuture_cli.servo", "Steer the needle along a path in closed loop (simulation or rig); stream servo.h5."),
    "simulate": ("magsuture_cli.simulate", "Render synthetic trials (video + exact labels) of the paper's bench."),
    "system": ("magsuture_cli.system", "Print versions and the compute device, for bug reports."),
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use, so ``msx --help`` is instant."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module = importlib.import_module(COMMANDS[name][0])
        return module.command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _setup_logging(verbose: int, quiet: int) -> None:
    level = logging.WARNING - 10 * verbose + 10 * quiet
    logging.basicConfig(
        level=max(logging.DEBUG, min(logging.CRITICAL, level)),
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.version_option(__version__, "--version", prog_name="msx")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-vv for debug).")
@click.option("-q", "--quiet", count=True, help="Less log output on stderr (errors only with -qq).")
def cli(verbose: int, quiet: int) -> None:
    """msx: localize a magnetic suture needle in camera images and steer it with electromagnets.

    Each subcommand reads and writes files (YAML, HDF5, NPZ, MP4) that the next one
    takes, so a lab can chain them in a shell script or a Makefile.
    """
    _setup_logging(verbose, quiet)


def _write_crash_log() -> str:
    fd, path = tempfile.mkstemp(prefix=f"msx-crash-{time.strftime('%Y%m%d-%H%M%S')}-", suffix=".log")
    with os.fdopen(fd, "w") as f:
        f.write(f"msx {__version__}, python {sys.version.split()[0]}\n")
        f.write("command: " + " ".join(sys.argv) + "\n\n")
        traceback.print_exc(file=f)
    return path


STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
"""Signals that stop msx as Ctrl-C does: checkpoints saved, streams closed, coils zeroed."""

# An OS error with one of these causes is the user's to fix (a path, a permission, a full disk).
_USER_ERRNOS = {errno.ENOENT, errno.EACCES, errno.EPERM, errno.EISDIR, errno.ENOTDIR, errno.EROFS, errno.ENOSPC,
                errno.EEXIST, errno.ENAMETOOLONG, errno.EDQUOT}


_first_stop: list[Interrupted] = []
"""The stop signal this run received first; while it is handled, later ones wait."""


def _redeliver_lost_stop(unraisable) -> None:
    """``sys.unraisablehook``: a stop raised inside a callback Python cannot raise from (a weakref or GC
    callback, a ``__del__``) is printed and dropped there; send it again, so the run still stops."""
    import threading

    exc = unraisable.exc_value
    if isinstance(exc, Interrupted) and _first_stop and _first_stop[0] is exc:
        _first_stop.clear()
        # Sent from another thread, so that it arrives after this hook has returned: the main
        # thread's handler then raises it where an exception can stop the run.
        timer = threading.Timer(0.05, os.kill, args=(os.getpid(), exc.signum))
        timer.daemon = True
        timer.start()
        return
    _default_unraisablehook(unraisable)


_default_unraisablehook = sys.unraisablehook


def _raise_interrupted(signum, frame) -> None:
    if _first_stop:
        # A second signal (Ctrl-C pressed again, a SIGTERM behind a SIGHUP) must not cut short
        # the stop the first one began: raised inside an except or finally clause it would skip
        # the rest of it, the coils' zeroing included. Only SIGKILL ends msx without that stop.
        name = Interrupted(signum).signal_name
        os.write(2, f"msx: {name} received while stopping for {_first_stop[0].signal_name}; "
                    "finishing the stop (coils zeroed, files closed) first\n".encode())
        return
    exc = Interrupted(signum)
    _first_stop.append(exc)
    raise exc


def install_stop_handlers() -> None:
    """Make every stop signal raise :class:`~magsuture.errors.Interrupted` (a ``KeyboardInterrupt``).

    A terminal closing (SIGHUP), a service manager or scheduler (SIGTERM) and
    Ctrl-\\ (SIGQUIT) would otherwise end the process at once, with the coils on
    and files unclosed; this way each takes Ctrl-C's path and the stop names it.
    """
    import signal

    _first_stop.clear()
    sys.unraisablehook = _redeliver_lost_stop
    for name in STOP_SIGNALS:
        signum = getattr(signal, name, None)
        if signum is None:  # not on this platform
            continue
        try:
            signal.signal(signum, _raise_interrupted)
        except ValueError:  # not the main thread (e.g. called from a test runner thread)
            return


def _os_error_line(exc: OSError) -> str:
    where = exc.filename or ""
    what = exc.strerror or str(exc)
    return f"{where}: {what}" if where else what


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``msx`` console script; returns (and exits with) the exit code."""
    install_stop_handlers()
    try:
        cli.main(args=argv, prog_name="msx", standalone_mode=False)
        code = 0
    except (click.exceptions.Abort, KeyboardInterrupt) as exc:
        # click turns a KeyboardInterrupt inside a command into Abort, the signal kept as its cause.
        cause = exc.__cause__ or exc.__context__ if isinstance(exc, click.exceptions.Abort) else exc
        if isinstance(cause, Interrupted):
            click.echo(f"msx: interrupted ({cause.signal_name})", err=True)
            code = cause.exit_code
        else:
            click.echo("msx: interrupted", err=True)
            code = 130
    except click.exceptions.Exit as exc:
        code = exc.exit_code
    except click.ClickException as exc:
        exc.show()
        code = exc.exit_code
    except MsxError as exc:
        click.echo(f"msx: error: {exc}", err=True)
        code = 1
    except BrokenPipeError:
        code = 0
    except OSError as exc:
        if exc.errno not in _USER_ERRNOS:
            code = _internal_error(exc)
        else:
            click.echo(f"msx: error: {_os_error_line(exc)}", err=True)
            code = 1
    except Exception as exc:  # noqa: BLE001 - the last line of defence
        code = _internal_error(exc)
    if argv is None:
        sys.exit(code)
    return code


def _internal_error(exc: BaseException) -> int:
    path = _write_crash_log()
    click.echo(f"msx: internal error: {exc.__class__.__name__}: {exc} (traceback in {path})", err=True)
    return 1


if __name__ == "__main__":  # pragma: no cover
    main()
