"""The bias map: a per-pixel moving average of false positives."""

from __future__ import annotations

import numpy as np
import pytest

from magsuture.errors import InputError
from magsuture.localize.paper.debias import BiasMap


def test_moving_average_closed_form_and_removal_after_three_frames():
    bias = BiasMap((8, 8), alpha=0.05, threshold=0.1)
    mask = np.zeros((8, 8), bool)
    mask[2, 1:7] = True  # a static false edge
    mask[5, 3] = True  # a needle pixel
    used = np.zeros((8, 8), bool)
    used[5, 3] = True
    for n in range(1, 6):
        bias.update(mask, used)
        np.testing.assert_allclose(bias.values[2, 1:7], 1 - 0.95**n, rtol=1e-6)
        assert bias.values[5, 3] == 0.0
        kept = bias.apply(mask)
        # 1 - 0.95^2 = 0.0975 <= 0.1 < 1 - 0.95^3 = 0.143
        assert kept[2, 1:7].all() == (n < 3)
        assert kept[5, 3]
    assert bias.n_updates == 5


def test_bias_decays_when_the_false_positive_goes():
    bias = BiasMap((4, 4), alpha=0.5, threshold=0.1)
    mask = np.zeros((4, 4), bool)
    mask[1, 1] = True
    bias.update(mask, np.zeros((4, 4), bool))
    bias.update(mask, np.zeros((4, 4), bool))
    assert bias.values[1, 1] == pytest.approx(0.75)
    empty = np.zeros((4, 4), bool)
    for _ in range(3):
        bias.update(empty, empty)
    assert bias.values[1, 1] == pytest.approx(0.75 * 0.125)
    assert bias.apply(mask)[1, 1]  # 0.094 <= 0.1: back in the mask
    bias.reset()
    assert not bias.values.any() and bias.n_updates == 0


def test_used_pixels_as_coordinates_equal_a_bool_mask():
    rng = np.random.default_rng(0)
    mask = rng.random((16, 16)) < 0.4
    used = np.zeros((16, 16), bool)
    used[3:6, 2:12] = True
    a, b = BiasMap((16, 16), 0.1), BiasMap((16, 16), 0.1)
    rows, cols = np.nonzero(used)
    for _ in range(4):
        a.update(mask, used)
        b.update(mask, np.stack([cols, rows], axis=1))
    np.testing.assert_array_equal(a.values, b.values)
    assert not a.values[used].any()


def test_apply_writes_into_out():
    bias = BiasMap((3, 3), alpha=1.0)
    mask = np.ones((3, 3), bool)
    used = np.zeros((3, 3), bool)
    used[0] = True
    bias.update(mask, used)
    out = np.empty((3, 3), bool)
    assert bias.apply(mask, out=out) is out
    np.testing.assert_array_equal(out, used)
    np.testing.assert_array_equal(bias.removed(), ~used)


def test_refusals():
    with pytest.raises(InputError, match="alpha"):
        BiasMap((4, 4), alpha=0.0)
    with pytest.raises(InputError, match="threshold"):
        BiasMap((4, 4), threshold=1.5)
    bias = BiasMap((4, 4))
    with pytest.raises(InputError, match=r"shape \(5, 4\).*\(4, 4\)"):
        bias.apply(np.zeros((5, 4), bool))
    with pytest.raises(InputError, match="used_pixels"):
        bias.update(np.zeros((4, 4), bool), np.zeros((3, 3), int))


def test_an_update_inside_a_region_leaves_the_rest_unchanged():
    bias = BiasMap((6, 6), alpha=0.5, threshold=0.1)
    edge = np.zeros((6, 6), bool)
    edge[:, 0] = True  # a static false positive in column 0
    bias.update(edge, np.zeros((6, 6), bool))
    assert bias.values[0, 0] == 0.5
    # A frame that looked only at columns 2..5 must not fade column 0 as if it were clean.
    bias.update(np.zeros((6, 6), bool), np.zeros((6, 6), bool), region=(slice(0, 6), slice(2, 6)))
    assert bias.values[0, 0] == 0.5
    edge[:, 3] = True
    bias.update(edge, np.zeros((6, 6), bool), region=(slice(0, 6), slice(2, 6)))
    assert bias.values[0, 3] == 0.5 and bias.values[0, 0] == 0.5 and bias.values[0, 2] == 0.0
