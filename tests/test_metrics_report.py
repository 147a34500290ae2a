"""metrics.json / metrics.csv round trips, stable columns, refusals and report comparison."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from magsuture.errors import FormatError, InputError
from magsuture.metrics.paper import PAPER, PaperValue, paper_value
from magsuture.metrics.report import (
    HEADLINES,
    KEY_COLUMNS,
    KINDS,
    Report,
    columns,
    compare_reports,
    direction,
    read_metrics_csv,
    read_report,
    write_report,
)


def fake_rows(kind: str, rng: np.random.Generator, scale: float = 1.0) -> list[dict]:
    rows = []
    for scope, name, cat in (("video", "trial 1", "A"), ("category", "A", "A"), ("overall", "all", "")):
        row = {"scope": scope, "name": name, "category": cat, "pose": "raw" if kind == "localization" else ""}
        for c in columns(kind)[len(KEY_COLUMNS):]:
            if c.startswith("n_"):
                row[c] = int(rng.integers(0, 100))
            elif c in ("tip_source", "stop"):
                row[c] = "true"
            else:
                row[c] = float(rng.random() * scale)
        rows.append(row)
    numeric = [c for c in columns(kind) if c not in (*KEY_COLUMNS, "tip_source", "stop")]
    rows[0][numeric[-1]] = math.nan  # a NaN must survive both files
    return rows


def same(a, b) -> bool:
    return (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.parametrize("kind", KINDS)
def test_json_and_csv_round_trip_exactly(tmp_path, kind):
    report = Report(kind, fake_rows(kind, np.random.default_rng(0)), {"threshold_mm": 5.0}, ["a note"], ["x.h5"])
    paths = write_report(tmp_path / "r", report)
    back = read_report(tmp_path / "r")
    assert back.kind == kind and back.config == {"threshold_mm": 5.0} and back.notes == ["a note"] and back.inputs == ["x.h5"]
    from_csv = read_metrics_csv(paths["csv"], kind)
    for got in (back.rows, from_csv):
        assert len(got) == len(report.rows)
        for r_in, r_out in zip(report.rows, got):
            assert list(r_out) == list(columns(kind))
            for c in columns(kind):
                assert same(r_in[c], r_out[c]) and type(r_in[c]) is type(r_out[c]), c
    with open(paths["csv"], newline="") as f:
        assert next(csv.reader(f)) == list(columns(kind))
    body = json.loads(paths["json"].read_text())  # strict JSON: NaN written as null
    assert body["msx_format"] == "eval_report" and body["columns"] == list(columns(kind))


def test_stable_column_names_start_with_the_keys_and_the_headline_metrics_exist():
    for kind in KINDS:
        cols = columns(kind)
        assert cols[:4] == ("scope", "name", "category", "pose")
        assert len(set(cols)) == len(cols)
        assert {h.metric for h in HEADLINES[kind]} <= set(cols)
    assert "rms_across_mm" in columns("localization") and "tip_rms_mm" in columns("control") and "iou" in columns("segmentation")
    for kind, metrics in PAPER.items():
        assert set(metrics) <= set(columns(kind)), kind


def test_bad_reports_are_refused(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_report(tmp_path / "missing")
    (tmp_path / "a.json").write_text("[1, 2]")
    with pytest.raises(FormatError, match="JSON list"):
        read_report(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"msx_format": "poses", "msx_version": 1}))
    with pytest.raises(FormatError, match="holds a 'poses' file"):
        read_report(tmp_path / "b.json")
    (tmp_path / "c.json").write_text(json.dumps({"msx_format": "eval_report", "msx_version": 9}))
    with pytest.raises(FormatError, match="version 9"):
        read_report(tmp_path / "c.json")
    with pytest.raises(FormatError, match="lacks column"):
        write_report(tmp_path / "d", Report("control", [{"scope": "run"}]))
    with pytest.raises(InputError, match="unknown report kind"):
        columns("servo")
    write_report(tmp_path / "e", Report("control", fake_rows("control", np.random.default_rng(1))))
    with pytest.raises(FormatError, match="not those of a 'localization' report"):
        read_metrics_csv(tmp_path / "e" / "metrics.csv", "localization")


def test_compare_says_better_and_worse_by_each_metrics_direction():
    rng = np.random.default_rng(2)
    old = Report("localization", fake_rows("localization", rng))
    new = Report("localization", [dict(r) for r in old.rows])
    new.rows[1]["rms_center_mm"] = old.rows[1]["rms_center_mm"] - 0.1  # lower error: better
    new.rows[1]["correct_rate"] = old.rows[1]["correct_rate"] - 0.1  # fewer correct: worse
    new.rows[2]["name"] = "renamed"
    cmp = compare_reports(new, old)
    by = {(d.scope, d.metric): d for d in cmp.differences}
    assert by[("category", "rms_center_mm")].verdict == "better"
    assert by[("category", "rms_center_mm")].delta == pytest.approx(-0.1)
    assert by[("category", "correct_rate")].verdict == "worse"
    assert by[("category", "rms_along_mm")].verdict == "same"
    assert cmp.verdicts() == {"better": 1, "worse": 1, "same": cmp.verdicts()["same"]}
    assert cmp.only_new == [("overall", "renamed", "raw")] and cmp.only_old == [("overall", "all", "raw")]
    with pytest.raises(InputError, match="same kind"):
        compare_reports(new, Report("control", fake_rows("control", rng)))


def test_metric_directions():
    assert direction("rms_center_mm") == -1 and direction("no_detection_rate") == -1 and direction("loop_p95_ms") == -1
    assert direction("iou") == 1 and direction("angle_up_accuracy") == 1 and direction("correct_rate") == 1
    assert direction("n_frames") == 0 and direction("mean_along_mm") == 0 and direction("current_rms_A") == 0


def test_paper_values():
    assert paper_value("localization", "rms_center_mm", "A") == PaperValue(0.73)
    assert paper_value("localization", "rms_center_mm", "") == PaperValue(2.16)
    assert paper_value("localization", "no_detection_rate", "C").value == 0.18
    assert paper_value("control", "tip_rms_mm", "C").value == 3.7
    assert paper_value("localization", "rms_center_mm", "B") is None
    assert PaperValue(0.53, "range", 0.64).text(100, 0) == "53-64"
    assert PaperValue(2.0, "<").text() == "<2.00"


def test_the_metrics_library_imports_without_click_rich_tqdm_or_torch():
    import subprocess
    import sys

    code = ("import sys\nfor m in ('click', 'rich', 'tqdm', 'torch'): sys.modules[m] = None\n"
            "import magsuture.metrics, magsuture.metrics.plots, magsuture.metrics.localization_eval\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
