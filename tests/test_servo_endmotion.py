"""The stuck-end check: a view placed from an end that stays put while the model slides the needle."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.servo.endmotion import StuckEndCheck
from magsuture.servo.safety import SafetyConfig
from magsuture.servo.sensors import Measurement

DT = 1 / 30
HALF = 11.75


def _tail_view(tail_x, tip_x=None):
    """A needle along +x placed from its tail at ``tail_x`` (the tip side seen up to ``tip_x``)."""
    tip_x = tail_x + 15.0 if tip_x is None else tip_x
    visible = np.array([[tail_x, 0.0], [tip_x, 0.0]])
    return Measurement(np.array([tail_x + HALF, 0.0]), 0.0, True, "", 0.0, visible, "tail")


def _feed(check, seconds, slide_mm_per_s, tail_at, t0=0.0):
    """Tick ``check`` for ``seconds``: the model slides the needle at ``slide_mm_per_s``; the view's tail is ``tail_at(t)``."""
    out = []
    for k in range(int(round(seconds / DT))):
        t = t0 + k * DT
        check.advance(slide_mm_per_s * DT)
        m = _tail_view(tail_at(t))
        out.append((t, m, *check.judge(t, m, m.center_mm, 0.0)))
    return out


def _check():
    return StuckEndCheck(window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, hold_mm=0.5)


def test_a_tail_that_stays_put_while_the_model_slides_the_needle_is_an_edge():
    check = _check()
    ticks = _feed(check, 3.0, -1.0, lambda t: -20.0)  # the model: 1 mm/s tail first; the tail: still
    found = [(t, why) for t, _, _, why in ticks if why is not None]
    assert len(found) == 1
    t_found, why = found[0]
    # Found once the model slid the needle 1 mm (a stretch of the window, not the whole window).
    assert 1.0 <= t_found <= 1.1 and "slid the needle 1.0" in why and "(0.00 mm in" in why
    for t, m, judged, _ in ticks:
        if t < t_found:
            assert judged is m
        else:
            # A partial view: the visible part's midpoint, its place along the axis left to the prediction.
            assert judged.basis == "guess" and np.allclose(judged.center_mm, [-20.0 + 7.5, 0.0])
            assert "stays put" in judged.reason or "edge found" in judged.reason


def test_a_needle_pushed_away_from_a_still_end_is_not_judged():
    # The model slides the needle tip first while its tail stays put: held back (tissue, friction),
    # or coming out from under a film whose edge the view then sees move.
    check = _check()
    ticks = _feed(check, 3.0, 1.0, lambda t: -20.0)
    assert all(judged is m for _, m, judged, _ in ticks)


@pytest.mark.parametrize("speed", [1.0, -1.0], ids=["pushed away from the end", "pushed toward it"])
def test_an_end_that_goes_the_other_way_than_the_model_slides_the_needle_is_not_its_end(speed):
    # Under heavy blood the view's tail may run on along something in line beyond it while the needle
    # slides the other way (held-out servo scene D seed 6 at 20-22 s: 4 mm back while the model slid it on).
    check = StuckEndCheck(window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, hold_mm=0.5, wrong_way=True)
    ticks = _feed(check, 2.0, speed, lambda t: -20.0 - speed * t)
    flagged = [(t, judged) for t, m, judged, _ in ticks if judged is not m]
    assert flagged and 0.95 <= flagged[0][0] <= 1.1  # once both the slide and the end's run reach 1 mm
    assert all(j.basis == "guess" and "the other way" in j.reason for _, j in flagged)
    # Off (the plain check; the loop turns it on), the same views are kept as they are.
    ticks = _feed(_check(), 2.0, speed, lambda t: -20.0 - speed * t)
    assert all(judged is m for _, m, judged, _ in ticks)


def test_an_end_that_jitters_about_a_still_place_is_not_taken_for_one_going_the_other_way():
    rng = np.random.default_rng(3)
    jitter = rng.uniform(-0.4, 0.4, 200)
    check = StuckEndCheck(window_s=2.0, min_predicted_mm=1.0, max_fraction=0.3, hold_mm=0.5, wrong_way=True)
    ticks = _feed(check, 3.0, 1.0, lambda t: -20.0 + jitter[int(round(t / DT))])
    assert all(judged is m for _, m, judged, _ in ticks)


def test_a_view_placed_from_the_needles_own_end_again_places_the_needle():
    check = _check()
    _feed(check, 1.5, -1.0, lambda t: -20.0)
    # The tail comes out from under the film, 1 mm from the edge: placed from it as before.
    m = _tail_view(-21.0)
    check.advance(DT)
    judged, why = check.judge(1.5, m, m.center_mm, 0.0)
    assert judged is m and why is None


def test_a_tail_that_moves_with_the_model_is_kept():
    check = _check()
    ticks = _feed(check, 4.0, -1.0, lambda t: -20.0 - 0.5 * t)  # half the model's slide: a slower needle
    assert all(judged is m for _, m, judged, _ in ticks)


def test_a_needle_the_model_barely_moves_is_not_judged():
    # 0.2 mm/s for 4 s: at most 0.4 mm in the window, below the 1 mm the check needs (friction may hold it).
    check = _check()
    ticks = _feed(check, 4.0, -0.2, lambda t: -20.0)
    assert all(judged is m for _, m, judged, _ in ticks)


def test_views_placed_from_the_other_end_or_from_their_midpoint_are_not_judged():
    check = _check()
    _feed(check, 1.5, -1.0, lambda t: -20.0)
    both = Measurement(np.array([-8.0, 0.0]), 0.0, True, "", 0.0, np.array([[-20.0, 0.0], [4.0, 0.0]]), "both")
    assert check.judge(1.6, both, both.center_mm, 0.0) == (both, None)
    # The tip, on the other side of the predicted centre, has its own history: one tick of it judges nothing.
    tip = Measurement(np.array([-8.25, 0.0]), 0.0, True, "", 0.0, np.array([[-12.0, 0.0], [3.5, 0.0]]), "tip")
    assert check.judge(1.6, tip, tip.center_mm, 0.0) == (tip, None)


def test_reset_forgets_the_edge():
    check = _check()
    _feed(check, 1.5, -1.0, lambda t: -20.0)
    check.reset()
    m = _tail_view(-20.0)
    check.advance(DT)
    assert check.judge(1.6, m, m.center_mm, 0.0) == (m, None)


@settings(max_examples=40, deadline=None)
@given(speed=st.floats(-3.0, 3.0), follows=st.floats(0.35, 1.5), noise_mm=st.floats(0.0, 0.02), seed=st.integers(0, 2**16))
def test_an_end_that_moves_as_much_as_the_check_asks_is_never_an_edge(speed, follows, noise_mm, seed):
    # The end follows at least 0.35 of the model's slide (the check asks 0.3), with a little noise.
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(-noise_mm, noise_mm, 200)
    check = _check()
    ticks = _feed(check, 3.0, speed, lambda t: -20.0 + follows * speed * t + jitter[int(round(t / DT))])
    assert all(judged is m for _, m, judged, _ in ticks)


def test_the_safety_config_refuses_a_zero_hold_or_fraction():
    for name in ("stuck_end_hold_mm", "stuck_end_max_fraction", "stuck_end_min_predicted_mm", "stuck_end_window_s"):
        with pytest.raises(Exception, match=name):
            SafetyConfig(**{name: 0.0})
    assert SafetyConfig(stuck_end_window_s=None).stuck_end_window_s is None
