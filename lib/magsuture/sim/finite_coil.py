"""Field of finite coils: current loops via complete elliptic integrals, solenoids as sums of loops.

The simulated plant's ground truth (``docs/design.md``: the controller's dipole model
must not be the plant). No scipy: the complete elliptic integrals come from the
arithmetic-geometric mean.

Current loop of radius ``a`` carrying ``I`` about the ``z`` axis, at cylindrical
``(rho, z)`` (Smythe's closed form), with ``alpha^2 = a^2 + r^2 - 2 a rho``,
``beta^2 = a^2 + r^2 + 2 a rho``, ``r^2 = rho^2 + z^2``, ``k^2 = 1 - alpha^2/beta^2``::

    B_z   = mu0 I / (2 pi beta) [K + (a^2 - r^2) E / alpha^2]
    B_rho = mu0 I z a / (pi beta) [E / alpha^2 - 2 D / beta^2],   D = (K - E) / k^2

The ``B_rho`` form is Smythe's ``(mu0 I z / (2 pi rho beta)) [(a^2 + r^2) E / alpha^2 - K]``
with the ``1/rho`` divided out analytically, so it stays accurate on the axis.

A solenoid of ``N`` turns over length ``L`` is the integral of loops with
``N/L`` turns per metre, done by Gauss-Legendre quadrature along the winding.
Units: SI (metres, amperes, tesla).
"""

from __future__ import annotations

import functools

import numpy as np

from magsuture.errors import InputError

__all__ = ["MU0", "elliptic_kde", "loop_field", "solenoid_field_per_ampere", "solenoid_axis_field"]

MU0 = 4e-7 * np.pi
"""Vacuum permeability, T m / A (the pre-2019 exact value; 1e-10 relative from today's)."""

_AGM_MAX_ITER = 40


@functools.lru_cache(maxsize=16)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.legendre.leggauss(n)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


def elliptic_kde(k_prime: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Complete elliptic integrals ``K(k)``, ``E(k)`` and ``D(k) = (K - E)/k^2``.

    By the arithmetic-geometric mean of ``1`` and the complementary modulus
    ``k' = sqrt(1 - k^2)``: ``K = pi / (2 AGM)``, ``K - E = K sum 2^(n-1) c_n^2``
    with ``c_{n+1} = c_n^2 / (4 a_{n+1})`` (no subtraction, so ``D`` keeps full
    precision as ``k -> 0``).

    Parameters
    ----------
    k_prime : array_like
        Complementary modulus in ``(0, 1]``.

    Returns
    -------
    K, E, D : numpy.ndarray
    """
    kp = np.asarray(k_prime, dtype=float)
    if np.any(kp <= 0) or np.any(kp > 1):
        raise InputError("elliptic_kde: the complementary modulus must lie in (0, 1]")
    k2 = (1.0 - kp) * (1.0 + kp)
    a = np.ones_like(kp)
    b = kp.copy()
    c = np.sqrt(k2)
    q = np.ones_like(kp)  # c_n^2 / k^2, starts at c_0^2 / k^2 = 1
    total = 0.5 * q  # sum of 2^(n-1) c_n^2 / k^2
    weight = 0.5
    for _ in range(_AGM_MAX_ITER):
        a_next = 0.5 * (a + b)
        b = np.sqrt(a * b)
        q = q * (c * c) / (16.0 * a_next * a_next)
        c = c * c / (4.0 * a_next)
        a = a_next
        weight *= 2.0
        total = total + weight * q
        if np.all(c <= 1e-17 * a):
            break
    big_k = np.pi / (2.0 * a)
    d = big_k * total
    return big_k, big_k - k2 * d, d


def loop_field(rho: np.ndarray, z: np.ndarray, radius_m: float, current_A: float | np.ndarray = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Field of a circular current loop in cylindrical components.

    Parameters
    ----------
    rho, z : array_like
        Radial distance from the loop's axis and axial coordinate from its
        plane, metres (broadcast together).
    radius_m : float
        Loop radius ``a``.
    current_A : float or array_like
        Loop current; positive circulates so that the moment points along ``+z``.

    Returns
    -------
    B_rho, B_z : numpy.ndarray
        Tesla. On the wire itself the field is infinite (not guarded).
    """
    rho = np.asarray(rho, dtype=float)
    z = np.asarray(z, dtype=float)
    a = float(radius_m)
    r2 = rho * rho + z * z
    alpha2 = a * a + r2 - 2.0 * a * rho
    beta2 = a * a + r2 + 2.0 * a * rho
    beta = np.sqrt(beta2)
    big_k, big_e, d = elliptic_kde(np.sqrt(alpha2 / beta2))
    b_z = MU0 / (2.0 * np.pi * beta) * (big_k + (a * a - r2) / alpha2 * big_e)
    b_rho = MU0 * z * a / (np.pi * beta) * (big_e / alpha2 - 2.0 * d / beta2)
    cur = np.asarray(current_A, dtype=float)
    return b_rho * cur, b_z * cur


def solenoid_field_per_ampere(
    points_m: np.ndarray,
    centers_m: np.ndarray,
    axes: np.ndarray,
    *,
    radius_m: float,
    length_m: float,
    turns: float | np.ndarray,
    quadrature_points: int = 12,
) -> np.ndarray:
    """In-plane field of solenoids per ampere at points in the plane of their axes.

    Parameters
    ----------
    points_m : array_like, shape (..., 2)
        Observation points, metres.
    centers_m : array_like, shape (K, 2)
        Centre of each winding.
    axes : array_like, shape (K, 2)
        Unit axis of each coil (the moment's direction for positive current).
    radius_m, length_m : float
        Winding radius and length.
    turns : float or array_like, shape (K,)
        Number of turns of each coil.
    quadrature_points : int
        Gauss-Legendre loops along the winding (12 gives ~1e-6 relative at
        5 mm from the face of the default 40 mm coil).

    Returns
    -------
    numpy.ndarray, shape (..., K, 2)
        Tesla per ampere.
    """
    pts = np.asarray(points_m, dtype=float)
    centers = np.asarray(centers_m, dtype=float)
    axes = np.asarray(axes, dtype=float)
    n_turns = np.broadcast_to(np.asarray(turns, dtype=float), (len(centers),))
    if quadrature_points < 1:
        raise InputError(f"quadrature_points must be >= 1; got {quadrature_points}")
    nodes, weights = _gauss_legendre(int(quadrature_points))
    d = pts[..., None, :] - centers  # (..., K, 2)
    z = np.sum(d * axes, axis=-1)  # (..., K)
    radial = d - z[..., None] * axes
    rho = np.linalg.norm(radial, axis=-1)
    e_rho = np.where(rho[..., None] > 0, radial / np.where(rho > 0, rho, 1.0)[..., None], 0.0)
    # All loops of all coils in one vectorised call: the AGM loop is the cost.
    z_rel = z[..., None] - 0.5 * length_m * nodes  # (..., K, Q)
    b_rho, b_z = loop_field(np.broadcast_to(rho[..., None], z_rel.shape), z_rel, radius_m)
    # integral of (N/L) dz' over [-L/2, L/2] = sum_j (N/2) w_j at z'_j = (L/2) x_j
    scale = 0.5 * n_turns
    b_rho = scale * (b_rho @ weights)
    b_z = scale * (b_z @ weights)
    return b_z[..., None] * axes + b_rho[..., None] * e_rho


def solenoid_axis_field(z_m: np.ndarray, *, radius_m: float, length_m: float, turns: float) -> np.ndarray:
    """Closed-form on-axis field of a solenoid per ampere (for checks), tesla per ampere.

    ``B = (mu0 n / 2) [(z + L/2)/sqrt((z + L/2)^2 + a^2) - (z - L/2)/sqrt((z - L/2)^2 + a^2)]``
    with ``n = N / L`` and ``z`` from the winding's centre.
    """
    z = np.asarray(z_m, dtype=float)
    a, half = float(radius_m), 0.5 * float(length_m)
    n = turns / length_m
    return 0.5 * MU0 * n * ((z + half) / np.hypot(z + half, a) - (z - half) / np.hypot(z - half, a))
