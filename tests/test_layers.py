"""The house's floors: each package of msx imports only packages on the floors below it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

LIB = Path(__file__).resolve().parents[1] / "lib" / "magsuture"

# Lowest first. A package may import its own modules and any package on a lower floor, never one on its
# own floor or above: the network sits below the localizer and knows neither it nor the metrics; the
# metrics read everything and nothing reads them.
FLOORS = [
    {"errors", "normalization", "__version__"},
    {"geometry", "video", "models_dir"},
    {"formats"},
    {"rig", "calib", "project"},
    {"nn"},
    {"localize"},
    {"masks", "control", "sim"},
    {"build_dataset", "annotate", "servo"},
    {"metrics"},
]
FLOOR = {unit: level for level, units in enumerate(FLOORS) for unit in units}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports() -> list[tuple[str, str, str]]:
    """(importing file, its unit, imported unit) for every import of msx, lazy ones included."""
    found = []
    for path in LIB.rglob("*.py"):
        rel = path.relative_to(LIB.parent).with_suffix("")
        unit = _unit(".".join(rel.parts)) if len(rel.parts) > 1 else "magsuture"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "magsuture":
                targets = [a.name for a in node.names] if node.module == "magsuture" else [_unit(node.module)]
            elif isinstance(node, ast.Import):
                targets = [_unit(a.name) for a in node.names if a.name.startswith("magsuture.")]
            else:
                continue
            found += [(str(rel), unit, t) for t in targets if t != unit]
    return found


def test_every_package_has_a_floor() -> None:
    units = {p.stem if p.is_file() else p.name for p in LIB.iterdir() if (p.suffix == ".py" or (p / "__init__.py").is_file())}
    missing = sorted(units - set(FLOOR) - {"__init__", "__main__"})
    assert not missing, f"packages without a floor in tests/test_layers.py: {missing}"


@pytest.mark.parametrize("edge", _imports(), ids=lambda e: f"{e[0]}->{e[2]}")
def test_imports_go_down(edge: tuple[str, str, str]) -> None:
    where, unit, target = edge
    if unit == "magsuture":
        return  # the package's own __init__ may name anything
    assert FLOOR[target] < FLOOR[unit], (
        f"{where} ({unit}, floor {FLOOR[unit]}) imports {target} (floor {FLOOR[target]}): imports go down the floors only")
