#!/usr/bin/env python
"""Speed and memory benchmarks of msx (``make bench``; results go into BENCHMARKS.md).

Usage::

    python benchmarks/run.py --model models/msx-fast-sim --out out/bench [--quick] [--only network,offline]

Sections (each one fails alone: its error is printed and recorded, the rest still run):

1. ``render``: :class:`~magsuture.sim.render.SceneRenderer` frames/s at 1280x1024, categories A and D.
2. ``network``: forward time per frame (batch 1) of the paper's network (eager torch fp32, ONNX
   Runtime) and of ``--model`` (eager, channels-last, bf16 autocast where AMX, ONNX Runtime).
3. ``offline``: ``localize_video`` end to end on a rendered 1280x1024 category-D clip, with
   ``--model`` and with an untrained paper network; per-stage latencies from the poses file;
   decode-only frames/s.
4. ``postprocess``: DBSCAN (grid vs scikit-learn) on noisy masks, RANSAC, the whole mask-to-pose step.
5. ``memory``: peak RSS of ``localize_video`` on a clip and on one 5-10x longer (must be flat).
6. ``training``: images/s of training steps (batch 4), fp32, and bf16 autocast where AMX.
7. ``servo``: ``msx servo --sim --set sim.plant=ideal`` with the ground-truth and the network localizer.
8. ``gpu``: CUDA timings when torch sees a GPU.

Writes ``results.json`` (every number) and ``results.md`` (tables ready for BENCHMARKS.md)
into ``--out``. Runs use ``--threads`` (default 2) intra-op threads and OPENBLAS_NUM_THREADS=1.
"""

from __future__ import annotations

import os

# Before numpy is imported: BLAS threads spinning beside torch's slow the network down (docs/design.md, "Speed facts").
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import json
import math
import platform
import resource
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SECTIONS = ("render", "network", "offline", "postprocess", "memory", "training", "servo", "gpu")
FRAME_SIZE = (1280, 1024)
CLIP_FPS = 60.0
CLIP_SEED = 2024


# ---------------------------------------------------------------------------- plan and statistics


@dataclass(frozen=True)
class Plan:
    """How much to measure: the full run (~10-15 min on 2 cores) or ``--quick`` (~1-2 min)."""

    warmup: int
    min_reps: int
    max_reps: int
    min_time_s: float
    render_reps: int
    clip_frames: int
    paper_offline_frames: int
    memory_factor: int
    train_warmup: int
    train_steps: int
    train_steps_paper512: int
    servo_seconds: float
    sklearn_reps: int
    train_paper512: bool

    @classmethod
    def full(cls) -> "Plan":
        return cls(warmup=3, min_reps=10, max_reps=200, min_time_s=3.0, render_reps=120, clip_frames=600,
                   paper_offline_frames=120, memory_factor=10, train_warmup=1, train_steps=5, train_steps_paper512=3,
                   servo_seconds=10.0, sklearn_reps=10, train_paper512=True)

    @classmethod
    def quick(cls) -> "Plan":
        return cls(warmup=1, min_reps=2, max_reps=20, min_time_s=0.3, render_reps=10, clip_frames=60,
                   paper_offline_frames=8, memory_factor=5, train_warmup=1, train_steps=1, train_steps_paper512=1,
                   servo_seconds=2.0, sklearn_reps=3, train_paper512=False)


@dataclass(frozen=True)
class Stats:
    """Latency statistics of repeated calls, milliseconds."""

    p50_ms: float
    p95_ms: float
    mean_ms: float
    min_ms: float
    n: int

    @classmethod
    def of(cls, samples_ms) -> "Stats":
        a = np.asarray(samples_ms, dtype=float)
        a = a[np.isfinite(a)]
        if a.size == 0:
            return cls(math.nan, math.nan, math.nan, math.nan, 0)
        return cls(float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.mean()), float(a.min()), int(a.size))

    @property
    def per_s(self) -> float:
        """Calls per second at the median latency."""
        return 1e3 / self.p50_ms if self.p50_ms > 0 else math.nan

    def short(self) -> str:
        return f"p50 {fmt_ms(self.p50_ms)} ms, p95 {fmt_ms(self.p95_ms)} ms (n={self.n})"


def fmt_ms(x: float) -> str:
    if not math.isfinite(x):
        return "nan"
    return f"{x:.0f}" if x >= 100 else f"{x:.1f}" if x >= 1 else f"{x:.2f}"


def measure(fn: Callable[[], Any], plan: Plan, *, warmup: int | None = None, min_reps: int | None = None,
            max_reps: int | None = None, min_time_s: float | None = None) -> Stats:
    """Warm up, then time ``fn`` until both ``min_reps`` calls and ``min_time_s`` seconds are done."""
    warmup = plan.warmup if warmup is None else warmup
    min_reps = plan.min_reps if min_reps is None else min_reps
    max_reps = plan.max_reps if max_reps is None else max_reps
    min_time_s = plan.min_time_s if min_time_s is None else min_time_s
    for _ in range(warmup):
        fn()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_reps and (len(times) < min_reps or time.perf_counter() - start < min_time_s):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return Stats.of(times)


# ---------------------------------------------------------------------------- report


@dataclass
class Report:
    """Rows of the main table, extra tables, and every raw number per section."""

    rows: list[dict] = field(default_factory=list)
    tables: dict[str, dict] = field(default_factory=dict)
    sections: dict[str, Any] = field(default_factory=dict)
    console: Any = None

    def row(self, section: str, what: str, value: str, detail: str = "") -> None:
        self.rows.append({"section": section, "what": what, "value": value, "detail": detail})
        say(self.console, f"  {what}: [bold]{value}[/bold]  {detail}")

    def table(self, name: str, title: str, headers: list[str], rows: list[list[str]]) -> None:
        self.tables[name] = {"title": title, "headers": headers, "rows": rows}


def make_console():
    try:
        from rich.console import Console

        # Off a terminal rich would wrap at 80 columns; the table needs more.
        return Console(highlight=False, width=None if sys.stdout.isatty() else 180)
    except ImportError:  # rich is optional: plain prints
        return None


def say(console, text: str) -> None:
    if console is not None:
        console.print(text)
    else:
        import re

        print(re.sub(r"\[/?[a-z ]+\]", "", text), flush=True)


# ---------------------------------------------------------------------------- machine


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def has_amx() -> bool:
    """Whether bf16 matrix units (AMX) are there.

    ``torch.backends.cpu.get_cpu_capability()`` names the widest vector ISA torch dispatches to
    (``AVX512`` on AMX machines too), so torch's own AMX probe and the CPU flags are asked as well.
    """
    import torch

    cap = str(torch.backends.cpu.get_cpu_capability())
    if "AMX" in cap.upper():
        return True
    probe = getattr(torch.cpu, "_is_amx_tile_supported", None)
    try:
        if probe is not None and probe():
            return True
    except Exception:  # a private probe: absent or failing means "don't know"
        pass
    return "amx_bf16" in _cpu_flags()


def machine_description(threads: int) -> dict[str, Any]:
    import cv2
    import torch

    try:
        import onnxruntime

        ort_version = onnxruntime.__version__
    except ImportError:
        ort_version = "not installed"
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    flags = _cpu_flags()
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "threads_used": threads,
        "memory_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1),
        "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
        "torch": torch.__version__,
        "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "amx": has_amx(),
        "cpu_flags": sorted(f for f in flags if f.startswith(("amx", "avx512_bf16", "avx512_vnni", "avx2"))),
        "onnxruntime": ort_version,
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "git_commit": commit,
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
    }


# ---------------------------------------------------------------------------- shared context


class Context:
    """Arguments, the plan, and things several sections share (built on first use)."""

    def __init__(self, args: argparse.Namespace, report: Report) -> None:
        self.args = args
        self.plan = Plan.quick() if args.quick else Plan.full()
        self.out = Path(args.out)
        self.work = self.out / "work"
        self.work.mkdir(parents=True, exist_ok=True)
        self.cache = self.work / "onnx-cache"
        self.threads = int(args.threads)
        self.report = report
        self.model_dir = Path(args.model)
        self._paper_dir: Path | None = None
        self._clip: dict | None = None
        self.offline_runs: dict[str, dict] = {}

    def card(self):
        """The ``--model`` card (raises when the directory is not a model)."""
        from magsuture.nn.io import read_model_card

        return read_model_card(self.model_dir)

    def model_label(self) -> str:
        card = self.card()
        return f"{self.model_dir.name} ({preset_name(card.config)}, {card.input_size[0]} px)"

    def paper_dir(self) -> Path:
        """An untrained paper network saved as a model directory (random weights, fixed seed).

        Random weights put a large share of the pixels above the mask threshold, and RANSAC
        over them then dominates the frame (~0.7 s in a check); no trained network's mask looks
        like that. The mask logits are pinned near -10 instead (empty masks), so the paper's
        end-to-end time is its network plus the rest with next to no post-processing: a lower
        bound, and the speed-up of ``--model`` over it a conservative one.
        """
        if self._paper_dir is None:
            import torch

            from magsuture.nn.io import save_model
            from magsuture.nn.model import NeedleNet, preset

            path = self.work / "paper-untrained-empty-mask"
            if not (path / "model.yaml").is_file():
                torch.manual_seed(0)
                model = NeedleNet(preset("paper"))
                with torch.no_grad():
                    conv = model.segmentation_head[0]
                    conv.weight.mul_(1e-3)  # same convolution cost, logits ~ -10 +- 0.01
                    conv.bias.fill_(-10.0)
                save_model(model, path, overwrite=True, card={
                    "name": "paper-untrained", "description": "the paper's network with random weights and empty masks, for speed benchmarks only"})
            self._paper_dir = path
        return self._paper_dir

    def clip(self) -> dict:
        """A rendered 1280x1024 category-D clip of ``plan.clip_frames`` frames (reused when present)."""
        if self._clip is None:
            from magsuture.formats.labels import read_labels
            from magsuture.sim.video import labels_path_for, simulate_video

            n = self.plan.clip_frames
            video = self.work / f"clip_D_{n}.mp4"
            labels = labels_path_for(video)
            render_s = math.nan
            if not (video.is_file() and labels.is_file()):
                t0 = time.perf_counter()
                simulate_video(video, category="D", seconds=n / CLIP_FPS, seed=CLIP_SEED, fps=CLIP_FPS, image_size=FRAME_SIZE)
                render_s = time.perf_counter() - t0
            lab = read_labels(labels)
            self._clip = {"video": video, "labels": labels, "frames": int(lab.n_frames), "simulate_s": render_s}
        return self._clip

    def cache_env(self) -> dict[str, str]:
        return {**os.environ, "MSX_CACHE_DIR": str(self.cache), "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}


def preset_name(config) -> str:
    """The :data:`PRESETS` name of a network config (input size aside), else ``custom``."""
    from dataclasses import replace

    from magsuture.nn.model import PRESETS

    for name, p in PRESETS.items():
        if replace(p, input_size=config.input_size, dropout=config.dropout) == config:
            return name
    return "custom"


# ---------------------------------------------------------------------------- 1. rendering


def section_render(ctx: Context) -> dict:
    from magsuture.sim.render import SceneRenderer
    from magsuture.sim.scene import sample_scene

    out: dict[str, Any] = {}
    for k, category in enumerate("AD"):
        scene = sample_scene(category, np.random.default_rng(100 + k), image_size=FRAME_SIZE)
        t0 = time.perf_counter()
        renderer = SceneRenderer(scene, np.random.default_rng(200 + k))
        build_s = time.perf_counter() - t0
        # A needle circling at 5 mm/s (motion blur on), as a driven needle moves.
        radius_mm, speed = 12.0, 5.0
        omega = speed / radius_mm
        state = {"i": 0}

        def frame() -> None:
            t = state["i"] / CLIP_FPS
            state["i"] += 1
            a = omega * t
            centre = (radius_mm * math.cos(a), radius_mm * math.sin(a))
            velocity = (-speed * math.sin(a), speed * math.cos(a))
            renderer.render(centre, a + math.pi / 2, velocity_mm_s=velocity, omega=omega, dt_s=1.0 / CLIP_FPS)

        stats = measure(frame, ctx.plan, min_reps=ctx.plan.render_reps, max_reps=max(ctx.plan.render_reps, ctx.plan.max_reps))
        out[category] = {"stats": asdict(stats), "frames_per_s": stats.per_s, "build_s": build_s}
        ctx.report.row("Rendering", f"SceneRenderer.render, category {category}, 1280x1024", f"{stats.per_s:.0f} frames/s",
                       f"{stats.short()}; target 60 FPS {'met' if stats.per_s >= 60 else 'NOT met'}; scene layers built in {build_s:.1f} s")
    return out


# ---------------------------------------------------------------------------- 2. network


def section_network(ctx: Context) -> dict:
    import torch

    from magsuture.nn.export import TorchRunner, make_runner
    from magsuture.nn.model import NeedleNet, preset

    torch.set_num_threads(ctx.threads)
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {"threads": ctx.threads}
    results: list[tuple[str, Stats, str]] = []

    def run(label: str, runner, size: int, note: str = "") -> Stats:
        x = rng.standard_normal((1, 3, size, size)).astype(np.float32)
        stats = measure(lambda: runner(x), ctx.plan)
        out[label] = {"stats": asdict(stats), "input_size": size, "runner": getattr(runner, "description", ""), "note": note}
        results.append((label, stats, note))
        return stats

    torch.manual_seed(0)
    paper = NeedleNet(preset("paper")).eval()
    base = run("paper 512 px, torch eager fp32", TorchRunner(paper, threads=ctx.threads), 512, "the baseline a user would pick")
    del paper
    errors = {}
    try:
        t0 = time.perf_counter()
        runner = make_runner(ctx.paper_dir(), backend="onnx", threads=ctx.threads, cache_dir=ctx.cache)
        run("paper 512 px, ONNX Runtime fp32", runner, 512, f"export + session {time.perf_counter() - t0:.1f} s (cached after)")
        del runner
    except Exception as exc:  # one variant failing leaves the others
        errors["paper onnx"] = f"{type(exc).__name__}: {exc}"
    card = ctx.card()
    size = card.input_size[0]
    name = ctx.model_label()
    variants = [("torch eager fp32", dict(backend="torch")), ("torch channels-last fp32", dict(backend="torch", channels_last=True))]
    if has_amx():
        variants.append(("torch bf16 autocast (AMX)", dict(backend="torch", bf16=True)))
    variants.append(("ONNX Runtime fp32", dict(backend="onnx")))
    for variant, kw in variants:
        try:
            t0 = time.perf_counter()
            runner = make_runner(ctx.model_dir, threads=ctx.threads, device="cpu", cache_dir=ctx.cache, **kw)
            setup = time.perf_counter() - t0
            run(f"{name}, {variant}", runner, size, f"setup {setup:.1f} s" if kw["backend"] == "onnx" else "")
            del runner
        except Exception as exc:
            errors[variant] = f"{type(exc).__name__}: {exc}"
    try:
        label, stats, note = _int8_variant(ctx, name, size)
        out[label] = {"stats": asdict(stats), "input_size": size, "runner": "onnxruntime int8 QDQ", "note": note}
        results.append((label, stats, note))
    except Exception as exc:  # onnxruntime.quantization missing or failing leaves the others
        errors["ONNX Runtime int8"] = f"{type(exc).__name__}: {exc}"
    if not has_amx():
        out["bf16"] = "skipped: no AMX on this CPU"
    best = None
    for label, stats, note in results:
        ratio = base.p50_ms / stats.p50_ms
        out[label]["speedup_vs_paper_eager"] = ratio
        # int8 is measured as a lever, not offered as a backend: it does not compete for "best".
        if label.startswith(name) and "int8" not in label and (best is None or ratio > best[1]):
            best = (label, ratio)
        ctx.report.row("Network (batch 1)", label, f"{fmt_ms(stats.p50_ms)} ms/frame",
                       f"p95 {fmt_ms(stats.p95_ms)} ms; {ratio:.2f}x vs paper eager{'; ' + note if note else ''}")
    if best is not None:
        out["best"] = {"variant": best[0], "speedup": best[1], "goal_6x_met": best[1] >= 6.0}
        ctx.report.row("Network (batch 1)", "best --model variant vs paper eager", f"{best[1]:.1f}x",
                       f"{best[0]}; issue goal >= 6x {'met' if best[1] >= 6 else 'NOT met'}")
    if not has_amx():
        ctx.report.row("Network (batch 1)", "bf16 autocast", "skipped", "no AMX on this CPU")
    for variant, err in errors.items():
        ctx.report.row("Network (batch 1)", f"{variant}: error", "failed", err)
    out["errors"] = errors
    return out


def _int8_variant(ctx: Context, name: str, size: int) -> tuple[str, Stats, str]:
    """The model's ONNX export quantised to int8 (static QDQ, per-channel), calibrated on 16 frames of
    the benchmark clip; its time, and its mask IoU against fp32 on 16 later frames (the accuracy cost)."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    from magsuture.formats.labels import read_labels
    from magsuture.localize.paper.preprocess import Preprocessor
    from magsuture.nn.export import OnnxRunner, _onnx_for
    from magsuture.video import VideoFileSource

    clip = ctx.clip()
    pre = Preprocessor(read_labels(clip["labels"]).dish, size)
    with VideoFileSource(clip["video"]) as src:
        frames = [pre(f.image).batch for f in src if f.index % 10 == 0][:32]
    calibration, held_out = frames[:16], frames[16:]

    class _Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(calibration)

        def get_next(self):
            batch = next(self._it, None)
            return None if batch is None else {"image": batch}

    fp32_path = _onnx_for(Path(ctx.model_dir), cache_dir=ctx.cache)
    int8_path = ctx.work / "model_int8.onnx"
    t0 = time.perf_counter()
    quantize_static(str(fp32_path), str(int8_path), _Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    quant_s = time.perf_counter() - t0
    fp32, int8 = OnnxRunner(fp32_path, threads=ctx.threads), OnnxRunner(int8_path, threads=ctx.threads)
    inter = union = 0
    for batch in held_out:
        a, b = fp32(batch)[0] > 0.5, int8(batch)[0] > 0.5
        inter += int(np.sum(a & b))
        union += int(np.sum(a | b))
    iou = inter / union if union else float("nan")
    x = held_out[0] if held_out else calibration[0]
    stats = measure(lambda: int8(x), ctx.plan)
    return (f"{name}, ONNX Runtime int8 (static QDQ)", stats,
            f"mask IoU vs fp32 {iou:.3f} on {len(held_out)} frames not used to calibrate; quantisation {quant_s:.1f} s")


# ---------------------------------------------------------------------------- 3. offline localization


def _vm_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return -1


def worker_localize(spec: dict) -> dict:
    """In a fresh process: ``localize_video`` on one clip; speed, stage latencies and peak memory."""
    from magsuture.formats.labels import read_labels
    from magsuture.formats.poses import read_poses
    from magsuture.localize.config import LocalizerConfig
    from magsuture.localize.offline import localize_video
    from magsuture.nn.export import make_runner
    from magsuture.nn.io import read_model_card

    model_dir = Path(spec["model"])
    card = read_model_card(model_dir)
    size = card.input_size[0]
    dish = read_labels(spec["labels"]).dish
    runner = make_runner(model_dir, backend=spec.get("backend", "auto"), threads=spec["threads"], device=spec.get("device", "cpu"),
                         cache_dir=spec.get("cache_dir"))
    runner(np.zeros((1, 3, size, size), np.float32))  # the runtime's first call allocates
    roi_px = spec.get("roi_px")
    roi_runner = None
    if roi_px:
        roi_runner = make_runner(model_dir, backend=spec.get("backend", "auto"), threads=spec["threads"], device=spec.get("device", "cpu"),
                                 cache_dir=spec.get("cache_dir"), input_size=(roi_px, roi_px))
        roi_runner(np.zeros((1, 3, roi_px, roi_px), np.float32))
    config = LocalizerConfig(input_size=size, roi_px=roi_px)
    rss_setup_kb = _vm_kb("VmRSS")
    hwm_setup_kb = _vm_kb("VmHWM")
    try:  # reset the peak (Linux >= 4.0) so VmHWM afterwards is the loop's own peak
        Path("/proc/self/clear_refs").write_text("5")
        reset = True
    except OSError:
        reset = False
    t0 = time.perf_counter()
    summary = localize_video(spec["video"], spec["out"], dish=dish, runner=runner, config=config, stop=spec.get("stop"),
                             model_name=str(model_dir), rng=np.random.default_rng(0), batch_size=int(spec.get("batch_size", 1)),
                             roi_runner=roi_runner)
    wall_s = time.perf_counter() - t0
    hwm_loop_kb = _vm_kb("VmHWM")
    poses = read_poses(spec["out"])
    # Accuracy beside speed: the paper's centre RMS (over detections within 5 mm of the label) on this clip.
    labels = read_labels(spec["labels"])
    frames_idx = np.asarray(poses["frame"], dtype=int)
    labelled = frames_idx < len(labels.center_px)  # a looped long clip has labels for its first pass only
    truth_mm = dish.px_to_mm(np.asarray(labels.center_px, dtype=float)[frames_idx[labelled]])
    err = np.full(len(frames_idx), np.nan)
    err[labelled] = np.linalg.norm(np.asarray(poses["center_mm"], dtype=float)[labelled] - truth_mm, axis=1)
    det = np.asarray(poses["detected"], dtype=bool) & np.isfinite(err)
    good = det & (err <= 5.0)
    centre_rms = float(np.sqrt(np.mean(err[good] ** 2))) if good.any() else math.nan
    incorrect_pct = 100.0 * float(np.sum(det & ~good)) / max(int(labelled.sum()), 1)
    names = list(poses.attrs.get("stage_names") or [])
    ms = np.asarray(poses["stage_ms"], dtype=float).reshape(len(poses), -1)
    stages = {n: asdict(Stats.of(ms[:, i])) for i, n in enumerate(names)}
    total_i = names.index("total") if "total" in names else None
    mean_total = float(ms[:, total_i].mean()) if total_i is not None and len(ms) else math.nan
    frames = int(summary.frames)
    return {
        "frames": frames,
        "wall_s": wall_s,
        "frames_per_s": frames / wall_s if wall_s > 0 else math.nan,
        "ms_per_frame": 1e3 * wall_s / max(frames, 1),
        "localizer_mean_ms": mean_total,
        "decode_write_other_ms": 1e3 * wall_s / max(frames, 1) - mean_total,
        "detected": int(summary.detected),
        "status_counts": summary.status_counts,
        "stage_names": names,
        "stages": stages,
        "runner": getattr(runner, "description", type(runner).__name__),
        "input_size": size,
        "centre_rms_mm": centre_rms,
        "incorrect_pct": incorrect_pct,
        "roi_frames": int(summary.roi_frames),
        "rss_after_setup_mb": rss_setup_kb / 1024,
        "peak_rss_setup_mb": hwm_setup_kb / 1024,
        "peak_rss_loop_mb": hwm_loop_kb / 1024 if reset else math.nan,
        "peak_rss_process_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "peak_reset": reset,
    }


def run_worker(ctx: Context, spec: dict, timeout_s: float) -> dict:
    """Run :func:`worker_localize` in a subprocess (isolated memory and thread settings)."""
    spec_path = ctx.work / f"spec_{spec['tag']}.json"
    result_path = ctx.work / f"result_{spec['tag']}.json"
    result_path.unlink(missing_ok=True)
    spec = {**spec, "result": str(result_path), "cache_dir": str(ctx.cache)}
    spec_path.write_text(json.dumps(spec, default=str))
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(spec_path)], cwd=REPO,
                          env=ctx.cache_env(), capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0 or not result_path.is_file():
        lines = (proc.stderr or proc.stdout or "").strip().splitlines()
        raise RuntimeError(f"worker '{spec['tag']}' exited {proc.returncode}: {lines[-1] if lines else 'no output'}")
    return json.loads(result_path.read_text())


def _num(x: Any) -> float:
    """A number from a worker's JSON (NaN travels as null)."""
    return math.nan if x is None else float(x)


def _offline_rows(ctx: Context, label: str, res: dict) -> None:
    stages = res["stages"]
    net = stages.get("network", {}).get("p50_ms", math.nan)
    ctx.report.row("localize-video (1280x1024, category D)", label, f"{res['frames_per_s']:.1f} frames/s",
                   f"{res['frames']} frames, {fmt_ms(res['ms_per_frame'])} ms/frame; network p50 {fmt_ms(net)} ms; "
                   f"decode+write+other {fmt_ms(res['decode_write_other_ms'])} ms; {res['detected']}/{res['frames']} detected; "
                   f"centre RMS {_num(res.get('centre_rms_mm')):.2f} mm, {_num(res.get('incorrect_pct')):.0f}% incorrect (> 5 mm)"
                   + (f"; {res['roi_frames']} frames from the region of interest" if res.get("roi_frames") else "") + f"; {res['runner']}")


def section_offline(ctx: Context) -> dict:
    from magsuture.video import VideoFileSource

    clip = ctx.clip()
    out: dict[str, Any] = {"clip": {k: str(v) if isinstance(v, Path) else v for k, v in clip.items()}}
    if math.isfinite(clip["simulate_s"]):
        ctx.report.row("localize-video (1280x1024, category D)", "simulate_video (render + drive + mp4v encode)",
                       f"{clip['frames'] / clip['simulate_s']:.0f} frames/s", f"{clip['frames']} frames in {clip['simulate_s']:.1f} s")
    t0 = time.perf_counter()
    n = 0
    with VideoFileSource(clip["video"]) as src:
        for _ in src:
            n += 1
    decode_s = time.perf_counter() - t0
    out["decode"] = {"frames": n, "seconds": decode_s, "frames_per_s": n / decode_s}
    ctx.report.row("localize-video (1280x1024, category D)", "decode only (mp4v, OpenCV)", f"{n / decode_s:.0f} frames/s",
                   f"{1e3 * decode_s / max(n, 1):.2f} ms/frame")
    errors = {}
    runs = [
        ("model", ctx.model_dir, None, ctx.model_label, {}),
        ("model_batch4", ctx.model_dir, None, lambda: f"{ctx.model_label()}, --batch 4", {"batch_size": 4}),
        ("model_roi128", ctx.model_dir, None, lambda: f"{ctx.model_label()}, --roi 128", {"roi_px": 128}),
        ("paper", None, ctx.plan.paper_offline_frames, lambda: "paper network (random weights, empty masks, 512 px)", {}),
    ]
    for tag, model, stop, label_fn, options in runs:
        try:
            if model is not None:
                ctx.card()
            model = model or ctx.paper_dir()
            frames = clip["frames"] if stop is None else min(stop, clip["frames"])
            res = run_worker(ctx, {"tag": f"offline_{tag}", "model": str(model), "video": str(clip["video"]), "labels": str(clip["labels"]),
                                   "out": str(ctx.work / f"offline_{tag}.poses.h5"), "threads": ctx.threads, "stop": stop, **options},
                             timeout_s=120 + 2.0 * frames)
            label = label_fn()
            out[tag] = {"label": label, **res}
            ctx.offline_runs[tag] = res
            _offline_rows(ctx, f"{label}, {'all' if stop is None else 'first'} {res['frames']} frames", res)
        except Exception as exc:
            errors[tag] = f"{type(exc).__name__}: {exc}"
            ctx.report.row("localize-video (1280x1024, category D)", f"{tag}: error", "failed", errors[tag])
    if "model" in out and "paper" in out:
        ratio = out["model"]["frames_per_s"] / out["paper"]["frames_per_s"]
        out["speedup_vs_paper"] = ratio
        fps = out["model"]["frames_per_s"]
        ctx.report.row("localize-video (1280x1024, category D)", "--model vs paper network, end to end", f"{ratio:.1f}x",
                       f"issue target >= 30 frames/s on 2 cores ({ctx.threads} threads here) {'met' if fps >= 30 else 'NOT met'} ({fps:.1f})")
    names = next((r["stage_names"] for r in (out.get("model"), out.get("paper")) if r), [])
    if names:
        rows = []
        for s in names:
            cells = [s]
            for tag in ("model", "paper"):
                st = out.get(tag, {}).get("stages", {}).get(s)
                cells += [fmt_ms(st["p50_ms"]), fmt_ms(st["p95_ms"])] if st else ["-", "-"]
            rows.append(cells)
        rows.append(["decode + write + other (mean)"] + [c for tag in ("model", "paper") for c in
                     ([fmt_ms(out[tag]["decode_write_other_ms"]), ""] if tag in out else ["-", "-"])])
        ctx.report.table("offline_stages", "localize-video per-stage latency (ms, from the poses file's stage_ms)",
                         ["stage", "--model p50", "--model p95", "paper p50", "paper p95"], rows)
    out["errors"] = errors
    return out


# ---------------------------------------------------------------------------- 4. post-processing


def noisy_mask(rng: np.random.Generator, n_points: int, size: int = 512) -> np.ndarray:
    """A network-like mask: a needle bar (~141 x 4.3 px), false-positive blobs and speckle."""
    import cv2

    mask = np.zeros((size, size), np.uint8)
    c, half, ang = np.array([size * 0.52, size * 0.48]), 70.5, math.radians(30.0)
    d = np.array([math.cos(ang), math.sin(ang)])
    cv2.line(mask, tuple(np.round(c - half * d).astype(int)), tuple(np.round(c + half * d).astype(int)), 1, thickness=4)
    yy, xx = np.mgrid[:size, :size]
    disc = (xx - size / 2) ** 2 + (yy - size / 2) ** 2 <= (0.48 * size) ** 2
    needle = int(mask.sum())
    speckle = max(0, int(0.1 * (n_points - needle)))
    blobs = max(0, n_points - needle - speckle)
    if blobs:
        field_ = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), 5.0)
        field_[~disc | (mask > 0)] = -np.inf
        thr = np.sort(field_.ravel())[::-1][blobs - 1]
        mask[field_ >= thr] = 1
    free = np.flatnonzero((mask.ravel() == 0) & disc.ravel())
    mask.ravel()[rng.choice(free, size=min(speckle, free.size), replace=False)] = 1
    return mask.astype(bool)


def section_postprocess(ctx: Context) -> dict:
    from magsuture.geometry import DishCalibration, NEEDLE_DIAMETER_MM
    from magsuture.localize.paper.clusters import cluster_mask, n_min_from_width
    from magsuture.localize.config import LocalizerConfig
    from magsuture.localize.pipeline import analyse_mask
    from magsuture.localize.paper.preprocess import NetGeometry
    from magsuture.localize.paper.ransac import fit_line_ransac

    config = LocalizerConfig()
    dish = DishCalibration(center_px=(639.5, 511.5), radius_px=500.0, image_size=FRAME_SIZE)
    geometry = NetGeometry.around(dish, 512)
    n_min = n_min_from_width(geometry.length_mm_to_net_px(NEEDLE_DIAMETER_MM), config.n_min_factor)
    rng = np.random.default_rng(7)
    out: dict[str, Any] = {"n_min": n_min}
    for target in (1500, 13000):
        mask = noisy_mask(rng, target)
        n = int(mask.sum())
        res: dict[str, Any] = {"points": n}
        kw = dict(eps=config.dbscan_eps, min_samples=config.dbscan_min_samples, min_cluster_size=n_min)
        grid = measure(lambda: cluster_mask(mask, method="grid", **kw), ctx.plan)
        skl = measure(lambda: cluster_mask(mask, method="sklearn", **kw), ctx.plan, warmup=1,
                      min_reps=ctx.plan.sklearn_reps, max_reps=ctx.plan.sklearn_reps, min_time_s=0)
        a, b = cluster_mask(mask, method="grid", **kw), cluster_mask(mask, method="sklearn", **kw)
        # The two may differ only in border points between clusters (clusters.py).
        same = a.n_clusters == b.n_clusters and len(a.points) == len(b.points)
        moved = int(np.abs(np.sort(a.sizes) - np.sort(b.sizes)).sum()) // 2 if same else -1
        agree = f"same {a.n_clusters} clusters, {moved} border points assigned differently" if same else f"DIFFERENT: {a.n_clusters} vs {b.n_clusters} clusters"
        res.update(grid=asdict(grid), sklearn=asdict(skl), same_clusters=same, border_points_moved=moved, clusters=a.n_clusters)
        ctx.report.row("Post-processing (512 px mask)", f"DBSCAN grid, {n:,} points", f"{fmt_ms(grid.p50_ms)} ms",
                       f"p95 {fmt_ms(grid.p95_ms)} ms; {a.n_clusters} clusters kept (N_min {n_min})")
        ctx.report.row("Post-processing (512 px mask)", f"DBSCAN scikit-learn, {n:,} points", f"{fmt_ms(skl.p50_ms)} ms",
                       f"p95 {fmt_ms(skl.p95_ms)} ms; grid {skl.p50_ms / grid.p50_ms:.0f}x faster; {agree}")
        prob = mask.astype(np.float32) * 0.9
        bits = np.array([0.9, 0.1, 0.9, 0.9], np.float32)
        whole = measure(lambda: analyse_mask(prob, bits, geometry, config, rng=np.random.default_rng(0)), ctx.plan)
        res["analyse_mask"] = asdict(whole)
        ctx.report.row("Post-processing (512 px mask)", f"whole mask -> pose (analyse_mask), {n:,} points", f"{fmt_ms(whole.p50_ms)} ms",
                       f"p95 {fmt_ms(whole.p95_ms)} ms")
        if target == 1500:
            pts = a.points
            ransac_rng = np.random.default_rng(1)
            fit = measure(lambda: fit_line_ransac(pts, residual_threshold=config.ransac_residual_threshold, max_trials=config.ransac_max_trials,
                                                  min_inliers=n_min, rng=ransac_rng), ctx.plan)
            line = fit_line_ransac(pts, residual_threshold=config.ransac_residual_threshold, max_trials=config.ransac_max_trials,
                                   min_inliers=n_min, rng=np.random.default_rng(1))
            res["ransac_numpy"] = asdict(fit)
            ctx.report.row("Post-processing (512 px mask)", f"RANSAC numpy, {len(pts):,} clustered points", f"{fmt_ms(fit.p50_ms)} ms",
                           f"p95 {fmt_ms(fit.p95_ms)} ms; {line.n_inliers} inliers, {line.n_trials} trials")
            try:
                from sklearn.linear_model import RANSACRegressor

                x, y = pts[:, :1].astype(float), pts[:, 1].astype(float)
                skr = measure(lambda: RANSACRegressor(min_samples=2, residual_threshold=config.ransac_residual_threshold,
                                                      max_trials=config.ransac_max_trials, random_state=0).fit(x, y),
                              ctx.plan, warmup=1, min_reps=ctx.plan.sklearn_reps, max_reps=ctx.plan.sklearn_reps, min_time_s=0)
                res["ransac_sklearn"] = asdict(skr)
                ctx.report.row("Post-processing (512 px mask)", f"RANSAC scikit-learn (context), {len(pts):,} points", f"{fmt_ms(skr.p50_ms)} ms",
                               f"p95 {fmt_ms(skr.p95_ms)} ms; numpy {skr.p50_ms / fit.p50_ms:.0f}x faster")
            except Exception as exc:
                res["ransac_sklearn"] = f"{type(exc).__name__}: {exc}"
        out[str(target)] = res
    out["endnet"] = _endnet_rows(ctx, rng)
    return out


def _endnet_rows(ctx: Context, rng: np.random.Generator) -> dict:
    """The tip/tail call on a frame: two end patches and EndNet in numpy, against the same net in torch."""
    import torch

    from magsuture.localize.rescue.polarity import PATCH_COLS, call_tip, end_patch, endnet_logits, load_endnet
    from magsuture.nn.endnet import EndNet

    weights = load_endnet()
    if weights is None:
        return {"skipped": "no shipped EndNet weights"}
    frame = rng.integers(0, 255, (FRAME_SIZE[1], FRAME_SIZE[0], 3), dtype=np.uint8)
    ends = np.array([[500.0, 500.0], [760.0, 600.0]])
    ppm = 11.8
    numpy_call = measure(lambda: call_tip(frame, ends, ppm, net=weights), ctx.plan)
    net = EndNet(PATCH_COLS).eval()
    net.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
    patches = torch.from_numpy(np.stack([end_patch(frame, ends[0], ends[0] - ends[1], ppm), end_patch(frame, ends[1], ends[1] - ends[0], ppm)]))

    def torch_forward():
        with torch.inference_mode():
            return net(patches)

    torch_net = measure(torch_forward, ctx.plan)
    x = patches.numpy()
    numpy_net = measure(lambda: endnet_logits(weights, x), ctx.plan)
    ctx.report.row("Post-processing (512 px mask)", "tip/tail call (2 end patches + EndNet in numpy)", f"{fmt_ms(numpy_call.p50_ms)} ms",
                   f"p95 {fmt_ms(numpy_call.p95_ms)} ms; the net alone: numpy {fmt_ms(numpy_net.p50_ms)} ms, "
                   f"torch eager ({torch.get_num_threads()} threads) {fmt_ms(torch_net.p50_ms)} ms")
    return {"numpy_call": asdict(numpy_call), "numpy_forward": asdict(numpy_net), "torch_forward": asdict(torch_net)}


# ---------------------------------------------------------------------------- 5. memory


def section_memory(ctx: Context) -> dict:
    from magsuture.video import VideoFileSource, VideoWriter

    ctx.card()  # fail before writing a long clip for a model that is not there
    clip = ctx.clip()
    factor = ctx.plan.memory_factor
    long_video = ctx.work / f"clip_D_{clip['frames']}x{factor}.mp4"
    long_labels = long_video.with_name(long_video.stem + ".labels.h5")
    if not long_video.is_file():
        with VideoFileSource(clip["video"]) as src:
            fps, size = src.info.fps, src.info.size
        with VideoWriter(long_video, fps, size) as writer:
            for _ in range(factor):
                with VideoFileSource(clip["video"]) as src:
                    for frame in src:
                        writer.write(frame.image)
    if not long_labels.exists():
        long_labels.symlink_to(Path(clip["labels"]).resolve())  # the worker reads only the dish from it
    short = ctx.offline_runs.get("model")
    base = {"model": str(ctx.model_dir), "labels": str(clip["labels"]), "threads": ctx.threads, "stop": None}
    if short is None:
        short = run_worker(ctx, {**base, "tag": "memory_short", "video": str(clip["video"]), "out": str(ctx.work / "memory_short.poses.h5")},
                           timeout_s=120 + 2.0 * clip["frames"])
    long = run_worker(ctx, {**base, "tag": "memory_long", "video": str(long_video), "out": str(ctx.work / "memory_long.poses.h5")},
                      timeout_s=300 + 2.0 * clip["frames"] * factor)
    key = "peak_rss_loop_mb" if short.get("peak_reset") and long.get("peak_reset") else "peak_rss_process_mb"
    growth = long[key] - short[key]
    flat = growth <= max(20.0, 0.05 * short[key])
    out = {"short": short, "long": long, "measure": key, "growth_mb": growth, "flat": flat}
    what = "peak RSS during the loop" if key == "peak_rss_loop_mb" else "peak RSS of the process"
    for tag, res in (("short", short), ("long", long)):
        ctx.report.row("Memory (localize-video, --model)", f"{res['frames']} frames ({tag})", f"{res[key]:.0f} MB",
                       f"{what}; process peak {res['peak_rss_process_mb']:.0f} MB, after setup {res['rss_after_setup_mb']:.0f} MB; "
                       f"{res['frames_per_s']:.1f} frames/s")
    ctx.report.row("Memory (localize-video, --model)", f"growth for {factor}x the frames", f"{growth:+.0f} MB",
                   "flat in video length" if flat else "NOT flat: memory grows with the video")
    return out


# ---------------------------------------------------------------------------- 6. training


def section_training(ctx: Context) -> dict:
    import torch

    from magsuture.nn.losses import needle_loss
    from magsuture.nn.model import NeedleNet, preset

    torch.set_num_threads(ctx.threads)
    amx = has_amx()
    configs = []
    try:
        card = ctx.card()
        configs.append((f"{ctx.model_dir.name} ({preset_name(card.config)})", card.config, card.input_size[0]))
    except Exception as exc:
        ctx.report.row("Training (batch 4)", "--model preset: error", "failed", f"{type(exc).__name__}: {exc}")
    if ctx.plan.train_paper512:
        configs.append(("paper", preset("paper"), 512))
    else:
        ctx.report.row("Training (batch 4)", "paper 512 px", "skipped", "--quick: 4-9 s a step on 2 cores; measured in the full run")
    configs.append(("paper", preset("paper", input_size=256), 256))
    out: dict[str, Any] = {"amx": amx, "batch": 4}
    if not amx:
        out["bf16"] = "skipped: no AMX on this CPU"
    g = torch.Generator().manual_seed(0)
    seen = set()
    for name, config, size in configs:
        key = (config, size)
        if key in seen:
            continue
        seen.add(key)
        torch.manual_seed(0)
        model = NeedleNet(config).train()
        optimizer = torch.optim.RMSprop(model.parameters(), lr=3e-4)  # msx train's optimiser
        x = torch.randn(4, 3, size, size, generator=g)
        y_mask = (torch.rand(4, 1, size, size, generator=g) > 0.98).float()
        y_bits = (torch.rand(4, 4, generator=g) > 0.5).float()
        steps = ctx.plan.train_steps_paper512 if (name == "paper" and size == 512) else ctx.plan.train_steps
        for precision in (["fp32", "bf16"] if amx else ["fp32"]):
            def step() -> None:
                optimizer.zero_grad(set_to_none=True)
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                    mask_logits, bits_logits = model.forward_logits(x)
                needle_loss(mask_logits.float(), bits_logits.float(), y_mask, y_bits).total.backward()
                optimizer.step()

            stats = measure(step, ctx.plan, warmup=ctx.plan.train_warmup, min_reps=steps, max_reps=steps, min_time_s=0)
            label = f"{name} {size} px, {precision}"
            out[label] = {"stats": asdict(stats), "images_per_s": 4e3 / stats.p50_ms}
            ctx.report.row("Training (batch 4)", label, f"{4e3 / stats.p50_ms:.1f} images/s",
                           f"{stats.p50_ms / 1e3:.2f} s/step (p50 of {stats.n}; p95 {stats.p95_ms / 1e3:.2f} s)")
        del model, optimizer
    if not amx:
        ctx.report.row("Training (batch 4)", "bf16 autocast", "skipped", "no AMX on this CPU")
    return out


# ---------------------------------------------------------------------------- 7. servo


def _msx(ctx: Context, *args: str, timeout_s: float, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "magsuture_cli.main", *map(str, args)], cwd=REPO, env=ctx.cache_env(),
                          capture_output=True, text=True, timeout=timeout_s)
    if check and proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-6:]
        raise RuntimeError(f"msx {' '.join(map(str, args[:2]))} exited {proc.returncode}: " + " | ".join(tail))
    return proc


def section_servo(ctx: Context) -> dict:
    from magsuture.formats.servo_log import read_servo_log
    from magsuture.metrics.servo import timing_summary, tracking_summary

    path = ctx.work / "servo_path.yaml"
    _msx(ctx, "plan-path", "running", "--tissue-center", "0", "0", "--tissue-angle", "90", "--passes", "3", "--bite", "4",
         "--spacing", "4", "--speed", "1.0", "--out", path, timeout_s=120)
    seconds = ctx.plan.servo_seconds
    # A long stale timeout keeps a run going through frames without a localization (an
    # untrained or weak model): this section times the loop, it does not judge the model.
    runs = [("ground-truth localizer", ["--localizer", "truth"]),
            ("network localizer (--model, category D, rendered)", ["--localizer", "network", "--model", ctx.model_dir, "--category", "D",
                                                                    "--threads", str(ctx.threads), "--set", f"safety.stale_timeout_s={seconds + 5:g}"])]
    out: dict[str, Any] = {"seconds": seconds, "rate_hz": 30.0}
    table_rows: list[list[str]] = []
    for label, extra in runs:
        tag = "truth" if "truth" in extra else "network"
        log_path = ctx.work / f"servo_{tag}.h5"
        log_path.unlink(missing_ok=True)
        try:
            t0 = time.perf_counter()
            proc = _msx(ctx, "servo", "--sim", "--set", "sim.plant=ideal", "--path", path, "--log", log_path, "--set", "loop.rate_hz=30",
                        "--seconds", f"{seconds:g}", *extra, timeout_s=120 + 60 * seconds, check=False)
            wall = time.perf_counter() - t0
            if not log_path.is_file():
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-6:]
                raise RuntimeError(f"msx servo exited {proc.returncode} without a log: " + " | ".join(tail))
            log = read_servo_log(log_path)
            timing, tracking = timing_summary(log), tracking_summary(log)
            # A safety stop still leaves a valid log of every tick run: time those, and say so.
            stopped = "" if proc.returncode == 0 else f"; stopped early ({tracking.stop}) after {tracking.duration_s:.1f} s"
            out[tag] = {"timing": asdict(timing), "tip_rms_true_mm": tracking.rms_true_mm, "detected_fraction": tracking.detected_fraction,
                        "stop": tracking.stop, "exit_code": proc.returncode, "wall_s": wall}
            ctx.report.row("Servo loop (msx servo --sim, ideal plant, 30 Hz)", label,
                           f"{fmt_ms(timing.p50_ms['total'])} ms/tick",
                           f"p95 {fmt_ms(timing.p95_ms['total'])} ms; {timing.deadline_misses}/{timing.ticks} deadline misses "
                           f"({fmt_ms(timing.period_ms)} ms period); tip RMS {tracking.rms_true_mm:.3f} mm; "
                           f"localized {100 * tracking.detected_fraction:.0f}% of ticks{stopped}")
            table_rows += [[label, s, fmt_ms(timing.p50_ms[s]), fmt_ms(timing.p95_ms[s]), fmt_ms(timing.max_ms[s])]
                           for s in [*timing.stage_names, "total"]]
        except Exception as exc:
            out[tag] = {"error": f"{type(exc).__name__}: {exc}"}
            ctx.report.row("Servo loop (msx servo --sim, ideal plant, 30 Hz)", f"{label}: error", "failed", out[tag]["error"])
    if table_rows:
        ctx.report.table("servo_stages", f"Servo loop per-stage latency (ms), {seconds:g} s at 30 Hz, ideal plant",
                         ["localizer", "stage", "p50", "p95", "max"], table_rows)
    return out


# ---------------------------------------------------------------------------- 8. GPU


def section_gpu(ctx: Context) -> dict:
    import torch

    if not torch.cuda.is_available():
        ctx.report.row("GPU", "CUDA", "none", "no GPU on this machine")
        return {"available": False}
    from magsuture.nn.export import TorchRunner, make_runner
    from magsuture.nn.model import NeedleNet, preset

    out: dict[str, Any] = {"available": True, "device": torch.cuda.get_device_name(0)}
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    candidates = [("paper 512 px, eager fp32", lambda: TorchRunner(NeedleNet(preset("paper")), device="cuda"), 512),
                  ("paper 512 px, eager bf16 autocast", lambda: TorchRunner(NeedleNet(preset("paper")), device="cuda", bf16=True), 512)]
    try:
        size = ctx.card().input_size[0]
        candidates.append((f"{ctx.model_label()}, eager fp32", lambda: make_runner(ctx.model_dir, backend="torch", device="cuda"), size))
    except Exception as exc:
        out["model_error"] = f"{type(exc).__name__}: {exc}"
    for label, build, size in candidates:
        runner = build()
        x = rng.standard_normal((1, 3, size, size)).astype(np.float32)
        stats = measure(lambda: runner(x), ctx.plan)  # the runner copies back to the host: synchronised
        out[label] = asdict(stats)
        ctx.report.row(f"GPU ({out['device']})", label, f"{fmt_ms(stats.p50_ms)} ms/frame", f"p95 {fmt_ms(stats.p95_ms)} ms")
    clip = ctx.clip()
    res = run_worker(ctx, {"tag": "gpu_offline", "model": str(ctx.model_dir), "video": str(clip["video"]), "labels": str(clip["labels"]),
                           "out": str(ctx.work / "gpu_offline.poses.h5"), "threads": ctx.threads, "stop": None, "backend": "torch",
                           "device": "cuda"}, timeout_s=120 + clip["frames"])
    out["offline"] = res
    ctx.report.row(f"GPU ({out['device']})", f"localize-video, {ctx.model_label()}", f"{res['frames_per_s']:.1f} frames/s",
                   f"{res['frames']} frames; network p50 {fmt_ms(res['stages'].get('network', {}).get('p50_ms', math.nan))} ms")
    return out


# ---------------------------------------------------------------------------- output


def write_markdown(path: Path, machine: dict, report: Report, args: argparse.Namespace, elapsed_s: float) -> None:
    esc = lambda s: str(s).replace("|", "\\|")
    lines = [
        f"Measured {machine['date']} with `python benchmarks/run.py {' '.join(args.argv)}` "
        f"({'quick mode: few repetitions, short clips' if args.quick else 'full mode'}; {elapsed_s / 60:.1f} min).",
        "",
        f"- CPU: {machine['cpu']}, {machine['cores']} cores ({machine['cores_usable']} usable), {machine['memory_gb']} GB; "
        f"torch CPU capability {machine['torch_cpu_capability']}, AMX {'yes' if machine['amx'] else 'no'} "
        f"(flags: {', '.join(machine['cpu_flags']) or 'none'}); load average at start {machine['load_average_at_start']}",
        f"- torch {machine['torch']}, onnxruntime {machine['onnxruntime']}, OpenCV {machine['opencv']}, numpy {machine['numpy']}, "
        f"Python {machine['python']}; {machine['threads_used']} threads, OPENBLAS_NUM_THREADS={machine['OPENBLAS_NUM_THREADS']}; "
        f"GPU: {machine['cuda'] or 'none'}; commit {machine['git_commit'] or 'unknown'}",
        "",
        "| Section | Measurement | Result | Detail |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| {esc(r['section'])} | {esc(r['what'])} | {esc(r['value'])} | {esc(r['detail'])} |" for r in report.rows]
    for t in report.tables.values():
        lines += ["", f"{t['title']}:", "", "| " + " | ".join(t["headers"]) + " |", "|" + " --- |" * len(t["headers"])]
        lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in t["rows"]]
    path.write_text("\n".join(lines) + "\n")


def print_table(console, report: Report) -> None:
    if console is None:
        for r in report.rows:
            print(f"{r['section']:<40} {r['what']:<60} {r['value']:>16}  {r['detail']}")
        for t in report.tables.values():
            print(f"\n{t['title']}")
            print("  ".join(t["headers"]))
            for row in t["rows"]:
                print("  ".join(row))
        return
    from rich.table import Table

    table = Table(title="msx benchmarks", show_lines=False)
    for h in ("Section", "Measurement", "Result", "Detail"):
        table.add_column(h, overflow="fold")
    last = None
    for r in report.rows:
        table.add_row(r["section"] if r["section"] != last else "", r["what"], r["value"], r["detail"])
        last = r["section"]
    console.print(table)
    for t in report.tables.values():
        sub = Table(title=t["title"])
        for h in t["headers"]:
            sub.add_column(h)
        for row in t["rows"]:
            sub.add_row(*row)
        console.print(sub)


def _json_default(o):
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def _finite(o):
    """NaN and infinity as null: results.json stays strict JSON."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Measure msx's speed and memory; write results.json and results.md.")
    parser.add_argument("--model", help="model directory to benchmark (e.g. models/msx-fast-sim)")
    parser.add_argument("--out", help="folder for results.json, results.md and the work files")
    parser.add_argument("--quick", action="store_true", help="few repetitions and short clips (~1-2 min) instead of the full run (~10-15 min)")
    parser.add_argument("--only", default="", help=f"comma-separated sections to run, of: {', '.join(SECTIONS)} [default: all]")
    parser.add_argument("--threads", type=int, default=2, help="intra-op threads of torch and ONNX Runtime (default 2)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if args.worker:
        spec = json.loads(Path(args.worker).read_text())
        result = worker_localize(spec)
        Path(spec["result"]).write_text(json.dumps(_finite(result), default=_json_default))
        return 0
    if not args.model or not args.out:
        parser.error("--model and --out are required")
    only = [s.strip() for s in args.only.split(",") if s.strip()] or list(SECTIONS)
    unknown = sorted(set(only) - set(SECTIONS))
    if unknown:
        parser.error(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    from magsuture.errors import MsxError

    console = make_console()
    report = Report(console=console)
    ctx = Context(args, report)
    started = time.perf_counter()
    machine = machine_description(ctx.threads)
    say(console, f"[bold]msx benchmarks[/bold] ({'quick' if args.quick else 'full'}): {machine['cpu']}, {machine['cores']} cores, "
                 f"torch {machine['torch']} ({machine['torch_cpu_capability']}, AMX {'yes' if machine['amx'] else 'no'}), "
                 f"onnxruntime {machine['onnxruntime']}, OpenCV {machine['opencv']}; model {args.model}")
    busy = machine["load_average_at_start"][0]
    if busy > 0.5:
        say(console, f"[yellow]warning: load average {busy:.2f} at start: other work shares the CPUs and slows multi-threaded torch "
                     "badly (its threads wait on each other); numbers from a busy machine are not the machine's[/yellow]")
    functions = {"render": section_render, "network": section_network, "offline": section_offline, "postprocess": section_postprocess,
                 "memory": section_memory, "training": section_training, "servo": section_servo, "gpu": section_gpu}
    for name in SECTIONS:
        if name not in only:
            continue
        say(console, f"\n[bold cyan]== {name}[/bold cyan]")
        t0 = time.perf_counter()
        try:
            data = functions[name](ctx)
            report.sections[name] = {"ok": True, "seconds": time.perf_counter() - t0, "results": data}
        except Exception as exc:  # a failing section is reported; the others still run
            tb = traceback.format_exc()
            say(console, f"[red]{name} failed: {type(exc).__name__}: {exc}[/red]")
            if not isinstance(exc, MsxError):  # msx's own errors say what is wrong; others need the trace
                sys.stderr.write(tb)
            report.row(name, "error", "failed", f"{type(exc).__name__}: {exc}")
            report.sections[name] = {"ok": False, "seconds": time.perf_counter() - t0, "error": f"{type(exc).__name__}: {exc}", "traceback": tb}
        say(console, f"  ({time.perf_counter() - t0:.1f} s)")
    elapsed = time.perf_counter() - started
    out = Path(args.out)
    results = {"machine": machine, "mode": "quick" if args.quick else "full", "plan": asdict(ctx.plan), "model": str(args.model),
               "elapsed_s": elapsed, "rows": report.rows, "tables": report.tables, "sections": report.sections}
    (out / "results.json").write_text(json.dumps(_finite(results), indent=1, default=_json_default) + "\n")
    write_markdown(out / "results.md", machine, report, args, elapsed)
    say(console, "")
    print_table(console, report)
    say(console, f"\nwrote {out / 'results.json'} and {out / 'results.md'} ({elapsed:.0f} s)")
    return 0 if all(s.get("ok") for s in report.sections.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
