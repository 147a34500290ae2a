"""The localizer: frame -> network -> mask -> needle pose (paper Sec. III), frame after frame.

Per frame (:meth:`Localizer.process`): pre-process (crop, circle mask, resize,
normalise), run the network (any ``runner``), threshold the mask, remove the
bias map's pixels, cluster with DBSCAN and drop clusters below ``N_min``, fit a
line with RANSAC, grow the needle from the largest cluster (Algorithm 1), take
the extreme points along the line as the visible ends, resolve heading and
centre with the class bits, then track (flip correction, Kalman filter).

The mask-to-pose half is the pure function :func:`localize_mask` (and
:func:`analyse_mask`, which also returns the intermediate results).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration, heading_from_points_mm
from magsuture.localize.rescue.bar_search import search_bar
from magsuture.localize.paper.clusters import Clusters, cluster_mask, n_min_from_width
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.paper.correction import CenterBasis, bits_reverse, correct_pose
from magsuture.localize.rescue.polarity import EndCall, call_tip, tip_index
from magsuture.localize.paper.debias import BiasMap
from magsuture.localize.rescue.end_check import doubtful_ends
from magsuture.localize.rescue.end_trace import cut_thread_tail, extend_tip, trace_ends
from magsuture.localize.expectation import Expectation, expectation_region, expected_segment_net, near_segment
from magsuture.localize.paper.needle_points import NeedlePoints, extreme_points_along, grow_needle_points
from magsuture.localize.paper.preprocess import NetGeometry, Preprocessor
from magsuture.localize.paper.ransac import LineFit, fit_line_lsq, fit_line_ransac
from magsuture.localize.result import STAGE_NAMES, LocalizationResult, PoseEstimate, Status, TrackStatus
from magsuture.localize.paper.tracking import Tracker

__all__ = [
    "LocalizerConfig",
    "MaskAnalysis",
    "Runner",
    "analyse_mask",
    "localize_mask",
    "Localizer",
    "Expectation",
    # re-exported from magsuture.localize.result and .config
    "PoseEstimate",
    "LocalizationResult",
    "Status",
    "TrackStatus",
    "STAGE_NAMES",
]

log = logging.getLogger(__name__)

Runner = Callable[[np.ndarray], "tuple[np.ndarray, np.ndarray]"]
"""The network: a normalised float32 batch (1, 3, S, S) -> (mask_prob (1, S, S), bits (1, 4))."""


@dataclass(frozen=True, eq=False)
class MaskAnalysis:
    """Everything :func:`analyse_mask` found on the way to a pose (network-input pixels).

    Attributes
    ----------
    estimate : PoseEstimate
    mask : numpy.ndarray of bool, shape (S, S)
        The thresholded mask, before debiasing.
    debiased : numpy.ndarray of bool, shape (S, S)
        After removing the bias map's pixels.
    clusters : Clusters or None
    line : LineFit or None
        RANSAC's line.
    needle : NeedlePoints or None
        Algorithm 1's points.
    used_pixels : numpy.ndarray of bool, shape (S, S), or None
        Mask pixels belonging to the detected needle (for the bias map).
    ends_net : numpy.ndarray, shape (2, 2), or None
        Visible ends ``[tail side, tip side]`` in network pixels.
    n_min : int
        The cluster/inlier threshold used.
    end_call : EndCall or None
        What the two visible ends look like to EndNet, in the order of ``ends_net``; None
        where it was not asked (an end hidden, or no frame).
    """

    estimate: PoseEstimate
    mask: np.ndarray
    debiased: np.ndarray
    clusters: Clusters | None = None
    line: LineFit | None = None
    needle: NeedlePoints | None = None
    used_pixels: np.ndarray | None = None
    ends_net: np.ndarray | None = None
    n_min: int = 0
    end_call: EndCall | None = None


def _as_mask(mask_prob: np.ndarray, size: int) -> np.ndarray:
    prob = np.asarray(mask_prob)
    while prob.ndim > 2 and prob.shape[0] == 1:
        prob = prob[0]
    if prob.shape != (size, size):
        raise InputError(
            f"network mask has shape {np.shape(mask_prob)}; expected ({size}, {size}) or (1, {size}, {size}) "
            f"for input_size {size}: does the model's input size match the localizer's?"
        )
    return prob


def _as_bits(bits: np.ndarray) -> np.ndarray:
    b = np.asarray(bits, dtype=float).reshape(-1)
    if b.size != 4:
        raise InputError(f"network bits have shape {np.shape(bits)}; expected (4,) or (1, 4): angle_up, angle_left, tip_visible, tail_visible")
    return b


_RETRY_STATUSES = (Status.NO_MASK_PIXELS, Status.NO_CLUSTER, Status.RANSAC_FAILED, Status.TOO_FEW_INLIERS)
"""Failures after which the input is looked at again, turned (not a frame that could not be read)."""


def unrotate_output(output: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The network's output on an input turned 90 degrees counter-clockwise, brought back.

    The mask is turned back (exactly: the input is square). A heading ``theta`` in
    the turned image is ``theta + 90 deg`` in the real one, so the turned
    ``angle_up`` (sin > 0) is the real "pointing right" and the turned
    ``angle_left`` (cos < 0) the real ``angle_up``; the visibility bits do not turn.

    Parameters
    ----------
    output : (mask_prob (1, [1,] S, S), bits (1, 4))

    Returns
    -------
    (mask_prob (1, [1,] S, S), bits (1, 4)) in the unturned input's frame.
    """
    mask = np.ascontiguousarray(np.rot90(np.asarray(output[0]), k=-1, axes=(-2, -1)))
    turned = np.asarray(output[1], dtype=np.float32).reshape(-1, 4)
    bits = turned.copy()
    bits[:, 0] = turned[:, 1]
    bits[:, 1] = 1.0 - turned[:, 0]
    return mask, bits


_MAX_AXIS_REFITS = 3
"""Lines set aside for crossing the expected axis before the search gives up."""


def _refit_along(line: LineFit, points: np.ndarray, expected_axis: tuple[np.ndarray, float], ransac) -> LineFit:
    """``line``, or the first line of sequential RANSAC within the expected axis's angle.

    The inliers of each line that crosses the expected axis are set aside and RANSAC runs
    on the remaining points; the answer's ``inliers`` index all of ``points``. A search
    that finds no line along the axis returns a ``too_few_inliers`` failure saying so.
    """
    direction, max_angle = np.asarray(expected_axis[0], dtype=float), float(expected_axis[1])
    direction = direction / np.linalg.norm(direction)
    active = np.ones(len(points), dtype=bool)
    angles = []
    for _ in range(_MAX_AXIS_REFITS + 1):
        if not line:
            break
        angle = math.acos(min(1.0, abs(float(line.direction @ direction))))
        if angle <= max_angle:
            if not active.all():
                inliers = np.zeros(len(points), dtype=bool)
                inliers[np.flatnonzero(active)] = line.inliers
                line = replace(line, inliers=inliers)
            return line
        angles.append(math.degrees(angle))
        idx = np.flatnonzero(active)
        active[idx[line.inliers]] = False
        line = ransac(points[active]) if active.sum() >= 2 else line
        if active.sum() < 2:
            break
    if not angles:
        return line
    off = ", ".join(f"{a:.0f}" for a in angles)
    return replace(
        line,
        success=False,
        failure="too_few_inliers",
        inliers=np.zeros(len(points), dtype=bool),
        reason=f"no line along the expected axis (lines found {off} deg off it, limit {math.degrees(max_angle):.0f} deg)",
    )


def _call_tip(frame_bgr: np.ndarray | None, ends_px: np.ndarray, geometry: NetGeometry, bits: np.ndarray,
              config: LocalizerConfig) -> EndCall | None:
    """The frame's call of the tip between the two found ends, where both are called visible.

    An end hidden under tissue is a tissue edge, not the needle's end, and its shape says
    nothing about the needle's: there the direction bits decide as before.
    """
    if frame_bgr is None or min(float(bits[2]), float(bits[3])) <= config.visibility_threshold:
        return None
    return call_tip(frame_bgr, ends_px, geometry.dish.px_per_mm)


def analyse_mask(
    mask_prob: np.ndarray,
    bits: np.ndarray,
    geometry: NetGeometry,
    config: LocalizerConfig = LocalizerConfig(),
    *,
    bias: BiasMap | None = None,
    rng: np.random.Generator,
    frame_bgr: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
    expected_axis: tuple[np.ndarray, float] | None = None,
    expected_tail: np.ndarray | None = None,
) -> MaskAnalysis:
    """The localization and error-correction steps of one mask, with intermediate results.

    Parameters
    ----------
    mask_prob : numpy.ndarray, shape (S, S) or (1, S, S)
        Needle probabilities in network-input pixels.
    bits : numpy.ndarray, shape (4,) or (1, 4)
        ``angle_up, angle_left, tip_visible, tail_visible`` in [0, 1].
    geometry : NetGeometry
        Network <-> frame pixels and the dish (pixels <-> mm).
    config : LocalizerConfig
    bias : BiasMap, optional
        Applied (not updated) when given.
    rng : numpy.random.Generator
        For RANSAC.
    frame_bgr : numpy.ndarray, uint8, shape (H, W, 3), optional
        The original frame, for the check of the visible ends (``config.end_check``);
        without it the ends are taken as found.
    allowed : numpy.ndarray of bool, shape (S, S), optional
        Where the needle may be (an :class:`~magsuture.localize.expectation.Expectation`'s
        region); mask pixels outside it are ignored.
    expected_axis : (numpy.ndarray (2,), float), optional
        The expected needle direction in network pixels and the largest angle (radians)
        a found line may make with it: a line further off (a look-alike crossing the
        expected needle) is set aside with its inliers and RANSAC runs again on the
        rest, up to ``_MAX_AXIS_REFITS`` times.
    expected_tail : numpy.ndarray, shape (2,), optional
        Where the expected needle's tail lies, network pixels (the physical tail, where the
        thread leaves it): the found end nearer it is cut back from the thread
        (``config.end_trace_thread_cut``), and the bevel is followed at the other. Without
        it nothing is cut, and the bevel is followed at the end the direction bits call the tip.

    Returns
    -------
    MaskAnalysis

    Raises
    ------
    InputError
        Mask or bits of the wrong shape (a model/config mismatch, not a frame failure).
    """
    timings = _Timings()
    prob = _as_mask(mask_prob, geometry.input_size)
    b = _as_bits(bits)
    mask = prob > config.mask_threshold
    timings.lap("threshold")
    debiased, n_raw, n_outside = _debias(mask, bias, allowed)
    timings.lap("debias")
    width_px = geometry.length_mm_to_net_px(config.needle_diameter_mm)
    n_min = n_min_from_width(width_px, config.n_min_factor)

    def fail(status: Status, reason: str, **extra: Any) -> MaskAnalysis:
        est = PoseEstimate.failure(status, reason, bits=b, n_points=extra.pop("n_points", 0), timings_ms=timings.ms)
        return MaskAnalysis(estimate=est, mask=mask, debiased=debiased, n_min=n_min, **extra)

    if not debiased.any():
        return fail(Status.NO_MASK_PIXELS, _no_pixels_reason(n_raw, n_outside, config.mask_threshold))
    clusters = cluster_mask(debiased, eps=config.dbscan_eps, min_samples=config.dbscan_min_samples, min_cluster_size=n_min,
                            method=config.cluster_method)
    timings.lap("cluster")
    if clusters.n_clusters == 0:
        return fail(Status.NO_CLUSTER, f"{int(np.count_nonzero(debiased))} mask pixels: {clusters.n_noise} DBSCAN noise, "
                                       f"{clusters.n_small} cluster(s) below N_min={n_min}", clusters=clusters)
    line = _fit_line(clusters.points, config, n_min, rng, expected_axis)
    timings.lap("ransac")
    if not line:
        status = Status.TOO_FEW_INLIERS if line.failure == "too_few_inliers" else Status.RANSAC_FAILED
        return fail(status, f"RANSAC: {line.reason}", clusters=clusters, line=line, n_points=line.n_inliers)
    needle, ends_net = _needle_and_ends(clusters, line, geometry.length_mm_to_net_px(config.needle_length_mm), config, n_min)
    timings.lap("needle_points")
    ends_net, ends_px, image_call = _ends_in_frame(frame_bgr, ends_net, geometry, b, config, expected_tail)
    corr = _correct(frame_bgr, ends_px, geometry, b, config, image_call)
    if corr.flipped:
        ends_net, ends_px = ends_net[::-1].copy(), ends_px[::-1].copy()
        if image_call is not None:
            image_call = EndCall(image_call.logits[::-1].copy())
    timings.lap("correction")
    used = None
    if bias is not None:
        used = _needle_pixels(mask, ends_net, config.debias_band_widths * width_px)
        timings.lap("debias", add=True)
    estimate = PoseEstimate.from_mm(geometry.dish, corr.center_mm, corr.theta, needle_length_mm=config.needle_length_mm,
                                    **_status_of(corr), bits=b, n_points=len(needle.points), seen_ends_px=ends_px,
                                    basis=corr.basis, timings_ms=timings.ms)
    return MaskAnalysis(estimate=estimate, mask=mask, debiased=debiased, clusters=clusters, line=line, needle=needle,
                        used_pixels=used, ends_net=ends_net, n_min=n_min, end_call=image_call)


class _Timings:
    """Milliseconds per step of :func:`analyse_mask`, each from the end of the one before."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, step: str, *, add: bool = False) -> None:
        now = time.perf_counter()
        self.ms[step] = (self.ms.get(step, 0.0) if add else 0.0) + (now - self._t) * 1e3
        self._t = now


def _debias(mask: np.ndarray, bias: BiasMap | None, allowed: np.ndarray | None) -> tuple[np.ndarray, int, int]:
    """The mask without the bias map's pixels and outside ``allowed``; the raw count and how many lay outside."""
    debiased = bias.apply(mask).copy() if bias is not None else mask
    n_raw, n_kept = int(np.count_nonzero(mask)), int(np.count_nonzero(debiased))
    n_outside = 0
    if allowed is not None:
        debiased = debiased & allowed
        n_outside = n_kept - int(np.count_nonzero(debiased))
    return debiased, n_raw, n_outside


def _no_pixels_reason(n_raw: int, n_outside: int, threshold: float) -> str:
    if n_outside:
        return f"no mask pixel near the expected pose ({n_outside} further away)"
    if n_raw:
        return f"the bias map removed all {n_raw} mask pixels"
    return f"no pixel above the mask threshold {threshold:g}"


def _fit_line(points: np.ndarray, config: LocalizerConfig, n_min: int, rng: np.random.Generator,
              expected_axis: tuple[np.ndarray, float] | None) -> LineFit:
    """RANSAC's line through the clusters' points, along the expected axis where there is one."""

    def ransac(pts: np.ndarray) -> LineFit:
        return fit_line_ransac(pts, residual_threshold=config.ransac_residual_threshold, max_trials=config.ransac_max_trials,
                               min_inliers=n_min, rng=rng, stop_probability=config.ransac_stop_probability)

    line = ransac(points)
    return _refit_along(line, points, expected_axis, ransac) if expected_axis is not None else line


def _needle_and_ends(clusters: Clusters, line: LineFit, length_px: float, config: LocalizerConfig,
                     n_min: int) -> tuple[NeedlePoints, np.ndarray]:
    """Algorithm 1's needle points from the line's inliers, and their extreme points along it (network px)."""
    inlier_clusters = [clusters.points[(clusters.labels == k) & line.inliers] for k in range(clusters.n_clusters)]
    # A look-alike crossing the needle's line leaves a few inliers that could stretch the needle:
    # the paper's N_min rule for clusters, applied once more before Algorithm 1. Offline it changes
    # few frames; in the servo loop (a window around the expected needle) it kept a D run on its path.
    big = [c if len(c) >= n_min else c[:0] for c in inlier_clusters]
    if any(len(c) for c in big):
        inlier_clusters = big
    needle = grow_needle_points(inlier_clusters, needle_length_px=length_px, length_factor=config.length_factor)
    # The line refitted by least squares on the needle's own points (RANSAC's fits every cluster's inliers).
    point, direction = fit_line_lsq(needle.points) if len(needle.points) >= 2 else (line.point, line.direction)
    end_lo, end_hi = extreme_points_along(needle.points, point, direction)
    return needle, np.stack([end_lo, end_hi])


def _ends_in_frame(frame_bgr: np.ndarray | None, ends_net: np.ndarray, geometry: NetGeometry, b: np.ndarray,
                   config: LocalizerConfig, expected_tail: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, EndCall | None]:
    """The mask's ends moved to the needle's in the full-resolution frame, and EndNet's call of them.

    Cut back from the thread at the expected tail, traced beyond the mask while the bar looks
    like the needle, the tip followed along its bevel (:mod:`magsuture.localize.rescue.end_trace`).
    Returns the ends in network and frame pixels, and the call (None where not asked).
    """
    ends_px = geometry.net_to_frame(ends_net)
    if not (config.end_trace and frame_bgr is not None):
        return ends_net, ends_px, _call_tip(frame_bgr, ends_px, geometry, b, config)
    if config.end_trace_thread_cut and expected_tail is not None:
        # A mask that goes on along the thread leaving the tail ends on it. Only where an
        # expectation (a closed loop's prior) says which end is the tail: the direction bits
        # name the wrong one in 5-15% of frames, and there the cut takes the bevel.
        to_tail = np.linalg.norm(ends_net - np.asarray(expected_tail, dtype=float), axis=1)
        ends_px, _ = cut_thread_tail(frame_bgr, ends_px, int(np.argmin(to_tail)), geometry.dish.px_per_mm, config.needle_diameter_mm)
    ends_px, _ = trace_ends(frame_bgr, ends_px, geometry.dish.px_per_mm, config.needle_diameter_mm, config.needle_length_mm,
                            min_contrast=config.end_trace_min_contrast, max_mismatch=config.end_trace_max_mismatch,
                            max_gap_mm=config.end_trace_max_gap_mm)
    image_call = _call_tip(frame_bgr, ends_px, geometry, b, config)
    # The tip's bevel narrows out of the profile the walk follows: go on along its axis at
    # the tip, the end away from the expected tail where there is an expectation, else the
    # end the direction bits call the tip (correct_pose decides the same way below). The bits
    # name the wrong end in 5-15% of frames, and there the walk runs out along the thread at
    # the tail and leaves the bevel unseen.
    if expected_tail is not None:
        to_tail = np.linalg.norm(ends_px - geometry.net_to_frame(np.asarray(expected_tail, dtype=float)[None])[0], axis=1)
        tip_i = int(np.argmax(to_tail))
    elif image_call is not None:
        tip_i = tip_index(image_call, geometry.dish.px_to_mm(ends_px), b)
    else:
        tip_i = 0 if bits_reverse(*geometry.dish.px_to_mm(ends_px), float(b[0]), float(b[1])) else 1
    ends_px = extend_tip(frame_bgr, ends_px, tip_i, geometry.dish.px_per_mm, config.needle_diameter_mm, config.needle_length_mm)
    return np.asarray(geometry.frame_to_net(ends_px), dtype=float), ends_px, image_call


def _correct(frame_bgr: np.ndarray | None, ends_px: np.ndarray, geometry: NetGeometry, b: np.ndarray, config: LocalizerConfig,
             image_call: EndCall | None):
    """Error correction (paper Sec. III-D) of the found ends, after the frame's check of them (``end_check``)."""
    ends_mm = geometry.dish.px_to_mm(ends_px)
    doubtful = (False, False)
    if config.end_check and frame_bgr is not None:
        doubtful, _ = doubtful_ends(frame_bgr, ends_px, geometry.dish.px_per_mm, config.needle_diameter_mm,
                                    max_continuation=config.end_check_continuation, max_saturated=config.end_check_saturation)
    return correct_pose(ends_mm[0], ends_mm[1], b, needle_length_mm=config.needle_length_mm,
                        visibility_threshold=config.visibility_threshold, doubtful=doubtful,
                        max_shortfall_mm=config.end_check_max_shortfall_mm, tip_index=tip_index(image_call, ends_mm, b))


def _status_of(corr) -> dict[str, Any]:
    """The estimate's status and reason from how the centre was placed."""
    if corr.guessed:
        return {"status": Status.BOTH_ENDS_HIDDEN_GUESS, "reason": "neither end visible: centre is the midpoint of the visible part"}
    if corr.unconfirmed_end:
        return {"status": Status.OK, "reason": f"centre placed from the {corr.basis}: the frame does not confirm the {corr.unconfirmed_end}'s end"}
    return {"status": Status.OK, "reason": ""}


def _needle_pixels(mask: np.ndarray, ends_net: np.ndarray, band_px: float) -> np.ndarray:
    """The needle's pixels for the bias update: every mask pixel near its visible axis."""
    nz = cv2.findNonZero(mask.view(np.uint8)).reshape(-1, 2)
    near = near_segment(nz.astype(float), ends_net[0], ends_net[1], band_px)
    used = np.zeros_like(mask)
    used[nz[near, 1], nz[near, 0]] = True
    return used


def localize_mask(
    mask_prob: np.ndarray,
    bits: np.ndarray,
    geometry: NetGeometry,
    config: LocalizerConfig = LocalizerConfig(),
    *,
    bias: BiasMap | None = None,
    rng: np.random.Generator,
) -> PoseEstimate:
    """The needle's pose from one network output (pure: ``bias`` is read, never updated).

    Parameters
    ----------
    mask_prob : numpy.ndarray, shape (S, S) or (1, S, S)
        Needle probabilities in network-input pixels.
    bits : numpy.ndarray, shape (4,) or (1, 4)
        ``angle_up, angle_left, tip_visible, tail_visible``.
    geometry : NetGeometry
        e.g. ``NetGeometry.around(dish, 512)`` or ``Preprocessor.geometry``.
    config : LocalizerConfig
    bias : BiasMap, optional
    rng : numpy.random.Generator

    Returns
    -------
    PoseEstimate
        Pixel coordinates in the ORIGINAL frame.
    """
    return analyse_mask(mask_prob, bits, geometry, config, bias=bias, rng=rng).estimate


class _Search(NamedTuple):
    """Where an expectation lets the localizer look: a pixel region, optionally an axis, the expectation,
    and where it puts the needle's physical tail (network pixels)."""

    region: np.ndarray
    axis: tuple[np.ndarray, float] | None
    expect: Expectation | None = None
    tail: np.ndarray | None = None


# A thin line (the needle under blood) this much shorter than the needle has lost only the bevel.
_THIN_BEVEL_SHORTFALL_MM = 3.0
# Such a line is placed from its tip only when the tip lies nearer where it is expected than the
# tail by this much (the crest usually stops short of the point; the tail shows plainly).
_THIN_TIP_MARGIN_MM = 1.0


def _bar_estimate(
    frame_bgr: np.ndarray, expect: Expectation, geometry: NetGeometry, config: LocalizerConfig, failed: PoseEstimate,
    mask_seen_mm: float = 0.0,
) -> tuple[PoseEstimate, np.ndarray] | None:
    """The needle looked for in the frame along the expected axis (:mod:`magsuture.localize.rescue.bar_search`).

    Returns the estimate and its visible ends in network pixels, or None. The centre is
    the midpoint of the bar's two ends, ``basis`` both, as for a mask seen to both its
    ends: shorter than the needle, it is a partial view to a caller that knows more
    (the loop places it from its prediction, or from the end away from the tissue when
    the other lies at it). A thin line (the needle under blood) within 3 mm of the
    needle's length is placed from the end the expectation agrees with instead
    (``basis`` tail, or tip where the tip agrees better by 1 mm): its crest stops short
    of the point, or blood hides the tail. The heading is the expected one's sense of
    the found axis. ``mask_seen_mm`` (how much of the needle the network's mask held,
    0 for none) goes into the reason.
    """
    dish = geometry.dish
    tail, tip = expect.segment_mm(config.needle_length_mm)
    tail_px, tip_px = dish.mm_to_px(np.stack([tail, tip]))
    found = search_bar(
        frame_bgr,
        (tail_px + tip_px) / 2.0,
        tip_px - tail_px,
        dish.px_per_mm,
        config.needle_diameter_mm,
        config.needle_length_mm,
        max_offset_mm=min(float(expect.radius_mm), config.bar_search_max_offset_mm),
        max_angle_deg=min(float(expect.max_angle_deg or 90.0), config.bar_search_max_angle_deg),
        min_length_mm=config.bar_search_min_length_mm,
        thin_line=config.bar_search_thin_line,
        min_line_length_mm=config.bar_search_min_line_mm,
        line_fraction=config.bar_search_line_fraction,
        tip_ahead=not expect.turned,
    )
    if found is None:
        return None
    ends_mm = dish.px_to_mm(found.ends_px)
    theta = float(heading_from_points_mm(ends_mm[0], ends_mm[1]))
    in_mask = f"{mask_seen_mm:.1f} mm of needle" if mask_seen_mm > 0 else "no needle"
    why = f"{in_mask} in the network's mask; {found.length_mm:.1f} mm of needle found in the frame along the expected axis"
    center, basis = ends_mm.mean(axis=0), CenterBasis.BOTH
    # A line within a bevel's length of the needle's has lost one end's last millimetres: the
    # crest of a needle under blood stops where the bevel begins (the point shows only in some
    # light), or a thicker film hides the tail. It is placed from the end that lies where the
    # expectation puts that end, the physical tail unless the tip agrees better by more than
    # the margin. A shorter line may have lost any part of the needle: its midpoint, a partial view.
    if found.thin and found.length_mm >= config.needle_length_mm - _THIN_BEVEL_SHORTFALL_MM:
        u = np.array([math.cos(theta), math.sin(theta)])
        off = (abs(float((ends_mm[0] - tail) @ u)), abs(float((ends_mm[1] - tip) @ u)))  # along the heading
        physical_tail = 1 if expect.turned else 0
        keep = 1 - physical_tail if off[1 - physical_tail] + _THIN_TIP_MARGIN_MM < off[physical_tail] else physical_tail
        if keep == 0:
            center, basis = ends_mm[0] + 0.5 * config.needle_length_mm * u, CenterBasis.TAIL
        else:
            center, basis = ends_mm[1] - 0.5 * config.needle_length_mm * u, CenterBasis.TIP
        end = "tail" if keep == physical_tail else "tip"
        why += f" (a thin line, the needle under blood: placed from its {end}, {off[keep]:.1f} mm from the expected one)"
    estimate = PoseEstimate.from_mm(
        dish,
        center,
        theta,
        needle_length_mm=config.needle_length_mm,
        status=Status.OK,
        reason=why,
        bits=failed.bits,
        seen_ends_px=found.ends_px,
        basis=basis,
        timings_ms=failed.timings_ms,
    )
    return estimate, np.asarray(geometry.frame_to_net(found.ends_px), dtype=float)


class Localizer:
    """Frame-by-frame needle localization with debiasing and tracking.

    Parameters
    ----------
    dish : DishCalibration
        The video's dish (crop, mask, millimetres).
    runner : callable
        The network: float32 batch (1, 3, S, S), ImageNet-normalised RGB ->
        ``(mask_prob (1, S, S), bits (1, 4))`` numpy arrays in [0, 1].
    config : LocalizerConfig
    rng : numpy.random.Generator
        For RANSAC.
    roi_runner : callable, optional
        The network for ``config.roi_px`` windows, when ``runner`` takes one input
        size only (an ONNX export); default ``runner``.

    Notes
    -----
    The bias map lives in network-input pixels of the fixed dish crop; call
    :meth:`reset` between videos.
    """

    def __init__(
        self,
        dish: DishCalibration,
        runner: Runner,
        config: LocalizerConfig = LocalizerConfig(),
        *,
        rng: np.random.Generator,
        roi_runner: Runner | None = None,
    ) -> None:
        self.dish = dish
        self.runner = runner
        self.roi_runner = roi_runner if roi_runner is not None else runner
        self.config = config
        self.rng = rng
        self.preprocessor = Preprocessor(dish, config.input_size, config.crop_px, crop_margin=config.crop_margin)
        s = config.input_size
        self.bias = BiasMap((s, s), config.debias_alpha, config.debias_threshold) if config.debias else None
        self.tracker = (
            Tracker(dish, config.tracker_config(), needle_length_mm=config.needle_length_mm)
            if config.tracking and (config.flip_correction or config.kalman)
            else None
        )
        self.last_analysis: MaskAnalysis | None = None
        self._roi_center_net: np.ndarray | None = None
        self._roi_mask: np.ndarray | None = None
        self.roi_frames = 0
        """Frames whose pose came from the region of interest (not the whole dish)."""

    @property
    def geometry(self) -> NetGeometry:
        return self.preprocessor.geometry

    def reset(self) -> None:
        """Forget the bias map and the track (a new video)."""
        if self.bias is not None:
            self.bias.reset()
        if self.tracker is not None:
            self.tracker.reset()
        self.last_analysis = None
        self._roi_center_net = None
        self.roi_frames = 0

    def process(
        self, frame_bgr: np.ndarray, frame_index: int, time_s: float, *, expect: Expectation | None = None
    ) -> LocalizationResult:
        """Localize the needle in one frame.

        Parameters
        ----------
        frame_bgr : numpy.ndarray, uint8, shape (H, W, 3)
            The frame in OpenCV's BGR order (a frame that is not, e.g. None from a
            failed decode, gives a ``FRAME_ERROR`` estimate, not an exception).
        frame_index : int
        time_s : float
            Timestamp (drives the tracker's time step).
        expect : Expectation, optional
            Where the needle should be (a closed loop's prediction): mask pixels
            further than its radius from the expected needle are ignored.

        Returns
        -------
        LocalizationResult
        """
        return self.process_batch([(frame_bgr, frame_index, time_s)], expectations=[expect])[0]

    def process_batch(
        self,
        frames: Sequence[tuple[np.ndarray, int, float]],
        expectations: Sequence[Expectation | None] | None = None,
    ) -> list[LocalizationResult]:
        """Localize several consecutive frames, the network running once on all of them.

        The result is the same as :meth:`process` frame by frame (the network does
        not see the bias map or the track; those are applied in order afterwards);
        offline, one batched inference is cheaper than several single ones.

        Parameters
        ----------
        frames : sequence of (frame_bgr, frame_index, time_s)
            In time order.
        expectations : sequence of (Expectation or None), optional
            One per frame (see :meth:`process`).

        Returns
        -------
        list of LocalizationResult
            ``timings_ms["network"]`` is the batch's inference time shared equally.
        """
        if expectations is None:
            expectations = [None] * len(frames)
        if len(expectations) != len(frames):
            raise InputError(f"process_batch: {len(expectations)} expectations for {len(frames)} frames")
        searches = [None if e is None else self._search(e) for e in expectations]
        if self.config.roi_px is not None:
            # Each window is placed from the previous frame's track: one frame at a time.
            return [self._process_roi(*frame, search=a) for frame, a in zip(frames, searches)]
        clock = time.perf_counter
        timings = [{k: 0.0 for k in STAGE_NAMES} for _ in frames]
        pres: list[Any] = []
        failures: list[PoseEstimate | None] = []
        for i, (frame_bgr, _, _) in enumerate(frames):
            t0 = clock()
            try:
                pres.append(self.preprocessor(frame_bgr))
                failures.append(None)
            except InputError as exc:
                pres.append(None)
                failures.append(PoseEstimate.failure(Status.FRAME_ERROR, str(exc)))
            timings[i]["preprocess"] = (clock() - t0) * 1e3
        good = [i for i, pre in enumerate(pres) if pre is not None]
        outputs: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if good:
            t1 = clock()
            batch = pres[good[0]].batch if len(good) == 1 else np.concatenate([pres[i].batch for i in good])
            mask_prob, bits = self.runner(batch)
            share = (clock() - t1) * 1e3 / len(good)
            for j, i in enumerate(good):
                outputs[i] = (mask_prob[j : j + 1], bits[j : j + 1])
                timings[i]["network"] = share
        results = []
        for i, (frame_bgr, frame_index, time_s) in enumerate(frames):
            net_input = pres[i].batch if pres[i] is not None else None
            results.append(
                self._finish(failures[i], outputs.get(i), frame_bgr, int(frame_index), float(time_s), timings[i], net_input, searches[i])
            )
        return results

    def _analyse(
        self,
        output: tuple[np.ndarray, np.ndarray],
        timings: dict[str, float],
        frame_bgr: np.ndarray | None,
        region: tuple[slice, slice] | None = None,
        net_input: np.ndarray | None = None,
        search: _Search | None = None,
    ) -> PoseEstimate:
        """Mask analysis of one network output, then the bias update (inside ``region`` only).

        With ``net_input`` (the whole-dish input batch of one frame) and ``config.rotate_retry``,
        a frame in which no needle was found is looked at again turned by 90 degrees. Only
        an expectation's region and lines along its axis (``search``) are considered, in both.
        """
        limits = {} if search is None else {"allowed": search.region, "expected_axis": search.axis, "expected_tail": search.tail}
        analysis = analyse_mask(output[0], output[1], self.geometry, self.config, bias=self.bias, rng=self.rng, frame_bgr=frame_bgr, **limits)
        if self.config.rotate_retry and net_input is not None and analysis.estimate.status in _RETRY_STATUSES:
            t0 = time.perf_counter()
            turned = self.runner(np.ascontiguousarray(np.rot90(net_input, k=1, axes=(-2, -1))))
            timings["network"] = timings.get("network", 0.0) + (time.perf_counter() - t0) * 1e3
            mask_back, bits_back = unrotate_output(turned)
            retry = analyse_mask(mask_back, bits_back, self.geometry, self.config, bias=self.bias, rng=self.rng, frame_bgr=frame_bgr, **limits)
            if retry.estimate.detected:
                note = (retry.estimate.reason + "; " if retry.estimate.reason else "") + "found in the input turned by 90 deg"
                analysis = replace(retry, estimate=replace(retry.estimate, reason=note))
        if (
            self.config.bar_search
            and search is not None
            and search.expect is not None
            and frame_bgr is not None
            and (analysis.estimate.status in _RETRY_STATUSES or self._seen_mm(analysis.estimate) < self.config.bar_search_below_mm)
        ):
            # Nothing found, or less than half the needle (a scrap fixes neither its axis nor its
            # place; a longer piece fixes the axis, not the place along it).
            t0 = time.perf_counter()
            in_mask = self._seen_mm(analysis.estimate)
            found = _bar_estimate(frame_bgr, search.expect, self.geometry, self.config, analysis.estimate, in_mask)
            timings["correction"] = timings.get("correction", 0.0) + (time.perf_counter() - t0) * 1e3
            if found is not None and self._seen_mm(found[0]) > in_mask:
                estimate, ends_net = found
                analysis = replace(analysis, estimate=estimate, ends_net=ends_net)
        self.last_analysis = analysis
        raw = analysis.estimate
        for key, value in raw.timings_ms.items():  # added: a region of interest may analyse twice
            timings[key] = timings.get(key, 0.0) + value
        if self.bias is not None and raw.status == Status.OK and analysis.used_pixels is not None:
            t3 = time.perf_counter()
            self.bias.update(analysis.mask, analysis.used_pixels, region=region)
            timings["debias"] += (time.perf_counter() - t3) * 1e3
        return raw

    def _seen_mm(self, estimate: PoseEstimate) -> float:
        """Length of the needle an estimate saw (mm); 0 without a detection or its ends."""
        ends = estimate.seen_ends_px
        if not estimate.detected or ends is None or not np.all(np.isfinite(ends)):
            return 0.0
        ends = np.asarray(ends, dtype=float)
        return float(np.hypot(*(ends[1] - ends[0]))) / float(self.dish.px_per_mm)

    def _finish(
        self,
        failure: PoseEstimate | None,
        output: tuple[np.ndarray, np.ndarray] | None,
        frame_bgr: np.ndarray | None,
        frame_index: int,
        time_s: float,
        timings: dict[str, float],
        net_input: np.ndarray | None = None,
        search: _Search | None = None,
    ) -> LocalizationResult:
        """Post-process one frame's network output (mask analysis, bias update, tracking), in time order."""
        if output is None:
            raw = failure if failure is not None else PoseEstimate.failure(Status.FRAME_ERROR, "no network output")
            self.last_analysis = None
        else:
            raw = self._analyse(output, timings, frame_bgr, net_input=net_input, search=search)
        return self._track(raw, frame_index, time_s, timings)

    def _track(self, raw: PoseEstimate, frame_index: int, time_s: float, timings: dict[str, float]) -> LocalizationResult:
        """The tracker's step on a frame's raw pose; remembers where the next region of interest goes."""
        t4 = time.perf_counter()
        if self.tracker is not None:
            out = self.tracker.update(raw, time_s)
            filtered, track_status, flipped = out.pose, out.status, out.flipped
        else:
            filtered, track_status, flipped = raw, TrackStatus.OFF, False
        timings["tracking"] = (time.perf_counter() - t4) * 1e3
        # The frame's share of the wall time: its own stages plus its share of the batch's inference.
        timings["total"] = sum(v for k, v in timings.items() if k != "total")
        if not raw.detected:
            log.debug("frame %d: %s (%s)", frame_index, raw.status.name, raw.reason)
        follow = filtered if (filtered is not None and filtered.detected and track_status != TrackStatus.LOST) else None
        self._roi_center_net = None if follow is None else self.geometry.frame_to_net(np.asarray(follow.center_px, dtype=float))
        return LocalizationResult(
            frame_index=int(frame_index),
            time_s=float(time_s),
            raw=raw,
            filtered=filtered,
            track_status=track_status,
            flip_corrected=flipped,
            timings_ms=timings,
        )

    def expected_region(self, expect: Expectation) -> np.ndarray:
        """The network-input pixels (S, S) of bool where ``expect`` lets the needle be."""
        return expectation_region(self.geometry, expect, self.config.needle_length_mm)

    def _search(self, expect: Expectation) -> _Search:
        tail, tip = expected_segment_net(self.geometry, expect, self.config.needle_length_mm)
        axis = None if expect.max_angle_deg is None else (tip - tail, math.radians(expect.max_angle_deg))
        return _Search(self.expected_region(expect), axis, expect, tip if expect.turned else tail)

    def roi_window(self) -> tuple[slice, slice] | None:
        """Rows and columns (network-input pixels) of the next frame's region of interest, or None.

        A ``roi_px`` square centred on the tracked needle, shifted to lie inside the
        input; None before a needle is tracked, after a lost track, or without ``roi_px``.
        """
        r = self.config.roi_px
        if r is None or self._roi_center_net is None or not np.all(np.isfinite(self._roi_center_net)):
            return None
        s = int(self.config.input_size)
        u, v = (float(x) for x in self._roi_center_net)
        c0 = int(np.clip(round(u - r / 2), 0, s - r))
        r0 = int(np.clip(round(v - r / 2), 0, s - r))
        return slice(r0, r0 + r), slice(c0, c0 + r)

    def _cut_by_window(self, window: tuple[slice, slice]) -> bool:
        """Whether the last analysis's visible ends touch an edge of the window that is not the input's."""
        ends = None if self.last_analysis is None else self.last_analysis.ends_net
        if ends is None:
            return False
        s = int(self.config.input_size)
        near = 2.0 * max(1.0, self.geometry.length_mm_to_net_px(self.config.needle_diameter_mm))
        rows, cols = window
        for lo, hi, coord in ((cols.start, cols.stop, ends[:, 0]), (rows.start, rows.stop, ends[:, 1])):
            if lo > 0 and np.any(coord < lo + near):
                return True
            if hi < s and np.any(coord > hi - 1 - near):
                return True
        return False

    def _process_roi(
        self, frame_bgr: np.ndarray, frame_index: int, time_s: float, search: _Search | None = None
    ) -> LocalizationResult:
        """One frame with the region of interest: the window around the track, else the whole dish."""
        clock = time.perf_counter
        timings = {k: 0.0 for k in STAGE_NAMES}
        t0 = clock()
        try:
            pre = self.preprocessor(frame_bgr)
        except InputError as exc:
            timings["preprocess"] = (clock() - t0) * 1e3
            self.last_analysis = None
            return self._track(PoseEstimate.failure(Status.FRAME_ERROR, str(exc)), int(frame_index), float(time_s), timings)
        t1 = clock()
        timings["preprocess"] = (t1 - t0) * 1e3
        window = self.roi_window()
        if window is not None:
            rows, cols = window
            mask_roi, bits = self.roi_runner(np.ascontiguousarray(pre.batch[:, :, rows, cols]))
            if self._roi_mask is None:
                s = int(self.config.input_size)
                self._roi_mask = np.zeros((1, s, s), dtype=np.float32)
            mask = self._roi_mask  # reused: outside the window stays zero, the window is overwritten
            mask.fill(0.0)
            mask[0, rows, cols] = np.asarray(mask_roi).reshape(rows.stop - rows.start, cols.stop - cols.start)
            timings["network"] = (clock() - t1) * 1e3
            raw = self._analyse((mask, bits), timings, frame_bgr, region=window, search=search)
            if raw.detected and not self._cut_by_window(window):
                self.roi_frames += 1
                return self._track(raw, int(frame_index), float(time_s), timings)
            # Nothing in the window, or a needle running out of it: look at the whole dish.
        t2 = clock()
        output = self.runner(pre.batch)
        timings["network"] += (clock() - t2) * 1e3
        raw = self._analyse(output, timings, frame_bgr, net_input=pre.batch, search=search)
        return self._track(raw, int(frame_index), float(time_s), timings)
