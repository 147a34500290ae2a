"""Training losses (paper Sec. III-A): soft dice on the mask plus BCE on the bits, equal weights.

An optional per-pixel BCE on the mask (``mask_bce_weight``, 0 in the paper) gives every pixel a
gradient of its own: dice alone learns a 2-3 pixel wide needle slowly, because its gradient
is shared across the whole image and is tiny while the prediction is still diffuse.

All functions take the network's *logits* (:meth:`NeedleNet.forward_logits`), which keeps the
sigmoid inside numerically stable formulas.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F

from magsuture.errors import ConfigError

__all__ = ["LossConfig", "LossTerms", "dice_loss", "bits_bce_loss", "needle_loss"]


@dataclass(frozen=True)
class LossConfig:
    """Weights and smoothing of the combined loss; the defaults are the paper's (equal weights).

    Parameters
    ----------
    dice_weight, bits_weight : float
        Factors of the dice and BCE terms.
    mask_bce_weight : float
        Factor of a per-pixel BCE on the mask logits (0: the paper's loss).
    smooth : float
        Added to the dice numerator and denominator (in pixels): an empty target with an
        empty prediction scores 1 (loss 0) instead of 0/0.
    """

    dice_weight: float = 1.0
    bits_weight: float = 1.0
    smooth: float = 1.0
    mask_bce_weight: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dice_weight", "bits_weight", "mask_bce_weight"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"loss: {name} must be >= 0, got {getattr(self, name)}")


class LossTerms(NamedTuple):
    """The combined loss and its parts, unweighted (scalar tensors; ``total`` carries the gradient)."""

    total: torch.Tensor
    dice: torch.Tensor
    bits: torch.Tensor
    mask_bce: torch.Tensor | None = None


def dice_loss(mask_logits: torch.Tensor, target: torch.Tensor, *, smooth: float = 1.0) -> torch.Tensor:
    """Soft dice loss ``1 - (2 |P T| + s) / (|P| + |T| + s)`` over the whole batch.

    Sums run over every pixel of every image in the batch (smp's binary ``DiceLoss``), which
    weighs images by their needle area and keeps frames without a needle well defined.

    Parameters
    ----------
    mask_logits : torch.Tensor, shape (N, 1, H, W) or (N, H, W)
        Network logits; P = sigmoid(logits).
    target : torch.Tensor, same number of elements
        Ground-truth mask in {0, 1} (any numeric dtype).
    smooth : float
        s above.

    Returns
    -------
    torch.Tensor
        Scalar in [0, 1): 0 for a perfect (saturated) prediction, near 1 for a disjoint one.
    """
    if mask_logits.numel() != target.numel():
        raise ValueError(f"dice_loss: logits {tuple(mask_logits.shape)} and target {tuple(target.shape)} differ in size")
    p = torch.sigmoid(mask_logits.float()).reshape(-1)
    t = target.to(p.dtype).reshape(-1)
    intersection = (p * t).sum()
    cardinality = p.sum() + t.sum()
    return 1.0 - (2.0 * intersection + smooth) / (cardinality + smooth)


def bits_bce_loss(bits_logits: torch.Tensor, target: torch.Tensor, *, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean binary cross-entropy of the four bits, from logits.

    Parameters
    ----------
    bits_logits : torch.Tensor, shape (N, 4)
    target : torch.Tensor, shape (N, 4)
        Labels in [0, 1].
    weight : torch.Tensor, shape (N, 4) or broadcastable, optional
        Per-element weights, e.g. 0 for the direction bits of frames without a needle (whose
        heading is undefined). The mean is over the weighted elements.
    """
    if bits_logits.shape != target.shape:
        raise ValueError(f"bits_bce_loss: logits {tuple(bits_logits.shape)} and target {tuple(target.shape)} differ")
    losses = F.binary_cross_entropy_with_logits(bits_logits.float(), target.float(), reduction="none")
    if weight is None:
        return losses.mean()
    w = torch.broadcast_to(weight.to(losses.dtype), losses.shape)
    return (losses * w).sum() / w.sum().clamp_min(1e-12)


def needle_loss(
    mask_logits: torch.Tensor,
    bits_logits: torch.Tensor,
    mask_target: torch.Tensor,
    bits_target: torch.Tensor,
    *,
    config: LossConfig = LossConfig(),
    bits_weight: torch.Tensor | None = None,
) -> LossTerms:
    """The paper's training loss: ``dice_weight * dice + bits_weight * BCE`` (+ ``mask_bce_weight * mask BCE``).

    Parameters
    ----------
    mask_logits : torch.Tensor, shape (N, 1, H, W)
    bits_logits : torch.Tensor, shape (N, 4)
        Both from :meth:`NeedleNet.forward_logits`.
    mask_target : torch.Tensor, shape (N, 1, H, W) or (N, H, W)
    bits_target : torch.Tensor, shape (N, 4)
    config : LossConfig
    bits_weight : torch.Tensor, optional
        Per-element weights of the BCE (see :func:`bits_bce_loss`).
    """
    dice = dice_loss(mask_logits, mask_target, smooth=config.smooth)
    bce = bits_bce_loss(bits_logits, bits_target, weight=bits_weight)
    total = config.dice_weight * dice + config.bits_weight * bce
    if config.mask_bce_weight == 0.0:
        return LossTerms(total, dice.detach(), bce.detach())
    if mask_logits.numel() != mask_target.numel():
        raise ValueError(f"needle_loss: logits {tuple(mask_logits.shape)} and target {tuple(mask_target.shape)} differ in size")
    pixel_bce = F.binary_cross_entropy_with_logits(mask_logits.float().reshape(-1), mask_target.float().reshape(-1))
    return LossTerms(total + config.mask_bce_weight * pixel_bce, dice.detach(), bce.detach(), pixel_bce.detach())
