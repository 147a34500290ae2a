"""Pose sensors: what the loop asks "where is the needle?" each tick.

A :class:`PoseSensor` turns a frame into a :class:`Measurement` (centre and
heading in the dish frame, or a failure with its reason; failures are values,
never exceptions). :class:`GroundTruthSensor` reads the simulated needle's true
pose from a :class:`~magsuture.servo.simcam.SimFrame`, optionally with gaussian
noise, latency and dropped frames; :class:`LocalizerSensor` wraps the network
localizer (:mod:`magsuture.localize`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any, Protocol

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import NEEDLE_LENGTH_MM, wrap_angle

__all__ = [
    "Measurement",
    "PoseSensor",
    "GroundTruthSensor",
    "LocalizerSensor",
    "missing",
    "is_partial_view",
    "contain_in_needle",
    "place_long_view",
    "distrust_occluded_end",
    "as_partial_view",
]


@dataclass(frozen=True)
class Measurement:
    """A localization result as the loop sees it.

    Attributes
    ----------
    center_mm : numpy.ndarray, shape (2,)
        Needle centre, dish frame (NaN when ``ok`` is False).
    theta : float
        Heading tail -> tip, radians (NaN when ``ok`` is False).
    ok : bool
    reason : str
        Why there is no pose (empty when ``ok``).
    latency_s : float
        Age of the pose when it is returned (simulated, or the localizer's own).
    visible_mm : numpy.ndarray, shape (2, 2), or None
        The ends of the part of the needle the image shows ``[tail side, tip side]``
        (dish mm), when the sensor knows them.
    basis : str
        How the centre was placed from the visible part (``both``: its midpoint; ``tip``
        or ``tail``: from that end; ``guess``), or ``""``.
    """

    center_mm: np.ndarray
    theta: float
    ok: bool
    reason: str = ""
    latency_s: float = 0.0
    visible_mm: np.ndarray | None = None
    basis: str = ""

    def tip_mm(self, needle_length_mm: float = NEEDLE_LENGTH_MM) -> np.ndarray:
        """``center + (l/2) h`` (NaN when not ok)."""
        return self.center_mm + 0.5 * needle_length_mm * np.array([math.cos(self.theta), math.sin(self.theta)])

    def reversed(self) -> "Measurement":
        """The same needle with tip and tail swapped (heading + pi; the visible ends and the basis follow)."""
        if not self.ok:
            return self
        visible = None if self.visible_mm is None else np.asarray(self.visible_mm)[::-1].copy()
        basis = {"tip": "tail", "tail": "tip"}.get(self.basis, self.basis)
        return replace(self, theta=float(wrap_angle(self.theta + math.pi)), visible_mm=visible, basis=basis)


def missing(reason: str, latency_s: float = 0.0) -> Measurement:
    """A failed measurement with ``reason``."""
    return Measurement(np.full(2, np.nan), float("nan"), False, reason, latency_s)


class PoseSensor(Protocol):
    """Anything with ``measure(frame, t_s) -> Measurement`` and a ``name``.

    A sensor that also takes ``expect=`` (a
    :class:`~magsuture.localize.expectation.Expectation`, or None) is told where the
    loop expects the needle (the path's start pose while it acquires the needle, the
    dipole model's prediction afterwards) and may restrict its search to it.
    """

    name: str

    def measure(self, frame: Any, t_s: float) -> Measurement:  # pragma: no cover - protocol
        ...


class GroundTruthSensor:
    """The ideal localizer of a simulation: the true pose, optionally degraded.

    Parameters
    ----------
    noise_mm : float
        Standard deviation of gaussian noise on each coordinate of the centre.
    noise_deg : float
        Standard deviation of gaussian noise on the heading.
    latency_s : float
        Return the pose of this long ago (the frames' truths are buffered).
    dropout : float
        Probability that a frame gives no measurement (reason ``"dropout"``).
    rng : numpy.random.Generator or None
        Required when any degradation is on.
    """

    name = "truth"

    def __init__(
        self,
        *,
        noise_mm: float = 0.0,
        noise_deg: float = 0.0,
        latency_s: float = 0.0,
        dropout: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        for label, value in (("noise_mm", noise_mm), ("noise_deg", noise_deg), ("latency_s", latency_s)):
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"ground-truth sensor: {label} must be >= 0; got {value}")
        if not 0.0 <= dropout < 1.0:
            raise InputError(f"ground-truth sensor: dropout must lie in [0, 1); got {dropout}")
        if (noise_mm > 0 or noise_deg > 0 or dropout > 0) and rng is None:
            raise InputError("ground-truth sensor: noise or dropout needs an rng")
        self.noise_mm = float(noise_mm)
        self.noise_rad = math.radians(noise_deg)
        self.latency_s = float(latency_s)
        self.dropout = float(dropout)
        self.rng = rng
        self._history: deque[tuple[float, np.ndarray, float]] = deque()

    def measure(self, frame: Any, t_s: float, expect: Any = None) -> Measurement:
        """The (degraded) true pose carried by ``frame`` (a SimFrame); ``expect`` is not needed."""
        truth = getattr(frame, "true_center_mm", None)
        if truth is None:
            raise InputError("the ground-truth localizer needs a simulated source (--source sim)")
        self._history.append((float(frame.time_s), np.asarray(truth, dtype=float), float(frame.true_theta)))
        wanted = float(frame.time_s) - self.latency_s
        while len(self._history) > 1 and self._history[1][0] <= wanted + 1e-12:
            self._history.popleft()
        t_pose, center, theta = self._history[0]
        if t_pose > wanted + 1e-12:
            return missing("latency: no pose old enough yet", self.latency_s)
        if self.dropout > 0 and self.rng.random() < self.dropout:
            return missing("dropout", self.latency_s)
        if self.noise_mm > 0:
            center = center + self.noise_mm * self.rng.standard_normal(2)
        if self.noise_rad > 0:
            theta = float(wrap_angle(theta + self.noise_rad * self.rng.standard_normal()))
        return Measurement(center, float(theta), True, "", float(frame.time_s) - t_pose)


class LocalizerSensor:
    """Adapter from a :mod:`magsuture.localize` localizer to :class:`PoseSensor`.

    Parameters
    ----------
    localizer : object
        Has ``process(frame_bgr, frame_index, time_s)`` returning a result whose
        ``estimate`` attribute (``"filtered"`` or ``"raw"``) holds ``center_mm``,
        ``theta`` and ``detected`` (and, when not detected, a ``status`` or
        ``reason``).
    estimate : str
        Which of the result's estimates to steer by; the filtered one (with the
        paper's error correction) is the one to trust with a needle.
    name : str
    """

    def __init__(self, localizer: Any, *, estimate: str = "filtered", name: str = "network") -> None:
        self.localizer = localizer
        self.estimate = estimate
        self.name = name

    def measure(self, frame: Any, t_s: float, expect: Any = None) -> Measurement:
        """The localizer's pose of ``frame``; with ``expect``, found near the expected pose only."""
        image = getattr(frame, "image", None)
        if image is None:
            return missing("the source gave no image (a simulation without a renderer?)")
        if expect is None:
            result = self.localizer.process(image, int(frame.index), float(t_s))
        else:
            result = self.localizer.process(image, int(frame.index), float(t_s), expect=expect)
        est = getattr(result, self.estimate, result)
        if est is None or not bool(getattr(est, "detected", False)):
            status = getattr(est, "status", None)
            # A status enum prints as its number; people need its name and the reason.
            name = getattr(status, "name", None) or (str(status) if status is not None else "")
            reason = getattr(est, "reason", "") or ""
            why = ": ".join(x for x in (name.lower() if name else "", reason) if x) or "no detection"
            return missing(why)
        center = np.asarray(est.center_mm, dtype=float)
        theta = float(est.theta)
        if center.shape != (2,) or not np.all(np.isfinite(center)) or not math.isfinite(theta):
            return missing("localizer returned a non-finite pose")
        visible = None
        ends_px = getattr(est, "seen_ends_px", None)
        dish = getattr(self.localizer, "dish", None)
        if ends_px is not None and dish is not None and np.all(np.isfinite(ends_px)):
            visible = np.asarray(dish.px_to_mm(np.asarray(ends_px, dtype=float)), dtype=float)
        return Measurement(center, theta, True, getattr(est, "reason", "") or "", 0.0, visible, str(getattr(est, "basis", "") or ""))


def _with_note(reason: str, note: str) -> str:
    """``reason`` with ``note`` appended (``"; "`` between them, either may be empty)."""
    return "; ".join(x for x in (reason, note) if x)


def _seen_span(m: Measurement) -> tuple[float, float] | None:
    """The visible part of a midpoint-placed measurement along its axis, relative to its centre (mm), or None."""
    if not m.ok or m.visible_mm is None or m.basis not in ("both", "guess"):
        return None
    u = np.array([math.cos(m.theta), math.sin(m.theta)])
    s = (np.asarray(m.visible_mm, dtype=float) - np.asarray(m.center_mm, dtype=float)) @ u
    return float(s.min()), float(s.max())


# A view longer than the needle by more than this has something in line with it (a thread
# or a fibre beyond an end; a traced needle is at most 0.5 mm over, a mask ~1 mm).
LONG_SLACK_MM = 1.5


def _whole(span: tuple[float, float], needle_length_mm: float, slack_mm: float) -> bool:
    length = span[1] - span[0]
    return needle_length_mm - slack_mm <= length <= needle_length_mm + LONG_SLACK_MM


def is_partial_view(m: Measurement, needle_length_mm: float = NEEDLE_LENGTH_MM, *, slack_mm: float = 3.0) -> bool:
    """Whether ``m``'s midpoint does not place the needle along its axis.

    True when it saw less than ``needle_length_mm - slack_mm`` of the needle without
    knowing which part, or more than the needle by :data:`LONG_SLACK_MM` (a look-alike in
    line with one end, which end unknown). Such a measurement fixes the needle's axis
    (across it and in heading) but not its position along it (``basis`` ``both`` or
    ``guess``: the centre is the visible part's midpoint).
    """
    span = _seen_span(m)
    return span is not None and not _whole(span, needle_length_mm, slack_mm)


def place_long_view(m: Measurement, prior_center_mm: np.ndarray, needle_length_mm: float = NEEDLE_LENGTH_MM) -> Measurement:
    """Place a view longer than the needle from its end that agrees with a prior.

    A midpoint-placed view more than :data:`LONG_SLACK_MM` longer than the needle has
    something in line with one of its ends (a fibre beyond the tail, a thread, a blood
    streak past the tip); its midpoint is off by half of that. The prior (the dipole
    model's prediction) says where the needle's two ends should be along the measured
    axis: the visible end nearer its predicted place is the needle's, the other goes on
    along the look-alike. The centre is placed from that end and the known length
    (``basis`` ``tail`` or ``tip``). Any other measurement is returned as it is.

    Parameters
    ----------
    m : Measurement
    prior_center_mm : numpy.ndarray, shape (2,)
    needle_length_mm : float

    Returns
    -------
    Measurement
    """
    span = _seen_span(m)
    if span is None or span[1] - span[0] <= needle_length_mm + LONG_SLACK_MM:
        return m
    off_tail, off_tip = _ends_off_prior(m, span, prior_center_mm, needle_length_mm)
    keep, other = ("tip", "tail") if off_tip < off_tail else ("tail", "tip")
    note = (f"{span[1] - span[0]:.1f} mm seen, longer than the needle: placed from the {keep}, which agrees with the "
            f"prediction (something lies in line beyond the {other})")
    return _placed_from(m, span, keep, needle_length_mm, note)


def place_from_agreeing_end(m: Measurement, prior_center_mm: np.ndarray, needle_length_mm: float = NEEDLE_LENGTH_MM, *,
                            slack_mm: float = 3.0, tolerance_mm: float = 1.0) -> Measurement:
    """Place a partly seen needle from its visible end that lies where the prior puts that end.

    A view shorter than the needle (``basis`` both: its centre is the visible part's
    midpoint) does not say which part of the needle it saw. But when one of its ends
    lies within ``tolerance_mm`` of where the prior (the dipole model's prediction, or
    the start pose) puts that end of the needle, it saw that end: under blood the
    crest fades toward the tip while the tail stays plain, and a tail seen where it
    is predicted places the needle as well as a needle seen whole. The centre is
    placed from that end and the known length (``basis`` ``tail`` or ``tip``; the
    nearer of the two when both agree). Any other measurement, or one with neither
    end where the prior puts one, is returned as it is (a partial view).

    Parameters
    ----------
    m : Measurement
    prior_center_mm : numpy.ndarray, shape (2,)
    needle_length_mm : float
    slack_mm : float
        A view within this of the needle's length is whole already.
    tolerance_mm : float

    Returns
    -------
    Measurement
    """
    span = _seen_span(m)
    if span is None or m.basis != "both" or span[1] - span[0] >= needle_length_mm - slack_mm:
        return m
    off_tail, off_tip = _ends_off_prior(m, span, prior_center_mm, needle_length_mm)
    if min(off_tail, off_tip) > tolerance_mm:
        return m
    keep = "tail" if off_tail <= off_tip else "tip"
    note = (f"{span[1] - span[0]:.1f} mm seen, its {keep} {min(off_tail, off_tip):.2f} mm from where the prediction puts it: "
            f"placed from the {keep}")
    return _placed_from(m, span, keep, needle_length_mm, note)


def _ends_off_prior(m: Measurement, span: tuple[float, float], prior_center_mm: np.ndarray, needle_length_mm: float) -> tuple[float, float]:
    """How far (mm, along the axis) the view's tail-side and tip-side ends lie from where the prior puts the needle's."""
    u = np.array([math.cos(m.theta), math.sin(m.theta)])
    prior = float((np.asarray(prior_center_mm, dtype=float) - np.asarray(m.center_mm, dtype=float)) @ u)
    half = 0.5 * needle_length_mm
    return abs(span[0] - (prior - half)), abs(span[1] - (prior + half))


def _placed_from(m: Measurement, span: tuple[float, float], keep: str, needle_length_mm: float, note: str) -> Measurement:
    """``m`` with its centre placed from the visible end ``keep`` (tail or tip) and the known length."""
    u = np.array([math.cos(m.theta), math.sin(m.theta)])
    half = 0.5 * needle_length_mm
    along = span[0] + half if keep == "tail" else span[1] - half
    return replace(m, center_mm=np.asarray(m.center_mm, dtype=float) + along * u, basis=keep,
                   reason=_with_note(m.reason, note))


def contain_in_needle(m: Measurement, prior_center_mm: np.ndarray, needle_length_mm: float = NEEDLE_LENGTH_MM, *,
                      slack_mm: float = 3.0) -> Measurement:
    """Place the centre of a partly seen needle from a prior, as far as the visible part allows.

    A localizer that sees only part of the needle and cannot tell which part
    (``basis`` ``both`` or ``guess``: the centre is the visible part's midpoint)
    places the centre up to half the hidden length wrong along the axis. The
    visible part must lie within the needle, which bounds the centre to an
    interval along the measured axis; the prior (the pose the dipole model
    predicts, or the path's start pose) picks the point of that interval nearest
    to it. A view longer than the needle (a look-alike in line with one end) holds
    the needle: the centre lies where the needle fits inside it. Across the axis and
    in heading the measurement is kept. A needle seen within ``slack_mm`` of its length
    (and at most :data:`LONG_SLACK_MM` over it), or placed from a known end, is returned as it is.

    Parameters
    ----------
    m : Measurement
    prior_center_mm : numpy.ndarray, shape (2,)
    needle_length_mm : float
    slack_mm : float

    Returns
    -------
    Measurement
        With the centre moved along the axis (its reason says by how much), or ``m``.
    """
    span = _seen_span(m)
    if span is None or _whole(span, needle_length_mm, slack_mm):
        return m
    lo_seen, hi_seen = span
    u = np.array([math.cos(m.theta), math.sin(m.theta)])
    c = np.asarray(m.center_mm, dtype=float)
    half = 0.5 * needle_length_mm
    # Shorter than the needle: the needle covers the view; longer: the view covers the needle.
    lo, hi = sorted((hi_seen - half, lo_seen + half))
    shift = float(np.clip((np.asarray(prior_center_mm, dtype=float) - c) @ u, lo, hi))
    if shift == 0.0:
        return m
    note = f"{hi_seen - lo_seen:.1f} mm of the needle seen: centre moved {shift:+.1f} mm along it toward the prior"
    return Measurement(c + shift * u, m.theta, True, _with_note(m.reason, note), m.latency_s, m.visible_mm, m.basis)


def as_partial_view(m: Measurement, note: str) -> Measurement:
    """``m`` as a partial view: centre at the visible part's midpoint, ``basis`` ``guess``, ``note`` added to its reason.

    For a view whose end is not the needle's (the tissue's rim, a film's edge): it fixes the
    axis and the heading but not the place along the axis (:func:`is_partial_view`).
    """
    visible = np.asarray(m.visible_mm, dtype=float)
    return replace(m, center_mm=visible.mean(axis=0), basis="guess", reason=_with_note(m.reason, note))


def _distance_outside_mm(point: np.ndarray, polygon_mm: np.ndarray) -> float:
    """How far ``point`` lies outside ``polygon_mm`` (shape (P, 2)); 0 inside."""
    signed = cv2.pointPolygonTest(np.asarray(polygon_mm, dtype=np.float32).reshape(-1, 1, 2),
                                  (float(point[0]), float(point[1])), True)
    return max(0.0, -float(signed))


def distrust_occluded_end(m: Measurement, occluders_mm: list[np.ndarray], needle_length_mm: float = NEEDLE_LENGTH_MM, *,
                          tolerance_mm: float = 1.5, max_hidden_mm: float = 10.0, prior_center_mm: np.ndarray | None = None,
                          max_unconfirmed_off_mm: float | None = None) -> Measurement:
    """Do not place a partly seen needle from an end that lies at a known occluder.

    The suture's tissue hides the part of the needle inside it, and the part seen
    ends at the tissue's edge. That end is where the view stops, not a needle end,
    though it looks like one: a localizer that places the centre from it holds the
    needle at the tissue's edge while it slides in (the supervisor then sees a
    needle that does not move with the currents). So an end within ``tolerance_mm``
    of (or inside) an occluder is never placed from while the view is shorter than
    the needle by more than ``tolerance_mm`` (a mask falls that short of a needle seen
    whole). The view is placed from its other end and the known length instead
    (``basis`` ``tail`` or ``tip``), the end away from the tissue: the one end the
    frame shows. When the localizer had placed it from the end at the tissue, it had
    not confirmed that other end (the end check saw the bar go on beyond it: a thread
    leaving the tail in line, a film of blood); the reason says so, and the
    supervisor's jump and stillness checks still judge the result. Only a view at
    most ``max_hidden_mm`` shorter than the needle is placed so: the end of a shorter
    one is as likely where the mask gave up (under blood) as the needle's end. Such a
    view, and one with both ends at occluders, does not fix the place along the axis:
    the centre goes to the visible part's midpoint and the basis to ``guess``, a
    partial view whose place the loop takes from its prior (:func:`contain_in_needle`,
    with ``tolerance_mm`` as the slack). So, with a prior, does a view whose other end
    the localizer had not confirmed and which lies more than ``max_unconfirmed_off_mm``
    from where the prior puts that end: the end of a mask that stops where a film of
    blood hides the tail, or where the needle's look changes, placed a needle 3-6 mm
    ahead, and a row of such views re-seeded the track there.

    Parameters
    ----------
    m : Measurement
    occluders_mm : list of numpy.ndarray, each shape (P, 2)
        Polygons in dish mm where the needle may be hidden (the tissue).
    needle_length_mm : float
    tolerance_mm : float
        How near the occluder an end counts as at it, and how much shorter than the
        needle a view there may be and still count as whole.
    max_hidden_mm : float
        The most of the needle that may be unseen for the other end to place it (10 mm:
        a 5 mm band crossed at 20 degrees hides 5.3 mm, and a localizer that follows one
        segment leaves out the few millimetres of tip already out on the band's far side).
    prior_center_mm : numpy.ndarray, shape (2,), optional
        Where the loop expects the needle's centre (the dipole model's prediction).
    max_unconfirmed_off_mm : float, optional
        How far from where the prior puts it an end the localizer had not confirmed may
        lie and still place the needle (None: any distance).

    Returns
    -------
    Measurement
        Placed from the end away from the tissue, or a partial view (its reason says
        which and why), or ``m``.
    """
    if not m.ok or m.visible_mm is None or not occluders_mm or m.basis not in ("tip", "tail", "both"):
        return m
    u = np.array([math.cos(m.theta), math.sin(m.theta)])
    ends = np.asarray(m.visible_mm, dtype=float)  # [tail side, tip side]
    s_tail, s_tip = (ends - np.asarray(m.center_mm, dtype=float)) @ u
    if s_tip - s_tail >= needle_length_mm - tolerance_mm:
        return m

    def at_occluder(end: np.ndarray) -> bool:
        return min(_distance_outside_mm(end, poly) for poly in occluders_mm) <= tolerance_mm

    hidden = (at_occluder(ends[0]), at_occluder(ends[1]))  # tail side, tip side
    placed_from = {"tail": (0,), "tip": (1,), "both": (0, 1)}[m.basis]
    if not any(hidden[i] for i in placed_from):
        return m
    if all(hidden) or s_tip - s_tail < needle_length_mm - max_hidden_mm:
        which = "both sides end" if all(hidden) else f"{s_tip - s_tail:.1f} mm seen, its {'tip' if hidden[1] else 'tail'} side ending"
        note = f"{which} at the tissue, which may hide the rest: its place along the axis is unknown"
        return as_partial_view(m, note)
    side, keep = ("tip", "tail") if hidden[1] else ("tail", "tip")
    half = 0.5 * needle_length_mm
    center = ends[0] + half * u if keep == "tail" else ends[1] - half * u
    if m.basis != "both" and prior_center_mm is not None and max_unconfirmed_off_mm is not None:
        off = abs(float((center - np.asarray(prior_center_mm, dtype=float)) @ u))
        if off > max_unconfirmed_off_mm:
            note = (f"the {side} side ends at the tissue, and the {keep}'s end, which the localizer had not confirmed, lies "
                    f"{off:.1f} mm from where the prediction puts it: its place along the axis is unknown")
            return as_partial_view(m, note)
    unconfirmed = "" if m.basis == "both" else f" (the localizer had not confirmed the {keep}'s end)"
    note = f"the {side} side ends at the tissue, which hides the rest: centre placed from the {keep}{unconfirmed}"
    return replace(m, center_mm=center, basis=keep, reason=_with_note(m.reason, note))
