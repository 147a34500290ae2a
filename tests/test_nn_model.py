"""NeedleNet: smp's exact layout, the encoder contract, forward semantics, size checks, weights loading."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from magsuture.errors import ConfigError, FormatError, InputError
from magsuture.nn.encoder import MobileNetV2Encoder, load_encoder_weights, make_divisible
from magsuture.nn.model import PRESETS, NeedleNet, NetConfig, count_parameters, nearest_valid_size, preset

torch.set_num_threads(1)

REFERENCE = Path("/work/shared/reference/smp_unet_mobilenet_v2_state_dict.txt")
BUFFER_SUFFIXES = ("running_mean", "running_var", "num_batches_tracked")


def parse_reference() -> list[tuple[str, tuple[int, ...]]]:
    rows = []
    for line in REFERENCE.read_text().splitlines():
        if line.strip():
            name, shape = line.split("\t")
            rows.append((name, tuple(int(s) for s in shape.strip("()").split(",") if s.strip())))
    return rows


def randomize(model: torch.nn.Module, seed: int) -> dict[str, torch.Tensor]:
    """Random weights AND batch-norm statistics, so that eval-mode BN is not near identity."""
    g = torch.Generator().manual_seed(seed)
    state = {}
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked"):
            state[k] = v.clone()
        elif k.endswith("running_var"):
            state[k] = torch.rand(v.shape, generator=g) * 1.5 + 0.5
        elif k.endswith("running_mean") or (k.endswith("bias")):
            state[k] = torch.randn(v.shape, generator=g) * 0.1
        elif v.ndim == 1:  # BN weight
            state[k] = torch.rand(v.shape, generator=g) + 0.5
        else:
            fan_in = v[0].numel()
            state[k] = torch.randn(v.shape, generator=g) * (2.0 / fan_in) ** 0.5
    model.load_state_dict(state)
    return state


def smp_reference_forward(sd: dict[str, torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """smp 0.6.0 Unet('mobilenet_v2') + aux head in eval mode, written from its source with plain ops.

    Independent of msx's modules: it only reads the state_dict by smp's names.
    """

    def bn(h, p):
        return F.batch_norm(h, sd[p + ".running_mean"], sd[p + ".running_var"], sd[p + ".weight"], sd[p + ".bias"], False, 0.0, 1e-5)

    def conv(h, p, stride=1, groups=1):
        w = sd[p + ".weight"]
        return F.conv2d(h, w, sd.get(p + ".bias"), stride, w.shape[-1] // 2, 1, groups)

    def cbr6(h, p, stride=1, groups=1):
        return F.relu6(bn(conv(h, p + ".0", stride, groups), p + ".1"))

    feats = [x]
    h = cbr6(x, "encoder.features.0", stride=2)
    idx = 1
    for t, _c, n, s in [(1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2), (6, 320, 1, 1)]:
        for i in range(n):
            p = f"encoder.features.{idx}.conv"
            stride = s if i == 0 else 1
            y, j = (cbr6(h, p + ".0"), 1) if t != 1 else (h, 0)
            y = cbr6(y, f"{p}.{j}", stride, groups=y.shape[1])
            y = bn(conv(y, f"{p}.{j + 1}"), f"{p}.{j + 2}")
            h = h + y if stride == 1 and h.shape[1] == y.shape[1] else y
            idx += 1
            if idx in (2, 4, 7, 14):
                feats.append(h)
    feats.append(cbr6(h, "encoder.features.18"))
    skips = feats[1:][::-1]
    y = skips[0]
    for b in range(5):
        y = F.interpolate(y, size=(skips[b + 1].shape[2:] if b + 1 < len(skips) else x.shape[2:]), mode="nearest")
        if b + 1 < len(skips):
            y = torch.cat([y, skips[b + 1]], 1)
        for c in ("conv1", "conv2"):
            y = F.relu(bn(conv(y, f"decoder.blocks.{b}.{c}.0"), f"decoder.blocks.{b}.{c}.1"))
    mask = F.conv2d(y, sd["segmentation_head.0.weight"], sd["segmentation_head.0.bias"], padding=1)
    pooled = feats[-1].mean((2, 3))
    bits = torch.sigmoid(F.linear(pooled, sd["classification_head.3.weight"], sd["classification_head.3.bias"]))
    return mask, bits


def test_state_dict_equals_smp_reference_exactly():
    reference = parse_reference()
    model = NeedleNet()
    ours = [(k, tuple(v.shape)) for k, v in model.state_dict().items()]
    assert len(reference) == 376
    assert ours == reference  # same names, same order, same shapes
    expected_params = sum(torch.Size(s).numel() for k, s in reference if not k.endswith(BUFFER_SUFFIXES))
    assert expected_params == 6_634_069
    assert count_parameters(model) == 6_634_069


def test_encoder_matches_torchvision_mobilenet_v2_size():
    # torchvision's mobilenet_v2() has 3,504,872 parameters, 1280*1000 + 1000 of them in the classifier.
    assert count_parameters(MobileNetV2Encoder(1.0)) == 3_504_872 - 1_281_000
    assert [make_divisible(c * 0.5) for c in (32, 16, 24, 32, 64, 96, 160, 320)] == [16, 8, 16, 16, 32, 48, 80, 160]


@pytest.mark.parametrize("width", [1.0, 0.5, 0.35])
def test_encoder_output_contract(width):
    encoder = MobileNetV2Encoder(width).eval()
    x = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        feats = encoder(x)
    assert len(feats) == 6
    assert feats[0] is x
    assert tuple(f.shape[1] for f in feats) == encoder.out_channels
    for f, stride in zip(feats, encoder.strides):
        assert f.shape[2:] == (64 // stride, 96 // stride)
    if width == 1.0:
        assert encoder.out_channels == (3, 16, 24, 32, 96, 1280)


@pytest.mark.parametrize("name", ["paper", "tiny"])
def test_forward_equals_functional_smp_reference(name):
    model = NeedleNet(PRESETS[name]).eval()
    state = randomize(model, seed=3)
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        mask, bits = model(x)
        ref_mask, ref_bits = smp_reference_forward(state, x)
    assert mask.shape == (2, 1, 64, 64) and bits.shape == (2, 4)
    scale = ref_mask.abs().max()
    assert scale > 0.1  # a non-degenerate comparison
    torch.testing.assert_close(mask, ref_mask, atol=1e-4 * float(scale), rtol=1e-4)
    torch.testing.assert_close(bits, ref_bits, atol=1e-5, rtol=1e-4)


def test_forward_backward_tiny():
    model = NeedleNet(preset("tiny")).train()
    x = torch.randn(2, 3, 64, 64)
    mask, bits = model(x)
    assert mask.shape == (2, 1, 64, 64)
    assert bits.shape == (2, 4)
    assert torch.all((bits >= 0) & (bits <= 1))
    (mask.mean() + bits.mean()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
    assert any(p.grad.abs().sum() > 0 for p in model.classification_head.parameters())


def test_forward_logits_are_pre_sigmoid_bits():
    model = NeedleNet(preset("tiny")).eval()
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        mask, bits = model(x)
        mask_logits, bits_logits = model.forward_logits(x)
    torch.testing.assert_close(mask, mask_logits)
    torch.testing.assert_close(bits, torch.sigmoid(bits_logits))


def test_paper_model_runs_at_64():
    model = NeedleNet().eval()
    with torch.no_grad():
        mask, bits = model(torch.randn(1, 3, 64, 64))
    assert mask.shape == (1, 1, 64, 64) and bits.shape == (1, 4)


@pytest.mark.parametrize(
    ("shape", "nearest"),
    [((1, 3, 500, 500), "512x512"), ((1, 3, 70, 40), "64x32"), ((1, 3, 48, 10), "64x32")],
)
def test_size_check_names_nearest_valid_size(shape, nearest):
    model = NeedleNet(preset("tiny"))
    with pytest.raises(InputError, match=f"{shape[2]}x{shape[3]}.*multiples of 32.*nearest valid size is {nearest}"):
        model(torch.zeros(shape))


def test_channel_check():
    with pytest.raises(InputError, match=r"\(N, 3, H, W\)"):
        NeedleNet(preset("tiny"))(torch.zeros(1, 1, 64, 64))


def test_nearest_valid_size():
    assert [nearest_valid_size(s) for s in (1, 31, 47, 48, 500, 512, 527, 528)] == [32, 32, 32, 64, 512, 512, 512, 544]


def test_preset_parameter_counts():
    counts = {name: count_parameters(NeedleNet(config)) for name, config in PRESETS.items()}
    assert counts == {"paper": 6_634_069, "fast": 1_551_693, "tiny": 444_557}
    assert preset("paper", input_size=256) == NetConfig(input_size=256)
    with pytest.raises(ConfigError, match="unknown network preset 'huge'"):
        preset("huge")


def test_config_validation():
    with pytest.raises(ConfigError, match="multiple of 32.*nearest valid: 512"):
        NetConfig(input_size=500)
    with pytest.raises(ConfigError, match="decoder_channels"):
        NetConfig(decoder_channels=(16, 8))
    with pytest.raises(ConfigError, match="unknown network option.*decoder_chanels"):
        NetConfig.from_dict({"decoder_chanels": [1, 2, 3, 4, 5]})
    config = NetConfig.from_dict({"encoder_width": 0.5, "decoder_channels": [64, 32, 24, 16, 8]})
    assert config.decoder_channels == (64, 32, 24, 16, 8)
    assert NetConfig.from_dict(config.to_dict()) == config


def _torchvision_file(tmp_path: Path, width: float = 1.0, *, drop_counters: bool = False) -> tuple[Path, dict]:
    """A torchvision-format MobileNetV2 state_dict: features.* plus the classifier."""
    source = MobileNetV2Encoder(width)
    randomize(source, seed=5)
    state = {f"features.{k[len('features.'):]}": v for k, v in source.state_dict().items()}
    if drop_counters:
        state = {k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}
    state["classifier.1.weight"] = torch.randn(1000, source.out_channels[-1])
    state["classifier.1.bias"] = torch.randn(1000)
    path = tmp_path / "mobilenet_v2_imagenet.pth"
    torch.save(state, path)
    return path, state


@pytest.mark.parametrize("drop_counters", [False, True])
def test_load_encoder_weights_from_torchvision_file(tmp_path, drop_counters):
    path, state = _torchvision_file(tmp_path, drop_counters=drop_counters)
    model = NeedleNet()
    n = load_encoder_weights(model.encoder, path)
    assert n == len(model.encoder.state_dict())
    for k, v in model.encoder.state_dict().items():
        if k in state:
            assert torch.equal(v, state[k]), k


def test_load_encoder_weights_refusals(tmp_path):
    path, state = _torchvision_file(tmp_path)
    with pytest.raises(FormatError, match=r"wrong shape: features\.0\.0\.weight"):
        load_encoder_weights(MobileNetV2Encoder(0.5), path)
    del state["features.5.conv.1.1.weight"]
    state["features.99.weight"] = torch.zeros(1)
    torch.save(state, path)
    with pytest.raises(FormatError, match=r"1 missing: features\.5\.conv\.1\.1\.weight; 1 unexpected: features\.99\.weight"):
        load_encoder_weights(MobileNetV2Encoder(), path)
    with pytest.raises(InputError, match="no such file"):
        load_encoder_weights(MobileNetV2Encoder(), tmp_path / "absent.pth")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(FormatError, match="garbage.pth: is a text file, not a torch.save file"):
        load_encoder_weights(MobileNetV2Encoder(), garbage)
