"""Segmentation and classification metrics (paper Sec. VI-A, Fig. 6), per category.

Mask metrics come from pixel counts pooled over the frames of a group
(``iou = TP / (TP + FP + FN)``, ``precision = TP / (TP + FP)``,
``recall = TP / (TP + FN)``), so a frame counts by its needle's size; the mean
of per-frame IoUs over frames where the needle or a prediction exists is given
beside it. Each of the four bits gets accuracy, precision and recall over the
frames where the needle is present (the bits describe a needle; on an empty
frame they carry no meaning).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from dataclasses import dataclass

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import BIT_NAMES

__all__ = [
    "held_out_summary",
    "SEGMENTATION_METRICS",
    "mask_counts",
    "bit_counts",
    "ratios",
    "SegmentationCounts",
    "summarize_segmentation",
    "segmentation_rows",
    "evaluate_segmentation",
]

SEGMENTATION_METRICS: tuple[str, ...] = (
    "n_frames",
    "n_present",
    "iou",
    "precision",
    "recall",
    "iou_frame_mean",
    *(f"{b}_{m}" for b in BIT_NAMES for m in ("accuracy", "precision", "recall")),
)
"""Metric names of a segmentation row, in column order."""


def mask_counts(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Pixel counts of each frame.

    Parameters
    ----------
    pred, true : (N, H, W) array_like of bool (or 0/1)

    Returns
    -------
    numpy.ndarray, (N, 3) int64
        True positives, false positives and false negatives per frame.
    """
    p = np.asarray(pred).astype(bool)
    t = np.asarray(true).astype(bool)
    if p.shape != t.shape or p.ndim != 3:
        raise InputError(f"masks of shapes {p.shape} and {t.shape}; expected two equal (N, H, W) arrays")
    tp = np.count_nonzero(p & t, axis=(1, 2))
    fp = np.count_nonzero(p & ~t, axis=(1, 2))
    fn = np.count_nonzero(~p & t, axis=(1, 2))
    return np.stack([tp, fp, fn], axis=1).astype(np.int64)


def bit_counts(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Confusion of each frame's bits.

    Parameters
    ----------
    pred, true : (N, B) array_like of bool (or 0/1)

    Returns
    -------
    numpy.ndarray, (N, B, 4) int64
        ``[tp, fp, fn, tn]`` of each bit of each frame (each row holds a single 1).
    """
    p = np.asarray(pred).astype(bool)
    t = np.asarray(true).astype(bool)
    if p.shape != t.shape or p.ndim != 2:
        raise InputError(f"bits of shapes {p.shape} and {t.shape}; expected two equal (N, B) arrays")
    return np.stack([p & t, p & ~t, ~p & t, ~p & ~t], axis=2).astype(np.int64)


def ratios(tp: float, fp: float, fn: float, tn: float | None = None) -> dict[str, float]:
    """IoU, precision, recall (and accuracy when ``tn`` is given) from counts; NaN where 0/0."""

    def div(a: float, b: float) -> float:
        return a / b if b else math.nan

    out = {"iou": div(tp, tp + fp + fn), "precision": div(tp, tp + fp), "recall": div(tp, tp + fn)}
    if tn is not None:
        out["accuracy"] = div(tp + tn, tp + fp + fn + tn)
    return out


@dataclass
class SegmentationCounts:
    """Per-frame counts of an evaluation, with each frame's group labels.

    Attributes
    ----------
    mask : (N, 3) int
        From :func:`mask_counts`.
    bits : (N, 4, 4) int
        From :func:`bit_counts`.
    present : (N,) bool
    category : (N,) str
    video : (N,) str
    """

    mask: np.ndarray
    bits: np.ndarray
    present: np.ndarray
    category: np.ndarray
    video: np.ndarray

    def __len__(self) -> int:
        return len(self.mask)


def summarize_segmentation(counts: SegmentationCounts, select: np.ndarray | None = None) -> dict[str, float | int]:
    """The metrics of :data:`SEGMENTATION_METRICS` over the frames ``select`` (default all)."""
    sel = np.ones(len(counts), bool) if select is None else np.asarray(select, bool)
    mask = counts.mask[sel]
    tp, fp, fn = (int(x) for x in mask.sum(axis=0)) if len(mask) else (0, 0, 0)
    union = mask.sum(axis=1)
    per_frame = mask[union > 0, 0] / union[union > 0]
    out: dict[str, float | int] = {"n_frames": int(sel.sum()), "n_present": int((counts.present & sel).sum())}
    out.update(ratios(tp, fp, fn))
    out["iou_frame_mean"] = float(per_frame.mean()) if len(per_frame) else math.nan
    bits = counts.bits[sel & counts.present].sum(axis=0) if (sel & counts.present).any() else np.zeros((len(BIT_NAMES), 4))
    for k, name in enumerate(BIT_NAMES):
        r = ratios(*bits[k])
        for m in ("accuracy", "precision", "recall"):
            out[f"{name}_{m}"] = r[m]
    return out


def segmentation_rows(counts: SegmentationCounts, *, categories: Sequence[str] = ("A", "B", "C", "D")) -> list[dict]:
    """Report rows: one per video, per category present and overall (frames pooled)."""
    rows = []
    for video in dict.fromkeys(counts.video.tolist()):
        sel = counts.video == video
        cat = str(counts.category[sel][0]) or "?"
        rows.append({"scope": "video", "name": Path(str(video)).stem or str(video), "category": cat, "pose": "", **summarize_segmentation(counts, sel)})
    cats = np.where(counts.category == "", "?", counts.category)
    for c in [*categories, "?"]:
        sel = cats == c
        if sel.any():
            rows.append({"scope": "category", "name": c, "category": c, "pose": "", **summarize_segmentation(counts, sel)})
    rows.append({"scope": "overall", "name": "all", "category": "", "pose": "", **summarize_segmentation(counts)})
    return rows


def evaluate_segmentation(
    reader,
    predict_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    indices: Sequence[int] | np.ndarray | None = None,
    batch_size: int = 8,
    progress: Callable[..., None] | None = None,
    *,
    mask_threshold: float = 0.5,
    bit_threshold: float = 0.5,
) -> SegmentationCounts:
    """Run ``predict_fn`` over dataset samples and count its hits and misses.

    Parameters
    ----------
    reader : magsuture.formats.dataset.DatasetReader
        The data set (images, masks, bits, categories, videos).
    predict_fn : callable
        ``predict_fn(images)`` with ``images`` (n, S, S, 3) uint8 RGB returns
        ``(mask_prob, bits)``: (n, S, S) needle probabilities and (n, 4) bit
        probabilities in [0, 1].
    indices : sequence of int, optional
        Samples to evaluate (e.g. a cross-validation fold's test videos); default all.
    batch_size : int
        Samples per ``predict_fn`` call.
    progress : callable, optional
        Called as ``progress(n)`` after each batch of ``n`` samples.
    mask_threshold, bit_threshold : float
        A probability above the threshold is a positive.

    Returns
    -------
    SegmentationCounts

    Raises
    ------
    InputError
        An index outside the data set, or ``predict_fn`` returning the wrong shapes.
    """
    n_total = len(reader)
    idx = np.arange(n_total) if indices is None else np.asarray(indices, dtype=np.int64).reshape(-1)
    if len(idx) and (idx.min() < 0 or idx.max() >= n_total):
        raise InputError(f"{reader.path}: sample index {int(idx.max() if idx.max() >= n_total else idx.min())} outside 0..{n_total - 1}")
    if batch_size < 1:
        raise InputError(f"--batch-size must be at least 1, got {batch_size}")
    size = reader.size
    masks, bits = [], []
    for start in range(0, len(idx), batch_size):
        batch = idx[start:start + batch_size]
        samples = [reader.sample(int(i)) for i in batch]
        images = np.stack([s["image"] for s in samples])
        prob, bit_prob = predict_fn(images)
        prob = np.asarray(prob, dtype=float)
        bit_prob = np.asarray(bit_prob, dtype=float)
        if prob.ndim == 4 and prob.shape[1] == 1:
            prob = prob[:, 0]
        if prob.shape != (len(batch), size, size) or bit_prob.shape != (len(batch), len(BIT_NAMES)):
            raise InputError(
                f"the model returned masks {prob.shape} and bits {bit_prob.shape}; expected "
                f"({len(batch)}, {size}, {size}) and ({len(batch)}, {len(BIT_NAMES)}): is it a model for {size}x{size} input?"
            )
        masks.append(mask_counts(prob > mask_threshold, np.stack([s["mask"] for s in samples]) > 0))
        bits.append(bit_counts(bit_prob > bit_threshold, np.stack([s["bits"] for s in samples]) > 0))
        if progress is not None:
            progress(len(batch))
    names = np.asarray(reader.videos, dtype=object)
    video_index = reader.video_index[idx]
    return SegmentationCounts(
        mask=np.concatenate(masks) if masks else np.zeros((0, 3), np.int64),
        bits=np.concatenate(bits) if bits else np.zeros((0, len(BIT_NAMES), 4), np.int64),
        present=reader.columns["present"][idx].astype(bool),
        category=reader.categories[idx].astype(str),
        video=np.asarray([str(names[i]) for i in video_index], dtype=str),
    )


def held_out_summary(
    reader,
    predict_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    indices: Sequence[int] | np.ndarray,
    batch_size: int = 8,
) -> dict:
    """The held-out metrics a model card records: ``{"overall": {...}, "per_category": {"A": {...}, ...}}``.

    :func:`evaluate_segmentation` pooled overall and per category, NaN written as None
    (YAML has no NaN a reader agrees on). :func:`magsuture.nn.train.train_model` takes it
    as its ``evaluate``.
    """
    rows = segmentation_rows(evaluate_segmentation(reader, predict_fn, indices, batch_size))

    def clean(row: dict) -> dict:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()
                if k not in ("scope", "name", "category", "pose")}

    return {
        "overall": next(clean(r) for r in rows if r["scope"] == "overall"),
        "per_category": {r["name"]: clean(r) for r in rows if r["scope"] == "category"},
    }
