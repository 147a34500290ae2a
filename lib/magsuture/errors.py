"""The exception family of msx.

Library code raises these for problems a user can fix; the CLI maps them to
exit code 1 with the message as one line. Expected per-frame failures (no
needle found) are *values* (see :mod:`magsuture.localize`), never exceptions.
"""

from __future__ import annotations

__all__ = ["MsxError", "InputError", "FormatError", "ConfigError", "DeviceError", "Interrupted", "interruption_name"]


class MsxError(Exception):
    """Base class of every error msx raises on purpose."""


class InputError(MsxError, ValueError):
    """A file, option or value given by the user is wrong.

    The message names the file or option, what was found, what was expected,
    and, where there is one, the fix.
    """


class FormatError(InputError):
    """A file is not of the kind or version expected, or its content is invalid."""


class ConfigError(InputError):
    """A configuration file or mapping has unknown keys or invalid values."""


class DeviceError(MsxError):
    """A hardware boundary (camera, coil driver) failed or stopped answering."""


class Interrupted(KeyboardInterrupt):
    """A stop asked for by a signal (Ctrl-C's SIGINT, SIGTERM, SIGHUP, SIGQUIT).

    A subclass of :class:`KeyboardInterrupt`, so every ``except KeyboardInterrupt``
    that saves a checkpoint or zeroes the coils handles it alike, and the stop can
    still say which signal it was.

    Parameters
    ----------
    signum : int
        The signal's number.
    """

    def __init__(self, signum: int) -> None:
        import signal

        self.signum = int(signum)
        try:
            self.signal_name = signal.Signals(self.signum).name
        except ValueError:
            self.signal_name = f"signal {self.signum}"
        super().__init__(self.signal_name)

    @property
    def exit_code(self) -> int:
        """The shell's code for a process ended by this signal: 128 + its number (130 for SIGINT)."""
        return 128 + self.signum


def interruption_name(exc: BaseException) -> str:
    """What stopped a run: the signal's name for :class:`Interrupted`, else ``SIGINT`` (Ctrl-C)."""
    return getattr(exc, "signal_name", "SIGINT")
