"""Tests of the ``msx`` command line (run as a subprocess, as a user would) and of the import rules."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

import magsuture
from magsuture.formats.dish import read_dish
from magsuture.video import VideoWriter

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def msx(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``msx ARGS`` through ``python -m magsuture_cli.main`` (which calls ``main()``)."""
    return subprocess.run(
        [sys.executable, "-m", "magsuture_cli.main", *args],
        cwd=cwd or REPO, env=ENV, capture_output=True, text=True, timeout=timeout,
    )


def python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout)


def dish_png(path: Path, *, center=(318.6, 262.35), radius=221.4, size=(640, 512), seed=0) -> Path:
    """A synthetic dish photo: an anti-aliased bright disc whose 50 % edge is the known circle."""
    w, h = size
    d = np.hypot(np.arange(w)[None, :] - center[0], np.arange(h)[:, None] - center[1])
    gray = 60 + 110 * np.clip(radius - d + 0.5, 0, 1)
    gray = gray + np.random.default_rng(seed).normal(0, 3, gray.shape)
    img = np.repeat(np.clip(np.round(gray), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    assert cv2.imwrite(str(path), img)
    return path


def files_in(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# -- the root command -----------------------------------------------------------------

def test_help_lists_commands():
    r = msx("--help")
    assert r.returncode == 0, r.stderr
    assert "calibrate-dish" in r.stdout and "system" in r.stdout
    assert "Usage: msx" in r.stdout


def test_help_imports_no_heavy_module():
    """``msx --help`` builds its help without importing torch (or any subcommand, or cv2/h5py)."""
    r = python(textwrap.dedent(
        """
        import contextlib, io, sys
        from magsuture_cli.main import main
        with contextlib.redirect_stdout(io.StringIO()) as out:
            code = main(["--help"])
        assert code == 0 and "calibrate-dish" in out.getvalue()
        heavy = ("torch", "cv2", "h5py", "magsuture_cli.calibrate_dish", "magsuture_cli.system")
        print("loaded:", ",".join(m for m in heavy if m in sys.modules))
        print("torch" in sys.modules)
        """
    ))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[-1] == "False", r.stdout
    assert lines[-2].strip() == "loaded:", r.stdout


def test_every_subcommand_help_runs():
    r = python(textwrap.dedent(
        """
        import contextlib, io
        from magsuture_cli.main import COMMANDS, main
        for name in sorted(COMMANDS):
            with contextlib.redirect_stdout(io.StringIO()) as out:
                code = main([name, "--help"])
            assert code == 0, (name, code)
            assert "Usage: msx " + name in out.getvalue(), out.getvalue()
            print("ok", name)
        """
    ))
    assert r.returncode == 0, r.stderr
    assert "ok calibrate-dish" in r.stdout and "ok system" in r.stdout


def test_version():
    r = msx("--version")
    assert r.returncode == 0
    assert r.stdout.strip() == f"msx, version {magsuture.__version__}"


def test_unknown_command_is_usage_error():
    r = msx("no-such-command")
    assert r.returncode == 2
    assert "No such command" in r.stderr and "no-such-command" in r.stderr
    assert r.stdout == ""


def test_system_prints_versions():
    r = msx("system")
    assert r.returncode == 0, r.stderr
    heads = [line.split()[0] for line in r.stdout.splitlines() if line.strip()]
    for name in ("msx", "python", "torch"):
        assert name in heads, r.stdout
    assert f"msx        {magsuture.__version__}" in r.stdout


# -- calibrate-dish -----------------------------------------------------------------

def test_calibrate_dish_on_png(tmp_path):
    src = dish_png(tmp_path / "dish.png")
    out = tmp_path / "calib" / "dish.yaml"
    preview = tmp_path / "preview.png"
    r = msx("calibrate-dish", str(src), "--out", str(out), "--preview", str(preview))
    assert r.returncode == 0, r.stderr
    dish = read_dish(out)
    ce = float(np.hypot(dish.center_px[0] - 318.6, dish.center_px[1] - 262.35))
    re = dish.radius_px - 221.4
    print(f"\n  msx calibrate-dish: centre error {ce:.3f} px, radius error {re:+.3f} px")
    assert ce < 1.0 and abs(re) < 1.0
    assert dish.image_size == (640, 512) and dish.quality is not None and dish.quality > 0.45
    img = cv2.imread(str(preview))
    assert img is not None and img.shape == (512, 640, 3)
    assert "dish: centre" in r.stdout and "radius" in r.stdout
    assert str(out) in r.stderr


def test_calibrate_dish_default_outputs_beside_source(tmp_path):
    src = dish_png(tmp_path / "trial.png")
    r = msx("calibrate-dish", "trial.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert files_in(tmp_path) == ["trial.dish.png", "trial.dish.yaml", "trial.png"]
    assert read_dish(tmp_path / "trial.dish.yaml").radius_px == pytest.approx(221.4, abs=1.0)
    assert src.exists()


def test_calibrate_dish_on_video(tmp_path):
    """On a video the median of frames removes a moving dark blob (the needle) before fitting."""
    center, radius = (318.6, 262.35), 221.4
    base = cv2.imread(str(dish_png(tmp_path / "base.png", center=center, radius=radius)))
    video = tmp_path / "clip.mp4"
    with VideoWriter(video, 30.0, (640, 512)) as w:
        for i in range(9):
            f = base.copy()
            cv2.circle(f, (int(center[0] + radius), 120 + 30 * i), 20, (0, 0, 0), -1)  # moves along the rim
            w.write(f)
    r = msx("calibrate-dish", str(video), "--out", str(tmp_path / "v.yaml"), "--frames", "9")
    assert r.returncode == 0, r.stderr
    dish = read_dish(tmp_path / "v.yaml")
    assert np.hypot(dish.center_px[0] - center[0], dish.center_px[1] - center[1]) < 1.0
    assert abs(dish.radius_px - radius) < 1.0


def test_calibrate_dish_missing_file(tmp_path):
    missing = tmp_path / "nothere.png"
    r = msx("calibrate-dish", str(missing), "--out", str(tmp_path / "d.yaml"))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(missing) in lines[0] and lines[0].startswith("msx: error:")
    assert files_in(tmp_path) == []


def test_calibrate_dish_no_dish_writes_nothing(tmp_path):
    src = tmp_path / "blank.png"
    rng = np.random.default_rng(1)
    cv2.imwrite(str(src), np.clip(rng.normal(128, 20, (512, 640, 3)), 0, 255).astype(np.uint8))
    r = msx("calibrate-dish", str(src), "--out", str(tmp_path / "d.yaml"), "--preview", str(tmp_path / "p.png"))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and ("no convincing" in lines[0] or "no circular" in lines[0]), r.stderr
    assert files_in(tmp_path) == ["blank.png"]


def test_calibrate_dish_manual_center_skips_detection(tmp_path):
    src = tmp_path / "grey.png"
    cv2.imwrite(str(src), np.full((240, 320, 3), 128, np.uint8))  # nothing to detect
    out = tmp_path / "d.yaml"
    r = msx("calibrate-dish", str(src), "--out", str(out), "--center", "150.5", "120.25", "--radius", "100",
            "--diameter-mm", "90")
    assert r.returncode == 0, r.stderr
    dish = read_dish(out)
    assert dish.center_px == (150.5, 120.25) and dish.radius_px == 100.0 and dish.diameter_mm == 90.0
    assert dish.quality is None and dish.method == "manual" and dish.image_size == (320, 240)
    assert "given by hand" in r.stdout
    assert (tmp_path / "d.png").exists()


def test_calibrate_dish_center_without_radius_is_usage_error(tmp_path):
    src = dish_png(tmp_path / "dish.png")
    r = msx("calibrate-dish", str(src), "--out", str(tmp_path / "d.yaml"), "--center", "10", "10")
    assert r.returncode == 2
    assert "--center" in r.stderr and "--radius" in r.stderr
    assert files_in(tmp_path) == ["dish.png"]


def test_calibrate_dish_refuses_zero_frames(tmp_path):
    src = dish_png(tmp_path / "dish.png")
    env = {**ENV, "TMPDIR": str(tmp_path)}  # a crash log, if any, stays in tmp_path
    r = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "calibrate-dish", str(src), "--frames", "0",
                        "--out", str(tmp_path / "d.yaml")], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode in (1, 2) and "internal error" not in r.stderr, r.stderr
    assert "frames" in r.stderr


def test_calibrate_dish_center_outside_image(tmp_path):
    src = tmp_path / "grey.png"
    cv2.imwrite(str(src), np.full((240, 320, 3), 128, np.uint8))
    r = msx("calibrate-dish", str(src), "--out", str(tmp_path / "d.yaml"), "--center", "900", "10", "--radius", "50")
    assert r.returncode == 1
    assert "outside" in r.stderr and str(src) in r.stderr
    assert files_in(tmp_path) == ["grey.png"]


# -- import rules -------------------------------------------------------------------

_GUARD = textwrap.dedent(
    r"""
    import importlib, importlib.abc, os, pkgutil, sys

    BLOCKED = ("click", "rich", "tqdm", "torch")

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"BLOCKED import of {name!r}")
            return None

    sys.meta_path.insert(0, Blocker())
    root, package = sys.argv[1], sys.argv[2]
    skip = package + ".nn"  # the network code is the one place allowed to import torch

    def walk(directory, prefix):
        # A filesystem walk: packages need not be imported to be listed, and the skipped one is never touched.
        for info in pkgutil.iter_modules([directory], prefix):
            if info.name == skip:
                continue
            yield info.name
            if info.ispkg:
                yield from walk(os.path.join(directory, info.name.rsplit(".", 1)[1]), info.name + ".")

    imported, missing, failed = [], [], []
    for name in [package, *walk(root, package + ".")]:
        try:
            importlib.import_module(name)
            imported.append(name)
        except ModuleNotFoundError as exc:
            # A sibling module another part has not written yet: not this rule's concern.
            if exc.name and exc.name.startswith(package + ".") and "BLOCKED" not in str(exc):
                missing.append(f"{name} (needs {exc.name})")
            else:
                failed.append(f"{name}: {exc}")
        except Exception as exc:
            failed.append(f"{name}: {exc.__class__.__name__}: {exc}")
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    print("IMPORTED", " ".join(imported))
    print("MISSING", " ".join(missing))
    print("FAILED", " | ".join(failed))
    print("LEAKED", " ".join(leaked))
    """
)


def run_guard(root: Path, package: str, cwd: Path, pythonpath: str | None = None) -> dict[str, str]:
    env = dict(ENV)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    r = subprocess.run([sys.executable, "-c", _GUARD, str(root), package], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    return {line.split(" ", 1)[0]: (line.split(" ", 1) + [""])[1] for line in r.stdout.splitlines()}


def test_core_library_imports_without_cli_and_torch():
    out = run_guard(REPO / "lib" / "magsuture", "magsuture", REPO)
    imported = out["IMPORTED"].split()
    print(f"\n  imported without click/rich/tqdm/torch: {', '.join(imported)}")
    if out["MISSING"]:
        print(f"  skipped (a sibling module not written yet): {out['MISSING']}")
    assert out["FAILED"] == "", f"modules that need a blocked import or fail: {out['FAILED']}"
    assert out["LEAKED"] == ""
    for name in ("magsuture", "magsuture.geometry", "magsuture.errors", "magsuture.calib", "magsuture.video",
                 "magsuture.formats.common", "magsuture.formats.h5common", "magsuture.formats.dish",
                 "magsuture.formats.labels", "magsuture.formats.poses", "magsuture.formats.dataset",
                 "magsuture.formats.servo_log", "magsuture.formats.path"):
        assert name in imported, name
    assert not any(n == "magsuture.nn" or n.startswith("magsuture.nn.") for n in imported)


def test_import_guard_catches_a_blocked_import(tmp_path):
    """The guard itself can fail: modules importing torch or click are reported; nn is skipped."""
    pkg = tmp_path / "msxguardprobe"
    (pkg / "nn").mkdir(parents=True)
    (pkg / "sub").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ok.py").write_text("import numpy\n")
    (pkg / "nn" / "__init__.py").write_text("import torch\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "uses_torch.py").write_text("import torch.nn\n")
    (pkg / "sub" / "uses_click.py").write_text("from click import echo\n")
    (pkg / "sub" / "needs_later.py").write_text("import msxguardprobe.not_written_yet\n")
    out = run_guard(pkg, "msxguardprobe", tmp_path, pythonpath=str(tmp_path))
    assert out["IMPORTED"].split() == ["msxguardprobe", "msxguardprobe.ok", "msxguardprobe.sub"]
    failed = out["FAILED"]
    assert "msxguardprobe.sub.uses_torch: ImportError: BLOCKED import of 'torch'" in failed
    assert "msxguardprobe.sub.uses_click" in failed and "BLOCKED import of 'click'" in failed
    assert "msxguardprobe.nn" not in failed
    assert out["MISSING"] == "msxguardprobe.sub.needs_later (needs msxguardprobe.not_written_yet)"
    assert "needs_later" not in failed


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP", "SIGQUIT", "SIGINT"])
def test_a_stop_signal_is_an_interruption_with_exit_128_plus_n(tmp_path, name):
    """A scheduler's stop, a closed terminal, Ctrl-\\ and Ctrl-C take one path: exit 128 + N, the signal named."""
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import time, magsuture_cli.main as m, click\n"
        "@click.command('sleep')\n"
        "def c():\n"
        "    print('ready', flush=True); time.sleep(30)\n"
        "import types; mod = types.ModuleType('sleepcmd'); mod.command = c\n"
        "import sys; sys.modules['sleepcmd'] = mod; m.COMMANDS['sleep'] = ('sleepcmd', 'test')\n"
        "sys.exit(m.main(['sleep']))\n"
    )
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    p.send_signal(getattr(signal, name))
    out, err = p.communicate(timeout=20)
    assert p.returncode == 128 + getattr(signal, name)
    assert f"interrupted ({name})" in err
    assert "interrupted" in err
