"""The shipped recipes (datasets/*.yaml): every set msx scores on is rendered from seeds no training set uses."""

from __future__ import annotations

from pathlib import Path

import pytest

from magsuture.formats.recipe import read_recipe

DATASETS = Path(__file__).resolve().parents[1] / "datasets"
TRAINING = ("sim-train.yaml", "sim-train-wide.yaml")
SCORED = ("sim-eval.yaml", "sim-shift.yaml", "sim-rank.yaml", "sim-rank-shift.yaml")


def seeds(name: str) -> set[int]:
    return {job.seed for job in read_recipe(DATASETS / name).jobs()}


@pytest.mark.parametrize("scored", SCORED)
def test_no_scored_clip_shares_a_seed_with_a_training_clip(scored):
    trained = set().union(*(seeds(t) for t in TRAINING))
    assert not seeds(scored) & trained


def test_the_scored_sets_are_disjoint_and_the_held_out_look_is_held_out():
    for i, a in enumerate(SCORED):
        for b in SCORED[i + 1:]:
            assert not seeds(a) & seeds(b), (a, b)
    looks = {name: read_recipe(DATASETS / name).appearance for name in (*TRAINING, *SCORED)}
    assert all(looks[t] != "shift" for t in TRAINING)
    assert looks["sim-shift.yaml"] == looks["sim-rank-shift.yaml"] == "shift"
    assert looks["sim-rank.yaml"] == looks["sim-eval.yaml"] == looks["sim-train.yaml"]
