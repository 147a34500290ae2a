"""Every signal that ends ``msx servo`` zeroes the coils and says which signal it was (#29 item 2).

The command runs as a lab runs it, a process of its own at the wall clock; the test
waits until the coils carry current, sends the signal, and reads the log it left.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from magsuture.formats.servo_log import read_servo_log
from magsuture.servo.safety import Status

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def _msx(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "magsuture_cli.main", *args], cwd=REPO, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


@pytest.fixture(scope="module")
def long_path(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("path") / "long.yaml"
    r = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "plan-path", "waypoints", "-8,0", "8,0", "--speed", "0.5",
                        "--out", str(out)], cwd=REPO, env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return out


def _wait_for_current(log: Path, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until the log holds a row with current in a coil (the path has started)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, proc.communicate()
        if log.exists():
            try:
                rows = read_servo_log(log).log["currents_cmd_A"]
            except Exception:  # noqa: BLE001 - the writer may be between flushes
                rows = np.zeros((0, 4))
            if len(rows) and np.abs(rows).max() > 0:
                return
        time.sleep(0.2)
    pytest.fail("the servo never drove current")


@pytest.mark.parametrize("name", ["SIGHUP", "SIGTERM", "SIGQUIT", "SIGINT"])
def test_a_signal_zeroes_the_coils_and_is_named(tmp_path, long_path, name):
    signum = getattr(signal, name)
    log = tmp_path / "servo.h5"
    # start_new_session: a SIGHUP sent by the test reaches this process only, as when its terminal closes.
    proc = _msx("servo", "--sim", "--path", str(long_path), "--log", str(log), "--localizer", "truth", "--set", "sim.plant=ideal", "--set", "loop.realtime=true",
                start_new_session=True)
    try:
        _wait_for_current(log, proc)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signum, err
    assert f"interrupted ({name})" in err
    result = read_servo_log(log)
    assert np.abs(result.log["currents_cmd_A"]).max() > 0  # the coils were on ...
    np.testing.assert_array_equal(result.log["currents_cmd_A"][-1], 0.0)  # ... and the last command is zero
    assert result.log["status"][-1] == int(Status.INTERRUPTED)
    assert any(name in reason for reason in result.event_reasons), result.event_reasons


def test_a_second_signal_during_the_shutdown_still_leaves_the_zeroing_row(tmp_path, long_path):
    log = tmp_path / "servo.h5"
    proc = _msx("servo", "--sim", "--path", str(long_path), "--log", str(log), "--localizer", "truth", "--set", "sim.plant=ideal", "--set", "loop.realtime=true",
                start_new_session=True)
    try:
        _wait_for_current(log, proc)
        proc.send_signal(signal.SIGHUP)
        proc.send_signal(signal.SIGTERM)  # a service manager's stop right behind the terminal's
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (128 + signal.SIGHUP, 128 + signal.SIGTERM)
    result = read_servo_log(log)
    np.testing.assert_array_equal(result.log["currents_cmd_A"][-1], 0.0)
    assert result.log["status"][-1] == int(Status.INTERRUPTED)
