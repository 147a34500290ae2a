"""ONNX export and the runners: same outputs as torch, the chooser, refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from magsuture.errors import FormatError, InputError
from magsuture.nn.export import OnnxRunner, TorchRunner, export_onnx, make_runner, onnx_metadata
from magsuture.nn.io import read_model_card, save_model
from magsuture.nn.model import NeedleNet, preset

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    torch.manual_seed(0)
    model = NeedleNet(preset("tiny"))
    g = torch.Generator().manual_seed(0)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
    return save_model(model.eval(), tmp_path_factory.mktemp("models") / "tiny", card={"name": "tiny"})


def _batch(n=3, size=64, seed=0):
    return np.random.default_rng(seed).standard_normal((n, 3, size, size)).astype(np.float32)


def _torch_reference(model_dir, batch):
    from magsuture.nn.io import load_model

    model = load_model(model_dir)
    with torch.no_grad():
        mask_logits, bits = model(torch.from_numpy(batch))
    return torch.sigmoid(mask_logits)[:, 0].numpy(), bits.numpy()


def test_onnx_outputs_match_torch(tiny_dir, tmp_path):
    from magsuture.nn.io import load_model

    path = export_onnx(load_model(tiny_dir), tmp_path / "tiny.onnx", metadata={"note": "x"})
    assert onnx_metadata(path) == {"msx_input_size": "64x64", "note": "x"}
    runner = OnnxRunner(path, threads=1)
    assert runner.input_size == (64, 64)
    batch = _batch(3)  # exported with batch 1: the batch axis is dynamic
    mask_prob, bits = runner(batch)
    ref_mask, ref_bits = _torch_reference(tiny_dir, batch)
    assert mask_prob.shape == (3, 64, 64) and mask_prob.dtype == np.float32
    assert bits.shape == (3, 4) and bits.dtype == np.float32
    assert np.all((mask_prob >= 0) & (mask_prob <= 1)) and np.all((bits >= 0) & (bits <= 1))
    np.testing.assert_allclose(mask_prob, ref_mask, atol=1e-4)
    np.testing.assert_allclose(bits, ref_bits, atol=1e-4)
    assert np.ptp(mask_prob) > 1e-3  # not a constant output


def test_torch_runner_options_agree(tiny_dir):
    from magsuture.nn.io import load_model

    batch = _batch(2)
    ref_mask, ref_bits = _torch_reference(tiny_dir, batch)
    plain = TorchRunner(load_model(tiny_dir), threads=1)
    mask, bits = plain(batch)
    np.testing.assert_allclose(mask, ref_mask, atol=1e-6)
    np.testing.assert_allclose(bits, ref_bits, atol=1e-6)
    mask_cl, bits_cl = TorchRunner(load_model(tiny_dir), channels_last=True)(batch)
    np.testing.assert_allclose(mask_cl, ref_mask, atol=1e-5)
    np.testing.assert_allclose(bits_cl, ref_bits, atol=1e-5)
    mask_bf, bits_bf = TorchRunner(load_model(tiny_dir), bf16=True)(batch)
    assert mask_bf.dtype == np.float32
    assert np.abs(mask_bf - ref_mask).mean() < 0.02
    assert np.abs(bits_bf - ref_bits).max() < 0.05


def test_make_runner_picks_onnx_on_cpu_and_caches(tiny_dir, tmp_path):
    cache = tmp_path / "cache"
    runner = make_runner(tiny_dir, threads=1, device="cpu", cache_dir=cache)
    assert runner.backend == "onnx"
    files = list(cache.glob("*.onnx"))
    assert len(files) == 1
    assert onnx_metadata(files[0])["msx_weights_sha256"] == read_model_card(tiny_dir).weights_sha256
    stamp = files[0].stat().st_mtime_ns
    again = make_runner(tiny_dir, backend="onnx", device="cpu", cache_dir=cache)
    assert files[0].stat().st_mtime_ns == stamp  # reused, not exported again
    batch = _batch(2)
    ref_mask, ref_bits = _torch_reference(tiny_dir, batch)
    for r in (runner, again, make_runner(tiny_dir, backend="torch", device="cpu", threads=1)):
        mask, bits = r(batch)
        np.testing.assert_allclose(mask, ref_mask, atol=1e-4)
        np.testing.assert_allclose(bits, ref_bits, atol=1e-4)


def test_make_runner_auto_device(tiny_dir, tmp_path):
    runner = make_runner(tiny_dir, cache_dir=tmp_path)
    assert runner.backend == ("torch" if torch.cuda.is_available() else "onnx")


def test_make_runner_uses_a_matching_shipped_onnx(tiny_dir, tmp_path):
    import shutil

    directory = tmp_path / "shipped"
    shutil.copytree(tiny_dir, directory)
    cache = tmp_path / "cache"
    first = make_runner(directory, backend="onnx", device="cpu", cache_dir=cache)
    shutil.copy(first.path, directory / "model.onnx")
    runner = make_runner(directory, backend="onnx", device="cpu", cache_dir=tmp_path / "unused")
    assert runner.path == directory / "model.onnx"
    assert not (tmp_path / "unused").exists()


def test_a_cached_export_never_stands_in_for_replaced_weights(tiny_dir, tmp_path):
    import shutil

    from magsuture.errors import FormatError

    directory = tmp_path / "model"
    shutil.copytree(tiny_dir, directory)
    cache = tmp_path / "cache"
    make_runner(directory, backend="onnx", device="cpu", cache_dir=cache)
    weights = read_model_card(directory).weights_file
    weights.write_bytes(weights.read_bytes()[:-1] + b"x")  # other weights, the card unchanged
    for backend in ("onnx", "torch"):
        with pytest.raises(FormatError, match="does not match"):
            make_runner(directory, backend=backend, device="cpu", cache_dir=cache)


def test_runner_refusals(tiny_dir, tmp_path):
    runner = make_runner(tiny_dir, backend="onnx", device="cpu", cache_dir=tmp_path)
    with pytest.raises(InputError, match="exported for 64x64"):
        runner(_batch(1, size=96))
    with pytest.raises(InputError, match=r"expected \(N, 3, H, W\)"):
        runner(np.zeros((1, 64, 64, 3), np.float32))
    torch_runner = make_runner(tiny_dir, backend="torch", device="cpu")
    with pytest.raises(InputError, match="nearest valid size is 64x64"):
        torch_runner(np.zeros((1, 3, 70, 60), np.float32))
    with pytest.raises(InputError, match="backend 'tensorrt'"):
        make_runner(tiny_dir, backend="tensorrt")
    with pytest.raises(InputError, match="options of the torch backend"):
        make_runner(tiny_dir, backend="onnx", device="cpu", bf16=True, cache_dir=tmp_path)
    with pytest.raises(InputError, match="no such ONNX file"):
        OnnxRunner(tmp_path / "absent.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(FormatError, match="bad.onnx"):
        OnnxRunner(bad)
