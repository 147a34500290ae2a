"""The tip's reference ``r_des(t)`` and ``r_des_dot(t)`` from a path (paper Sec. IV-C).

Piecewise linear between the waypoints ``q_0 .. q_m`` at the path's speed
``v_des``, with ``t_0 = 0`` and ``t_i = t_{i-1} + |q_i - q_{i-1}| / v_des``::

    r_des(t)     = q_{i-1} + (t - t_{i-1}) / (t_i - t_{i-1}) (q_i - q_{i-1}),   t in [t_{i-1}, t_i)
    r_des_dot(t) = v_des (q_i - q_{i-1}) / |q_i - q_{i-1}|

Before ``t = 0`` the reference waits at ``q_0``, after ``t_m`` it rests at ``q_m``;
both with zero velocity. Units are the path file's: millimetres and seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magsuture.formats.path import SuturePath

__all__ = ["ReferenceSample", "Reference"]


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant.

    Attributes
    ----------
    position_mm : numpy.ndarray, shape (2,)
        ``r_des(t)``, dish frame.
    velocity_mm_s : numpy.ndarray, shape (2,)
        ``r_des_dot(t)``.
    segment : int
        Index ``i`` of the waypoint being approached (1..m); 0 before the start,
        ``m + 1`` after the end.
    """

    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    segment: int


class Reference:
    """``r_des(t)`` of a :class:`SuturePath`, vectorised over times.

    Parameters
    ----------
    path : SuturePath
        Waypoints (mm) and speed (mm/s). Repeated waypoints (zero-length
        segments) are dropped: they take no time at any speed.
    """

    def __init__(self, path: SuturePath) -> None:
        w = np.asarray(path.waypoints_mm, dtype=float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 0])
        self.waypoints_mm = w[keep]
        self.speed_mm_s = float(path.speed_mm_s)
        seg = np.diff(self.waypoints_mm, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        self._dir = seg / self._seg_len[:, None] if len(seg) else np.zeros((0, 2))
        self.times_s = np.concatenate([[0.0], np.cumsum(self._seg_len / self.speed_mm_s)])

    @property
    def duration_s(self) -> float:
        """``t_m``, the time the reference reaches the last waypoint."""
        return float(self.times_s[-1])

    def segment_index(self, t_s: np.ndarray | float) -> np.ndarray:
        """Index ``i`` with ``t in [t_{i-1}, t_i)``; 0 before the start, ``m + 1`` from ``t_m`` on."""
        return np.searchsorted(self.times_s, np.asarray(t_s, dtype=float), side="right")

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """``r_des(t)``, shape ``(..., 2)`` in mm."""
        t = np.asarray(t_s, dtype=float)
        m = len(self.waypoints_mm) - 1
        i = np.clip(self.segment_index(t), 1, m)
        t0 = self.times_s[i - 1]
        dt = np.clip(t - t0, 0.0, self._seg_len[i - 1] / self.speed_mm_s)
        return self.waypoints_mm[i - 1] + (dt * self.speed_mm_s)[..., None] * self._dir[i - 1]

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        """``r_des_dot(t)``, shape ``(..., 2)`` in mm/s (zero before the start and after the end)."""
        t = np.asarray(t_s, dtype=float)
        m = len(self.waypoints_mm) - 1
        i = self.segment_index(t)
        moving = (i >= 1) & (i <= m)
        d = self._dir[np.clip(i, 1, m) - 1] * self.speed_mm_s
        return np.where(moving[..., None], d, 0.0)

    def __call__(self, t_s: float) -> ReferenceSample:
        """The reference at one time ``t_s`` (seconds since the path started)."""
        return ReferenceSample(self.position(float(t_s)), self.velocity(float(t_s)), int(self.segment_index(float(t_s))))
