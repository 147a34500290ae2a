"""The bias map: a per-pixel moving average of the segmentation's false positives (paper Sec. III-C).

The network's commonest mistake is a straight piece of an obstacle boundary taken
for a needle. Such a false needle stays put during a trial while the real needle
moves, so the rate at which each pixel is marked without belonging to the
detected needle, averaged over time, singles it out. Pixels whose rate exceeds
a threshold (the paper's 0.1) are removed from later masks.

With ``alpha = 0.05`` a pixel marked falsely in every frame crosses 0.1 after
three frames (``1 - 0.95**3 = 0.14``) and a pixel marked falsely once decays
back below it at once (0.05), so one bad frame never removes needle pixels,
while a static edge is gone within a tenth of a second at 60 frames/s and is
forgotten about 45 frames after it disappears (``0.95**45 * 1 < 0.1``).
"""

from __future__ import annotations

import numpy as np

from magsuture.errors import InputError

__all__ = ["DEFAULT_ALPHA", "DEFAULT_THRESHOLD", "BiasMap"]

DEFAULT_ALPHA = 0.05
"""Default weight of the newest frame in the moving average."""
DEFAULT_THRESHOLD = 0.1
"""The paper's threshold: pixels with a larger false-positive rate are removed."""


class BiasMap:
    """Per-pixel exponential moving average of the false-positive rate of a mask.

    Parameters
    ----------
    shape : tuple of int
        Mask shape ``(S, S)`` (network-input pixels).
    alpha : float
        Weight of the newest frame, in (0, 1] (default 0.05).
    threshold : float
        Pixels with a bias above it are removed by :meth:`apply` (default 0.1).

    Notes
    -----
    :meth:`apply` and :meth:`update` allocate nothing per frame.
    """

    def __init__(self, shape: tuple[int, int], alpha: float = DEFAULT_ALPHA, threshold: float = DEFAULT_THRESHOLD) -> None:
        shape = tuple(int(s) for s in shape)
        if len(shape) != 2 or min(shape) < 1:
            raise InputError(f"bias map shape must be two positive sizes, got {shape}")
        if not (0.0 < float(alpha) <= 1.0):
            raise InputError(f"debias alpha must lie in (0, 1], got {alpha}")
        if not (0.0 <= float(threshold) < 1.0):
            raise InputError(f"debias threshold must lie in [0, 1), got {threshold}")
        self.shape: tuple[int, int] = shape  # type: ignore[assignment]
        self.alpha = float(alpha)
        self.threshold = float(threshold)
        self._bias = np.zeros(shape, dtype=np.float32)
        self._keep = np.empty(shape, dtype=bool)
        self._out = np.empty(shape, dtype=bool)
        self._false = np.empty(shape, dtype=bool)
        self._used = np.empty(shape, dtype=bool)
        self.n_updates = 0

    @property
    def values(self) -> np.ndarray:
        """The bias, float32 (S, S) in [0, 1]; a read-only view."""
        v = self._bias.view()
        v.flags.writeable = False
        return v

    def reset(self) -> None:
        """Forget everything (a new video)."""
        self._bias.fill(0.0)
        self.n_updates = 0

    def restore(self, values: np.ndarray, n_updates: int) -> None:
        """Take up a saved bias (:attr:`values`, :attr:`n_updates`): a resumed video goes on exactly."""
        np.copyto(self._bias, self._check(values).astype(np.float32, copy=False))
        self.n_updates = int(n_updates)

    def _check(self, mask: np.ndarray) -> np.ndarray:
        mask = np.asarray(mask)
        if mask.shape != self.shape:
            raise InputError(f"mask has shape {mask.shape}; the bias map expects {self.shape}")
        return mask

    def removed(self) -> np.ndarray:
        """Boolean (S, S): pixels that :meth:`apply` currently removes (a new array)."""
        return self._bias > self.threshold

    def apply(self, mask: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The mask without pixels whose bias exceeds the threshold.

        Parameters
        ----------
        mask : numpy.ndarray of bool, shape (S, S)
        out : numpy.ndarray of bool, shape (S, S), optional
            Where to write; default an internal buffer overwritten by the next call.

        Returns
        -------
        numpy.ndarray of bool, shape (S, S)
        """
        mask = self._check(mask)
        np.less_equal(self._bias, self.threshold, out=self._keep)
        target = self._out if out is None else out
        np.logical_and(mask, self._keep, out=target)
        return target

    def update(self, mask: np.ndarray, used_pixels: np.ndarray, region: tuple[slice, slice] | None = None) -> None:
        """Fold one frame in: pixels of ``mask`` not in ``used_pixels`` count as false positives.

        Parameters
        ----------
        mask : numpy.ndarray of bool, shape (S, S)
            The thresholded network mask BEFORE debiasing (a removed edge must
            keep counting as false, or it would come back).
        used_pixels : numpy.ndarray
            The pixels of the detected needle: a bool array of shape (S, S), or
            integer ``(u, v)`` coordinates of shape (N, 2).
        region : (slice, slice), optional
            Rows and columns the network saw this frame (a region of interest): the
            bias elsewhere is left as it was, not faded as if the pixels were clean.
        """
        mask = self._check(mask)
        used = np.asarray(used_pixels)
        if used.dtype == bool and used.shape == self.shape:
            used_mask = used
        else:
            if used.size and (used.ndim != 2 or used.shape[1] != 2):
                raise InputError(f"used_pixels must be a bool mask {self.shape} or (N, 2) coordinates, got shape {used.shape}")
            used_mask = self._used
            used_mask.fill(False)
            if used.size:
                uv = used.astype(np.intp, copy=False)
                ok = (uv[:, 0] >= 0) & (uv[:, 0] < self.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < self.shape[0])
                used_mask[uv[ok, 1], uv[ok, 0]] = True
        if region is not None:
            bias, false = self._bias[region], self._false[region]
            mask, used_mask = mask[region], used_mask[region]
        else:
            bias, false = self._bias, self._false
        # For booleans, mask > used is mask & ~used without a temporary.
        np.greater(mask, used_mask, out=false)
        np.multiply(bias, np.float32(1.0 - self.alpha), out=bias)
        np.add(bias, np.float32(self.alpha), out=bias, where=false)
        self.n_updates += 1
