"""The CLI's shared ground: finite numbers, the overwrite policy, progress without a terminal, OS errors as one line (#29)."""

from __future__ import annotations

import math

import click
import h5py
import pytest
from hypothesis import given
from hypothesis import strategies as st

import magsuture_cli.main as msx_main
from magsuture.errors import InputError
from magsuture.formats.common import write_yaml
from magsuture.formats.outputs import check_output, file_kind, same_file
from magsuture_cli._common import Number, ProgressLines


MP4_HEAD = b"\x00\x00\x00\x18ftypmp42\x00\x00\x00\x00"  # the start of an MP4 container


def _convert(kind: Number, text: str):
    return kind.convert(text, None, None)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_number_refuses_what_no_comparison_catches(x):
    kind = Number(0, 10, min_open=True)
    if math.isfinite(x) and 0 < x <= 10:
        assert _convert(kind, repr(x)) == x
    else:
        with pytest.raises(click.BadParameter):
            _convert(kind, repr(x))


def test_number_names_the_range_and_whole_numbers():
    with pytest.raises(click.BadParameter, match=r"out of range; expected 0 < x <= 10"):
        _convert(Number(0, 10, min_open=True), "0")
    with pytest.raises(click.BadParameter, match="not a whole number"):
        _convert(Number(1, integer=True), "1.5")
    assert _convert(Number(1, integer=True), "3") == 3 and isinstance(_convert(Number(1, integer=True), "3"), int)
    with pytest.raises(click.BadParameter, match="not a number"):
        _convert(Number(), "abc")
    with pytest.raises(click.BadParameter, match="not a finite number"):
        _convert(Number(1, integer=True), "9" * 400)  # beyond any float


def test_file_kind_reads_the_stamp(tmp_path):
    write_yaml(tmp_path / "p.yaml", "path", 1, {"x": 1})
    with h5py.File(tmp_path / "a.h5", "w") as f:
        f.attrs["msx_format"] = "labels"
    with h5py.File(tmp_path / "plain.h5", "w"):
        pass
    (tmp_path / "v.mp4").write_bytes(MP4_HEAD)
    (tmp_path / "named.mp4").write_text("notes named like a video")
    (tmp_path / "notes.txt").write_text("hand notes")
    (tmp_path / "fake.h5").write_text("not hdf5")
    assert file_kind(tmp_path / "p.yaml") == "path"
    assert file_kind(tmp_path / "a.h5") == "labels"
    assert file_kind(tmp_path / "v.mp4") == "video"
    for name in ("plain.h5", "notes.txt", "fake.h5", "named.mp4"):
        assert file_kind(tmp_path / name) is None


def test_check_output_protects_inputs_links_and_other_kinds(tmp_path):
    src = tmp_path / "clip.mp4"
    src.write_bytes(MP4_HEAD + b"video bytes")
    hard = tmp_path / "hard.poses.h5"
    hard.hardlink_to(src)
    soft = tmp_path / "soft.poses.h5"
    soft.symlink_to(src)
    for out in (src, hard, soft, tmp_path / "sub" / ".." / "clip.mp4"):
        with pytest.raises(InputError, match="is also an input"):
            check_output(out, "poses", inputs=[src])
    assert same_file(hard, src) and not same_file(tmp_path / "other", src)
    write_yaml(tmp_path / "path.yaml", "path", 1, {})
    with pytest.raises(InputError, match=r"--log .*path.yaml: exists and holds a 'path' file; msx replaces only a 'servo_log'"):
        check_output(tmp_path / "path.yaml", "servo_log", option="--log")
    with pytest.raises(InputError, match="holds a 'video' file"):
        check_output(src, "poses")
    (tmp_path / "notes.csv").write_text("frame,tip_u\n")
    with pytest.raises(InputError, match="a file msx did not write"):
        check_output(tmp_path / "notes.csv", "labels")
    with pytest.raises(InputError, match="is a folder"):
        check_output(tmp_path, "poses")
    # A rerun replaces its own kind; a new name is free.
    with h5py.File(tmp_path / "old.poses.h5", "w") as f:
        f.attrs["msx_format"] = "poses"
    assert check_output(tmp_path / "old.poses.h5", "poses", inputs=[src]) == tmp_path / "old.poses.h5"
    assert check_output(tmp_path / "new.poses.h5", "poses", inputs=[src, None]).name == "new.poses.h5"
    assert src.read_bytes() == MP4_HEAD + b"video bytes"


def test_progress_lines_say_count_rate_and_time_left():
    lines: list[str] = []
    progress = ProgressLines("train", 200, "step", interval_s=0.0, write=lines.append)
    progress(50, info="loss 0.412")
    assert len(lines) == 1
    assert lines[0].startswith("train: 50/200 steps (25.0%)") and "steps/s" in lines[0] and "ETA" in lines[0]
    assert lines[0].endswith("loss 0.412")
    quiet = ProgressLines("train", 200, "step", interval_s=3600.0, write=lines.append)
    quiet(10)
    assert len(lines) == 1  # nothing before the interval is up


def test_an_unwritable_output_is_one_line_not_an_internal_error(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    code = msx_main.main(["plan-path", "waypoints", "0,0", "3,0", "--out", str(blocker / "p.yaml")])
    err = capsys.readouterr().err
    assert code == 1 and "internal error" not in err
    assert err.startswith("msx: error:") and len(err.strip().splitlines()) == 1


def test_a_stop_signal_lost_in_a_callback_is_sent_again(tmp_path):
    """A stop raised inside a weakref or GC callback is dropped by Python; msx sends it again (#29 item 2)."""
    import subprocess
    import sys

    code = '''
import gc, signal, time, weakref
import magsuture_cli.main as m
m.install_stop_handlers()
class T: pass
def callback(ref):  # as if SIGTERM arrived while Python ran this callback
    m._raise_interrupted(signal.SIGTERM, None)
t = T(); r = weakref.ref(t, callback)
try:
    del t; gc.collect()
    time.sleep(5)
    print("not stopped")
except KeyboardInterrupt as exc:
    print("stopped by", exc)
'''
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "stopped by SIGTERM", (r.stdout, r.stderr)
