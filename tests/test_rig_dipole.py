"""The dipole model: shared test vectors, first principles (energy), finite differences, docs/design.md's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.rig import dipole as ph
from magsuture.errors import InputError
from magsuture.rig import Rig, load_rig

VECTORS = Path("/work/shared/physics/test_vectors.json")
_SHARED = json.loads(VECTORS.read_text()) if VECTORS.is_file() else None
I_TEST = np.array([1.0, -2.0, 0.5, 3.0])
RIG = Rig()
HALF = RIG.needle_length_m / 2

points = st.tuples(st.floats(-0.035, 0.035), st.floats(-0.035, 0.035)).map(np.array)
headings = st.floats(-np.pi, np.pi)
currents = st.lists(st.floats(-10, 10), min_size=4, max_size=4).map(np.array)


def _close(actual, expected, rtol=1e-9):
    """Relative to the size of the expected vector (entries that are 0 vs 1e-17 agree)."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rtol * scale)


def _vector_rig() -> Rig:
    p = _SHARED["params"]
    return Rig(
        coil_positions_m=p["coil_pos"], coil_moments_T_m3_per_A=p["m_k"], needle_moment_A_m2=p["M"],
        drag_translation_N_s_per_m=p["c_t"], drag_rotation_N_m_s_per_rad=p["c_r"], needle_length_m=p["ell"],
        current_limit_A=p["I_max"],
    )


@pytest.mark.skipif(_SHARED is None, reason="shared test vectors not present")
@pytest.mark.parametrize("rig_source", ["vectors", "default"])
def test_every_shared_test_vector(rig_source):
    rig = _vector_rig() if rig_source == "vectors" else load_rig("default")
    assert len(_SHARED["cases"]) >= 5
    for case in _SHARED["cases"]:
        r = np.array(case["r_mm"], float) * 1e-3  # the file's poses are in mm and degrees, the rest SI
        th = np.deg2rad(case["theta_deg"])
        g = ph.motion_matrix(rig, r, th)
        _close(g[0], case["g"][0])
        _close(g[1], case["g"][1])
        # "v1mm_w0p02": v = 1 mm/s = 1e-3 m/s, w = 0.02 rad/s
        _close(ph.min_norm_currents(g, [1e-3, 0.02]), case["I_minnorm_for_v1mm_w0p02"])
        _close(ph.field(rig, r, I_TEST), case["B_for_I_1_m2_0p5_3"])
        _close(ph.force(rig, r, th, I_TEST), case["F_for_I_1_m2_0p5_3"])
        assert ph.torque(rig, r, th, I_TEST) == pytest.approx(case["tau_for_I_1_m2_0p5_3"], rel=1e-9)


def test_field_at_centre_points_at_each_coil():
    per = ph.coil_field_per_ampere(RIG, np.zeros(2))
    for k in range(4):
        direction = RIG.coil_positions_m[k] / np.linalg.norm(RIG.coil_positions_m[k])
        np.testing.assert_allclose(per[k] / np.linalg.norm(per[k]), direction, atol=1e-15)
        # on the axis, |B| = 2 m I / delta^3
        assert np.linalg.norm(per[k]) == pytest.approx(2 * 1e-7 / 0.07**3, rel=1e-14)


def test_design_numbers_for_one_coil_at_ten_amperes():
    i = np.array([10.0, 0, 0, 0])
    assert np.linalg.norm(ph.field(RIG, np.zeros(2), i)) == pytest.approx(5.83e-3, rel=1e-3)
    grad = ph.field_gradient(RIG, np.zeros(2), i)
    assert np.abs(grad).max() == pytest.approx(0.25, rel=1e-3)  # dBx/dx on the coil's axis
    g_push = ph.motion_matrix(RIG, np.zeros(2), 0.0)
    assert abs(g_push[0] @ i) == pytest.approx(8.6e-3, rel=1e-3)  # m/s
    g_turn = ph.motion_matrix(RIG, np.zeros(2), np.pi / 2)
    assert abs(np.degrees(g_turn[1] @ i)) == pytest.approx(108, rel=5e-3)  # deg/s (docs/design.md rounds 107.8)


def test_design_numbers_for_four_coils_at_the_centre():
    # the fastest axial push / turn within |I_k| <= 10 A is 10 A times the row's L1 norm
    th = np.linspace(0, np.pi, 721)
    g = ph.motion_matrix(RIG, np.zeros((len(th), 2)), th)
    push = 10 * np.abs(g[:, 0]).sum(axis=1)
    turn = np.degrees(10 * np.abs(g[:, 1]).sum(axis=1))
    assert push.min() == pytest.approx(8.6e-3, rel=1e-3) and push.max() == pytest.approx(25.8e-3, rel=1e-3)
    assert turn.min() == pytest.approx(215, rel=5e-3) and turn.max() == pytest.approx(305, rel=5e-3)


def _workspace_poses(n_r=25, n_th=36):
    lim = RIG.workspace_radius_m - HALF  # the whole needle fits
    x = np.linspace(-lim, lim, n_r)
    xx, yy = np.meshgrid(x, x)
    pts = np.stack([xx.ravel(), yy.ravel()], 1)
    pts = pts[np.linalg.norm(pts, axis=1) <= lim]
    th = np.linspace(-np.pi, np.pi, n_th, endpoint=False)
    return np.repeat(pts, n_th, 0), np.tile(th, len(pts))


def test_rank_and_condition_across_the_workspace():
    r, th = _workspace_poses()
    g = ph.motion_matrix(RIG, r, th)
    cond = ph.condition_number(g)
    assert np.all(np.isfinite(cond)) and cond.max() < 45  # rank 2 everywhere, ~40 at worst
    centre = ph.condition_number(ph.motion_matrix(RIG, np.zeros((36, 2)), np.linspace(0, np.pi, 36)))
    assert 2.0 < centre.min() and centre.max() < 7.5
    # the raw matrix mixes units and is ~100x worse: tip units matter
    assert ph.condition_number(ph.motion_matrix(RIG, np.zeros(2), 0.0), half_length_m=None) > 100
    # and the needle can be pushed at >= 4 mm/s along its axis everywhere
    assert (10 * np.abs(g[:, 0]).sum(axis=1)).min() > 4e-3


@settings(max_examples=40, deadline=None)
@given(r=points, th=headings, i=currents)
def test_force_and_torque_from_the_energy(r, th, i):
    # U = -M h.B: F = -grad U by central differences in r, tau = -dU/dth in th
    def energy(rr, tt):
        return -RIG.needle_moment_A_m2 * ph.heading_vector(tt) @ ph.field(RIG, rr, i)

    e = 1e-6
    f_fd = np.array([-(energy(r + e * u, th) - energy(r - e * u, th)) / (2 * e) for u in np.eye(2)])
    tau_fd = -(energy(r, th + e) - energy(r, th - e)) / (2 * e)
    f = ph.force(RIG, r, th, i)
    scale_f = RIG.needle_moment_A_m2 * 10 * np.abs(ph.coil_gradient_per_ampere(RIG, r)).max()
    np.testing.assert_allclose(f, f_fd, atol=1e-6 * scale_f)
    assert ph.torque(RIG, r, th, i) == pytest.approx(tau_fd, abs=1e-7 * RIG.needle_moment_A_m2 * 0.05)


@settings(max_examples=40, deadline=None)
@given(r=points, th=headings)
def test_motion_matrix_from_force_and_torque(r, th):
    g = ph.motion_matrix(RIG, r, th)
    h = ph.heading_vector(th)
    for k, unit in enumerate(np.eye(4)):
        assert g[0, k] == pytest.approx(h @ ph.force(RIG, r, th, unit) / RIG.drag_translation_N_s_per_m, rel=1e-12, abs=1e-18)
        assert g[1, k] == pytest.approx(ph.torque(RIG, r, th, unit) / RIG.drag_rotation_N_m_s_per_rad, rel=1e-12, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(r=points)
def test_gradient_matches_finite_differences_of_the_field(r):
    e = 1e-7
    fd = np.stack(
        [(ph.coil_field_per_ampere(RIG, r + e * u) - ph.coil_field_per_ampere(RIG, r - e * u)) / (2 * e) for u in np.eye(2)],
        axis=-1,
    )  # (K, i, j) = dB_i/dr_j
    grad = ph.coil_gradient_per_ampere(RIG, r)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-7 * np.abs(grad).max())
    np.testing.assert_allclose(grad, np.swapaxes(grad, -1, -2), atol=1e-15)  # curl-free


@settings(max_examples=40, deadline=None)
@given(r=points, th=headings, i1=currents, i2=currents, a=st.floats(-3, 3))
def test_superposition(r, th, i1, i2, a):
    for fn in (lambda i: ph.field(RIG, r, i), lambda i: ph.force(RIG, r, th, i), lambda i: ph.torque(RIG, r, th, i)):
        lhs = fn(a * i1 + i2)
        rhs = a * fn(i1) + fn(i2)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * (np.abs(fn(i1)).max() + np.abs(fn(i2)).max() + 1e-30))
    per = ph.coil_field_per_ampere(RIG, r)
    np.testing.assert_allclose(ph.field(RIG, r, i1), per.T @ i1, rtol=0, atol=1e-13 * np.abs(per).max() * (np.abs(i1).sum() + 1))


def test_vectorised_over_poses():
    r, th = _workspace_poses(7, 5)
    g = ph.motion_matrix(RIG, r, th)
    for n in (0, len(r) // 2, len(r) - 1):
        np.testing.assert_array_equal(g[n], ph.motion_matrix(RIG, r[n], th[n]))
    assert ph.force(RIG, r, th, np.ones((len(r), 4))).shape == (len(r), 2)


@settings(max_examples=40, deadline=None)
@given(r=points, th=headings, v=st.floats(-5e-3, 5e-3), w=st.floats(-1, 1))
def test_min_norm_currents_are_the_pseudo_inverse(r, th, v, w):
    g = ph.motion_matrix(RIG, r, th)
    i = ph.min_norm_currents(g, [v, w])
    np.testing.assert_allclose(g @ i * [1, HALF], np.array([v, w]) * [1, HALF], rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(i, np.linalg.pinv(g) @ [v, w], rtol=1e-8, atol=1e-12)


def test_damped_least_squares_near_a_singular_pose():
    g = ph.motion_matrix(RIG, np.zeros(2), 0.3)
    singular = np.stack([g[0], g[0] * 1e-6 / HALF])  # rows (almost) parallel
    v = np.array([1e-3, 0.02])
    i = ph.min_norm_currents(singular, v)
    assert np.all(np.isfinite(i)) and np.abs(i).max() < 1e3
    # Damping makes the answer a continuous function of the pose: rows a little less parallel
    # (as the needle turns by a hair) change the currents by little. Without it the solve of a
    # Gram matrix that is singular in exact arithmetic returns rounding noise (huge on one BLAS,
    # zeros on another), so its value is not asserted, only that it cannot be an answer:
    # no bounded current moves the needle along both parallel rows as asked.
    for eps in (1e-12, 1e-9):
        nearby = singular + np.array([[0.0, 0.0, 0.0, 0.0], [0.0, eps, -eps, 0.0]])[:, : singular.shape[1]]
        assert np.abs(ph.min_norm_currents(nearby, v) - i).max() < 1e-3 * max(1.0, np.abs(i).max())
    undamped = ph.min_norm_currents(singular, v, damping=0.0)
    trusted = np.all(np.isfinite(undamped)) and np.abs(undamped).max() < 1e3
    assert not (trusted and np.linalg.norm(singular @ undamped - v) < 1e-3)
    # batched input, and the well-conditioned rows keep the exact answer
    gs = np.stack([g, singular])
    both = ph.min_norm_currents(gs, np.array([[1e-3, 0.02]] * 2))
    np.testing.assert_allclose(both[0], np.linalg.pinv(g) @ [1e-3, 0.02], rtol=1e-10)
    np.testing.assert_allclose(both[1], i, rtol=1e-12)
    with pytest.raises(InputError, match="need g"):
        ph.min_norm_currents(g.T, [1, 2])


@settings(max_examples=40, deadline=None)
@given(th=headings, v=st.floats(-1, 1), w=st.floats(-1, 1))
def test_tip_kinematics(th, v, w):
    fwd = ph.body_to_tip_matrix(th, RIG.needle_length_m)
    inv = ph.tip_to_body_matrix(th, RIG.needle_length_m)
    np.testing.assert_allclose(fwd @ inv, np.eye(2), atol=1e-12)
    # differentiate r_tip = r + (l/2) h along r_dot = h v, th_dot = w
    r0 = np.array([0.001, -0.002])
    dt = 1e-7
    tip = lambda t: ph.tip_position(r0 + ph.heading_vector(th) * v * t, th + w * t, RIG.needle_length_m)
    fd = (tip(dt) - tip(-dt)) / (2 * dt)
    np.testing.assert_allclose(fwd @ [v, w], fd, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(i=st.lists(st.floats(-100, 100), min_size=4, max_size=4).map(np.array), limit=st.floats(0.5, 20))
def test_scale_to_limit_keeps_direction(i, limit):
    out = ph.scale_to_limit(i, limit)
    assert np.abs(out).max() <= limit * (1 + 1e-12)
    if np.abs(i).max() <= limit:
        np.testing.assert_array_equal(out, i)
    else:
        assert np.abs(out).max() == pytest.approx(limit)
        factor = out[np.argmax(np.abs(i))] / i[np.argmax(np.abs(i))]
        np.testing.assert_allclose(out, factor * i, rtol=1e-12, atol=1e-12)


def test_scale_to_limit_batched_and_refusals():
    out = ph.scale_to_limit(np.array([[20.0, -5, 0, 0], [1.0, 2, 3, 4], [0, 0, 0, 0]]), 10)
    np.testing.assert_allclose(out, [[10, -2.5, 0, 0], [1, 2, 3, 4], [0, 0, 0, 0]])
    with pytest.raises(InputError, match="current limit must be positive"):
        ph.scale_to_limit(np.ones(4), 0)
    with pytest.raises(InputError, match="singular at a coil"):
        ph.field(RIG, RIG.coil_positions_m[0], np.ones(4))
    with pytest.raises(InputError, match=r"shape \(\.\.\., 2\)"):
        ph.field(RIG, np.zeros(3), np.ones(4))


def test_heading_flip_reverses_turning_but_not_pushing():
    # Why tip/tail identity is a safety property: flipping h leaves h^T J h and
    # negates h x B, so a swapped localizer sees w with the wrong sign.
    r = np.array([0.01, -0.005])
    g = ph.motion_matrix(RIG, r, 0.4)
    g_flip = ph.motion_matrix(RIG, r, 0.4 + np.pi)
    np.testing.assert_allclose(g_flip[0], g[0], rtol=1e-12)
    np.testing.assert_allclose(g_flip[1], -g[1], rtol=1e-12)
