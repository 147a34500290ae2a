"""``msx plan-path`` and ``msx servo`` through the real entry point (exit codes and messages)."""

import json

import numpy as np
import pytest
import yaml

import magsuture_cli.main as msx_main
from magsuture.formats.path import read_path
from magsuture.formats.servo_log import read_servo_log
from magsuture.servo.safety import Status


@pytest.fixture(autouse=True)
def registered(monkeypatch):
    monkeypatch.setitem(msx_main.COMMANDS, "plan-path", ("magsuture_cli.plan_path", "Plan a tip path."))
    monkeypatch.setitem(msx_main.COMMANDS, "servo", ("magsuture_cli.servo", "Run the closed loop."))


@pytest.mark.parametrize("argv", [["plan-path", "--help"], ["plan-path", "running", "--help"], ["plan-path", "waypoints", "--help"], ["servo", "--help"]])
def test_help_runs(argv, capsys):
    assert msx_main.main(argv) == 0
    assert "Usage" in capsys.readouterr().out


def test_plan_running_writes_path_and_preview(tmp_path, capsys):
    out, png = tmp_path / "running.yaml", tmp_path / "running.png"
    code = msx_main.main(["plan-path", "running", "--tissue-center", "2", "-1", "--tissue-angle", "80", "--passes", "3",
                          "--bite", "3", "--spacing", "5", "--speed", "0.2", "--out", str(out), "--preview", str(png)])
    assert code == 0
    path = read_path(out)
    assert path.kind == "running" and len(path.waypoints_mm) == 6 and path.speed_mm_s == 0.2
    assert path.tissue.center_mm == (2.0, -1.0) and png.stat().st_size > 1000
    assert "running path: 6 waypoints, 43.0 mm, 215.0 s" in capsys.readouterr().out


def test_plan_refuses_naming_the_waypoint(tmp_path, capsys):
    out = tmp_path / "bad.yaml"
    assert msx_main.main(["plan-path", "waypoints", "0,0", "20,0", "39,0", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "waypoint 2 (39.00, 0.00) mm" in err and "workspace ends" in err
    assert not out.exists()
    assert msx_main.main(["plan-path", "waypoints", "0,0", "oops", "--out", str(out)]) == 1
    assert "waypoint 1 'oops': expected X,Y" in capsys.readouterr().err


@pytest.fixture
def short_path(tmp_path):
    out = tmp_path / "short.yaml"
    assert msx_main.main(["plan-path", "waypoints", "-3,0", "3,0", "--speed", "1.0", "--out", str(out)]) == 0
    return out


def test_servo_sim_runs_and_ends_with_zero(tmp_path, short_path, capsys):
    config = tmp_path / "servo.yaml"
    config.write_text(yaml.safe_dump({"sim": {"plant": "ideal", "plant_options": {"substep_s": 1 / 60}, "noise_mm": 0.1}}))
    log = tmp_path / "servo.h5"
    code = msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--localizer", "truth",
                          "--config", str(config), "--seconds", "2", "--category", "C"])
    assert code == 0
    assert "servo: time_limit after 61 ticks" in capsys.readouterr().out
    result = read_servo_log(log)
    np.testing.assert_array_equal(result.log["currents_cmd_A"][-1], 0.0)
    assert result.log["status"][-1] == int(Status.TIME_LIMIT)
    assert result.attrs["environment"] == "C" and result.attrs["localizer"] == "truth"
    assert "# The default rig" in result.attrs["rig_yaml"]  # the file's own text


def test_servo_refusals(tmp_path, short_path, capsys):
    log = str(tmp_path / "servo.h5")
    # Nothing is simulated unless asked: no --sim and no camera and coils is a usage error, not a simulation.
    assert msx_main.main(["servo", "--path", str(short_path), "--log", log]) == 2
    assert "no --source and --driver given: --sim runs the simulation" in capsys.readouterr().err
    assert msx_main.main(["servo", "--path", str(short_path), "--log", log, "--source", "camera:0"]) == 2
    assert "no --driver given" in capsys.readouterr().err
    assert msx_main.main(["servo", "--path", str(short_path), "--log", log, "--source", "video:x.mp4", "--driver", "sim"]) == 2
    assert "the simulated plant moves only with --driver sim" in capsys.readouterr().err
    bad = tmp_path / "servo.yaml"
    bad.write_text("sim:\n  plant_options:\n    frictoin: false\n")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--localizer", "truth", "--config", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "frictoin" in err and str(bad) in err
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--localizer", "network", "--model", str(tmp_path / "nosuch")]) == 1
    assert "nosuch" in capsys.readouterr().err
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--set", "controller.friction_compensation=-1"]) == 2
    err = capsys.readouterr().err
    assert "--set" in err and "friction_compensation" in err
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--set", "safety.max_carry_mm=-1"]) == 2
    assert "max_carry_mm" in capsys.readouterr().err
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--set", "safety.max_cary_mm=1"]) == 2
    assert "max_cary_mm" in capsys.readouterr().err
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--set", "max_carry_mm=1"]) == 2
    assert "expected SECTION.KEY=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "servo.h5").exists()


def test_servo_logs_the_friction_feedforward_and_the_stillness_limits(tmp_path, short_path):
    log = tmp_path / "servo.h5"
    ideal = ["--localizer", "truth", "--set", "sim.plant=ideal", "--seconds", "1"]
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), *ideal,
                          "--set", "controller.friction_compensation=0.5"]) == 0
    gains = json.loads(read_servo_log(log).attrs["gains"])
    assert gains["controller"]["friction_compensation"] == 0.5
    assert gains["safety"]["still_window_s"] == 2.0 and gains["safety"]["still_friction_margin"] == 1.5
    assert gains["safety"]["max_carry_mm"] == 3.0 and gains["safety"]["max_coast_mm"] == 1.0
    assert "friction_force_N: 6.7e-05" in read_servo_log(log).attrs["rig_yaml"]
    assert gains["safety"]["stuck_end_window_s"] == 2.0 and gains["safety"]["stuck_end_min_predicted_mm"] == 1.0
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), *ideal,
                          "--set", "safety.stuck_end_window_s=null"]) == 0
    assert json.loads(read_servo_log(log).attrs["gains"])["safety"]["stuck_end_window_s"] is None
    assert gains["safety"]["stuck_end_wrong_way"] is True
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), *ideal,
                          "--set", "safety.stuck_end_wrong_way=false"]) == 0
    assert json.loads(read_servo_log(log).attrs["gains"])["safety"]["stuck_end_wrong_way"] is False
    assert json.loads(read_servo_log(log).attrs["gains"])["safety"]["recover_attempts"] == 3  # the default
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), *ideal, "--set", "safety.recover_attempts=0",
                          "--set", "safety.recover_timeout_s=2", "--set", "safety.recover_radius_mm=6"]) == 0
    safety = json.loads(read_servo_log(log).attrs["gains"])["safety"]
    assert (safety["recover_attempts"], safety["recover_timeout_s"], safety["recover_radius_mm"]) == (0, 2.0, 6.0)


def test_servo_safety_stop_exits_1_and_says_why(tmp_path, short_path, capsys):
    log = tmp_path / "servo.h5"
    code = msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--localizer", "truth", "--set", "sim.plant=ideal",
                          "--set", "sim.dropout=0.999", "--seed", "3"])
    assert code == 1
    assert "servo stopped: the needle was not found at the path's start" in capsys.readouterr().err
    assert read_servo_log(log).log["status"][-1] == int(Status.ACQUISITION_FAILED)


def test_servo_localizer_config_reaches_the_network_localizer_and_bad_ones_are_refused(tmp_path, short_path, capsys):
    from magsuture.geometry import DishCalibration
    from magsuture_cli._servo_parts import make_sensor

    cfg = tmp_path / "servo.yaml"
    cfg.write_text("localizer:\n  bar_search_below_mm: 20.5\n  bar_search_line_fraction: 0.35\n  tracking: true\n")
    settings = yaml.safe_load(cfg.read_text())["localizer"]
    sensor = make_sensor("network", "sim", 0.0, 0.0, 0.0, 0.0, np.random.default_rng(0), dish=DishCalibration((640.0, 512.0), 500.0),
                         threads=1, settings=settings, settings_source=str(cfg))
    config = sensor.localizer.config
    assert config.bar_search_below_mm == 20.5 and config.bar_search_line_fraction == 0.35
    assert config.tracking is False  # the loop tracks on its own
    log = str(tmp_path / "servo.h5")
    # The shipped file is valid; an unknown key or a bad value is refused with the file named, before any scene is built.
    from pathlib import Path

    from magsuture.servo.config import read_servo_config

    shipped = Path(__file__).resolve().parents[1] / "configs" / "heavy-blood.yaml"
    assert read_servo_config(shipped).localizer["bar_search_below_mm"] == 20.5
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--localizer", "truth", "--config", str(shipped)]) == 1
    assert "apply to --localizer network only" in capsys.readouterr().err
    cfg.write_text("localizer:\n  bar_serch_below_mm: 20.5\n")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--config", str(cfg)]) == 1
    err = capsys.readouterr().err
    assert "bar_serch_below_mm" in err and str(cfg) in err
    cfg.write_text("localizer:\n  bar_search_line_fraction: 2\n")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--config", str(cfg)]) == 1
    assert "bar_search_line_fraction" in capsys.readouterr().err
    cfg.write_text("- 1\n- 2\n")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", log, "--config", str(cfg)]) == 1
    assert "expected a mapping of sections" in capsys.readouterr().err
    assert not Path(log).exists()


def test_the_shipped_configs_are_valid_and_the_paper_law_is_the_papers(tmp_path):
    from pathlib import Path

    from magsuture.servo.config import ServoConfig, read_servo_config

    configs = Path(__file__).resolve().parents[1] / "configs"
    paper = read_servo_config(configs / "paper-law.yaml").controller
    assert (paper.gain_per_s, paper.integral_gain_per_s2, paper.friction_compensation) == (1.0, 0.0, 0.0)
    assert read_servo_config(configs / "heavy-blood.yaml").safety == ServoConfig().safety  # localizer options only
    # What a configuration resolves to reads back as itself.
    config = read_servo_config(configs / "heavy-blood.yaml", ["safety.max_carry_mm=null", "sim.plant=ideal"])
    assert ServoConfig.from_mapping(config.to_dict()) == config and config.safety.max_carry_mm is None


# -- #29: conflicting options, bad numbers, outputs that would destroy inputs, paths checked first --------

@pytest.mark.parametrize("extra", [["--driver", "serial:/dev/nonexistent"], ["--driver", "banana"], ["--driver", "nosuch.module:Cls"],
                                   ["--driver", "dry-run"], ["--source", "camera:0"], ["--source", "video:x.mp4"]])
def test_sim_with_another_driver_or_source_is_a_usage_error(tmp_path, short_path, capsys, extra):
    log = tmp_path / "servo.h5"
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--localizer", "truth", *extra]) == 2
    assert f"cannot go with {extra[0]} {extra[1]}" in capsys.readouterr().err
    assert not log.exists()
    # Saying sim twice is no conflict.
    assert msx_main.main(["servo", "--sim", "--driver", "sim", "--path", str(short_path), "--log", str(log), "--seconds", "0.2",
                          "--localizer", "truth"]) == 0


@pytest.mark.parametrize("option,value", [("--set", "safety.search_radius_mm=nan"), ("--set", "loop.rate_hz=1e9"), ("--set", "loop.rate_hz=nan"),
                                          ("--set", "safety.stale_timeout_s=inf"), ("--set", "safety.acquire_radius_mm=-1"),
                                          ("--set", "sim.dropout=1"), ("--set", "controller.gain_per_s=nan"), ("--seconds", "0"),
                                          ("--record-every", "0"), ("--threads", "0")])
def test_servo_refuses_numbers_that_would_switch_a_check_off(tmp_path, short_path, capsys, option, value):
    log = tmp_path / "servo.h5"
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), option, value]) == 2
    err = capsys.readouterr().err
    assert option in err and value.partition("=")[0].rpartition(".")[2] in err
    assert not log.exists()


def test_servo_never_writes_over_its_inputs_or_another_kind(tmp_path, short_path, capsys):
    text = short_path.read_text()
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(short_path)]) == 1
    assert "is also an input" in capsys.readouterr().err
    link = tmp_path / "link.h5"
    link.symlink_to(short_path)
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(link)]) == 1
    assert "is also an input" in capsys.readouterr().err
    other = tmp_path / "other.yaml"
    assert msx_main.main(["plan-path", "waypoints", "0,0", "3,0", "--out", str(other)]) == 0
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(other)]) == 1
    assert "holds a 'path' file" in capsys.readouterr().err
    video = tmp_path / "raw.mp4"
    video.write_bytes(b"not really a video, but a lab's recording all the same")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(video)]) == 1
    assert short_path.read_text() == text and video.read_bytes().startswith(b"not really")
    log = tmp_path / "servo.h5"
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--seconds", "0.2", "--localizer", "truth"]) == 0
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--seconds", "0.2", "--localizer", "truth"]) == 0  # a rerun


def test_servo_checks_a_hand_written_path_before_any_current_flows(tmp_path, short_path, capsys):
    body = yaml.safe_load(short_path.read_text())
    body["waypoints_mm"] = [[-10.0, 0.0], [500.0, 0.0]]
    body["speed_mm_s"] = 1000.0
    bad = tmp_path / "hand.yaml"
    bad.write_text(yaml.safe_dump(body))
    log = tmp_path / "servo.h5"
    assert msx_main.main(["servo", "--sim", "--path", str(bad), "--log", str(log)]) == 1
    err = capsys.readouterr().err
    assert f"--path {bad}: the rig cannot follow this path" in err and "waypoint 1 (500.00, 0.00) mm" in err
    assert not log.exists()  # refused before the log (and the coils) were opened


def test_plan_path_refuses_margins_that_switch_its_checks_off(tmp_path, capsys):
    out = tmp_path / "p.yaml"
    for option, value in (("--margin", "nan"), ("--margin", "-100"), ("--speed-margin", "0"), ("--speed-margin", "nan"), ("--speed", "inf")):
        assert msx_main.main(["plan-path", "waypoints", "0,0", "39,0", "--out", str(out), option, value]) == 2
        assert option in capsys.readouterr().err
    assert msx_main.main(["plan-path", "waypoints", "0,0", "nan,0", "--out", str(out)]) == 1
    assert "finite" in capsys.readouterr().err
    # Through a coil's centre (70 mm out, where the dipole field is singular): the waypoint is named.
    assert msx_main.main(["plan-path", "waypoints", "0,0", "70,0", "--out", str(out), "--margin", "0"]) == 1
    assert "waypoint 1 (70.00, 0.00) mm" in capsys.readouterr().err
    assert msx_main.main(["plan-path", "running", "--passes", "100000", "--out", str(out)]) == 1
    assert "the dish is 85 mm across" in capsys.readouterr().err
    # A waypoint far outside the dish is refused at once (it used to make the body prediction ask for 30 GiB).
    assert msx_main.main(["plan-path", "waypoints", "1e9,0", "8,0", "--out", str(out)]) == 1
    assert "waypoint 0 (1000000000.00, 0.00) mm lies outside the 85 mm dish" in capsys.readouterr().err
    assert not out.exists()


def test_servo_prints_progress_lines_when_stderr_is_no_terminal(tmp_path, short_path, capsys, monkeypatch):
    monkeypatch.setenv("MSX_PROGRESS_S", "0")
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(tmp_path / "s.h5"), "--seconds", "1.5", "--localizer", "truth",
                          "--set", "loop.realtime=true"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("servo: t ")]
    assert lines and "tip error" in lines[-1] and "ticks/s" in lines[-1]
