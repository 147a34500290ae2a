"""msx calibrate-dish and msx simulate against hostile input (#29 items 4, 10, 11, 12).

Every refusal is one line naming the option or file, comes before any work, and
leaves no output behind; an output never replaces an input or a file of another kind.
"""

from __future__ import annotations

import errno
import subprocess
import sys

import numpy as np
import pytest

from magsuture.errors import ConfigError, FormatError, InputError
from magsuture.formats import recipe as recipe_format
from magsuture.formats.dish import read_dish, write_dish
from magsuture.formats.recipe import Recipe, read_recipe, write_recipe
from magsuture.geometry import DishCalibration
from magsuture.sim import video as sim_video
from magsuture.sim.video import plant_config_from, simulate_dataset, simulate_video
from magsuture_cli.main import main
from test_cli import ENV, REPO, dish_png, files_in

TINY = ["--seconds", "0.2", "--fps", "10", "--size", "64x64"]


def run(capsys, *args) -> tuple[int, str]:
    """``msx ARGS`` in this process: (exit code, stderr)."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "internal error" not in lines[0], err
    return lines[0]


def usage_error(err: str) -> str:
    """The reason line of a click usage error (the last line; the first lines show usage)."""
    assert "internal error" not in err, err
    return err.strip().splitlines()[-1]


@pytest.fixture()
def dish(tmp_path):
    return dish_png(tmp_path / "dish.png")


# -- item 11: every numeric option is a finite number in range ---------------------------

@pytest.mark.parametrize("args, option", [
    (["--min-quality", "nan"], "--min-quality"),
    (["--min-quality", "1.5"], "--min-quality"),
    (["--min-quality", "-0.1"], "--min-quality"),
    (["--diameter-mm", "nan"], "--diameter-mm"),
    (["--diameter-mm", "-85"], "--diameter-mm"),
    (["--frames", "0"], "--frames"),
    (["--frames", "100000000"], "--frames"),
    (["--center", "nan", "10", "--radius", "5"], "--center"),
    (["--center", "10", "10", "--radius", "inf"], "--radius"),
    (["--center", "10", "10", "--radius", "-3"], "--radius"),
])
def test_calibrate_dish_numeric_options_are_checked(capsys, tmp_path, dish, args, option):
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "d.yaml", *args)
    assert code == 2 and option in usage_error(err), err
    assert files_in(tmp_path) == ["dish.png"]


@pytest.mark.parametrize("args, option", [
    (["--seconds", "nan"], "--seconds"),
    (["--seconds", "-1"], "--seconds"),
    (["--fps", "inf"], "--fps"),
    (["--fps", "0"], "--fps"),
    (["--seed", "-1"], "--seed"),
    (["--size", "10x10"], "--size"),
    (["--size", "-64x64"], "--size"),
])
def test_simulate_numeric_options_are_checked(capsys, tmp_path, args, option):
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "v.mp4", *TINY, *args)
    assert code == 2 and option in usage_error(err), err
    assert files_in(tmp_path) == []


def test_dish_detect_config_refuses_nan_quality():
    from magsuture.calib import DishDetectConfig

    with pytest.raises(InputError, match="min_quality"):
        DishDetectConfig(min_quality=float("nan"))


# -- item 10: absurd work is refused up front, naming the limit ---------------------------

def test_simulate_absurd_fps_is_refused_at_once(tmp_path):
    # Before the fix this ran on with no output (1e8 plant ticks); the timeout makes that a failure, not a hang.
    r = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "simulate", "video", "--category", "A",
                        "--out", str(tmp_path / "v.mp4"), "--seconds", "0.1", "--fps", "1e9", "--size", "64x64"],
                       cwd=REPO, env=ENV, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "--fps" in r.stderr and "1000" in r.stderr
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("args, expect", [
    (["--seconds", "1e9"], "3600"),
    (["--size", "100000x100000"], "4096"),
    (["--seconds", "3600", "--fps", "1000"], "216000"),
    (["--seconds", "3600", "--fps", "60", "--size", "4096x4096"], "Gpx"),
])
def test_simulate_refuses_more_than_a_video_of_work(capsys, tmp_path, args, expect):
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "v.mp4", "--size", "64x64", *args)
    assert code in (1, 2) and expect in err, err
    assert files_in(tmp_path) == []


def test_cli_limits_are_the_recipe_limits():
    from magsuture_cli import simulate

    assert simulate.MAX_FPS == recipe_format.MAX_FPS and simulate.MAX_SECONDS == recipe_format.MAX_SECONDS
    assert (simulate.MIN_SIDE, simulate.MAX_SIDE) == (recipe_format.MIN_SIDE, recipe_format.MAX_SIDE)


def _recipe_text(**fields) -> str:
    body = {"name": "t", "seed": 0, "fps": 10, "image_size": "[64, 64]", "seconds": 0.2, "videos": "{A: 1}", **fields}
    return "msx_format: recipe\nmsx_version: 1\n" + "".join(f"{k}: {v}\n" for k, v in body.items())


@pytest.mark.parametrize("fields, key", [
    ({"fps": "1.0e9"}, "fps"),
    ({"seconds": "1.0e9"}, "seconds"),
    ({"image_size": "[1, 1]"}, "size"),
    ({"image_size": "[64.5, 64]"}, "image_size"),
    ({"videos": "{A: 1000000000}"}, "videos"),
    ({"seed": "-3"}, "seed"),
    ({"seed": "abc"}, "seed"),
    ({"name": "../../escape"}, "name"),
])
def test_recipe_refuses_absurd_or_unsafe_values(tmp_path, fields, key):
    path = tmp_path / "r.yaml"
    path.write_text(_recipe_text(**fields))
    with pytest.raises(FormatError, match=key) as e:
        read_recipe(path)
    assert str(path) in str(e.value)


def test_simulate_dataset_checks_a_recipe_made_in_code(tmp_path):
    with pytest.raises(InputError, match="fps"):
        simulate_dataset(Recipe(name="t", fps=1e9, seconds=0.1, image_size=(64, 64), videos={"A": 1}), tmp_path / "d")
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("overrides, key", [
    ({"substep_s": 1e-12}, "substep_s"),
    ({"substep_s": "1e-3"}, "substep_s"),
    ({"coil_quadrature_points": 10**9}, "coil_quadrature_points"),
    ({"friction": float("nan")}, "friction"),
])
def test_plant_options_of_absurd_work_or_wrong_type_are_refused(overrides, key):
    with pytest.raises(ConfigError, match=key):
        plant_config_from(overrides)


# -- item 12: outputs are checked first and written together -----------------------------

def test_calibrate_dish_unwritable_preview_leaves_no_yaml(capsys, tmp_path, dish):
    (tmp_path / "afile").write_text("x")
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "d.yaml", "--preview", tmp_path / "afile" / "p.png")
    assert code == 1 and "--preview" in one_line_error(err) and "afile" in err
    assert files_in(tmp_path) == ["afile", "dish.png"]


def test_calibrate_dish_unwritable_out_is_one_line(capsys, tmp_path, dish):
    (tmp_path / "afile").write_text("x")
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "afile" / "d.yaml", "--preview", tmp_path / "p.png")
    assert code == 1 and "--out" in one_line_error(err)
    assert files_in(tmp_path) == ["afile", "dish.png"]


def test_calibrate_dish_late_write_failure_leaves_nothing(tmp_path):
    """A preview write failing after the checks (a full disk, a folder gone) takes the YAML with it."""
    from magsuture_cli.calibrate_dish import _write_outputs

    (tmp_path / "gone").write_text("x")  # a file where the preview's folder should be: the write fails
    dish = DishCalibration(center_px=(32.0, 32.0), radius_px=20.0, image_size=(64, 64), method="manual")
    with pytest.raises(OSError):
        _write_outputs(tmp_path / "d.yaml", tmp_path / "gone" / "p.png", dish, np.zeros((64, 64, 3), np.uint8), source="x")
    assert files_in(tmp_path) == ["gone"]  # no YAML, no temporary file


def test_simulate_video_late_labels_failure_leaves_no_video(tmp_path, monkeypatch):
    def full_disk(path, labels):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(sim_video, "write_labels", full_disk)
    with pytest.raises(OSError):
        simulate_video(tmp_path / "v.mp4", category="A", seconds=0.2, seed=0, fps=10, image_size=(64, 64))
    assert files_in(tmp_path) == []


def test_simulate_video_interrupted_leaves_no_partial_video(tmp_path):
    def stop_at_frame_two(n=1, **fields):
        stop_at_frame_two.frames += n
        if stop_at_frame_two.frames >= 2:
            raise KeyboardInterrupt

    stop_at_frame_two.frames = 0
    with pytest.raises(KeyboardInterrupt):
        simulate_video(tmp_path / "v.mp4", category="A", seconds=0.5, seed=0, fps=10, image_size=(64, 64),
                       progress=stop_at_frame_two)
    assert files_in(tmp_path) == []


def test_simulate_unwritable_out_is_refused_before_work(capsys, tmp_path):
    (tmp_path / "afile").write_text("x")
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "afile" / "v.mp4", *TINY)
    assert code == 1 and "--out" in one_line_error(err) and "afile" in err
    assert files_in(tmp_path) == ["afile"]


# -- item 4: outputs never destroy inputs ---------------------------------------------

def test_calibrate_dish_default_preview_is_not_the_source(capsys, tmp_path, dish):
    # --out dish.yaml puts the default preview at dish.png: the source image itself.
    before = dish.read_bytes()
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "dish.yaml")
    assert code == 1 and "input" in one_line_error(err) and "--preview" in err
    assert dish.read_bytes() == before and files_in(tmp_path) == ["dish.png"]


@pytest.mark.parametrize("option", ["--out", "--preview"])
def test_calibrate_dish_output_is_never_the_source(capsys, tmp_path, dish, option):
    before = dish.read_bytes()
    others = {"--out": ["--preview", tmp_path / "p.png"], "--preview": ["--out", tmp_path / "d.yaml"]}[option]
    code, err = run(capsys, "calibrate-dish", dish, option, dish, *others)
    assert code == 1 and option in one_line_error(err)
    assert dish.read_bytes() == before and files_in(tmp_path) == ["dish.png"]


def test_calibrate_dish_preview_through_a_link_to_the_source(capsys, tmp_path, dish):
    (tmp_path / "link.png").symlink_to(dish)
    before = dish.read_bytes()
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "d.yaml", "--preview", tmp_path / "link.png")
    assert code == 1 and "input" in one_line_error(err)
    assert dish.read_bytes() == before and files_in(tmp_path) == ["dish.png", "link.png"]


def test_calibrate_dish_never_replaces_another_kind(capsys, tmp_path, dish):
    recipe = write_recipe(tmp_path / "recipe.yaml", Recipe(name="t"))
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    before = recipe.read_bytes()
    code, err = run(capsys, "calibrate-dish", dish, "--out", recipe, "--preview", tmp_path / "p.png")
    assert code == 1 and "'recipe'" in one_line_error(err)
    assert recipe.read_bytes() == before
    code, err = run(capsys, "calibrate-dish", dish, "--out", notes)
    assert code == 1 and ".yaml" in one_line_error(err) and notes.read_text() == "mine"
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "d.yaml", "--preview", tmp_path / "p.txt")
    assert code == 1 and "image" in one_line_error(err)
    assert files_in(tmp_path) == ["dish.png", "notes.txt", "recipe.yaml"]


def test_calibrate_dish_rerun_replaces_its_own_outputs(capsys, tmp_path, dish):
    out = tmp_path / "d.yaml"
    write_dish(out, DishCalibration(center_px=(1.0, 1.0), radius_px=1.0, method="manual"))
    code, err = run(capsys, "calibrate-dish", dish, "--out", out, "--preview", tmp_path / "p.png")
    assert code == 0, err
    assert read_dish(out).radius_px == pytest.approx(221.4, abs=1.0)
    assert files_in(tmp_path) == ["d.yaml", "dish.png", "p.png"]


def test_simulate_video_never_replaces_an_input_or_another_kind(capsys, tmp_path):
    plant = tmp_path / "plant.mp4"  # a plant config with a video's name, given as --out too
    plant.write_text("friction: false\n")
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", plant, "--plant-config", plant, *TINY)
    assert code == 1 and "input" in one_line_error(err) and plant.read_text() == "friction: false\n"
    labels = tmp_path / "v.labels.h5"
    labels.write_text("my notes")
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "v.mp4", *TINY)
    assert code == 1 and "v.labels.h5" in one_line_error(err) and labels.read_text() == "my notes"
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "plant.yaml", *TINY)
    assert code == 1 and "video file name" in one_line_error(err)
    assert files_in(tmp_path) == ["plant.mp4", "v.labels.h5"]


def test_simulate_dataset_never_replaces_the_recipe_or_another_kind(capsys, tmp_path):
    out = tmp_path / "sim"
    out.mkdir()
    recipe = write_recipe(out / "manifest.yaml", Recipe(name="t", fps=10, seconds=0.2, image_size=(64, 64), videos={"A": 1}))
    code, err = run(capsys, "simulate", "dataset", "--recipe", recipe, "--out", out)
    assert code == 1 and "input" in one_line_error(err) and files_in(out) == ["manifest.yaml"]
    good = write_recipe(tmp_path / "r.yaml", Recipe(name="t", fps=10, seconds=0.2, image_size=(64, 64), videos={"A": 1, "B": 1}))
    other = tmp_path / "other"
    other.mkdir()
    (other / "t_B_000.labels.h5").write_text("my notes")  # the second video's labels: refused before the first is rendered
    code, err = run(capsys, "simulate", "dataset", "--recipe", good, "--out", other)
    assert code == 1 and "t_B_000.labels.h5" in one_line_error(err)
    assert files_in(other) == ["t_B_000.labels.h5"]


# -- bad inputs: one line each --------------------------------------------------------

@pytest.mark.parametrize("make, expect", [
    (lambda d: d / "missing.png", "no such file"),
    (lambda d: d / "missing.mp4", "no such file"),
    (lambda d: (d / "notes.txt").write_text("hello") and d / "notes.txt", "cannot open"),
    (lambda d: (d / "empty.png").write_bytes(b"") or d / "empty.png", "cannot read"),
])
def test_calibrate_dish_bad_sources_are_one_line(capsys, tmp_path, make, expect):
    src = make(tmp_path)
    code, err = run(capsys, "calibrate-dish", src, "--out", tmp_path / "d.yaml")
    assert code == 1 and expect in one_line_error(err) and str(src) in err
    assert not (tmp_path / "d.yaml").exists() and not (tmp_path / "d.png").exists()


def test_simulate_binary_plant_config_is_one_line(capsys, tmp_path):
    config = tmp_path / "plant.yaml"
    config.write_bytes(b"\x89HDF\r\n\x1a\n\xff\xfe")
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "v.mp4", "--plant-config", config, *TINY)
    assert code == 1 and "plant.yaml" in one_line_error(err)
    assert files_in(tmp_path) == ["plant.yaml"]


def test_outputs_named_like_media_but_holding_text_are_kept(capsys, tmp_path, dish):
    # The overwrite policy tells videos and images by their content; a text file named so is still someone's file.
    video, preview = tmp_path / "v.mp4", tmp_path / "p.png"
    video.write_text("my notes")
    preview.write_text("my notes")
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", video, *TINY)
    assert code == 1 and "a file msx did not write" in one_line_error(err)
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "d.yaml", "--preview", preview)
    assert code == 1 and "a file msx did not write" in one_line_error(err)
    assert video.read_text() == preview.read_text() == "my notes"
    assert files_in(tmp_path) == ["dish.png", "p.png", "v.mp4"]


def test_simulate_video_rerun_replaces_its_own_outputs(capsys, tmp_path):
    out = tmp_path / "v.mp4"
    for seed in ("1", "2"):
        code, err = run(capsys, "simulate", "video", "--category", "A", "--out", out, "--seed", seed, *TINY)
        assert code == 0, err
    assert files_in(tmp_path) == ["v.labels.h5", "v.mp4"]


def test_a_full_disk_while_writing_is_one_line_and_leaves_nothing(capsys, tmp_path, monkeypatch):
    def full_disk(path, labels):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(sim_video, "write_labels", full_disk)
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "v.mp4", *TINY)
    assert code == 1 and "No space left" in one_line_error(err)
    assert files_in(tmp_path) == []


def test_a_read_only_folder_is_refused_before_work(capsys, tmp_path, dish, monkeypatch):
    # Tests may run as root, for whom every folder is writable: the probe file that
    # formats.outputs.check_writable makes there fails as on a read-only file system.
    import errno
    import tempfile

    real = tempfile.NamedTemporaryFile

    def probe(*args, **kwargs):
        if str(kwargs.get("dir")) == str(tmp_path / "ro"):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile, "NamedTemporaryFile", probe)
    (tmp_path / "ro").mkdir()
    code, err = run(capsys, "calibrate-dish", dish, "--out", tmp_path / "ro" / "d.yaml", "--preview", tmp_path / "p.png")
    assert code == 1 and "Read-only file system" in one_line_error(err) and "--out" in err
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "ro" / "v.mp4", *TINY)
    assert code == 1 and "Read-only file system" in one_line_error(err)
    assert files_in(tmp_path) == ["dish.png", "ro"] and files_in(tmp_path / "ro") == []


def test_a_simulation_never_replaces_labels_made_by_hand_or_imported(capsys, tmp_path):
    """Found by a hostile pass: simulate (and servo --record-video) wrote exact labels over imported ones."""
    from magsuture.formats.labels import read_labels, write_labels

    sim_video = tmp_path / "a.mp4"
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", sim_video, *TINY)
    assert code == 0, err
    labels = read_labels(tmp_path / "a.labels.h5")
    labels.source = "annotate"
    write_labels(tmp_path / "b.labels.h5", labels)
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", tmp_path / "b.mp4", *TINY)
    assert code == 1 and "holds labels from annotate, not from a simulation" in one_line_error(err)
    assert read_labels(tmp_path / "b.labels.h5").source == "annotate" and not (tmp_path / "b.mp4").exists()
    code, err = run(capsys, "simulate", "video", "--category", "A", "--out", sim_video, *TINY)
    assert code == 0, err  # a rerun replaces its own simulated labels
