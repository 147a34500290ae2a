"""Control metrics of servo logs on hand-computed runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.formats.servo_log import ServoLogWriter, read_servo_log
from magsuture.metrics.control import (
    CONTROL_METRICS,
    ControlConfig,
    control_notes,
    control_rows,
    current_limit,
    run_name,
    servo_series,
    settling_time,
    summarize_control,
)

NAN2 = np.full(2, np.nan)


def write_run(path, *, n=100, dt=0.05, offset=lambda t: np.array([3.0, 0.0]), rig=False, environment="A", currents=None,
              loop_ms=None, missed=(), rig_yaml=None, stages=("localize", "control", "total"), events=0, status=lambda k: 0, event_code=1):
    attrs = {"environment": environment, "rig": "default", "rate_hz": 1 / dt}
    if rig_yaml is not None:
        attrs["rig_yaml"] = rig_yaml
    names = {0: "ok", 5: "acquiring", 6: "holding", 59: "hold_started", 100: "end_of_path", 113: "acquisition_failed"}
    with ServoLogWriter(path, stage_names=list(stages), status_names=names, attrs=attrs) as w:
        for k in range(n):
            t = k * dt
            ref = np.array([10 * math.cos(t), 10 * math.sin(t)])
            tip = ref + offset(t)
            cur = np.zeros(4) if currents is None else currents(k)
            total = 20.0 if loop_ms is None else loop_ms(k)
            w.tick(tick=k, t_s=t, tip_ref_mm=ref, tip_measured_mm=tip if rig else tip + 0.5, tip_true_mm=NAN2 if rig else tip,
                   center_measured_mm=NAN2, theta_measured=0.0, theta_true=0.0, currents_cmd_A=cur, currents_read_A=np.full(4, np.nan),
                   status=status(k), deadline_missed=k in missed, stage_ms=[total / 2, total / 2, total][: len(stages)])
        for e in range(events):
            w.event(t_s=1.0, tick=e, code=event_code, reason="stop")
    return read_servo_log(path)


def test_constant_offset_gives_that_rms_and_max_against_the_true_tip(tmp_path):
    s = servo_series(write_run(tmp_path / "a.servo.h5"), name="a")
    m = summarize_control([s])
    assert s.tip_source == "true"
    assert m["tip_rms_mm"] == pytest.approx(3.0) and m["tip_max_mm"] == pytest.approx(3.0)
    assert m["tracked_fraction"] == 1.0 and m["n_ticks"] == 100
    assert m["duration_s"] == pytest.approx(99 * 0.05)
    assert tuple(m) == CONTROL_METRICS


def test_on_a_rig_the_measured_tip_is_used_and_said(tmp_path):
    s = servo_series(write_run(tmp_path / "rig.servo.h5", rig=True, offset=lambda t: np.array([0.0, 2.0])), name="rig")
    assert s.tip_source == "measured"
    assert summarize_control([s])["tip_rms_mm"] == pytest.approx(2.0)
    assert any("localized tip" in note for note in control_notes([s], ControlConfig()))


def test_settling_time_by_hand():
    t = np.arange(10) * 0.1
    e = np.array([9, 8, 7, 1, 6, 1, 1, np.nan, 1, 1], float)
    assert settling_time(t, e, 5.0) == pytest.approx(0.5)  # last excursion at t=0.4
    assert settling_time(t, np.ones(10), 5.0) == 0.0
    assert math.isnan(settling_time(t, np.r_[np.ones(9), 7.0], 5.0))
    assert math.isnan(settling_time(t, np.full(10, np.nan), 5.0))


def test_decaying_error_settles_where_it_crosses_the_threshold(tmp_path):
    # error 8 exp(-t): below 2 mm from t = ln 4 = 1.386 s on; ticks every 0.05 s
    s = servo_series(write_run(tmp_path / "d.servo.h5", offset=lambda t: np.array([0.0, 8 * math.exp(-t)])))
    m = summarize_control([s], ControlConfig(settle_threshold_mm=2.0))
    assert m["settling_s"] == pytest.approx(1.40)
    assert m["n_settled"] == 1
    after = 8 * np.exp(-np.arange(28, 100) * 0.05)
    assert m["tip_rms_settled_mm"] == pytest.approx(np.sqrt(np.mean(after**2)))


def test_currents_saturation_and_the_rigs_limit(tmp_path):
    rig_yaml = "name: small\ncurrent_limit_A: 5.0\ndish_diameter_mm: 60.0\n"
    lg = write_run(tmp_path / "c.servo.h5", currents=lambda k: np.array([5.0 if k % 4 == 0 else 1.0, -2.0, 0.0, 0.0]), rig_yaml=rig_yaml)
    assert current_limit(lg.attrs) == (5.0, "rig_yaml")
    s = servo_series(lg)
    assert s.dish_radius_mm == 30.0
    m = summarize_control([s])
    assert m["saturated_fraction"] == pytest.approx(0.25)
    assert m["current_peak_A"] == 5.0
    assert m["current_rms_A"] == pytest.approx(math.sqrt((0.25 * 25 + 0.75 * 1 + 4) / 4))
    # Without a rig, 10 A is assumed and nothing saturates at 5 A.
    m10 = summarize_control([servo_series(write_run(tmp_path / "c2.servo.h5", currents=lambda k: np.array([5.0, 0, 0, 0])))])
    assert m10["saturated_fraction"] == 0.0


def test_loop_timing_percentiles_and_missed_deadlines(tmp_path):
    s = servo_series(write_run(tmp_path / "t.servo.h5", n=101, loop_ms=lambda k: float(k), missed=(3, 50), events=2))
    m = summarize_control([s])
    assert m["loop_p50_ms"] == pytest.approx(50.0) and m["loop_p95_ms"] == pytest.approx(95.0) and m["loop_max_ms"] == 100.0
    assert m["deadline_missed_fraction"] == pytest.approx(2 / 101)
    assert m["n_events"] == 2
    # Without a 'total' stage the stages add up.
    s2 = servo_series(write_run(tmp_path / "t2.servo.h5", loop_ms=lambda k: 30.0, stages=("localize", "control")))
    assert summarize_control([s2])["loop_p50_ms"] == pytest.approx(30.0)


def test_rows_per_run_environment_and_overall(tmp_path):
    runs = [
        servo_series(write_run(tmp_path / "a1.servo.h5", environment="A"), name="a1"),
        servo_series(write_run(tmp_path / "a2.servo.h5", environment="A", offset=lambda t: np.array([0.0, 1.0])), name="a2"),
        servo_series(write_run(tmp_path / "c.servo.h5", environment="c", offset=lambda t: np.array([0.0, 6.0])), name="c"),
    ]
    rows = control_rows(runs)
    assert [(r["scope"], r["name"]) for r in rows] == [("run", "a1"), ("run", "a2"), ("run", "c"), ("environment", "A"), ("environment", "C"), ("overall", "all")]
    env_a = rows[3]
    assert env_a["tip_rms_mm"] == pytest.approx(math.sqrt((9 + 1) / 2)) and env_a["n_runs"] == 2
    assert math.isnan(rows[-1]["settling_s"]) and rows[-1]["n_settled"] == 2  # run c never gets below 5 mm


def test_run_name_and_refusals():
    assert run_name("out/trial3.servo.h5") == "trial3"
    with pytest.raises(InputError):
        summarize_control([])
    with pytest.raises(InputError):
        ControlConfig(settle_threshold_mm=-1)


def test_the_acquisitions_rows_are_not_tracking_and_a_run_that_never_started_has_none(tmp_path):
    # 10 rows of acquisition with a large error (the reference waits at the start), then the path.
    run = write_run(tmp_path / "a.servo.h5", offset=lambda t: np.array([3.0, 0.0]) if t >= 0.5 else np.array([9.0, 0.0]),
                    status=lambda k: 5 if k < 10 else (100 if k == 99 else 0))
    m = summarize_control([servo_series(run, name="a")])
    assert m["n_ticks"] == 90 and m["tip_max_mm"] == pytest.approx(3.0) and m["stop"] == "end_of_path"
    never = write_run(tmp_path / "b.servo.h5", n=20, status=lambda k: 113 if k == 19 else 5)
    m = summarize_control([servo_series(never, name="b")])
    assert m["n_ticks"] == 0 and math.isnan(m["tip_rms_mm"]) and m["stop"] == "acquisition_failed"


def test_a_holds_rows_are_not_tracking_and_its_time_is_counted_apart(tmp_path):
    # 20 rows of a hold (coils off, the reference standing, a large error) in the middle of the path.
    run = write_run(tmp_path / "h.servo.h5", offset=lambda t: np.array([8.0, 0.0]) if 2.0 <= t < 3.0 else np.array([3.0, 0.0]),
                    status=lambda k: 6 if 40 <= k < 60 else (100 if k == 99 else 0), events=1, event_code=59)
    series = servo_series(run, name="h")
    assert series.n_holds == 1 and series.held_s == pytest.approx(20 * 0.05)
    assert series.hold_spans_s == [pytest.approx((2.0, 2.95))]
    m = summarize_control([series])
    assert m["n_ticks"] == 80 and m["tip_max_mm"] == pytest.approx(3.0)
    assert m["n_holds"] == 1 and m["held_s"] == pytest.approx(1.0)
    assert m["duration_s"] == pytest.approx(99 * 0.05 - 1.0)
    assert any(n.startswith("Holds") and "h 1 (1.0 s)" in n for n in control_notes([series], ControlConfig()))


def test_a_run_that_ends_in_a_hold_ends_its_tracking_where_the_hold_began(tmp_path):
    # The hold found no needle: its rows and the zeroing row after them (the needle at rest, the reference
    # standing) are the hold's, not tracking.
    run = write_run(tmp_path / "e.servo.h5", offset=lambda t: np.array([9.0, 0.0]) if t >= 4.0 else np.array([3.0, 0.0]),
                    status=lambda k: 104 if k == 99 else (6 if k >= 80 else 0), events=1, event_code=59)
    m = summarize_control([servo_series(run, name="e")])
    assert m["n_ticks"] == 80 and m["tip_max_mm"] == pytest.approx(3.0) and m["stop"] == "104"
    assert m["duration_s"] == pytest.approx(79 * 0.05) and m["n_holds"] == 1 and m["held_s"] == pytest.approx(19 * 0.05)


def test_a_log_without_an_end_event_says_the_run_was_killed(tmp_path):
    from magsuture.metrics.servo import NO_END_EVENT, tracking_summary

    killed = write_run(tmp_path / "k.servo.h5", n=50)  # rows only: SIGKILL left no stop row and no stop event
    series = servo_series(killed, name="k")
    assert series.stop == NO_END_EVENT == summarize_control([series])["stop"] == tracking_summary(killed).stop
    assert any(n.startswith("k: no end event: the run was killed or crashed") for n in control_notes([series], ControlConfig()))
    # A stop event without a stop row (the zeroing row lost) still names the stop.
    evented = write_run(tmp_path / "e.servo.h5", n=50, events=1, event_code=100)
    assert servo_series(evented).stop == "end_of_path" == tracking_summary(evented).stop
    ended = write_run(tmp_path / "s.servo.h5", n=50, status=lambda k: 100 if k == 49 else 0)
    assert servo_series(ended).stop == "end_of_path"
    assert not any("no end event" in n for n in control_notes([servo_series(ended)], ControlConfig()))
