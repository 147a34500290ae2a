"""docs/options.md: every configuration field documented, and the file as the classes' docstrings make it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("options_doc", ROOT / "scripts" / "options_doc.py")
options_doc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(options_doc)


@pytest.mark.parametrize("section", options_doc.sections(), ids=lambda s: s[2].__name__)
def test_every_field_is_documented(section) -> None:
    _, _, cls, fallback = section
    assert options_doc.undocumented(cls, fallback) == [], f"{cls.__name__}: document these fields in its docstring"


def test_the_document_is_current() -> None:
    assert (ROOT / "docs" / "options.md").read_text() == options_doc.render(), "docs/options.md is stale: run make options"


def test_an_undocumented_field_is_found() -> None:
    import dataclasses

    @dataclasses.dataclass
    class Probe:
        """A probe.

        Parameters
        ----------
        known : int
            Documented.
        """

        known: int = 0
        unknown: int = 1

    assert options_doc.undocumented(Probe) == ["unknown"]
