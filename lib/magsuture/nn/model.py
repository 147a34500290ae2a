"""NeedleNet: the paper's U-Net with a MobileNetV2 encoder and a four-bit classification head.

The default :class:`NetConfig` is ``segmentation_models_pytorch`` 0.6.0's
``Unet("mobilenet_v2", encoder_weights=None, classes=1, aux_params=dict(classes=4, activation="sigmoid"))``
module for module: the same ``state_dict`` names and shapes (6,634,069 parameters), so a lab's
smp weights load strictly and give the same outputs.

Input: ``(N, 3, H, W)`` float, RGB scaled to [0, 1] then normalised with :data:`IMAGENET_MEAN`
and :data:`IMAGENET_STD` (:func:`magsuture.nn.augment.normalize`); H and W multiples of 32.
Outputs: mask logits ``(N, 1, H, W)`` (sigmoid gives the needle probability) and the bits
``(N, 4)`` in [0, 1], ordered as :data:`magsuture.geometry.BIT_NAMES`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import torch
from torch import nn

# One definition of the input normalisation, shared with the pre-processing (paper Sec. III-B).
from magsuture.normalization import IMAGENET_MEAN, IMAGENET_STD
from magsuture.errors import ConfigError, InputError
from magsuture.geometry import BIT_NAMES
from magsuture.nn.decoder import UnetDecoder
from magsuture.nn.encoder import MobileNetV2Encoder
from magsuture.nn.heads import ClassificationHead, SegmentationHead

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "OUTPUT_STRIDE",
    "NetConfig",
    "PRESETS",
    "preset",
    "NeedleNet",
    "count_parameters",
    "nearest_valid_size",
]

OUTPUT_STRIDE = 32
"""The encoder halves the resolution five times: H and W must be multiples of this."""


@dataclass(frozen=True)
class NetConfig:
    """Constructor arguments of :class:`NeedleNet`; the defaults are the paper's network.

    Parameters
    ----------
    encoder_width : float
        MobileNetV2 ``width_mult`` (1.0: the paper's, and the only width with ImageNet weights).
    decoder_channels : tuple of int
        Output channels of the five decoder blocks, coarsest first.
    input_size : int
        Side of the square network input in pixels (paper: 512); a multiple of 32. The network
        itself accepts any multiple of 32; this is the size it is trained and run at.
    dropout : float
        Dropout before the classification head's linear layer (smp's default 0.2).
    """

    encoder_width: float = 1.0
    decoder_channels: tuple[int, ...] = (256, 128, 64, 32, 16)
    input_size: int = 512
    dropout: float = 0.2

    def __post_init__(self) -> None:
        try:
            width = float(self.encoder_width)
            channels = tuple(int(c) for c in self.decoder_channels)
            size = int(self.input_size)
            dropout = float(self.dropout)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"network config: invalid value ({exc})") from None
        if not (math.isfinite(width) and 0.1 <= width <= 2.0):
            raise ConfigError(f"network config: encoder_width must lie in [0.1, 2.0], got {self.encoder_width}")
        if len(channels) != 5 or min(channels) < 1:
            raise ConfigError(f"network config: decoder_channels must be 5 positive integers, got {self.decoder_channels}")
        if size < OUTPUT_STRIDE or size % OUTPUT_STRIDE:
            raise ConfigError(
                f"network config: input_size must be a positive multiple of {OUTPUT_STRIDE}, got {self.input_size}; "
                f"nearest valid: {nearest_valid_size(max(size, 1))}"
            )
        if not 0.0 <= dropout < 1.0:
            raise ConfigError(f"network config: dropout must lie in [0, 1), got {self.dropout}")
        object.__setattr__(self, "encoder_width", width)
        object.__setattr__(self, "decoder_channels", channels)
        object.__setattr__(self, "input_size", size)
        object.__setattr__(self, "dropout", dropout)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for a YAML file."""
        d = asdict(self)
        d["decoder_channels"] = list(self.decoder_channels)
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, source: str = "network config") -> NetConfig:
        """Build from a mapping (e.g. a model card's ``config``); unknown keys are errors."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"{source}: expected a mapping of network options, found {type(values).__name__}")
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - allowed)
        if unknown:
            raise ConfigError(f"{source}: unknown network option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
        try:
            return cls(**dict(values))
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None


PRESETS: dict[str, NetConfig] = {
    "paper": NetConfig(),
    "fast": NetConfig(encoder_width=0.5, decoder_channels=(64, 32, 24, 16, 8), input_size=256),
    "tiny": NetConfig(encoder_width=0.25, decoder_channels=(16, 16, 8, 8, 8), input_size=64),
}
"""Named configurations (the parameter counts are checked by the tests).

* ``paper``: the paper's network, smp's ``Unet("mobilenet_v2")``: 6,634,069 parameters,
  ~27 GFLOP per 512x512 frame.
* ``fast``: half-width encoder, 4x narrower decoder, 256x256 input (the input size is the real
  latency lever, docs/design.md, "Speed facts"): 1,551,693 parameters (the encoder's 1280-channel last
  layer and the decoder block that reads it hold most of them), ~1.3 GFLOP at 256x256.
* ``tiny``: for tests and smoke runs: 444,557 parameters, ~0.03 GFLOP at 64x64.
"""


def preset(name: str, **overrides: Any) -> NetConfig:
    """A named :data:`PRESETS` configuration, with optional field overrides.

    Examples
    --------
    >>> preset("paper", input_size=256).input_size
    256
    """
    if name not in PRESETS:
        raise ConfigError(f"unknown network preset '{name}'; choose one of {', '.join(PRESETS)}")
    try:
        return replace(PRESETS[name], **overrides)
    except TypeError as exc:
        raise ConfigError(f"network preset '{name}': {exc}") from None


def nearest_valid_size(size: int) -> int:
    """The multiple of 32 closest to ``size`` (ties go up), at least 32."""
    return max(OUTPUT_STRIDE, int(math.floor(size / OUTPUT_STRIDE + 0.5)) * OUTPUT_STRIDE)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (buffers such as batch-norm statistics excluded)."""
    return sum(p.numel() for p in module.parameters())


class NeedleNet(nn.Module):
    """U-Net (MobileNetV2 encoder) that segments the needle and predicts its four bits.

    Parameters
    ----------
    config : NetConfig
        Architecture; the default is the paper's (smp's layout exactly).

    Attributes
    ----------
    encoder : MobileNetV2Encoder
    decoder : UnetDecoder
    segmentation_head : SegmentationHead
    classification_head : ClassificationHead
    config : NetConfig
    bit_names : tuple of str
        Names of the four bits, in output order.
    """

    def __init__(self, config: NetConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else NetConfig()
        self.bit_names = BIT_NAMES
        self.encoder = MobileNetV2Encoder(self.config.encoder_width)
        self.decoder = UnetDecoder(self.encoder.out_channels, self.config.decoder_channels)
        self.segmentation_head = SegmentationHead(self.decoder.out_channels, 1)
        self.classification_head = ClassificationHead(self.encoder.out_channels[-1], len(BIT_NAMES), self.config.dropout)

    def check_input_shape(self, x: torch.Tensor) -> None:
        """Refuse an input that is not (N, 3, H, W) with H, W multiples of 32, naming the size to use."""
        if x.ndim != 4 or x.shape[1] != 3:
            raise InputError(f"network input has shape {tuple(x.shape)}; expected (N, 3, H, W): a batch of normalised RGB images")
        h, w = int(x.shape[2]), int(x.shape[3])
        if h % OUTPUT_STRIDE or w % OUTPUT_STRIDE:
            raise InputError(
                f"network input of {h}x{w} px (HxW): height and width must be multiples of {OUTPUT_STRIDE}; "
                f"the nearest valid size is {nearest_valid_size(h)}x{nearest_valid_size(w)} "
                f"(this model was configured for {self.config.input_size}x{self.config.input_size})"
            )

    def _features(self, x: torch.Tensor) -> list[torch.Tensor]:
        if not (torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling()):
            self.check_input_shape(x)
        return self.encoder(x)

    def forward_logits(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mask logits (N, 1, H, W) and bit logits (N, 4): the pair to train with (stable BCE)."""
        features = self._features(x)
        mask_logits = self.segmentation_head(self.decoder(features))
        bits_logits = self.classification_head.forward_logits(features[-1])
        return mask_logits, bits_logits

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mask logits (N, 1, H, W) and bits (N, 4) in [0, 1]: smp's output contract.

        Parameters
        ----------
        x : torch.Tensor, shape (N, 3, H, W)
            Normalised RGB; H and W multiples of 32.
        """
        mask_logits, bits_logits = self.forward_logits(x)
        return mask_logits, self.classification_head[-1](bits_logits)
