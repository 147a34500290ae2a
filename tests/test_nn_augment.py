"""Augmentation: rotation moves mask, image and heading bits together; colour jitter; normalisation."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import ConfigError, InputError
from magsuture.geometry import direction_bits, heading_dish_to_px, wrap_angle
from magsuture.nn.augment import AugmentConfig, augment_sample, jitter_hsl, normalize, normalize_array, rotate_sample

torch.set_num_threads(1)


def _needle_sample(size=64, theta=0.0, length=40, tip_visible=1.0, tail_visible=0.0):
    """A needle line through the image centre at dish heading theta, drawn into image and mask."""
    c = (size - 1) / 2.0
    a = heading_dish_to_px(theta)  # image angle atan2(dv, du)
    du, dv = math.cos(a) * length / 2, math.sin(a) * length / 2
    tip = (c + du, c + dv)
    tail = (c - du, c - dv)
    shift = 4  # sub-pixel drawing
    pts = [tuple(int(round(v * (1 << shift))) for v in p) for p in (tail, tip)]
    mask = np.zeros((size, size), np.uint8)
    cv2.line(mask, pts[0], pts[1], 1, thickness=3, lineType=cv2.LINE_8, shift=shift)
    image = np.zeros((size, size, 3), np.uint8)
    image[..., 1] = 40
    image[mask > 0] = (200, 180, 160)
    up, left = direction_bits(theta)
    bits = np.array([float(up), float(left), tip_visible, tail_visible])
    return image, mask, bits


def test_rotation_by_90_degrees_is_rot90_and_updates_bits():
    size = 64
    image, mask, bits = _needle_sample(size, theta=0.0)
    mask = np.zeros((size, size), np.uint8)
    mask[30:34, 36:56] = 1  # planted rectangle right of the centre: a needle heading +x (dish)
    image[...] = 0
    image[mask > 0] = (255, 128, 7)
    theta = 0.3
    bits = np.array([*map(float, direction_bits(theta)), 1.0, 0.0])
    out = rotate_sample(image, mask, bits, theta, math.pi / 2)
    np.testing.assert_array_equal(out.mask, np.rot90(mask))  # counter-clockwise as seen
    assert np.abs(out.image.astype(int) - np.rot90(image).astype(int)).max() <= 1
    ys, xs = np.nonzero(out.mask)
    assert ys.max() < 31.5 and np.all((xs >= 30) & (xs <= 33))  # now above the centre: heading +y
    assert out.theta == pytest.approx(theta + math.pi / 2)
    # 0.3 rad: up, right; 0.3 + 90 deg: up, left
    np.testing.assert_array_equal(bits[:2], [1.0, 0.0])
    np.testing.assert_array_equal(out.bits, [1.0, 1.0, 1.0, 0.0])


def test_rotation_by_180_degrees_flips_both_direction_bits():
    image, mask, bits = _needle_sample(64, theta=0.3, tail_visible=1.0, tip_visible=0.0)
    out = rotate_sample(image, mask, bits, 0.3, math.pi)
    np.testing.assert_array_equal(out.mask, np.rot90(mask, 2))
    assert out.theta == pytest.approx(0.3 - math.pi)
    np.testing.assert_array_equal(out.bits, [0.0, 1.0, 0.0, 1.0])  # down and left; visibility kept


@settings(max_examples=60, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi, allow_nan=False),
    phi=st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False),
)
def test_rotated_bits_are_bits_of_rotated_heading(theta, phi):
    image = np.zeros((8, 8, 3), np.uint8)
    mask = np.zeros((8, 8), np.uint8)
    bits = np.array([0.0, 0.0, 1.0, 0.0])
    out = rotate_sample(image, mask, bits, theta, phi)
    assert out.theta == pytest.approx(wrap_angle(theta + phi), abs=1e-9)
    up, left = direction_bits(theta + phi)
    new_up, new_left = direction_bits(out.theta)
    if abs(math.sin(theta + phi)) > 1e-9:
        assert out.bits[0] == float(up) == float(new_up)
    if abs(math.cos(theta + phi)) > 1e-9:
        assert out.bits[1] == float(left) == float(new_left)
    np.testing.assert_array_equal(out.bits[2:], [1.0, 0.0])


@pytest.mark.parametrize(("theta", "phi"), [(0.2, 0.7), (2.0, -1.1), (-2.5, 2.9), (1.0, 3.0)])
def test_mask_rotates_with_the_heading(theta, phi):
    """A needle drawn at theta and rotated by phi overlaps the needle drawn at theta + phi."""
    image, mask, bits = _needle_sample(96, theta=theta, length=70)
    out = rotate_sample(image, mask, bits, theta, phi)
    _, expected, expected_bits = _needle_sample(96, theta=theta + phi, length=70)
    inter = np.logical_and(out.mask, expected).sum()
    union = np.logical_or(out.mask, expected).sum()
    assert inter / union > 0.6
    np.testing.assert_array_equal(out.bits, expected_bits)
    assert set(np.unique(out.mask)) <= {0, 1}


def test_rotation_without_needle_keeps_bits_and_nan():
    image, mask, _ = _needle_sample(32)
    bits = np.array([0.0, 0.0, 0.0, 0.0])
    out = rotate_sample(image, np.zeros_like(mask), bits, float("nan"), 1.0)
    assert math.isnan(out.theta)
    np.testing.assert_array_equal(out.bits, bits)


def test_rotation_refuses_mismatched_mask():
    image, mask, bits = _needle_sample(32)
    with pytest.raises(InputError, match="mask has shape"):
        rotate_sample(image, mask[:, :-1], bits, 0.0, 0.1)


def test_hsl_jitter_planted_colours():
    red = np.zeros((2, 2, 3), np.uint8)
    red[...] = (255, 0, 0)
    np.testing.assert_array_equal(jitter_hsl(red, hue_shift_deg=120.0), np.broadcast_to(np.uint8([0, 255, 0]), (2, 2, 3)))
    np.testing.assert_array_equal(jitter_hsl(red, hue_shift_deg=360.0), red)
    grey = jitter_hsl(red, saturation_scale=0.0)
    assert np.all(grey[..., 0] == grey[..., 1]) and np.all(grey[..., 1] == grey[..., 2])
    np.testing.assert_array_equal(jitter_hsl(red, lightness_scale=0.0), np.zeros_like(red))


def test_hsl_jitter_identity_and_black_background():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    image[:4] = 0
    same = jitter_hsl(image)
    assert np.abs(same.astype(int) - image.astype(int)).max() <= 1
    out = jitter_hsl(image, hue_shift_deg=15, saturation_scale=1.2, lightness_scale=1.1)
    np.testing.assert_array_equal(out[:4], 0)


def test_augment_sample_is_reproducible_and_consistent():
    image, mask, bits = _needle_sample(64, theta=0.4)
    a = augment_sample(image, mask, bits, 0.4, rng=np.random.default_rng(7))
    b = augment_sample(image, mask, bits, 0.4, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.mask, b.mask)
    up, left = direction_bits(a.theta)
    np.testing.assert_array_equal(a.bits[:2], [float(up), float(left)])
    assert a.mask.sum() > 0.7 * mask.sum()
    none = augment_sample(image, mask, bits, 0.4, rng=np.random.default_rng(7), config=AugmentConfig(rotate_probability=0.0, color_probability=0.0))
    np.testing.assert_array_equal(none.image, image)
    assert none.theta == 0.4
    with pytest.raises(ConfigError, match="rotate_probability"):
        AugmentConfig(rotate_probability=1.5)


def test_normalize_values_and_layout():
    batch = np.zeros((2, 4, 6, 3), np.uint8)
    batch[1, 2, 3] = (255, 0, 128)
    x = normalize(batch)
    assert isinstance(x, torch.Tensor) and x.dtype == torch.float32 and x.shape == (2, 3, 4, 6)
    mean, std = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])
    expected = (np.array([1.0, 0.0, 128 / 255]) - mean) / std
    np.testing.assert_allclose(x[1, :, 2, 3].numpy(), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(x[0, :, 0, 0].numpy(), -mean / std, rtol=1e-6)
    single = normalize_array(batch[1])
    assert single.shape == (1, 3, 4, 6) and single.flags.c_contiguous
    np.testing.assert_array_equal(single[0], x[1].numpy())
    with pytest.raises(InputError, match="uint8 RGB"):
        normalize(batch.astype(np.float32))
