"""MobileNetV2 encoder with torchvision's ``features`` layout and smp's five stages.

The module tree and parameter names are those of ``torchvision.models.mobilenet_v2().features``
(``features.N.conv.M...``), so a torchvision ImageNet state_dict loads by name, and the stage
split is that of ``segmentation_models_pytorch``'s ``MobileNetV2Encoder``.

Output contract
---------------
``forward(x)`` with ``x`` of shape (N, 3, H, W), H and W multiples of 32, returns a list of six
feature maps, highest resolution first (``width_mult=1.0``; other widths: :attr:`out_channels`):

=====  ===================  ========  ======  =================
stage  modules              channels  stride  shape at 512x512
=====  ===================  ========  ======  =================
0      identity (the input)  3         1       (N, 3, 512, 512)
1      features[0:2]         16        2       (N, 16, 256, 256)
2      features[2:4]         24        4       (N, 24, 128, 128)
3      features[4:7]         32        8       (N, 32, 64, 64)
4      features[7:14]        96        16      (N, 96, 32, 32)
5      features[14:19]       1280      32      (N, 1280, 16, 16)
=====  ===================  ========  ======  =================

Stage 0 is the input itself (smp keeps it; its U-Net decoder drops it).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import torch
from torch import nn

from magsuture.nn._state import check_against, load_tensor_file, strip_prefix

__all__ = [
    "INVERTED_RESIDUAL_SETTING",
    "STAGE_BOUNDS",
    "make_divisible",
    "ConvBNReLU6",
    "InvertedResidual",
    "MobileNetV2Encoder",
    "load_encoder_weights",
]

log = logging.getLogger(__name__)

INVERTED_RESIDUAL_SETTING: tuple[tuple[int, int, int, int], ...] = (
    # expand ratio t, output channels c, repeats n, first stride s (MobileNetV2, Table 2)
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)
STAGE_BOUNDS: tuple[int, ...] = (0, 2, 4, 7, 14, 19)
"""``features[STAGE_BOUNDS[k-1]:STAGE_BOUNDS[k]]`` is stage k (k = 1..5), as in smp."""
_STEM_CHANNELS = 32
_LAST_CHANNELS = 1280


def make_divisible(value: float, divisor: int = 8) -> int:
    """Round a channel count to a multiple of ``divisor`` as torchvision does.

    Never goes below ``divisor`` nor more than 10 % below ``value``.
    """
    new_value = max(divisor, int(value + divisor / 2) // divisor * divisor)
    if new_value < 0.9 * value:
        new_value += divisor
    return new_value


class ConvBNReLU6(nn.Sequential):
    """Convolution (no bias), batch norm, ReLU6: torchvision's ``Conv2dNormActivation``.

    Children ``0`` (conv), ``1`` (norm), ``2`` (activation), as in torchvision's state_dict.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1, groups: int = 1) -> None:
        padding = (kernel_size - 1) // 2
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, groups=groups, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU6(inplace=True),
        )


class InvertedResidual(nn.Module):
    """MobileNetV2 block: 1x1 expansion, 3x3 depthwise, linear 1x1 projection, residual when shapes allow.

    Parameters
    ----------
    in_channels, out_channels : int
    stride : int
        1 or 2 (2 halves the resolution).
    expand_ratio : int
        Hidden width as a multiple of ``in_channels``; 1 omits the expansion conv.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int, expand_ratio: int) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"stride must be 1 or 2, got {stride}")
        hidden = int(round(in_channels * expand_ratio))
        self.stride = stride
        self.use_residual = stride == 1 and in_channels == out_channels
        layers: list[nn.Module] = []
        if expand_ratio != 1:
            layers.append(ConvBNReLU6(in_channels, hidden, kernel_size=1))
        layers += [
            ConvBNReLU6(hidden, hidden, stride=stride, groups=hidden),
            nn.Conv2d(hidden, out_channels, 1, 1, 0, bias=False),
            nn.BatchNorm2d(out_channels),
        ]
        self.conv = nn.Sequential(*layers)
        self.out_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.use_residual:
            return x + self.conv(x)
        return self.conv(x)


class MobileNetV2Encoder(nn.Module):
    """MobileNetV2 feature extractor returning smp's six feature maps (see the module docstring).

    Parameters
    ----------
    width_mult : float
        Channel multiplier of every layer but the last 1x1 conv (which keeps 1280 channels
        for ``width_mult <= 1``), rounded to multiples of 8 as in torchvision.
        1.0 is the paper's (and ImageNet weights') encoder.

    Attributes
    ----------
    features : torch.nn.Sequential
        The 19 layers, named as in torchvision.
    out_channels : tuple of int
        Channels of the six outputs.
    strides : tuple of int
        Down-sampling factor of the six outputs: (1, 2, 4, 8, 16, 32).
    """

    def __init__(self, width_mult: float = 1.0) -> None:
        super().__init__()
        if not (width_mult > 0):
            raise ValueError(f"width_mult must be positive, got {width_mult}")
        self.width_mult = float(width_mult)
        channels = make_divisible(_STEM_CHANNELS * width_mult)
        last = make_divisible(_LAST_CHANNELS * max(1.0, width_mult))
        layers: list[nn.Module] = [ConvBNReLU6(3, channels, stride=2)]
        for t, c, n, s in INVERTED_RESIDUAL_SETTING:
            out = make_divisible(c * width_mult)
            for i in range(n):
                layers.append(InvertedResidual(channels, out, s if i == 0 else 1, t))
                channels = out
        layers.append(ConvBNReLU6(channels, last, kernel_size=1))
        self.features = nn.Sequential(*layers)
        out_channels = [3]
        for end in STAGE_BOUNDS[1:]:
            block = self.features[end - 1]
            out_channels.append(block.out_channels if isinstance(block, InvertedResidual) else block[0].out_channels)
        self.out_channels: tuple[int, ...] = tuple(out_channels)
        self.strides: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
        self._init_weights()

    def _init_weights(self) -> None:
        # torchvision's MobileNetV2 initialisation, so an untrained msx encoder starts where smp's does.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Six feature maps, shapes as in the module docstring."""
        features = [x]
        for start, end in zip(STAGE_BOUNDS[:-1], STAGE_BOUNDS[1:]):
            for i in range(start, end):
                x = self.features[i](x)
            features.append(x)
        return features


def load_encoder_weights(encoder: MobileNetV2Encoder, path: os.PathLike | str) -> int:
    """Load a torchvision-format MobileNetV2 state_dict (e.g. ImageNet weights) from a local file.

    The file holds ``features.*`` tensors (``classifier.*`` is ignored), as written by
    ``torch.save(torchvision.models.mobilenet_v2(weights=...).state_dict(), path)``; it may be
    nested under ``'state_dict'`` or ``'model'`` and carry a ``'module.'`` prefix.

    Parameters
    ----------
    encoder : MobileNetV2Encoder
        Loaded in place.
    path : path-like
        The ``.pth`` file.

    Returns
    -------
    int
        The number of tensors loaded.

    Raises
    ------
    InputError
        The file does not exist.
    FormatError
        It cannot be read, or its keys or shapes do not match this encoder's.
    """
    path = Path(path)
    raw = load_tensor_file(path, what="a torchvision MobileNetV2 state_dict")
    state = strip_prefix(raw, anchor="features.0.0.weight", path=path)
    state = {k: v for k, v in state.items() if not k.startswith("classifier.")}
    what = f"MobileNetV2 (width_mult={encoder.width_mult}) encoder"
    check_against(encoder.state_dict(), state, path, what=what, optional_suffix="num_batches_tracked")
    own = encoder.state_dict()
    for key in own:
        if key not in state:  # a BN counter absent from older torchvision files
            state[key] = own[key]
    encoder.load_state_dict(state, strict=True)
    log.info("loaded %d encoder tensors from %s", len(state), path)
    return len(state)

