"""Model directories: round trips, refusals, and importing smp checkpoints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
import yaml

from magsuture.errors import ConfigError, FormatError, InputError
from magsuture.nn.io import (
    MODEL_FILE,
    WEIGHTS_FILE,
    import_smp_checkpoint,
    load_model,
    read_model_card,
    save_model,
)
from magsuture.nn.model import NeedleNet, NetConfig, preset

torch.set_num_threads(1)


def _model(config: NetConfig, seed: int = 0) -> NeedleNet:
    torch.manual_seed(seed)
    model = NeedleNet(config)
    # Non-trivial batch-norm statistics, as a trained model has.
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
    return model.eval()


def _outputs(model: torch.nn.Module, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        return model(x)


@dataclass(frozen=True)
class _TrainingConfig:
    learning_rate: float = 1e-4
    optimizer: str = "rmsprop"
    epochs: int = 20


CARD = {
    "name": "needle-tiny",
    "training": _TrainingConfig(),
    "metrics": {"iou": np.float32(0.5), "rms_mm": 2.16},
    "data": {"dataset": "datasets/sim.h5", "frames": 100},
}


def test_round_trip_gives_identical_outputs(tmp_path):
    model = _model(preset("tiny"))
    directory = save_model(model, tmp_path / "m", card=CARD)
    loaded = load_model(directory)
    assert not loaded.training
    assert loaded.config == model.config
    for a, b in zip(_outputs(model), _outputs(loaded)):
        assert torch.equal(a, b)
    doc = yaml.safe_load((directory / MODEL_FILE).read_text())
    assert doc["msx_format"] == "model" and doc["msx_version"] == 1
    assert doc["msx_software_version"]
    assert doc["input"]["mean"] == [0.485, 0.456, 0.406]
    assert doc["input"]["std"] == [0.229, 0.224, 0.225]
    assert doc["input"]["size_px"] == [64, 64]
    assert doc["config"] == {"encoder_width": 0.25, "decoder_channels": [16, 16, 8, 8, 8], "input_size": 64, "dropout": 0.2}
    assert doc["training"] == {"learning_rate": 1e-4, "optimizer": "rmsprop", "epochs": 20}
    assert doc["metrics"]["iou"] == 0.5
    assert doc["parameters"] == 444_557
    card = read_model_card(directory)
    assert card.input_size == (64, 64) and card.weights_dtype == "float32"
    assert card.card["data"] == CARD["data"]
    assert loaded.model_card == card


def test_paper_model_records_its_smp_equivalent(tmp_path):
    directory = save_model(NeedleNet(), tmp_path / "paper", card={})
    doc = yaml.safe_load((directory / MODEL_FILE).read_text())
    assert "Unet('mobilenet_v2'" in doc["architecture"]["smp_equivalent"]
    assert doc["parameters"] == 6_634_069


def test_fp16_storage_is_small_and_close(tmp_path):
    model = _model(preset("tiny"))
    full = save_model(model, tmp_path / "fp32", card={})
    half = save_model(model, tmp_path / "fp16", card={}, fp16=True)
    size32 = (full / WEIGHTS_FILE).stat().st_size
    size16 = (half / WEIGHTS_FILE).stat().st_size
    assert size16 < 0.6 * size32
    loaded = load_model(half)
    assert read_model_card(half).weights_dtype == "float16"
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    (m32, b32), (m16, b16) = _outputs(model), _outputs(loaded)
    assert not torch.equal(m32, m16)  # it really was rounded
    torch.testing.assert_close(m16, m32, atol=2e-2 * float(m32.abs().max()), rtol=1e-2)
    torch.testing.assert_close(b16, b32, atol=1e-2, rtol=1e-2)


def test_refusals_name_the_file(tmp_path):
    with pytest.raises(InputError, match="nowhere: no such model directory"):
        load_model(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="model.yaml: no such file"):
        load_model(tmp_path / "empty")

    directory = save_model(_model(preset("tiny")), tmp_path / "m", card={})
    with pytest.raises(InputError, match="already holds a model"):
        save_model(_model(preset("tiny")), directory, card={})

    weights = directory / WEIGHTS_FILE
    good = weights.read_bytes()
    weights.write_bytes(good[:-10] + b"0123456789")
    with pytest.raises(FormatError, match="weights.pt: SHA-256 .* does not match"):
        load_model(directory)
    weights.unlink()
    with pytest.raises(InputError, match="weights.pt: no such file"):
        load_model(directory)
    weights.write_bytes(good)
    load_model(directory)

    text = (directory / MODEL_FILE).read_text()
    (directory / MODEL_FILE).write_text(text.replace("msx_version: 1", "msx_version: 2"))
    with pytest.raises(FormatError, match="model.yaml: 'model' format version 2 is not supported"):
        load_model(directory)
    (directory / MODEL_FILE).write_text(text.replace("msx_format: model", "msx_format: poses"))
    with pytest.raises(FormatError, match="holds a 'poses' file; expected a 'model' file"):
        load_model(directory)
    (directory / MODEL_FILE).write_text(text.replace("  input_size: 64", "  input_size: 60"))
    with pytest.raises(FormatError, match="model.yaml: 'config'.*multiple of 32"):
        load_model(directory)
    (directory / MODEL_FILE).write_text(text + "metrix: {}\n")
    with pytest.raises(FormatError, match="unknown key.*metrix"):
        load_model(directory)
    (directory / MODEL_FILE).write_text(text.replace("  decoder_channels: [16, 16, 8, 8, 8]", "  decoder_channels: [16, 16, 8, 8, 16]"))
    with pytest.raises(FormatError, match="weights.pt: does not match the network.*wrong shape"):
        load_model(directory)


def test_card_refusals(tmp_path):
    with pytest.raises(ConfigError, match="unknown key.*metrix"):
        save_model(_model(preset("tiny")), tmp_path / "m", card={"metrix": {}})
    with pytest.raises(ConfigError, match="plain YAML"):
        save_model(_model(preset("tiny")), tmp_path / "m", card={"training": {"optimizer": object()}})
    assert not (tmp_path / "m" / WEIGHTS_FILE).exists()


def test_device_refusal(tmp_path):
    directory = save_model(_model(preset("tiny")), tmp_path / "m", card={})
    with pytest.raises(InputError, match="device 'gpu7'"):
        load_model(directory, device="gpu7")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available"):
            load_model(directory, device="cuda")


def test_import_smp_checkpoint_with_module_prefix(tmp_path):
    model = _model(NetConfig(), seed=4)
    checkpoint = {
        "epoch": 19,
        "state_dict": {f"module.{k}": v for k, v in model.state_dict().items()},
        "optimizer": {"lr": 1e-4},
    }
    path = tmp_path / "lab_smp.pth"
    torch.save(checkpoint, path)
    directory = import_smp_checkpoint(path, tmp_path / "imported", card={"name": "lab"})
    imported = load_model(directory)
    assert imported.config == NetConfig()
    # the same weights loaded strictly into NeedleNet (== smp's forward, test_nn_model) give the same outputs
    for a, b in zip(_outputs(model), _outputs(imported)):
        assert torch.equal(a, b)
    card = read_model_card(directory)
    assert card.card["name"] == "lab"
    assert card.card["source"]["imported_from"].endswith("lab_smp.pth")
    assert len(card.card["source"]["sha256"]) == 64


def test_import_recognises_a_lighter_network_under_model_key(tmp_path):
    config = NetConfig(encoder_width=0.5, decoder_channels=(64, 32, 24, 16, 8))
    model = _model(config, seed=2)
    path = tmp_path / "lightning.ckpt"
    torch.save({"model": {f"model._orig_mod.{k}": v for k, v in model.state_dict().items()}}, path)
    imported = load_model(import_smp_checkpoint(path, tmp_path / "light"))
    assert imported.config.encoder_width == 0.5
    assert imported.config.decoder_channels == (64, 32, 24, 16, 8)
    for a, b in zip(_outputs(model), _outputs(imported)):
        assert torch.equal(a, b)


def test_import_refusals(tmp_path):
    state = _model(preset("tiny")).state_dict()
    no_head = {k: v for k, v in state.items() if not k.startswith("classification_head")}
    path = tmp_path / "no_head.pth"
    torch.save(no_head, path)
    with pytest.raises(FormatError, match="no_head.pth: .*missing: classification_head.3.weight"):
        import_smp_checkpoint(path, tmp_path / "out")
    odd = dict(state)
    odd["encoder.features.0.0.weight"] = torch.zeros(12, 3, 3, 3)
    torch.save(odd, path)
    with pytest.raises(FormatError, match=r"no_head.pth: encoder shapes \(stem \(12, 3, 3, 3\)\) match no MobileNetV2 width"):
        import_smp_checkpoint(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    other = tmp_path / "resnet.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, other)
    with pytest.raises(FormatError, match="resnet.pth: no 'encoder.features.0.0.weight' tensor"):
        import_smp_checkpoint(other, tmp_path / "out")
    nothing = tmp_path / "nothing.pth"
    torch.save({"epoch": 3}, nothing)
    with pytest.raises(FormatError, match="nothing.pth: holds no tensors"):
        import_smp_checkpoint(nothing, tmp_path / "out")


def test_import_of_a_file_that_is_no_checkpoint_names_it(tmp_path):
    """Issue #29: a text file, an HDF5 file or a damaged pickle is one line naming the file, not a KeyError."""
    import pickle
    import subprocess
    import sys

    text = tmp_path / "text.h5"
    text.write_text("hello\n")
    h5 = tmp_path / "data.h5"
    import h5py

    with h5py.File(h5, "w") as f:
        f["x"] = [1, 2]
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(pickle.dumps({"a": 1})[:-3] + b"garbage")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    for path, what in ((text, "is a text file"), (h5, "is an HDF5 file"), (damaged, "cannot be read"), (empty, "is an empty file")):
        with pytest.raises(FormatError, match=f"{path.name}: {what}"):
            import_smp_checkpoint(path, tmp_path / "out")
        out = subprocess.run([sys.executable, "-m", "magsuture_cli.main", "train", "--import-smp", str(path), "--out", str(tmp_path / "out")],
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 1 and out.stderr.startswith(f"msx: error: {path}: "), out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
