"""Recording a servo run: the frames the loop read as a video, and in simulation their exact labels."""

import math

import numpy as np
import pytest

import magsuture_cli.main as msx_main
from magsuture.control.planning import running_suture
from magsuture.errors import InputError
from magsuture.formats.labels import read_labels
from magsuture.formats.path import TissueBand, write_path
from magsuture.formats.servo_log import read_servo_log
from magsuture.servo.record import RecordingSource
from magsuture.sim.video import labels_path_for
from magsuture.video import VideoFileSource


@pytest.fixture(autouse=True)
def registered(monkeypatch):
    monkeypatch.setitem(msx_main.COMMANDS, "servo", ("magsuture_cli.servo", "Run the closed loop."))


@pytest.fixture
def suture_path(tmp_path):
    path = tmp_path / "running.yaml"
    write_path(path, running_suture(TissueBand((0.0, 0.0), 90.0, 5.0, 30.0), passes=1, bite_mm=3.0, spacing_mm=5.0, speed_mm_s=1.0))
    return path


def test_a_simulated_run_records_every_nth_frame_with_its_true_pose(tmp_path, suture_path, capsys):
    video, log = tmp_path / "run.mp4", tmp_path / "servo.h5"
    code = msx_main.main(["servo", "--sim", "--path", str(suture_path), "--log", str(log), "--category", "C", "--seed", "4",
                          "--localizer", "truth", "--seconds", "2", "--record-video", str(video), "--record-every", "5"])
    assert code == 0
    assert f"wrote {video} (13 frames) and its labels" in capsys.readouterr().err
    with VideoFileSource(video) as frames:
        assert frames.info.n_frames == 13 and (frames.info.width, frames.info.height) == (1280, 1024)
    labels = read_labels(labels_path_for(video))
    assert labels.n_frames == 13 and labels.fps == pytest.approx(6.0) and labels.category == "C"
    assert labels.present.all() and labels.tissue  # C: the plate lies on the path's band
    # Frame j of the video is the loop's tick 5 j: its labelled centre is that tick's true pose in pixels.
    rows = read_servo_log(log).log
    half = 23.5 / 2
    for j in (0, 6, 12):
        th = rows["theta_true"][5 * j]
        center = rows["tip_true_mm"][5 * j] - half * np.array([math.cos(th), math.sin(th)])
        np.testing.assert_allclose(labels.center_px[j], labels.dish.mm_to_px(center[None])[0], atol=1e-6)
        assert labels.theta[j] == pytest.approx(th)
    # The tip is 23.5 mm from the tail in the dish frame.
    tip_mm, tail_mm = labels.dish.px_to_mm(np.array([labels.tip_px[6], labels.tail_px[6]]))
    assert np.linalg.norm(tip_mm - tail_mm) == pytest.approx(23.5, abs=1e-6)


class _Frames:
    name = "frames"

    def __init__(self, n_before_interrupt):
        self.k, self.n = 0, n_before_interrupt
        self.closed = False

    def read(self, t_s):
        if self.k == self.n:
            raise KeyboardInterrupt
        self.k += 1
        return type("F", (), {"image": np.full((64, 80, 3), self.k, np.uint8)})()

    def close(self):
        self.closed = True


def test_an_interrupted_recording_keeps_its_frames(tmp_path):
    source = RecordingSource(_Frames(7), tmp_path / "rig.avi", fps=30.0)
    with pytest.raises(KeyboardInterrupt):
        while True:
            source.read(0.0)
    source.close()  # the loop closes its source whatever ended the run
    assert source.source.closed and not labels_path_for(tmp_path / "rig.avi").exists()  # a rig's video has no labels
    with VideoFileSource(tmp_path / "rig.avi") as frames:
        assert frames.info.n_frames == 7


@pytest.mark.parametrize("kw, message", [({"every": 0}, "--record-every must be a whole number >= 1"),
                                         ({"path_name": "run.gif"}, "unsupported video suffix '.gif'")])
def test_bad_recording_options_are_refused(tmp_path, kw, message):
    name = kw.pop("path_name", "run.mp4")
    with pytest.raises(InputError, match=message):
        RecordingSource(_Frames(1), tmp_path / name, fps=30.0, **kw)


def test_recorded_labels_name_their_video_by_its_bytes(tmp_path):
    """The labels written beside a recorded servo video carry its fingerprint, as msx simulate's do (#29 item 8)."""
    import glob

    from magsuture.formats.labels import read_labels, video_fingerprint
    import magsuture_cli.main as msx_main

    path = tmp_path / "p.yaml"
    assert msx_main.main(["plan-path", "waypoints", "-3,0", "3,0", "--speed", "1.0", "--out", str(path)]) == 0
    video = tmp_path / "rec.mp4"
    assert msx_main.main(["servo", "--sim", "--path", str(path), "--log", str(tmp_path / "s.h5"), "--seconds", "0.5", "--localizer", "truth",
                          "--record-video", str(video)]) == 0
    (labels_file,) = glob.glob(str(tmp_path / "rec.labels.h5"))
    assert read_labels(labels_file).video_fingerprint == video_fingerprint(video)
