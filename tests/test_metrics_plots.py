"""Plots are written, are PNGs of the expected size, and are not blank."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.image import imread

from magsuture.errors import InputError
from magsuture.geometry import needle_endpoints
from magsuture.metrics.control import ServoSeries
from magsuture.metrics.localization import frame_errors
from magsuture.metrics.plots import category_bars, error_timeline, servo_run_plot, true_runs
from magsuture.metrics.report import KEY_COLUMNS, Report, columns


def assert_real_png(path, min_width=400):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = imread(path)
    assert image.shape[1] >= min_width
    # Not a blank canvas: several distinct colours (bars, text, shading).
    assert len(np.unique(image.reshape(-1, image.shape[2])[::7], axis=0)) > 20


def group_rows(kind, values):
    rows = []
    for cat, v in values.items():
        scope = "overall" if cat == "all" else "category"
        row = {"scope": scope, "name": cat, "category": "" if cat == "all" else cat, "pose": "raw" if kind == "localization" else ""}
        for c in columns(kind)[len(KEY_COLUMNS):]:
            row[c] = "true" if c == "tip_source" else (10 if c.startswith("n_") else v)
        rows.append(row)
    return rows


@pytest.mark.parametrize("kind", ["localization", "segmentation", "control"])
def test_category_bars(tmp_path, kind):
    rows = group_rows(kind, {"A": 0.5, "B": 0.7, "C": math.nan, "D": 1.2, "all": 0.8})
    path = category_bars(Report(kind, rows), tmp_path / f"{kind}.png")
    assert_real_png(path)


def test_category_bars_need_group_rows(tmp_path):
    with pytest.raises(InputError, match="no category or overall rows"):
        category_bars(Report("control", []), tmp_path / "x.png")


def test_error_timeline(tmp_path):
    rng = np.random.default_rng(0)
    n = 120
    c = rng.uniform(-10, 10, (n, 2))
    th = rng.uniform(-3, 3, n)
    tip, _ = needle_endpoints(c, th)
    detected = np.ones(n, bool)
    detected[30:45] = False
    est = c + rng.normal(0, 0.4, (n, 2))
    est[60] += 8.0
    e = frame_errors(detected=detected, center_mm=est, theta=th + rng.normal(0, 0.02, n), tip_mm=tip, present=np.ones(n, bool),
                     true_center_mm=c, true_theta=th, true_tip_mm=tip, time_s=np.arange(n) / 10)
    assert_real_png(error_timeline(e, tmp_path / "t.png", title="trial", threshold_mm=5.0))


def test_servo_run_plot(tmp_path):
    t = np.arange(200) * 0.05
    ref = np.stack([20 * np.cos(t / 3), 10 * np.sin(t / 2)], axis=1)
    tip = ref + np.stack([np.exp(-t), 0.5 * np.sin(t)], axis=1)
    tip[50:60] = np.nan
    err = np.hypot(*(tip - ref).T)
    s = ServoSeries("run1", "B", t, ref, tip, err, "measured", np.zeros((200, 4)), 10.0, np.full(200, 20.0), np.zeros(200, bool), 0,
                    n_holds=1, held_s=0.3, hold_spans_s=[(4.0, 4.3)])
    assert_real_png(servo_run_plot(s, tmp_path / "s.png", threshold_mm=2.0))


def test_true_runs():
    assert true_runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert true_runs(np.zeros(3, bool)) == []


def test_the_servo_plot_zooms_to_the_path():
    from magsuture.metrics.plots import _servo_view

    ref = np.array([[-17.0, -5.0], [5.0, -5.0], [5.0, 1.0]])
    tip = ref + 0.5
    (x0, x1), (y0, y1) = _servo_view(ref, tip, 42.5)
    assert x0 < -17.0 and x1 > 5.5 and y0 < -5.0 and y1 > 1.5  # everything in view
    assert x1 - x0 == pytest.approx(y1 - y0) and x1 - x0 < 30.0  # square, and far from the 89 mm dish
    assert _servo_view(np.full((3, 2), np.nan), np.full((3, 2), np.nan), 42.5) == ((-44.625, 44.625), (-44.625, 44.625))
    (x0, x1), _ = _servo_view(np.zeros((1, 2)), np.zeros((1, 2)), 42.5)
    assert x1 - x0 == pytest.approx(6.0)  # a point alone: 3 mm either side
