"""msx simulate: deterministic trials whose labels say where the rendered needle is."""

from __future__ import annotations

import numpy as np
import pytest

from magsuture.errors import ConfigError, InputError
from magsuture.formats.labels import ORIGIN, read_labels
from magsuture.formats.recipe import Recipe, read_manifest
from magsuture.sim.video import labels_path_for, plant_config_from, simulate_dataset, simulate_video
from magsuture.video import VideoFileSource


def _frames(path):
    with VideoFileSource(path) as src:
        return [f.image for f in src]


def test_same_seed_same_frames_and_labels(tmp_path):
    a = simulate_video(tmp_path / "a.mp4", category="C", seconds=0.3, seed=5, fps=20, image_size=(256, 208))
    b = simulate_video(tmp_path / "b.mp4", category="C", seconds=0.3, seed=5, fps=20, image_size=(256, 208))
    la, lb = read_labels(a.labels), read_labels(b.labels)
    assert la.n_frames == 6 and a.n_frames == 6
    np.testing.assert_array_equal(la.center_px, lb.center_px)
    np.testing.assert_array_equal(la.theta, lb.theta)
    for fa, fb in zip(_frames(a.video), _frames(b.video)):
        np.testing.assert_array_equal(fa, fb)
    c = simulate_video(tmp_path / "c.mp4", category="C", seconds=0.3, seed=6, fps=20, image_size=(256, 208))
    assert not np.allclose(read_labels(c.labels).center_px, la.center_px)


def test_labels_are_complete_and_consistent(tmp_path):
    sim = simulate_video(tmp_path / "t.mp4", category="D", seconds=1.5, seed=2, fps=10, image_size=(320, 256))
    lab = read_labels(labels_path_for(sim.video))
    assert lab.category == "D" and lab.source == "simulate" and lab.dish is not None
    assert lab.present.all() and (lab.origin == ORIGIN["simulated"]).all()
    assert len(lab.tissue) >= 1  # D has tissue
    # The full needle is 23.5 mm between the labelled ends, and the centre is their midpoint.
    length_mm = np.linalg.norm(lab.dish.px_to_mm(lab.tip_px) - lab.dish.px_to_mm(lab.tail_px), axis=1)
    np.testing.assert_allclose(length_mm, 23.5, atol=1e-6)
    np.testing.assert_allclose(lab.center_px, (lab.tip_px + lab.tail_px) / 2, atol=1e-9)
    # The needle stays inside the dish and moves (it is driven, not frozen).
    r = np.linalg.norm(lab.dish.px_to_mm(lab.center_px), axis=1)
    assert (r < 42.5).all()
    moved = np.ptp(lab.center_px, axis=0).max() > 0.5 or np.ptp(np.unwrap(lab.theta)) > np.radians(1)
    assert moved


def test_dataset_resumes_from_manifest(tmp_path):
    recipe = Recipe(name="t", seed=3, fps=10, image_size=(192, 160), seconds=0.2, videos={"A": 1, "B": 1})
    first = simulate_dataset(recipe, tmp_path)
    assert [s.category for s in first] == ["A", "B"]
    manifest = read_manifest(tmp_path / "manifest.yaml")
    assert {v["name"] for v in manifest["videos"]} == {"t_A_000", "t_B_000"}
    # A second run finds everything done; a deleted video is rendered again.
    assert simulate_dataset(recipe, tmp_path) == []
    (tmp_path / "t_B_000.mp4").unlink()
    again = simulate_dataset(recipe, tmp_path)
    assert [s.category for s in again] == ["B"]


def test_parallel_rendering_writes_the_same_files(tmp_path):
    # Every video has its own seeds: worker processes change only the order videos finish in.
    recipe = Recipe(name="t", seed=5, fps=10, image_size=(192, 160), seconds=0.2, videos={"A": 1, "C": 2})
    serial = simulate_dataset(recipe, tmp_path / "serial")
    parallel = simulate_dataset(recipe, tmp_path / "parallel", jobs=2)
    assert [s.video.name for s in parallel] == [s.video.name for s in serial] == ["t_A_000.mp4", "t_C_000.mp4", "t_C_001.mp4"]
    a, b = (read_manifest(tmp_path / d / "manifest.yaml")["videos"] for d in ("serial", "parallel"))
    assert a == b
    for s in serial:
        la, lb = read_labels(s.labels), read_labels(tmp_path / "parallel" / s.labels.name)
        np.testing.assert_array_equal(la.center_px, lb.center_px)
        np.testing.assert_array_equal(la.theta, lb.theta)
    with pytest.raises(InputError, match="jobs"):
        simulate_dataset(recipe, tmp_path / "x", jobs=0)


def test_bad_inputs_are_refused(tmp_path):
    with pytest.raises(InputError, match="category"):
        simulate_video(tmp_path / "x.mp4", category="E", seconds=1, seed=0)
    with pytest.raises(ConfigError, match="unknown key"):
        plant_config_from({"frictoin": True})


def _frames_hash(path) -> str:
    import hashlib

    h = hashlib.sha256()
    for f in _frames(path):
        h.update(np.ascontiguousarray(f).tobytes())
    lab = read_labels(labels_path_for(path))
    h.update(np.ascontiguousarray(lab.center_px).tobytes())
    h.update(np.ascontiguousarray(lab.theta).tobytes())
    return h.hexdigest()[:16]


def test_the_default_appearance_renders_the_training_video(tmp_path):
    # Same frames and poses with the default and an explicit `train` (no pinned hash: the encoder's bytes
    # depend on the machine's OpenCV build).
    default = simulate_video(tmp_path / "d.mp4", category="D", seconds=0.3, seed=5, fps=20, image_size=(256, 208))
    explicit = simulate_video(tmp_path / "t.mp4", category="D", seconds=0.3, seed=5, fps=20, image_size=(256, 208),
                              appearance="train")
    assert _frames_hash(default.video) == _frames_hash(explicit.video)
    shift = simulate_video(tmp_path / "s.mp4", category="D", seconds=0.3, seed=5, fps=20, image_size=(256, 208),
                           appearance="shift")
    # Another look, the same motion: the labels are the same poses.
    np.testing.assert_array_equal(read_labels(shift.labels).center_px, read_labels(default.labels).center_px)
    assert not np.array_equal(_frames(shift.video)[0], _frames(default.video)[0])
    with pytest.raises(InputError, match="appearance 'odd'"):
        simulate_video(tmp_path / "x.mp4", category="A", seconds=0.1, seed=0, appearance="odd")
    assert not (tmp_path / "x.mp4").exists()


def _recipe_text(extra: str = "") -> str:
    return ("msx_format: recipe\nmsx_version: 1\nname: r\nseed: 3\nfps: 10\nimage_size: [192, 160]\nseconds: 0.2\n"
            "videos: {A: 1, B: 1}\n" + extra)


def test_recipe_appearance_defaults_to_train_and_an_unknown_one_is_refused_naming_the_key(tmp_path):
    from magsuture.errors import FormatError
    from magsuture.formats.recipe import read_recipe, write_recipe

    (tmp_path / "old.yaml").write_text(_recipe_text())
    assert read_recipe(tmp_path / "old.yaml").appearance == "train"  # recipes without the key read as before
    (tmp_path / "shift.yaml").write_text(_recipe_text("appearance: shift\n"))
    shift = read_recipe(tmp_path / "shift.yaml")
    assert shift.appearance == "shift"
    write_recipe(tmp_path / "again.yaml", shift)
    assert read_recipe(tmp_path / "again.yaml") == shift
    write_recipe(tmp_path / "train.yaml", read_recipe(tmp_path / "old.yaml"))
    assert "appearance" not in (tmp_path / "train.yaml").read_text()  # the default is left out
    (tmp_path / "bad.yaml").write_text(_recipe_text("appearance: shifted\n"))
    with pytest.raises(FormatError, match=r"'appearance' is 'shifted'; expected one of train, shift"):
        read_recipe(tmp_path / "bad.yaml")
    with pytest.raises(InputError, match="'appearance'"):
        simulate_dataset(Recipe(name="r", videos={"A": 1}, appearance="shifted"), tmp_path / "out")
    assert not (tmp_path / "out").exists()
    # The repository's own shift recipe reads, and matches sim-eval's trials but for seeds and look.
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "datasets"
    ours, evaluation = read_recipe(root / "sim-shift.yaml"), read_recipe(root / "sim-eval.yaml")
    assert ours.appearance == "shift" and evaluation.appearance == "train"
    assert (ours.fps, ours.image_size, ours.seconds, ours.videos) == (evaluation.fps, evaluation.image_size,
                                                                     evaluation.seconds, evaluation.videos)
    seeds = {j.seed for j in ours.jobs()}
    assert not seeds & {j.seed for j in evaluation.jobs()}


def test_a_shift_dataset_records_its_appearance_and_refuses_another(tmp_path):
    recipe = Recipe(name="t", seed=3, fps=10, image_size=(192, 160), seconds=0.2, videos={"A": 1}, appearance="shift")
    simulate_dataset(recipe, tmp_path)
    manifest = read_manifest(tmp_path / "manifest.yaml")
    assert manifest["appearance"] == "shift" and [v["name"] for v in manifest["videos"]] == ["t_A_000"]
    with pytest.raises(InputError, match="appearance 'shift', not 'train'"):
        simulate_dataset(Recipe(name="t", seed=3, fps=10, image_size=(192, 160), seconds=0.2, videos={"A": 1}), tmp_path)
    assert simulate_dataset(recipe, tmp_path) == []  # resumes: everything done
