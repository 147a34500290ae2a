"""Model directories: weights plus a ``model.yaml`` card that rebuilds the network alone.

Layout of a model directory (format ``model``, version 1)::

    <dir>/weights.pt    torch.save of the state_dict (float32, or float16 to halve the size;
                        batch-norm counters stay int64); read with weights_only=True
    <dir>/model.yaml    stamped YAML (magsuture.formats.common.write_yaml), keys:
        architecture    name, encoder, encoder_depth, decoder interpolation, smp equivalent
        config          NetConfig fields (encoder_width, decoder_channels, input_size, dropout)
        parameters      number of parameters
        input           size_px [H, W], color RGB, layout NCHW, scale 1/255, mean, std,
                        multiple_of 32
        outputs         mask (logits, (N, 1, H, W)) and bits (names, sigmoid)
        weights         file, dtype, sha256, bytes
        software        torch version that wrote it (the msx version is in the stamp)
        and the card:   name, description, training, metrics, data, reproduce, source,
                        license, authors, notes (whatever the caller gives; see save_model)

:func:`import_smp_checkpoint` turns a lab's ``segmentation_models_pytorch`` checkpoint of the
paper's network into such a directory.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from magsuture.errors import ConfigError, FormatError, InputError
from magsuture.formats.common import atomic_path, read_yaml, require_keys, reject_unknown_keys, write_yaml
from magsuture.geometry import BIT_NAMES
from magsuture.nn._state import check_against, load_tensor_file, sha256_file, strip_prefix
from magsuture.nn.model import IMAGENET_MEAN, IMAGENET_STD, OUTPUT_STRIDE, NeedleNet, NetConfig, count_parameters

__all__ = [
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "MODEL_FILE",
    "WEIGHTS_FILE",
    "CARD_KEYS",
    "ModelCard",
    "save_model",
    "read_model_card",
    "check_weights",
    "load_model",
    "import_smp_checkpoint",
    "resolve_device",
]

log = logging.getLogger(__name__)

MODEL_FORMAT = "model"
MODEL_VERSION = 1
MODEL_FILE = "model.yaml"
WEIGHTS_FILE = "weights.pt"
CARD_KEYS = ("name", "description", "training", "metrics", "data", "reproduce", "source", "license", "authors", "notes")
"""Keys the caller's ``card`` may set (training config, metrics, data provenance, ...)."""
_BUILT_KEYS = ("architecture", "config", "parameters", "input", "outputs", "weights", "software")
_SMP_EQUIVALENT = (
    "segmentation_models_pytorch 0.6.0 Unet('mobilenet_v2', encoder_weights=None, classes=1, "
    "aux_params=dict(classes=4, activation='sigmoid'))"
)
# Standard torchvision widths, tried in turn to recognise an imported checkpoint's encoder.
_KNOWN_WIDTHS = (1.0, 0.75, 0.5, 0.35, 0.25, 1.3, 1.4)


@dataclass(frozen=True)
class ModelCard:
    """What ``model.yaml`` says about a model directory.

    Attributes
    ----------
    path : Path
        The model directory.
    config : NetConfig
    mean, std : tuple of float
        Per-channel RGB normalisation of the [0, 1] input.
    input_size : tuple of int
        ``(H, W)`` the model runs at.
    weights_file : Path
    weights_dtype : str
        'float32' or 'float16' (storage; the model always runs in float32 unless a runner casts).
    weights_sha256 : str
    parameters : int
    card : dict
        The caller-given keys (:data:`CARD_KEYS`) as stored.
    software_version : str
        msx version that wrote the directory.
    """

    path: Path
    config: NetConfig
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    input_size: tuple[int, int]
    weights_file: Path
    weights_dtype: str
    weights_sha256: str
    parameters: int
    card: dict[str, Any] = field(default_factory=dict, compare=False)
    software_version: str = ""


def _card_value(value: Any) -> Any:
    # A frozen training-config dataclass is the natural thing to pass; store its fields.
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {k: _card_value(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, Mapping):
        return {str(k): _card_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_card_value(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def save_model(
    model: NeedleNet,
    directory: os.PathLike | str,
    *,
    card: Mapping[str, Any],
    fp16: bool = False,
    overwrite: bool = False,
) -> Path:
    """Write a model directory: ``weights.pt`` and ``model.yaml``.

    Parameters
    ----------
    model : NeedleNet
        Its current weights are saved (moved to CPU; the model itself is not changed).
    directory : path-like
        Created if needed.
    card : mapping
        Model-card entries, keys among :data:`CARD_KEYS`: e.g. ``name``, ``training`` (the
        training config: a mapping or a dataclass), ``metrics``, ``data`` (provenance),
        ``reproduce`` (the command). Values must be plain YAML data (numpy values are converted).
    fp16 : bool
        Store floating-point tensors as float16 (half the size; outputs move by ~1e-3).
    overwrite : bool
        Replace an existing model in ``directory``; otherwise refuse.

    Returns
    -------
    Path
        The directory.

    Raises
    ------
    ConfigError
        ``card`` has unknown keys.
    InputError
        ``directory`` holds a model and ``overwrite`` is False.
    """
    if not isinstance(model, NeedleNet):
        raise InputError(f"save_model expects a NeedleNet, got {type(model).__name__}")
    if not isinstance(card, Mapping):
        raise ConfigError(f"model card must be a mapping with keys among {', '.join(CARD_KEYS)}; got {type(card).__name__}")
    unknown = sorted(set(card) - set(CARD_KEYS))
    if unknown:
        raise ConfigError(f"model card: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(CARD_KEYS)}")
    entries = {k: _card_value(v) for k, v in card.items()}
    try:
        yaml.safe_dump(entries)
    except yaml.YAMLError as exc:
        raise ConfigError(f"model card: values must be plain YAML data (numbers, strings, lists, mappings): {exc}") from None
    directory = Path(directory)
    if (directory / MODEL_FILE).exists() and not overwrite:
        raise InputError(f"{directory}: already holds a model ({MODEL_FILE}); choose another directory or overwrite")
    directory.mkdir(parents=True, exist_ok=True)

    state = {}
    for key, tensor in model.state_dict().items():
        tensor = tensor.detach().to("cpu").clone()
        if fp16 and tensor.is_floating_point():
            tensor = tensor.half()
        state[key] = tensor
    weights_path = directory / WEIGHTS_FILE
    with atomic_path(weights_path) as tmp:
        torch.save(state, tmp)
    config = model.config
    body: dict[str, Any] = {}
    if "name" in entries:
        body["name"] = entries["name"]
    default = config.encoder_width == 1.0 and config.decoder_channels == NetConfig().decoder_channels
    body.update(
        architecture={
            "name": "unet_mobilenet_v2",
            "encoder": f"mobilenet_v2 (width_mult {config.encoder_width})",
            "encoder_depth": 5,
            "decoder_interpolation": "nearest",
            "decoder_block": "2 x (conv3x3, batch norm, ReLU)",
            "smp_equivalent": _SMP_EQUIVALENT if default else None,
        },
        config=config.to_dict(),
        parameters=count_parameters(model),
        input={
            "size_px": [config.input_size, config.input_size],
            "color": "RGB",
            "layout": "NCHW",
            "scale": "1/255",
            "mean": list(IMAGENET_MEAN),
            "std": list(IMAGENET_STD),
            "multiple_of": OUTPUT_STRIDE,
        },
        outputs={
            "mask": "logits, shape (N, 1, H, W); sigmoid gives the needle probability",
            "bits": {"names": list(BIT_NAMES), "activation": "sigmoid", "shape": "(N, 4)"},
        },
        weights={
            "file": WEIGHTS_FILE,
            "dtype": "float16" if fp16 else "float32",
            "sha256": sha256_file(weights_path),
            "bytes": weights_path.stat().st_size,
        },
        software={"torch": str(torch.__version__)},
    )
    for key in CARD_KEYS:
        if key in entries and key != "name":
            body[key] = entries[key]
    write_yaml(directory / MODEL_FILE, MODEL_FORMAT, MODEL_VERSION, body)
    log.info("saved model (%d parameters) to %s", body["parameters"], directory)
    return directory


def _triple(path: Path, name: str, value: Any) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise FormatError(f"{path}: 'input.{name}' must be 3 numbers (R, G, B), found {value!r}")
    if name == "std" and min(values) <= 0:
        raise FormatError(f"{path}: 'input.std' must be positive, found {value!r}")
    return values  # type: ignore[return-value]


def read_model_card(directory: os.PathLike | str) -> ModelCard:
    """Read and check a model directory's ``model.yaml`` (the weights are not loaded).

    Raises
    ------
    InputError
        The directory or its ``model.yaml`` does not exist.
    FormatError
        ``model.yaml`` is not a version-1 model card or is incomplete.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: no such model directory; expected a directory holding {MODEL_FILE} and {WEIGHTS_FILE}")
    path = directory / MODEL_FILE
    _, body = read_yaml(path, MODEL_FORMAT, (MODEL_VERSION,))
    reject_unknown_keys(path, body, set(_BUILT_KEYS) | set(CARD_KEYS))
    require_keys(path, body, ("config", "input", "weights"))
    try:
        config = NetConfig.from_dict(body["config"], source=f"{path}: 'config'")
    except ConfigError as exc:
        raise FormatError(str(exc)) from None
    inp, weights = body["input"], body["weights"]
    if not isinstance(inp, Mapping) or not isinstance(weights, Mapping):
        raise FormatError(f"{path}: 'input' and 'weights' must be mappings")
    require_keys(path, inp, ("mean", "std"), where="input")
    require_keys(path, weights, ("file", "sha256"), where="weights")
    size = inp.get("size_px", [config.input_size, config.input_size])
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise FormatError(f"{path}: 'input.size_px' must be [H, W], found {size!r}") from None
    dtype = str(weights.get("dtype", "float32"))
    if dtype not in ("float32", "float16"):
        raise FormatError(f"{path}: 'weights.dtype' is '{dtype}'; expected float32 or float16")
    weights_file = directory / str(weights["file"])
    if weights_file.parent.resolve() != directory.resolve():
        raise FormatError(f"{path}: 'weights.file' must name a file inside the model directory, found {weights['file']!r}")
    # read_yaml checked the stamp and dropped it; the writer's msx version is worth keeping.
    with open(path, encoding="utf-8") as f:
        software_version = str(yaml.safe_load(f).get("msx_software_version", ""))
    return ModelCard(
        path=directory,
        config=config,
        mean=_triple(path, "mean", inp["mean"]),
        std=_triple(path, "std", inp["std"]),
        input_size=(h, w),
        weights_file=weights_file,
        weights_dtype=dtype,
        weights_sha256=str(weights["sha256"]),
        parameters=int(body.get("parameters", 0)),
        card={k: body[k] for k in CARD_KEYS if k in body},
        software_version=software_version,
    )


def resolve_device(device: str | torch.device) -> torch.device:
    """'auto' (CUDA when available, else CPU), 'cpu', 'cuda' or 'cuda:N', checked."""
    name = str(device)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError):
        raise InputError(f"device '{name}' is not a torch device; use 'auto', 'cpu' or 'cuda'") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device '{name}': CUDA is not available to this torch ({torch.__version__}); use 'cpu' or 'auto'")
    if dev.type not in ("cpu", "cuda"):
        raise InputError(f"device '{name}' is not supported; use 'auto', 'cpu' or 'cuda'")
    return dev


def check_weights(card: ModelCard) -> Path:
    """The card's weights file, once its SHA-256 is the one the card records.

    Raises
    ------
    InputError
        The file is missing.
    FormatError
        Its digest differs (corrupt, or replaced without saving the model again).
    """
    path = card.weights_file
    if not path.is_file():
        raise InputError(f"{path}: no such file; the model directory's weights are missing")
    digest = sha256_file(path)
    if digest != card.weights_sha256:
        raise FormatError(
            f"{path}: SHA-256 {digest[:12]}... does not match {card.weights_sha256[:12]}... recorded in "
            f"{MODEL_FILE}; the weights are corrupt or were replaced (save the model again)"
        )
    return path


def load_model(directory: os.PathLike | str, device: str | torch.device = "cpu") -> NeedleNet:
    """Rebuild a model from its directory, in eval mode, on ``device``.

    The returned module's ``model_card`` attribute holds its :class:`ModelCard`
    (normalisation, input size, provenance).

    Parameters
    ----------
    directory : path-like
    device : str
        'cpu', 'cuda', 'cuda:N' or 'auto'.

    Raises
    ------
    InputError
        Missing directory or file, or an unusable device.
    FormatError
        Wrong kind or version, corrupt or mismatching weights.
    """
    card = read_model_card(directory)
    dev = resolve_device(device)
    path = check_weights(card)
    state = load_tensor_file(path, what="model weights")
    model = NeedleNet(card.config)
    check_against(model.state_dict(), state, path, what=f"network described by {card.path / MODEL_FILE}")
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()}, strict=True)
    model.model_card = card
    return model.to(dev).eval()


def _infer_config(state: Mapping[str, torch.Tensor], path: Path, input_size: int, dropout: float) -> NetConfig:
    """Recognise the encoder width and decoder channels of a checkpoint from its shapes."""
    try:
        decoder = tuple(int(state[f"decoder.blocks.{i}.conv1.0.weight"].shape[0]) for i in range(5))
    except KeyError:
        raise FormatError(f"{path}: no 'decoder.blocks.0..4' tensors; not a Unet('mobilenet_v2') checkpoint") from None
    for width in _KNOWN_WIDTHS:
        config = NetConfig(encoder_width=width, decoder_channels=decoder, input_size=input_size, dropout=dropout)
        expected = NeedleNet(config).encoder.state_dict()
        if all(f"encoder.{k}" in state and state[f"encoder.{k}"].shape == v.shape for k, v in expected.items()):
            return config
    stem = tuple(state["encoder.features.0.0.weight"].shape)
    raise FormatError(
        f"{path}: encoder shapes (stem {stem}) match no MobileNetV2 width among {', '.join(map(str, _KNOWN_WIDTHS))}; "
        "pass config= to say which network it is"
    )


def import_smp_checkpoint(
    checkpoint: os.PathLike | str,
    directory: os.PathLike | str,
    *,
    card: Mapping[str, Any] | None = None,
    config: NetConfig | None = None,
    fp16: bool = False,
    overwrite: bool = False,
    allow_pickle: bool = False,
) -> Path:
    """Convert a lab's smp ``Unet("mobilenet_v2")`` checkpoint into an msx model directory.

    The checkpoint is a ``state_dict`` saved with ``torch.save``, possibly nested under
    ``'state_dict'`` (Lightning) or ``'model'``, possibly with a ``'module.'`` (DataParallel),
    ``'model.'`` or ``'_orig_mod.'`` prefix. It must have the classification head
    (``aux_params=dict(classes=4, ...)``). Because NeedleNet mirrors smp module for module,
    the weights load strictly and the outputs equal smp's.

    Parameters
    ----------
    checkpoint : path-like
    directory : path-like
        The model directory to write.
    card : mapping, optional
        Model-card entries (:data:`CARD_KEYS`); ``source`` is filled with the checkpoint's path
        and SHA-256 when not given.
    config : NetConfig, optional
        The architecture; by default recognised from the tensor shapes (input size 512,
        dropout 0.2).
    fp16, overwrite : bool
        As in :func:`save_model`.
    allow_pickle : bool
        Unpickle arbitrary objects (needed for some full training checkpoints). Only for files
        you trust: unpickling can run code.

    Returns
    -------
    Path
        The model directory.
    """
    path = Path(checkpoint)
    raw = load_tensor_file(path, what="a segmentation_models_pytorch Unet checkpoint", allow_pickle=allow_pickle)
    state = strip_prefix(raw, anchor="encoder.features.0.0.weight", path=path)
    if config is None:
        config = _infer_config(state, path, NetConfig().input_size, NetConfig().dropout)
    model = NeedleNet(config)
    check_against(model.state_dict(), state, path, what=f"Unet('mobilenet_v2') with config {config.to_dict()}")
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()}, strict=True)
    entries = dict(card or {})
    entries.setdefault(
        "source",
        {"imported_from": str(path.resolve()), "sha256": sha256_file(path), "format": _SMP_EQUIVALENT + " state_dict"},
    )
    return save_model(model, directory, card=entries, fp16=fp16, overwrite=overwrite)
