"""Fast inference: ONNX export, the ONNX Runtime and torch runners, and a chooser.

A runner takes a normalised batch, ``(N, 3, H, W)`` float32 numpy (from
:func:`magsuture.nn.augment.normalize_array`), and returns ``(mask_prob, bits)``:
``(N, H, W)`` float32 needle probabilities (after the sigmoid) and ``(N, 4)`` float32 bits in
:data:`magsuture.geometry.BIT_NAMES` order. Runners are callables with ``backend``,
``input_size`` and ``description`` attributes.

Which backend is fastest depends on the CPU (docs/design.md, "Speed facts"): on the reference
2-core machine ONNX Runtime fp32 ran the paper's network in ~103 ms per 512x512 frame against
130-230 ms for eager torch, and bf16 autocast pays off only on CPUs with AMX. :func:`make_runner`
picks ONNX Runtime on CPU when it imports and torch on CUDA; measure before changing that.
"""

from __future__ import annotations

import copy
import logging
import os
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import atomic_path
from magsuture.nn.io import check_weights, load_model, read_model_card, resolve_device
from magsuture.nn.model import OUTPUT_STRIDE, nearest_valid_size

__all__ = [
    "ONNX_INPUT",
    "ONNX_OUTPUTS",
    "Runner",
    "export_onnx",
    "onnx_metadata",
    "OnnxRunner",
    "TorchRunner",
    "make_runner",
    "default_cache_dir",
]

log = logging.getLogger(__name__)

ONNX_INPUT = "image"
ONNX_OUTPUTS = ("mask_prob", "bits")
_DEFAULT_OPSET = 17


class Runner(Protocol):
    """What every runner offers."""

    backend: str
    input_size: tuple[int, int] | None
    description: str

    def __call__(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class _Probabilities(nn.Module):
    """The network with the mask sigmoid inside, so the exported graph returns probabilities."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mask_logits, bits = self.model(x)
        return torch.sigmoid(mask_logits)[:, 0], bits


def _check_batch(batch: np.ndarray, input_size: tuple[int, int] | None) -> np.ndarray:
    batch = np.asarray(batch)
    if batch.ndim != 4 or batch.shape[1] != 3:
        raise InputError(f"runner input has shape {batch.shape}; expected (N, 3, H, W) normalised float32 (see normalize_array)")
    h, w = batch.shape[2:]
    if input_size is not None and (h, w) != tuple(input_size):
        raise InputError(f"runner input is {h}x{w} px (HxW); this model was exported for {input_size[0]}x{input_size[1]}: resize to it")
    if h % OUTPUT_STRIDE or w % OUTPUT_STRIDE:
        raise InputError(
            f"runner input is {h}x{w} px (HxW); height and width must be multiples of {OUTPUT_STRIDE}: "
            f"the nearest valid size is {nearest_valid_size(h)}x{nearest_valid_size(w)}"
        )
    return np.ascontiguousarray(batch, dtype=np.float32)


def export_onnx(
    model: nn.Module,
    path: os.PathLike | str,
    *,
    input_size: int | tuple[int, int] | None = None,
    opset: int = _DEFAULT_OPSET,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Export a NeedleNet to ONNX with a dynamic batch axis and the mask sigmoid inside.

    The graph's input is ``image`` (N, 3, H, W) float32 and its outputs ``mask_prob``
    (N, H, W) and ``bits`` (N, 4). H and W are fixed at export.

    Parameters
    ----------
    model : NeedleNet
        Exported from a float32 CPU copy in eval mode (the model itself is not changed).
    path : path-like
        The ``.onnx`` file (written atomically).
    input_size : int or (H, W), optional
        Default: ``model.config.input_size`` (square).
    opset : int
        ONNX opset version.
    metadata : mapping, optional
        Extra string metadata stored in the file (e.g. the weights' SHA-256).
    """
    import onnx  # only export needs the onnx package

    if input_size is None:
        input_size = model.config.input_size
    h, w = (input_size, input_size) if isinstance(input_size, int) else tuple(int(s) for s in input_size)
    if h % OUTPUT_STRIDE or w % OUTPUT_STRIDE:
        raise InputError(
            f"ONNX export: input size {h}x{w} is not a multiple of {OUTPUT_STRIDE}; "
            f"use {nearest_valid_size(h)}x{nearest_valid_size(w)}"
        )
    wrapped = _Probabilities(copy.deepcopy(model).float().cpu().eval())
    dummy = torch.zeros(1, 3, h, w)
    path = Path(path)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of the dynamo one, which needs the
        # extra onnxscript package; the TorchScript one handles this static CNN exactly.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        with torch.no_grad():
            torch.onnx.export(
                wrapped,
                (dummy,),
                str(tmp),
                dynamo=False,
                input_names=[ONNX_INPUT],
                output_names=list(ONNX_OUTPUTS),
                dynamic_axes={name: {0: "batch"} for name in (ONNX_INPUT, *ONNX_OUTPUTS)},
                opset_version=opset,
                do_constant_folding=True,
            )
        proto = onnx.load(str(tmp))
        props = {"msx_input_size": f"{h}x{w}", **{str(k): str(v) for k, v in (metadata or {}).items()}}
        onnx.helper.set_model_props(proto, props)
        onnx.save(proto, str(tmp))
    log.info("exported ONNX model (%dx%d, opset %d) to %s", h, w, opset, path)
    return path


def onnx_metadata(path: os.PathLike | str) -> dict[str, str]:
    """The string metadata of an ONNX file (without loading its weights into a session)."""
    import onnx

    try:
        proto = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # onnx raises DecodeError and friends from protobuf
        raise FormatError(f"{path}: not a readable ONNX model ({exc.__class__.__name__})") from None
    return {p.key: p.value for p in proto.metadata_props}


class OnnxRunner:
    """Run an exported model with ONNX Runtime (all graph optimisations).

    Parameters
    ----------
    path : path-like
        An ``.onnx`` file from :func:`export_onnx`.
    threads : int, optional
        Intra-op threads (default: ONNX Runtime's choice, one per physical core).
    device : str
        'cpu', or 'cuda' when onnxruntime-gpu provides the CUDA execution provider.
    allow_spinning : bool
        Let idle worker threads spin: a little lower latency, but they burn the cores that the
        rest of a real-time pipeline needs (off by default).
    """

    backend = "onnx"

    def __init__(self, path: os.PathLike | str, *, threads: int | None = None, device: str = "cpu", allow_spinning: bool = False) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: no such ONNX file")
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.inter_op_num_threads = 1
        if threads is not None:
            if threads < 1:
                raise InputError(f"threads must be >= 1, got {threads}")
            options.intra_op_num_threads = int(threads)
        options.add_session_config_entry("session.intra_op.allow_spinning", "1" if allow_spinning else "0")
        if str(device).startswith("cuda"):
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise InputError(
                    f"device '{device}': this onnxruntime has no CUDA execution provider; "
                    "use the torch backend or device 'cpu'"
                )
            providers = ["CUDAExecutionProvider", "CPUExecutionProvider"]
        else:
            providers = ["CPUExecutionProvider"]
        try:
            self.session = ort.InferenceSession(str(path), sess_options=options, providers=providers)
        except Exception as exc:  # onnxruntime raises its own untyped errors
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise FormatError(f"{path}: ONNX Runtime cannot load it ({exc.__class__.__name__}: {first})") from None
        inputs = self.session.get_inputs()
        outputs = [o.name for o in self.session.get_outputs()]
        if [i.name for i in inputs] != [ONNX_INPUT] or outputs != list(ONNX_OUTPUTS):
            raise FormatError(
                f"{path}: inputs {[i.name for i in inputs]} / outputs {outputs}; "
                f"expected ['{ONNX_INPUT}'] / {list(ONNX_OUTPUTS)} (export it with export_onnx)"
            )
        shape = inputs[0].shape
        self.input_size = (int(shape[2]), int(shape[3])) if all(isinstance(s, int) for s in shape[2:]) else None
        self.path = path
        self.description = (
            f"onnxruntime {ort.__version__} {self.session.get_providers()[0]}, "
            f"{threads if threads else 'default'} threads, graph optimisation all"
        )

    def __call__(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Needle probabilities (N, H, W) and bits (N, 4), float32."""
        batch = _check_batch(batch, self.input_size)
        mask_prob, bits = self.session.run(list(ONNX_OUTPUTS), {ONNX_INPUT: batch})
        return mask_prob.astype(np.float32, copy=False), bits.astype(np.float32, copy=False)


class TorchRunner:
    """Run a NeedleNet eagerly with torch, without gradients.

    Parameters
    ----------
    model : NeedleNet
        Put in eval mode and moved to ``device``.
    device : str
        'cpu', 'cuda', 'cuda:N' or 'auto'.
    channels_last : bool
        NHWC memory layout (faster convolutions on some CPUs and on GPUs).
    bf16 : bool
        bfloat16 autocast (pays off on CPUs with AMX and on recent GPUs; outputs move by ~1e-2).
    threads : int, optional
        Sets torch's intra-op threads, which is process-wide (``torch.set_num_threads``).
    """

    backend = "torch"

    def __init__(
        self,
        model: nn.Module,
        *,
        device: str = "cpu",
        channels_last: bool = False,
        bf16: bool = False,
        threads: int | None = None,
    ) -> None:
        self.device = resolve_device(device)
        if threads is not None:
            if threads < 1:
                raise InputError(f"threads must be >= 1, got {threads}")
            torch.set_num_threads(int(threads))
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.model = model.eval().to(self.device, memory_format=self.memory_format)
        self.bf16 = bool(bf16)
        config = getattr(model, "config", None)
        self.input_size = None  # the eager network takes any multiple of 32
        self.description = (
            f"torch {torch.__version__} eager on {self.device}, {torch.get_num_threads()} threads"
            f"{', channels-last' if channels_last else ''}{', bf16 autocast' if bf16 else ''}"
            f"{f', configured for {config.input_size}px' if config is not None else ''}"
        )

    def __call__(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Needle probabilities (N, H, W) and bits (N, 4), float32."""
        batch = _check_batch(batch, None)
        x = torch.from_numpy(batch).to(self.device, non_blocking=True).contiguous(memory_format=self.memory_format)
        with torch.inference_mode(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            mask_logits, bits = self.model(x)
            mask_prob = torch.sigmoid(mask_logits.float())[:, 0]
        return (
            mask_prob.float().cpu().numpy(),
            bits.float().cpu().numpy(),
        )


def default_cache_dir() -> Path:
    """Where exported ONNX files are kept: ``$MSX_CACHE_DIR``, else ``$XDG_CACHE_HOME/msx``, else ``~/.cache/msx``."""
    if os.environ.get("MSX_CACHE_DIR"):
        return Path(os.environ["MSX_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "msx"


def _onnx_for(model_dir: Path, *, cache_dir: Path | None, input_size: tuple[int, int] | None = None) -> Path:
    """An ONNX export of the model directory's weights at an input size (default the card's): shipped, cached, or made now."""
    card = read_model_card(model_dir)
    # The exports are found by the card's digest: the weights must still have it, or a cached
    # export of the old weights would run in place of new ones copied over them.
    check_weights(card)
    h, w = card.input_size if input_size is None else (int(input_size[0]), int(input_size[1]))
    want = {"msx_weights_sha256": card.weights_sha256, "msx_input_size": f"{h}x{w}"}
    shipped = model_dir / "model.onnx"
    if shipped.is_file():
        meta = onnx_metadata(shipped)
        if all(meta.get(k) == v for k, v in want.items()):
            return shipped
        log.warning("%s does not match %s (other weights or input size); exporting afresh", shipped, card.weights_file.name)
    name = f"{card.weights_sha256[:16]}-{h}x{w}-opset{_DEFAULT_OPSET}.onnx"
    for directory in ([cache_dir] if cache_dir else [default_cache_dir() / "onnx", Path(tempfile.gettempdir()) / "msx-onnx"]):
        candidate = Path(directory) / name
        if candidate.is_file() and all(onnx_metadata(candidate).get(k) == v for k, v in want.items()):
            return candidate
        try:
            model = load_model(model_dir, device="cpu")
            return export_onnx(model, candidate, input_size=(h, w), metadata=want)
        except OSError as exc:  # an unwritable cache: try the next place
            log.warning("cannot write the ONNX cache %s (%s)", candidate, exc)
    raise InputError(
        f"{model_dir}: could not write an ONNX export to {cache_dir or default_cache_dir()}; "
        "set MSX_CACHE_DIR to a writable directory"
    )


def make_runner(
    model_dir: os.PathLike | str,
    backend: str = "auto",
    threads: int | None = None,
    device: str = "auto",
    *,
    channels_last: bool = False,
    bf16: bool = False,
    cache_dir: os.PathLike | str | None = None,
    input_size: tuple[int, int] | None = None,
) -> OnnxRunner | TorchRunner:
    """The inference runner for a model directory.

    Parameters
    ----------
    model_dir : path-like
        A directory written by :func:`magsuture.nn.io.save_model`.
    backend : {'auto', 'torch', 'onnx'}
        'auto': torch on CUDA; ONNX Runtime on CPU when it imports, else torch.
    threads : int, optional
        Intra-op threads of the chosen backend.
    device : {'auto', 'cpu', 'cuda', 'cuda:N'}
        'auto': CUDA when torch sees a GPU.
    channels_last, bf16 : bool
        Options of the torch backend (see :class:`TorchRunner`).
    cache_dir : path-like, optional
        Where the ONNX export is kept (default :func:`default_cache_dir`); a ``model.onnx`` in
        the model directory with matching metadata is used as is.
    input_size : (H, W), optional
        The input an ONNX export is made for (default the model card's; e.g. a region of
        interest). The torch backend takes any multiple of 32.
    """
    if backend not in ("auto", "torch", "onnx"):
        raise InputError(f"backend '{backend}' is not one of auto, torch, onnx")
    model_dir = Path(model_dir)
    dev = resolve_device(device)
    if backend == "auto":
        if dev.type == "cuda":
            backend = "torch"
        else:
            try:
                import onnxruntime  # noqa: F401
            except ImportError:
                backend = "torch"
                log.info("onnxruntime is not installed; using eager torch")
            else:
                backend = "onnx"
    if backend == "onnx":
        if channels_last or bf16:
            raise InputError("channels_last and bf16 are options of the torch backend, not of onnx")
        path = _onnx_for(model_dir, cache_dir=Path(cache_dir) if cache_dir else None, input_size=input_size)
        runner: OnnxRunner | TorchRunner = OnnxRunner(path, threads=threads, device=str(dev))
    else:
        model = load_model(model_dir, device=str(dev))
        runner = TorchRunner(model, device=str(dev), channels_last=channels_last, bf16=bf16, threads=threads)
    log.info("inference runner for %s: %s", model_dir, runner.description)
    return runner
