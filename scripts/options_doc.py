"""Write docs/options.md: every option of msx's configuration files, from the config classes' docstrings.

Run ``python scripts/options_doc.py`` (``make options``) after changing a config class;
``tests/test_options_doc.py`` fails when a field is undocumented or the file is stale.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "options.md"
_ENTRY = re.compile(r"^([A-Za-z_][\w]*(?:\s*,\s*[A-Za-z_]\w*)*)\s*:\s*(.*)$")
_SECTION = re.compile(r"^(Parameters|Attributes)\s*$")


def field_docs(cls) -> dict[str, tuple[str, str]]:
    """``{field: (type, description)}`` from the class's numpydoc Parameters or Attributes section."""
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    out: dict[str, tuple[str, str]] = {}
    inside, names, kind, text = False, [], "", []

    def flush() -> None:
        for name in names:
            out[name] = (kind, " ".join(t.strip() for t in text).strip())

    for i, line in enumerate(lines):
        if _SECTION.match(line) and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            inside = True
            continue
        if not inside or set(line.strip()) == {"-"}:
            continue
        entry = _ENTRY.match(line)
        if entry:
            flush()
            names, kind, text = [n.strip() for n in entry.group(1).split(",")], entry.group(2).strip(), []
        elif line.startswith("    "):
            text.append(line)
        elif line.strip():
            break
    flush()
    return out


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        value = f.default_factory()  # type: ignore[misc]
    else:
        return "(required)"
    if dataclasses.is_dataclass(value):
        return "(its own keys, below)"
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, dict) and not value:
        return "`{}`"
    return f"`{value!r}`".replace("'", "")


def undocumented(cls, fallback=None) -> list[str]:
    """Fields of ``cls`` that neither its docstring nor ``fallback``'s (fields re-declared from it) documents."""
    docs = {**(field_docs(fallback) if fallback else {}), **field_docs(cls)}
    return [f.name for f in dataclasses.fields(cls) if f.name not in docs]


def table(cls, fallback=None) -> list[str]:
    docs = {**(field_docs(fallback) if fallback else {}), **field_docs(cls)}
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(cls):
        kind, text = docs.get(f.name, ("", "UNDOCUMENTED"))
        text = text.replace("|", "\\|")
        rows.append(f"| `{f.name}` | {_default(f)} | {text} |")
    return rows


def sections():
    """``(title, how it is given, class, fallback)`` for every configuration file msx reads."""
    from magsuture.localize.config import LocalizerConfig
    from magsuture.localize.paper.tracking import TrackerConfig
    from magsuture.nn.augment import AugmentConfig
    from magsuture.nn.losses import LossConfig
    from magsuture.nn.train import TrainConfig
    from magsuture.servo.config import SECTIONS
    from magsuture.sim.plant import PlantConfig

    servo = [(f"`{name}:`", f"`msx servo --config FILE` (section `{name}`), or `--set {name}.KEY=VALUE`", cls, None)
             for name, cls in SECTIONS.items()]
    return [
        *servo,
        ("`localizer:` and `msx localize-video --config`",
         "`msx localize-video --config FILE` (top level), or `msx servo --config FILE` (section `localizer`, "
         "the tracker's keys aside: the loop tracks)", LocalizerConfig, TrackerConfig),
        ("`sim.plant_options:` and `msx simulate` plant options", "`msx servo` (section `sim`, key `plant_options`), "
         "or a recipe's `plant:`", PlantConfig, None),
        ("`msx train --config`", "`msx train --config FILE` (top level)", TrainConfig, None),
        ("`augment:`", "`msx train --config FILE` (section `augment`)", AugmentConfig, None),
        ("`loss:`", "`msx train --config FILE` (section `loss`)", LossConfig, None),
    ]


def render() -> str:
    lines = [
        "# Options",
        "",
        "Every option msx reads from a configuration file, with its default and meaning. Generated from the",
        "configuration classes' docstrings by `scripts/options_doc.py` (`make options`); do not edit by hand.",
        "A file names only what it changes; everything else keeps the default below. `msx servo` takes its",
        "sections in one YAML file (`--config`, e.g. `configs/paper-law.yaml`) and single values with",
        "`--set SECTION.KEY=VALUE`; `null` means None.",
        "",
    ]
    for title, how, cls, fallback in sections():
        lines += [f"## {title}", "", f"{cls.__module__}.{cls.__name__}; given by {how}.", "", *table(cls, fallback), ""]
    return "\n".join(lines)


def main() -> int:
    OUT.write_text(render())
    print(f"wrote {OUT}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
