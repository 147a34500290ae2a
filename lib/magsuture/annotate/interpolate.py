"""Keyframe interpolation and length snapping for hand-made needle labels.

A person labels keyframes; every frame between two keyframes is filled from
them so that smooth motion needs a click only every N-th frame:

* the centre moves linearly between the two keyframes' centres (pixels);
* the heading turns linearly along the shorter arc (angles wrap at +-pi);
* tip and tail are recomputed as ``centre -+ (L/2) h`` along the heading, with
  ``L`` the needle's full length in pixels from the dish calibration when it is
  known, otherwise the two keyframes' own lengths interpolated linearly.

Only rows a person has not made are filled: non-keyframes whose origin is
``unlabelled`` or ``interpolated``. Model pre-fills (``--init``) and imported
rows stay as they are. Between two keyframes that both say "needle not
visible" the frames are marked not visible; between a visible and a not-visible
keyframe they stay unlabelled, because where the needle left the view is
something only a person can see.
"""

from __future__ import annotations

import numpy as np

from magsuture.formats.labels import ORIGIN, VideoLabels
from magsuture.geometry import DishCalibration, angle_difference, heading_dish_to_px, wrap_angle

__all__ = ["interpolate_keyframes", "needle_length_px", "snap_to_length", "label_lengths_px"]

_FILLABLE = (ORIGIN["unlabelled"], ORIGIN["interpolated"])


def needle_length_px(dish: DishCalibration | None, needle_length_mm: float) -> float | None:
    """The needle's full length in image pixels, or None without a dish calibration."""
    if dish is None:
        return None
    return dish.length_mm_to_px(needle_length_mm)


def label_lengths_px(labels: VideoLabels) -> np.ndarray:
    """(N,) tail-to-tip distance of every row in pixels (NaN where absent)."""
    return np.linalg.norm(labels.tip_px - labels.tail_px, axis=1)


def snap_to_length(anchor_px: np.ndarray, click_px: np.ndarray, length_px: float | None) -> np.ndarray:
    """Move ``click_px`` along the ray from ``anchor_px`` to lie ``length_px`` away from it.

    This is how the second click (the tip) snaps to the needle's known length:
    the person chooses the direction, the calibration the distance.

    Parameters
    ----------
    anchor_px, click_px : array_like, shape (2,)
        The fixed end (tail) and the clicked point, pixels ``(u, v)``.
    length_px : float or None
        The length to snap to; None (or a click on the anchor itself) returns
        the click unchanged.

    Returns
    -------
    numpy.ndarray, shape (2,)
    """
    anchor = np.asarray(anchor_px, float)
    click = np.asarray(click_px, float)
    d = click - anchor
    dist = float(np.hypot(d[0], d[1]))
    if length_px is None or not np.isfinite(length_px) or length_px <= 0 or dist < 1e-9:
        return click.copy()
    return anchor + d * (float(length_px) / dist)


def interpolate_keyframes(labels: VideoLabels, *, length_px: float | None = None) -> np.ndarray:
    """Fill the rows between keyframes of ``labels`` in place.

    Parameters
    ----------
    labels : VideoLabels
        Its ``keyframe`` rows are the anchors; fillable rows (non-keyframes that
        are ``unlabelled`` or ``interpolated``) are rewritten, every other row is
        left untouched.
    length_px : float, optional
        Full needle length in pixels for the filled rows (from the dish
        calibration); None uses the keyframes' own lengths.

    Returns
    -------
    numpy.ndarray, shape (N,), bool
        The rows that were considered fillable (whether or not their values changed).
    """
    fill = ~labels.keyframe & np.isin(labels.origin, _FILLABLE)
    idx = np.flatnonzero(fill)
    anchors = np.flatnonzero(labels.keyframe)
    if idx.size == 0:
        return fill
    pos = np.searchsorted(anchors, idx)
    bracketed = (pos > 0) & (pos < anchors.size)
    if anchors.size:
        a = anchors[np.clip(pos - 1, 0, anchors.size - 1)]
        b = anchors[np.clip(pos, 0, anchors.size - 1)]
    else:
        a = b = np.zeros_like(idx)
    pa = bracketed & labels.present[a]
    pb = bracketed & labels.present[b]
    both_present = pa & pb
    both_absent = bracketed & ~labels.present[a] & ~labels.present[b]

    # Start from "unlabelled" and overwrite the rows that have two anchors that agree.
    labels.clear_pose(idx)
    labels.origin[idx] = ORIGIN["unlabelled"]

    sel = idx[both_absent]
    labels.origin[sel] = ORIGIN["interpolated"]

    if both_present.any():
        i = idx[both_present]
        ia, ib = a[both_present], b[both_present]
        t = ((i - ia) / (ib - ia))[:, None]
        center = (1.0 - t) * labels.center_px[ia] + t * labels.center_px[ib]
        dtheta = angle_difference(labels.theta[ib], labels.theta[ia])
        theta = np.asarray(wrap_angle(labels.theta[ia] + t[:, 0] * dtheta))
        if length_px is not None and np.isfinite(length_px) and length_px > 0:
            length = np.full(i.size, float(length_px))
        else:
            lengths = label_lengths_px(labels)
            length = (1.0 - t[:, 0]) * lengths[ia] + t[:, 0] * lengths[ib]
        phi = np.asarray(heading_dish_to_px(theta))
        half = (length / 2.0)[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        labels.center_px[i] = center
        labels.theta[i] = theta
        labels.tip_px[i] = center + half
        labels.tail_px[i] = center - half
        labels.present[i] = True
        nearer_a = t[:, 0] <= 0.5
        labels.tip_visible[i] = np.where(nearer_a, labels.tip_visible[ia], labels.tip_visible[ib])
        labels.tail_visible[i] = np.where(nearer_a, labels.tail_visible[ia], labels.tail_visible[ib])
        labels.origin[i] = ORIGIN["interpolated"]
    return fill
