"""The paper's reported numbers (Sec. VI), to set beside ours in tables and plots.

Values are as printed in the text; where the paper gives a bound ("below 2
degrees"), an approximate value ("approximately 3%") or a range ("between 53%
and 64%"), the :class:`PaperValue` says so. Rates are fractions, not percent.
The paper's text swaps the letters of categories B and C in its no-detection
sentence; the values here follow the categories' definitions (B heavy blood,
C tissue), as docs/design.md does.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperValue", "PAPER", "paper_value"]


@dataclass(frozen=True)
class PaperValue:
    """One number of the paper.

    Parameters
    ----------
    value : float
        The value, the bound or the low end of a range.
    relation : str
        ``'='`` as printed, ``'~'`` approximately, ``'<'`` an upper bound,
        ``'range'`` from ``value`` to ``high``.
    high : float or None
        High end of a range.
    """

    value: float
    relation: str = "="
    high: float | None = None

    def text(self, scale: float = 1.0, digits: int = 2) -> str:
        """A short rendering, e.g. ``'0.73'``, ``'~3.0'``, ``'<2.00'``, ``'53-64'``."""
        v = f"{self.value * scale:.{digits}f}"
        if self.relation == "range" and self.high is not None:
            return f"{v}-{self.high * scale:.{digits}f}"
        return {"=": "", "~": "~", "<": "<"}.get(self.relation, "") + v


def _cats(values: dict[str, float], relation: str = "=") -> dict[str, PaperValue]:
    return {k: PaperValue(v, relation) for k, v in values.items()}


PAPER: dict[str, dict[str, dict[str, PaperValue]]] = {
    "localization": {
        # Fig. 7 and the conclusion: localization RMS 0.73 mm clean, 2.72 mm blood + tissue, 2.16 mm overall.
        "rms_center_mm": {"A": PaperValue(0.73), "D": PaperValue(2.72), "all": PaperValue(2.16)},
        # "negligible in the first category", 7.7% heavy blood, 18% tissue, 29% both.
        "no_detection_rate": {"A": PaperValue(0.0, "~"), "B": PaperValue(0.077), "C": PaperValue(0.18), "D": PaperValue(0.29)},
        # 0.22% once one outlier video of A is excluded, "similar to the other cases".
        "incorrect_detection_rate": _cats({"B": 0.0022, "C": 0.0022, "D": 0.0022}, "~"),
        # "significantly below 1 mm in all cases".
        "rms_across_mm": _cats({"A": 1.0, "B": 1.0, "C": 1.0, "D": 1.0}, "<"),
        # Approximately 3% (A), 6% with blood or tissue, 8% with both.
        "flip_rate": _cats({"A": 0.03, "B": 0.06, "C": 0.06, "D": 0.08}, "~"),
        # Below 2 degrees except A (0.81 deg without its outlier video).
        "rms_heading_deg": {"A": PaperValue(0.81, "~"), **_cats({"B": 2.0, "C": 2.0, "D": 2.0}, "<")},
    },
    "segmentation": {
        # "IoU varies between 53% and 64% on unseen videos" (Fig. 6; per category only in the figure).
        "iou": {"all": PaperValue(0.53, "range", 0.64)},
        # "Categories A and B show highly similar results with near 100% accuracy."
        **{
            f"{bit}_accuracy": _cats({"A": 1.0, "B": 1.0}, "~")
            for bit in ("angle_up", "angle_left", "tip_visible", "tail_visible")
        },
    },
    "control": {
        # Running-suture tip tracking RMS, Sec. VI-C.
        "tip_rms_mm": {**_cats({"A": 3.0, "B": 2.6, "C": 3.7, "D": 2.9}), "all": PaperValue(2.6, "range", 3.7)},
        # "a localization + control loop of about 50 ms on an RTX 2060" (paper, Sec. VI; docs/design.md).
        "loop_p50_ms": {"all": PaperValue(50.0, "~")},
    },
}
"""``PAPER[kind][metric][category or 'all']``."""


def paper_value(kind: str, metric: str, category: str) -> PaperValue | None:
    """The paper's value of ``metric`` for ``category`` (``'all'`` or ``''`` for overall), or None."""
    key = category if category else "all"
    return PAPER.get(kind, {}).get(metric, {}).get(key)
