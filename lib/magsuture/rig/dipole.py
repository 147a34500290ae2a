"""The controller's dipole model of the rig (paper Sec. IV-A, typos corrected: ``docs/design.md``).

Units: SI throughout. Positions in metres, fields in tesla, currents in amperes,
forces in newtons, torques in newton metres, ``v`` in m/s, ``w`` in rad/s.
Every function broadcasts over leading pose dimensions ``...``.

Model
-----
Coil ``k`` is a point dipole at ``p_k`` with unit axis ``a_k``. With
``d = r - p_k``, ``delta = |d|``, ``d^ = d / delta``::

    B_k = (m_k I_k / delta^3) (3 d^ (d^ . a_k) - a_k)
    dB_i/dr_j = (3 m_k I_k / delta^4) [delta_ij (d^.a) + d^_i a_j + a_i d^_j - 5 d^_i d^_j (d^.a)]

The needle is a point dipole ``M h``, ``h = (cos th, sin th)`` tail to tip::

    F = M grad(h . B),   tau = M (h x B),   a x b = a_x b_y - a_y b_x

and moves without inertia along its axis only: ``r_dot = h v``, ``th_dot = w``,
``v = h.F / c_t``, ``w = tau / c_r``, so ``[v; w] = g(r, th) I``.

Tip kinematics: ``r_tip = r + (l/2) h`` and
``r_tip_dot = h v + (l/2) h_perp w`` with ``h_perp = (-sin th, cos th)``.
"""

from __future__ import annotations

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import NEEDLE_LENGTH_MM
from magsuture.rig.hardware import Rig

__all__ = [
    "heading_vector",
    "coil_field_per_ampere",
    "field",
    "coil_gradient_per_ampere",
    "field_gradient",
    "force",
    "torque",
    "motion_matrix",
    "min_norm_currents",
    "body_to_tip_matrix",
    "tip_to_body_matrix",
    "tip_position",
    "condition_number",
    "scale_to_limit",
    "cross2",
]

_HALF_NEEDLE_M = NEEDLE_LENGTH_MM / 2000.0


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D cross product ``a_x b_y - a_y b_x`` over the last axis."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def heading_vector(theta: np.ndarray | float) -> np.ndarray:
    """``h = (cos th, sin th)``, shape ``(..., 2)``."""
    th = np.asarray(theta, dtype=float)
    return np.stack([np.cos(th), np.sin(th)], axis=-1)


def _coil_geometry(rig: Rig, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``d^`` (..., K, 2), ``delta`` (..., K), ``d^ . a`` (..., K) and ``a`` (K, 2)."""
    r = np.asarray(r, dtype=float)
    if r.shape[-1:] != (2,):
        raise InputError(f"positions must have shape (..., 2) in metres; got {r.shape}")
    d = r[..., None, :] - rig.coil_positions_m
    delta = np.linalg.norm(d, axis=-1)
    if np.any(delta == 0):
        raise InputError("the dipole field is singular at a coil's centre")
    dhat = d / delta[..., None]
    axes = rig.coil_axes
    return dhat, delta, np.sum(dhat * axes, axis=-1), axes


def coil_field_per_ampere(rig: Rig, r: np.ndarray) -> np.ndarray:
    """Field of each coil per ampere at ``r``.

    Parameters
    ----------
    rig : Rig
    r : array_like, shape (..., 2)
        Points in the dish plane, metres.

    Returns
    -------
    numpy.ndarray, shape (..., K, 2)
        ``B_k / I_k`` in T/A.
    """
    dhat, delta, da, axes = _coil_geometry(rig, r)
    scale = rig.coil_moments_T_m3_per_A / delta**3
    return scale[..., None] * (3.0 * dhat * da[..., None] - axes)


def field(rig: Rig, r: np.ndarray, currents_A: np.ndarray) -> np.ndarray:
    """Total field ``sum_k B_k`` at ``r`` for coil currents ``currents_A`` (..., K); tesla, (..., 2)."""
    per = coil_field_per_ampere(rig, r)
    return np.einsum("...kc,...k->...c", per, np.asarray(currents_A, dtype=float))


def coil_gradient_per_ampere(rig: Rig, r: np.ndarray) -> np.ndarray:
    """In-plane field gradient of each coil per ampere.

    Returns
    -------
    numpy.ndarray, shape (..., K, 2, 2)
        ``G[..., k, i, j] = dB_i / dr_j`` per ampere of coil ``k``, T/(m A).
        Symmetric in ``i, j`` (the field is curl-free outside the coils).
    """
    dhat, delta, da, axes = _coil_geometry(rig, r)
    eye = np.eye(2)
    a = np.broadcast_to(axes, dhat.shape)
    bracket = (
        eye * da[..., None, None]
        + dhat[..., :, None] * a[..., None, :]
        + a[..., :, None] * dhat[..., None, :]
        - 5.0 * dhat[..., :, None] * dhat[..., None, :] * da[..., None, None]
    )
    return (3.0 * rig.coil_moments_T_m3_per_A / delta**4)[..., None, None] * bracket


def field_gradient(rig: Rig, r: np.ndarray, currents_A: np.ndarray) -> np.ndarray:
    """Total ``dB_i/dr_j`` at ``r`` for ``currents_A`` (..., K); T/m, shape (..., 2, 2)."""
    per = coil_gradient_per_ampere(rig, r)
    return np.einsum("...kij,...k->...ij", per, np.asarray(currents_A, dtype=float))


def force(rig: Rig, r: np.ndarray, theta: np.ndarray | float, currents_A: np.ndarray) -> np.ndarray:
    """Force on the needle, ``F = M grad(h . B)``; newtons, shape (..., 2)."""
    h = heading_vector(theta)
    grad = field_gradient(rig, r, currents_A)
    # grad(h.B)_j = sum_i h_i dB_i/dr_j
    return rig.needle_moment_A_m2 * np.einsum("...i,...ij->...j", h, grad)


def torque(rig: Rig, r: np.ndarray, theta: np.ndarray | float, currents_A: np.ndarray) -> np.ndarray:
    """Torque on the needle, ``tau = M (h x B)`` (positive counter-clockwise); N m, shape (...)."""
    return rig.needle_moment_A_m2 * cross2(heading_vector(theta), field(rig, r, currents_A))


def motion_matrix(rig: Rig, r: np.ndarray, theta: np.ndarray | float) -> np.ndarray:
    """The motion matrix ``g(r, th)`` with ``[v; w] = g I``.

    Parameters
    ----------
    rig : Rig
    r : array_like, shape (..., 2)
        Needle centre, metres.
    theta : float or array_like, shape (...)
        Heading, radians.

    Returns
    -------
    numpy.ndarray, shape (..., 2, K)
        Row 0: axial speed ``v`` per ampere, (m/s)/A; row 1: angular speed
        ``w`` per ampere, (rad/s)/A.
    """
    h = heading_vector(theta)
    grad = coil_gradient_per_ampere(rig, r)
    b = coil_field_per_ampere(rig, r)
    hk = h[..., None, :]
    v_row = rig.needle_moment_A_m2 / rig.drag_translation_N_s_per_m * np.einsum("...ki,...kij,...kj->...k", hk, grad, hk)
    w_row = rig.needle_moment_A_m2 / rig.drag_rotation_N_m_s_per_rad * cross2(hk, b)
    return np.stack([v_row, w_row], axis=-2)


def _tip_weights(half_length_m: float) -> np.ndarray:
    # Scaling w by l/2 makes both rows tip speeds (m/s): the damping and the
    # condition number then compare like with like.
    return np.array([1.0, float(half_length_m)])


def min_norm_currents(
    g: np.ndarray,
    v_w: np.ndarray,
    *,
    half_length_m: float = _HALF_NEEDLE_M,
    damping: float = 2.0e-5,
    threshold: float = 5.0e-5,
) -> np.ndarray:
    """Coil currents of least norm that give ``[v; w]``: ``I = g^T (g g^T)^-1 [v; w]``.

    Near a singular pose this becomes a damped least squares in tip units,
    ``I = g~^T (g~ g~^T + lambda^2 1)^-1 W [v; w]`` with ``g~ = W g``,
    ``W = diag(1, l/2)``, and ``lambda^2 = damping^2 (1 - (s_min/threshold)^2)``
    while the smallest singular value ``s_min`` of ``g~`` is below ``threshold``
    (zero otherwise), so a well-conditioned pose gets the exact minimum-norm
    solution.

    Parameters
    ----------
    g : array_like, shape (..., 2, K)
        Motion matrix (rows in (m/s)/A and (rad/s)/A).
    v_w : array_like, shape (..., 2)
        Desired ``[v (m/s), w (rad/s)]``.
    half_length_m : float
        ``l/2`` of the needle, turning ``w`` into the tip's sideways speed.
    damping : float
        Largest ``lambda``, in (m/s)/A of tip speed.
    threshold : float
        Smallest singular value of ``g~`` below which damping starts, (m/s)/A.

    Returns
    -------
    numpy.ndarray, shape (..., K)
        Currents in amperes (not yet limited; see :func:`scale_to_limit`).
    """
    g = np.asarray(g, dtype=float)
    v_w = np.asarray(v_w, dtype=float)
    if g.shape[-2] != 2 or v_w.shape[-1] != 2:
        raise InputError(f"min_norm_currents: need g (..., 2, K) and v_w (..., 2); got {g.shape} and {v_w.shape}")
    w = _tip_weights(half_length_m)
    gt = g * w[:, None]
    target = v_w * w
    s_min = np.linalg.svd(gt, compute_uv=False)[..., -1]
    ratio = np.clip(s_min / threshold, 0.0, 1.0) if threshold > 0 else np.ones_like(s_min)
    lam2 = damping**2 * (1.0 - ratio**2)
    gram = gt @ np.swapaxes(gt, -1, -2) + lam2[..., None, None] * np.eye(2)
    y = np.linalg.solve(gram, target[..., None])
    return (np.swapaxes(gt, -1, -2) @ y)[..., 0]


def body_to_tip_matrix(theta: np.ndarray | float, needle_length_m: float) -> np.ndarray:
    """``r_tip_dot = T [v; w]`` with ``T = [[cos, -(l/2) sin], [sin, (l/2) cos]]``; shape (..., 2, 2)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    half = needle_length_m / 2.0
    return np.stack([np.stack([c, -half * s], -1), np.stack([s, half * c], -1)], -2)


def tip_to_body_matrix(theta: np.ndarray | float, needle_length_m: float) -> np.ndarray:
    """``[v; w] = T^-1 r_tip_dot`` with ``T^-1 = [[cos, sin], [-(2/l) sin, (2/l) cos]]``; shape (..., 2, 2)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    inv = 2.0 / needle_length_m
    return np.stack([np.stack([c, s], -1), np.stack([-inv * s, inv * c], -1)], -2)


def tip_position(r: np.ndarray, theta: np.ndarray | float, needle_length_m: float) -> np.ndarray:
    """``r_tip = r + (l/2) h`` in the unit of ``r`` and ``needle_length_m``; shape (..., 2)."""
    return np.asarray(r, dtype=float) + 0.5 * needle_length_m * heading_vector(theta)


def condition_number(g: np.ndarray, *, half_length_m: float | None = _HALF_NEEDLE_M) -> np.ndarray | float:
    """Condition number of ``g`` (..., 2, K), in tip units unless ``half_length_m`` is None.

    In tip units (``w`` row times ``l/2``) the default rig gives 2-7 at the dish
    centre; the raw matrix mixes (m/s)/A with (rad/s)/A and is ~100x worse.
    """
    g = np.asarray(g, dtype=float)
    if half_length_m is not None:
        g = g * _tip_weights(half_length_m)[:, None]
    s = np.linalg.svd(g, compute_uv=False)
    out = s[..., 0] / s[..., -1]
    return float(out) if np.ndim(out) == 0 else out


def scale_to_limit(currents_A: np.ndarray, current_limit_A: float) -> np.ndarray:
    """Scale the whole current vector so that ``max |I_k| <= current_limit_A``.

    Scaling keeps the direction of ``[v; w]`` (clipping coils one by one can turn
    the motion by up to 60 degrees). A vector within the limit is returned as is.

    Parameters
    ----------
    currents_A : array_like, shape (..., K)
    current_limit_A : float

    Returns
    -------
    numpy.ndarray, shape (..., K)
    """
    i = np.asarray(currents_A, dtype=float)
    if not current_limit_A > 0:
        raise InputError(f"current limit must be positive; got {current_limit_A} A")
    peak = np.max(np.abs(i), axis=-1, keepdims=True)
    with np.errstate(over="ignore", divide="ignore"):  # the quotient is only used where peak > limit
        factor = np.where(peak > current_limit_A, current_limit_A / np.where(peak > 0, peak, 1.0), 1.0)
    return i * factor
