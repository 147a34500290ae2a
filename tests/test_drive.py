"""Joystick-like random driving: moves around, stays in the dish, respects the limits, is seeded."""

from __future__ import annotations

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.rig import Rig
from magsuture.sim.drive import DriveConfig, JoystickDriver, random_drive, random_start_pose
from magsuture.sim.plant import Plant, PlantConfig

RIG = Rig()
FAST = PlantConfig(field_model="dipole", magnet_samples=1, substep_s=5e-3)


def _drive(seed: int, seconds: float = 40.0, **kw):
    return random_drive(np.random.default_rng(seed), RIG, duration_s=seconds, plant_config=FAST, **kw)


def test_drives_around_inside_the_dish_within_the_limits():
    rec = _drive(3)
    n = len(rec.t_s)
    assert n == 40 * 30
    np.testing.assert_allclose(np.diff(rec.t_s), 1 / 30, rtol=1e-9)
    ends = np.concatenate([rec.tip_m, rec.tail_m])
    assert np.linalg.norm(ends, axis=1).max() <= RIG.dish_radius_m
    # it really moves: the tip travels tens of mm and the heading turns
    assert np.linalg.norm(np.diff(rec.tip_m, axis=0), axis=1).sum() > 0.03
    assert np.ptp(np.unwrap(rec.theta)) > np.radians(30)
    assert np.abs(rec.currents_A).max() <= RIG.current_limit_A + 1e-12
    step = RIG.slew_limit_A_per_s / 30
    assert np.abs(np.diff(rec.currents_A, axis=0)).max() <= step + 1e-12
    assert set(rec.leg) <= {"move", "turn", "rest"} and "move" in set(rec.leg)
    # poses are the plant's: tip and tail are l/2 either side of the centre
    np.testing.assert_allclose(np.linalg.norm(rec.tip_m - rec.tail_m, axis=1), RIG.needle_length_m, rtol=1e-12)


def test_same_seed_same_drive():
    a, b, c = _drive(11, 5.0), _drive(11, 5.0), _drive(12, 5.0)
    np.testing.assert_array_equal(a.currents_A, b.currents_A)
    np.testing.assert_array_equal(a.centre_m, b.centre_m)
    assert not np.array_equal(a.centre_m, c.centre_m)


def test_drives_a_given_plant_with_friction():
    rng = np.random.default_rng(5)
    centre, theta = random_start_pose(rng, RIG)
    assert np.linalg.norm(centre) + RIG.needle_length_m / 2 <= RIG.workspace_radius_m
    plant = Plant(RIG, PlantConfig(field_model="dipole", substep_s=5e-3), rng=rng, centre_m=centre, theta=theta)
    calls = []
    rec = random_drive(rng, RIG, duration_s=20.0, plant=plant, progress=lambda i, n: calls.append((i, n)))
    np.testing.assert_array_equal(rec.centre_m[0], centre)
    assert calls[-1] == (600, 600)
    # the driver pushes harder while stiction holds, so the needle still gets around
    assert np.linalg.norm(np.diff(rec.tip_m, axis=0), axis=1).sum() > 0.01


def test_rest_legs_switch_the_coils_off():
    cfg = DriveConfig(leg_probabilities=(0.0, 0.0, 1.0), rest_s=(5.0, 5.0))
    driver = JoystickDriver(RIG, cfg, rng=np.random.default_rng(0))
    for n in range(30):
        i = driver.currents(n / 30, np.zeros(2), 0.0)
        np.testing.assert_array_equal(i, 0.0)
    assert driver.leg == "rest"


def test_refusals():
    with pytest.raises(InputError, match="speed_mm_s must be a range"):
        DriveConfig(speed_mm_s=(3.0, 1.0))
    with pytest.raises(InputError, match="leg_probabilities"):
        DriveConfig(leg_probabilities=(0.0, 0.0, 0.0))
    with pytest.raises(InputError, match="duration_s must be positive"):
        random_drive(np.random.default_rng(0), RIG, duration_s=0.0)
