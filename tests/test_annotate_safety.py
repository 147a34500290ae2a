"""msx annotate against hostile input (issue #29): wrong labels file, links, oversized requests, bad options.

Each test states what a user would see: the command refuses with one line naming
the files, and nothing is written; the server answers 4xx and goes on serving.
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from magsuture.annotate import LockHeldError, import_labels, lock_path_for, open_session, sidecar_path_for, start_annotator
from magsuture.errors import InputError
from magsuture.formats.dish import write_dish
from magsuture.formats.labels import ORIGIN, TissuePolygon, VideoLabels, read_labels, video_fingerprint, write_labels
from magsuture.geometry import DishCalibration
from magsuture.masks import uncertain_mask_frames
from magsuture.video import VideoWriter

W, H = 160, 128
N = 12
REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
DISH = DishCalibration(center_px=(80.0, 64.0), radius_px=60.0, image_size=(W, H), method="simulated")


def msx(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run ``msx ARGS`` as a user does (through ``main()``)."""
    return subprocess.run([sys.executable, "-m", "magsuture_cli.main", *map(str, args)], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def make_video(path: Path, n: int = N, shade: int = 220) -> Path:
    with VideoWriter(path, 10.0, (W, H)) as vw:
        for t in range(n):
            img = np.full((H, W, 3), shade, np.uint8)
            cv2.line(img, (30 + t, 60), (120 + t, 70), (40, 40, 40), 3)
            vw.write(img)
    return path


def digest(path: Path) -> tuple[str, int]:
    """Content hash and inode: a rewrite by atomic rename changes the inode even when the bytes agree."""
    return hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_ino


def one_line_error(res: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode in (1, 2), res.stderr
    assert len(lines) == 1 or (res.returncode == 2 and lines[-1].startswith("Error:")), res.stderr
    assert "Traceback" not in res.stderr
    return lines[-1]


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return make_video(tmp_path_factory.mktemp("safe") / "a.mp4")


def hand_labels(video: Path, n: int = N, **kw) -> VideoLabels:
    L = VideoLabels.empty(video.name, n, 10.0, (W, H), **kw)
    L.set_frame(1, tail_px=[30, 60], tip_px=[120, 70], origin="manual", keyframe=True)
    L.set_frame(4, tail_px=[34, 60], tip_px=[124, 70], origin="manual", keyframe=True)
    return L


# ---------------------------------------------------------------- item 6: the labels file must be this video's


def test_labels_of_another_video_by_frame_count_are_refused_and_untouched(tmp_path, video):
    out = tmp_path / "b.labels.h5"
    write_labels(out, hand_labels(video, n=18))  # an older file: no fingerprint recorded
    before = digest(out)
    res = msx("annotate", video, "--out", out, "--no-browser")
    line = one_line_error(res)
    assert res.returncode == 1 and str(out) in line and str(video) in line and "18 frames" in line and f"{N} frames" in line
    assert digest(out) == before
    assert not lock_path_for(out).exists() and not sidecar_path_for(out).exists()


def test_labels_of_another_video_by_fingerprint_are_refused(tmp_path, video):
    other = make_video(tmp_path / "other.mp4", shade=120)  # same size, same frame count, other pixels
    out = tmp_path / "a.labels.h5"
    L = hand_labels(video)
    L.video_fingerprint = video_fingerprint(video)
    write_labels(out, L)
    before = digest(out)
    with pytest.raises(InputError, match="fingerprint") as err:
        start_annotator(other, out)
    assert str(out) in str(err.value) and str(other) in str(err.value)
    assert digest(out) == before and not lock_path_for(out).exists()
    ann = start_annotator(video, out, background=True)  # its own video: opens
    ann.close()


def test_opening_an_existing_file_writes_nothing_until_an_edit(tmp_path, video):
    out = tmp_path / "a.labels.h5"
    L = hand_labels(video)
    L.set_frame(8, tail_px=[40, 60], tip_px=[130, 70], origin="imported", keyframe=True)  # a gap 4..8 to interpolate
    write_labels(out, L)
    before = digest(out)
    ann = start_annotator(video, out, background=True)
    try:
        ann.frames.wait_done()
        ann.server._watcher.join(timeout=10)
        assert digest(out) == before
        assert ann.session.labels.origin[6] == ORIGIN["unlabelled"]  # what the page shows is what is on disk
        ann.session.label(10, [50, 60], [140, 70])
    finally:
        ann.close()
    M = read_labels(out)
    assert M.keyframe[10] and M.origin[6] == ORIGIN["interpolated"]
    assert M.video_fingerprint == video_fingerprint(video)  # recorded with the first edit


def test_a_resumed_file_without_edits_leaves_no_side_file(tmp_path, video):
    out = tmp_path / "a.labels.h5"
    write_labels(out, hand_labels(video))
    ann = start_annotator(video, out, background=True)
    ann.close()
    assert not sidecar_path_for(out).exists()


def test_the_exact_dish_of_a_simulated_file_is_never_replaced(tmp_path, video):
    out = tmp_path / "a.labels.h5"
    L = hand_labels(video, dish=DISH, source="simulate")
    write_labels(out, L)
    assert read_labels(out).dish.method == "simulated"
    estimate = DishCalibration(center_px=(81.5, 63.0), radius_px=58.0, image_size=(W, H), quality=0.7, method="hough")
    before = digest(out)
    ann = start_annotator(video, out, dish=estimate, background=True)
    try:
        assert digest(out) == before
        assert ann.session.labels.dish == DISH
        ann.session.label(6, [30, 60], [120, 70])
    finally:
        ann.close()
    assert read_labels(out).dish == DISH


def test_labels_files_without_the_new_attributes_stay_readable(tmp_path, video):
    import h5py

    out = tmp_path / "old.labels.h5"
    write_labels(out, hand_labels(video, dish=DISH, source="simulate"))
    with h5py.File(out, "a") as f:  # as version-1 files written before the fingerprint and the dish method
        del f.attrs["video_fingerprint"]
        del f["dish"].attrs["method"]
    M = read_labels(out)
    assert M.video_fingerprint == "" and M.dish.method == "simulated" and M.dish == DISH


# ---------------------------------------------------------------- item 13: locks through links, HTTP bounds


def session_at(path: Path):
    return open_session(path, video="a.mp4", n_frames=N, fps=10.0, frame_size=(W, H))


def test_a_symlink_to_a_locked_file_is_refused_and_saving_keeps_the_link(tmp_path):
    real = tmp_path / "real.labels.h5"
    first = session_at(real)
    try:
        link = tmp_path / "link.labels.h5"
        link.symlink_to(real)
        with pytest.raises(LockHeldError, match="is being edited"):
            session_at(link)
    finally:
        first.close()
    s = session_at(link)
    try:
        s.label(2, [10, 10], [90, 20])
    finally:
        s.close()
    assert link.is_symlink() and read_labels(real).keyframe[2]


def test_a_hard_link_to_a_locked_file_is_refused(tmp_path):
    real = tmp_path / "real.labels.h5"
    write_labels(real, VideoLabels.empty("a.mp4", N, 10.0, (W, H)))
    first = session_at(real)
    try:
        twin = tmp_path / "twin.labels.h5"
        os.link(real, twin)
        with pytest.raises(LockHeldError, match="same file"):
            session_at(twin)
        assert not lock_path_for(twin).exists()
    finally:
        first.close()


def raw_post(port: int, headers: dict[str, str], body: bytes = b"") -> tuple[int, bytes]:
    """A POST with exactly these headers (http.client would fix a bad Content-Length)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        s.sendall(f"POST /api/label HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{head}\r\n".encode() + body)
        s.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    status = int(data.split(b" ", 2)[1]) if data else 0
    return status, data.split(b"\r\n\r\n", 1)[-1]


def post(port: int, op: str, body: dict) -> tuple[int, dict]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("POST", f"/api/{op}", json.dumps(body), {"Content-Type": "application/json"})
    r = c.getresponse()
    return r.status, json.loads(r.read())


def test_the_server_bounds_request_bodies_and_checks_content_length(tmp_path, video):
    ann = start_annotator(video, tmp_path / "a.labels.h5", background=True)
    try:
        port = ann.server.port
        status, body = raw_post(port, {"Content-Type": "application/json", "Content-Length": str(10**12)})
        assert status == 413 and b"too large" in body
        for bad in ("1e12", "-5", "12abc", ""):
            status, body = raw_post(port, {"Content-Type": "application/json", "Content-Length": bad}, b"{}")
            assert status == 400 and b"Content-Length" in body, bad
        assert post(port, "label", {"frame": 2, "tail": [10, 10], "tip": [90, 20]})[0] == 200  # still serving
    finally:
        ann.close()


@pytest.mark.parametrize("op, body, message", [
    ("label", {"frame": 1.5, "tail": [10, 10], "tip": [90, 20]}, "integer"),
    ("label", {"frame": "2", "tail": [10, 10], "tip": [90, 20]}, "integer"),
    ("label", {"frame": True, "tail": [10, 10], "tip": [90, 20]}, "integer"),
    ("label", {"frame": 1e308, "tail": [10, 10], "tip": [90, 20]}, "outside the video"),
    ("label", {"frame": 2, "tail": [1e308, 10], "tip": [90, 20]}, "image"),
    ("label", {"frame": 2, "tail": [10, 10], "tip": [90, -1e6]}, "image"),
    ("label", {"frame": 2, "tail": [10, 10], "tip": [90, 20], "tip_visible": "no"}, "true or false"),
    ("absent", {"frame": -1}, "outside the video"),
    ("visibility", {"frame": 2, "tip_visible": "yes"}, "true or false"),
    ("tissue", {"action": "add", "vertices": [[0, 0], [1e308, 0], [5, 5]]}, "image"),
    ("tissue", {"action": "add", "vertices": [[0, 0], [50, 0], [5, 5]], "last_frame": 2.5}, "integer"),
    ("tissue", {"action": "delete", "index": 0.5}, "integer"),
    ("current", {"frame": 3.25}, "integer"),
])
def test_the_api_refuses_non_integer_frames_and_far_coordinates(tmp_path, video, op, body, message):
    out = tmp_path / "a.labels.h5"
    ann = start_annotator(video, out, background=True)
    try:
        before = digest(out)
        status, answer = post(ann.server.port, op, body)
        assert status == 400 and message in answer["error"], answer
        assert digest(out) == before
    finally:
        ann.close()


# ---------------------------------------------------------------- item 14: hidden ends without tissue


def hidden_tip_csv(path: Path) -> Path:
    path.write_text("frame,tail_u,tail_v,tip_u,tip_v,tip_visible,tail_visible\n"
                    "0,30,60,120,70,1,1\n2,30,60,120,70,0,1\n3,30,60,120,70,0,1\n5,30,60,120,70,1,0\n")
    return path


def test_import_warns_once_of_hidden_ends_without_a_tissue_polygon(tmp_path, video):
    out = tmp_path / "imp.labels.h5"
    res = msx("annotate", video, "--import", hidden_tip_csv(tmp_path / "k.csv"), "--out", out)
    assert res.returncode == 0, res.stderr
    warnings = [ln for ln in res.stderr.splitlines() if "hidden" in ln]
    assert len(warnings) == 1 and "3 frames" in warnings[0] and "tissue polygon" in warnings[0], res.stderr
    assert "msx annotate" in warnings[0] and "T" in warnings[0]


def test_a_hidden_end_needs_a_tissue_polygon_over_it():
    L = VideoLabels.empty("a.mp4", 4, 10.0, (W, H))
    for i in range(4):
        L.set_frame(i, tail_px=[30, 60], tip_px=[120, 70], tip_visible=i == 0, keyframe=True, origin="imported")
    L.tissue = [TissuePolygon(np.array([[100.0, 50], [150, 50], [150, 90], [100, 90]]), 1, 1),  # over the tip
                TissuePolygon(np.array([[0.0, 0], [20, 0], [20, 20]]), 2, 2)]                  # elsewhere
    np.testing.assert_array_equal(uncertain_mask_frames(L), [False, False, True, True])


def test_build_masks_leaves_out_frames_whose_hidden_end_has_no_tissue(tmp_path, video):
    from magsuture.build_dataset import BuildConfig, build_dataset
    from magsuture.formats.dataset import DatasetReader

    labels_path = tmp_path / "imp.labels.h5"
    import_labels(video, hidden_tip_csv(tmp_path / "k.csv"), labels_path, category="C", dish=DISH)
    L = read_labels(labels_path)
    L.tissue = [TissuePolygon(np.array([[90.0, 40], [150, 40], [150, 100], [90, 100]]), 3, 3)]  # frame 3 only
    write_labels(labels_path, L)
    summary = build_dataset([labels_path], tmp_path / "d.h5", BuildConfig(size=64, fps=None))
    with DatasetReader(tmp_path / "d.h5") as ds:
        frames = sorted(int(ds.sample(i)["frame"]) for i in range(len(ds)))
        masks = {int(ds.sample(i)["frame"]): int(ds.sample(i)["mask"].sum()) for i in range(len(ds))}
    assert frames == [0, 3]  # 2 (tip hidden) and 5 (tail hidden) have no tissue over the hidden end
    assert 0 < masks[3] < masks[0]
    assert any("2 frames" in s and "tissue" in s for s in summary.skipped), summary.skipped


# ---------------------------------------------------------------- item 4: outputs never destroy inputs


def test_out_may_not_be_an_input_or_a_file_of_another_kind(tmp_path, video):
    csv_path = hidden_tip_csv(tmp_path / "k.csv")
    dish_path = tmp_path / "a.dish.yaml"
    write_dish(dish_path, DISH)
    guarded = {p: digest(p) for p in (video, csv_path, dish_path)}
    cases = [
        ("annotate", video, "--out", video, "--no-browser"),
        ("annotate", video, "--import", csv_path, "--out", video),
        ("annotate", video, "--import", csv_path, "--out", csv_path),
        ("annotate", video, "--dish", dish_path, "--out", dish_path, "--no-browser"),
        ("annotate", video, "--import", csv_path, "--dish", dish_path, "--out", dish_path),
    ]
    for args in cases:
        res = msx(*args)
        assert res.returncode == 1 and "--out" in one_line_error(res), (args, res.stderr)
    assert {p: digest(p) for p in guarded} == guarded
    labels_path = tmp_path / "a.labels.h5"
    write_labels(labels_path, hand_labels(video))
    for option, target in (("--export-csv", video), ("--export-json", dish_path), ("--export-csv", labels_path)):
        res = msx("annotate", video, "--out", labels_path, option, target)
        assert res.returncode == 1 and option in one_line_error(res), (option, res.stderr)
    assert {p: digest(p) for p in guarded} == guarded


def test_import_never_replaces_hand_labels(tmp_path, video):
    csv_path = hidden_tip_csv(tmp_path / "k.csv")
    out = tmp_path / "a.labels.h5"
    write_labels(out, hand_labels(video))
    before = digest(out)
    res = msx("annotate", video, "--import", csv_path, "--out", out)
    line = one_line_error(res)
    assert res.returncode == 1 and str(out) in line and "2 frames labelled by hand" in line and "--out" in line
    assert digest(out) == before and not lock_path_for(out).exists()
    again = tmp_path / "imp.labels.h5"  # an import over an import is a rerun: replaced
    assert msx("annotate", video, "--import", csv_path, "--out", again).returncode == 0
    assert msx("annotate", video, "--import", csv_path, "--out", again).returncode == 0
    L = read_labels(again)
    L.tissue = [TissuePolygon(np.array([[90.0, 40], [150, 40], [150, 100]]))]  # drawn by hand in the annotator
    write_labels(again, L)
    res = msx("annotate", video, "--import", csv_path, "--out", again)
    assert res.returncode == 1 and "1 tissue polygon drawn" in one_line_error(res)
    assert len(read_labels(again).tissue) == 1


def test_import_refuses_an_out_of_another_kind(tmp_path, video):
    out = tmp_path / "a.yaml"
    write_dish(out, DISH)
    before = digest(out)
    res = msx("annotate", video, "--import", hidden_tip_csv(tmp_path / "k.csv"), "--out", out)
    assert res.returncode == 1 and "'labels'" in one_line_error(res)
    assert digest(out) == before


# ---------------------------------------------------------------- item 11: numeric options


@pytest.mark.parametrize("option, value", [
    ("--cache-mb", "nan"), ("--cache-mb", "inf"), ("--cache-mb", "-1"),
    ("--jpeg-quality", "nan"), ("--jpeg-quality", "50.5"), ("--jpeg-quality", "0"),
    ("--port", "nan"), ("--port", "70000"), ("--port", "1.5"),
])
def test_numeric_options_are_finite_and_bounded(tmp_path, video, option, value):
    out = tmp_path / "a.labels.h5"
    res = msx("annotate", video, "--out", out, "--no-browser", option, value)
    assert res.returncode == 2 and option in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not out.exists()


def test_import_of_a_binary_file_named_csv_is_one_line(tmp_path):
    """Found by a hostile pass: an HDF5 file given as --import x.csv was a UnicodeDecodeError."""
    from magsuture.annotate.exchange import read_keypoints_csv
    from magsuture.errors import FormatError

    bad = tmp_path / "x.csv"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4)
    with pytest.raises(FormatError, match="not a text file"):
        read_keypoints_csv(bad)
