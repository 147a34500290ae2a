"""A coil amplifier that speaks ``docs/coil-protocol.md``, played on a file descriptor (a pty's master).

It is the protocol's reference implementation: the tests run :class:`~magsuture.servo.drivers.SerialDriver`
against it over a pseudo-terminal, and a lab can run it to try ``msx servo --driver serial:PORT``
without hardware (``python -m magsuture.servo.emulator`` prints the port to use). Faults
can be injected for tests through :class:`EmulatorFaults`.
"""

from __future__ import annotations

import os
import select
import threading
import time
from dataclasses import dataclass

import numpy as np

from magsuture.servo.drivers import PROTOCOL_NAME, PROTOCOL_VERSION, format_currents

__all__ = ["EmulatorFaults", "CoilEmulator", "open_pty_emulator"]


@dataclass
class EmulatorFaults:
    """Misbehaviour to play (mutable: a test may change it while the device runs).

    Attributes
    ----------
    silent : bool
        Read commands but never answer (an unplugged or crashed device).
    hang_s : float
        Sleep this long before answering each command.
    readback_offset_A : float
        Add this to every current ``GET`` reports (a lying or broken sensor).
    """

    silent: bool = False
    hang_s: float = 0.0
    readback_offset_A: float = 0.0


class CoilEmulator:
    """Serve the protocol on ``fd`` from a daemon thread.

    Parameters
    ----------
    fd : int
        A readable and writable file descriptor (the master side of a pty).
    n_coils : int
    current_limit_A : float
    faults : EmulatorFaults or None

    Attributes
    ----------
    outputs_A : numpy.ndarray, shape (K,)
        What the coils carry now.
    enabled : bool
    watchdog_ms : int
    log : list of str
        Every command line received.
    watchdog_trips : int
        How often the watchdog zeroed the outputs.
    """

    def __init__(self, fd: int, *, n_coils: int = 4, current_limit_A: float = 10.0, faults: EmulatorFaults | None = None) -> None:
        self.fd = fd
        self.n_coils = int(n_coils)
        self.current_limit_A = float(current_limit_A)
        self.faults = faults or EmulatorFaults()
        self.outputs_A = np.zeros(self.n_coils)
        self.enabled = False
        self.watchdog_ms = 0
        self.watchdog_trips = 0
        self.log: list[str] = []
        self._last_command = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="coil-emulator", daemon=True)

    def start(self) -> "CoilEmulator":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _zero(self) -> None:
        self.outputs_A = np.zeros(self.n_coils)

    def answer(self, line: str) -> str:
        """The reply to one command line (without newline)."""
        fields = line.split()
        if not fields:
            return "ERR empty command"
        cmd, args = fields[0].upper(), fields[1:]
        if cmd == "PING":
            return f"PONG {PROTOCOL_NAME} {PROTOCOL_VERSION} {self.n_coils}"
        if cmd == "EN":
            if args not in (["0"], ["1"]):
                return "ERR EN takes 0 or 1"
            self.enabled = args == ["1"]
            self._zero()
            return "OK"
        if cmd == "WDOG":
            if len(args) != 1 or not args[0].isdigit():
                return "ERR WDOG takes milliseconds"
            self.watchdog_ms = int(args[0])
            return "OK"
        if cmd == "SET":
            if len(args) != self.n_coils:
                return f"ERR SET takes {self.n_coils} currents"
            try:
                values = np.array([float(a) for a in args])
            except ValueError:
                return "ERR SET currents must be numbers"
            if not np.all(np.isfinite(values)):
                return "ERR SET currents must be finite"
            if np.any(np.abs(values) > self.current_limit_A):
                return f"ERR limit {self.current_limit_A:g} A"
            if not self.enabled and np.any(values != 0):
                return "ERR disabled"
            self.outputs_A = values
            return "OK"
        if cmd == "GET":
            return "I " + format_currents(self.outputs_A + self.faults.readback_offset_A)
        if cmd == "LIM":
            return f"LIM {self.current_limit_A:g}"
        return f"ERR unknown command {cmd}"

    def _serve(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            if self.watchdog_ms and self.enabled and (time.monotonic() - self._last_command) * 1000 > self.watchdog_ms:
                self.enabled = False
                self._zero()
                self.watchdog_trips += 1
            ready, _, _ = select.select([self.fd], [], [], 0.01)
            if not ready:
                continue
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:
                return  # the other side closed
            if not chunk:
                return
            buffer += chunk
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                line = raw.decode("ascii", errors="replace").strip()
                self.log.append(line)
                self._last_command = time.monotonic()
                if self.faults.silent:
                    continue
                if self.faults.hang_s > 0:
                    time.sleep(self.faults.hang_s)
                try:
                    os.write(self.fd, (self.answer(line) + "\n").encode("ascii"))
                except OSError:
                    return


def open_pty_emulator(**kwargs) -> tuple[CoilEmulator, str]:
    """Start an emulator on a new pseudo-terminal; return it and the port path for the driver.

    The pty is put in raw mode so that bytes pass unchanged (no echo, no CR/LF mapping).
    """
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    emulator = CoilEmulator(master, **kwargs).start()
    port = os.ttyname(slave)
    emulator._slave_fd = slave  # keep the slave open so the port stays valid
    return emulator, port


if __name__ == "__main__":  # pragma: no cover - manual tool
    emu, port_path = open_pty_emulator()
    print(f"msx-coil emulator on {port_path}; Ctrl-C to stop", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        emu.stop()
