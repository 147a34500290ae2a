"""Bilinear colour samples of a frame at arbitrary points (the end check, the trace, the bar search)."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["sample_colours"]

# cv2.remap wants maps under 32767 rows: many samples are laid out this many to a row.
_ROW = 1024


def sample_colours(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear colours of ``image`` at ``points``.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, C) or (H, W)
    points : numpy.ndarray, shape (..., 2)
        ``(u, v)`` frame pixels; outside the frame the border is replicated.

    Returns
    -------
    numpy.ndarray, float64, shape (N, C)
        One row per point, in ``points``' C order (C = 1 for a grey image).
    """
    flat = np.asarray(points, dtype=np.float32).reshape(-1, 2)
    n = len(flat)
    channels = 1 if image.ndim == 2 else image.shape[2]
    if n == 0:
        return np.zeros((0, channels))
    padded = np.zeros((-(-n // _ROW) * _ROW, 2), np.float32)
    padded[:n] = flat
    mx = np.ascontiguousarray(padded[:, 0].reshape(-1, _ROW))
    my = np.ascontiguousarray(padded[:, 1].reshape(-1, _ROW))
    out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1, channels)[:n].astype(np.float64)
