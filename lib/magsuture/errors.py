"""The exception family of msx.

Library code raises these for problems a user can fix; the CLI maps them to
exit code 1 with the message as one line. Expected per-frame failures (no
needle found) are *values* (see :mod:`magsuture.localize`), never exceptions.
"""

from __future__ import annotations

__all__ = ["MsxError", "InputError", "FormatError", "ConfigError", "DeviceError"]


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
