"""``scripts/true_dish.py``: each rendered clip's true dish beside its video, read back as calibrate-dish's."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

from magsuture.formats.dish import read_dish
from magsuture.formats.labels import VideoLabels, write_labels
from magsuture.geometry import DishCalibration

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "true_dish.py"


def run(*args: str) -> int:
    main = runpy.run_path(str(SCRIPT))["main"]
    return main(list(args))


def test_each_clip_gets_its_labels_dish(tmp_path):
    dishes = {"a": DishCalibration((640.25, 511.5), 470.125, image_size=(1280, 1024)),
              "b": DishCalibration((600.0, 500.0), 455.5, image_size=(1280, 1024))}
    for name, dish in dishes.items():
        write_labels(tmp_path / f"{name}.labels.h5", VideoLabels.empty(f"{name}.mp4", 3, 60.0, (1280, 1024), dish=dish))
    assert run(str(tmp_path)) == 0
    for name, dish in dishes.items():
        got = read_dish(tmp_path / f"{name}.dish.yaml")
        assert got.center_px == pytest.approx(dish.center_px) and got.radius_px == pytest.approx(dish.radius_px)


def test_a_folder_without_labels_or_a_labels_file_without_a_dish_is_refused(tmp_path, capsys):
    assert run(str(tmp_path)) == 1
    assert "no *.labels.h5" in capsys.readouterr().err
    write_labels(tmp_path / "c.labels.h5", VideoLabels.empty("c.mp4", 3, 60.0, (640, 480)))
    assert run(str(tmp_path)) == 1
    assert "holds no dish" in capsys.readouterr().err and not (tmp_path / "c.dish.yaml").exists()
    assert run() == 2
