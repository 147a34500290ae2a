"""EndNet: a small network that tells the needle's tip from its tail in a patch around one end.

The needle's two ends differ in shape, not in colour: the tip is a bevel that narrows to a
point over 1-3 mm with a lumen opening in its face, the tail is cut square and the suture
leaves it. The patch (:func:`magsuture.localize.rescue.polarity.end_patch`) is resampled in the
needle's own frame (the end at a fixed place, the needle along -x, millimetres, not pixels)
and normalised by its own contrast, so that what is left to learn is that shape. Training
shakes everything else (colour, brightness, blur, noise, the end's place along the axis and
the axis' angle) so that the net cannot lean on one renderer's look.

Input ``(N, 3, PATCH_ROWS, PATCH_COLS)`` float32; output ``(N,)`` logits, > 0 for a tip.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

__all__ = ["EndNet", "augment_patches", "train_endnet"]


class EndNet(nn.Module):
    """Three conv blocks, each halving the patch, and a linear read-out over the columns (about 30,000 parameters).

    The read-out averages over rows (the needle's two sides are alike) but keeps the
    columns: where along the axis the outline narrows or stops is what tells a tip.
    ``patch_cols`` (a multiple of 8) is the patch's width.
    """

    def __init__(self, patch_cols: int = 64, channels: tuple[int, int, int] = (16, 32, 64)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c_in = c
        self.features = nn.Sequential(*layers)
        self.head = nn.Linear(c_in * (int(patch_cols) >> len(channels)), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x).mean(dim=2).flatten(1)).squeeze(1)


def augment_patches(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Random looks of normalised patches ``(N, 3, H, W)``: channel mixing, gain, gamma-like bend, blur, noise.

    Each patch is already zero-median and unit-contrast; the augmentation mixes its channels
    by a random 3x3 matrix near identity or a random grey projection (a different fluid, light
    or camera), flips its sign on a few (a needle lighter than its background), blurs and adds
    noise. The needle's outline survives all of these; its colour does not.
    """
    n = x.shape[0]
    mix = torch.eye(3).expand(n, 3, 3) + 0.5 * torch.randn(n, 3, 3, generator=gen)
    grey = torch.rand(n, 1, 3, generator=gen).expand(n, 3, 3)
    use_grey = (torch.rand(n, generator=gen) < 0.3).view(n, 1, 1)
    mix = torch.where(use_grey, grey, mix)
    y = torch.einsum("nij,njhw->nihw", mix, x)
    sign = torch.where(torch.rand(n, generator=gen) < 0.2, -1.0, 1.0).view(n, 1, 1, 1)
    y = y * sign
    y = torch.tanh(y * (0.5 + torch.rand(n, 1, 1, 1, generator=gen))) * 2.0  # a saturating tone curve
    blur = torch.rand(n, generator=gen) < 0.5
    if blur.any():
        k = torch.tensor([0.25, 0.5, 0.25])
        kern = (k[:, None] * k[None, :]).expand(3, 1, 3, 3).contiguous()
        yb = nn.functional.conv2d(y[blur], kern, padding=1, groups=3)
        y = y.clone()
        y[blur] = yb
    y = y + torch.rand(n, 1, 1, 1, generator=gen) * 0.4 * torch.randn(y.shape, generator=gen)
    return y / y.flatten(1).std(dim=1).clamp_min(1e-3).view(n, 1, 1, 1)


def train_endnet(patches: np.ndarray, target: np.ndarray, *, steps: int = 3000, batch: int = 128,
                 lr: float = 2e-3, seed: int = 0, progress=None) -> EndNet:
    """Fit an :class:`EndNet` to labelled end patches.

    Parameters
    ----------
    patches : numpy.ndarray, float32, shape (N, 3, H, W)
        Normalised patches (:func:`magsuture.localize.rescue.polarity.end_patch`).
    target : numpy.ndarray, shape (N,)
        1 for a tip, 0 for a tail, 0.5 for a patch that shows no end (booleans do).
    steps, batch : int
        Adam steps and patches per step.
    lr : float
        Adam's learning rate (cosine-decayed to zero).
    seed : int
        Seeds the batches, the augmentation and the initial weights.
    progress : callable, optional
        Called as ``progress(step, loss)`` every 100 steps.
    """
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net = EndNet(patches.shape[-1])
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    x_all = torch.from_numpy(np.ascontiguousarray(patches, dtype=np.float32))
    y_all = torch.from_numpy(np.asarray(target, dtype=np.float32))
    loss_fn = nn.BCEWithLogitsLoss()
    net.train()
    for step in range(steps):
        idx = torch.randint(len(x_all), (batch,), generator=gen)
        x = x_all[idx]
        # The needle's two sides are alike: mirror across the axis half of the time.
        flip = torch.rand(batch, generator=gen) < 0.5
        x = torch.where(flip.view(-1, 1, 1, 1), x.flip(2), x)
        loss = loss_fn(net(augment_patches(x, gen)), y_all[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if progress is not None and step % 100 == 0:
            progress(step, loss.item())
    net.eval()
    return net
