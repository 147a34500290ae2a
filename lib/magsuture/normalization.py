"""How a network input is normalised: RGB in [0, 1], then the ImageNet statistics (paper Sec. III-B).

The one place both sides take it from: the pre-processing of a camera frame
(:mod:`magsuture.localize.paper.preprocess`, numpy) and the network and its training
(:mod:`magsuture.nn`, torch), so that neither imports the other for it.
"""

from __future__ import annotations

__all__ = ["IMAGENET_MEAN", "IMAGENET_STD"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
"""Per-channel RGB mean of the ImageNet-pretrained weights (paper Sec. III-B)."""
IMAGENET_STD = (0.229, 0.224, 0.225)
"""Per-channel RGB standard deviation of the ImageNet-pretrained weights."""
