"""Drawing what the localizer saw and decided, on the original frame (overlay videos, debug images)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from magsuture.localize.paper.preprocess import NetGeometry
from magsuture.localize.result import LocalizationResult, Status

__all__ = ["draw_overlay", "debug_images"]

_TIP = (0, 0, 255)       # red
_TAIL = (255, 128, 0)    # blue
_LINE = (0, 255, 255)    # yellow
_MASK = (0, 255, 0)      # green
_FILTERED = (255, 0, 255)


def _mask_contours(mask: np.ndarray, geometry: NetGeometry) -> list[np.ndarray]:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        pts = geometry.net_to_frame(c[:, 0, :].astype(float))
        out.append(np.round(pts * 16).astype(np.int32))
    return out


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(p[0] * 16)), int(round(p[1] * 16))


def _end_call_line(analysis) -> str:
    """What EndNet made of the two ends ("" when it was not asked): the end it takes for the tip, and how sure."""
    call = getattr(analysis, "end_call", None)
    if call is None:
        return ""
    z = float(call.logits[1] - call.logits[0])  # ends in the order [tail side, tip side]
    p = 1.0 / (1.0 + math.exp(-min(max(z, -50.0), 50.0)))
    where = "red" if z > 0 else "blue"
    return f"EndNet: the {where} end looks like the tip (p {max(p, 1.0 - p):.2f})"


def draw_overlay(frame_bgr: np.ndarray, result: LocalizationResult, geometry: NetGeometry, analysis=None) -> np.ndarray:
    """The frame with the mask outline, the fitted needle, tip (red) and tail (blue), the filtered
    pose (magenta), the status line and, where EndNet was asked, which end it takes for the tip.

    Parameters
    ----------
    frame_bgr : numpy.ndarray (H, W, 3) uint8
    result : LocalizationResult
    geometry : NetGeometry
        The network <-> frame mapping used for this frame.
    analysis : MaskAnalysis, optional
        The localizer's intermediate results (its ``last_analysis``), for the mask outline.
    """
    out = frame_bgr.copy()
    if analysis is not None:
        cv2.polylines(out, _mask_contours(analysis.debiased, geometry), True, _MASK, 1, cv2.LINE_AA, shift=4)
    raw = result.raw
    if raw.detected:
        cv2.line(out, _pt(raw.tail_px), _pt(raw.tip_px), _LINE, 2, cv2.LINE_AA, shift=4)
        cv2.circle(out, _pt(raw.tip_px), 8 * 16, _TIP, 2, cv2.LINE_AA, shift=4)
        cv2.circle(out, _pt(raw.tail_px), 8 * 16, _TAIL, 2, cv2.LINE_AA, shift=4)
        cv2.drawMarker(out, tuple(int(v) for v in raw.center_px), _LINE, cv2.MARKER_CROSS, 16, 2)
    f = result.filtered
    if f.detected and np.all(np.isfinite(f.center_px)):
        cv2.drawMarker(out, tuple(int(v) for v in f.center_px), _FILTERED, cv2.MARKER_TILTED_CROSS, 18, 2)
    status = Status(raw.status).name
    bits = " ".join(f"{b:.2f}" for b in raw.bits)
    text = f"frame {result.frame_index}  {status}  theta {np.degrees(raw.theta):7.1f} deg  bits {bits}" if raw.detected else f"frame {result.frame_index}  {status}: {raw.reason}"
    lines = [text]
    if raw.detected and raw.reason:
        # How the pose was found ("centre placed from the tip", "found in the input turned by 90 deg").
        lines.append(raw.reason if len(raw.reason) <= 100 else raw.reason[:97] + "...")
    call_line = _end_call_line(analysis) if raw.detected else ""
    if call_line:
        lines.append(call_line)
    for row, line in enumerate(lines):
        scale = 0.8 if row == 0 else 0.6
        for color, thick in (((0, 0, 0), 4), ((255, 255, 255), 1)):
            cv2.putText(out, line, (16, 32 + 28 * row), cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick + 1, cv2.LINE_AA)
    return out


def debug_images(rgb_input: np.ndarray, mask_prob: np.ndarray | None, analysis, bias_values: np.ndarray | None) -> dict[str, np.ndarray]:
    """Each stage's image, in network-input pixels (BGR uint8), keyed by stage name."""
    images = {"1_input": cv2.cvtColor(rgb_input, cv2.COLOR_RGB2BGR)}
    if mask_prob is not None:
        images["2_network_mask"] = cv2.applyColorMap((np.clip(mask_prob, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    if bias_values is not None:
        images["3_bias"] = cv2.applyColorMap((np.clip(bias_values / 0.5, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    if analysis is not None:
        images["4_debiased"] = (analysis.debiased.astype(np.uint8) * 255)[..., None].repeat(3, 2)
        clusters = np.zeros((*analysis.mask.shape, 3), np.uint8)
        if analysis.clusters is not None:
            rng = np.random.default_rng(0)
            for k in range(analysis.clusters.n_clusters):
                pts = analysis.clusters.cluster(k).astype(int)
                clusters[pts[:, 1], pts[:, 0]] = rng.integers(80, 255, 3)
        images["5_clusters"] = clusters
        final = images["1_input"].copy()
        if analysis.needle is not None and len(analysis.needle.points):
            pts = analysis.needle.points.astype(int)
            final[pts[:, 1], pts[:, 0]] = (0, 255, 0)
        if analysis.ends_net is not None:
            a, b = analysis.ends_net
            cv2.line(final, tuple(int(v) for v in a), tuple(int(v) for v in b), _LINE, 1, cv2.LINE_AA)
        images["6_needle_points"] = final
    return images
