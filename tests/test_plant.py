"""The ground-truth plant: finite coils, extended magnet, friction, walls, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.rig import dipole as ph
from magsuture.errors import InputError
from magsuture.rig import Rig
from magsuture.sim.finite_coil import MU0, elliptic_kde, loop_field, solenoid_axis_field, solenoid_field_per_ampere
from magsuture.sim.plant import Plant, PlantConfig, magnet_sample_offsets

RIG = Rig()
DIPOLE_POINT = dict(field_model="dipole", magnet_samples=1, mismatch_scale=0.0)


def _plant(seed=0, **config) -> Plant:
    return Plant(RIG, PlantConfig(**config), rng=np.random.default_rng(seed))


def _dish_grid(step_m=1e-3):
    x = np.arange(-RIG.dish_radius_m, RIG.dish_radius_m + 1e-12, step_m)
    xx, yy = np.meshgrid(x, x)
    pts = np.stack([xx.ravel(), yy.ravel()], 1)
    return pts[np.linalg.norm(pts, axis=1) <= RIG.dish_radius_m]


# -- elliptic integrals and the current loop ---------------------------------------------------


def test_elliptic_integrals_known_values():
    k, e, d = elliptic_kde(np.array([1.0, np.sqrt(0.5)]))
    np.testing.assert_allclose(k, [np.pi / 2, 1.8540746773013719], rtol=1e-15)
    np.testing.assert_allclose(e, [np.pi / 2, 1.3506438810476755], rtol=1e-15)
    np.testing.assert_allclose(d, [np.pi / 4, (k[1] - e[1]) / 0.5], rtol=1e-14)
    with pytest.raises(InputError, match="complementary modulus"):
        elliptic_kde(np.array([0.0]))


@settings(max_examples=50, deadline=None)
@given(k2=st.floats(1e-6, 1 - 1e-6))
def test_legendre_relation(k2):
    # E K' + E' K - K K' = pi / 2 for complementary moduli
    k, e, _ = elliptic_kde(np.array(math.sqrt(1 - k2)))
    kc, ec, _ = elliptic_kde(np.array(math.sqrt(k2)))
    assert float(e * kc + ec * k - k * kc) == pytest.approx(math.pi / 2, rel=1e-13)


def test_loop_on_axis_closed_form_and_biot_savart():
    a = 0.02
    z = np.linspace(-0.1, 0.1, 9)
    b_rho, b_z = loop_field(np.zeros_like(z), z, a, 2.0)
    np.testing.assert_allclose(b_z, MU0 * 2.0 * a**2 / (2 * (a**2 + z**2) ** 1.5), rtol=1e-13)
    np.testing.assert_array_equal(b_rho, 0.0)
    # direct Biot-Savart sum around the loop, off the axis
    phi = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    src = np.stack([a * np.cos(phi), a * np.sin(phi), 0 * phi], 1)
    dl = np.stack([-np.sin(phi), np.cos(phi), 0 * phi], 1) * a * (2 * np.pi / len(phi))
    for rho, zz in [(0.01, 0.005), (0.03, -0.02), (0.019, 0.002), (1e-7, 0.01)]:
        sep = np.array([rho, 0, zz]) - src
        b = MU0 / (4 * np.pi) * np.sum(np.cross(dl, sep) / np.linalg.norm(sep, axis=1)[:, None] ** 3, 0)
        got = np.array(loop_field(np.array(rho), np.array(zz), a))
        np.testing.assert_allclose(got, [b[0], b[2]], rtol=1e-9, atol=1e-12 * np.abs(b).max())


def test_solenoid_quadrature_matches_the_closed_form_on_axis():
    a, length, turns = RIG.coil_radius_m, RIG.coil_length_m, RIG.coil_turns
    z = np.array([-0.2, -0.05, -0.025, 0.0, 0.01, 0.025, 0.03, 0.06, 0.3])  # face at 0.02 m
    pts = np.stack([z, np.zeros_like(z)], 1)
    got = solenoid_field_per_ampere(pts, np.zeros((1, 2)), np.array([[1.0, 0.0]]), radius_m=a, length_m=length, turns=turns)
    want = solenoid_axis_field(z, radius_m=a, length_m=length, turns=turns)
    far = np.abs(np.abs(z) - length / 2) >= 0.005  # >= 5 mm outside a face, or well inside
    np.testing.assert_allclose(got[far, 0, 0], want[far], rtol=2e-6)
    np.testing.assert_allclose(got[:, 0, 1], 0.0, atol=1e-20)


def test_finite_coil_converges_to_the_dipole_far_away():
    a, length, turns = RIG.coil_radius_m, RIG.coil_length_m, RIG.coil_turns
    m = 1e-7 * turns * np.pi * a**2
    dipole_rig = Rig(coil_positions_m=[[0.0, 0.0], [5.0, 5.0]], coil_axes=[[0.6, 0.8], [1.0, 0.0]],
                     coil_moments_T_m3_per_A=[m, m])
    errors = []
    for dist in (0.25, 0.5, 1.0, 2.0):
        pts = dist * np.stack([np.cos(np.linspace(0, np.pi, 7)), np.sin(np.linspace(0, np.pi, 7))], 1)
        fin = solenoid_field_per_ampere(pts, np.zeros((1, 2)), np.array([[0.6, 0.8]]), radius_m=a, length_m=length, turns=turns)[:, 0]
        dip = ph.coil_field_per_ampere(dipole_rig, pts)[:, 0]
        errors.append(np.max(np.linalg.norm(fin - dip, axis=1) / np.linalg.norm(dip, axis=1)))
    errors = np.array(errors)
    assert errors[-1] < 2e-4
    # the leading correction is the octupole: relative error falls as 1/distance^2
    np.testing.assert_allclose(errors[:-1] / errors[1:], 4.0, rtol=0.05)


def test_finite_coils_against_the_dipole_in_the_dish():
    """Records docs/design.md's claim: a few % median, 20-60 % at the rim nearest a coil, gradient ~2x."""
    plant = _plant(mismatch_scale=0.0)
    pts = _dish_grid()
    fin = plant.coil_field_per_ampere(pts)[:, 0]
    dip = ph.coil_field_per_ampere(RIG, pts)[:, 0]
    err = np.linalg.norm(fin - dip, axis=1) / np.linalg.norm(dip, axis=1)
    e = 1e-5
    grad_fin = np.stack(
        [(plant.coil_field_per_ampere(pts + e * u)[:, 0] - plant.coil_field_per_ampere(pts - e * u)[:, 0]) / (2 * e) for u in np.eye(2)],
        axis=-1,
    )
    grad_dip = ph.coil_gradient_per_ampere(RIG, pts)[:, 0]
    gerr = np.linalg.norm(grad_fin - grad_dip, axis=(1, 2)) / np.linalg.norm(grad_dip, axis=(1, 2))
    centre = np.linalg.norm(pts, axis=1) < 1.5e-3
    rim = np.linalg.norm(pts - [RIG.dish_radius_m, 0], axis=1) < 4e-3
    assert 0.01 < np.median(err) < 0.05 and 0.01 < err[centre].mean() < 0.04
    assert 0.15 < err[rim].max() < 0.35
    assert 0.02 < np.median(gerr) < 0.06
    assert 0.35 < gerr[rim].max() < 0.7 and gerr[rim].max() > 1.8 * err[rim].max()
    # the finite field is curl-free in the plane too (symmetric gradient)
    np.testing.assert_allclose(grad_fin[..., 0, 1], grad_fin[..., 1, 0], atol=1e-6 * np.abs(grad_fin).max())


# -- the extended magnet ---------------------------------------------------------------------


def test_magnet_sample_offsets():
    np.testing.assert_allclose(magnet_sample_offsets(0.021, 1), [0.0])
    off = magnet_sample_offsets(0.021, 7)
    np.testing.assert_allclose(off, -off[::-1], atol=1e-18)
    assert off[-1] - off[0] == pytest.approx(0.021 * 6 / 7)


def test_point_magnet_plant_equals_the_model_wrench():
    plant = _plant(**DIPOLE_POINT)
    rng = np.random.default_rng(3)
    for _ in range(10):
        c, th, i = rng.uniform(-0.02, 0.02, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-10, 10, 4)
        f, tau = plant.wrench(i, c, th)
        np.testing.assert_allclose(f, ph.force(RIG, c, th, i), rtol=1e-12)
        assert tau == pytest.approx(ph.torque(RIG, c, th, i), rel=1e-12)


def test_sampled_magnet_is_the_sum_of_model_dipoles():
    n = 5
    plant = _plant(field_model="dipole", magnet_samples=n, mismatch_scale=0.0)
    c, th, i = np.array([-0.004, 0.011]), 2.2, np.array([-3.0, 6.0, 2.5, -1.0])
    h = ph.heading_vector(th)
    part = replace(RIG, needle_moment_A_m2=RIG.needle_moment_A_m2 / n)
    f_want, tau_want = np.zeros(2), 0.0
    for s in magnet_sample_offsets(RIG.magnet_column_length_m, n):
        f_s = ph.force(part, c + s * h, th, i)
        f_want += f_s
        tau_want += ph.torque(part, c + s * h, th, i) + s * ph.cross2(h, f_s)
    f, tau = plant.wrench(i, c, th)
    np.testing.assert_allclose(f, f_want, rtol=1e-12)
    assert tau == pytest.approx(tau_want, rel=1e-12)


@pytest.mark.parametrize("field_model", ["dipole", "finite"])
def test_magnet_column_converges_to_a_point_dipole_as_it_shrinks(field_model):
    c, th, i = np.array([0.008, -0.012]), 0.7, np.array([3.0, -7.0, 1.0, 5.0])
    point = Plant(RIG, PlantConfig(field_model=field_model, magnet_samples=1, mismatch_scale=0.0), rng=np.random.default_rng(0))
    f0, t0 = point.wrench(i, c, th)
    errors = []
    for column in (0.021, 0.01, 0.005, 0.0025):
        rig = replace(RIG, magnet_column_length_m=column)
        p = Plant(rig, PlantConfig(field_model=field_model, magnet_samples=7, mismatch_scale=0.0), rng=np.random.default_rng(0))
        f, t = p.wrench(i, c, th)
        errors.append(max(np.linalg.norm(f - f0) / np.linalg.norm(f0), abs(t - t0) / abs(t0)))
    assert errors[0] > 0.02  # the 21 mm column is not a point
    assert errors[-1] < 5e-3
    np.testing.assert_allclose(np.array(errors[:-1]) / errors[1:], 4.0, rtol=0.15)  # O(column^2)


def test_default_column_error_and_sample_convergence():
    rng = np.random.default_rng(1)
    p1, p7, p63 = (_plant(field_model="dipole", magnet_samples=n, mismatch_scale=0.0) for n in (1, 7, 63))
    force_err, seven_vs_many = [], []
    for _ in range(60):
        c = rng.uniform(-0.02, 0.02, 2)
        th, i = rng.uniform(-np.pi, np.pi), rng.uniform(-10, 10, 4)
        f1, _ = p1.wrench(i, c, th)
        f7, _ = p7.wrench(i, c, th)
        f63, _ = p63.wrench(i, c, th)
        force_err.append(np.linalg.norm(f63 - f1) / np.linalg.norm(f63))
        seven_vs_many.append(np.linalg.norm(f63 - f7) / np.linalg.norm(f63))
    assert 0.05 < np.median(force_err) < 0.2  # docs/design.md: 7-22 %
    assert np.median(seven_vs_many) < 5e-3


# -- motion ----------------------------------------------------------------------------------


def test_ideal_plant_moves_exactly_as_the_model_says():
    c, th, i = np.array([0.005, -0.003]), 0.4, np.array([2.0, -1.0, 0.5, 3.0])
    plant = Plant(RIG, PlantConfig.ideal(), rng=np.random.default_rng(0), centre_m=c, theta=th)
    dt = 1e-3
    s = plant.step(i, dt)  # one substep: an Euler step of the model
    v, w = ph.motion_matrix(RIG, c, th) @ i
    np.testing.assert_allclose(s.centre_m, c + ph.heading_vector(th) * v * dt, rtol=0, atol=1e-15)
    assert s.theta == pytest.approx(th + w * dt, abs=1e-15)
    assert s.time_s == pytest.approx(dt)
    np.testing.assert_array_equal(s.currents_A, i)


def test_anisotropic_drag_lets_the_needle_slip_sideways_a_little():
    c, th, i = np.array([0.0, 0.0]), 0.3, np.array([0.0, 4.0, 0.0, 0.0])
    config = dict(**DIPOLE_POINT, friction=False, limit_currents=False)
    free = Plant(RIG, PlantConfig(**config, lateral_drag_ratio=10.0), rng=np.random.default_rng(0), centre_m=c, theta=th)
    held = Plant(RIG, PlantConfig(**config, nonholonomic=True), rng=np.random.default_rng(0), centre_m=c, theta=th)
    f, _ = free.wrench(i)
    h = ph.heading_vector(th)
    h_perp = np.array([-h[1], h[0]])
    s_free, s_held = free.step(i, 1e-3), held.step(i, 1e-3)
    assert s_held.velocity_m_s @ h_perp == pytest.approx(0.0, abs=1e-18)
    assert s_free.velocity_m_s @ h_perp == pytest.approx((f @ h_perp) / (10 * RIG.drag_translation_N_s_per_m), rel=1e-12)
    assert s_free.velocity_m_s @ h == pytest.approx(s_held.velocity_m_s @ h, rel=1e-12)


def _axial_currents(c, th, force_N):
    """Currents whose force along h is ``force_N`` (scaled unit-coil pattern)."""
    g = ph.motion_matrix(RIG, c, th)
    i = ph.min_norm_currents(g, [1e-3, 0.0])
    f_axial = ph.heading_vector(th) @ ph.force(RIG, c, th, i)
    return i * force_N / f_axial


def test_stiction_holds_below_breakaway_and_releases_above():
    cfg = PlantConfig(**DIPOLE_POINT, nonholonomic=True, limit_currents=False)
    c, th = np.array([0.002, -0.001]), 0.0
    for fraction, moves in ((0.8, False), (0.99, False), (1.2, True)):
        plant = Plant(RIG, cfg, rng=np.random.default_rng(0), centre_m=c, theta=th)
        i = _axial_currents(c, th, fraction * cfg.static_friction_N)
        s = plant.step(i, 0.5)
        if not moves:
            np.testing.assert_array_equal(s.centre_m, c)
            assert s.stuck[0]
        else:
            assert not s.stuck[0]
            # sliding: v = (F - F_kinetic) / c_t
            speed = np.linalg.norm(s.velocity_m_s)
            want = (1.2 * cfg.static_friction_N - cfg.kinetic_friction_N) / RIG.drag_translation_N_s_per_m
            # (the force changes a little over the ~1 mm the needle slides in the step)
            assert speed == pytest.approx(want, rel=0.05)
    # once sliding, a drive between kinetic and static keeps it moving; below kinetic it sticks
    plant = Plant(RIG, cfg, rng=np.random.default_rng(0), centre_m=c, theta=th)
    plant.step(_axial_currents(c, th, 1.2 * cfg.static_friction_N), 0.05)
    mid = 0.5 * (cfg.static_friction_N + cfg.kinetic_friction_N)
    s = plant.step(_axial_currents(plant.state.centre_m, 0.0, mid), 0.05)
    assert not s.stuck[0] and np.linalg.norm(s.velocity_m_s) > 0
    s = plant.step(_axial_currents(plant.state.centre_m, 0.0, 0.9 * cfg.kinetic_friction_N), 0.05)
    assert s.stuck[0] and np.linalg.norm(s.velocity_m_s) == 0


def test_heading_stays_wrapped_while_turning_through_pi():
    plant = Plant(RIG, PlantConfig(**DIPOLE_POINT, friction=False), rng=np.random.default_rng(0), theta=3.0)
    thetas = [plant.step(np.array([0.0, -5.0, 0.0, 5.0]), 0.05).theta for _ in range(20)]
    assert all(-np.pi < t <= np.pi for t in thetas)
    unwrapped = np.unwrap([3.0, *thetas])
    assert unwrapped[-1] > np.pi  # it did cross pi, turning counter-clockwise
    assert plant.reset((0.0, 0.001), 4.0).theta == pytest.approx(4.0 - 2 * np.pi)


def test_rotational_stiction():
    cfg = PlantConfig(**DIPOLE_POINT, nonholonomic=True, limit_currents=False)
    i_unit = np.array([0.0, 1.0, 0.0, 0.0])
    tau_unit = ph.torque(RIG, np.zeros(2), 0.0, i_unit)
    for fraction, turns in ((0.9, False), (1.1, True)):
        plant = Plant(RIG, cfg, rng=np.random.default_rng(0))
        s = plant.step(i_unit * fraction * cfg.static_friction_torque_N_m / tau_unit, 0.2)
        assert (s.theta != 0.0) == turns


def _track_slow_line(config: PlantConfig, speed=0.2e-3, seconds=12.0, rate=30.0, gain=1.0):
    """The paper's tip controller on a straight 0.2 mm/s line; returns (RMS error m, stuck fraction)."""
    plant = Plant(RIG, config, rng=np.random.default_rng(0), centre_m=(-0.01, 0.002), theta=0.3)
    s = plant.state
    tip0 = s.tip_m.copy()
    errors, stuck = [], []
    for n in range(int(seconds * rate)):
        t = n / rate
        ref = tip0 + [speed * t, 0.0]
        tip_dot = gain * (ref - s.tip_m) + [speed, 0.0]
        v_w = ph.tip_to_body_matrix(s.theta, RIG.needle_length_m) @ tip_dot
        i = ph.scale_to_limit(ph.min_norm_currents(ph.motion_matrix(RIG, s.centre_m, s.theta), v_w), RIG.current_limit_A)
        s = plant.step(i, 1.0 / rate)
        errors.append(np.linalg.norm(s.tip_m - (tip0 + [speed * (t + 1 / rate), 0.0])))
        stuck.append(s.stuck[0])
    half = len(errors) // 2
    return float(np.sqrt(np.mean(np.square(errors[half:])))), float(np.mean(stuck))


def test_slow_commands_stick_and_slip():
    base = dict(**DIPOLE_POINT, nonholonomic=True, limit_currents=False)
    rms_free, stuck_free = _track_slow_line(PlantConfig(**base, friction=False))
    rms_fric, stuck_fric = _track_slow_line(PlantConfig(**base, friction=True), seconds=40.0)
    assert rms_free < 2e-6 and stuck_free == 0.0
    # friction costs the paper's ~3 mm with a 1/s gain and the needle spends a good part of the time stuck
    assert 1.5e-3 < rms_fric < 5e-3
    assert 0.15 < stuck_fric < 0.8


def test_wall_contact_keeps_both_endpoints_inside():
    cfg = PlantConfig(**DIPOLE_POINT, nonholonomic=True, limit_currents=False, friction=False)
    c, th = np.array([0.02, 0.0]), 0.0
    plant = Plant(RIG, cfg, rng=np.random.default_rng(0), centre_m=c, theta=th)
    wall = RIG.dish_radius_m - 0.5 * 0.7176e-3
    touched = False
    for _ in range(40):  # push along +x at the coil's full strength for 4 s
        s = plant.step(np.array([10.0, 0.0, 0.0, 0.0]), 0.1)
        for end in (s.tip_m, s.tail_m):
            assert np.linalg.norm(end) <= wall + 1e-12
        if s.wall_contact:
            touched = True
            outward = s.tip_m / np.linalg.norm(s.tip_m)
            assert s.velocity_m_s @ outward <= 1e-12
    assert touched
    assert np.linalg.norm(plant.state.tip_m) == pytest.approx(wall, abs=1e-9)


def test_wall_contact_with_a_tilted_needle_slides_along_the_rim():
    cfg = PlantConfig(**DIPOLE_POINT, friction=False, limit_currents=False, lateral_drag_ratio=1.0)
    plant = Plant(RIG, cfg, rng=np.random.default_rng(0), centre_m=(0.015, 0.015), theta=np.pi / 4)
    wall = RIG.dish_radius_m - 0.5 * 0.7176e-3
    for _ in range(30):
        s = plant.step(np.array([6.0, 6.0, -2.0, -2.0]), 0.1)
        assert max(np.linalg.norm(s.tip_m), np.linalg.norm(s.tail_m)) <= wall + 1e-12


def test_same_seed_same_trajectory_and_different_seed_differs():
    cfg = PlantConfig(field_model="dipole", magnet_samples=3, drift_force_N=2e-5, drift_torque_N_m=1e-7,
                      position_noise_m_per_sqrt_s=1e-5, heading_noise_rad_per_sqrt_s=1e-3, substep_s=2e-3)
    i = np.array([2.0, -1.0, 1.0, 0.5])

    def run(seed):
        p = Plant(RIG, cfg, rng=np.random.default_rng(seed), centre_m=(0.001, 0.0), theta=0.2)
        return np.array([np.r_[p.step(i, 1 / 30).centre_m, p.state.theta] for _ in range(30)])

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-6


def test_mismatch_factors_are_bounded_and_seeded():
    p = _plant(seed=4, mismatch_scale=0.1)
    t = p.true_rig
    ratios = np.r_[
        t.coil_moments_T_m3_per_A / RIG.coil_moments_T_m3_per_A,
        t.needle_moment_A_m2 / RIG.needle_moment_A_m2,
        t.drag_translation_N_s_per_m / RIG.drag_translation_N_s_per_m,
        t.drag_rotation_N_m_s_per_rad / RIG.drag_rotation_N_m_s_per_rad,
    ]
    assert np.all(np.abs(ratios - 1) <= 0.1) and np.any(np.abs(ratios - 1) > 0.01)
    assert _plant(seed=4, mismatch_scale=0.1).true_rig == t
    assert _plant(mismatch_scale=0.0).true_rig == RIG


def test_amplifier_slew_and_saturation():
    plant = _plant(**DIPOLE_POINT)
    s = plant.step(np.array([20.0, -3.0, 0.0, 0.5]), 0.1)  # 10 A/s for 0.1 s: at most 1 A
    np.testing.assert_allclose(s.currents_A, [1.0, -1.0, 0.0, 0.5], atol=1e-12)
    s = plant.step(np.array([20.0, -3.0, 0.0, 0.5]), 2.0)
    np.testing.assert_allclose(s.currents_A, [10.0, -3.0, 0.0, 0.5], atol=1e-12)  # coil-by-coil clip at I_max


def test_finite_plant_runs_and_differs_from_the_model():
    c, th, i = np.array([0.01, 0.005]), 0.5, np.array([3.0, -2.0, 1.0, 4.0])
    p = Plant(RIG, PlantConfig(mismatch_scale=0.0, friction=False, limit_currents=False), rng=np.random.default_rng(0),
              centre_m=c, theta=th)
    f, tau = p.wrench(i)
    f_model, tau_model = ph.force(RIG, c, th, i), ph.torque(RIG, c, th, i)
    rel_f = np.linalg.norm(f - f_model) / np.linalg.norm(f_model)
    assert 0.01 < rel_f < 0.5
    assert 0.005 < abs(tau - tau_model) / abs(tau_model) < 0.5
    s = p.step(i, 0.05)
    assert np.all(np.isfinite(s.centre_m)) and s.time_s == pytest.approx(0.05)


def test_refusals():
    with pytest.raises(InputError, match="field_model must be one of dipole, finite"):
        PlantConfig(field_model="magnet")
    with pytest.raises(InputError, match="static friction must be at least the kinetic"):
        PlantConfig(static_friction_N=1e-6)
    with pytest.raises(InputError, match="does not fit"):
        Plant(RIG, rng=np.random.default_rng(0), centre_m=(0.035, 0.0), theta=0.0)
    plant = _plant()
    with pytest.raises(InputError, match="currents must be 4 finite values"):
        plant.step(np.ones(3), 0.1)
    with pytest.raises(InputError, match="dt_s must be a positive"):
        plant.step(np.ones(4), 0.0)


def test_the_ideal_plant_of_a_rig_has_the_rigs_friction_and_without_one_none():
    rig = Rig()
    config = PlantConfig.ideal(rig)
    assert config.friction and config.kinetic_friction_N == rig.friction_force_N
    assert config.static_friction_N == pytest.approx(rig.breakaway_ratio * rig.friction_force_N)
    assert config.kinetic_friction_torque_N_m == rig.friction_torque_N_m
    assert config.static_friction_torque_N_m == pytest.approx(rig.breakaway_ratio * rig.friction_torque_N_m)
    assert not PlantConfig.ideal().friction
    frictionless = Rig(friction_force_N=0.0, friction_torque_N_m=0.0)
    assert PlantConfig.ideal(frictionless) == PlantConfig.ideal()
