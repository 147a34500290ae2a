"""Reference paths for the tip: running sutures, polylines, and whether a rig can follow them.

A running suture (paper Sec. IV-C: "a back-and-forth motion of the tip ... making
three passes through the tissue") crosses a straight tissue band ``passes`` times,
alternately from each side. Pass ``j`` runs along the band's normal ``+-n``,
offset ``s_j = (j - (passes - 1)/2) spacing`` along the band's axis ``b``, from
``bite`` outside one edge to ``bite`` outside the other; consecutive passes are
joined on the side where one ends and the next begins, by a straight step of
``spacing`` along ``b`` (``turn="sharp"``) or by a half circle of that diameter
bulging away from the tissue (``turn="round"``).

Feasibility is judged on the body the tip drags along. Under exact tracking the
heading obeys ``theta_dot = (2/l) h x r_des_dot`` (:mod:`magsuture.control.controller`),
which along a straight segment of direction ``e`` has the closed form
``tan(phi/2) = tan(phi_0/2) exp(-(2 v_des / l) t)`` for ``phi = angle(e) - theta``.
:func:`predict_body` integrates it from the needle lying along the first
segment with its tip on ``q_0``; :func:`check_path` then asks, at samples every
``sample_mm`` along the path, that both ends of the needle stay inside the dish
minus a margin (the segment between them then does too: a disc is convex), and
that the controller's allocation can drive the tip along the path at
``speed_margin`` times ``v_des`` within ``I_max`` there. A problem names the
waypoint the offending segment leads to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from magsuture.control.controller import ControllerConfig, TipController
from magsuture.control.reference import Reference
from magsuture.errors import InputError
from magsuture.formats.path import SuturePath, TissueBand
from magsuture.geometry import wrap_angle
from magsuture.rig import Rig

__all__ = [
    "TURN_STYLES",
    "running_suture",
    "waypoint_path",
    "start_pose",
    "tissue_band_polygon",
    "BodyPrediction",
    "predict_body",
    "FeasibilityConfig",
    "PathProblem",
    "PathCheck",
    "check_path",
    "require_feasible",
]

TURN_STYLES = ("sharp", "round")
_MM = 1e-3


def _band_axes(tissue: TissueBand) -> tuple[np.ndarray, np.ndarray]:
    a = math.radians(tissue.angle_deg)
    axis = np.array([math.cos(a), math.sin(a)])
    normal = np.array([math.sin(a), -math.cos(a)])  # axis turned -90 deg: +x for the default vertical band
    return axis, normal


def tissue_band_polygon(tissue: TissueBand) -> np.ndarray:
    """The band's four corners, shape (4, 2), dish mm (counter-clockwise for the default band)."""
    axis, normal = _band_axes(tissue)
    c = np.asarray(tissue.center_mm, dtype=float)
    hl, ht = tissue.length_mm / 2, tissue.thickness_mm / 2
    return np.array([c + sa * hl * axis + sn * ht * normal for sa, sn in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def running_suture(
    tissue: TissueBand,
    *,
    passes: int = 3,
    bite_mm: float = 3.0,
    spacing_mm: float = 5.0,
    speed_mm_s: float = 0.2,
    turn: str = "sharp",
    arc_step_deg: float = 15.0,
) -> SuturePath:
    """Waypoints of a running suture through a tissue band.

    Parameters
    ----------
    tissue : TissueBand
        Band centre (mm), axis angle (degrees from +x, counter-clockwise) and
        thickness (mm, across the band).
    passes : int
        Crossings of the band (the paper's three).
    bite_mm : float
        How far outside each edge of the band a pass starts and ends.
    spacing_mm : float
        Distance between consecutive passes along the band.
    speed_mm_s : float
        ``v_des`` (the paper's 0.2 mm/s).
    turn : {"sharp", "round"}
        How consecutive passes are joined (see the module docstring).
    arc_step_deg : float
        Angle between waypoints on a round turn.

    Returns
    -------
    SuturePath
        ``kind="running"``, with ``tissue`` set and the parameters in ``meta``.
    """
    if int(passes) != passes or passes < 1:
        raise InputError(f"--passes must be a whole number >= 1; got {passes}")
    if not (bite_mm > 0 and math.isfinite(bite_mm)):
        raise InputError(f"--bite must be a positive number of mm; got {bite_mm}")
    if not (spacing_mm > 0 and math.isfinite(spacing_mm)):
        raise InputError(f"--spacing must be a positive number of mm; got {spacing_mm}")
    if not (tissue.thickness_mm > 0 and math.isfinite(tissue.thickness_mm)):
        raise InputError(f"--tissue-thickness must be a positive number of mm; got {tissue.thickness_mm}")
    if turn not in TURN_STYLES:
        raise InputError(f"--turn must be one of {', '.join(TURN_STYLES)}; got {turn!r}")
    if not 0 < arc_step_deg <= 90:
        raise InputError(f"arc step must lie in (0, 90] degrees; got {arc_step_deg}")
    axis, normal = _band_axes(tissue)
    centre = np.asarray(tissue.center_mm, dtype=float)
    half = tissue.thickness_mm / 2.0 + bite_mm
    points: list[np.ndarray] = []
    for j in range(int(passes)):
        side = normal if j % 2 == 0 else -normal
        offset = centre + (j - (passes - 1) / 2.0) * spacing_mm * axis
        start, end = offset - half * side, offset + half * side
        if j > 0 and turn == "round":
            # Half circle from the previous exit to this entry, bulging outward (along the exit direction).
            prev_end = points[-1]
            mid = 0.5 * (prev_end + start)
            radius = 0.5 * spacing_mm
            n_steps = max(2, math.ceil(180.0 / arc_step_deg))
            out = -side  # direction of travel at the previous exit
            for k in range(1, n_steps):
                phi = math.pi * k / n_steps
                points.append(mid - radius * math.cos(phi) * axis + radius * math.sin(phi) * out)
        points.append(start)
        points.append(end)
    meta = {
        "passes": int(passes),
        "bite_mm": float(bite_mm),
        "spacing_mm": float(spacing_mm),
        "turn": turn,
    }
    tissue_out = TissueBand(
        (float(centre[0]), float(centre[1])),
        float(tissue.angle_deg),
        float(tissue.thickness_mm),
        max(float(tissue.length_mm), (passes - 1) * spacing_mm + 2 * bite_mm),
    )
    return SuturePath(np.array(points), float(speed_mm_s), "running", tissue_out, meta)


def waypoint_path(points_mm: np.ndarray, *, speed_mm_s: float = 0.2, tissue: TissueBand | None = None) -> SuturePath:
    """A polyline path through ``points_mm`` (shape (m+1, 2), dish mm) at ``speed_mm_s``."""
    pts = np.asarray(points_mm, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise InputError(f"a path needs at least two x,y waypoints; got {len(pts)}")
    if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) == 0):
        i = int(np.argmax(np.linalg.norm(np.diff(pts, axis=0), axis=1) == 0)) + 1
        raise InputError(f"waypoint {i} ({pts[i, 0]:g}, {pts[i, 1]:g}) repeats the one before it")
    if not (speed_mm_s > 0 and math.isfinite(speed_mm_s)):
        raise InputError(f"--speed must be a positive number of mm/s; got {speed_mm_s}")
    return SuturePath(pts, float(speed_mm_s), "waypoints", tissue)


def start_pose(path: SuturePath, needle_length_mm: float) -> tuple[np.ndarray, float]:
    """The pose a run starts from: tip on ``q_0``, needle along the first segment.

    Returns
    -------
    center_mm : numpy.ndarray, shape (2,)
    theta : float
        Heading, radians.
    """
    ref = Reference(path)
    d = ref.waypoints_mm[1] - ref.waypoints_mm[0]
    theta = math.atan2(d[1], d[0])
    h = np.array([math.cos(theta), math.sin(theta)])
    return ref.waypoints_mm[0] - 0.5 * needle_length_mm * h, theta


@dataclass(frozen=True)
class BodyPrediction:
    """The needle dragged along a path by exact tip tracking, sampled.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,)
    tip_mm, center_mm, tail_mm : numpy.ndarray, shape (N, 2)
    theta : numpy.ndarray, shape (N,)
        Heading, radians.
    direction : numpy.ndarray, shape (N, 2)
        Unit direction of the tip's motion at each sample.
    waypoint : numpy.ndarray of int, shape (N,)
        Index of the waypoint each sample's segment leads to.
    backwards : numpy.ndarray of bool, shape (N,)
        The tip moves against the heading there (the needle backs up tail first).
    """

    t_s: np.ndarray
    tip_mm: np.ndarray
    center_mm: np.ndarray
    tail_mm: np.ndarray
    theta: np.ndarray
    direction: np.ndarray
    waypoint: np.ndarray
    backwards: np.ndarray


def predict_body(path: SuturePath, needle_length_mm: float, *, sample_mm: float = 0.25, theta0: float | None = None) -> BodyPrediction:
    """Integrate the trailing heading along ``path`` in closed form (see the module docstring).

    Parameters
    ----------
    path : SuturePath
    needle_length_mm : float
    sample_mm : float
        Path length between samples.
    theta0 : float or None
        Heading at ``q_0``; default along the first segment.
    """
    ref = Reference(path)
    w = ref.waypoints_mm
    speed = ref.speed_mm_s
    half = needle_length_mm / 2.0
    theta = start_pose(path, needle_length_mm)[1] if theta0 is None else float(theta0)
    out: dict[str, list] = {k: [] for k in ("t", "tip", "theta", "dir", "wp")}
    for i in range(1, len(w)):
        seg = w[i] - w[i - 1]
        length = float(np.linalg.norm(seg))
        e = seg / length
        angle = math.atan2(e[1], e[0])
        phi0 = float(wrap_angle(angle - theta))
        n = max(1, math.ceil(length / sample_mm))
        s = np.linspace(0.0, length, n + 1)[:-1] if i < len(w) - 1 else np.linspace(0.0, length, n + 1)
        tau = s / speed
        rate = 2.0 * speed / needle_length_mm
        phi = 2.0 * np.arctan(math.tan(phi0 / 2.0) * np.exp(-rate * tau))
        out["t"].append(ref.times_s[i - 1] + tau)
        out["tip"].append(w[i - 1] + s[:, None] * e)
        out["theta"].append(angle - phi)
        out["dir"].append(np.broadcast_to(e, (len(s), 2)))
        out["wp"].append(np.full(len(s), i))
        theta = angle - 2.0 * math.atan(math.tan(phi0 / 2.0) * math.exp(-rate * length / speed))
    th = np.asarray(wrap_angle(np.concatenate(out["theta"])))
    tip = np.concatenate(out["tip"])
    h = np.stack([np.cos(th), np.sin(th)], axis=-1)
    direction = np.concatenate(out["dir"])
    return BodyPrediction(
        t_s=np.concatenate(out["t"]),
        tip_mm=tip,
        center_mm=tip - half * h,
        tail_mm=tip - 2.0 * half * h,
        theta=th,
        direction=direction,
        waypoint=np.concatenate(out["wp"]).astype(int),
        backwards=np.sum(h * direction, axis=1) < 0,
    )


@dataclass(frozen=True)
class FeasibilityConfig:
    """What a path must satisfy.

    Parameters
    ----------
    margin_mm : float or None
        How far inside the rim both needle ends must stay; None: the rig's
        workspace margin plus ``clearance_mm``.
    clearance_mm : float
        Room beyond the rig's margin for tracking error, so that following the
        path does not trip the servo's workspace stop.
    speed_margin : float
        The rig must reach this multiple of ``v_des`` along the path (room for
        the feedback term).
    sample_mm : float
        Path length between checked samples.
    """

    margin_mm: float | None = None
    clearance_mm: float = 2.0
    speed_margin: float = 2.0
    sample_mm: float = 0.25


@dataclass(frozen=True)
class PathProblem:
    """One reason a rig cannot follow a path, tied to a waypoint."""

    kind: str
    """``"workspace"`` or ``"speed"``."""
    waypoint: int
    waypoint_mm: tuple[float, float]
    message: str


@dataclass(frozen=True)
class PathCheck:
    """Result of :func:`check_path`: problems (first per waypoint and kind) and the body prediction."""

    problems: list[PathProblem]
    body: BodyPrediction
    workspace_radius_mm: float
    capacity_mm_s: np.ndarray = field(repr=False)
    """(N,) fastest tip speed along the path at each sample, mm/s."""

    @property
    def ok(self) -> bool:
        return not self.problems


def check_path(
    path: SuturePath,
    rig: Rig,
    config: FeasibilityConfig | None = None,
    controller_config: ControllerConfig | None = None,
) -> PathCheck:
    """Check that the needle stays in the workspace and the rig is fast enough along ``path``.

    Parameters
    ----------
    path : SuturePath
    rig : Rig
    config : FeasibilityConfig
    controller_config : ControllerConfig
        The allocation whose reach is judged (damping, current limit).
    """
    cfg = config or FeasibilityConfig()
    margin = rig.workspace_margin_m / _MM + cfg.clearance_mm if cfg.margin_mm is None else float(cfg.margin_mm)
    radius = rig.dish_radius_m / _MM - margin
    length_mm = rig.needle_length_m / _MM
    # A waypoint beyond the dish needs no body prediction to be refused, and a far one (1e9 mm)
    # would make that prediction sample a path of astronomical length.
    waypoints_mm = np.asarray(path.waypoints_mm, dtype=float)
    outside = np.flatnonzero(np.linalg.norm(waypoints_mm, axis=1) > rig.dish_radius_m / _MM)
    if len(outside):
        i = int(outside[0])
        q = waypoints_mm[i]
        raise InputError(f"waypoint {i} ({q[0]:.2f}, {q[1]:.2f}) mm lies outside the {rig.dish_diameter_m / _MM:g} mm dish; "
                         f"the workspace ends at {radius:.1f} mm from its centre")
    body = predict_body(path, length_mm, sample_mm=cfg.sample_mm)
    controller = TipController(rig, controller_config)
    # The dipole model holds inside the dish only (it is singular at a coil's centre); a sample
    # beyond the rim is the workspace problem below, named by its waypoint, not a field to evaluate.
    inside = np.linalg.norm(body.center_mm, axis=1) <= rig.dish_radius_m / _MM
    capacity = np.array(
        [controller.max_tip_speed_mm_s(c, th, d) if ok else np.nan
         for c, th, d, ok in zip(body.center_mm, body.theta, body.direction, inside)]
    )
    problems: list[PathProblem] = []
    seen: set[tuple[str, int]] = set()
    waypoints = Reference(path).waypoints_mm

    def where(i: int) -> tuple[int, tuple[float, float], str]:
        q = waypoints[i]
        return i, (float(q[0]), float(q[1])), f"waypoint {i} ({q[0]:.2f}, {q[1]:.2f}) mm"

    r_tip = np.linalg.norm(body.tip_mm, axis=1)
    r_tail = np.linalg.norm(body.tail_mm, axis=1)
    for k in np.flatnonzero(np.maximum(r_tip, r_tail) > radius):
        i = int(body.waypoint[k])
        if ("workspace", i) in seen:
            continue
        seen.add(("workspace", i))
        end, point, dist = ("tip", body.tip_mm[k], r_tip[k]) if r_tip[k] >= r_tail[k] else ("tail", body.tail_mm[k], r_tail[k])
        idx, q, name = where(i)
        lead = name if np.allclose(body.tip_mm[k], waypoints[i]) else f"the segment to {name}"
        problems.append(PathProblem(
            "workspace", idx, q,
            f"{lead}: the needle's {end} reaches ({point[0]:.1f}, {point[1]:.1f}) mm, {dist:.1f} mm from the dish "
            f"centre; the workspace ends at {radius:.1f} mm ({rig.dish_diameter_m / _MM:g} mm dish, {margin:g} mm margin)",
        ))
    need = cfg.speed_margin * path.speed_mm_s
    for k in np.flatnonzero(capacity < need):  # NaN (outside the dish) compares False
        i = int(body.waypoint[k])
        if ("speed", i) in seen:
            continue
        seen.add(("speed", i))
        idx, q, name = where(i)
        problems.append(PathProblem(
            "speed", idx, q,
            f"the segment to {name}: the rig drives the tip at most {capacity[k]:.2f} mm/s there "
            f"(needle at ({body.center_mm[k, 0]:.1f}, {body.center_mm[k, 1]:.1f}) mm, "
            f"{math.degrees(body.theta[k]):.0f} deg, I_max {controller.current_limit_A:g} A); the path needs "
            f"{cfg.speed_margin:g} x {path.speed_mm_s:g} = {need:.2f} mm/s",
        ))
    problems.sort(key=lambda p: (p.waypoint, p.kind))
    return PathCheck(problems, body, radius, capacity)


def require_feasible(check: PathCheck, source: str = "path") -> None:
    """Raise :class:`InputError` listing every problem of a failed :func:`check_path`."""
    if check.ok:
        return
    lines = "; ".join(p.message for p in check.problems[:5])
    more = f" (and {len(check.problems) - 5} more)" if len(check.problems) > 5 else ""
    raise InputError(f"{source}: the rig cannot follow this path: {lines}{more}")
