"""The two heads: per-pixel needle logits and the four class bits.

Both follow ``segmentation_models_pytorch`` (``SegmentationHead``, ``ClassificationHead``)
child for child, so their parameter names are ``segmentation_head.0.*`` and
``classification_head.3.*``.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["SegmentationHead", "ClassificationHead"]


def _init_head(module: nn.Module) -> None:
    # smp's initialize_head
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


class SegmentationHead(nn.Sequential):
    """conv3x3 from the decoder's channels to 1 logit per pixel (no activation, no up-sampling).

    Input (N, in_channels, H, W); output (N, out_channels, H, W) logits.
    """

    def __init__(self, in_channels: int = 16, out_channels: int = 1, kernel_size: int = 3) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.Identity(),  # smp's up-sampling slot (factor 1)
            nn.Identity(),  # smp's activation slot (None: logits)
        )
        _init_head(self)


class ClassificationHead(nn.Sequential):
    """Global average pool, flatten, dropout, linear, sigmoid, on the encoder's last feature map.

    Input (N, in_channels, h, w); output (N, classes) probabilities in [0, 1].

    Parameters
    ----------
    in_channels : int
        The encoder's last channels (1280).
    classes : int
        Number of bits (4: ``magsuture.geometry.BIT_NAMES``).
    dropout : float
        Dropout probability before the linear layer (smp's default 0.2); 0 disables it.
    """

    def __init__(self, in_channels: int = 1280, classes: int = 4, dropout: float = 0.2) -> None:
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {dropout}")
        super().__init__(
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Dropout(p=dropout) if dropout else nn.Identity(),
            nn.Linear(in_channels, classes),
            nn.Sigmoid(),
        )
        _init_head(self)

    def forward_logits(self, x: torch.Tensor) -> torch.Tensor:
        """The pre-sigmoid scores, (N, classes): use these with a logits BCE."""
        for module in list(self)[:-1]:
            x = module(x)
        return x
