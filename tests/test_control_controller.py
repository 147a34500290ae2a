"""The tip-tracking controller: allocation, saturations, nonholonomic handling, closed loop."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.control.controller import ControllerConfig, TipController, predict_pose, saturate
from magsuture.control.planning import start_pose
from magsuture.control.reference import Reference, ReferenceSample
from magsuture.errors import ConfigError
from magsuture.formats.path import SuturePath
from magsuture.rig.dipole import body_to_tip_matrix, motion_matrix
from magsuture.rig import Rig
from magsuture.sim.plant import Plant, PlantConfig

RIG = Rig()


def _law(**changes) -> ControllerConfig:
    """The paper's proportional law (no integral action, no friction feedforward) unless a test asks for them:
    the closed forms below are the paper's; msx's defaults add both."""
    return ControllerConfig(**{"integral_gain_per_s2": 0.0, "friction_compensation": 0.0, **changes})
L_MM = RIG.needle_length_m * 1e3


def _ref(pos, vel=(0.0, 0.0)):
    return ReferenceSample(np.asarray(pos, float), np.asarray(vel, float), 1)


def _tip_velocity_of(center_mm, theta, currents):
    """Tip velocity (mm/s) the dipole model gives for currents at a pose."""
    vw = motion_matrix(RIG, np.asarray(center_mm) * 1e-3, theta) @ currents
    return body_to_tip_matrix(theta, RIG.needle_length_m) @ vw * 1e3


def test_allocation_gives_the_commanded_tip_velocity():
    ctl = TipController(RIG, _law(slew_limit_A_per_s=1e9))
    center, theta = np.array([3.0, -2.0]), 0.7
    tip = ctl.tip_of(center, theta)
    out = ctl.step(center, theta, _ref(tip + [0.2, 0.1], [0.3, -0.1]), 1 / 30)
    # u = k e + r_des_dot, reproduced exactly through g and the tip kinematics
    np.testing.assert_allclose(out.tip_velocity_mm_s, 2.0 * np.array([0.2, 0.1]) + [0.3, -0.1])
    np.testing.assert_allclose(_tip_velocity_of(center, theta, out.currents_A), out.tip_velocity_mm_s, rtol=1e-6)


def test_sideways_demand_turns_the_needle_toward_the_path():
    ctl = TipController(RIG, _law(slew_limit_A_per_s=1e9))
    center, theta = np.zeros(2), 0.0
    tip = ctl.tip_of(center, theta)
    out = ctl.step(center, theta, _ref(tip, [0.0, 0.5]), 1 / 30)  # path to the needle's left
    assert abs(out.v_m_s) < 1e-12
    assert out.w_rad_s == pytest.approx(0.5e-3 / (RIG.needle_length_m / 2))  # counter-clockwise, toward +y
    out = ctl.step(center, theta, _ref(tip, [0.0, -0.5]), 1 / 30)
    assert out.w_rad_s < 0


def test_turn_policy_never_backs_up():
    center, theta = np.zeros(2), 0.0
    allow = TipController(RIG, _law(slew_limit_A_per_s=1e9, reverse="allow"))
    turn = TipController(RIG, _law(slew_limit_A_per_s=1e9, reverse="turn"))
    tip = allow.tip_of(center, theta)
    backwards = _ref(tip, [-0.4, 0.1])
    a = allow.step(center, theta, backwards, 1 / 30)
    b = turn.step(center, theta, backwards, 1 / 30)
    assert a.v_m_s < 0 and not a.reversing
    assert b.v_m_s == 0 and b.reversing
    assert b.w_rad_s == pytest.approx(np.hypot(0.4, 0.1) * 1e-3 / (RIG.needle_length_m / 2))  # toward +y side
    # an exact reversal turns counter-clockwise rather than standing still
    c = turn.step(center, theta, _ref(tip, [-0.4, 0.0]), 1 / 30)
    assert c.v_m_s == 0 and c.w_rad_s > 0


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-15, 15), st.floats(-15, 15), st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi), st.floats(20.0, 200.0),
)
def test_current_scaling_keeps_the_direction_of_motion(x, y, theta, direction, speed):
    ctl = TipController(RIG, _law(slew_limit_A_per_s=1e9, tip_speed_limit_mm_s=1e3, feedback_limit_mm_s=1e3))
    center = np.array([x, y])
    u = speed * np.array([np.cos(direction), np.sin(direction)])
    out = ctl.step(center, theta, _ref(ctl.tip_of(center, theta), u), 1 / 30)
    assert np.max(np.abs(out.currents_A)) <= RIG.current_limit_A + 1e-9
    achieved = _tip_velocity_of(center, theta, out.currents_A)
    if out.current_scale < 1:
        assert np.max(np.abs(out.currents_A)) == pytest.approx(RIG.current_limit_A)
    # same direction as demanded, shorter by exactly the scale factor
    np.testing.assert_allclose(achieved, u * out.current_scale, rtol=1e-6, atol=1e-9)


def test_clipping_each_coil_would_turn_the_motion():
    """Why the controller scales: per-coil clipping at a pose with a big demand turns the tip's motion."""
    ctl = TipController(RIG, _law(slew_limit_A_per_s=1e9, tip_speed_limit_mm_s=1e3, feedback_limit_mm_s=1e3))
    center, theta = np.array([10.0, 5.0]), 0.4
    u = np.array([40.0, 25.0])
    raw = ctl.allocate(center, theta, *ctl.body_velocity(theta, u)[:2])
    assert np.max(np.abs(raw)) > RIG.current_limit_A
    clipped = np.clip(raw, -RIG.current_limit_A, RIG.current_limit_A)
    d_clip = _tip_velocity_of(center, theta, clipped)
    cos_clip = d_clip @ u / np.linalg.norm(d_clip) / np.linalg.norm(u)
    out = ctl.step(center, theta, _ref(ctl.tip_of(center, theta), u), 1 / 30)
    d_scaled = _tip_velocity_of(center, theta, out.currents_A)
    cos_scaled = d_scaled @ u / np.linalg.norm(d_scaled) / np.linalg.norm(u)
    assert cos_scaled == pytest.approx(1.0, abs=1e-9)
    assert cos_clip < 0.999


def test_feedback_and_speed_saturate_so_a_jump_is_no_current_spike():
    ctl = TipController(RIG, _law(slew_limit_A_per_s=1e9, feedback_limit_mm_s=2.0, tip_speed_limit_mm_s=3.0))
    center, theta = np.zeros(2), 0.3
    tip = ctl.tip_of(center, theta)
    out = ctl.step(center, theta, _ref(tip + [23.5, 0.0], [0.2, 0.0]), 1 / 30)  # a flip-sized jump
    assert out.feedback_saturated
    np.testing.assert_allclose(out.tip_velocity_mm_s, np.array([2.0, 0.0]) + [0.2, 0.0])
    out = ctl.step(center, theta, _ref(tip + [0.0, 50.0], [0.0, 2.5]), 1 / 30)
    assert out.speed_capped and np.linalg.norm(out.tip_velocity_mm_s) == pytest.approx(3.0)


def test_saturate_keeps_direction():
    v, hit = saturate(np.array([3.0, 4.0]), 1.0)
    assert hit
    np.testing.assert_allclose(v, [0.6, 0.8])
    v, hit = saturate(np.array([0.3, 0.4]), 1.0)
    assert not hit
    np.testing.assert_allclose(v, [0.3, 0.4])


def test_slew_limit_bounds_every_coils_change():
    ctl = TipController(RIG, _law(slew_limit_A_per_s=6.0, tip_speed_limit_mm_s=50, feedback_limit_mm_s=50))
    center, theta = np.zeros(2), 0.0
    tip = ctl.tip_of(center, theta)
    previous = np.zeros(4)
    for _ in range(10):
        out = ctl.step(center, theta, _ref(tip, [20.0, 5.0]), 0.05)
        assert np.max(np.abs(out.currents_A - previous)) <= 6.0 * 0.05 + 1e-12
        previous = out.currents_A
    assert out.slew_limited or np.max(np.abs(out.currents_A)) > 0


def test_config_refuses_bad_values():
    with pytest.raises(ConfigError, match="reverse"):
        _law(reverse="backwards")
    with pytest.raises(ConfigError, match="gain_per_s"):
        _law(gain_per_s=0)


def test_predict_pose_without_friction_matches_the_model_plant():
    plant = Plant(RIG, replace(PlantConfig.ideal(), substep_s=1e-4), rng=np.random.default_rng(0), centre_m=(0.002, -0.001), theta=0.5)
    currents = np.array([2.0, -1.0, 0.5, 1.5])
    center, theta = predict_pose(RIG, np.array([2.0, -1.0]), 0.5, currents, 0.1, friction_scale=0.0)
    state = plant.step(currents, 0.1)
    np.testing.assert_allclose(center, state.centre_m * 1e3, atol=2e-4)
    assert theta == pytest.approx(state.theta, abs=1e-4)


def _plant_with_rig_friction(static_ratio):
    config = replace(
        PlantConfig.ideal(), substep_s=1e-4, friction=True,
        kinetic_friction_N=RIG.friction_force_N, static_friction_N=static_ratio * RIG.friction_force_N,
        kinetic_friction_torque_N_m=RIG.friction_torque_N_m, static_friction_torque_N_m=static_ratio * RIG.friction_torque_N_m,
    )
    return Plant(RIG, config, rng=np.random.default_rng(0), centre_m=(0.002, -0.001), theta=0.5)


def test_predict_pose_with_friction_matches_a_sliding_plant_with_the_rigs_friction():
    # 6 A drive the needle well past the breakaway: it slides at (|h.F| - f) / c_t and turns likewise.
    currents = np.array([6.0, -3.0, 1.5, 4.5])
    state = _plant_with_rig_friction(1.0).step(currents, 0.1)
    center, theta = predict_pose(RIG, np.array([2.0, -1.0]), 0.5, currents, 0.1)
    np.testing.assert_allclose(center, state.centre_m * 1e3, atol=2e-3)  # 0.4 mm and 8 deg in one midpoint step
    assert theta == pytest.approx(state.theta, abs=3e-4)
    free, free_theta = predict_pose(RIG, np.array([2.0, -1.0]), 0.5, currents, 0.1, friction_scale=0.0)
    assert np.linalg.norm(free - center) > 0.05 and abs(free_theta - theta) > 1e-3  # friction matters at this drive


def test_below_the_breakaway_the_model_and_the_plant_keep_the_needle_still():
    # A drive above the sliding friction but below the breakaway: a resting needle stays put,
    # and the model asked for the least motion (friction_scale = breakaway_ratio) says so.
    center0 = np.array([2.0, -1.0])
    v_per_A, w_per_A = motion_matrix(RIG, center0 * 1e-3, 0.5)
    v_slide = RIG.friction_force_N / RIG.drag_translation_N_s_per_m
    w_slide = RIG.friction_torque_N_m / RIG.drag_rotation_N_m_s_per_rad
    currents = TipController(RIG).allocate(center0, 0.5, 1.2 * v_slide, 1.2 * w_slide)
    assert abs(v_per_A @ currents) < RIG.breakaway_ratio * v_slide and abs(w_per_A @ currents) < RIG.breakaway_ratio * w_slide
    state = _plant_with_rig_friction(RIG.breakaway_ratio).step(currents, 0.5)
    np.testing.assert_allclose(state.centre_m * 1e3, center0, atol=1e-12)
    center, theta = predict_pose(RIG, center0, 0.5, currents, 0.5, friction_scale=RIG.breakaway_ratio)
    np.testing.assert_allclose(center, center0, atol=1e-12)
    assert theta == 0.5
    moving, _ = predict_pose(RIG, center0, 0.5, currents, 0.5)
    assert np.linalg.norm(moving - center0) > 0  # a needle already sliding keeps going


def _closed_loop(path, plant_config, *, seconds, noise_mm=0.0, offset_mm=(0.0, 0.0), rate=30.0, seed=0):
    ref = Reference(path)
    center, theta = start_pose(path, L_MM)
    plant = Plant(RIG, plant_config, rng=np.random.default_rng(seed), centre_m=(center + offset_mm) * 1e-3, theta=theta)
    ctl = TipController(RIG, _law())
    rng = np.random.default_rng(seed + 1)
    dt = 1.0 / rate
    errors = []
    for k in range(int(seconds * rate)):
        t = k * dt
        s = plant.state
        measured = s.centre_m * 1e3 + noise_mm * rng.standard_normal(2)
        errors.append(np.linalg.norm(s.tip_m * 1e3 - ref.position(t)))
        plant.step(ctl.step(measured, s.theta, ref(t), dt).currents_A, dt)
    return np.array(errors)


FAST_IDEAL = replace(PlantConfig.ideal(), substep_s=1 / 120)
PATH = SuturePath(np.array([[-5.0, -2.0], [4.0, -2.0], [4.0, 2.0], [-3.0, 2.0]]), 1.0)


def test_closed_loop_tracks_the_model_plant_tightly():
    errors = _closed_loop(PATH, FAST_IDEAL, seconds=8.0)
    rms = float(np.sqrt(np.mean(errors**2)))
    assert rms < 0.03, rms  # corners of a 1 mm/s path dominate; between them it is ~1e-4 mm
    assert errors.max() < 0.25


def test_closed_loop_pulls_an_offset_tip_onto_the_path():
    errors = _closed_loop(SuturePath(np.array([[-5.0, 0.0], [5.0, 0.0]]), 0.5), FAST_IDEAL, seconds=5.0, offset_mm=(0.0, 1.0))
    assert errors[0] == pytest.approx(1.0, abs=1e-6)
    # saturated at 2 mm/s, then e' = -k e: well under 1% left after 5 s
    assert errors[-1] < 0.01


def test_noise_passes_with_the_predicted_gain():
    errors = _closed_loop(SuturePath(np.array([[-5.0, 0.0], [5.0, 0.0]]), 0.5), FAST_IDEAL, seconds=15.0, noise_mm=0.3)
    rms = float(np.sqrt(np.mean(errors[60:] ** 2)))
    # first-order discrete loop driven by white noise: sigma * sqrt(k dt / (2 - k dt)) per axis, tip = centre + ...
    predicted = 0.3 * np.sqrt(2.0 * (2 / 30) / (2 - 2 / 30))
    assert 0.5 * predicted < rms < 1.6 * predicted, (rms, predicted)


def _track_with_friction(config: ControllerConfig, seconds: float = 40.0) -> float:
    """RMS tip error (mm) over the second half of a 0.2 mm/s line on a plant with friction."""
    path = SuturePath(np.array([[-4.0, 0.0], [6.0, 0.0]]), 0.2)
    ref = Reference(path)
    center, theta = start_pose(path, RIG.needle_length_m * 1e3)
    plant_cfg = replace(PlantConfig.ideal(), friction=True)
    plant = Plant(RIG, plant_cfg, rng=np.random.default_rng(0), centre_m=center * 1e-3, theta=theta)
    ctl = TipController(RIG, config)
    dt, errors = 1 / 30, []
    for n in range(int(seconds * 30)):
        s = plant.state
        out = ctl.step(s.centre_m * 1e3, s.theta, ref(n * dt), dt)
        s = plant.step(out.currents_A, dt)
        errors.append(np.linalg.norm(s.tip_m * 1e3 - ref((n + 1) * dt).position_mm))
    return float(np.sqrt(np.mean(np.square(errors[len(errors) // 2:]))))


def test_integral_term_removes_the_friction_lag():
    proportional = _track_with_friction(_law(gain_per_s=2.0))
    integral = _track_with_friction(_law(gain_per_s=2.0, integral_gain_per_s2=1.0))
    # P lags by about (kinetic friction as a speed) / k = 1.5 / 2 mm; the integral removes most of it.
    assert 0.4 < proportional < 1.2
    assert integral < 0.4 * proportional


def test_integral_is_bounded_by_the_feedback_limit():
    ctl = TipController(RIG, _law(gain_per_s=2.0, integral_gain_per_s2=1.0, feedback_limit_mm_s=4.0))
    far = _ref((30.0, 0.0))
    for _ in range(300):  # a large error that saturates the proportional term must not wind up
        ctl.step(np.array([0.0, 0.0]), 0.0, far, 1 / 30)
    assert np.linalg.norm(ctl._integral) * 1.0 <= 4.0 + 1e-9
    with pytest.raises(ConfigError):
        _law(integral_gain_per_s2=-1.0)
