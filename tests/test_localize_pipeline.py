"""The localizer end to end, on planted network outputs (a fake runner, no torch)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from magsuture.errors import ConfigError, InputError
from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, DishCalibration, angle_difference, direction_bits, needle_endpoints
from magsuture.localize import (
    STAGE_NAMES,
    BiasMap,
    Expectation,
    Localizer,
    LocalizerConfig,
    NetGeometry,
    PoseEstimate,
    Status,
    TrackStatus,
    analyse_mask,
    expectation_region,
    localize_mask,
)

DISH = DishCalibration((640.3, 511.7), 512.0)  # the paper's scale: crop 1024 -> 512
GEO = NetGeometry.around(DISH, 512)
S = 512


def draw_needle(mask, center_mm, theta, *, length_mm=NEEDLE_LENGTH_MM, width_mm=NEEDLE_DIAMETER_MM, geometry=GEO):
    """Rasterise a needle (a rectangle) at a dish pose into a network-input mask."""
    tip, tail = needle_endpoints(np.asarray(center_mm, float), theta, length_mm)
    a, b = geometry.mm_to_net(tail), geometry.mm_to_net(tip)
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]]) * geometry.length_mm_to_net_px(width_mm) / 2
    poly = np.array([a + n, b + n, b - n, a - n])
    cv2.fillPoly(mask, [np.round(poly * 256).astype(np.int32)], 1.0, shift=8)
    return mask


def bits_for(theta, tip=1.0, tail=1.0):
    up, left = direction_bits(theta)
    return np.array([float(up), float(left), tip, tail])


def empty():
    return np.zeros((S, S), np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_planted_bar_is_recovered(seed):
    rng = np.random.default_rng(seed)
    center = rng.uniform(-15, 15, 2)
    theta = rng.uniform(-math.pi, math.pi)
    mask = draw_needle(empty(), center, theta)
    est = localize_mask(mask, bits_for(theta), GEO, rng=rng)
    assert est.detected and est.status == Status.OK and est.reason == "" and est.basis == "both"
    err_net = np.linalg.norm(GEO.frame_to_net(est.center_px) - GEO.mm_to_net(center))
    # Network pixels (1 px = 0.17 mm); the rasterised ends limit it to ~0.65 px worst case, ~0.2 px RMS.
    assert err_net < 0.7
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)
    tip, tail = needle_endpoints(center, theta)
    np.testing.assert_allclose(est.tip_px, DISH.mm_to_px(tip), atol=2.0)  # frame pixels
    np.testing.assert_allclose(est.tail_mm, tail, atol=0.2)
    np.testing.assert_allclose(est.center_mm, DISH.px_to_mm(est.center_px))
    assert est.n_points > 500 and set(est.timings_ms) >= {"cluster", "ransac", "correction"}


def test_bar_beats_a_shorter_look_alike():
    rng = np.random.default_rng(1)
    center, theta = np.array([-8.0, 4.0]), math.radians(20.0)
    mask = draw_needle(empty(), center, theta)
    draw_needle(mask, [18.0, -15.0], math.radians(-60.0), length_mm=0.7 * NEEDLE_LENGTH_MM)
    est = localize_mask(mask, bits_for(theta), GEO, rng=rng)
    assert est.status == Status.OK
    assert np.linalg.norm(est.center_mm - center) < 0.1
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)


def test_needle_half_under_tissue_is_placed_from_its_visible_tail():
    rng = np.random.default_rng(2)
    center, theta = np.array([5.0, -3.0]), math.radians(-35.0)
    mask = draw_needle(empty(), center, theta)
    # A tissue polygon over the tip half (and beyond), drawn in dish mm.
    h = np.array([math.cos(theta), math.sin(theta)])
    nrm = np.array([-h[1], h[0]])
    start = center + 0.05 * NEEDLE_LENGTH_MM * h
    tissue_mm = np.array([start + 4 * nrm, start + 20 * h + 6 * nrm, start + 20 * h - 6 * nrm, start - 4 * nrm])
    tissue = np.round(GEO.mm_to_net(tissue_mm)).astype(np.int32)
    cv2.fillPoly(mask, [tissue], 0.0)
    visible = int((mask > 0.5).sum())
    full = int((draw_needle(empty(), center, theta) > 0.5).sum())
    assert visible < 0.6 * full
    est = localize_mask(mask, bits_for(theta, tip=0.0, tail=1.0), GEO, rng=rng)
    assert est.status == Status.OK and est.basis == "tail"
    err_net = np.linalg.norm(GEO.frame_to_net(est.center_px) - GEO.mm_to_net(center))
    assert err_net < 1.0
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)
    # Trusting a midpoint instead would be off by a quarter of the needle.
    guess = localize_mask(mask, bits_for(theta, tip=0.0, tail=0.0), GEO, rng=rng)
    assert guess.status == Status.BOTH_ENDS_HIDDEN_GUESS and guess.detected
    assert np.linalg.norm(guess.center_mm - center) > 0.2 * NEEDLE_LENGTH_MM


def test_flipped_bits_flip_the_heading():
    rng = np.random.default_rng(3)
    for theta in np.deg2rad([10.0, 80.0, 135.0, -100.0]):
        mask = draw_needle(empty(), [0.0, 0.0], theta)
        right = localize_mask(mask, bits_for(theta), GEO, rng=rng)
        wrong = localize_mask(mask, bits_for(theta + math.pi), GEO, rng=rng)
        assert abs(angle_difference(right.theta, theta)) < math.radians(1.0)
        assert abs(angle_difference(wrong.theta, theta + math.pi)) < math.radians(1.0)
        np.testing.assert_allclose(wrong.tip_px, right.tail_px, atol=1e-6)
        np.testing.assert_allclose(wrong.center_px, right.center_px, atol=1e-6)


class ScriptedRunner:
    """A fake network: draws the needle of the scripted frame, ignores the image."""

    def __init__(self, script):
        self.script = script
        self.calls = 0
        self.shapes = []

    def __call__(self, batch):
        self.shapes.append((batch.shape, batch.dtype))
        mask, bits = self.script(self.calls)
        self.calls += 1
        return mask[None], bits[None]


def edge_scenario(k):
    """A static look-alike edge (0.6 needle lengths) and a needle, hidden at the tip from frame 10."""
    center = np.array([-10.0 + 0.2 * k, 5.0])
    theta = math.radians(15.0)
    mask = empty()
    draw_needle(mask, [15.0, -18.0], math.radians(100.0), length_mm=0.6 * NEEDLE_LENGTH_MM)
    if k < 10:
        draw_needle(mask, center, theta)
        bits = bits_for(theta)
    else:  # only the tail's 0.4 lengths show
        h = np.array([math.cos(theta), math.sin(theta)])
        draw_needle(mask, center - 0.3 * NEEDLE_LENGTH_MM * h, theta, length_mm=0.4 * NEEDLE_LENGTH_MM)
        bits = bits_for(theta, tip=0.0, tail=1.0)
    return mask, bits, center, theta


def run_edge_scenario(config):
    runner = ScriptedRunner(lambda k: edge_scenario(k)[:2])
    loc = Localizer(DISH, runner, config, rng=np.random.default_rng(0))
    frame = np.zeros((1024, 1280, 3), np.uint8)
    errors = []
    for k in range(30):
        res = loc.process(frame, k, k / 60.0)
        errors.append(np.linalg.norm(res.raw.center_mm - edge_scenario(k)[2]))
    return np.array(errors), loc


def test_bias_map_removes_a_static_edge_so_the_hidden_needle_wins():
    errors, loc = run_edge_scenario(LocalizerConfig(tracking=False))
    assert np.all(errors < 0.3)
    assert loc.bias.removed().sum() > 100
    # Without the bias map the edge wins as soon as the needle is half hidden.
    errors, _ = run_edge_scenario(LocalizerConfig(tracking=False, debias=False))
    assert np.all(errors[:10] < 0.3) and np.all(errors[10:] > 10.0)


class BatchScriptedRunner(ScriptedRunner):
    """Like ScriptedRunner, one scripted frame per batch row."""

    def __call__(self, batch):
        self.shapes.append((batch.shape, batch.dtype))
        outs = [self.script(self.calls + j) for j in range(len(batch))]
        self.calls += len(batch)
        return np.stack([m for m, _ in outs]), np.stack([b for _, b in outs])


def test_batched_frames_give_the_same_poses_as_one_at_a_time():
    # The bias map and the track are applied in order after the batch's inference.
    frame = np.zeros((1024, 1280, 3), np.uint8)
    one = Localizer(DISH, ScriptedRunner(lambda k: edge_scenario(k)[:2]), LocalizerConfig(), rng=np.random.default_rng(0))
    singles = [one.process(frame, k, k / 60.0) for k in range(30)]
    runner = BatchScriptedRunner(lambda k: edge_scenario(k)[:2])
    batched = Localizer(DISH, runner, LocalizerConfig(), rng=np.random.default_rng(0))
    results = []
    for k0 in range(0, 30, 7):
        results += batched.process_batch([(frame, k, k / 60.0) for k in range(k0, min(k0 + 7, 30))])
    assert [sh[0][0] for sh in runner.shapes] == [7, 7, 7, 7, 2]
    for a, b in zip(singles, results):
        assert a.frame_index == b.frame_index and a.raw.status == b.raw.status and a.track_status == b.track_status
        np.testing.assert_array_equal(a.raw.center_mm, b.raw.center_mm)
        np.testing.assert_array_equal(a.pose.center_mm, b.pose.center_mm)
    assert np.all(batched.bias.values == one.bias.values)


def test_a_bad_frame_in_a_batch_is_a_value_and_the_others_run():
    center, theta = np.array([3.0, 7.0]), 0.5
    mask = draw_needle(empty(), center, theta)
    runner = BatchScriptedRunner(lambda k: (mask, bits_for(theta)))
    loc = Localizer(DISH, runner, LocalizerConfig(), rng=np.random.default_rng(0))
    frame = np.full((1024, 1280, 3), 128, np.uint8)
    out = loc.process_batch([(frame, 0, 0.0), (None, 1, 1 / 60), (frame, 2, 2 / 60)])
    assert [r.raw.status for r in out] == [Status.OK, Status.FRAME_ERROR, Status.OK]
    assert runner.shapes == [((2, 3, S, S), np.float32)]


class WindowRunner:
    """A fake network over a planted full-input mask that answers for the window the localizer asks."""

    def __init__(self, script):
        self.script, self.k, self.loc, self.sizes = script, 0, None, []

    def __call__(self, batch):
        mask, bits = self.script(self.k)
        self.sizes.append(batch.shape[2])
        if batch.shape[2] != S:
            rows, cols = self.loc.roi_window()
            mask = mask[rows, cols]
        return mask[None], bits[None]


def moving_needle(k):
    center = np.array([-10.0 + 0.5 * k, 4.0 - 0.2 * k]) if k < 12 else np.array([15.0, -12.0])  # jumps at 12
    theta = math.radians(20.0 + 2 * k)
    return draw_needle(empty(), center, theta), bits_for(theta), center


def test_region_of_interest_follows_the_needle_and_falls_back_to_the_whole_dish():
    frame = np.zeros((1024, 1280, 3), np.uint8)
    runner = WindowRunner(lambda k: moving_needle(k)[:2])
    loc = Localizer(DISH, runner, LocalizerConfig(roi_px=256, tracking=False), rng=np.random.default_rng(0))
    runner.loc = loc
    full = Localizer(DISH, ScriptedRunner(lambda k: moving_needle(k)[:2]), LocalizerConfig(tracking=False), rng=np.random.default_rng(0))
    for k in range(16):
        runner.k = k
        res = loc.process(frame, k, k / 60.0)
        ref = full.process(frame, k, k / 60.0)
        assert res.raw.status == Status.OK
        assert np.linalg.norm(res.raw.center_mm - moving_needle(k)[2]) < 0.2
        np.testing.assert_allclose(res.raw.center_mm, ref.raw.center_mm, atol=0.05)
    # Frame 0: the whole dish; 1-11 the window; 12 the needle jumped half out of it: the whole dish; then windows again.
    assert runner.sizes[:14] == [S] + [256] * 12 + [S] and runner.sizes[14:] == [256, 256, 256]
    assert loc.roi_frames == 14
    assert loc.roi_window() is not None and loc.roi_window()[0].stop - loc.roi_window()[0].start == 256
    with pytest.raises(ConfigError, match="roi_px"):
        LocalizerConfig(roi_px=100)


def test_localizer_reports_frame_pixels_timings_and_rows():
    center, theta = np.array([3.0, 7.0]), math.radians(-150.0)
    mask = draw_needle(empty(), center, theta)
    runner = ScriptedRunner(lambda k: (mask, bits_for(theta)))
    loc = Localizer(DISH, runner, LocalizerConfig(), rng=np.random.default_rng(0))
    frame = np.full((1024, 1280, 3), 128, np.uint8)
    for k in range(3):
        res = loc.process(frame, k, k / 60.0)
    assert runner.shapes[0] == ((1, 3, S, S), np.float32)
    assert res.raw.status == Status.OK and res.track_status == TrackStatus.MEASURED
    np.testing.assert_allclose(res.pose.center_px, DISH.mm_to_px(center), atol=1.0)
    assert set(res.timings_ms) == set(STAGE_NAMES) and res.timings_ms["total"] >= res.timings_ms["network"]
    row = res.as_row()
    assert row["frame"] == 2 and row["status"] == 0 and row["stage_ms"].shape == (len(STAGE_NAMES),)
    assert row["track_status"] == int(TrackStatus.MEASURED)
    np.testing.assert_allclose(row["center_px"], res.raw.center_px)


def test_bad_frames_and_empty_masks_are_values_with_a_reason():
    runner = ScriptedRunner(lambda k: (empty(), np.array([0.5, 0.5, 1.0, 1.0])))
    loc = Localizer(DISH, runner, LocalizerConfig(), rng=np.random.default_rng(0))
    res = loc.process(None, 0, 0.0)
    assert res.raw.status == Status.FRAME_ERROR and "BGR uint8" in res.raw.reason and runner.calls == 0
    assert res.track_status == TrackStatus.LOST and not res.pose.detected
    res = loc.process(np.zeros((100, 100, 3), np.uint8), 1, 1 / 60)
    assert res.raw.status == Status.NO_MASK_PIXELS and "mask threshold" in res.raw.reason
    assert not res.raw.detected and np.all(np.isnan(res.raw.center_px)) and math.isnan(res.raw.theta)
    assert res.as_row()["detected"] is False


def test_failure_statuses():
    rng = np.random.default_rng(0)
    est = localize_mask(empty(), [1, 1, 1, 1], GEO, rng=rng)
    assert est.status == Status.NO_MASK_PIXELS and not est
    speckle = empty()
    speckle[::9, ::9] = 1.0
    est = localize_mask(speckle, [1, 1, 1, 1], GEO, rng=rng)
    assert est.status == Status.NO_CLUSTER and "N_min=19" in est.reason
    blob = cv2.circle(empty(), (256, 256), 15, 1.0, -1)
    est = localize_mask(blob, [1, 1, 1, 1], GEO, LocalizerConfig(n_min_factor=30.0), rng=rng)
    assert est.status == Status.TOO_FEW_INLIERS and "inliers" in est.reason
    bias = BiasMap((S, S), alpha=1.0)
    mask = draw_needle(empty(), [0, 0], 0.0)
    bias.update(mask > 0.5, np.zeros((S, S), bool))
    analysis = analyse_mask(mask, [1, 1, 1, 1], GEO, bias=bias, rng=rng)
    assert analysis.estimate.status == Status.NO_MASK_PIXELS and "bias map removed all" in analysis.estimate.reason


def test_model_size_mismatch_is_an_error_not_a_frame_failure():
    with pytest.raises(InputError, match=r"input_size 512"):
        localize_mask(np.zeros((256, 256)), [1, 1, 1, 1], GEO, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match=r"bits"):
        localize_mask(empty(), [1, 1, 1], GEO, rng=np.random.default_rng(0))


def test_config_from_mapping():
    cfg = LocalizerConfig.from_mapping({"dbscan_eps": 2.5, "kalman": False})
    assert cfg.dbscan_eps == 2.5 and not cfg.tracker_config().kalman
    assert LocalizerConfig.from_mapping(cfg.to_mapping()) == cfg
    with pytest.raises(InputError, match="unknown key.*dbscan_epsilon"):
        LocalizerConfig.from_mapping({"dbscan_epsilon": 2.0}, source="loc.yaml")
    with pytest.raises(ConfigError, match="loc.yaml.*mask_threshold"):
        LocalizerConfig.from_mapping({"mask_threshold": 1.5}, source="loc.yaml")
    # A value of the wrong kind is refused with its field's name, once (PyYAML's '1e-3' is still a number).
    with pytest.raises(ConfigError, match=r"^loc.yaml: ransac_max_trials must be an integer, got 'lots'$"):
        LocalizerConfig.from_mapping({"ransac_max_trials": "lots"}, source="loc.yaml")
    assert LocalizerConfig.from_mapping({"mask_threshold": "5e-1", "roi_px": None}).mask_threshold == 0.5
    with pytest.raises(ConfigError, match="flip_threshold_deg"):
        LocalizerConfig(flip_threshold_deg=10.0)
    with pytest.raises(ConfigError, match="end_check_continuation"):
        LocalizerConfig(end_check_continuation=0.0)
    with pytest.raises(ConfigError, match="end_check_saturation"):
        LocalizerConfig(end_check_saturation=1.5)


def test_imports_without_torch_or_cli_libraries():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for name in ('torch', 'click', 'rich', 'tqdm'):\n"
        "    sys.modules[name] = None\n"
        "import magsuture.localize, magsuture.localize.pipeline\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


class BlindToHorizontalRunner:
    """A fake network that misses the planted needle in the input as given and finds it turned by 90 degrees."""

    def __init__(self, center_mm, theta):
        self.theta = theta
        self.mask = draw_needle(empty(), center_mm, theta)
        self.inputs = []

    def __call__(self, batch):
        self.inputs.append(batch.copy())
        turned = len(self.inputs) > 1 and np.array_equal(batch, np.rot90(self.inputs[0], k=1, axes=(-2, -1)))
        if not turned:
            return np.zeros((1, S, S), np.float32), bits_for(self.theta)[None]
        # What a network sees in the turned input: the mask turned, the heading + 90 deg.
        return np.rot90(self.mask, k=1)[None].copy(), bits_for(self.theta + math.pi / 2)[None]


@pytest.mark.parametrize("theta_deg", [3.0, 176.0, -8.0])
def test_a_needle_missed_as_given_is_found_in_the_turned_input(theta_deg):
    theta = math.radians(theta_deg)
    center = np.array([-12.0, 4.0])
    frame = np.full((1024, 1280, 3), 128, np.uint8)
    runner = BlindToHorizontalRunner(center, theta)
    loc = Localizer(DISH, runner, LocalizerConfig(tracking=False), rng=np.random.default_rng(0))
    est = loc.process(frame, 0, 0.0).raw
    assert len(runner.inputs) == 2  # one more pass, on the failed frame only
    assert est.status == Status.OK and "turned by 90 deg" in est.reason
    assert np.linalg.norm(est.center_mm - center) < 0.2
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)  # the bits were turned back too
    off = Localizer(DISH, BlindToHorizontalRunner(center, theta), LocalizerConfig(tracking=False, rotate_retry=False), rng=np.random.default_rng(0))
    assert off.process(frame, 0, 0.0).raw.status == Status.NO_MASK_PIXELS


def test_expectation_region_is_the_stadium_around_the_expected_needle():
    center, theta, radius = np.array([-6.0, 3.0]), math.radians(35.0), 4.0
    region = expectation_region(GEO, Expectation(center, theta, radius), NEEDLE_LENGTH_MM)
    ys, xs = np.nonzero(region)
    mm = GEO.net_to_mm(np.stack([xs, ys], axis=1).astype(float))
    tip, tail = needle_endpoints(center, theta)
    ab = tip - tail
    t = np.clip((mm - tail) @ ab / (ab @ ab), 0, 1)
    dist = np.linalg.norm(mm - (tail + t[:, None] * ab), axis=1)
    px = 1.0 / GEO.net_px_per_mm
    assert dist.max() <= radius + px
    # Its area is the stadium's (a rectangle and two half discs), to the pixel.
    area_mm2 = len(xs) * px**2
    assert area_mm2 == pytest.approx(2 * radius * NEEDLE_LENGTH_MM + math.pi * radius**2, rel=0.02)
    with pytest.raises(InputError, match="radius_mm"):
        Expectation(center, theta, 0.0)
    with pytest.raises(InputError, match="finite"):
        Expectation(np.array([np.nan, 0.0]), theta, 1.0)


def test_an_expectation_makes_the_localizer_ignore_a_longer_look_alike_elsewhere():
    needle, theta = np.array([-10.0, -6.0]), math.radians(5.0)
    look_alike, theta_l = np.array([8.0, 12.0]), math.radians(70.0)
    mask = draw_needle(empty(), needle, theta, width_mm=0.7 * NEEDLE_DIAMETER_MM)
    draw_needle(mask, look_alike, theta_l, length_mm=1.3 * NEEDLE_LENGTH_MM, width_mm=1.5 * NEEDLE_DIAMETER_MM)
    frame = np.full((1024, 1280, 3), 128, np.uint8)
    runner = ScriptedRunner(lambda k: (mask, bits_for(theta)))
    loc = Localizer(DISH, runner, LocalizerConfig(tracking=False, end_check=False), rng=np.random.default_rng(0))
    # Without a prior the bigger look-alike wins (RANSAC's most inliers).
    assert np.linalg.norm(loc.process(frame, 0, 0.0).raw.center_mm - look_alike) < 3.0
    # With the pose the loop expects (1.5 mm and 8 deg off), the needle is measured where it is.
    expect = Expectation(needle + np.array([1.0, 1.1]), theta + math.radians(8.0), 5.0)
    est = loc.process(frame, 1, 1 / 30, expect=expect).raw
    assert est.status == Status.OK and np.linalg.norm(est.center_mm - needle) < 0.2
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)
    # Expected where nothing is: no detection, and the reason says the pixels lay elsewhere.
    est = loc.process(frame, 2, 2 / 30, expect=Expectation(np.array([10.0, -20.0]), 0.0, 3.0)).raw
    assert est.status == Status.NO_MASK_PIXELS and "near the expected pose" in est.reason
    with pytest.raises(InputError, match="expectations"):
        loc.process_batch([(frame, 3, 0.1)], expectations=[None, None])


def test_an_expected_axis_sets_aside_a_bigger_look_alike_crossing_the_gate():
    # 8 mm of a faint needle show near its tail; a long edge crosses the gate at 60 degrees nearer the tip.
    expected, theta = np.array([-17.25, -5.0]), 0.0
    seen = np.array([-25.0, -5.0])
    mask = draw_needle(empty(), seen, theta, length_mm=8.0)
    draw_needle(mask, [-10.0, -5.0], math.radians(60.0), length_mm=30.0)
    frame = np.full((1024, 1280, 3), 128, np.uint8)
    loc = Localizer(DISH, ScriptedRunner(lambda k: (mask, bits_for(theta))), LocalizerConfig(tracking=False, end_check=False, rotate_retry=False),
                    rng=np.random.default_rng(0))
    gate_only = loc.process(frame, 0, 0.0, expect=Expectation(expected, theta, 5.0)).raw
    assert gate_only.status == Status.OK and abs(angle_difference(2 * gate_only.theta, 2 * math.radians(60.0))) < math.radians(2.0)
    est = loc.process(frame, 1, 1 / 30, expect=Expectation(expected, theta, 5.0, max_angle_deg=30.0)).raw
    assert est.status == Status.OK and np.linalg.norm(est.center_mm - seen) < 0.3  # the seen part's midpoint
    assert abs(angle_difference(est.theta, theta)) < math.radians(1.0)
    # Nothing along an axis 30 degrees from both: a failure that says why.
    est = loc.process(frame, 2, 2 / 30, expect=Expectation(expected, math.radians(-30.0), 30.0, max_angle_deg=15.0)).raw
    assert not est.detected and "no line along the expected axis" in est.reason
    with pytest.raises(InputError, match="max_angle_deg"):
        Expectation(expected, theta, 5.0, max_angle_deg=120.0)


def test_the_overlay_shows_how_a_detected_pose_was_found():
    from dataclasses import replace as _replace

    from magsuture.localize import LocalizationResult
    from magsuture.localize.overlay import draw_overlay

    est = PoseEstimate.from_mm(DISH, np.array([-5.0, 3.0]), 0.4, needle_length_mm=NEEDLE_LENGTH_MM, bits=bits_for(0.4))
    frame = np.zeros((1024, 1280, 3), np.uint8)

    def drawn(raw):
        res = LocalizationResult(frame_index=7, time_s=0.2, raw=raw, filtered=raw, track_status=TrackStatus.OFF,
                                 flip_corrected=False, timings_ms={})
        return draw_overlay(frame, res, GEO)[40:72, :900]  # the band of the second line

    plain = drawn(est)
    noted = drawn(_replace(est, reason="centre placed from the tip: the frame does not confirm the tail's end"))
    assert np.count_nonzero(noted) > np.count_nonzero(plain) + 500


def test_the_overlay_names_the_end_endnet_takes_for_the_tip():
    from types import SimpleNamespace

    from magsuture.localize import LocalizationResult
    from magsuture.localize.overlay import _end_call_line, draw_overlay
    from magsuture.localize.rescue.polarity import EndCall

    agree, disagree = SimpleNamespace(end_call=EndCall(np.array([-3.0, 2.0]))), SimpleNamespace(end_call=EndCall(np.array([1.0, 0.0])))
    assert "red end" in _end_call_line(agree) and "p 0.99" in _end_call_line(agree)
    assert "blue end" in _end_call_line(disagree) and "p 0.73" in _end_call_line(disagree)
    assert _end_call_line(SimpleNamespace(end_call=None)) == "" and _end_call_line(None) == ""
    est = PoseEstimate.from_mm(DISH, np.array([-5.0, 3.0]), 0.4, needle_length_mm=NEEDLE_LENGTH_MM, bits=bits_for(0.4))
    frame = np.zeros((1024, 1280, 3), np.uint8)
    res = LocalizationResult(frame_index=7, time_s=0.2, raw=est, filtered=est, track_status=TrackStatus.OFF,
                             flip_corrected=False, timings_ms={})
    analysis = SimpleNamespace(end_call=agree.end_call, debiased=np.zeros((256, 256), bool))
    assert np.count_nonzero(draw_overlay(frame, res, GEO, analysis)[40:72, :900]) > 500
    assert np.count_nonzero(draw_overlay(frame, res, GEO)[40:72, :900]) == 0
