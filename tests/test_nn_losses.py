"""Dice + BCE: closed forms, limits, gradients."""

from __future__ import annotations

import math

import pytest
import torch

from magsuture.nn.losses import LossConfig, bits_bce_loss, dice_loss, needle_loss

torch.set_num_threads(1)


def _mask(n=2, size=16):
    target = torch.zeros(n, 1, size, size)
    target[:, :, 6:9, 2:14] = 1.0
    return target


def test_dice_of_perfect_mask_is_zero():
    target = _mask()
    logits = torch.where(target > 0, 30.0, -30.0)
    assert float(dice_loss(logits, target)) == pytest.approx(0.0, abs=1e-6)


def test_dice_of_disjoint_mask_is_near_one():
    target = _mask()
    logits = torch.where(target > 0, -30.0, 30.0)
    # score = smooth / (|P| + |T| + smooth): P covers everything but T
    n_pix = target.numel()
    expected = 1.0 - 1.0 / (n_pix + 1.0)
    assert float(dice_loss(logits, target)) == pytest.approx(expected, abs=1e-6)
    assert expected > 0.99


def test_dice_hand_value():
    # p = 0.5 on 4 pixels, one target pixel: (2 * 0.5 + 1) / (2 + 1 + 1) = 0.5
    logits = torch.zeros(1, 1, 2, 2)
    target = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])
    assert float(dice_loss(logits, target)) == pytest.approx(0.5)
    assert float(dice_loss(logits, target, smooth=0.0)) == pytest.approx(1.0 - (2 * 0.5) / (2 + 1))


def test_dice_is_over_the_batch_and_accepts_uint8_targets():
    logits = torch.zeros(2, 1, 2, 2)
    target = torch.zeros(2, 2, 2, dtype=torch.uint8)
    target[0, 0, 0] = 1
    # I = 0.5, |P| = 4, |T| = 1 over both images together
    assert float(dice_loss(logits, target)) == pytest.approx(1.0 - 2.0 / 6.0)


def test_empty_target_and_empty_prediction_cost_nothing():
    assert float(dice_loss(torch.full((1, 1, 8, 8), -30.0), torch.zeros(1, 1, 8, 8))) == pytest.approx(0.0, abs=1e-6)


def test_dice_gradient_matches_finite_differences():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 1, 4, 4, generator=g, dtype=torch.float64, requires_grad=True)
    target = (torch.rand(2, 1, 4, 4, generator=g) > 0.5).double()

    def f(z):
        p = torch.sigmoid(z)
        return 1 - (2 * (p * target).sum() + 1) / (p.sum() + target.sum() + 1)

    assert torch.autograd.gradcheck(f, (logits,))
    dice_loss(logits.float(), target).backward()
    reference = torch.autograd.grad(f(logits), logits)[0]
    torch.testing.assert_close(logits.grad.double(), reference, atol=1e-5, rtol=1e-4)


def test_bce_hand_values():
    logits = torch.zeros(3, 4)
    assert float(bits_bce_loss(logits, torch.ones(3, 4))) == pytest.approx(math.log(2.0))
    logits = torch.full((1, 4), math.log(3.0))  # p = 0.75
    target = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
    expected = (-math.log(0.75) - math.log(0.25)) / 2
    assert float(bits_bce_loss(logits, target)) == pytest.approx(expected, rel=1e-6)


def test_bce_weight_ignores_masked_bits():
    logits = torch.tensor([[5.0, -5.0, 0.0, 0.0]])
    target = torch.tensor([[0.0, 1.0, 1.0, 1.0]])
    weight = torch.tensor([[0.0, 0.0, 1.0, 1.0]])  # direction bits undefined
    assert float(bits_bce_loss(logits, target, weight=weight)) == pytest.approx(math.log(2.0))


def test_bce_is_stable_for_large_logits():
    loss = bits_bce_loss(torch.tensor([[200.0, -200.0, 200.0, -200.0]]), torch.tensor([[0.0, 1.0, 1.0, 0.0]]))
    assert float(loss) == pytest.approx(100.0)


def test_needle_loss_adds_equal_weights():
    g = torch.Generator().manual_seed(1)
    mask_logits = torch.randn(2, 1, 8, 8, generator=g, requires_grad=True)
    bits_logits = torch.randn(2, 4, generator=g, requires_grad=True)
    mask_target = (torch.rand(2, 1, 8, 8, generator=g) > 0.7).float()
    bits_target = (torch.rand(2, 4, generator=g) > 0.5).float()
    terms = needle_loss(mask_logits, bits_logits, mask_target, bits_target)
    expected = dice_loss(mask_logits, mask_target) + bits_bce_loss(bits_logits, bits_target)
    assert float(terms.total.detach()) == pytest.approx(float(expected.detach()))
    terms.total.backward()
    assert mask_logits.grad is not None and bits_logits.grad is not None
    weighted = needle_loss(mask_logits, bits_logits, mask_target, bits_target, config=LossConfig(dice_weight=2.0, bits_weight=0.5))
    assert float(weighted.total.detach()) == pytest.approx(2.0 * float(terms.dice) + 0.5 * float(terms.bits))


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="differ"):
        bits_bce_loss(torch.zeros(2, 4), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="differ"):
        dice_loss(torch.zeros(2, 1, 4, 4), torch.zeros(2, 1, 4, 5))


def test_mask_bce_term_matches_a_hand_computed_pixel_bce():
    # Two pixels: logit 0 on a needle pixel and logit log(3) on background.
    # BCE = mean(-log(sigmoid(0)), -log(1 - sigmoid(log 3))) = mean(log 2, log 4) = 1.5 log 2.
    mask_logits = torch.tensor([[[[0.0, math.log(3.0)]]]])
    mask_target = torch.tensor([[[[1.0, 0.0]]]])
    bits_logits, bits_target = torch.zeros(1, 4), torch.zeros(1, 4)
    plain = needle_loss(mask_logits, bits_logits, mask_target, bits_target)
    assert plain.mask_bce is None
    terms = needle_loss(mask_logits, bits_logits, mask_target, bits_target, config=LossConfig(mask_bce_weight=2.0))
    assert float(terms.mask_bce) == pytest.approx(1.5 * math.log(2.0))
    assert float(terms.total) == pytest.approx(float(plain.total) + 3.0 * math.log(2.0))


def test_negative_loss_weight_is_refused():
    from magsuture.errors import ConfigError

    with pytest.raises(ConfigError, match="mask_bce_weight"):
        LossConfig(mask_bce_weight=-1.0)
