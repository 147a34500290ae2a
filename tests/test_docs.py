"""The repository's documents: every document the code and the docs cite exists, every link resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [*ROOT.glob("lib/magsuture/**/*.py"), *ROOT.glob("magsuture_cli/*.py"), *ROOT.glob("benchmarks/*.py"),
           *ROOT.glob("lib/magsuture/data/**/*.yaml"), ROOT / "Makefile"]
DOCS = [ROOT / "README.md", ROOT / "BENCHMARKS.md", *ROOT.glob("docs/**/*.md")]
DOC_PATH = re.compile(r"\b((?:docs/)[\w./-]+\.md)")
MD_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
SECTION = re.compile(r"docs/design\.md(?:``)?,\s+\"([^\"]+)\"", re.S)


def _headings(path: Path) -> set[str]:
    return {line.lstrip("#").strip() for line in path.read_text().splitlines() if line.startswith("#")}


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_cited_documents_exist(source: Path) -> None:
    text = source.read_text()
    assert "DESIGN.md" not in text, f"{source}: cites DESIGN.md, which is not in the repository (docs/design.md is)"
    for cited in DOC_PATH.findall(text):
        assert (ROOT / cited).is_file(), f"{source}: cites {cited}, which does not exist"


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_cited_design_sections_exist(source: Path) -> None:
    headings = _headings(ROOT / "docs/design.md")
    for section in SECTION.findall(source.read_text()):
        title = " ".join(section.split())
        assert title in headings, f"{source}: cites docs/design.md section {title!r}; its sections: {sorted(headings)}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc: Path) -> None:
    for target in MD_LINK.findall(doc.read_text()):
        if "://" in target or target.startswith("mailto:"):
            continue
        assert (doc.parent / target).exists(), f"{doc.relative_to(ROOT)}: link to {target}, which does not exist"


def test_readme_is_a_manual_not_a_notebook() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250, "README.md is over 250 lines: the record of tries belongs in docs/notes/"
    assert not re.search(r"\bsession \d+", text, re.I), "README.md names a session: history belongs in docs/notes/"
    assert not re.search(r"\b[0-9a-f]{7,40}\b", text), "README.md holds a commit hash: history belongs in docs/notes/"
