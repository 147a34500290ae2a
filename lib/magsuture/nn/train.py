"""Training the needle network the paper's way (Sec. III-A, V-A, V-B), resumable.

Dice loss on the mask plus BCE on the four bits (equal weights), RMSprop at
1e-4, 20 epochs of batch 4, random rotations and hue/saturation/lightness
jitter, ImageNet normalisation. Cross-validation leaves whole VIDEOS out, so
no frame of a test video is ever trained on.

A run directory holds ``checkpoint.pt`` (model, optimiser, epoch, step, random
states: everything ``resume`` needs), ``train_config.yaml`` (the resolved
configuration) and, at the end, the model directory files (``weights.pt``,
``model.yaml`` with the held-out metrics in the card).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from magsuture.errors import ConfigError, FormatError, InputError
from magsuture.formats.common import atomic_path, read_yaml, reject_unknown_keys, typed_options, write_yaml
from magsuture.formats.dataset import DatasetReader
from magsuture.nn.augment import AugmentConfig, augment_sample, normalize_array
from magsuture.nn.io import load_model, resolve_device, save_model
from magsuture.nn.losses import LossConfig, needle_loss
from magsuture.nn.cpu import has_native_bf16
from magsuture.nn.model import PRESETS, NeedleNet, NetConfig, count_parameters, preset

__all__ = [
    "TrainConfig",
    "read_train_config",
    "resolve_network",
    "split_folds",
    "TrainResult",
    "train_model",
    "predict_dataset",
]

log = logging.getLogger(__name__)
CONFIG_KIND = "train_config"
_RUN_RECORD_KEYS = ("dataset", "net", "train_videos")
FINE_TUNE_CHOICES = ("decoder", "all")
CHECKPOINT = "checkpoint.pt"


@dataclass(frozen=True)
class TrainConfig:
    """Every training option; the defaults are the paper's.

    Attributes
    ----------
    preset : str or None
        Network configuration (:data:`magsuture.nn.model.PRESETS`), e.g. ``paper`` or ``fast``.
        None takes the network of ``init_from``'s model (its card), else of the resumed run, else ``paper``.
    encoder_width, decoder_channels : optional
        Override the preset's.
    epochs, batch_size, lr : int, int, float
        Paper: 20, 4, 1e-4 with RMSprop.
    optimizer : {"rmsprop", "adam"}
        The paper's RMSprop, or Adam (converges in far fewer steps from a random start,
        which is what a CPU-sized training run needs).
    max_steps : int or None
        Stop after this many optimiser steps (for a time-boxed run).
    folds : int
        K of leave-k-out by video; 0 or 1 trains on everything given.
    fold : int
        Which fold is the test set (0 .. folds-1).
    test_videos : tuple of str
        Explicit held-out video names (overrides ``folds``).
    seed : int
    threads : int or None
        CPU threads for torch (None: torch's default).
    device : str
        ``auto`` (CUDA when present), ``cpu``, ``cuda``, ``cuda:1``...
    amp : bool
        Mixed precision: fp16 autocast on CUDA, bf16 on a CPU with native bf16 (AMX or
        AVX512-BF16; elsewhere bf16 is emulated, many times slower, so training stays fp32).
    encoder_weights : str or None
        A local torchvision-format ImageNet MobileNetV2 state_dict for the encoder.
    init_from : str or None
        An msx model directory, or a model's name under ``models/``
        (:func:`magsuture.models_dir.resolve_model_dir`), whose weights start the run
        (fine-tuning, e.g. the shipped model on a lab's own labelled videos); its network
        must match this run's, its input size the dataset's. The
        optimiser, step and epoch start afresh. Ignored by ``resume`` (the checkpoint wins).
    fine_tune : str
        What a run with ``init_from`` trains. ``decoder`` (default): the decoder and the mask
        head only; the encoder (batch-norm statistics included) and the bits' head keep the
        starting model's weights, so its direction and visibility bits come out unchanged
        (a few hundred frames of a lab's video, each clip holding one heading, taught the
        whole network the wrong tip: docs/notes/2026-12-24-robustness.md). ``all``: every weight.
    eval_every : int
        Evaluate on the held-out videos every this many epochs (and at the end).
    checkpoint_every_s : float
        Save ``checkpoint.pt`` at least this often.
    augment : AugmentConfig
        The training samples' augmentation (``augment:`` in ``--config``, its own keys).
    loss : LossConfig
        The loss's terms and weights (``loss:`` in ``--config``, its own keys).
    """

    preset: str | None = None
    encoder_width: float | None = None
    decoder_channels: tuple[int, ...] | None = None
    epochs: int = 20
    batch_size: int = 4
    lr: float = 1e-4
    optimizer: str = "rmsprop"
    max_steps: int | None = None
    folds: int = 0
    fold: int = 0
    test_videos: tuple[str, ...] = ()
    seed: int = 0
    threads: int | None = None
    device: str = "auto"
    amp: bool = False
    encoder_weights: str | None = None
    init_from: str | None = None
    fine_tune: str = "decoder"
    eval_every: int = 5
    checkpoint_every_s: float = 120.0
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not (self.lr > 0):
            raise ConfigError(f"training: epochs, batch_size and lr must be positive (got {self.epochs}, {self.batch_size}, {self.lr})")
        if self.folds < 0 or (self.folds > 1 and not 0 <= self.fold < self.folds):
            raise ConfigError(f"training: fold {self.fold} is not in 0..{self.folds - 1}")
        if self.optimizer not in ("rmsprop", "adam"):
            raise ConfigError(f"training: optimizer must be rmsprop or adam, got {self.optimizer!r}")
        if self.fine_tune not in FINE_TUNE_CHOICES:
            raise ConfigError(f"training: fine_tune must be one of {', '.join(FINE_TUNE_CHOICES)}, got {self.fine_tune!r}")
        object.__setattr__(self, "test_videos", tuple(self.test_videos))
        if self.decoder_channels is not None:
            object.__setattr__(self, "decoder_channels", tuple(int(c) for c in self.decoder_channels))

    def net_config(self, input_size: int) -> NetConfig:
        overrides: dict[str, Any] = {"input_size": input_size}
        if self.encoder_width is not None:
            overrides["encoder_width"] = self.encoder_width
        if self.decoder_channels is not None:
            overrides["decoder_channels"] = self.decoder_channels
        return preset(self.preset or "paper", **overrides)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["test_videos"] = list(self.test_videos)
        if self.decoder_channels is not None:
            d["decoder_channels"] = list(self.decoder_channels)
        d["augment"] = {k: list(v) if isinstance(v, tuple) else v for k, v in d["augment"].items()}
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, source: str = "training config") -> "TrainConfig":
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - allowed)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
        values = typed_options(source, cls, values)
        try:
            if "augment" in values and isinstance(values["augment"], Mapping):
                aug = {k: tuple(v) if isinstance(v, list) else v for k, v in values["augment"].items()}
                values["augment"] = AugmentConfig(**typed_options(f"{source} (augment)", AugmentConfig, aug))
            if "loss" in values and isinstance(values["loss"], Mapping):
                values["loss"] = LossConfig(**typed_options(f"{source} (loss)", LossConfig, values["loss"]))
            return cls(**values)
        except TypeError as exc:
            raise ConfigError(f"{source}: {exc}") from None


def read_train_config(path: os.PathLike | str) -> dict[str, Any]:
    """Read a training config YAML (kind ``train_config``, or a plain mapping); returns its keys."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(f"{path}: cannot read the training config ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of training options")
    if "msx_format" in data:
        _, data = read_yaml(path, CONFIG_KIND, (1,))
    # A run's saved config also records what it ran on; those keys describe, they do not configure.
    data = {k: v for k, v in data.items() if k not in _RUN_RECORD_KEYS}
    allowed = {f.name for f in dataclasses.fields(TrainConfig)}
    reject_unknown_keys(path, data, allowed)
    return data


def split_folds(video_categories: Sequence[str], k: int, *, rng: np.random.Generator) -> list[np.ndarray]:
    """Leave-k-out folds of video indices, balanced over categories.

    Videos of each category are shuffled and dealt round-robin to the ``k``
    folds, so each test set holds every category when there are enough videos.

    Returns
    -------
    list of numpy.ndarray
        ``k`` disjoint arrays of video indices whose union is every video.
    """
    if k < 2:
        raise ConfigError(f"cross-validation needs at least 2 folds, got {k}")
    cats = np.asarray(video_categories)
    if len(cats) < k:
        raise InputError(f"{k} folds need at least {k} videos; the dataset has {len(cats)}")
    folds: list[list[int]] = [[] for _ in range(k)]
    start = 0
    for c in sorted(set(cats.tolist())):
        idx = np.flatnonzero(cats == c)
        rng.shuffle(idx)
        for j, v in enumerate(idx):
            folds[(start + j) % k].append(int(v))
        start += len(idx)
    return [np.asarray(sorted(f), dtype=int) for f in folds]


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    epochs_done: int
    train_videos: list[str]
    test_videos: list[str]
    metrics: dict[str, Any]
    images_per_s: float
    interrupted: bool = False


def _batches(indices: np.ndarray, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    order = rng.permutation(indices)
    return [order[i:i + batch_size] for i in range(0, len(order), batch_size)]


def _load_batch(reader: DatasetReader, idx: np.ndarray, rng: np.random.Generator | None, augment: AugmentConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    images, masks, bits, weights = [], [], [], []
    for i in sorted(int(j) for j in idx):
        s = reader.sample(i)
        image, mask, b, theta = s["image"], s["mask"], s["bits"].astype(np.float32), float(s["theta"])
        if rng is not None:
            image, mask, b, theta = augment_sample(image, mask, b, theta, rng=rng, config=augment)
        images.append(image)
        masks.append(mask)
        bits.append(np.asarray(b, np.float32))
        # Without a needle the angle bits mean nothing: do not train them.
        present = bool(s["present"])
        weights.append(np.array([present, present, 1.0, 1.0], np.float32))
    return np.stack(images), np.stack(masks), np.stack(bits), np.stack(weights)


def _autocast(device: torch.device, amp: bool):
    if not amp:
        return torch.autocast(device.type, enabled=False)
    return torch.autocast(device.type, dtype=torch.float16 if device.type == "cuda" else torch.bfloat16)


@torch.no_grad()
def predict_dataset(
    model: NeedleNet,
    reader: DatasetReader,
    indices: np.ndarray,
    *,
    batch_size: int = 8,
    device: torch.device | str = "cpu",
    amp: bool = False,
    progress: Callable[..., None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mask probabilities (N, S, S) float16 and bits (N, 4) of ``indices``, in their order."""
    device = torch.device(device)
    model.eval()
    masks, bits = [], []
    for start in range(0, len(indices), batch_size):
        idx = indices[start:start + batch_size]
        images = np.stack([reader.sample(int(i))["image"] for i in idx])
        x = torch.from_numpy(normalize_array(images)).to(device)
        with _autocast(device, amp):
            m, b = model(x)
        masks.append(torch.sigmoid(m.float())[:, 0].cpu().numpy().astype(np.float16))
        bits.append(b.float().cpu().numpy())
        if progress:
            progress(len(idx))
    if not masks:
        s = reader.size
        return np.zeros((0, s, s), np.float16), np.zeros((0, 4), np.float32)
    return np.concatenate(masks), np.concatenate(bits)


HeldOutEvaluator = Callable[[DatasetReader, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], np.ndarray, int], dict[str, Any]]
"""``evaluate(reader, predict, indices, batch_size) -> metrics``: how a run scores its held-out
videos (:func:`magsuture.metrics.segmentation.held_out_summary`); ``predict(images)`` takes
(n, S, S, 3) uint8 RGB and returns (n, S, S) mask and (n, 4) bit probabilities."""


def _evaluate(model: NeedleNet, reader: DatasetReader, indices: np.ndarray, device: torch.device, amp: bool, batch_size: int,
              evaluate: HeldOutEvaluator) -> dict[str, Any]:
    """Held-out metrics (paper Fig. 6) of ``model`` on ``indices``, by ``evaluate``."""
    model.eval()

    @torch.no_grad()
    def predict(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = torch.from_numpy(normalize_array(images)).to(device)
        with _autocast(device, amp):
            m, b = model(x)
        return torch.sigmoid(m.float())[:, 0].cpu().numpy(), b.float().cpu().numpy()

    return evaluate(reader, predict, indices, batch_size)


class _LogitsForward(torch.nn.Module):
    """``forward`` = the model's ``forward_logits`` (what the training loss takes)."""

    def __init__(self, model: NeedleNet) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.forward_logits(x)


def _ddp_context() -> tuple[int, int, int]:
    """(rank, world_size, local_rank) under torchrun; (0, 1, 0) otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, 0
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world, int(os.environ.get("LOCAL_RANK", "0"))


def _network_of_model(card: Any) -> dict[str, Any]:
    """``preset`` (and width/channel overrides) that rebuild a model card's network."""
    training = card.card.get("training") if isinstance(card.card.get("training"), Mapping) else {}
    name = training.get("preset") if training.get("preset") in PRESETS else None
    if name is None:  # an imported or hand-made model: the preset closest by width
        name = next((n for n, c in PRESETS.items() if c.encoder_width == card.config.encoder_width), "paper")
    values: dict[str, Any] = {"preset": name}
    base = PRESETS[name]
    if base.encoder_width != card.config.encoder_width:
        values["encoder_width"] = card.config.encoder_width
    if base.decoder_channels != card.config.decoder_channels:
        values["decoder_channels"] = card.config.decoder_channels
    return values


def _network_of_run(out_dir: Path) -> dict[str, Any]:
    """``preset`` (and overrides) recorded in a run directory's ``train_config.yaml``, or ``{}``."""
    path = out_dir / "train_config.yaml"
    if not path.is_file():
        return {}
    recorded = read_train_config(path)
    return {k: recorded[k] for k in ("preset", "encoder_width", "decoder_channels") if recorded.get(k) is not None}


def resolve_network(config: TrainConfig, out_dir: os.PathLike | str, *, resume: bool = False) -> TrainConfig:
    """``config`` with ``init_from`` resolved to a model directory and ``preset`` filled in when None.

    The network comes from, in turn: the options; the ``init_from`` model's card (so
    fine-tuning the shipped ``fast`` model needs no ``--preset``); the resumed run's
    ``train_config.yaml``; the paper's.

    Raises
    ------
    InputError
        ``init_from`` is neither a model directory nor a model's name.
    """
    changes: dict[str, Any] = {}
    card = None
    if config.init_from and not resume:
        from magsuture.models_dir import models_root, resolve_model_dir
        from magsuture.nn.io import read_model_card

        try:
            model_dir = resolve_model_dir(config.init_from)
        except InputError:
            raise InputError(f"--init-from {config.init_from}: no such model directory, nor a model's name under "
                             f"{models_root()}") from None
        card = read_model_card(model_dir)
        changes["init_from"] = str(model_dir)
    if config.preset is None:
        found = _network_of_model(card) if card is not None else (_network_of_run(Path(out_dir)) if resume else {})
        changes.update({k: v for k, v in found.items() if k == "preset" or getattr(config, k) is None})
        changes.setdefault("preset", "paper")
    return dataclasses.replace(config, **changes) if changes else config


def _network_difference(a: NetConfig, b: NetConfig) -> str:
    """'encoder_width 0.5 against 1.0, ...' for the fields where ``a`` and ``b`` differ."""
    da, db = a.to_dict(), b.to_dict()
    return ", ".join(f"{k} {da[k]} against {db[k]}" for k in da if da[k] != db[k])


def _read_checkpoint(path: Path, net_config: NetConfig) -> dict:
    """The checkpoint of the run to resume, checked against this run's network."""
    if not path.is_file():
        raise InputError(f"{path}: no checkpoint to resume from")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a cut or damaged archive raises anything (RuntimeError, EOFError ...)
        raise FormatError(f"{path}: truncated or corrupt checkpoint ({exc.__class__.__name__}); "
                          "run without --resume to start again") from None
    if not isinstance(ckpt, dict):
        raise FormatError(f"{path}: holds a {type(ckpt).__name__}, not an msx training checkpoint")
    if ckpt.get("net_config") != net_config.to_dict():
        raise InputError(f"{path}: was trained with network {ckpt.get('net_config')}, not {net_config.to_dict()}")
    return ckpt


def _frozen_parts(model: NeedleNet, config: TrainConfig) -> list[torch.nn.Module]:
    """The parts of ``model`` a fine-tuning run keeps as they are (``config.fine_tune``), their weights frozen."""
    if not config.init_from or config.fine_tune == "all":
        return []
    parts = [model.encoder, model.classification_head]
    for part in parts:
        part.requires_grad_(False)
    log.info("fine-tuning the decoder and the mask head; the encoder and the bits' head stay %s's", config.init_from)
    return parts


def _amp_for(device: torch.device, amp: bool) -> bool:
    """Whether to autocast: always on CUDA; on a CPU only with native bf16, else fp32 and a notice."""
    if not amp or device.type != "cpu" or has_native_bf16():
        return amp
    log.warning("--amp: this CPU has no native bf16 (AMX or AVX512-BF16), where bf16 autocast is emulated and "
                "many times slower; training in fp32")
    return False


def train_model(
    dataset: os.PathLike | str,
    out_dir: os.PathLike | str,
    config: TrainConfig = TrainConfig(),
    *,
    resume: bool = False,
    name: str | None = None,
    progress: Callable[..., None] | None = None,
    reproduce: str | None = None,
    evaluate: HeldOutEvaluator | None = None,
) -> TrainResult:
    """Train on ``dataset`` (dataset.h5); write checkpoints and the model directory to ``out_dir``.

    Parameters
    ----------
    dataset : path-like
    out_dir : path-like
        Run directory; becomes an msx model directory when training ends.
    config : TrainConfig
    resume : bool
        Continue from ``out_dir/checkpoint.pt``.
    progress : callable, optional
        Called as ``progress(n_steps, total=..., info=...)``.
    evaluate : HeldOutEvaluator, optional
        How the held-out videos are scored, every ``eval_every`` epochs and at the end
        (:func:`magsuture.metrics.segmentation.held_out_summary`, what ``msx train`` passes).
        None: no held-out metrics (the network is kept low in the house: it does not import
        the metrics).

    Returns
    -------
    TrainResult
        The held-out metrics are in ``metrics`` (per category and overall), when ``evaluate`` is given.

    Raises
    ------
    InputError
        Dataset missing or without videos to train on; ``resume`` without a checkpoint.
    KeyboardInterrupt
        Re-raised after ``checkpoint.pt`` is saved.
    """
    out_dir = Path(out_dir)
    config = resolve_network(config, out_dir, resume=resume)
    rank, world, local_rank = _ddp_context()
    if config.threads:
        torch.set_num_threads(int(config.threads))
    if config.device == "auto" and world > 1 and torch.cuda.is_available():
        device = torch.device(f"cuda:{local_rank}")
    else:
        device = resolve_device(config.device)
    config = dataclasses.replace(config, amp=_amp_for(device, config.amp))
    log.info("training on %s (%d torch threads), world size %d", device, torch.get_num_threads(), world)
    reader = DatasetReader(dataset)
    created = not out_dir.exists()
    try:
        # Everything that can refuse the run is checked before --out is made, so a refusal leaves nothing.
        n_videos = len(reader.videos)
        if len(reader) == 0 or n_videos == 0:
            raise InputError(f"{dataset}: holds no samples; run msx build-masks first")
        names = np.asarray(reader.videos)
        if config.test_videos:
            unknown = sorted(set(config.test_videos) - set(names.tolist()) - {Path(n).name for n in names})
            if unknown:
                raise InputError(f"--test-videos: {', '.join(unknown)} not in {dataset} (it has {', '.join(Path(n).name for n in names[:8])}...)")
            test_v = np.flatnonzero([n in config.test_videos or Path(n).name in config.test_videos for n in names])
        elif config.folds > 1:
            test_v = split_folds(reader.video_categories, config.folds, rng=np.random.default_rng(config.seed))[config.fold]
        else:
            test_v = np.zeros(0, int)
        is_test = np.isin(reader.video_index, test_v)
        train_idx = np.flatnonzero(~is_test)
        test_idx = np.flatnonzero(is_test)
        if len(train_idx) == 0:
            raise InputError(f"{dataset}: every video is held out; nothing left to train on")
        train_idx = train_idx[rank::world]
        net_config = config.net_config(reader.size)
        model = NeedleNet(net_config)
        if config.encoder_weights:
            from magsuture.nn.encoder import load_encoder_weights

            load_encoder_weights(model.encoder, config.encoder_weights)
        if config.init_from and not resume:
            start = load_model(config.init_from)
            if start.config.input_size != reader.size:
                raise InputError(f"{dataset}: holds {reader.size} px samples but --init-from {config.init_from} takes "
                                 f"{start.config.input_size} px; rebuild it with msx build-masks --size {start.config.input_size}")
            if start.config != net_config:
                raise InputError(f"--init-from {config.init_from}: its network is not this run's "
                                 f"({_network_difference(start.config, net_config)}); leave out --preset to take the model's")
            model.load_state_dict(start.state_dict())
            log.info("starting from the weights of %s", config.init_from)
        model.to(device)
        rng = np.random.default_rng(config.seed + rank)
        torch.manual_seed(config.seed)
        epoch, step = 0, 0
        ckpt_path = out_dir / CHECKPOINT
        ckpt = _read_checkpoint(ckpt_path, net_config) if resume else None
        if ckpt is not None:
            # A resumed fine-tuning run trains what it trained before (its first stage named the model).
            run = ckpt.get("config") or {}
            config = dataclasses.replace(config, init_from=run.get("init_from"), fine_tune=run.get("fine_tune", "all"))
        frozen = _frozen_parts(model, config)
        optimizer = (torch.optim.RMSprop if config.optimizer == "rmsprop" else torch.optim.Adam)(
            [p for p in model.parameters() if p.requires_grad], lr=config.lr)
        if ckpt is not None:
            model.load_state_dict(ckpt["model"])
            optimizer.load_state_dict(ckpt["optimizer"])
            for group in optimizer.param_groups:  # the resumed run's lr wins: a schedule by stages
                group["lr"] = config.lr
            epoch, step = int(ckpt["epoch"]), int(ckpt["step"])
            rng.bit_generator.state = ckpt["rng"]
            torch.set_rng_state(ckpt["torch_rng"])
            log.info("resumed from %s at epoch %d, step %d", ckpt_path, epoch, step)
        if rank == 0:
            out_dir.mkdir(parents=True, exist_ok=True)
        # The loss needs the bits' logits, so training calls forward_logits; under DDP
        # that must go through the wrapper's forward for the gradients to be synchronised.
        train_model_obj: torch.nn.Module = _LogitsForward(model)
        if world > 1:
            train_model_obj = torch.nn.parallel.DistributedDataParallel(train_model_obj, device_ids=[device.index] if device.type == "cuda" else None)
        if rank == 0:
            write_yaml(out_dir / "train_config.yaml", CONFIG_KIND, 1, {
                **config.to_dict(), "dataset": str(dataset), "net": net_config.to_dict(),
                "train_videos": [str(n) for n in np.delete(names, test_v)], "test_videos": [str(n) for n in names[test_v]],
            })
        steps_per_epoch = math.ceil(len(train_idx) / config.batch_size)
        total = steps_per_epoch * config.epochs if config.max_steps is None else min(config.max_steps, steps_per_epoch * config.epochs)
        if progress:
            progress(0, total=total)
        metrics: dict[str, Any] = {}
        last_ckpt = time.monotonic()
        images_seen, t_train = 0, 0.0
        interrupted = False
        scaler = torch.amp.GradScaler("cuda") if (config.amp and device.type == "cuda") else None

        def save_checkpoint() -> None:
            if rank != 0:
                return
            with atomic_path(ckpt_path) as tmp:
                torch.save({
                    "model": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": epoch, "step": step,
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "net_config": net_config.to_dict(),
                    "config": config.to_dict(),
                }, tmp)

        try:
            while epoch < config.epochs and (config.max_steps is None or step < config.max_steps):
                train_model_obj.train()
                for part in frozen:
                    part.eval()  # frozen batch norm keeps its statistics, frozen dropout is off
                batches = _batches(train_idx, config.batch_size, rng)
                skip = step - epoch * steps_per_epoch  # resuming mid-epoch
                for b_i, idx in enumerate(batches):
                    if b_i < skip:
                        continue
                    if config.max_steps is not None and step >= config.max_steps:
                        break
                    t0 = time.perf_counter()
                    images, masks, bits, weights = _load_batch(reader, idx, rng, config.augment)
                    x = torch.from_numpy(normalize_array(images)).to(device)
                    y_mask = torch.from_numpy(masks.astype(np.float32)).to(device)[:, None]
                    y_bits = torch.from_numpy(bits).to(device)
                    w_bits = torch.from_numpy(weights).to(device)
                    optimizer.zero_grad(set_to_none=True)
                    with _autocast(device, config.amp):
                        mask_logits, bits_logits = train_model_obj(x)
                    terms = needle_loss(mask_logits.float(), bits_logits.float(), y_mask, y_bits, config=config.loss, bits_weight=w_bits)
                    if scaler is not None:
                        scaler.scale(terms.total).backward()
                        scaler.step(optimizer)
                        scaler.update()
                    else:
                        terms.total.backward()
                        optimizer.step()
                    step += 1
                    images_seen += len(idx)
                    t_train += time.perf_counter() - t0
                    if progress:
                        progress(1, info=f"epoch {epoch + 1}/{config.epochs} loss {terms.total.item():.3f} (dice {terms.dice.item():.3f}, bce {terms.bits.item():.3f}"
                                         + (f", mask bce {terms.mask_bce.item():.3f})" if terms.mask_bce is not None else ")"))
                    if time.monotonic() - last_ckpt > config.checkpoint_every_s:
                        save_checkpoint()
                        last_ckpt = time.monotonic()
                else:
                    epoch += 1
                    if evaluate and len(test_idx) and rank == 0 and (epoch % max(1, config.eval_every) == 0) and epoch < config.epochs:
                        metrics = _evaluate(model, reader, test_idx, device, config.amp, 2 * config.batch_size, evaluate)
                        log.info("epoch %d held-out IoU %.3f", epoch, metrics.get("overall", {}).get("iou", float("nan")))
                    continue
                break  # max_steps reached inside the epoch
        except KeyboardInterrupt:
            interrupted = True
            save_checkpoint()
            log.warning("interrupted: checkpoint saved to %s (continue with --resume)", ckpt_path)
            raise
        save_checkpoint()
        if rank == 0:
            if evaluate and len(test_idx):
                metrics = _evaluate(model, reader, test_idx, device, config.amp, 2 * config.batch_size, evaluate)
            card = {
                "name": name or out_dir.name,
                "training": {**config.to_dict(), "steps": step, "epochs_done": epoch, "images_per_s": images_seen / max(t_train, 1e-9),
                             "device": str(device)},
                "metrics": {"held_out": metrics} if metrics else {},
                "data": {"dataset": str(dataset), "dataset_attrs": {k: v for k, v in reader.attrs.items() if k in ("label_files", "fps", "size", "msx_command")},
                         "train_videos": [str(n) for n in np.delete(names, test_v)], "test_videos": [str(n) for n in names[test_v]],
                         "samples_train": int(len(train_idx)), "samples_test": int(len(test_idx))},
                "reproduce": reproduce or "",
            }
            save_model(model, out_dir, card=card, fp16=True, overwrite=True)
        return TrainResult(out_dir, step, epoch, [str(n) for n in np.delete(names, test_v)], [str(n) for n in names[test_v]],
                           metrics, images_seen / max(t_train, 1e-9), interrupted)
    except BaseException:
        _remove_unfinished(out_dir, created, rank)
        raise
    finally:
        reader.close()


def _remove_unfinished(out_dir: Path, created: bool, rank: int) -> None:
    """Remove the --out folder this run made when the run failed before its first checkpoint."""
    import shutil

    if rank == 0 and created and out_dir.is_dir() and not (out_dir / CHECKPOINT).exists():
        shutil.rmtree(out_dir, ignore_errors=True)
