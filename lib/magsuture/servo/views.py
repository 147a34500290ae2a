"""One tick's view of the needle, judged along its axis before the supervisor sees it.

A localizer's view is a segment on the needle's axis. Whether its ends are the needle's
ends decides where the needle's centre is: an end at the tissue is where the tissue hides
the rest; a view longer than the needle has something in line beyond one end; a shorter
one with an end where the prior puts that end is placed from that end; an end that stays
put (or goes the wrong way) while the model slides the needle is the edge of a film over
it. What is left unplaced is a *partial view*: its axis and heading are measured, its place
along the axis is the prior's, for a bounded carry (``docs/servo.md``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from magsuture.servo.acquire import StartAcquisition
from magsuture.servo.endmotion import StuckEndCheck
from magsuture.servo.safety import SafetyConfig
from magsuture.servo.sensors import (Measurement, contain_in_needle, distrust_occluded_end, is_partial_view, missing,
                                     place_from_agreeing_end, place_long_view)
from magsuture.servo.track import Prediction, Track

__all__ = ["JudgedView", "judge_view"]


class JudgedView(NamedTuple):
    """The view after judgement.

    Attributes
    ----------
    measurement : Measurement
        Placed along its axis, or missing with the reason.
    partial : bool
        The view saw only part of the needle without knowing which part.
    end_held : str or None
        The stuck-end check's note when it found an end held by a film (an ``end_held`` event).
    """

    measurement: Measurement
    partial: bool
    end_held: str | None

    @property
    def fixes_place(self) -> bool:
        """The view places the needle along its axis on its own (it ends a partial-view carry once trusted)."""
        return self.measurement.ok and not self.partial


def judge_view(
    measurement: Measurement,
    t_s: float,
    *,
    safety: SafetyConfig,
    needle_mm: float,
    occluders: list[np.ndarray],
    acquirer: StartAcquisition | None,
    prediction: Prediction | None,
    stuck_ends: StuckEndCheck | None,
    track: Track,
) -> JudgedView:
    """Place this tick's view along its axis from the prior (the start or hold pose, else the prediction).

    Parameters
    ----------
    measurement : Measurement
        In the track's sense.
    t_s : float
    safety : SafetyConfig
    needle_mm : float
        The needle's length.
    occluders : list of numpy.ndarray (P, 2)
        Where the needle may be hidden (the tissue), dish mm.
    acquirer : StartAcquisition or None
        While acquiring (at the start or in a hold): where the needle lies with the coils off.
    prediction : Prediction or None
        The model's pose while tracking.
    stuck_ends : StuckEndCheck or None
    track : Track
        Its ``blind_mm`` grows by the model's slide while partial views are carried.
    """
    predicted = None if prediction is None else prediction.pose
    slack = safety.partial_view_slack_mm
    prior = acquirer.start_center_mm if acquirer is not None else (None if predicted is None else predicted[0])
    if occluders and safety.occluder_tolerance_mm is not None and slack is not None:
        # An unconfirmed end further off the prediction than a jump may go fixes nothing (a mask
        # that stopped short of a hidden tail): a partial view, not a jump that may start a re-seed.
        demoted = distrust_occluded_end(measurement, occluders, needle_mm, tolerance_mm=safety.occluder_tolerance_mm,
                                        prior_center_mm=prior, max_unconfirmed_off_mm=safety.max_jump_mm)
        if demoted is not measurement:
            # Hidden at the tissue: more than a mask's shortfall missing, the place along the axis is unknown.
            measurement, slack = demoted, min(slack, safety.occluder_tolerance_mm)
    if slack is not None and prior is not None:
        # Longer than the needle: something in line with one end; the end where the prior puts one is the needle's.
        measurement = place_long_view(measurement, prior, needle_mm)
        if safety.end_match_mm is not None:
            # Shorter: an end where the prior puts one is that end (the tail of a needle whose tip fades).
            measurement = place_from_agreeing_end(measurement, prior, needle_mm, slack_mm=slack, tolerance_mm=safety.end_match_mm)
    end_held = None
    if stuck_ends is not None:
        if predicted is None or acquirer is not None:
            stuck_ends.reset()
        else:
            stuck_ends.advance(prediction.slide_mm)
            judged, end_held = stuck_ends.judge(t_s, measurement, predicted[0], float(predicted[1]))
            if judged is not measurement:
                # The view's end is an edge over the needle: only the visible part is known to be needle.
                measurement, slack = judged, (None if slack is None else 0.0)
    partial = slack is not None and is_partial_view(measurement, needle_mm, slack_mm=slack)
    if partial:
        measurement = _place_partial(measurement, slack, safety, needle_mm, acquirer, prediction, track)
    return JudgedView(measurement, partial, end_held)


def _place_partial(measurement: Measurement, slack: float, safety: SafetyConfig, needle_mm: float,
                   acquirer: StartAcquisition | None, prediction: Prediction | None, track: Track) -> Measurement:
    """A partial view placed along its axis from the prior, or missing where no prior may place it."""
    if acquirer is not None and acquirer.recovering is not None:
        # In a hold the prior is the estimate the loop lost the needle with: a view placed from it
        # would find the needle again where the estimate already was (held-out D seed 6 at 26 s).
        return missing("only part of the needle seen: in a hold its place along the axis is unknown")
    if acquirer is not None:
        # At the start the prior is where the needle physically lies (coils off, placed there).
        return contain_in_needle(measurement, acquirer.start_center_mm, needle_mm, slack_mm=slack)
    if prediction is None:
        return missing("only part of the needle seen, and no prediction to place it from")
    # While tracking the prior is the model's prediction, and a view placed from it cannot
    # contradict it along the axis: the model may carry it only max_carry_mm.
    track.blind_mm += abs(prediction.slide_mm)
    carry = safety.carry_limit_mm
    if carry is None or track.blind_mm <= carry:
        return contain_in_needle(measurement, prediction.pose[0], needle_mm, slack_mm=slack)
    return missing(f"only part of the needle seen while the model moved it {track.blind_mm:.2f} mm "
                   f"along its axis (limit {carry:g} mm): its place along the axis is unknown")
