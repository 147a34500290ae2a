"""Running-suture planning, the trailing-body prediction and the feasibility checks."""

import math

import numpy as np
import pytest

from magsuture.control.planning import (
    FeasibilityConfig,
    check_path,
    predict_body,
    require_feasible,
    running_suture,
    start_pose,
    waypoint_path,
)
from magsuture.errors import InputError
from magsuture.formats.path import TissueBand, read_path, write_path
from magsuture.metrics.plots import draw_path_preview
from magsuture.rig import Rig

RIG = Rig()
L_MM = RIG.needle_length_m * 1e3


@pytest.mark.parametrize("angle", [90.0, 0.0, 30.0])
def test_running_suture_crosses_the_band_alternately(angle):
    tissue = TissueBand((2.0, -3.0), angle, 5.0, 30.0)
    path = running_suture(tissue, passes=3, bite_mm=3.0, spacing_mm=5.0, speed_mm_s=0.2)
    w = path.waypoints_mm
    assert path.kind == "running" and len(w) == 6
    a = math.radians(angle)
    axis = np.array([math.cos(a), math.sin(a)])
    normal = np.array([math.sin(a), -math.cos(a)])
    rel = w - np.asarray(tissue.center_mm)
    across, along = rel @ normal, rel @ axis
    # each pass runs from bite outside one edge to bite outside the other, alternating sides
    np.testing.assert_allclose(across, [-5.5, 5.5, 5.5, -5.5, -5.5, 5.5], atol=1e-9)
    np.testing.assert_allclose(along, [-5, -5, 0, 0, 5, 5], atol=1e-9)
    np.testing.assert_allclose(path.times_s[-1], (3 * 11 + 2 * 5) / 0.2)


def test_round_turns_are_half_circles_outside_the_tissue():
    path = running_suture(TissueBand(), passes=2, bite_mm=3.0, spacing_mm=6.0, turn="round", arc_step_deg=30)
    w = path.waypoints_mm
    turn = w[2:7]  # previous exit (5.5, -3) ... next entry (5.5, 3)
    np.testing.assert_allclose(np.linalg.norm(turn - [5.5, 0.0], axis=1), 3.0, atol=1e-9)
    assert np.all(turn[:, 0] >= 5.5 - 1e-9)


def test_planner_refuses_bad_parameters():
    with pytest.raises(InputError, match="--passes"):
        running_suture(TissueBand(), passes=0)
    with pytest.raises(InputError, match="--spacing"):
        running_suture(TissueBand(), spacing_mm=-1)
    with pytest.raises(InputError, match="waypoint 2"):
        waypoint_path(np.array([[0, 0], [1, 0], [1, 0]]))


def test_start_pose_puts_the_tip_on_q0_along_the_first_segment():
    path = waypoint_path(np.array([[1.0, 2.0], [1.0, 9.0]]))
    center, theta = start_pose(path, L_MM)
    assert theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(center, [1.0, 2.0 - L_MM / 2])


def test_body_prediction_matches_euler_integration():
    path = waypoint_path(np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 5.0], [-2.0, 5.0]]), speed_mm_s=0.5)
    body = predict_body(path, L_MM, sample_mm=0.05)
    # integrate theta_dot = (2/l) h x r_des_dot by small Euler steps
    from magsuture.control.reference import Reference

    ref = Reference(path)
    theta, dt = 0.0, 0.002
    ts = np.arange(0.0, ref.duration_s, dt)
    thetas = []
    for t in ts:
        u = ref.velocity(t)
        thetas.append(theta)
        theta += dt * (2.0 / L_MM) * (math.cos(theta) * u[1] - math.sin(theta) * u[0])
    expected = np.interp(body.t_s, ts, np.unwrap(thetas))
    np.testing.assert_allclose(np.unwrap(body.theta), expected, atol=2e-3)
    np.testing.assert_allclose(body.tip_mm, ref.position(body.t_s), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(body.tip_mm - body.tail_mm, axis=1), L_MM)
    # the last segment runs against the heading left by the first: the needle backs up
    assert body.backwards[body.waypoint == 3].any() and not body.backwards[body.waypoint == 1].any()


def test_paper_like_running_suture_is_feasible():
    check = check_path(running_suture(TissueBand()), RIG)
    assert check.ok, [p.message for p in check.problems]
    assert check.capacity_mm_s.min() > 0.4


def test_workspace_refusal_names_the_waypoint():
    path = waypoint_path(np.array([[0.0, 0.0], [20.0, 0.0], [39.0, 0.0], [39.0, 5.0]]))
    check = check_path(path, RIG)
    assert not check.ok
    first = check.problems[0]
    assert first.kind == "workspace" and first.waypoint == 2
    assert "waypoint 2 (39.00, 0.00) mm" in first.message and "38.5 mm" in first.message
    with pytest.raises(InputError, match=r"path.yaml: the rig cannot follow this path: .*waypoint 2"):
        require_feasible(check, "path.yaml")


def test_trailing_tail_leaving_the_dish_is_caught():
    # the tip stays well inside (18 mm from the centre), but backing up drags the tail out
    path = waypoint_path(np.array([[-5.0, 0.0], [10.0, 0.0], [-18.0, 0.0]]), speed_mm_s=0.2)
    check = check_path(path, RIG, FeasibilityConfig(margin_mm=2.0))
    assert [(p.kind, p.waypoint) for p in check.problems] == [("workspace", 2)]
    assert "the needle's tail reaches" in check.problems[0].message
    assert "40.5 mm (85 mm dish, 2 mm margin)" in check.problems[0].message
    assert check_path(path, RIG, FeasibilityConfig(margin_mm=0.5)).ok


def test_speed_refusal_names_the_waypoint():
    points = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0]])
    slow = check_path(waypoint_path(points, speed_mm_s=1.0), RIG)
    assert slow.ok
    reach = [slow.capacity_mm_s[slow.body.waypoint == i].min() for i in (1, 2)]
    assert reach[1] < reach[0]  # turning the tip sideways is the harder part
    # capacity is linear in the currents, so it does not depend on the path's speed
    speed = 0.5 * (reach[0] + reach[1]) / 2.0
    check = check_path(waypoint_path(points, speed_mm_s=speed), RIG)
    assert [(p.kind, p.waypoint) for p in check.problems] == [("speed", 2)]
    assert "waypoint 2 (10.00, 8.00) mm" in check.problems[0].message
    assert f"{2 * speed:.2f} mm/s" in check.problems[0].message


def test_path_file_round_trip_and_preview(tmp_path):
    path = running_suture(TissueBand((1.0, 2.0), 75.0, 4.0, 20.0), passes=3, bite_mm=2.0, spacing_mm=4.0)
    write_path(tmp_path / "p.yaml", path)
    back = read_path(tmp_path / "p.yaml")
    np.testing.assert_allclose(back.waypoints_mm, path.waypoints_mm, atol=1e-4)
    assert back.tissue.angle_deg == 75.0 and back.meta["passes"] == 3
    png = draw_path_preview(tmp_path / "p.png", back, RIG, check_path(back, RIG), size_px=200)
    import cv2

    image = cv2.imread(str(png))
    assert image.shape == (200, 200, 3)
    assert image.std() > 10  # something is drawn
