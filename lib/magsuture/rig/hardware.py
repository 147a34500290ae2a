"""The electromagnet rig: coils, needle, drag and limits, and its ``rig.yaml`` file.

A :class:`Rig` holds every physical constant the controller's dipole model
(:mod:`magsuture.rig.dipole`) and the simulated plant (:mod:`magsuture.sim.plant`)
need. Inside it everything is SI (metres, tesla, amperes, seconds); the YAML
file uses millimetres for lengths, with the unit in every key.

File layout (kind ``rig``, version 1)::

    msx_format: rig
    msx_version: 1
    name: default
    coil_positions_mm: [[70.0, 0.0], [0.0, 70.0], [-70.0, 0.0], [0.0, -70.0]]
    coil_axes: [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]   # unit vectors
    coil_moments_T_m3_per_A: [1.0e-07, 1.0e-07, 1.0e-07, 1.0e-07]    # m_k
    coil_radius_mm: 20.0          # finite-coil geometry, used by the plant only
    coil_length_mm: 40.0
    coil_turns: 796.0
    coil_face_distance_mm: 50.0
    needle_moment_A_m2: 0.001535625
    needle_length_mm: 23.5
    magnet_column_length_mm: 21.0
    drag_translation_N_s_per_m: 0.0445865...
    drag_rotation_N_m_s_per_rad: 4.7605...e-06
    current_limit_A: 10.0
    slew_limit_A_per_s: 10.0
    dish_diameter_mm: 85.0
    workspace_margin_mm: 2.0
    friction_force_N: 6.7e-05     # optional (default 0, frictionless): sliding friction
    friction_torque_N_m: 3.93625e-07
    breakaway_ratio: 1.5          # static over sliding friction

Every key is required except ``name`` and the three friction keys; unknown keys
are refused (a typo must not silently fall back to a default). ``load_rig("default")`` reads the rig shipped
in ``magsuture/data/rigs/default.yaml``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import as_float_array, read_yaml, reject_unknown_keys, require_keys, write_yaml
from magsuture.geometry import DISH_DIAMETER_MM, NEEDLE_LENGTH_MM

__all__ = ["KIND", "VERSION", "RIGS_DIR", "Rig", "load_rig", "save_rig", "read_rig", "write_rig", "rig_names"]

KIND = "rig"
VERSION = 1
RIGS_DIR = Path(__file__).resolve().parents[1] / "data" / "rigs"
"""Where the rigs shipped with the package live; a bare name ``X`` means ``RIGS_DIR / 'X.yaml'``."""

_MM_PER_M = 1000.0

# YAML key -> (Rig field, how many file units make one SI unit)
_VECTOR_KEYS: dict[str, tuple[str, float]] = {
    "coil_positions_mm": ("coil_positions_m", _MM_PER_M),
    "coil_axes": ("coil_axes", 1.0),
    "coil_moments_T_m3_per_A": ("coil_moments_T_m3_per_A", 1.0),
}
_SCALAR_KEYS: dict[str, tuple[str, float]] = {
    "coil_radius_mm": ("coil_radius_m", _MM_PER_M),
    "coil_length_mm": ("coil_length_m", _MM_PER_M),
    "coil_turns": ("coil_turns", 1.0),
    "coil_face_distance_mm": ("coil_face_distance_m", _MM_PER_M),
    "needle_moment_A_m2": ("needle_moment_A_m2", 1.0),
    "needle_length_mm": ("needle_length_m", _MM_PER_M),
    "magnet_column_length_mm": ("magnet_column_length_m", _MM_PER_M),
    "drag_translation_N_s_per_m": ("drag_translation_N_s_per_m", 1.0),
    "drag_rotation_N_m_s_per_rad": ("drag_rotation_N_m_s_per_rad", 1.0),
    "current_limit_A": ("current_limit_A", 1.0),
    "slew_limit_A_per_s": ("slew_limit_A_per_s", 1.0),
    "dish_diameter_mm": ("dish_diameter_m", _MM_PER_M),
    "workspace_margin_mm": ("workspace_margin_m", _MM_PER_M),
}
# Optional: a rig file written before friction was modelled reads as frictionless.
_OPTIONAL_SCALAR_KEYS: dict[str, tuple[str, float, float]] = {
    "friction_force_N": ("friction_force_N", 1.0, 0.0),
    "friction_torque_N_m": ("friction_torque_N_m", 1.0, 0.0),
    "breakaway_ratio": ("breakaway_ratio", 1.0, 1.0),
}
_ALLOWED_KEYS = ("name", *_VECTOR_KEYS, *_SCALAR_KEYS, *_OPTIONAL_SCALAR_KEYS)
_REQUIRED_KEYS = (*_VECTOR_KEYS, *_SCALAR_KEYS)
# Friction of the default rig: the simulated plant's sliding level (magsuture.sim.plant), the
# force that drives 1.5 mm/s through c_t; the torque is that force times a quarter needle.
_DEFAULT_FRICTION_N = 6.7e-5
_DEFAULT_FRICTION_TORQUE_N_M = 3.93625e-7


def _default_positions() -> np.ndarray:
    return np.array([[0.07, 0.0], [0.0, 0.07], [-0.07, 0.0], [0.0, -0.07]])


def _to_file_unit(value_si: float, per_si: float) -> float:
    """``value_si`` in file units, as short as it can be written and still read back exactly.

    ``0.07 m`` becomes ``70.0`` (not ``70.00000000000001``). A round trip returns
    the same float wherever one exists whose quotient by 1000 is ``value_si``
    (about 98 % of doubles), else one within one ulp.
    """
    value_si = float(value_si)
    if per_si == 1.0:
        return value_si
    for digits in (15, 16, 17):
        candidate = float(f"{value_si * per_si:.{digits}g}")
        if candidate / per_si == value_si:
            return candidate
    return value_si * per_si


def _frozen(a: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"rig: '{name}' has shape {arr.shape}; expected {want}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"rig: '{name}' holds NaN or infinite values")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Rig:
    """Physical constants of a magnetic suture rig, all SI.

    Parameters
    ----------
    coil_positions_m : numpy.ndarray, shape (K, 2)
        Dipole centre ``p_k`` of each coil in the dish frame, metres.
    coil_axes : numpy.ndarray, shape (K, 2)
        Unit axis ``a_k`` of each coil (the direction of its moment for
        ``I_k > 0``); default (None) the paper's ``a_k = p_k / |p_k|``.
        Normalised on entry.
    coil_moments_T_m3_per_A : numpy.ndarray, shape (K,)
        Dipole constants ``m_k = mu0 N A_eff / (4 pi)`` in T m^3 / A; default
        (None) 1e-7 for every coil.
    coil_radius_m, coil_length_m, coil_turns : float
        Finite-coil geometry of the plant: a solenoid of this mean radius,
        winding length and number of turns on each coil's axis.
    coil_face_distance_m : float
        Axial coordinate ``(x . a_k)`` of the coil's face (the winding's end
        nearer the dish); the winding spans ``[face, face + length]`` along
        ``a_k``. With the default 50 mm and 40 mm the winding's centre is the
        dipole position at 70 mm; a different value is a model mismatch.
    needle_moment_A_m2 : float
        Needle's magnetic moment ``M`` (tail to tip), A m^2.
    needle_length_m : float
        Full needle length ``l`` (tip to tail), metres.
    magnet_column_length_m : float
        Length of the column of magnets inside the needle (42 x 0.5 mm), metres.
    drag_translation_N_s_per_m : float
        Axial drag ``c_t``: ``v = h.F / c_t``.
    drag_rotation_N_m_s_per_rad : float
        Rotational drag ``c_r``: ``w = tau / c_r``.
    current_limit_A : float
        ``I_max``: the largest magnitude any coil may carry.
    slew_limit_A_per_s : float
        The fastest a coil current may change.
    dish_diameter_m : float
        Inner diameter of the Petri dish.
    workspace_margin_m : float
        How far inside the rim the whole needle must stay in normal operation.
    friction_force_N : float
        Sliding (Coulomb) friction on the needle's axial motion: the model moves the
        needle by ``(|h.F| - friction) / c_t`` against it, and not at all below it
        (:func:`magsuture.control.controller.predict_pose`). 0: frictionless. A
        constant to calibrate: the smallest force that keeps a needle sliding.
    friction_torque_N_m : float
        Sliding friction on the needle's rotation, likewise.
    breakaway_ratio : float
        Static over sliding friction (>= 1): a resting needle starts to move only
        above ``breakaway_ratio`` times the sliding level.
    name : str
        A label for logs and files.
    """

    coil_positions_m: np.ndarray = field(default_factory=lambda: _default_positions())
    coil_axes: np.ndarray | None = None
    coil_moments_T_m3_per_A: np.ndarray | None = None
    coil_radius_m: float = 0.020
    coil_length_m: float = 0.040
    coil_turns: float = 796.0
    coil_face_distance_m: float = 0.050
    needle_moment_A_m2: float = 1.535625e-3
    needle_length_m: float = NEEDLE_LENGTH_MM / _MM_PER_M
    magnet_column_length_m: float = 0.021
    drag_translation_N_s_per_m: float = 4.4586561293398254e-2
    drag_rotation_N_m_s_per_rad: float = 4.760545877802369e-6
    current_limit_A: float = 10.0
    slew_limit_A_per_s: float = 10.0
    dish_diameter_m: float = DISH_DIAMETER_MM / _MM_PER_M
    workspace_margin_m: float = 0.002
    friction_force_N: float = _DEFAULT_FRICTION_N
    friction_torque_N_m: float = _DEFAULT_FRICTION_TORQUE_N_M
    breakaway_ratio: float = 1.5
    name: str = "default"

    def __post_init__(self) -> None:
        pos = _frozen(self.coil_positions_m, (None, 2), "coil_positions_m")
        k = len(pos)
        if k < 2:
            raise InputError(f"rig: needs at least 2 coils to steer position and heading; got {k}")
        if self.coil_axes is None:
            norms = np.linalg.norm(pos, axis=1)
            if np.any(norms == 0):
                raise InputError("rig: a coil at the dish centre needs an explicit axis")
            axes = pos / norms[:, None]
        else:
            axes = np.array(self.coil_axes, dtype=float)
            _frozen(axes, (k, 2), "coil_axes")
            norms = np.linalg.norm(axes, axis=1)
            if np.any(np.abs(norms - 1.0) > 1e-3):
                raise InputError(f"rig: 'coil_axes' must be unit vectors; found lengths {np.round(norms, 4).tolist()}")
            axes = axes / norms[:, None]
        moments = np.full(k, 1.0e-7) if self.coil_moments_T_m3_per_A is None else self.coil_moments_T_m3_per_A
        moments = _frozen(moments, (k,), "coil_moments_T_m3_per_A")
        if np.any(moments <= 0):
            raise InputError(f"rig: coil moments must be positive; got {moments.tolist()}")
        object.__setattr__(self, "coil_positions_m", pos)
        object.__setattr__(self, "coil_axes", _frozen(axes, (k, 2), "coil_axes"))
        object.__setattr__(self, "coil_moments_T_m3_per_A", moments)
        for f in fields(self):
            if f.name in ("coil_positions_m", "coil_axes", "coil_moments_T_m3_per_A", "name"):
                continue
            value = float(getattr(self, f.name))
            object.__setattr__(self, f.name, value)
            positive = f.name not in ("workspace_margin_m", "friction_force_N", "friction_torque_N_m")
            if not math.isfinite(value) or value < 0 or (positive and value == 0):
                need = "a positive number" if positive else "a non-negative number"
                raise InputError(f"rig: '{f.name}' must be {need}; got {value}")
        object.__setattr__(self, "name", str(self.name))
        if self.breakaway_ratio < 1.0:
            raise InputError(f"rig: 'breakaway_ratio' (static over sliding friction) must be at least 1; got {self.breakaway_ratio}")
        if self.magnet_column_length_m > self.needle_length_m:
            raise InputError(
                f"rig: magnet column ({self.magnet_column_length_m * 1e3:.2f} mm) is longer than the needle "
                f"({self.needle_length_m * 1e3:.2f} mm)"
            )
        if self.needle_length_m + 2 * self.workspace_margin_m >= self.dish_diameter_m:
            raise InputError("rig: the needle plus twice the workspace margin does not fit in the dish")

    @property
    def n_coils(self) -> int:
        """Number of coils ``K``."""
        return int(len(self.coil_positions_m))

    @property
    def dish_radius_m(self) -> float:
        """Inner radius of the dish, metres."""
        return self.dish_diameter_m / 2.0

    @property
    def workspace_radius_m(self) -> float:
        """Radius the needle's endpoints must stay within in normal operation (rim minus margin)."""
        return self.dish_radius_m - self.workspace_margin_m

    @property
    def finite_coil_moments_T_m3_per_A(self) -> np.ndarray:
        """(K,) dipole constant of the finite coil, ``mu0 N pi R^2 / (4 pi) = 1e-7 N pi R^2``.

        Equal to ``coil_moments_T_m3_per_A`` for a self-consistent rig (the
        default agrees to 0.03 %, since its turns are a whole number).
        """
        return np.full(self.n_coils, 1.0e-7 * self.coil_turns * math.pi * self.coil_radius_m**2)

    def to_yaml_body(self) -> dict[str, Any]:
        """The file body in file units (mm for lengths); inverse of :meth:`from_yaml_body`.

        Lengths are written as the shortest millimetre value that reads back
        as the same float (see :func:`_to_file_unit`).
        """
        body: dict[str, Any] = {"name": self.name}
        for key, (attr, scale) in _VECTOR_KEYS.items():
            body[key] = [_to_file_unit(v, scale) for v in np.asarray(getattr(self, attr)).ravel()]
            if np.ndim(getattr(self, attr)) == 2:
                body[key] = [body[key][i : i + 2] for i in range(0, len(body[key]), 2)]
        for key, (attr, scale) in _SCALAR_KEYS.items():
            body[key] = _to_file_unit(getattr(self, attr), scale)
        for key, (attr, scale, _) in _OPTIONAL_SCALAR_KEYS.items():
            body[key] = _to_file_unit(getattr(self, attr), scale)
        return body

    @classmethod
    def from_yaml_body(cls, body: dict[str, Any], *, source: os.PathLike | str = "rig") -> "Rig":
        """Build a rig from a file body in file units; refuses unknown or missing keys."""
        reject_unknown_keys(source, body, _ALLOWED_KEYS)
        require_keys(source, body, _REQUIRED_KEYS)
        coil_pos = as_float_array(source, "coil_positions_mm", body["coil_positions_mm"], (None, 2))
        k = len(coil_pos)
        kwargs: dict[str, Any] = {"coil_positions_m": coil_pos / _VECTOR_KEYS["coil_positions_mm"][1]}
        kwargs["coil_axes"] = as_float_array(source, "coil_axes", body["coil_axes"], (k, 2))
        kwargs["coil_moments_T_m3_per_A"] = as_float_array(
            source, "coil_moments_T_m3_per_A", body["coil_moments_T_m3_per_A"], (k,)
        )
        for key, (attr, scale) in _SCALAR_KEYS.items():
            kwargs[attr] = float(as_float_array(source, key, body[key], ())) / scale
        for key, (attr, scale, absent) in _OPTIONAL_SCALAR_KEYS.items():
            kwargs[attr] = float(as_float_array(source, key, body[key], ())) / scale if key in body else absent
        if "name" in body:
            kwargs["name"] = str(body["name"])
        try:
            return cls(**kwargs)
        except InputError as exc:
            raise FormatError(f"{source}: {exc}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Rig):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    __hash__ = None  # type: ignore[assignment]  # holds arrays; equality is by value


def rig_names() -> list[str]:
    """Names of the rigs shipped with the package (``load_rig`` accepts these bare)."""
    return sorted(p.stem for p in RIGS_DIR.glob("*.yaml"))


def _resolve(name_or_path: os.PathLike | str) -> Path:
    text = os.fspath(name_or_path)
    is_bare = os.sep not in text and "/" not in text and not text.endswith((".yaml", ".yml"))
    if is_bare:
        path = RIGS_DIR / f"{text}.yaml"
        if not path.is_file():
            raise InputError(
                f"rig '{text}': no such shipped rig; shipped: {', '.join(rig_names()) or 'none'}; "
                "or give the path of a rig YAML file"
            )
        return path
    return Path(text)


def read_rig(path: os.PathLike | str) -> Rig:
    """Read and validate a ``rig`` YAML file."""
    _, body = read_yaml(path, KIND, (VERSION,))
    return Rig.from_yaml_body(body, source=path)


def load_rig(name_or_path: os.PathLike | str = "default") -> Rig:
    """A rig by shipped name (``"default"``) or by the path of a rig YAML file.

    Raises
    ------
    InputError
        No shipped rig of that name, or no such file.
    FormatError
        The file is not a valid version-1 rig file.
    """
    return read_rig(_resolve(name_or_path))


def write_rig(path: os.PathLike | str, rig: Rig) -> Path:
    """Write ``rig`` to ``path`` atomically as a stamped ``rig`` YAML file."""
    return write_yaml(path, KIND, VERSION, rig.to_yaml_body())


save_rig = write_rig
