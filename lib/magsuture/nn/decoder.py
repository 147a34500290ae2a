"""smp's U-Net decoder: five up-sampling blocks fed by the encoder's skips.

With encoder channels ``(3, c1, c2, c3, c4, c5)`` (stage 0 is the input and is not used) and
``decoder_channels = (d0, d1, d2, d3, d4)``, block ``i`` takes the previous output (``c5`` for
block 0), up-samples it x2 (nearest), concatenates the skip of the same resolution
(``c4, c3, c2, c1``, none for block 4), then applies two conv3x3-BN-ReLU to ``d_i`` channels.
The output is ``(N, d4, H, W)`` at the input resolution. The center is an identity (smp's
``center=False``), so it holds no parameters.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["Conv2dReLU", "DecoderBlock", "UnetDecoder"]


class Conv2dReLU(nn.Sequential):
    """conv3x3 (no bias, batch norm follows), batch norm, ReLU; smp's ``Conv2dReLU``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )


class DecoderBlock(nn.Module):
    """Nearest x2 up-sampling, concatenation of the skip, two conv3x3-BN-ReLU.

    Parameters
    ----------
    in_channels : int
        Channels of the coarser input.
    skip_channels : int
        Channels of the skip feature map (0: none).
    out_channels : int
    """

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv1 = Conv2dReLU(in_channels + skip_channels, out_channels)
        self.conv2 = Conv2dReLU(out_channels, out_channels)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        # smp interpolates to the skip's size; for inputs that are multiples of 32 (which the
        # model enforces) that is exactly x2, and a constant factor exports to ONNX cleanly.
        x = F.interpolate(x, scale_factor=2.0, mode="nearest")
        if skip is not None:
            x = torch.cat([x, skip], dim=1)
        return self.conv2(self.conv1(x))


class UnetDecoder(nn.Module):
    """The U-Net decoder of ``segmentation_models_pytorch`` (``center=False``, batch norm, no attention).

    Parameters
    ----------
    encoder_channels : sequence of int
        The encoder's six output channels, input first.
    decoder_channels : sequence of int
        Output channels of the five blocks; smp's default (256, 128, 64, 32, 16).
    """

    def __init__(self, encoder_channels: Sequence[int], decoder_channels: Sequence[int] = (256, 128, 64, 32, 16)) -> None:
        super().__init__()
        encoder_channels = tuple(int(c) for c in encoder_channels)
        decoder_channels = tuple(int(c) for c in decoder_channels)
        if len(encoder_channels) != 6:
            raise ValueError(f"encoder_channels must list 6 stages (input first), got {encoder_channels}")
        if len(decoder_channels) != 5 or min(decoder_channels) < 1:
            raise ValueError(f"decoder_channels must be 5 positive channel counts, got {decoder_channels}")
        reversed_channels = encoder_channels[1:][::-1]
        in_channels = (reversed_channels[0], *decoder_channels[:-1])
        skip_channels = (*reversed_channels[1:], 0)
        self.center = nn.Identity()
        self.blocks = nn.ModuleList(
            DecoderBlock(i, s, o) for i, s, o in zip(in_channels, skip_channels, decoder_channels)
        )
        self.out_channels = decoder_channels[-1]
        self._init_weights()

    def _init_weights(self) -> None:
        # smp's initialize_decoder
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_uniform_(m.weight, mode="fan_in", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        """Decode the encoder's six feature maps into ``(N, decoder_channels[-1], H, W)``."""
        skips = list(features[1:])[::-1]  # coarsest first; the input (stage 0) is not a skip
        x = self.center(skips[0])
        for i, block in enumerate(self.blocks):
            x = block(x, skips[i + 1] if i + 1 < len(skips) else None)
        return x
