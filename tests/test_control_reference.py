"""The reference r_des(t), r_des_dot(t) of paper Sec. IV-C."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.control.reference import Reference
from magsuture.formats.path import SuturePath

W = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0], [-1.0, 0.0]])


def test_times_follow_the_papers_formula():
    ref = Reference(SuturePath(W, 0.5))
    # |q1-q0| = 5, |q2-q1| = 4, |q3-q2| = 4 at 0.5 mm/s
    np.testing.assert_allclose(ref.times_s, [0.0, 10.0, 18.0, 26.0])
    np.testing.assert_allclose(ref.times_s, SuturePath(W, 0.5).times_s)


def test_position_and_velocity_at_planted_times():
    ref = Reference(SuturePath(W, 0.5))
    np.testing.assert_allclose(ref.position(5.0), [1.5, 2.0])
    np.testing.assert_allclose(ref.velocity(5.0), [0.3, 0.4])
    np.testing.assert_allclose(ref.position(14.0), [3.0, 2.0])
    np.testing.assert_allclose(ref.velocity(14.0), [0.0, -0.5])
    np.testing.assert_allclose(ref.position(10.0), W[1])  # t_i belongs to the next segment
    np.testing.assert_allclose(ref.velocity(10.0), [0.0, -0.5])


def test_before_start_and_after_end_the_reference_rests():
    ref = Reference(SuturePath(W, 0.5))
    np.testing.assert_allclose(ref.position(-3.0), W[0])
    np.testing.assert_allclose(ref.velocity(-3.0), 0.0)
    np.testing.assert_allclose(ref.position(100.0), W[-1])
    np.testing.assert_allclose(ref.velocity(100.0), 0.0)
    assert ref(100.0).segment == len(W)


def test_repeated_waypoints_take_no_time():
    w = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    ref = Reference(SuturePath(w, 1.0))
    assert ref.duration_s == 3.0
    np.testing.assert_allclose(ref.position(2.0), [1.0, 1.0])


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=2, max_size=6),
    st.floats(0.05, 3.0),
)
def test_velocity_integrates_to_position(points, speed):
    w = np.array(points)
    if np.any(np.linalg.norm(np.diff(w, axis=0), axis=1) < 1e-3):
        return
    ref = Reference(SuturePath(w, speed))
    t = np.linspace(-1.0, ref.duration_s + 1.0, 4001)
    p = ref.position(t)
    v = ref.velocity(t)
    # trapezoid integral of r_des_dot reproduces r_des (the path is continuous)
    integral = np.concatenate([[p[0]], p[0] + np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    tol = 2 * speed * (t[1] - t[0]) * len(w)
    np.testing.assert_allclose(integral, p, atol=tol)
    speeds = np.linalg.norm(v, axis=1)
    moving = (t > 0) & (t < ref.duration_s)
    np.testing.assert_allclose(speeds[moving], speed, rtol=1e-9)
