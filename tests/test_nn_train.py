"""Training loop: fold splits never leak a video, a short run lowers the loss, checkpoints resume."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from magsuture.errors import ConfigError, InputError
from magsuture.formats.dataset import DatasetReader, DatasetWriter
from magsuture.nn.io import load_model, read_model_card
from magsuture.nn.train import TrainConfig, predict_dataset, split_folds, train_model

torch.set_num_threads(1)


def _tiny_dataset(path, *, n_videos=4, per_video=6, size=64, seed=0):
    rng = np.random.default_rng(seed)
    with DatasetWriter(path, size=size) as w:
        for v in range(n_videos):
            cat = "ABCD"[v % 4]
            vi = w.add_video(f"vid{v}.mp4", f"vid{v}.labels.h5", cat)
            for k in range(per_video):
                img = rng.integers(60, 120, (size, size, 3), dtype=np.uint8)
                mask = np.zeros((size, size), np.uint8)
                theta = rng.uniform(-np.pi, np.pi)
                c = np.array([size / 2, size / 2]) + rng.uniform(-8, 8, 2)
                d = np.array([np.cos(theta), -np.sin(theta)]) * size * 0.3
                p0, p1 = tuple(int(x) for x in c - d), tuple(int(x) for x in c + d)
                cv2.line(img, p0, p1, (230, 230, 230), 3)
                cv2.line(mask, p0, p1, 1, 3)
                bits = np.array([np.sin(theta) > 0, np.cos(theta) < 0, 1, 1], np.uint8)
                w.add_sample(image=img, mask=mask, bits=bits, theta=theta, present=True, video_index=vi, frame=k, category=cat)
    return path


def test_split_folds_partition_videos_and_balance_categories():
    cats = list("AABBCCDDAB")
    folds = split_folds(cats, 3, rng=np.random.default_rng(1))
    flat = np.concatenate(folds)
    assert sorted(flat.tolist()) == list(range(len(cats)))  # every video exactly once
    for f in folds:
        assert len({cats[i] for i in f}) >= 2
    with pytest.raises(ConfigError):
        split_folds(cats, 1, rng=np.random.default_rng(0))
    with pytest.raises(InputError):
        split_folds(cats[:2], 3, rng=np.random.default_rng(0))


def test_held_out_videos_are_never_trained_on(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5")
    result = train_model(ds, tmp_path / "run", TrainConfig(preset="tiny", epochs=1, batch_size=4, max_steps=1, test_videos=("vid1.mp4",)))
    assert result.test_videos == ["vid1.mp4"]
    assert "vid1.mp4" not in result.train_videos
    card = read_model_card(tmp_path / "run")
    assert card.card["data"]["samples_test"] == 6 and card.card["data"]["samples_train"] == 18
    assert card.card["metrics"] == {}  # no evaluator given: the network does not import the metrics


def test_the_card_records_the_held_out_metrics_of_the_evaluator_given(tmp_path):
    from magsuture.metrics.segmentation import held_out_summary

    ds = _tiny_dataset(tmp_path / "d.h5")
    config = TrainConfig(preset="tiny", epochs=1, batch_size=4, max_steps=1, test_videos=("vid1.mp4",))
    result = train_model(ds, tmp_path / "run", config, evaluate=held_out_summary)
    held_out = read_model_card(tmp_path / "run").card["metrics"]["held_out"]
    assert held_out == result.metrics
    assert set(held_out["per_category"]) == {"B"}  # vid1 is the B video; only held-out frames are scored
    assert held_out["overall"]["n_frames"] == 6 and 0.0 <= held_out["overall"]["iou"] <= 1.0


def test_training_lowers_the_loss_and_checkpoint_resumes(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=4)
    cfg = TrainConfig(preset="tiny", epochs=30, batch_size=4, lr=1e-3, max_steps=2, seed=3,
                      augment=TrainConfig().augment.__class__(rotate_probability=0.0, color_probability=0.0))
    with DatasetReader(ds) as reader:
        idx = np.arange(len(reader))
        truth = np.stack([reader.sample(int(i))["mask"] for i in idx]).astype(np.float32)

        def loss_of(model):
            m, _ = predict_dataset(model, reader, idx)
            m = m.astype(np.float32)
            return 1 - (2 * (m * truth).sum() + 1) / (m.sum() + truth.sum() + 1)

        first = train_model(ds, tmp_path / "run", cfg)
        assert first.steps == 2
        before = loss_of(load_model(tmp_path / "run"))
        # Resume the same run for more steps: it continues from step 2, not from scratch.
        more = train_model(ds, tmp_path / "run", TrainConfig(**{**cfg.__dict__, "max_steps": 40}), resume=True)
        assert more.steps == 40
        after = loss_of(load_model(tmp_path / "run"))
    assert after < before - 0.05


def test_a_resumed_run_takes_its_own_learning_rate_and_loss(tmp_path):
    # Training by stages: the second stage may lower the lr and add the mask BCE term.
    import torch

    from magsuture.nn.losses import LossConfig

    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=2)
    cfg = TrainConfig(preset="tiny", epochs=5, batch_size=2, lr=1e-3, max_steps=1, optimizer="adam")
    train_model(ds, tmp_path / "run", cfg)
    stage2 = TrainConfig(**{**cfg.__dict__, "max_steps": 2, "lr": 2e-4, "loss": LossConfig(mask_bce_weight=1.0)})
    assert train_model(ds, tmp_path / "run", stage2, resume=True).steps == 2
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert [g["lr"] for g in ckpt["optimizer"]["param_groups"]] == [2e-4]
    assert ckpt["config"]["loss"]["mask_bce_weight"] == 1.0


def test_init_from_starts_at_another_models_weights(tmp_path):
    # Fine-tuning: run 2 starts where model 1 ended (a vanishing lr keeps it there), not at a fresh init.
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=2)
    base = TrainConfig(preset="tiny", epochs=1, batch_size=2, lr=1e-2, max_steps=2, optimizer="adam", seed=1)
    train_model(ds, tmp_path / "first", base)
    still = TrainConfig(**{**base.__dict__, "lr": 1e-30, "max_steps": 1, "seed": 2})
    train_model(ds, tmp_path / "tuned", TrainConfig(**{**still.__dict__, "init_from": str(tmp_path / "first")}))
    train_model(ds, tmp_path / "fresh", still)
    first, tuned, fresh = (dict(load_model(tmp_path / n).named_parameters()) for n in ("first", "tuned", "fresh"))
    for name, p in first.items():
        torch.testing.assert_close(tuned[name], p, rtol=0, atol=1e-3)  # weights.pt may hold float16
    assert any((fresh[n] - p).abs().max() > 1e-2 for n, p in first.items())


def test_fine_tuning_keeps_the_encoder_and_the_bits_and_moves_the_decoder(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=2)
    base = TrainConfig(preset="tiny", epochs=1, batch_size=2, lr=1e-2, max_steps=2, optimizer="adam", seed=1)
    train_model(ds, tmp_path / "first", base)
    tune = TrainConfig(**{**base.__dict__, "max_steps": 3, "seed": 5, "init_from": str(tmp_path / "first")})
    train_model(ds, tmp_path / "tuned", tune)
    train_model(ds, tmp_path / "all", TrainConfig(**{**tune.__dict__, "fine_tune": "all"}))
    first, tuned, every = (load_model(tmp_path / n).eval() for n in ("first", "tuned", "all"))
    moved = lambda a, b, part: max(float((p - dict(b.named_parameters())[n]).detach().abs().max())  # noqa: E731
                                   for n, p in a.named_parameters() if n.startswith(part))
    assert moved(first, tuned, "encoder.") == 0.0 and moved(first, tuned, "classification_head.") == 0.0
    assert moved(first, tuned, "decoder.") > 1e-4
    assert moved(first, every, "encoder.") > 1e-4
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(tuned(x)[1], first(x)[1])  # the same direction and visibility bits
        for name, buf in first.encoder.named_buffers():  # batch-norm statistics included
            torch.testing.assert_close(dict(tuned.encoder.named_buffers())[name], buf)


def test_fine_tune_choice_is_validated():
    with pytest.raises(ConfigError, match="fine_tune must be one of decoder, all"):
        TrainConfig(fine_tune="head")


def test_init_from_a_different_network_is_refused(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    train_model(ds, tmp_path / "tiny", TrainConfig(preset="tiny", max_steps=1, batch_size=2))
    with pytest.raises(InputError, match="init-from"):
        train_model(ds, tmp_path / "other", TrainConfig(preset="tiny", encoder_width=0.5, max_steps=1, init_from=str(tmp_path / "tiny")))


def test_resume_without_checkpoint_is_refused(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    with pytest.raises(InputError, match="no checkpoint"):
        train_model(ds, tmp_path / "run", TrainConfig(preset="tiny", max_steps=1), resume=True)


def test_unknown_config_key_is_refused():
    with pytest.raises(ConfigError, match="unknown key"):
        TrainConfig.from_dict({"epochz": 3})


def test_config_values_are_checked_against_their_fields():
    import yaml

    # PyYAML reads 1e-3 as a string: a number written so is still a number.
    cfg = TrainConfig.from_dict(yaml.safe_load("lr: 1e-3\nmax_steps: 200.0\nthreads: null\naugment: {hue_shift_deg: '5'}"))
    assert cfg.lr == 1e-3 and cfg.max_steps == 200 and isinstance(cfg.max_steps, int) and cfg.threads is None
    assert cfg.augment.hue_shift_deg == 5.0
    for bad, field in [({"max_steps": "abc"}, "max_steps must be an integer"), ({"threads": "many"}, "threads must be an integer"),
                       ({"max_steps": 2.5}, "max_steps must be an integer"), ({"amp": "sometimes"}, "amp must be true or false"),
                       ({"epochs": True}, "epochs must be an integer"), ({"optimizer": 3}, "optimizer must be a string"),
                       ({"loss": {"dice_weight": "heavy"}}, r"\(loss\): dice_weight must be a number"),
                       ({"augment": {"rotate_probability": []}}, r"\(augment\): rotate_probability must be a number")]:
        with pytest.raises(ConfigError, match=field):
            TrainConfig.from_dict(bad, source="run.yaml")


@pytest.mark.slow
def test_distributed_data_parallel_under_torchrun(tmp_path):
    """Two CPU processes (gloo) train one model with DDP and rank 0 writes it."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists():
        pytest.skip("torchrun not installed beside this python")
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=4)
    msx = shutil.which("msx") or str(Path(sys.executable).with_name("msx"))
    out = subprocess.run([str(torchrun), "--nproc_per_node", "2", "--master_port", "29561", msx, "train", str(ds), "--out", str(tmp_path / "m"),
                          "--preset", "tiny", "--max-steps", "2", "--threads", "1"], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("trained 2 steps") == 1
    assert load_model(tmp_path / "m") is not None


def test_optimizer_choice_is_validated():
    assert TrainConfig(optimizer="adam").optimizer == "adam"
    with pytest.raises(ConfigError, match="optimizer"):
        TrainConfig(optimizer="sgd")


# -- issue #29: options, the shipped model's defaults, what a failure leaves, --amp -----------

def _msx(*args, env=None, timeout=180):
    import os
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "magsuture_cli.main", *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1", **(env or {})})


@pytest.mark.parametrize("option, value", [("--lr", "nan"), ("--lr", "0"), ("--epochs", "0"), ("--batch-size", "-1"), ("--max-steps", "0"),
                                           ("--threads", "0"), ("--fold", "-1"), ("--folds", "-2"), ("--seed", "-1"),
                                           ("--mask-bce-weight", "nan"), ("--preset", "huge")])
def test_cli_refuses_bad_numbers_by_option(tmp_path, capsys, option, value):
    from magsuture_cli.main import main

    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    assert main(["train", str(ds), "--out", str(tmp_path / "run"), option, value]) == 2
    err = capsys.readouterr().err
    assert f"Invalid value for '{option}'" in err and "internal error" not in err
    assert not (tmp_path / "run").exists()


def test_init_from_takes_the_models_network_and_accepts_a_name(tmp_path, monkeypatch):
    from magsuture.nn.train import resolve_network

    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=2)
    train_model(ds, tmp_path / "models" / "mine", TrainConfig(preset="tiny", max_steps=1, batch_size=2))
    monkeypatch.setenv("MSX_MODELS", str(tmp_path / "models"))
    # No preset: the model's, from its card; a name under MSX_MODELS works like --model's.
    result = train_model(ds, tmp_path / "tuned", TrainConfig(init_from="mine", max_steps=1, batch_size=2))
    assert result.steps == 1
    assert read_model_card(tmp_path / "tuned").card["training"]["preset"] == "tiny"
    # A resumed run keeps its own network without --preset.
    assert train_model(ds, tmp_path / "tuned", TrainConfig(max_steps=2, batch_size=2), resume=True).steps == 2
    monkeypatch.delenv("MSX_MODELS")
    shipped = resolve_network(TrainConfig(init_from="msx-fast-sim"), tmp_path / "x")
    assert shipped.preset == "fast" and shipped.net_config(256) == read_model_card(shipped.init_from).config
    assert resolve_network(TrainConfig(), tmp_path / "x").preset == "paper"
    with pytest.raises(InputError, match="--init-from nosuchmodel: no such model"):
        resolve_network(TrainConfig(init_from="nosuchmodel"), tmp_path / "x")


def test_init_from_the_shipped_model_names_the_size_to_build(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2, size=64)
    out = _msx("train", str(ds), "--out", str(tmp_path / "run"), "--init-from", "msx-fast-sim", "--max-steps", "1")
    assert out.returncode == 1, out.stderr
    errors = [line for line in out.stderr.splitlines() if line.startswith("msx: ")]
    assert len(errors) == 1 and "holds 64 px samples" in errors[0] and "msx build-masks --size 256" in errors[0], out.stderr
    assert not (tmp_path / "run").exists()


def test_a_refused_run_leaves_no_out_folder(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=2, per_video=2)
    with pytest.raises(InputError, match="test-videos"):
        train_model(ds, tmp_path / "run", TrainConfig(preset="tiny", max_steps=1, test_videos=("nope.mp4",)))
    train_model(ds, tmp_path / "tiny", TrainConfig(preset="tiny", max_steps=1, batch_size=2))
    with pytest.raises(InputError, match="init-from.*encoder_width"):
        train_model(ds, tmp_path / "run", TrainConfig(preset="tiny", encoder_width=0.5, max_steps=1, init_from=str(tmp_path / "tiny")))
    assert not (tmp_path / "run").exists()


def test_out_that_is_the_init_from_model_is_refused(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    train_model(ds, tmp_path / "m", TrainConfig(preset="tiny", max_steps=1, batch_size=2))
    before = (tmp_path / "m" / "weights.pt").read_bytes()
    out = _msx("train", str(ds), "--out", str(tmp_path / "m"), "--init-from", str(tmp_path / "m"), "--max-steps", "1")
    assert out.returncode == 1 and "--out" in out.stderr and "is also an input" in out.stderr, out.stderr
    assert (tmp_path / "m" / "weights.pt").read_bytes() == before


def test_out_holding_another_kind_or_unwritable_is_refused(tmp_path):
    """Found by a hostile pass: train wrote its model over a folder whose model.yaml was a path file."""
    from magsuture.formats.common import write_yaml

    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    (tmp_path / "fw").mkdir()
    write_yaml(tmp_path / "fw" / "model.yaml", "path", 1, {"speed_mm_s": 1.0})
    out = _msx("train", str(ds), "--out", str(tmp_path / "fw"), "--preset", "tiny", "--max-steps", "1")
    assert out.returncode == 1 and "holds a 'path' file" in out.stderr, out.stderr
    assert "msx_format: path" in (tmp_path / "fw" / "model.yaml").read_text()
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    out = _msx("train", str(ds), "--out", str(blocker / "m"), "--preset", "tiny", "--max-steps", "1")
    assert out.returncode == 1 and out.stderr.startswith("msx: error: --out"), out.stderr


def test_amp_on_a_cpu_without_native_bf16_trains_in_fp32_with_a_notice(tmp_path, monkeypatch, caplog):
    import magsuture.nn.train as train_module

    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    cfg = TrainConfig(preset="tiny", max_steps=1, batch_size=2, amp=True, device="cpu")
    monkeypatch.setattr(train_module, "has_native_bf16", lambda: False)
    with caplog.at_level("WARNING", logger="magsuture.nn.train"):
        train_model(ds, tmp_path / "fp32", cfg)
    notices = [r.getMessage() for r in caplog.records if "bf16" in r.getMessage()]
    assert len(notices) == 1 and "fp32" in notices[0]
    assert read_model_card(tmp_path / "fp32").card["training"]["amp"] is False
    caplog.clear()
    monkeypatch.setattr(train_module, "has_native_bf16", lambda: True)
    with caplog.at_level("WARNING", logger="magsuture.nn.train"):
        train_model(ds, tmp_path / "bf16", cfg)
    assert not [r for r in caplog.records if "bf16" in r.getMessage()]
    assert read_model_card(tmp_path / "bf16").card["training"]["amp"] is True


def test_native_bf16_is_read_from_the_cpu_flags(tmp_path):
    from magsuture.nn.cpu import cpu_flags, has_native_bf16, native_bf16_flags

    assert not has_native_bf16(frozenset({"avx2", "fma"}))
    assert native_bf16_flags(frozenset({"avx2", "amx_bf16", "avx512_bf16"})) == ("amx_bf16", "avx512_bf16")
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 fma\n")
    assert cpu_flags(str(info)) == frozenset({"fpu", "sse2", "avx2", "fma"})
    assert cpu_flags(str(tmp_path / "none")) == frozenset()
    out = _msx("system")
    assert out.returncode == 0 and any(line.startswith("cpu bf16") for line in out.stdout.splitlines()), out.stdout


def test_progress_lines_when_stderr_is_no_terminal(tmp_path):
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=4)
    out = _msx("train", str(ds), "--out", str(tmp_path / "run"), "--preset", "tiny", "--max-steps", "3", "--batch-size", "2",
               "--threads", "1", env={"MSX_PROGRESS_S": "0"})
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.startswith("train: ")]
    assert any(line.startswith("train: 3/3 steps") for line in lines), out.stderr
    assert all(k in lines[-1] for k in ("steps/s", "ETA", "loss")), lines[-1]


def test_resume_from_a_cut_checkpoint_is_one_line(tmp_path):
    """Found by a hostile pass: a truncated checkpoint.pt gave an internal error on --resume."""
    ds = _tiny_dataset(tmp_path / "d.h5", n_videos=1, per_video=2)
    train_model(ds, tmp_path / "m", TrainConfig(preset="tiny", max_steps=1, batch_size=2))
    ckpt = tmp_path / "m" / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    out = _msx("train", str(ds), "--out", str(tmp_path / "m"), "--preset", "tiny", "--max-steps", "2", "--resume")
    assert out.returncode == 1 and "checkpoint.pt: truncated or corrupt checkpoint" in out.stderr, out.stderr
    assert "internal error" not in out.stderr
