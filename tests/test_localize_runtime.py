"""open_localizer: one way from a model directory to a checked config and runners, for every caller."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration
from magsuture.localize.runtime import open_localizer
from magsuture.nn.io import save_model
from magsuture.nn.model import NeedleNet, preset

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("rt") / "model"
    torch.manual_seed(0)
    save_model(NeedleNet(preset("tiny", input_size=64)), d, card={"name": "tiny-runtime"})
    return d


def test_the_input_size_is_the_models_and_the_runner_takes_it(model_dir):
    opened = open_localizer(model_dir, backend="torch", threads=1)
    assert opened.config.input_size == 64 and opened.roi_runner is None
    mask, bits = opened.runner(np.zeros((1, 3, 64, 64), np.float32))
    assert np.asarray(mask).shape[-2:] == (64, 64) and np.asarray(bits).shape == (1, 4)
    assert model_dir.name in opened.description and "64 px" in opened.description
    opened.warm_up()
    dish = DishCalibration((160.0, 128.0), 120.0)
    assert opened.localizer(dish).config is opened.config


def test_an_input_size_the_model_was_not_made_for_is_refused_naming_the_source(model_dir):
    with pytest.raises(InputError, match=r"mine\.yaml: input_size 128 does not match the model's 64"):
        open_localizer(model_dir, {"input_size": 128}, backend="torch", source="mine.yaml")


def test_an_unknown_option_is_refused_naming_it_and_the_source(model_dir):
    with pytest.raises(InputError, match=r"mine\.yaml.*no_such_option"):
        open_localizer(model_dir, {"no_such_option": 1}, backend="torch", source="mine.yaml")


def test_a_region_of_interest_gets_its_own_runner(model_dir):
    opened = open_localizer(model_dir, {"roi_px": 32}, backend="torch", threads=1)
    mask, _ = opened.roi_runner(np.zeros((1, 3, 32, 32), np.float32))
    assert np.asarray(mask).shape[-2:] == (32, 32)


def test_a_missing_model_is_refused_by_name(tmp_path):
    with pytest.raises(InputError, match="no-such-model"):
        open_localizer(tmp_path / "no-such-model")
