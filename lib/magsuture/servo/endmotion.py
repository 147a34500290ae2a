"""Does the end a view is placed from move with the needle?

A view that shows only part of the needle is placed from the end it takes for the
needle's own (``basis`` ``tail`` or ``tip``). Where that end is really the edge of
something lying over the needle (a film of blood, the tissue's rim, a shadow), it
stays put in the dish while the needle slides under it, and every such view holds
the estimate there: the controller sees a needle that lags its reference, pushes
harder, and the needle runs away unseen. In servo scene D seed 1 at 85 s the
needle backs tail first into a dark film; the mask ends at the film's edge, and
views placed from it kept the estimate still while the needle slid 2 mm in 2 s.

Per tick nothing tells such an edge from an end: both are where the bar stops.
Over a second or two the needle's response does. This check sums, over each
stretch of the last ``window_s`` that ends now, the slide along the axis that the
dipole model predicts for the applied currents (with the rig's sliding friction:
its best estimate, not the least motion :mod:`magsuture.servo.stillness` judges
by), and compares it with how far the placing end went along the axis over the
same stretch. When the model slides the needle at least ``min_predicted_mm`` toward
that end (under whatever hides it) and the end went less than ``max_fraction`` of
that, the end is taken for the edge of something over the needle and the view for
a partial one: the axis and the heading are the
view's, the place along the axis the model's (the loop carries it for at most
``max_carry_mm``). Views placed from an end within ``hold_mm`` of that edge are
judged so from then on; one placed from an end elsewhere (the needle's own end,
come out again) places the needle as before.

With ``wrong_way`` (``msx servo --wrong-way-ends``, the loop's default) an end that goes the other way
than the model slides the needle, by ``min_predicted_mm`` and half the slide or more over a
stretch of the window, is no end of this needle either: under heavy blood the view's tail
may run on along something in line beyond it (held-out servo scene D seed 6 at 20-22 s:
4 mm back while the model slid the needle on), and placed from it the estimate follows it
back. Such a view is a partial one, for as long as its end keeps going the wrong way (no
edge is held: the end does not stay put). A rigid needle's end goes where the needle goes;
the rule judges an end that moves, never one that stays put, so a needle held back is not
judged by it. It catches such an end late (after a millimetre each way), so it stops a
drift rather than undoing it.

For an end that stays put only a slide toward it counts. A needle the model pushes away
from an end that stays put is as likely held back (in servo scene C seed 3 the tip pressed
into the tissue and the needle stood still for 15 s while the model, which does
not know the tissue's resistance, slid it on; the tail, the needle's own, stayed
put), and the end of a needle coming out from under a film is found by the view
as soon as it is out.

The view's other end is no help: in D it is as often where the crest fades under
blood as the needle's end. Placed from it when it moved with the model, a view in
servo scene D seed 1 at 11 s put the needle 1.5 mm off (the prediction was 0.1 mm
off).

Unlike the stillness check this one stops nothing, so it may judge by the model's
best estimate. In six servo runs traced tick by tick (network localizer, at the
commit before this check: D seeds 1-4, B and C seed 1), an end stayed put so on 214
ticks; on every one the true needle slid further than the end (a median 0.9 mm,
0.52 mm or more on nine in ten), a median 0.80 of the model's slide against the
end's 0.15.

Which end a view is placed from is judged against the prediction's axis (the end
behind the predicted centre or ahead of it), so a view whose heading the localizer
turned by 180 degrees is judged with the same end's history.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from magsuture.servo.sensors import Measurement, as_partial_view

__all__ = ["StuckEndCheck"]


class StuckEndCheck:
    """Windowed comparison of the motion of a view's placing end with the model's slide.

    Parameters
    ----------
    window_s : float
        Length of the window, seconds.
    min_predicted_mm : float
        Least slide along the axis the model must predict over a stretch of the window for the check to judge.
    max_fraction : float
        The placing end must move at least this fraction of the predicted slide.
    hold_mm : float
        Views placed from an end within this of a found edge (along the axis) stay partial.
    wrong_way : bool
        Also take a view for a partial one when its end goes the other way than the model
        slides the needle (off here; the loop's SafetyConfig turns it on).
    """

    def __init__(self, window_s: float, min_predicted_mm: float, max_fraction: float, hold_mm: float, *, wrong_way: bool = False) -> None:
        self.window_s = float(window_s)
        self.min_predicted_mm = float(min_predicted_mm)
        self.max_fraction = float(max_fraction)
        self.hold_mm = float(hold_mm)
        self.wrong_way = bool(wrong_way)
        self._slid_mm = 0.0  # the model's signed slide along the axis, summed since the last reset
        # Per placing end ("behind" or "ahead" of the predicted centre): (time, the end (2,), the summed slide then).
        self._ends: dict[str, deque[tuple[float, np.ndarray, float]]] = {"behind": deque(), "ahead": deque()}
        self._edges: dict[str, np.ndarray] = {}  # a found edge per placing end: where it lies, dish mm (2,)

    def reset(self) -> None:
        """Forget every end (no prediction, or the track turned: its ends swapped)."""
        self._slid_mm = 0.0
        for history in self._ends.values():
            history.clear()
        self._edges.clear()

    def advance(self, slide_mm: float) -> None:
        """Add the model's slide along the axis since the tick before (mm, signed along the predicted heading)."""
        self._slid_mm += float(slide_mm)

    def judge(self, t_s: float, m: Measurement, predicted_center_mm: np.ndarray, predicted_theta: float) -> tuple[Measurement, str | None]:
        """``m``, or ``m`` as a partial view when the end it is placed from does not move with the needle.

        Parameters
        ----------
        t_s : float
            This tick's loop time.
        m : Measurement
            The view, placed (``basis`` ``tail`` or ``tip``) or not; only placed views with
            known visible ends are judged.
        predicted_center_mm : numpy.ndarray, shape (2,)
        predicted_theta : float
            The model's prediction for this tick.

        Returns
        -------
        measurement : Measurement
            ``m``, or, placed from an edge, the same view with its centre at the visible part's
            midpoint and ``basis`` ``guess`` (a partial view; its reason says why).
        found : str or None
            When an edge was found on this tick, what the event log should say.
        """
        if not m.ok or m.visible_mm is None or m.basis not in ("tail", "tip"):
            return m, None
        t = float(t_s)
        u = np.array([math.cos(predicted_theta), math.sin(predicted_theta)])
        visible = np.asarray(m.visible_mm, dtype=float)
        end = visible[0] if m.basis == "tail" else visible[1]
        key = "ahead" if float((end - np.asarray(predicted_center_mm, dtype=float)) @ u) > 0 else "behind"
        history = self._ends[key]
        if history and t - history[-1][0] > self.window_s:
            history.clear()  # no view from this end for a whole window: start afresh
            self._edges.pop(key, None)
        history.append((t, end, self._slid_mm))
        while t - history[0][0] > self.window_s + 1e-6:
            history.popleft()
        edge = self._edges.get(key)
        if edge is not None:
            if abs(float((end - edge) @ u)) <= self.hold_mm:
                return as_partial_view(m, f"its {m.basis} lies at the edge found to stay put while the needle slid"), None
            del self._edges[key]  # the end is elsewhere now: the needle's own again
        toward = 1.0 if key == "ahead" else -1.0  # the sense of a slide that takes the needle toward (under) this end
        for t0, end0, slid0 in list(history)[:-1]:
            # Every stretch of the window that ends now: an edge is found as soon as the model slid the needle
            # far enough since the end stopped, not only once the whole window lies after that.
            slid = self._slid_mm - slid0
            predicted = toward * slid
            along = float((end - end0) @ u)
            moved = abs(along)
            if predicted >= self.min_predicted_mm and moved < self.max_fraction * predicted:
                break
            if self.wrong_way and abs(slid) >= self.min_predicted_mm and along * slid < 0 and moved >= max(self.min_predicted_mm, 0.5 * abs(slid)):
                why = (f"the {m.basis} views are placed from went {moved:.2f} mm the other way in {t - t0:.1f} s while the model slid "
                       f"the needle {abs(slid):.2f} mm: not the needle's end, the view's place along the axis the model's")
                return as_partial_view(m, why), why
        else:
            return m, None
        self._edges[key] = end
        why = (f"the {m.basis} views are placed from stays put ({moved:.2f} mm in {t - t0:.1f} s) while the model slid the needle "
               f"{predicted:.2f} mm: taken for an edge over the needle, the view's place along the axis the model's")
        return as_partial_view(m, why), why
