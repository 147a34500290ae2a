"""Pre-processing: crop, circle mask, resize, normalise, and the net <-> frame pixel map."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration
from magsuture.localize.paper.preprocess import IMAGENET_MEAN, IMAGENET_STD, NetGeometry, Preprocessor, default_crop_px


def reference(frame: np.ndarray, geometry: NetGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The same pre-processing written the obvious, allocating way."""
    c = geometry.crop_px
    u0, v0 = geometry.crop_origin_px
    pad = c + 2
    big = np.pad(frame, ((pad, pad), (pad, pad), (0, 0)))
    crop = big[v0 + pad : v0 + pad + c, u0 + pad : u0 + pad + c].copy()
    cu, cv = geometry.dish.center_px
    vv, uu = np.mgrid[0:c, 0:c]
    outside = (uu + u0 - cu) ** 2 + (vv + v0 - cv) ** 2 > geometry.dish.radius_px**2
    crop[outside] = 0
    s = geometry.input_size
    rgb = cv2.resize(crop, (s, s), interpolation=cv2.INTER_AREA)[..., ::-1]
    norm = (rgb.astype(np.float64) / 255.0 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    return rgb, norm.transpose(2, 0, 1)[None]


def random_frame(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    "center, radius, size, shape",
    [
        ((160.0, 120.0), 100.0, 64, (240, 320)),  # crop inside the frame
        ((30.4, 200.7), 90.0, 64, (240, 320)),  # crop leaves the frame on the left: zero padding
        ((300.0, 20.0), 60.0, 32, (240, 320)),  # leaves on the right and the top
    ],
)
def test_matches_reference(center, radius, size, shape):
    dish = DishCalibration(center, radius)
    pre = Preprocessor(dish, size)
    frame = random_frame(*shape)
    out = pre(frame)
    rgb, norm = reference(frame, pre.geometry)
    np.testing.assert_array_equal(out.rgb, rgb)
    assert out.batch.dtype == np.float32 and out.batch.shape == (1, 3, size, size)
    np.testing.assert_allclose(out.batch, norm, atol=1e-5)


def test_bgr_becomes_rgb_and_outside_dish_is_zero():
    dish = DishCalibration((100.0, 100.0), 80.0)
    pre = Preprocessor(dish, 64)
    frame = np.zeros((200, 200, 3), np.uint8)
    frame[...] = (255, 10, 0)  # pure-ish blue in BGR
    rgb = pre(frame).rgb
    g = pre.geometry
    vv, uu = np.mgrid[0:64, 0:64]
    uv = g.net_to_frame(np.stack([uu, vv], axis=-1))
    r = np.hypot(uv[..., 0] - 100.0, uv[..., 1] - 100.0)
    k = 1.0 / g.scale  # frame pixels per net pixel
    inside, outside = r < 80.0 - k, r > 80.0 + k
    assert np.all(rgb[inside] == (0, 10, 255))
    assert np.all(rgb[outside] == 0)


def test_buffers_are_reused_and_frame_size_may_change():
    dish = DishCalibration((100.0, 80.0), 70.0)
    pre = Preprocessor(dish, 32)
    a = pre(random_frame(160, 200, 1))
    b = pre(random_frame(160, 200, 2))
    assert a.rgb is b.rgb and a.batch is b.batch
    small = random_frame(100, 120, 3)  # the crop now leaves the frame
    c = pre(small)
    np.testing.assert_array_equal(c.rgb, reference(small, pre.geometry)[0])


def test_planted_spot_lands_where_the_map_says():
    dish = DishCalibration((400.3, 300.8), 250.0)
    pre = Preprocessor(dish, 128)
    frame = np.zeros((600, 800, 3), np.uint8)
    spot = np.array([463.0, 251.0])
    cv2.circle(frame, (int(spot[0]), int(spot[1])), 6, (255, 255, 255), -1)
    rgb = pre(frame).rgb[..., 0].astype(float)
    vv, uu = np.mgrid[0 : rgb.shape[0], 0 : rgb.shape[1]]
    centroid = np.array([(uu * rgb).sum(), (vv * rgb).sum()]) / rgb.sum()
    np.testing.assert_allclose(centroid, pre.frame_to_net(spot), atol=0.05)


def test_dish_centre_maps_to_input_centre():
    # Paper: dish radius ~512 px, crop 1024, input 512. A centre on a half pixel is exact.
    exact = NetGeometry.around(DishCalibration((640.5, 511.5), 512.0), 512)
    assert exact.crop_px == 1024
    np.testing.assert_allclose(exact.frame_to_net(exact.dish.center_px), [255.5, 255.5], atol=1e-12)
    # Any other centre is off by at most half a frame pixel (the crop is pixel-aligned).
    for centre in [(640.3, 511.7), (12.0, 900.99), (333.25, 20.5)]:
        g = NetGeometry.around(DishCalibration(centre, 300.0), 256)
        off = g.frame_to_net(centre) - (256 - 1) / 2
        assert np.all(np.abs(off) <= 0.5 * g.scale + 1e-12)


def test_default_crop_side():
    assert default_crop_px(512.0, 512) == 1024  # paper: snapped to the fast integer factor
    assert default_crop_px(400.0, 512) == int(np.ceil(800 * 1.02))
    for r in (100.0, 257.3, 700.0):
        c = default_crop_px(r, 512)
        assert 2 * r <= c <= 2 * r * 1.04 + 1


@settings(max_examples=60, deadline=None)
@given(
    cu=st.floats(-200, 2000),
    cv=st.floats(-200, 2000),
    radius=st.floats(20, 900),
    size=st.sampled_from([64, 256, 512]),
    u=st.floats(-3000, 3000),
    v=st.floats(-3000, 3000),
)
def test_mapping_round_trip(cu, cv, radius, size, u, v):
    g = NetGeometry.around(DishCalibration((cu, cv), radius), size)
    p = np.array([u, v])
    np.testing.assert_allclose(g.net_to_frame(g.frame_to_net(p)), p, atol=1e-8 * (1 + abs(p).max()))
    np.testing.assert_allclose(g.frame_to_net(g.net_to_frame(p)), p, atol=1e-8 * (1 + abs(p).max()))
    # Distances scale by net_px_per_mm / px_per_mm, so lengths in mm agree both ways.
    q = p + np.array([10.0, -4.0])
    d_frame = np.linalg.norm(g.net_to_frame(q) - g.net_to_frame(p))
    assert d_frame * g.dish.mm_per_px == pytest.approx(np.linalg.norm(q - p) / g.net_px_per_mm, rel=1e-9)


def test_region_of_interest_mode():
    dish = DishCalibration((320.0, 240.0), 230.0)
    frame = random_frame(480, 640, 5)
    pre = Preprocessor(dish, 64, crop_px=128, center_px=(150.0, 300.0))
    g = pre.geometry
    assert np.all(np.abs(np.subtract(g.crop_center_px, (150.0, 300.0))) <= 0.5)
    np.testing.assert_array_equal(pre(frame).rgb, reference(frame, g)[0])
    g2 = pre.recenter((600.0, 30.0))  # partly outside the dish and the frame
    assert g2.crop_px == 128 and g2.crop_origin_px != g.crop_origin_px
    np.testing.assert_array_equal(pre(frame).rgb, reference(frame, g2)[0])


@pytest.mark.parametrize(
    "bad, found",
    [
        (np.zeros((10, 10), np.uint8), "shape (10, 10)"),
        (np.zeros((10, 10, 3), np.float32), "dtype float32"),
        (None, "NoneType"),
    ],
)
def test_refuses_bad_frames(bad, found):
    pre = Preprocessor(DishCalibration((5.0, 5.0), 4.0), 16)
    with pytest.raises(InputError, match="BGR uint8") as info:
        pre(bad)
    assert found in str(info.value)
