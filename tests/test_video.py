"""Tests of :mod:`magsuture.video`: writing and reading back videos, stills, and refusing bad files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from magsuture.errors import DeviceError, InputError
from magsuture.video import ImageSource, VideoFileSource, VideoWriter, open_source

N_FRAMES = 20
FPS = 25.0
W, H = 64, 48


def frame_image(i: int) -> np.ndarray:
    """Frame ``i`` carries its index in its intensity: top half 10 i + 5, bottom half 250 - 10 i."""
    img = np.empty((H, W, 3), np.uint8)
    img[: H // 2] = 10 * i + 5
    img[H // 2:] = 250 - 10 * i
    return img


def frame_index(image: np.ndarray) -> int:
    """The index a decoded frame carries (lossy codecs move intensities by a few levels)."""
    top = float(image[2: H // 2 - 2].mean())
    bottom = float(image[H // 2 + 2: -2].mean())
    i_top = round((top - 5) / 10)
    i_bottom = round((250 - bottom) / 10)
    assert i_top == i_bottom, (top, bottom)
    assert abs(top - (10 * i_top + 5)) < 5 and abs(bottom - (250 - 10 * i_bottom)) < 5
    return i_top


def write_video(path: Path, n: int = N_FRAMES) -> Path:
    with VideoWriter(path, FPS, (W, H)) as w:
        for i in range(n):
            w.write(frame_image(i))
        assert w.frames_written == n
    return path


@pytest.fixture(scope="module")
def mp4(tmp_path_factory) -> Path:
    return write_video(tmp_path_factory.mktemp("video") / "clip.mp4")


def only_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# -- writing and reading back -------------------------------------------------------

def test_mp4_round_trip(mp4):
    with VideoFileSource(mp4) as src:
        info = src.info
        assert (info.width, info.height, info.size) == (W, H, (W, H))
        assert info.fps == pytest.approx(FPS)
        assert info.n_frames == N_FRAMES
        assert info.path == str(mp4)
        frames = list(src)
    assert [f.index for f in frames] == list(range(N_FRAMES))
    assert [frame_index(f.image) for f in frames] == list(range(N_FRAMES))
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(N_FRAMES) / FPS)
    for f in frames:
        assert f.image.shape == (H, W, 3) and f.image.dtype == np.uint8
    assert src.frames_decoded == N_FRAMES


@pytest.mark.parametrize("start, stop, want", [(5, 9, range(5, 9)), (0, 3, range(3)), (17, None, range(17, 20)),
                                               (15, 100, range(15, 20)), (30, None, range(0))])
def test_start_stop_range(mp4, start, stop, want):
    with VideoFileSource(mp4, start=start, stop=stop) as src:
        frames = list(src)
    assert [f.index for f in frames] == list(want)
    assert [frame_index(f.image) for f in frames] == list(want)  # decoded, not seeked: the right images
    np.testing.assert_allclose([f.time_s for f in frames], np.asarray(list(want), float) / FPS)


def test_empty_range_yields_nothing(mp4):
    with VideoFileSource(mp4, stop=0) as src:
        assert list(src) == []


def test_read_frame_by_frame(mp4):
    with VideoFileSource(mp4, start=18) as src:
        a, b, end = src.read(), src.read(), src.read()
    assert (a.index, b.index, end) == (18, 19, None)


def test_avi_round_trip(tmp_path):
    p = write_video(tmp_path / "clip.avi", 8)
    with open_source(p) as src:
        assert isinstance(src, VideoFileSource)
        assert [frame_index(f.image) for f in src] == list(range(8))


def test_writer_is_atomic_and_abort_leaves_nothing(tmp_path):
    p = tmp_path / "out.mp4"
    w = VideoWriter(p, FPS, (W, H))
    w.write(frame_image(0))
    assert not p.exists()  # frames go to a temporary file until close
    w.abort()
    assert only_files(tmp_path) == []
    w.abort()  # twice is harmless
    assert only_files(tmp_path) == []


def test_writer_exception_inside_with_leaves_nothing(tmp_path):
    p = tmp_path / "out.mp4"
    with pytest.raises(RuntimeError, match="stop"):
        with VideoWriter(p, FPS, (W, H)) as w:
            w.write(frame_image(0))
            raise RuntimeError("stop")
    assert only_files(tmp_path) == []


def test_writer_refusals(tmp_path):
    with pytest.raises(InputError, match=r"out\.mov.*'\.mov'"):
        VideoWriter(tmp_path / "out.mov", FPS, (W, H))
    with VideoWriter(tmp_path / "ok.mp4", FPS, (W, H)) as w:
        with pytest.raises(ValueError, match=r"\(32, 48\)"):
            w.write(np.zeros((48, 32, 3), np.uint8))
        w.write(frame_image(1))
    assert only_files(tmp_path) == ["ok.mp4"]


# -- refusals -----------------------------------------------------------------------

def _message(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    return msg


def test_missing_file(tmp_path):
    p = tmp_path / "nothere.mp4"
    with pytest.raises(InputError) as e:
        VideoFileSource(p)
    assert str(p) in _message(e) and "no such file" in str(e.value)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.mp4"
    p.write_bytes(b"")
    with pytest.raises(InputError) as e:
        VideoFileSource(p)
    assert str(p) in _message(e) and "empty" in str(e.value)


def test_text_file_named_mp4(tmp_path):
    p = tmp_path / "notes.mp4"
    p.write_text("not a video at all\n" * 20)
    with pytest.raises(InputError) as e:
        VideoFileSource(p)
    assert str(p) in _message(e)


def test_directory(tmp_path):
    d = tmp_path / "clips.mp4"
    d.mkdir()
    with pytest.raises(InputError) as e:
        VideoFileSource(d)
    assert str(d) in _message(e) and "directory" in str(e.value)


@pytest.mark.parametrize(
    "name, fraction, must_decode",
    # mp4v puts its index at the end (a cut file does not open); MJPG AVI cut at 3/4 opens and plays to the cut.
    [("clip.mp4", 0.5, False), ("clip.mp4", 0.9, False), ("clip.avi", 0.5, False), ("clip.avi", 0.75, True)],
)
def test_truncated_file(tmp_path, name, fraction, must_decode):
    """A file cut short: refused at open, or its frames up to the cut and then a 'truncated' error."""
    full = write_video(tmp_path / ("full" + Path(name).suffix))
    data = full.read_bytes()
    p = tmp_path / name
    p.write_bytes(data[: int(len(data) * fraction)])
    seen = []
    with pytest.raises(InputError) as e:
        with VideoFileSource(p) as src:
            for f in src:
                seen.append(frame_index(f.image))
    msg = _message(e)
    assert str(p) in msg
    assert seen or not must_decode, msg
    if seen:
        assert "truncated" in msg
        assert seen == list(range(len(seen))) and len(seen) < N_FRAMES - 1
    print(f"{name} cut to {fraction:.0%}: {len(seen)} frames, then: {msg}")


def test_truncated_file_not_strict_reads_what_it_has(tmp_path):
    full = write_video(tmp_path / "full.avi")
    data = full.read_bytes()
    p = tmp_path / "cut.avi"
    p.write_bytes(data[: len(data) * 3 // 4])
    with VideoFileSource(p, strict=False) as src:
        idx = [frame_index(f.image) for f in src]
    assert 0 < len(idx) < N_FRAMES and idx == list(range(len(idx)))


# -- stills and cameras ---------------------------------------------------------------

def test_image_source_png(tmp_path):
    p = tmp_path / "dish.png"
    img = np.zeros((30, 40, 3), np.uint8)
    img[5:10, 20:25] = (10, 200, 30)  # BGR
    assert cv2.imwrite(str(p), img)
    src = open_source(p)
    assert isinstance(src, ImageSource)
    assert src.info.size == (40, 30) and src.info.n_frames == 1
    frames = list(src)
    assert len(frames) == 1 and frames[0].index == 0 and frames[0].time_s == 0.0
    np.testing.assert_array_equal(frames[0].image, img)
    src.close()


def test_image_source_refusals(tmp_path):
    missing = tmp_path / "none.png"
    with pytest.raises(InputError) as e:
        ImageSource(missing)
    assert str(missing) in _message(e)
    fake = tmp_path / "fake.png"
    fake.write_text("no pixels here")
    with pytest.raises(InputError) as e:
        ImageSource(fake)
    assert str(fake) in _message(e) and "image" in str(e.value)


def test_camera_that_does_not_exist():
    with pytest.raises(DeviceError, match="nonexistent"):
        open_source("camera:/dev/nonexistent-msx-camera")


def test_prefetch_keeps_order_and_raises_where_the_source_failed():
    from magsuture.video import prefetch

    assert list(prefetch(iter(range(50)), depth=3)) == list(range(50))

    def failing():
        yield 1
        yield 2
        raise InputError("clip.mp4: truncated")

    got = []
    with pytest.raises(InputError, match="truncated"):
        for x in prefetch(failing()):
            got.append(x)
    assert got == [1, 2]
    gen = prefetch(iter(range(10_000)), depth=2)
    assert next(gen) == 0
    gen.close()  # stops the thread without draining the source
