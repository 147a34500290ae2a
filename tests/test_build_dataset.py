"""build-masks: masks from labels match the rendered needle; bad inputs are refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from magsuture.build_dataset import BuildConfig, build_dataset, frame_stride
from magsuture.errors import InputError
from magsuture.formats.dataset import DatasetReader
from magsuture.formats.labels import read_labels, write_labels
from magsuture.localize.paper.preprocess import NetGeometry
from magsuture.masks import label_bits, needle_mask
from magsuture.sim.render import SceneRenderer
from magsuture.sim.scene import sample_scene
from magsuture.sim.video import simulate_video
from magsuture_cli.main import main


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    sim = simulate_video(d / "c.mp4", category="C", seconds=0.8, seed=11, fps=10, image_size=(320, 256))
    return sim


def _iou(a, b):
    a, b = a.astype(bool), b.astype(bool)
    return (a & b).sum() / max((a | b).sum(), 1)


def test_mask_from_labels_coincides_with_rendered_needle():
    """The label's rectangle (minus tissue) against the renderer's own visible needle pixels.

    The remaining difference is the bevelled tip the rectangle ignores and pixel
    rounding at the needle's ~9 px width, as in the paper's rectangle masks.
    """
    ious = []
    for seed, category in ((1, "A"), (2, "C"), (3, "D")):
        rng = np.random.default_rng(seed)
        scene = sample_scene(category, rng)
        renderer = SceneRenderer(scene, rng)
        geometry = NetGeometry(scene.dish, 1280, (0, 0), 1280)  # identity: net pixels = frame pixels
        for center, theta in (((3.0, -2.0), 0.4), ((-8.0, 5.0), 2.2)):
            frame = renderer.render(center, theta)
            mask = needle_mask(geometry, np.asarray(center), theta, scene.tissue_polygons_px())
            visible = frame.visible_mask[: geometry.input_size, : geometry.input_size]
            if visible.sum() < 200:
                continue  # hidden under tissue: nothing to compare
            ious.append(_iou(mask[:1024], visible[:1024]))
    assert len(ious) >= 4
    print("IoU label mask vs rendered needle:", np.round(ious, 3))
    assert min(ious) > 0.8


def test_bits_follow_the_heading():
    np.testing.assert_array_equal(label_bits(np.radians(30), True, False), [1, 0, 1, 0])
    np.testing.assert_array_equal(label_bits(np.radians(-150), False, True), [0, 1, 0, 1])
    np.testing.assert_array_equal(label_bits(np.nan, True, True, present=False), [0, 0, 0, 0])


def test_build_writes_every_labelled_frame(tmp_path, clip):
    summary = build_dataset([clip.labels], tmp_path / "d.h5", BuildConfig(size=64, fps=None))
    assert summary.samples == clip.n_frames and summary.per_category == {"C": clip.n_frames}
    with DatasetReader(tmp_path / "d.h5") as r:
        assert len(r) == clip.n_frames and r.size == 64
        s = r.sample(3)
        assert s["image"].shape == (64, 64, 3) and s["mask"].any()
        assert r.videos == ["c.mp4"]


def test_frame_stride_keeps_about_target_fps():
    assert frame_stride(60, 4) == 15
    assert frame_stride(10, 4) == 2
    assert frame_stride(4, 10) == 1
    assert frame_stride(60, None) == 1


def test_bad_inputs_are_refused(tmp_path, clip):
    labels = read_labels(clip.labels)
    # Missing video.
    moved = labels.copy()
    moved.video = "gone.mp4"
    write_labels(tmp_path / "gone.labels.h5", moved)
    with pytest.raises(InputError, match="gone.mp4"):
        build_dataset([tmp_path / "gone.labels.h5"], tmp_path / "x.h5", BuildConfig(size=64))
    assert not (tmp_path / "x.h5").exists()
    # Unknown category.
    nocat = labels.copy()
    nocat.category = ""
    nocat.video = str(clip.video)
    write_labels(tmp_path / "nocat.labels.h5", nocat)
    with pytest.raises(InputError, match="category"):
        build_dataset([tmp_path / "nocat.labels.h5"], tmp_path / "x.h5", BuildConfig(size=64))
    # A pose outside the dish names the file and the frame.
    outside = labels.copy()
    outside.video = str(clip.video)
    outside.center_px[2] = outside.dish.mm_to_px(np.array([60.0, 0.0]))
    write_labels(tmp_path / "out.labels.h5", outside)
    with pytest.raises(InputError, match=r"frame 2.*outside the dish"):
        build_dataset([tmp_path / "out.labels.h5"], tmp_path / "x.h5", BuildConfig(size=64, fps=None))
    assert not (tmp_path / "x.h5").exists()
    # --skip-bad keeps going and counts.
    summary = build_dataset([tmp_path / "out.labels.h5", tmp_path / "gone.labels.h5"], tmp_path / "ok.h5", BuildConfig(size=64, fps=None, skip_bad=True))
    assert summary.samples == clip.n_frames - 1 and len(summary.skipped) == 2
    # A frame count that does not match the video.
    longer = labels.copy()
    longer.video = str(clip.video)
    longer.n_frames = labels.n_frames + 5
    for name in ("present", "center_px", "theta", "tip_px", "tail_px", "tip_visible", "tail_visible", "keyframe", "origin"):
        arr = getattr(labels, name)
        setattr(longer, name, np.concatenate([arr, arr[-5:]]))
    write_labels(tmp_path / "long.labels.h5", longer)
    with pytest.raises(InputError, match="decodes"):
        build_dataset([tmp_path / "long.labels.h5"], tmp_path / "x.h5", BuildConfig(size=64, fps=None))


def test_cli_preview_and_size_check(tmp_path, clip, capsys):
    assert main(["build-masks", str(clip.labels), "--out", str(tmp_path / "d.h5"), "--size", "64", "--fps", "0", "--preview", "3"]) == 0
    assert len(list((tmp_path / "d_preview").glob("*.png"))) == 3
    assert main(["build-masks", str(clip.labels), "--out", str(tmp_path / "e.h5"), "--size", "100"]) == 1
    assert "nearest valid is 96" in capsys.readouterr().err


def test_each_sample_holds_its_own_frame(tmp_path, clip):
    """Image, mask and frame index of every sample belong together (the pre-processing of that frame)."""
    from magsuture.localize.paper.preprocess import Preprocessor
    from magsuture.video import VideoFileSource

    build_dataset([clip.labels], tmp_path / "d.h5", BuildConfig(size=64, fps=None))
    labels = read_labels(clip.labels)
    pre = Preprocessor(labels.dish, 64)
    with VideoFileSource(clip.video) as src:
        expected = [pre(f.image).rgb.copy() for f in src]
    with DatasetReader(tmp_path / "d.h5") as r:
        for i in range(len(r)):
            s = r.sample(i)
            np.testing.assert_array_equal(s["image"], expected[int(s["frame"])])
        assert len({r.sample(i)["mask"].tobytes() for i in range(len(r))}) > 1


# -- issue #29: options, defaults, outputs ------------------------------------------------

@pytest.mark.parametrize("option, value", [("--fps", "nan"), ("--fps", "-1"), ("--fps", "inf"), ("--size", "0"), ("--size", "-32"),
                                           ("--size", "32000"), ("--size", "nan"), ("--preview", "-3"), ("--seed", "-1")])
def test_cli_refuses_bad_numbers_by_option(tmp_path, clip, capsys, option, value):
    out = tmp_path / "d.h5"
    assert main(["build-masks", str(clip.labels), "--out", str(out), option, value]) == 2
    err = capsys.readouterr().err
    assert f"Invalid value for '{option}'" in err and "internal error" not in err
    assert list(tmp_path.iterdir()) == []


def test_build_config_refuses_sizes_and_rates_out_of_range():
    from magsuture.errors import ConfigError

    for bad in ({"size": 32000}, {"size": 0}, {"size": 100}, {"size": 64.5}, {"fps": float("nan")}, {"fps": -1.0}, {"fps": float("inf")}):
        with pytest.raises(ConfigError, match="build-masks"):
            BuildConfig(**bad)
    assert BuildConfig(fps=None).fps is None and BuildConfig(size=2048).size == 2048


def test_default_size_is_the_shipped_models_input():
    from pathlib import Path

    from magsuture.models_dir import DEFAULT_MODEL_NAME, resolve_model_dir
    from magsuture.nn.io import read_model_card
    from magsuture_cli import build_masks

    card = read_model_card(resolve_model_dir(DEFAULT_MODEL_NAME))
    size = {p.name: p.default for p in build_masks.command.params}["size"]
    assert size == BuildConfig().size == card.input_size[0] == 256
    assert (build_masks.MIN_SIZE, build_masks.MAX_SIZE) == __import__("magsuture.build_dataset", fromlist=["x"]).SIZE_RANGE
    assert Path(build_masks.__file__).exists()


def test_out_that_is_an_input_or_another_kind_is_refused(tmp_path, clip, capsys):
    import shutil

    labels = tmp_path / "x.labels.h5"
    shutil.copy(clip.labels, labels)
    shutil.copy(clip.video, tmp_path / clip.video.name)
    before = labels.read_bytes()
    assert main(["build-masks", str(labels), "--out", str(labels), "--size", "64"]) == 1
    assert "is also an input" in capsys.readouterr().err
    other = tmp_path / "other.labels.h5"
    shutil.copy(clip.labels, other)
    assert main(["build-masks", str(labels), "--out", str(other), "--size", "64"]) == 1
    assert "holds a 'labels' file" in capsys.readouterr().err
    assert main(["build-masks", str(labels), "--out", str(tmp_path / "d.h5"), "--size", "64", "--preview", "2", "--preview-dir", str(labels)]) in (1, 2)
    assert "--preview-dir" in capsys.readouterr().err
    # The default preview folder (OUT stem + _preview) is checked too.
    (tmp_path / "d_preview").write_text("a file, not a folder")
    assert main(["build-masks", str(labels), "--out", str(tmp_path / "d.h5"), "--size", "64", "--preview", "2"]) == 1
    assert "d_preview: exists and is a file" in capsys.readouterr().err
    (tmp_path / "d_preview").unlink()
    assert labels.read_bytes() == before and other.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["x.labels.h5", "other.labels.h5", clip.video.name])


def test_preview_of_a_missing_dataset_leaves_no_folder(tmp_path, capsys):
    assert main(["build-masks", "--out", str(tmp_path / "none.h5"), "--preview", "3"]) == 1
    assert "none.h5: no such file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_progress_lines_when_stderr_is_no_terminal(tmp_path, clip):
    import os
    import subprocess
    import sys

    env = {**os.environ, "MSX_PROGRESS_S": "0", "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "build-masks", str(clip.labels), "--out", str(tmp_path / "d.h5"),
                          "--size", "64", "--fps", "0"], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.startswith("build-masks: ")]
    assert len(lines) >= clip.n_frames // 2 and "samples/s" in lines[-1]
    assert f"{clip.n_frames}/{clip.n_frames} samples" in lines[-1]


def test_large_samples_are_written_in_small_batches(tmp_path):
    """The writer's queue holds about FLUSH_BYTES of images whatever their size (the 32,000 px OOM of #29)."""
    from magsuture.formats.dataset import FLUSH_BYTES, DatasetWriter

    size = 1024
    with DatasetWriter(tmp_path / "d.h5", size=size) as w:
        vi = w.add_video("v.mp4", "v.labels.h5", "A")
        for k in range(6):
            w.add_sample(image=np.zeros((size, size, 3), np.uint8), mask=np.zeros((size, size), np.uint8), bits=np.zeros(4),
                         theta=0.0, present=True, video_index=vi, frame=k, category="A")
            assert len(w._buffers["samples"]) * 4 * size * size <= FLUSH_BYTES
    with DatasetReader(tmp_path / "d.h5") as r:
        assert len(r) == 6


def test_preview_folder_is_checked_before_the_build(tmp_path):
    """Found by a hostile pass: an unwritable --preview-dir failed after the data set was written; a text file named
    like a preview was replaced."""
    import subprocess
    import sys

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    labels = tmp_path / "none.labels.h5"  # never read: the refusal comes first
    labels.write_bytes(b"")
    out = tmp_path / "d.h5"
    r = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "build-masks", str(labels), "--out", str(out), "--size", "64",
                        "--preview", "2", "--preview-dir", str(blocker / "pv")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "--preview-dir" in r.stderr and not out.exists(), r.stderr
    pv = tmp_path / "pv"
    pv.mkdir()
    (pv / "sample_000001.png").write_text("my notes")
    r = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "build-masks", str(labels), "--out", str(out), "--size", "64",
                        "--preview", "2", "--preview-dir", str(pv)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "a file msx did not write" in r.stderr and not out.exists(), r.stderr
    assert (pv / "sample_000001.png").read_text() == "my notes"
