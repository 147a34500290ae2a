"""What ``pip install .`` gives a lab: every import declared, nothing declared unused, the shipped model inside (#29 item 18)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = [REPO / "lib" / "magsuture", REPO / "magsuture_cli"]

# A distribution's import name where the two differ.
IMPORT_NAME = {"opencv-python-headless": "cv2", "scikit-learn": "sklearn", "pyyaml": "yaml", "pyserial": "serial"}


def _dependencies() -> dict[str, str]:
    """``{import name: requirement}`` of the project's run-time dependencies."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    out = {}
    for requirement in project["dependencies"]:
        dist = re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0].lower()
        out[IMPORT_NAME.get(dist, dist.replace("-", "_"))] = requirement
    return out


def _imported_top_level_modules() -> set[str]:
    names: set[str] = set()
    for root in SOURCES:
        for file in root.rglob("*.py"):
            for node in ast.walk(ast.parse(file.read_text(), filename=str(file))):
                if isinstance(node, ast.Import):
                    names.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names.add(node.module.split(".")[0])
    return names


def test_every_third_party_import_is_declared_and_every_dependency_is_used():
    imported = _imported_top_level_modules()
    stdlib = set(sys.stdlib_module_names)
    ours = {"magsuture", "magsuture_cli"}
    declared = _dependencies()
    # Optional at run time and imported inside a try (named in the error when missing), or the test extras.
    optional = {"playwright", "pytest", "hypothesis"}
    undeclared = sorted(imported - stdlib - ours - set(declared) - optional)
    assert not undeclared, f"imported but not in pyproject's dependencies: {undeclared}"
    unused = sorted(set(declared) - imported)
    assert not unused, f"declared but never imported: {[declared[n] for n in unused]}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = tmp_path_factory.mktemp("build")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation", "-q", "-w", str(out)],
                       cwd=build, capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "No module named pip" in r.stderr:
        pytest.skip("no pip in this interpreter")
    assert r.returncode == 0, r.stderr
    (whl,) = out.glob("*.whl")
    return whl


def test_the_wheel_ships_the_default_model_and_the_rigs(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for part in ("model.yaml", "weights.pt"):
        assert f"magsuture/data/models/msx-fast-sim/{part}" in names
    assert "magsuture/data/rigs/default.yaml" in names
    assert not any("checkpoint" in n for n in names)  # a training checkpoint is not shipped


def test_an_installed_wheel_finds_its_model_without_the_checkout(wheel, tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # -S: no site-packages, so no editable finder leads back to the checkout; the venv's
    # libraries come after the installed wheel on the path.
    site_packages = sysconfig.get_paths()["purelib"]
    code = ("import magsuture, magsuture.models_dir as m; from magsuture.nn.io import read_model_card; "
            "d = m.resolve_model_dir(None); print(magsuture.__file__); print(d); print(read_model_card(d).input_size)")
    r = subprocess.run([sys.executable, "-S", "-c", f"import sys; sys.path[:0] = [{str(target)!r}, {site_packages!r}]; {code}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    module_file, model_dir, _ = r.stdout.splitlines()
    assert module_file.startswith(str(target)) and model_dir.startswith(str(target))
