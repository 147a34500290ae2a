"""The safety supervisor's verdicts, one check at a time."""

import math
from dataclasses import replace

import numpy as np
import pytest

from magsuture.errors import ConfigError
from magsuture.rig import Rig
from magsuture.servo.safety import STATUS_NAMES, SafetyConfig, SafetySupervisor, Status
from magsuture.servo.sensors import Measurement, contain_in_needle, distrust_occluded_end, is_partial_view, missing

RIG = Rig()


def _m(x, y, theta):
    return Measurement(np.array([x, y], float), float(theta), True)


def test_a_measurement_near_the_prediction_is_trusted():
    s = SafetySupervisor(RIG)
    v = s.assess(_m(1.0, 2.0, 0.5), 0.0, None)
    assert v.status == Status.OK and v.stop is None
    v = s.assess(_m(1.5, 2.0, 0.6), 0.1, (np.array([1.0, 2.0]), 0.5))
    assert v.status == Status.OK
    np.testing.assert_allclose(v.center_mm, [1.5, 2.0])


@pytest.mark.parametrize(
    "jump", [(2.5, 0.0, 0.0), (0.0, 0.0, math.radians(25)), (0.0, 0.0, math.pi - math.radians(25)), (2.5, 0.0, math.pi)]
)
def test_implausible_jumps_and_flips_are_rejected_and_coasted(jump):
    s = SafetySupervisor(RIG)
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    predicted = (np.array([0.1, 0.0]), 0.3)
    v = s.assess(_m(0.1 + jump[0], jump[1], 0.3 + jump[2]), 0.033, predicted)
    assert v.status == Status.REJECTED_JUMP and v.stop is None
    np.testing.assert_allclose(v.center_mm, predicted[0])  # control continues on the prediction
    assert v.theta == pytest.approx(0.3)
    assert v.events[0][0] == Status.LOCALIZATION_LOST and "jumped" in v.events[0][1]


@pytest.mark.parametrize("turn_deg", [180.0, 174.0, -175.0])
def test_a_heading_reversed_against_the_prediction_is_turned_back_and_trusted(turn_deg):
    s = SafetySupervisor(RIG)
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    v = s.assess(_m(0.2, 0.0, 0.3 + math.radians(turn_deg)), 0.033, (np.array([0.1, 0.0]), 0.3))
    assert v.status == Status.FLIPPED and v.stop is None and not v.events
    np.testing.assert_allclose(v.center_mm, [0.2, 0.0])  # the centre is kept
    assert v.theta == pytest.approx(0.3 + math.radians(turn_deg - 180.0) if turn_deg > 0 else 0.3 + math.radians(turn_deg + 180.0))


def test_stale_localization_stops_after_the_timeout():
    s = SafetySupervisor(RIG, SafetyConfig(stale_timeout_s=0.5))
    s.assess(_m(0.0, 0.0, 0.0), 0.0, None)
    pred = (np.zeros(2), 0.0)
    for t in (0.1, 0.3, 0.5):
        v = s.assess(missing("no needle"), t, pred)
        assert v.status == Status.COASTING and v.stop is None
    v = s.assess(missing("no needle"), 0.55, pred)
    assert v.stop.code == Status.STALE_LOCALIZATION
    assert "0.55 s (timeout 0.5 s); last: no needle" in v.stop.reason


def test_no_localization_from_the_start_also_goes_stale():
    s = SafetySupervisor(RIG, SafetyConfig(stale_timeout_s=0.2))
    assert s.assess(missing("warming up"), 0.0, None).center_mm is None
    v = s.assess(missing("warming up"), 0.3, None)
    assert v.stop.code == Status.STALE_LOCALIZATION and "since the start" in v.stop.reason


def test_regaining_localization_is_an_event():
    s = SafetySupervisor(RIG)
    s.assess(_m(0.0, 0.0, 0.0), 0.0, None)
    s.assess(missing("blood"), 0.1, (np.zeros(2), 0.0))
    v = s.assess(_m(0.0, 0.0, 0.0), 0.2, (np.zeros(2), 0.0))
    assert [code for code, _ in v.events] == [Status.LOCALIZATION_REGAINED]


def test_pose_outside_the_workspace_stops_naming_the_end():
    s = SafetySupervisor(RIG)  # rig margin 2 mm: workspace radius 40.5 mm
    v = s.assess(_m(-30.0, 0.0, 0.0), 0.0, None)  # tail at -41.75
    assert v.stop.code == Status.OUTSIDE_WORKSPACE
    assert "needle tail at (-41.8, 0.0) mm is 41.8 mm from the dish centre; the workspace ends at 40.5 mm" in v.stop.reason
    assert SafetySupervisor(RIG).assess(_m(-28.0, 0.0, 0.0), 0.0, None).stop is None


def test_readback_mismatch_needs_consecutive_bad_ticks():
    s = SafetySupervisor(RIG, SafetyConfig(readback_bad_ticks=3, readback_tolerance_A=0.3))
    cmd = np.array([2.0, 0.0, -1.0, 0.0])
    assert s.check_readback(cmd, cmd + 0.2) is None
    assert s.check_readback(cmd, cmd + [0, 0, 0.5, 0]) is None
    assert s.check_readback(cmd, cmd + [0, 0, 0.5, 0]) is None
    stop = s.check_readback(cmd, cmd + [0, 0, 0.5, 0])
    assert stop.code == Status.READBACK_MISMATCH and "coil 3 reads -0.500 A for a command of -1.000 A" in stop.reason
    assert s.check_readback(cmd, None) is None  # a driver without read-back


def test_startup_requires_zero_readback():
    s = SafetySupervisor(RIG)
    assert s.check_startup_readback(np.zeros(4)) is None
    stop = s.check_startup_readback(np.array([0.0, 0.4, 0.0, 0.0]))
    assert stop.code == Status.STARTUP_CHECK_FAILED and "expected zero" in stop.reason


def test_tracking_and_command_checks():
    s = SafetySupervisor(RIG, SafetyConfig(max_tracking_error_mm=5.0))
    assert s.check_tracking(4.9) is None
    assert s.check_tracking(5.1).code == Status.TRACKING_LOST
    assert s.check_command(np.array([np.nan, 0, 0, 0])).code == Status.INVALID_COMMAND
    assert s.check_command(np.array([10.5, 0, 0, 0])).code == Status.INVALID_COMMAND
    assert s.check_command(np.array([10.0, -10.0, 0, 0])) is None


def test_codes_and_config():
    assert all(code >= 100 for code in Status if code.is_stop)
    assert STATUS_NAMES[104] == "stale_localization"
    assert not Status.END_OF_PATH.is_fault and Status.DRIVER_ERROR.is_fault
    with pytest.raises(ConfigError, match="stale_timeout_s"):
        SafetyConfig(stale_timeout_s=0)


def _partial(seen_from_mm, seen_to_mm, basis="both", theta=0.4):
    """A measurement that saw the stretch [seen_from, seen_to] (mm along the axis from the true centre at 0)."""
    u = np.array([math.cos(theta), math.sin(theta)])
    ends = np.array([seen_from_mm * u, seen_to_mm * u]) + np.array([3.0, -2.0])
    return Measurement(ends.mean(axis=0), theta, True, "", 0.0, ends, basis)


def test_a_partial_view_is_placed_from_the_prior_within_what_it_shows():
    L = 23.5
    true_center = np.array([3.0, -2.0])
    m = _partial(-10.0, -3.0)  # 7 mm near the tail seen, both ends called visible: centre 6.5 mm short
    assert np.linalg.norm(m.center_mm - true_center) > 6.0
    # A prior near the truth (1 mm along, 0.5 mm across) puts the centre 1 mm from the truth, on the measured axis.
    u = np.array([math.cos(0.4), math.sin(0.4)])
    n = np.array([-u[1], u[0]])
    got = contain_in_needle(m, true_center + 1.0 * u + 0.5 * n, L)
    np.testing.assert_allclose(got.center_mm, true_center + 1.0 * u, atol=1e-9)
    assert got.theta == m.theta and "7.0 mm of the needle seen" in got.reason
    # A prior far ahead is held back: the seen tail must stay inside the needle.
    got = contain_in_needle(m, true_center + 30.0 * u, L)
    np.testing.assert_allclose((got.visible_mm[0] - got.center_mm) @ u, -L / 2, atol=1e-9)
    # Nothing changes for a needle seen whole, one placed from a known end, or a failed measurement.
    whole = _partial(-11.0, 11.5)
    assert contain_in_needle(whole, true_center + 5 * u, L) is whole
    from_tail = _partial(-10.0, -3.0, basis="tail")
    assert contain_in_needle(from_tail, true_center, L) is from_tail
    assert not contain_in_needle(missing("no needle"), true_center, L).ok


def test_a_view_longer_than_the_needle_holds_it_where_it_fits():
    L = 23.5
    true_center = np.array([3.0, -2.0])
    u = np.array([math.cos(0.4), math.sin(0.4)])
    # The needle plus 4 mm of a fibre in line beyond its tail: the midpoint is 2 mm short.
    m = _partial(-L / 2 - 4.0, L / 2)
    assert is_partial_view(m)
    # A prior far ahead (or behind) is held where the needle still fits inside the view.
    ahead = contain_in_needle(m, true_center + 10.0 * u, L)
    np.testing.assert_allclose(ahead.center_mm, true_center, atol=1e-9)
    behind = contain_in_needle(m, true_center - 10.0 * u, L)
    np.testing.assert_allclose(behind.center_mm, true_center - 4.0 * u, atol=1e-9)
    inside = contain_in_needle(m, true_center - 1.0 * u, L)
    np.testing.assert_allclose(inside.center_mm, true_center - 1.0 * u, atol=1e-9)
    # Up to 1.5 mm over is a needle seen whole (a mask a little long).
    whole = _partial(-L / 2 - 1.4, L / 2)
    assert not is_partial_view(whole) and contain_in_needle(whole, true_center + 5 * u, L) is whole


def test_rejected_measurements_that_agree_with_each_other_re_seed_the_track():
    s = SafetySupervisor(RIG, SafetyConfig(reseed_frames=5))
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    predicted = (np.array([0.0, 0.0]), 0.3)  # a prediction that a few bad frames drew 3 mm away
    statuses = []
    for k in range(5):
        v = s.assess(_m(3.0 + 0.1 * k, 0.0, 0.3 + math.radians(12.0)), 0.033 * (k + 1), predicted)
        statuses.append(v.status)
    assert statuses[:4] == [Status.REJECTED_JUMP] * 4 and statuses[4] == Status.OK
    np.testing.assert_allclose(v.center_mm, [3.4, 0.0])
    assert any(code == Status.LOCALIZATION_RESEEDED and "5 rejected measurements in a row" in why for code, why in v.events)


@pytest.mark.parametrize("anchored", [False, True], ids=["partial views between", "whole views between"])
def test_partial_views_placed_from_the_prediction_do_not_break_a_row_of_rejected_ones(anchored):
    # Servo scene C seed 1 near the path's end: the needle slid on 2-3 mm while partial views,
    # placed from the prediction, held the estimate back; the views that saw it whole were rejected
    # as jumps, one between two partial views each time, and the run went stale.
    s = SafetySupervisor(RIG, SafetyConfig(reseed_frames=5, stale_timeout_s=10.0))
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    predicted = (np.array([0.0, 0.0]), 0.3)
    u = np.array([math.cos(0.3), math.sin(0.3)])
    t, reseeded = 0.0, False
    for k in range(6):
        t += 0.033
        whole = s.assess(_m(*(2.6 + 0.05 * k) * u, 0.3), t, predicted)
        reseeded |= any(code == Status.LOCALIZATION_RESEEDED for code, _ in whole.events)
        t += 0.033
        between = s.assess(_m(0.1, 0.0, 0.3), t, predicted, anchored=anchored)  # agrees with the prediction
        assert between.status == Status.OK
    assert reseeded != anchored


def test_rejected_measurements_that_scatter_never_re_seed():
    s = SafetySupervisor(RIG, SafetyConfig(reseed_frames=3, stale_timeout_s=10.0))
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    predicted = (np.array([0.0, 0.0]), 0.3)
    for k in range(12):  # look-alikes 3 mm away on alternating sides
        v = s.assess(_m(3.0 * (-1) ** k, 3.0, 0.3), 0.033 * (k + 1), predicted)
        assert v.status == Status.REJECTED_JUMP
    far = SafetySupervisor(RIG, SafetyConfig(reseed_frames=3, stale_timeout_s=10.0))  # steady, but 8 mm off: another object
    far.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    assert all(far.assess(_m(8.0, 0.0, 0.3), 0.033 * (k + 1), predicted).status == Status.REJECTED_JUMP for k in range(10))
    off = SafetySupervisor(RIG, SafetyConfig(reseed_frames=0, stale_timeout_s=10.0))
    off.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    assert all(off.assess(_m(3.0, 0.0, 0.3), 0.033 * (k + 1), predicted).status == Status.REJECTED_JUMP for k in range(10))


# -- a view that ends at the tissue --------------------------------------------------------------------

BAND = np.array([[-2.5, -15.0], [2.5, -15.0], [2.5, 15.0], [-2.5, 15.0]])  # the running suture's band, x in [-2.5, 2.5]


def _placed_from_tip(tip_x, seen_from_x, length=23.5):
    """A needle along +x whose mask runs from ``seen_from_x`` to the band's edge, placed from that edge as its tip."""
    edge = min(tip_x, -2.5)
    visible = np.array([[seen_from_x, 0.0], [edge, 0.0]])
    return Measurement(np.array([edge - length / 2, 0.0]), 0.0, True, "centre placed from the tip", 0.0, visible, "tip")


def test_a_view_placed_from_an_end_at_the_tissue_is_placed_from_its_other_end():
    m = _placed_from_tip(tip_x=0.5, seen_from_x=-20.0)
    out = distrust_occluded_end(m, [BAND])
    assert out.basis == "tail" and "ends at the tissue" in out.reason and "had not confirmed the tail" in out.reason
    np.testing.assert_allclose(out.center_mm, [-20.0 + 11.75, 0.0])
    assert not is_partial_view(out)
    # At the tissue 2 mm short of the needle the edge is not the tip (the tolerance, 1.5 mm);
    # 1 mm short is a needle seen whole, its mask a little short.
    short = distrust_occluded_end(_placed_from_tip(tip_x=0.5, seen_from_x=-24.0), [BAND])
    assert short.basis == "tail"
    np.testing.assert_allclose(short.center_mm, [-24.0 + 11.75, 0.0])
    whole = _placed_from_tip(tip_x=0.5, seen_from_x=-25.0)
    assert distrust_occluded_end(whole, [BAND]) is whole
    # Crossing the band with its tip out beyond it, 9 mm unseen: still placed from the tail; 12 mm unseen is not.
    crossing = distrust_occluded_end(_placed_from_tip(tip_x=0.5, seen_from_x=-17.0), [BAND])
    assert crossing.basis == "tail"
    assert distrust_occluded_end(_placed_from_tip(tip_x=0.5, seen_from_x=-14.0), [BAND]).basis == "guess"
    # A scrap at the tissue (6 mm seen, 17.5 mm unseen): its other end may be where the mask gave up.
    scrap = distrust_occluded_end(_placed_from_tip(tip_x=0.5, seen_from_x=-8.5), [BAND])
    assert scrap.basis == "guess" and is_partial_view(scrap) and "6.0 mm seen" in scrap.reason
    np.testing.assert_allclose(scrap.center_mm, [(-8.5 - 2.5) / 2, 0.0])


def test_an_unconfirmed_end_far_from_the_prediction_does_not_place_a_view_at_the_tissue():
    # The tip 0.5 mm into the band, the mask 3 mm short of the hidden tail: placed from that end the
    # needle comes out 3 mm ahead. The prediction (the needle where it is) says the end is not the tail.
    m = _placed_from_tip(tip_x=0.5, seen_from_x=-20.0)
    true_center = np.array([0.5 - 11.75, 0.0])
    out = distrust_occluded_end(m, [BAND], prior_center_mm=true_center, max_unconfirmed_off_mm=2.0)
    assert out.basis == "guess" and is_partial_view(out) and "3.0 mm from where the prediction puts it" in out.reason
    np.testing.assert_allclose(out.center_mm, [(-20.0 - 2.5) / 2, 0.0])
    # Where the prediction puts the tail there, or without a prediction, the view is placed from it.
    agreeing = distrust_occluded_end(m, [BAND], prior_center_mm=np.array([-9.0, 0.0]), max_unconfirmed_off_mm=2.0)
    assert agreeing.basis == "tail"
    np.testing.assert_allclose(agreeing.center_mm, [-20.0 + 11.75, 0.0])
    assert distrust_occluded_end(m, [BAND]).basis == "tail"
    # A view whose both ends the localizer confirmed is placed from the one away from the tissue, prediction or not.
    visible = np.array([[-20.0, 0.0], [-2.5, 0.0]])
    both = Measurement(visible.mean(axis=0), 0.0, True, "", 0.0, visible, "both")
    assert distrust_occluded_end(both, [BAND], prior_center_mm=true_center, max_unconfirmed_off_mm=2.0).basis == "tail"


def test_a_view_of_both_ends_with_one_at_the_tissue_is_placed_from_the_other():
    # Both ends checked by the localizer, the tip side at the band's edge: the needle goes on under the
    # tissue, and its tail places it.
    visible = np.array([[-22.0, 0.0], [-2.5, 0.0]])
    m = Measurement(visible.mean(axis=0), 0.0, True, "", 0.0, visible, "both")
    out = distrust_occluded_end(m, [BAND])
    assert out.basis == "tail" and "centre placed from the tail" in out.reason
    np.testing.assert_allclose(out.center_mm, [-22.0 + 11.75, 0.0])
    assert not is_partial_view(out)
    # Named the other way round (the track reversed), the same needle is placed from the same end.
    back = distrust_occluded_end(m.reversed(), [BAND])
    assert back.basis == "tip"
    np.testing.assert_allclose(back.center_mm, out.center_mm, atol=1e-9)
    # Both ends at tissue: the place along the axis is unknown.
    two = [BAND, BAND - np.array([21.0, 0.0])]  # a second band at x in [-23.5, -18.5]
    both = distrust_occluded_end(Measurement(np.array([-11.0, 0.0]), 0.0, True, "", 0.0, np.array([[-19.5, 0.0], [-2.5, 0.0]]), "both"), two)
    assert both.basis == "guess" and is_partial_view(both)
    # A 6 mm scrap of both ends at the tissue: the other end is where the mask gave up, not the tail.
    scrap = distrust_occluded_end(Measurement(np.array([-5.5, 0.0]), 0.0, True, "", 0.0, np.array([[-8.5, 0.0], [-2.5, 0.0]]), "both"), [BAND])
    assert scrap.basis == "guess" and is_partial_view(scrap)
    # Away from the tissue, or seen whole, it is left alone.
    free = Measurement(np.array([-15.0, 0.0]), 0.0, True, "", 0.0, np.array([[-25.0, 0.0], [-5.0, 0.0]]), "both")
    assert distrust_occluded_end(free, [BAND]) is free
    whole = Measurement(np.array([-14.0, 0.0]), 0.0, True, "", 0.0, np.array([[-25.5, 0.0], [-2.5, 0.0]]), "both")
    assert distrust_occluded_end(whole, [BAND]) is whole


@pytest.mark.parametrize("case", ["end away from the band", "placed from the free end", "seen whole", "no occluder"])
def test_other_views_are_left_as_they_are(case):
    m = _placed_from_tip(tip_x=-5.0, seen_from_x=-20.0)
    occluders = [BAND]
    if case == "end away from the band":
        m = replace(m, visible_mm=np.array([[-20.0, 0.0], [-4.5, 0.0]]))  # 2 mm from the edge, beyond the 1.5 mm tolerance
    elif case == "placed from the free end":
        m = replace(_placed_from_tip(tip_x=0.5, seen_from_x=-20.0), basis="tail")
    elif case == "seen whole":
        m = _placed_from_tip(tip_x=0.5, seen_from_x=-26.0)  # all 23.5 mm seen: the end at the band is the tip
    else:
        occluders = []
    assert distrust_occluded_end(m, occluders) is m


def test_a_reversed_measurement_is_the_same_needle_named_the_other_way_round():
    m = Measurement(np.array([1.0, -2.0]), 0.3, True, "seen", 0.01, np.array([[-9.0, -5.0], [10.0, 1.0]]), "tip")
    r = m.reversed()
    assert r.theta == pytest.approx(0.3 - math.pi) and r.basis == "tail" and r.reason == "seen"
    np.testing.assert_array_equal(r.center_mm, m.center_mm)
    np.testing.assert_array_equal(r.visible_mm, m.visible_mm[::-1])
    np.testing.assert_allclose(r.tip_mm(), m.center_mm - (m.tip_mm() - m.center_mm))
    back = r.reversed()
    assert back.theta == pytest.approx(m.theta) and back.basis == "tip"
    np.testing.assert_array_equal(back.visible_mm, m.visible_mm)
    assert missing("blood").reversed().reason == "blood"


def test_a_view_longer_than_the_needle_is_placed_from_the_end_the_prediction_agrees_with():
    from magsuture.servo.sensors import place_long_view

    L = 23.5
    true_center = np.array([3.0, -2.0])
    u = np.array([math.cos(0.4), math.sin(0.4)])
    m = _partial(-L / 2 - 5.0, L / 2)  # a fibre 5 mm in line beyond the tail
    got = place_long_view(m, true_center + 1.0 * u, L)  # the prediction 1 mm off
    assert got.basis == "tip" and "longer than the needle: placed from the tip" in got.reason
    np.testing.assert_allclose(got.center_mm, true_center, atol=1e-9)
    assert not is_partial_view(got)
    m = _partial(-L / 2, L / 2 + 5.0)  # ... or beyond the tip
    got = place_long_view(m, true_center - 1.0 * u, L)
    assert got.basis == "tail"
    np.testing.assert_allclose(got.center_mm, true_center, atol=1e-9)
    # A view of about the needle's length, a short one, or one placed from an end: as they are.
    for same in (_partial(-L / 2 - 1.0, L / 2), _partial(-5.0, 5.0), _partial(-L / 2 - 5.0, L / 2, basis="tip")):
        assert place_long_view(same, true_center, L) is same


def test_a_short_view_with_an_end_where_the_prediction_puts_one_is_placed_from_it():
    from magsuture.servo.sensors import place_from_agreeing_end

    L = 23.5
    true_center = np.array([3.0, -2.0])
    u = np.array([math.cos(0.4), math.sin(0.4)])
    m = _partial(-L / 2, L / 2 - 6.0)  # the tail, and the crest fading 6 mm short of the tip
    got = place_from_agreeing_end(m, true_center + 0.8 * u, L)  # the prediction 0.8 mm off
    assert got.basis == "tail" and "placed from the tail" in got.reason
    np.testing.assert_allclose(got.center_mm, true_center, atol=1e-9)
    assert not is_partial_view(got)
    got = place_from_agreeing_end(_partial(-L / 2 + 8.0, L / 2), true_center - 0.5 * u, L)
    assert got.basis == "tip"
    np.testing.assert_allclose(got.center_mm, true_center, atol=1e-9)
    # Neither end where the prediction puts one (a middle part), a whole view, one placed already, or
    # a prediction further off than the tolerance: as they are.
    for same, prior in ((_partial(-5.0, 5.0), true_center), (_partial(-L / 2, L / 2 - 1.0), true_center),
                        (_partial(-L / 2, L / 2 - 6.0, basis="tip"), true_center), (_partial(-L / 2, L / 2 - 6.0), true_center + 1.2 * u)):
        assert place_from_agreeing_end(same, prior, L) is same


def test_a_turned_track_coasts_from_the_turned_pose():
    # Servo scene D seed 77: at the start the loop turned the track by 180 deg (the localizer had named
    # the tail the tip), the next view was rejected, and the coast check measured the predicted tip
    # against the other end of the last trusted pose: 23.5 mm "unseen", a stop on the second tick.
    cfg = SafetyConfig(max_coast_mm=1.0, stale_timeout_s=10.0)
    turned = (np.array([0.0, 0.0]), 0.3 + math.pi)
    s = SafetySupervisor(RIG, cfg)
    s.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    s.turn_track()
    v = s.assess(missing("blood"), 0.033, turned)
    assert v.stop is None and v.status == Status.COASTING
    unturned = SafetySupervisor(RIG, cfg)
    unturned.assess(_m(0.0, 0.0, 0.3), 0.0, None)
    v = unturned.assess(missing("blood"), 0.033, turned)
    assert v.stop is not None and "23.50 mm unseen" in v.stop.reason
