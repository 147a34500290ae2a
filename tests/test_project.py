"""The lab's project file msx.yaml: its defaults, resolved against its folder; the command line wins; --sim wins."""

from __future__ import annotations

import pytest
import yaml

from magsuture.errors import InputError
from magsuture.project import PROJECT_FILE, Project, find_project, read_project
from magsuture_cli import main as msx_main


def test_paths_are_the_files_folders_and_names_stay_names(tmp_path):
    (tmp_path / PROJECT_FILE).write_text(yaml.safe_dump({
        "rig": "default", "source": "camera:0", "driver": "serial:/dev/ttyUSB0", "driver_options": {"baud": 115200},
        "dish": "bench.dish.yaml", "model": "models/bench", "localizer": "network", "servo": "servo.yaml"}))
    project = read_project(tmp_path / PROJECT_FILE)
    assert project.dish == str(tmp_path / "bench.dish.yaml") and project.model == str(tmp_path / "models/bench")
    assert project.servo == str(tmp_path / "servo.yaml") and project.rig == "default"
    assert project.driver_options == {"baud": 115200}
    (tmp_path / PROJECT_FILE).write_text("rig: rigs/bench.yaml\n")
    assert read_project(tmp_path / PROJECT_FILE).rig == str(tmp_path / "rigs/bench.yaml")


def test_the_working_directorys_file_is_found_and_none_is_no_project(tmp_path):
    assert find_project(cwd=tmp_path) == Project()
    (tmp_path / PROJECT_FILE).write_text("model: m\n")
    assert find_project(cwd=tmp_path).model == str(tmp_path / "m")
    other = tmp_path / "other.yaml"
    other.write_text("model: n\n")
    assert find_project(other, cwd=tmp_path).model == str(tmp_path / "n")  # --project wins over msx.yaml


@pytest.mark.parametrize("body,words", [("modle: m\n", "modle"), ("model: 3\n", "model must be a string"),
                                        ("localizer: magic\n", "network or truth"), ("- 1\n", "expected a mapping"),
                                        ("driver_options: 3\n", "driver_options must be a mapping")])
def test_a_wrong_project_file_is_refused_by_name(tmp_path, body, words):
    (tmp_path / PROJECT_FILE).write_text(body)
    with pytest.raises(InputError, match=words):
        read_project(tmp_path / PROJECT_FILE)


@pytest.fixture
def short_path(tmp_path):
    out = tmp_path / "short.yaml"
    assert msx_main.main(["plan-path", "waypoints", "-3,0", "3,0", "--speed", "1.0", "--out", str(out)]) == 0
    return out


def test_servo_runs_the_projects_rig_and_sim_still_simulates(tmp_path, short_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / PROJECT_FILE).write_text("source: camera:97\ndriver: dry-run\n")
    # No --sim: the project's camera is opened (there is none here), never a simulation.
    assert msx_main.main(["servo", "--path", str(short_path), "--log", str(tmp_path / "rig.h5"), "--localizer", "truth"]) == 1
    err = capsys.readouterr().err
    assert f"project {tmp_path / PROJECT_FILE}: source camera:97, driver dry-run" in err
    assert "camera 97: cannot be opened" in err and not (tmp_path / "rig.h5").exists()
    # --sim wins over the project's source and driver.
    log = tmp_path / "sim.h5"
    assert msx_main.main(["servo", "--sim", "--path", str(short_path), "--log", str(log), "--localizer", "truth", "--seconds", "0.2"]) == 0
    from magsuture.formats.servo_log import read_servo_log

    attrs = read_servo_log(log).attrs
    assert attrs["source"] == "sim" and attrs["project_file"] == str(tmp_path / PROJECT_FILE)


def test_localize_video_takes_the_projects_model(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / PROJECT_FILE).write_text("model: models/no-such-model\n")
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    assert msx_main.main(["localize-video", str(video), "--out", str(tmp_path / "p.h5")]) == 1
    assert str(tmp_path / "models/no-such-model") in capsys.readouterr().err
