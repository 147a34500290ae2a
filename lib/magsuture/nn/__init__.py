"""The needle network (paper Sec. III-A): model, training pieces, storage and fast inference.

The only part of msx that imports torch. Modules:

* :mod:`~magsuture.nn.encoder`, :mod:`~magsuture.nn.decoder`, :mod:`~magsuture.nn.heads`,
  :mod:`~magsuture.nn.model`: the network, laid out as ``segmentation_models_pytorch``'s.
* :mod:`~magsuture.nn.io`: model directories (weights + ``model.yaml`` card), smp import.
* :mod:`~magsuture.nn.losses`, :mod:`~magsuture.nn.augment`: what training needs.
* :mod:`~magsuture.nn.export`: ONNX export and the inference runners.
"""

from __future__ import annotations

from magsuture.nn.augment import AugmentConfig, augment_sample, normalize, normalize_array, rotate_sample
from magsuture.nn.encoder import MobileNetV2Encoder, load_encoder_weights
from magsuture.nn.export import OnnxRunner, TorchRunner, export_onnx, make_runner
from magsuture.nn.io import ModelCard, import_smp_checkpoint, load_model, read_model_card, save_model
from magsuture.nn.losses import LossConfig, needle_loss
from magsuture.nn.model import IMAGENET_MEAN, IMAGENET_STD, PRESETS, NeedleNet, NetConfig, count_parameters, preset

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "PRESETS",
    "AugmentConfig",
    "LossConfig",
    "MobileNetV2Encoder",
    "ModelCard",
    "NeedleNet",
    "NetConfig",
    "OnnxRunner",
    "TorchRunner",
    "augment_sample",
    "count_parameters",
    "export_onnx",
    "import_smp_checkpoint",
    "load_encoder_weights",
    "load_model",
    "make_runner",
    "needle_loss",
    "normalize",
    "normalize_array",
    "preset",
    "read_model_card",
    "rotate_sample",
    "save_model",
]
