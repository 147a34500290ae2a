"""The tip read from the frame: end patches in the needle's frame, EndNet, and its place in the pipeline."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from magsuture.geometry import NEEDLE_DIAMETER_MM, DishCalibration, direction_bits
from magsuture.localize.paper.correction import bits_reverse, correct_pose
from magsuture.localize.rescue.polarity import (
    PATCH_COLS,
    PATCH_ROWS,
    ENDNET_PATH,
    EndCall,
    bits_log_odds,
    endnet_logits,
    call_tip,
    end_patch,
    labelled_end_patches,
    load_endnet,
    tip_index,
)
from magsuture.nn.endnet import EndNet, augment_patches, train_endnet
from magsuture.sim.render import SceneRenderer
from magsuture.sim.scene import sample_scene

PPM = 11.8


def test_a_point_lands_where_its_millimetres_say_in_any_direction():
    for angle in np.deg2rad([0.0, 33.0, 90.0, -150.0]):
        img = np.full((400, 400, 3), 100, np.uint8)
        end = np.array([200.0, 200.0])
        out = np.array([math.cos(angle), math.sin(angle)])
        normal = np.array([-out[1], out[0]])
        spot = end + PPM * (1.0 * out + 0.5 * normal)  # 1 mm beyond the end, 0.5 mm to the side
        cv2.circle(img, tuple(int(round(c)) for c in spot), 2, (250, 250, 250), -1)
        patch = end_patch(img, end, out * 7.0, PPM)
        assert patch.shape == (3, PATCH_ROWS, PATCH_COLS) and patch.dtype == np.float32
        row, col = np.unravel_index(np.argmax(patch[0]), patch[0].shape)
        assert abs(col - 53) <= 1  # column 43 is the end, 0.1 mm a column
        assert abs(row - (PATCH_ROWS - 1) / 2 - 5) <= 1.5


def test_a_patch_does_not_depend_on_the_fluids_brightness_or_the_cameras_gain():
    rng = np.random.default_rng(0)
    img = rng.integers(60, 140, (300, 300, 3)).astype(np.float64)
    end, out = np.array([150.0, 150.0]), np.array([1.0, 0.0])
    a = end_patch(img.astype(np.uint8), end, out, PPM)
    b = end_patch(np.clip(0.5 * img + 40, 0, 255).astype(np.uint8), end, out, PPM)
    assert np.allclose(np.median(a.reshape(3, -1), axis=1), 0.0, atol=1e-5)
    assert np.abs(a - b).mean() < 0.05 * np.abs(a).mean() + 0.02


def _bar_patch(rng, tapered: bool) -> np.ndarray:
    """A needle-wide bar that ends square or narrows to a point, random colours and heading."""
    img = np.empty((240, 240, 3), np.uint8)
    img[:] = rng.integers(40, 220, 3)
    theta = rng.uniform(-math.pi, math.pi)
    d = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-d[1], d[0]])
    end = np.array([120.0, 120.0])
    half = 0.5 * NEEDLE_DIAMETER_MM * PPM
    heel = end - (1.8 * PPM if tapered else 0.0) * d
    tail = end - 12 * PPM * d
    tip_side = [end] if tapered else [end + half * n, end - half * n]
    poly = np.array([tail + half * n, heel + half * n, *tip_side, heel - half * n, tail - half * n])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], tuple(int(c) for c in rng.integers(0, 255, 3)), cv2.LINE_AA, shift=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    at = end + rng.uniform(-0.5, 0.5) * PPM * d
    return end_patch(img, at, d, PPM)


def test_endnet_learns_a_point_from_a_square_end_whatever_the_colours():
    rng = np.random.default_rng(1)
    train = [(_bar_patch(rng, t), t) for t in rng.random(400) < 0.5]
    test = [(_bar_patch(rng, t), t) for t in rng.random(200) < 0.5]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a net this small only loses to a second thread's hand-offs
    try:
        net = train_endnet(np.stack([p for p, _ in train]), np.array([t for _, t in train]), steps=150, batch=32, seed=0)
        with torch.inference_mode():
            logits = net(torch.from_numpy(np.stack([p for p, _ in test]))).numpy()
    finally:
        torch.set_num_threads(threads)
    accuracy = np.mean((logits > 0) == np.array([t for _, t in test]))
    assert accuracy > 0.9


def test_augmentation_keeps_shapes_and_unit_contrast():
    x = torch.randn(8, 3, PATCH_ROWS, PATCH_COLS)
    y = augment_patches(x, torch.Generator().manual_seed(0))
    assert y.shape == x.shape and torch.isfinite(y).all()
    assert torch.allclose(y.flatten(1).std(dim=1), torch.ones(8), atol=1e-3)


def test_correct_pose_takes_the_images_tip_over_the_bits():
    a, b = np.array([-10.0, 0.0]), np.array([10.0, 0.0])
    bits_a_to_b = np.array([*direction_bits(0.0), 1.0, 1.0])
    by_bits = correct_pose(a, b, bits_a_to_b)
    by_image = correct_pose(a, b, bits_a_to_b, tip_index=0)
    assert not by_bits.flipped and abs(by_bits.theta) < 1e-9
    assert by_image.flipped and abs(abs(by_image.theta) - math.pi) < 1e-9
    assert np.allclose(by_image.seen_tip_mm, a) and np.allclose(by_image.seen_tail_mm, b)
    assert np.allclose(correct_pose(a, b, bits_a_to_b, tip_index=1).theta, by_bits.theta)


def test_without_weights_there_is_no_call(tmp_path):
    assert load_endnet(str(tmp_path / "none.pt")) is None
    img = np.zeros((100, 100, 3), np.uint8)
    assert call_tip(img, np.array([[10.0, 10.0], [90.0, 90.0]]), PPM, net=None) is None or ENDNET_PATH.is_file()


class _Labels:
    """The few fields of VideoLabels that labelled_end_patches reads."""

    def __init__(self, tip, tail, tip_visible, tail_visible):
        self.dish = DishCalibration((120.0, 120.0), 42.5 * PPM)
        self.present = np.array([True, True, False])
        self.tip_px, self.tail_px = np.array([tip] * 3, float), np.array([tail] * 3, float)
        self.tip_visible, self.tail_visible = np.array(tip_visible), np.array(tail_visible)


def test_labelled_patches_come_from_visible_ends_only_labelled_by_end():
    labels = _Labels((200.0, 120.0), (40.0, 120.0), [True, False, True], [True, True, True])
    frames = [(i, np.full((240, 240, 3), 90, np.uint8)) for i in range(3)]
    x, target = labelled_end_patches(frames, labels, np.random.default_rng(0), copies=2)
    # frame 0: both ends, frame 1: the tail only, frame 2: no needle; per end two shaken patches and one without the end
    assert x.shape == (9, 3, PATCH_ROWS, PATCH_COLS)
    assert target.tolist() == [1, 1, 0.5, 0, 0, 0.5, 0, 0, 0.5]


@pytest.mark.skipif(not ENDNET_PATH.is_file(), reason="no shipped EndNet weights")
def test_the_shipped_endnet_finds_the_tip_of_a_rendered_needle_at_every_heading():
    scene = sample_scene("A", np.random.default_rng(424242))
    renderer = SceneRenderer(scene, np.random.default_rng(7))
    dish = scene.dish
    right = 0
    headings = np.deg2rad(np.arange(-180, 180, 30) + 7.0)
    for theta in headings:
        frame = renderer.render((2.0, -3.0), float(theta))
        ends = np.stack([frame.tail_px, frame.tip_px])
        call = call_tip(frame.frame_bgr, ends, dish.px_per_mm)
        right += call.tip_index == 1
    assert right >= len(headings) - 1


@given(st.floats(-math.pi, math.pi), st.booleans())
def test_sure_bits_alone_give_the_papers_rule(theta, swap):
    """With sure bits and no image evidence the soft log-odds decide as the paper's hard rule."""
    up, left = direction_bits(theta)
    a, b = np.zeros(2), np.array([math.cos(theta), math.sin(theta)])
    if swap:
        a, b = b, a
    z = bits_log_odds(a, b, 0.98 if up else 0.02, 0.98 if left else 0.02)
    assert (z > 0) != bits_reverse(a, b, 0.98 if up else 0.02, 0.98 if left else 0.02)


def test_sure_image_evidence_overrules_unsure_bits_and_not_sure_ones():
    ends = np.array([[-10.0, 0.0], [10.0, 0.0]])  # horizontal: angle_left decides
    unsure = np.array([0.5, 0.4, 1.0, 1.0])  # leans a -> b, barely
    sure = np.array([0.5, 0.001, 1.0, 1.0])  # a -> b, surely
    says_a = EndCall(logits=np.array([3.0, -3.0]))
    assert tip_index(says_a, ends, unsure) == 0
    assert tip_index(says_a, ends, sure) == 1
    assert tip_index(None, ends, sure) is None


def test_the_numpy_forward_pass_is_endnets():
    torch.manual_seed(3)
    net = EndNet(PATCH_COLS).eval()
    weights = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    x = torch.randn(5, 3, PATCH_ROWS, PATCH_COLS)
    with torch.inference_mode():
        want = net(x).numpy()
    got = endnet_logits(weights, x.numpy())
    assert np.allclose(got, want, atol=1e-4 * (1 + np.abs(want).max()))


@pytest.mark.skipif(not ENDNET_PATH.is_file(), reason="no shipped EndNet weights")
@pytest.mark.parametrize("theta_deg", [8.0, 135.0, -60.0])
def test_the_pipeline_takes_the_tip_the_frame_shows_over_unsure_wrong_bits(theta_deg, monkeypatch):
    import magsuture.localize.pipeline as pipeline
    from magsuture.geometry import angle_difference, needle_endpoints
    from magsuture.localize import LocalizerConfig, NetGeometry, analyse_mask

    scene = sample_scene("A", np.random.default_rng(515151))
    theta, center = math.radians(theta_deg), np.array([3.0, -2.0])
    frame = SceneRenderer(scene, np.random.default_rng(3)).render(center, theta).frame_bgr
    geo = NetGeometry.around(scene.dish, 256)
    tip, tail = needle_endpoints(center, theta)
    a, b = geo.mm_to_net(tail), geo.mm_to_net(tip)
    u = (b - a) / np.linalg.norm(b - a)
    n = np.array([-u[1], u[0]]) * geo.length_mm_to_net_px(NEEDLE_DIAMETER_MM) / 2
    mask = np.zeros((256, 256), np.float32)
    cv2.fillPoly(mask, [np.round(np.array([a + n, b + n, b - n, a - n]) * 256).astype(np.int32)], 1.0, shift=8)
    up, left = direction_bits(theta + math.pi)  # the bits lean to the wrong end, unsurely
    bits = np.array([0.4 + 0.2 * up, 0.4 + 0.2 * left, 1.0, 1.0])
    cfg = LocalizerConfig(input_size=256)
    found = analyse_mask(mask, bits, geo, cfg, rng=np.random.default_rng(0), frame_bgr=frame)
    est = found.estimate
    assert est.detected and abs(angle_difference(est.theta, theta)) < math.radians(5)
    # The call is kept in the order of the pose's ends [tail side, tip side] (the overlay shows it).
    assert found.end_call is not None and found.end_call.logits[1] > found.end_call.logits[0]
    monkeypatch.setattr(pipeline, "call_tip", lambda *a, **k: None)  # no image evidence: the bits' rule
    blind = analyse_mask(mask, bits, geo, cfg, rng=np.random.default_rng(0), frame_bgr=frame).estimate
    assert abs(angle_difference(blind.theta, theta + math.pi)) < math.radians(5)
