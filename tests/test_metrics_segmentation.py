"""Mask and bit metrics on hand-counted cases, and evaluate_segmentation on a tiny data set."""

from __future__ import annotations

import math

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.formats.dataset import DatasetReader, DatasetWriter
from magsuture.metrics.segmentation import (
    SEGMENTATION_METRICS,
    bit_counts,
    evaluate_segmentation,
    mask_counts,
    ratios,
    segmentation_rows,
    summarize_segmentation,
)

S = 16


def test_mask_counts_and_ratios_by_hand():
    true = np.zeros((1, 4, 4), bool)
    true[0, :2, :] = True  # 8 needle pixels
    pred = np.zeros((1, 4, 4), bool)
    pred[0, 1:3, :] = True  # 4 hit, 4 extra, 4 missed
    counts = mask_counts(pred, true)
    assert counts.tolist() == [[4, 4, 4]]
    r = ratios(*counts[0])
    assert r["iou"] == pytest.approx(4 / 12) and r["precision"] == 0.5 and r["recall"] == 0.5
    assert all(math.isnan(v) for v in ratios(0, 0, 0).values())


def test_bit_counts_by_hand():
    pred = np.array([[1, 0, 1, 0]], bool)
    true = np.array([[1, 1, 0, 0]], bool)
    c = bit_counts(pred, true)[0]
    assert c.tolist() == [[1, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1]]  # tp, fn, fp, tn
    assert ratios(*c.sum(axis=0))["accuracy"] == 0.5


def test_shapes_must_agree():
    with pytest.raises(InputError, match="masks of shapes"):
        mask_counts(np.zeros((1, 4, 4)), np.zeros((1, 4, 5)))
    with pytest.raises(InputError, match="bits of shapes"):
        bit_counts(np.zeros((2, 4)), np.zeros((3, 4)))


def make_dataset(path, rng):
    """Two videos (A and C) of 6 frames each; the last frame of each has no needle."""
    with DatasetWriter(path, size=S) as w:
        for v, cat in enumerate("AC"):
            w.add_video(f"videos/v{v}.mp4", f"v{v}.labels.h5", cat)
            for i in range(6):
                present = i < 5
                mask = np.zeros((S, S), np.uint8)
                if present:
                    r = rng.integers(2, S - 6)
                    mask[r:r + 2, 3:13] = 1  # 20 pixels
                bits = rng.integers(0, 2, 4).astype(np.uint8) if present else np.zeros(4, np.uint8)
                image = np.zeros((S, S, 3), np.uint8)
                image[..., 0] = mask * 255  # the "network" below reads the needle from the red channel
                image[..., 1] = bits[0] * 255
                image[0, :4, 2] = bits * 255
                w.add_sample(image=image, mask=mask, bits=bits, theta=0.0 if present else np.nan, present=present,
                             video_index=v, frame=i, category=cat)


def perfect(images):
    return images[..., 0] / 255.0, images[:, 0, :4, 2] / 255.0


def test_a_perfect_predictor_scores_one_everywhere(tmp_path):
    make_dataset(tmp_path / "d.h5", np.random.default_rng(0))
    with DatasetReader(tmp_path / "d.h5") as reader:
        calls = []
        counts = evaluate_segmentation(reader, perfect, None, 4, lambda n: calls.append(n))
    assert sum(calls) == 12 and max(calls) <= 4
    rows = segmentation_rows(counts)
    assert [(r["scope"], r["name"]) for r in rows] == [("video", "v0"), ("video", "v1"), ("category", "A"), ("category", "C"), ("overall", "all")]
    for r in rows:
        assert r["iou"] == 1.0 and r["precision"] == 1.0 and r["recall"] == 1.0
        for bit in ("angle_up", "angle_left", "tip_visible", "tail_visible"):
            assert r[f"{bit}_accuracy"] == 1.0
    assert rows[-1]["n_frames"] == 12 and rows[-1]["n_present"] == 10
    assert tuple(k for k in rows[0] if k not in ("scope", "name", "category", "pose")) == SEGMENTATION_METRICS


def test_planted_mask_shift_and_bit_errors_give_the_hand_counted_scores(tmp_path):
    make_dataset(tmp_path / "d.h5", np.random.default_rng(1))

    def shifted(images):
        mask, bits = perfect(images)
        mask = np.roll(mask, 5, axis=2)  # needle columns 3..12 -> 8..17 wrapped: 5 of 10 columns still hit
        bits = bits.copy()
        bits[0, 0] = 1 - bits[0, 0]  # first frame of every batch of 5: wrong angle_up
        bits[:, 3] = 1 - bits[:, 3]  # tail_visible always wrong, also on empty frames (which do not count)
        return mask, bits

    with DatasetReader(tmp_path / "d.h5") as reader:
        counts = evaluate_segmentation(reader, shifted, np.arange(5), 5)  # the five needle frames of video 0
    s = summarize_segmentation(counts)
    assert s["n_frames"] == 5
    assert s["iou"] == pytest.approx(10 / 30)  # per frame: 10 hit, 10 extra, 10 missed
    assert s["precision"] == pytest.approx(0.5) and s["recall"] == pytest.approx(0.5)
    assert s["iou_frame_mean"] == pytest.approx(1 / 3)
    assert s["angle_up_accuracy"] == pytest.approx(4 / 5)
    assert s["tail_visible_accuracy"] == 0.0
    assert s["angle_left_accuracy"] == 1.0


def test_empty_frames_do_not_count_for_bits(tmp_path):
    make_dataset(tmp_path / "d.h5", np.random.default_rng(2))

    def wrong_on_empty(images):
        mask, bits = perfect(images)
        empty = mask.reshape(len(mask), -1).max(1) == 0
        bits[empty] = 1.0  # bits say "visible" where nothing is
        return mask, bits

    with DatasetReader(tmp_path / "d.h5") as reader:
        s = summarize_segmentation(evaluate_segmentation(reader, wrong_on_empty))
    assert s["tip_visible_accuracy"] == 1.0


def test_wrong_model_output_shapes_and_bad_indices_are_refused(tmp_path):
    make_dataset(tmp_path / "d.h5", np.random.default_rng(3))
    with DatasetReader(tmp_path / "d.h5") as reader:
        with pytest.raises(InputError, match=r"expected \(2, 16, 16\)"):
            evaluate_segmentation(reader, lambda im: (np.zeros((len(im), 8, 8)), np.zeros((len(im), 4))), [0, 1])
        with pytest.raises(InputError, match="outside 0..11"):
            evaluate_segmentation(reader, perfect, [12])
