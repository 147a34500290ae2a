"""Coil drivers: what turns a current vector into amperes in four coils.

Every driver implements :class:`CoilDriver`::

    identity = driver.open()          # connect; the device says who it is
    driver.read_currents()            # (K,) amperes, or None if it cannot read back
    driver.enable()                   # amplifiers on, outputs at zero
    driver.set_currents(currents_A)   # (K,) amperes
    driver.disable()                  # outputs to zero, amplifiers off
    driver.close()

A driver that cannot do what it was asked raises :class:`~magsuture.errors.DeviceError`
(timeouts included); it never blocks forever on its own account, and
:class:`GuardedDriver` bounds the time of any call, a lab's plugin included.

Implementations: :class:`SimDriver` (feeds the simulated plant), :class:`SerialDriver`
(the line protocol of ``docs/coil-protocol.md`` over pyserial), :class:`DryRunDriver`
(logs commands, sends nothing) and :func:`load_driver_plugin` (``package.module:Class``).
"""

from __future__ import annotations

import importlib
import logging
import queue
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from magsuture.errors import DeviceError, InputError

__all__ = [
    "CoilDriver",
    "SimDriver",
    "DryRunDriver",
    "SerialDriver",
    "GuardedDriver",
    "PROTOCOL_NAME",
    "PROTOCOL_VERSION",
    "format_currents",
    "parse_currents",
    "load_driver_plugin",
    "DRIVER_METHODS",
]

log = logging.getLogger(__name__)

PROTOCOL_NAME = "msx-coil"
PROTOCOL_VERSION = 1
DRIVER_METHODS = ("open", "enable", "set_currents", "read_currents", "disable", "close")


def _check_currents(currents_A: np.ndarray, n_coils: int, who: str) -> np.ndarray:
    i = np.asarray(currents_A, dtype=float)
    if i.shape != (n_coils,) or not np.all(np.isfinite(i)):
        raise DeviceError(f"{who}: currents must be {n_coils} finite values in A; got {currents_A!r}")
    return i


class CoilDriver(ABC):
    """Interface of a coil amplifier (see the module docstring for the call order).

    Attributes
    ----------
    name : str
        For logs and the servo log's ``driver`` attribute.
    n_coils : int
    """

    name: str = "driver"
    n_coils: int = 4
    simulated: bool = False
    """True for an in-process simulated amplifier, which runs in simulated time."""

    def open(self) -> str:
        """Connect and return the device's identity line; raise DeviceError if it does not answer."""
        return self.name

    @abstractmethod
    def enable(self) -> None:
        """Switch the amplifiers on with every output at zero."""

    @abstractmethod
    def set_currents(self, currents_A: np.ndarray) -> None:
        """Command coil currents, shape (K,), amperes."""

    @abstractmethod
    def read_currents(self) -> np.ndarray | None:
        """Currents the device measures, shape (K,) amperes; None for a driver without read-back."""

    @abstractmethod
    def disable(self) -> None:
        """Outputs to zero and amplifiers off."""

    def close(self) -> None:
        """Release the connection (after :meth:`disable`)."""

    def __enter__(self) -> "CoilDriver":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimDriver(CoilDriver):
    """The simulated amplifier: holds the currents the plant feels (:attr:`applied_A`).

    Parameters
    ----------
    n_coils : int
    current_limit_A : float
        Refuses commands beyond this magnitude, as a real amplifier would.
    readback_noise_A : float
        Standard deviation of the read-back's measurement noise (a Hall sensor's).
    rng : numpy.random.Generator or None
        Needed when ``readback_noise_A > 0``.
    """

    name = "sim"
    simulated = True

    def __init__(self, n_coils: int = 4, *, current_limit_A: float = 10.0, readback_noise_A: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self.n_coils = int(n_coils)
        self.current_limit_A = float(current_limit_A)
        self.readback_noise_A = float(readback_noise_A)
        if self.readback_noise_A > 0 and rng is None:
            raise InputError("SimDriver: readback_noise_A > 0 needs an rng")
        self.rng = rng
        self.applied_A = np.zeros(self.n_coils)
        self.enabled = False
        self.history: list[np.ndarray] = []

    def open(self) -> str:
        return f"PONG {PROTOCOL_NAME} {PROTOCOL_VERSION} {self.n_coils} (simulated)"

    def enable(self) -> None:
        self.applied_A = np.zeros(self.n_coils)
        self.enabled = True

    def set_currents(self, currents_A: np.ndarray) -> None:
        i = _check_currents(currents_A, self.n_coils, self.name)
        if not self.enabled:
            if np.any(i != 0):
                raise DeviceError("sim: amplifiers are disabled; enable() first")
            return
        if np.any(np.abs(i) > self.current_limit_A + 1e-9):
            raise DeviceError(f"sim: {np.max(np.abs(i)):.3f} A exceeds the {self.current_limit_A:g} A limit")
        self.applied_A = i.copy()
        self.history.append(self.applied_A)

    def read_currents(self) -> np.ndarray:
        out = self.applied_A.copy()
        if self.readback_noise_A > 0:
            out = out + self.readback_noise_A * self.rng.standard_normal(self.n_coils)
        return out

    def disable(self) -> None:
        self.applied_A = np.zeros(self.n_coils)
        self.enabled = False


class DryRunDriver(CoilDriver):
    """Logs every command (logger ``magsuture.servo.drivers``, level INFO) and sends nothing.

    Attributes
    ----------
    commands : list of str
        Every command as the serial protocol would have sent it.
    """

    name = "dry-run"

    def __init__(self, n_coils: int = 4) -> None:
        self.n_coils = int(n_coils)
        self.commands: list[str] = []

    def _record(self, line: str) -> None:
        self.commands.append(line)
        log.info("dry-run: %s", line)

    def open(self) -> str:
        self._record("PING")
        return "dry-run (nothing is sent)"

    def enable(self) -> None:
        self._record("EN 1")

    def set_currents(self, currents_A: np.ndarray) -> None:
        self._record("SET " + format_currents(_check_currents(currents_A, self.n_coils, self.name)))

    def read_currents(self) -> None:
        return None

    def disable(self) -> None:
        self._record("EN 0")


def format_currents(currents_A: np.ndarray) -> str:
    """Currents as the protocol writes them: space-separated, 4 decimals (0.1 mA)."""
    return " ".join(f"{float(c):.4f}" for c in currents_A)


def parse_currents(fields: list[str], n_coils: int, what: str) -> np.ndarray:
    """``n_coils`` decimal numbers from protocol fields; DeviceError naming ``what`` otherwise."""
    if len(fields) != n_coils:
        raise DeviceError(f"{what}: expected {n_coils} currents; got {len(fields)} ({' '.join(fields)!r})")
    try:
        values = np.array([float(f) for f in fields])
    except ValueError:
        raise DeviceError(f"{what}: currents are not numbers: {' '.join(fields)!r}") from None
    if not np.all(np.isfinite(values)):
        raise DeviceError(f"{what}: non-finite currents {' '.join(fields)!r}")
    return values


class SerialDriver(CoilDriver):
    """A coil amplifier on a serial port speaking the ``msx-coil`` line protocol (docs/coil-protocol.md).

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, ``COM3``) or a pyserial URL (``socket://host:port``).
    baudrate : int
    timeout_s : float
        Longest wait for one reply; no reply in time raises DeviceError.
    n_coils : int
        Coils expected; the device's ``PONG`` must agree.
    watchdog_ms : int
        Asked of the device at :meth:`enable`: it zeros and disables its outputs when no
        command arrives for this long (protects the needle if this process dies). 0 turns it off.
    serial_factory : callable or None
        ``factory(port, baudrate=, timeout=, write_timeout=)`` returning a pyserial-like object;
        default :func:`serial.serial_for_url`.
    """

    name = "serial"

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 115200,
        timeout_s: float = 0.2,
        n_coils: int = 4,
        watchdog_ms: int = 500,
        serial_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.port = str(port)
        self.baudrate = int(baudrate)
        self.timeout_s = float(timeout_s)
        self.n_coils = int(n_coils)
        self.watchdog_ms = int(watchdog_ms)
        self._factory = serial_factory
        self._serial: Any = None
        self.identity = ""

    # -- transport -------------------------------------------------------------------------
    def _connect(self) -> None:
        factory = self._factory
        if factory is None:
            import serial  # pyserial

            factory = serial.serial_for_url
        try:
            self._serial = factory(self.port, baudrate=self.baudrate, timeout=self.timeout_s, write_timeout=self.timeout_s)
        except Exception as exc:  # noqa: BLE001 - pyserial raises SerialException/OSError/ValueError
            raise DeviceError(f"serial port {self.port}: cannot be opened ({exc}); is the amplifier connected?") from None

    def command(self, line: str) -> str:
        """Send one command line and return the device's reply line (without the newline).

        Raises
        ------
        DeviceError
            No reply within ``timeout_s``, the port failed, or the device answered ``ERR ...``.
        """
        if self._serial is None:
            raise DeviceError(f"serial port {self.port}: not open")
        try:
            # Drop anything stale (a late reply to a timed-out command) so replies stay paired.
            self._serial.reset_input_buffer()
            self._serial.write((line + "\n").encode("ascii"))
            self._serial.flush()
            raw = self._serial.readline()
        except Exception as exc:  # noqa: BLE001 - SerialException, SerialTimeoutException, OSError
            raise DeviceError(f"serial port {self.port}: '{line.split()[0]}' failed: {exc}") from None
        if not raw.endswith(b"\n"):
            raise DeviceError(f"serial port {self.port}: no answer to '{line.split()[0]}' within {self.timeout_s:g} s")
        reply = raw.decode("ascii", errors="replace").strip()
        if reply.startswith("ERR"):
            raise DeviceError(f"serial port {self.port}: device refused '{line}': {reply}")
        return reply

    def _expect_ok(self, line: str) -> None:
        reply = self.command(line)
        if reply != "OK":
            raise DeviceError(f"serial port {self.port}: expected 'OK' to '{line.split()[0]}'; got {reply!r}")

    # -- CoilDriver ------------------------------------------------------------------------
    def open(self) -> str:
        self._connect()
        reply = self.command("PING")
        fields = reply.split()
        if len(fields) < 4 or fields[0] != "PONG" or fields[1] != PROTOCOL_NAME:
            self.close()
            raise DeviceError(f"serial port {self.port}: not an {PROTOCOL_NAME} device (PING answered {reply!r})")
        if fields[2] != str(PROTOCOL_VERSION):
            self.close()
            raise DeviceError(f"serial port {self.port}: protocol version {fields[2]}; this msx speaks {PROTOCOL_VERSION}")
        if fields[3] != str(self.n_coils):
            self.close()
            raise DeviceError(f"serial port {self.port}: the device drives {fields[3]} coils; expected {self.n_coils}")
        self.identity = reply
        return reply

    def enable(self) -> None:
        self._expect_ok(f"WDOG {self.watchdog_ms}")
        self._expect_ok("EN 1")

    def set_currents(self, currents_A: np.ndarray) -> None:
        self._expect_ok("SET " + format_currents(_check_currents(currents_A, self.n_coils, self.name)))

    def read_currents(self) -> np.ndarray:
        reply = self.command("GET")
        fields = reply.split()
        if not fields or fields[0] != "I":
            raise DeviceError(f"serial port {self.port}: expected 'I ...' to 'GET'; got {reply!r}")
        return parse_currents(fields[1:], self.n_coils, f"serial port {self.port}")

    def disable(self) -> None:
        self._expect_ok("EN 0")

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            finally:
                self._serial = None


class GuardedDriver(CoilDriver):
    """Run every call of another driver on a worker thread and give up after ``timeout_s``.

    A call that does not return in time raises DeviceError; the worker stays
    busy with it, and later calls queue behind it (so a zeroing command still
    reaches a device that recovers). The worker is a daemon thread: a driver
    hung for good cannot keep the process from exiting.

    Parameters
    ----------
    driver : CoilDriver or duck-typed equivalent
    timeout_s : float
    inline : bool
        Call the driver directly, without a thread or a time limit (only for a
        simulated amplifier in simulated time, where the wall clock means
        nothing and a busy computer must not look like a hung device); faults
        are still turned into DeviceError.
    """

    def __init__(self, driver: Any, timeout_s: float = 0.25, *, inline: bool = False) -> None:
        self.inner = driver
        self.name = str(getattr(driver, "name", type(driver).__name__))
        self.n_coils = int(getattr(driver, "n_coils", 4))
        self.timeout_s = float(timeout_s)
        self.inline = bool(inline)
        self._jobs: queue.Queue = queue.Queue()
        self._worker: threading.Thread | None = None
        if not self.inline:
            self._worker = threading.Thread(target=self._run, name=f"coil-driver-{self.name}", daemon=True)
            self._worker.start()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            fn, args, box, done = job
            try:
                box["value"] = fn(*args)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
                box["error"] = exc
            done.set()

    def call(self, method: str, *args: Any, timeout_s: float | None = None) -> Any:
        """Call ``driver.<method>(*args)`` with a time limit; DeviceError on timeout or a driver fault."""
        limit = self.timeout_s if timeout_s is None else float(timeout_s)
        box: dict[str, Any] = {}
        if self.inline:
            try:
                box["value"] = getattr(self.inner, method)(*args)
            except Exception as exc:  # noqa: BLE001 - mapped below, as from the worker
                box["error"] = exc
        else:
            done = threading.Event()
            self._jobs.put((getattr(self.inner, method), args, box, done))
            if not done.wait(limit):
                raise DeviceError(f"coil driver '{self.name}': {method} did not answer within {limit:g} s")
        if "error" in box:
            err = box["error"]
            if isinstance(err, DeviceError):
                raise err
            if isinstance(err, (KeyboardInterrupt, SystemExit)):
                raise err
            raise DeviceError(f"coil driver '{self.name}': {method} failed: {type(err).__name__}: {err}") from err
        return box.get("value")

    def open(self) -> str:
        return str(self.call("open"))

    def enable(self) -> None:
        self.call("enable")

    def set_currents(self, currents_A: np.ndarray, *, timeout_s: float | None = None) -> None:
        self.call("set_currents", np.asarray(currents_A, dtype=float), timeout_s=timeout_s)

    def read_currents(self, *, timeout_s: float | None = None) -> np.ndarray | None:
        value = self.call("read_currents", timeout_s=timeout_s)
        return None if value is None else np.asarray(value, dtype=float)

    def disable(self, *, timeout_s: float | None = None) -> None:
        self.call("disable", timeout_s=timeout_s)

    def close(self, *, timeout_s: float | None = None) -> None:
        try:
            self.call("close", timeout_s=timeout_s)
        finally:
            if self._worker is not None:
                self._jobs.put(None)


def load_driver_plugin(spec: str, options: Mapping[str, Any] | None = None) -> Any:
    """Instantiate a lab's own driver from ``package.module:Class``.

    The class is called with ``options`` as keyword arguments and must provide
    :data:`DRIVER_METHODS` (subclassing :class:`CoilDriver` is the easy way).

    Raises
    ------
    InputError
        The spec is malformed, the module or class is missing, or the class
        lacks a method; the message names which.
    """
    module_name, sep, class_name = spec.partition(":")
    if not sep or not module_name or not class_name.isidentifier():
        raise InputError(f"--driver {spec!r}: expected 'sim', 'dry-run', 'serial:PORT' or 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"--driver {spec!r}: cannot import module '{module_name}' ({exc})") from None
    cls = getattr(module, class_name, None)
    if cls is None or not callable(cls):
        raise InputError(f"--driver {spec!r}: module '{module_name}' has no class '{class_name}'")
    missing = [m for m in DRIVER_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise InputError(f"--driver {spec!r}: {class_name} lacks {', '.join(missing)} (see magsuture.servo.drivers.CoilDriver)")
    try:
        driver = cls(**dict(options or {}))
    except TypeError as exc:
        raise InputError(f"--driver {spec!r}: {class_name}({', '.join(options or {})}) failed: {exc}") from None
    if not isinstance(getattr(driver, "n_coils", 4), int):
        raise InputError(f"--driver {spec!r}: {class_name}.n_coils must be an int")
    return driver

