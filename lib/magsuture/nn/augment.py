"""Training-sample augmentation (paper Sec. V-A: random rotations and hue-saturation-lightness
changes) and the network's input normalisation.

A sample is ``image`` (H, W, 3) uint8 RGB, ``mask`` (H, W) uint8, ``bits`` (4,) float in
:data:`magsuture.geometry.BIT_NAMES` order, and the dish heading ``theta`` (radians, NaN when the
needle is absent). The bits alone do not fix the heading (they give its quadrant), so rotation
takes and returns ``theta`` and recomputes ``angle_up``/``angle_left`` from the rotated heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
import torch

from magsuture.errors import ConfigError, InputError
from magsuture.geometry import direction_bits, wrap_angle
from magsuture.nn.model import IMAGENET_MEAN, IMAGENET_STD

__all__ = [
    "AugmentConfig",
    "Sample",
    "rotate_sample",
    "jitter_hsl",
    "augment_sample",
    "normalize",
    "normalize_array",
]


@dataclass(frozen=True)
class AugmentConfig:
    """How strongly :func:`augment_sample` perturbs a sample.

    Parameters
    ----------
    rotate_probability : float
        Chance of a rotation (the dish is round, so any angle is a plausible view).
    max_rotation_deg : float
        Rotation angle drawn uniformly from [-max, max] degrees.
    color_probability : float
        Chance of a hue/saturation/lightness change.
    hue_shift_deg : float
        Hue shift drawn uniformly from [-hue_shift_deg, hue_shift_deg] degrees.
    saturation_range, lightness_range : tuple of float
        Multiplicative factors drawn uniformly from these ranges (multiplying keeps the black
        outside the dish circle black).
    """

    rotate_probability: float = 1.0
    max_rotation_deg: float = 180.0
    color_probability: float = 0.8
    hue_shift_deg: float = 10.0
    saturation_range: tuple[float, float] = (0.7, 1.3)
    lightness_range: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self) -> None:
        for name in ("rotate_probability", "color_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"augmentation: {name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("saturation_range", "lightness_range"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ConfigError(f"augmentation: {name} must be (low, high) with 0 <= low <= high, got {(lo, hi)}")
        if self.max_rotation_deg < 0 or self.hue_shift_deg < 0:
            raise ConfigError("augmentation: max_rotation_deg and hue_shift_deg must be >= 0")


class Sample(NamedTuple):
    """One training sample (see the module docstring for shapes)."""

    image: np.ndarray
    mask: np.ndarray
    bits: np.ndarray
    theta: float


def _check(image: np.ndarray, mask: np.ndarray | None = None, bits: np.ndarray | None = None) -> None:
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"augmentation: image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
    if mask is not None and mask.shape != image.shape[:2]:
        raise InputError(f"augmentation: mask has shape {mask.shape}; expected {image.shape[:2]} like the image")
    if bits is not None and bits.shape != (4,):
        raise InputError(f"augmentation: bits has shape {bits.shape}; expected (4,)")


def rotate_sample(image: np.ndarray, mask: np.ndarray, bits: np.ndarray, theta: float, angle_rad: float) -> Sample:
    """Rotate a sample by ``angle_rad`` counter-clockwise as seen, about the image centre.

    A counter-clockwise rotation in the image is a counter-clockwise rotation in the dish frame
    (both have y up as seen), so the heading becomes ``wrap_angle(theta + angle_rad)`` and
    ``angle_up``/``angle_left`` are :func:`~magsuture.geometry.direction_bits` of it.
    ``tip_visible``/``tail_visible`` are kept (the dish circle, centred in the crop, stays in
    view). Pixels rotated in from outside are black.

    Parameters
    ----------
    image : numpy.ndarray, (H, W, 3) uint8
        Bilinear interpolation.
    mask : numpy.ndarray, (H, W) uint8
        Nearest-neighbour interpolation (stays binary).
    bits : numpy.ndarray, (4,)
    theta : float
        Dish heading in radians, NaN when no needle is present (the direction bits are then kept).
    angle_rad : float

    Returns
    -------
    Sample
    """
    image, mask, bits = np.asarray(image), np.asarray(mask), np.asarray(bits, dtype=float)
    _check(image, mask, bits)
    h, w = mask.shape
    # cv2's positive angle is counter-clockwise with y down, i.e. counter-clockwise as seen.
    m = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), math.degrees(angle_rad), 1.0)
    out_image = cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    out_mask = cv2.warpAffine(mask, m, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out_bits = bits.copy()
    if math.isfinite(theta):
        new_theta = float(wrap_angle(theta + angle_rad))
        up, left = direction_bits(new_theta)
        out_bits[0], out_bits[1] = float(up), float(left)
    else:
        new_theta = float("nan")
    return Sample(out_image, out_mask, out_bits, new_theta)


def jitter_hsl(image: np.ndarray, *, hue_shift_deg: float = 0.0, saturation_scale: float = 1.0, lightness_scale: float = 1.0) -> np.ndarray:
    """Shift the hue and scale the saturation and lightness of an RGB image (HLS colour space).

    Parameters
    ----------
    image : numpy.ndarray, (H, W, 3) uint8 RGB
    hue_shift_deg : float
        Added to the hue, modulo 360 degrees.
    saturation_scale, lightness_scale : float
        Factors of S and L (in [0, 1], clipped).

    Returns
    -------
    numpy.ndarray, (H, W, 3) uint8 RGB
    """
    image = np.asarray(image)
    _check(image)
    hls = cv2.cvtColor(image.astype(np.float32) / 255.0, cv2.COLOR_RGB2HLS)  # H in [0, 360), L, S in [0, 1]
    hls[..., 0] = np.mod(hls[..., 0] + hue_shift_deg, 360.0)
    hls[..., 1] = np.clip(hls[..., 1] * lightness_scale, 0.0, 1.0)
    hls[..., 2] = np.clip(hls[..., 2] * saturation_scale, 0.0, 1.0)
    rgb = cv2.cvtColor(hls, cv2.COLOR_HLS2RGB)
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


def augment_sample(
    image: np.ndarray,
    mask: np.ndarray,
    bits: np.ndarray,
    theta: float,
    *,
    rng: np.random.Generator,
    config: AugmentConfig = AugmentConfig(),
) -> Sample:
    """A random rotation and colour change of one sample (see :class:`AugmentConfig`).

    Parameters
    ----------
    image, mask, bits, theta
        As in :func:`rotate_sample`.
    rng : numpy.random.Generator
    config : AugmentConfig
    """
    sample = Sample(np.asarray(image), np.asarray(mask), np.asarray(bits, dtype=float), float(theta))
    if rng.random() < config.rotate_probability:
        angle = math.radians(rng.uniform(-config.max_rotation_deg, config.max_rotation_deg))
        sample = rotate_sample(*sample, angle)
    if rng.random() < config.color_probability:
        jittered = jitter_hsl(
            sample.image,
            hue_shift_deg=rng.uniform(-config.hue_shift_deg, config.hue_shift_deg),
            saturation_scale=rng.uniform(*config.saturation_range),
            lightness_scale=rng.uniform(*config.lightness_range),
        )
        sample = sample._replace(image=jittered)
    return sample


def normalize_array(
    batch: np.ndarray,
    *,
    mean: tuple[float, float, float] = IMAGENET_MEAN,
    std: tuple[float, float, float] = IMAGENET_STD,
) -> np.ndarray:
    """uint8 RGB images to the network's float32 input, in numpy.

    Parameters
    ----------
    batch : numpy.ndarray, (N, H, W, 3) or (H, W, 3) uint8 RGB
    mean, std : tuple of float
        Per channel, applied after scaling to [0, 1].

    Returns
    -------
    numpy.ndarray, (N, 3, H, W) float32, C-contiguous
    """
    batch = np.asarray(batch)
    if batch.ndim == 3:
        batch = batch[None]
    if batch.dtype != np.uint8 or batch.ndim != 4 or batch.shape[3] != 3:
        raise InputError(f"normalize: expected uint8 RGB images (N, H, W, 3) or (H, W, 3), got {batch.shape} {batch.dtype}")
    scale = (1.0 / (255.0 * np.asarray(std, dtype=np.float32))).astype(np.float32)
    offset = (np.asarray(mean, dtype=np.float32) / np.asarray(std, dtype=np.float32)).astype(np.float32)
    out = batch.astype(np.float32) * scale - offset
    return np.ascontiguousarray(out.transpose(0, 3, 1, 2))


def normalize(
    batch: np.ndarray,
    *,
    mean: tuple[float, float, float] = IMAGENET_MEAN,
    std: tuple[float, float, float] = IMAGENET_STD,
) -> torch.Tensor:
    """uint8 RGB images to the network's input tensor: ``(x / 255 - mean) / std``, NCHW float32.

    Parameters
    ----------
    batch : numpy.ndarray, (N, H, W, 3) or (H, W, 3) uint8 RGB

    Returns
    -------
    torch.Tensor, (N, 3, H, W) float32
    """
    return torch.from_numpy(normalize_array(batch, mean=mean, std=std))
