"""Coil drivers: the serial line protocol over a pty, timeouts, dry-run, plugins."""

import time

import numpy as np
import pytest

from magsuture.errors import DeviceError, InputError
from magsuture.servo.drivers import (
    CoilDriver,
    DryRunDriver,
    GuardedDriver,
    SerialDriver,
    SimDriver,
    format_currents,
    load_driver_plugin,
    parse_currents,
)
from magsuture.servo.emulator import EmulatorFaults, open_pty_emulator


@pytest.fixture
def device():
    emulator, port = open_pty_emulator()
    yield emulator, port
    emulator.stop()


def test_serial_protocol_round_trips_over_a_pty(device):
    emulator, port = device
    driver = SerialDriver(port, timeout_s=0.5, watchdog_ms=0)
    assert driver.open() == "PONG msx-coil 1 4"
    np.testing.assert_array_equal(driver.read_currents(), 0.0)
    driver.enable()
    currents = np.array([1.25, -2.5, 0.1234, 9.9999])
    driver.set_currents(currents)
    np.testing.assert_allclose(emulator.outputs_A, currents)
    np.testing.assert_allclose(driver.read_currents(), currents)
    driver.disable()
    assert not emulator.enabled
    np.testing.assert_array_equal(emulator.outputs_A, 0.0)
    driver.close()
    assert emulator.log == ["PING", "GET", "WDOG 0", "EN 1", "SET 1.2500 -2.5000 0.1234 9.9999", "GET", "EN 0"]


def test_device_refusals_become_device_errors(device):
    emulator, port = device
    driver = SerialDriver(port, timeout_s=0.5)
    driver.open()
    with pytest.raises(DeviceError, match="ERR disabled"):
        driver.set_currents(np.array([1.0, 0, 0, 0]))
    driver.enable()
    with pytest.raises(DeviceError, match="ERR limit 10 A"):
        driver.set_currents(np.array([10.5, 0, 0, 0]))
    with pytest.raises(DeviceError, match="finite"):
        driver.set_currents(np.array([np.nan, 0, 0, 0]))
    driver.close()


def test_a_silent_device_times_out(device):
    emulator, port = device
    emulator.faults.silent = True
    driver = SerialDriver(port, timeout_s=0.1)
    start = time.monotonic()
    with pytest.raises(DeviceError, match=r"no answer to 'PING' within 0.1 s"):
        driver.open()
    assert time.monotonic() - start < 1.0


def test_wrong_device_or_coil_count_is_refused():
    emulator, port = open_pty_emulator(n_coils=3)
    try:
        with pytest.raises(DeviceError, match="drives 3 coils; expected 4"):
            SerialDriver(port, timeout_s=0.5).open()
    finally:
        emulator.stop()


def test_missing_port_names_the_port():
    with pytest.raises(DeviceError, match="/dev/nonexistent-msx: cannot be opened"):
        SerialDriver("/dev/nonexistent-msx").open()


def test_device_watchdog_zeros_when_the_host_goes_quiet(device):
    emulator, port = device
    driver = SerialDriver(port, timeout_s=0.5, watchdog_ms=100)
    driver.open()
    driver.enable()
    driver.set_currents(np.array([1.0, 2.0, 3.0, 4.0]))
    time.sleep(0.3)
    assert emulator.watchdog_trips == 1 and not emulator.enabled
    np.testing.assert_array_equal(emulator.outputs_A, 0.0)
    driver.close()


def test_a_late_reply_does_not_pair_with_the_next_command(device):
    emulator, port = device
    driver = SerialDriver(port, timeout_s=0.1, watchdog_ms=0)
    driver.open()
    driver.enable()
    emulator.faults.hang_s = 0.2
    with pytest.raises(DeviceError, match="no answer to 'SET'"):
        driver.set_currents(np.array([1.0, 0, 0, 0]))
    emulator.faults.hang_s = 0.0
    time.sleep(0.3)  # the late OK arrives and must be dropped
    np.testing.assert_allclose(driver.read_currents(), [1.0, 0, 0, 0])
    driver.close()


def test_protocol_number_format():
    assert format_currents(np.array([1, -0.00004, 2.5, 10])) == "1.0000 -0.0000 2.5000 10.0000"
    np.testing.assert_allclose(parse_currents(["1", "-2.5", "0", "3e-1"], 4, "x"), [1, -2.5, 0, 0.3])
    with pytest.raises(DeviceError, match="expected 4 currents; got 3"):
        parse_currents(["1", "2", "3"], 4, "x")
    with pytest.raises(DeviceError, match="not numbers"):
        parse_currents(["1", "2", "three", "4"], 4, "x")


class _Hanging(SimDriver):
    def set_currents(self, currents_A):
        time.sleep(0.5)
        super().set_currents(currents_A)


def test_guard_bounds_a_hanging_call_and_later_calls_still_arrive():
    inner = _Hanging()
    inner.enable()
    guard = GuardedDriver(inner, timeout_s=0.05)
    with pytest.raises(DeviceError, match="set_currents did not answer within 0.05 s"):
        guard.set_currents(np.ones(4))
    guard.set_currents(np.zeros(4), timeout_s=2.0)  # queued behind the hung call, then done
    np.testing.assert_array_equal(inner.applied_A, 0.0)
    assert [list(h) for h in inner.history] == [[1, 1, 1, 1], [0, 0, 0, 0]]
    guard.close()


def test_guard_wraps_foreign_exceptions():
    class Broken(SimDriver):
        def read_currents(self):
            raise OSError("cable pulled")

    guard = GuardedDriver(Broken(), timeout_s=0.5)
    with pytest.raises(DeviceError, match="read_currents failed: OSError: cable pulled"):
        guard.read_currents()
    guard.close()


def test_sim_driver_refuses_like_an_amplifier():
    d = SimDriver(current_limit_A=10.0)
    with pytest.raises(DeviceError, match="disabled"):
        d.set_currents(np.ones(4))
    d.enable()
    with pytest.raises(DeviceError, match="exceeds"):
        d.set_currents(np.array([11.0, 0, 0, 0]))
    d.set_currents(np.array([1.0, 2, 3, 4]))
    d.disable()
    np.testing.assert_array_equal(d.applied_A, 0.0)


def test_dry_run_records_the_commands_it_would_send():
    d = DryRunDriver()
    d.open()
    d.enable()
    d.set_currents(np.array([1.0, 0, -1, 0.5]))
    assert d.read_currents() is None
    d.disable()
    assert d.commands == ["PING", "EN 1", "SET 1.0000 0.0000 -1.0000 0.5000", "EN 0"]


class PluginDriver(CoilDriver):
    """A lab's amplifier, loaded by ``tests.test_servo_drivers:PluginDriver``-style specs."""

    name = "plugin"

    def __init__(self, gain=1.0):
        self.gain = gain
        self.sent = []

    def enable(self):
        pass

    def set_currents(self, currents_A):
        self.sent.append(np.asarray(currents_A) * self.gain)

    def read_currents(self):
        return self.sent[-1] if self.sent else np.zeros(4)

    def disable(self):
        pass


def test_plugin_loading(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "lab_amp", sys.modules[__name__])
    driver = load_driver_plugin("lab_amp:PluginDriver", {"gain": 2.0})
    assert isinstance(driver, PluginDriver) and driver.gain == 2.0
    with pytest.raises(InputError, match="cannot import module 'no_such_lab_module'"):
        load_driver_plugin("no_such_lab_module:Amp")
    with pytest.raises(InputError, match="has no class 'Nope'"):
        load_driver_plugin("lab_amp:Nope")
    with pytest.raises(InputError, match="lacks open, enable, set_currents"):
        load_driver_plugin("lab_amp:EmulatorFaults")
    with pytest.raises(InputError, match="expected 'sim', 'dry-run'"):
        load_driver_plugin("justaname")
    with pytest.raises(InputError, match="failed"):
        load_driver_plugin("lab_amp:PluginDriver", {"volts": 3})


