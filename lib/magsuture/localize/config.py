"""The localizer's parameters: one frozen dataclass with the paper's defaults."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from magsuture.errors import ConfigError
from magsuture.formats.common import reject_unknown_keys, typed_options
from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM
from magsuture.localize.rescue.bar_search import DEFAULT_LINE_FRACTION
from magsuture.localize.paper.clusters import DEFAULT_EPS, DEFAULT_MIN_SAMPLES
from magsuture.localize.paper.debias import DEFAULT_ALPHA, DEFAULT_THRESHOLD
from magsuture.localize.paper.needle_points import DEFAULT_LENGTH_FACTOR
from magsuture.localize.paper.preprocess import DEFAULT_CROP_MARGIN
from magsuture.localize.paper.tracking import TrackerConfig

__all__ = ["LocalizerConfig"]

_TRACKER_FIELDS = {f.name for f in dataclasses.fields(TrackerConfig)}


# The tracking options are TrackerConfig's, flattened so one YAML mapping configures the localizer;
# their defaults are taken from it so they cannot drift apart.
_TRACKER_DEFAULTS = TrackerConfig()


@dataclass(frozen=True)
class LocalizerConfig:
    """Every parameter of the localizer, with the paper's defaults where it gives them.

    Pixel quantities are network-input pixels; the defaults suit the paper's
    512 x 512 input with a dish of ~85 mm filling the crop (~6 px/mm, a needle
    ~4.3 px wide and ~141 px long).

    Attributes
    ----------
    input_size : int
        Network input side (paper: 512).
    roi_px : int or None
        Region of interest: once a needle is tracked, run the network only on a
        ``roi_px`` square window of the network input centred on it (same scale,
        so the same model; a multiple of 32 that holds the needle and its motion
        between frames), back to the whole dish when the window finds nothing or
        the track is lost. None: always the whole dish (the paper).
    crop_px : int or None
        Crop side in frame pixels; None = dish diameter plus ``crop_margin``
        (paper: 1024 for a dish of radius ~512 px).
    crop_margin : float
        Margin of the default crop.
    mask_threshold : float
        Probability above which a pixel is needle (0.5).
    dbscan_eps : float
        DBSCAN radius, pixels (3).
    dbscan_min_samples : int
        DBSCAN core count, itself included (5).
    cluster_method : str
        ``"grid"`` (fast) or ``"sklearn"`` (reference); same clusters.
    n_min_factor : float
        ``N_min = n_min_factor * (needle width in px)^2`` (paper: 1).
    ransac_residual_threshold : float
        Largest inlier distance to the line, pixels (3: the needle's half width plus segmentation slack).
    ransac_max_trials : int
        Most RANSAC hypotheses (200).
    ransac_stop_probability : float
        Early-stop confidence of RANSAC (0.999).
    length_factor : float
        Algorithm 1's bound in needle lengths (paper: 1.1).
    visibility_threshold : float
        ``tip_visible``/``tail_visible`` above it mean visible (0.5).
    rotate_retry : bool
        When the network finds no needle in a frame, run it once more on the
        input turned by 90 degrees and use what it finds there (the shipped
        model misses needles lying within ~10 degrees of the image's x axis, and
        finds the same needle turned upright). One more network pass, on failed
        frames only.
    end_check : bool
        With both ends visible, look in the frame beyond each end
        (:mod:`magsuture.localize.rescue.end_check`) and, when exactly one is not a real
        end, place the centre from the other (not in the paper; chosen on the
        shipped model's held-out training videos, 573 frames: centre RMS A 0.80 ->
        0.42, B 2.07 -> 1.82, C 1.11 -> 0.95, D 1.04 -> 0.84 mm).
    end_check_continuation : float
        An end beyond which the needle's contrast goes on by more than this
        fraction is doubtful (0.4).
    end_check_saturation : float
        An end beyond which more than this fraction of the samples is saturated is doubtful (0.3).
    end_check_max_shortfall_mm : float
        Only for a needle seen at most this much shorter than its length (8 mm).
    end_trace : bool
        Before the end check, follow the needle's bar in the frame along the fitted
        line beyond each visible end (:mod:`magsuture.localize.rescue.end_trace`; not in
        the paper): the mask often stops short of an end the frame shows.
    end_trace_thread_cut : bool
        With an expectation (a closed loop's prior, which says which end is the tail),
        before the trace, move the mask's tail end in to where its axis looks like the
        needle's middle (:func:`~magsuture.localize.rescue.end_trace.cut_thread_tail`): the mask
        often goes on along the suture thread that leaves the tail in line. Not without
        one: offline, with the tail taken from the direction bits, it measured worse on
        ``make eval`` (raw centre RMS A 0.45 -> 0.55 mm, D incorrect 28 -> 36%).
    end_trace_min_contrast : float
        A traced sample is the needle's where its axis differs from the background
        by at least this fraction of the needle's own contrast (0.5) ...
    end_trace_max_mismatch : float
        ... and its axis colour is within this fraction of that contrast of the
        needle's own axis colour (0.5).
    end_trace_max_gap_mm : float
        Stretches up to this long that do not look like the needle are walked over (1 mm).
    bar_search : bool
        With an expectation (a closed loop's prior), when the network finds no needle
        near it, look for the needle's bar in the frame on lines near the expected axis
        (:mod:`magsuture.localize.rescue.bar_search`; not in the paper).
    bar_search_max_offset_mm, bar_search_max_angle_deg : float
        How far across the expected axis (3 mm, or the expectation's radius if smaller)
        and how far turned from it (8 degrees) the lines are searched.
    bar_search_min_length_mm : float
        A shorter run of bar is no needle (6 mm).
    bar_search_below_mm : float
        The frame is searched when the network's view of the needle near the expectation
        is shorter than this (12 mm, half the needle): under a film of blood the mask may
        mark only the part over a light background, and a view of under half the needle
        does not fix its place along its axis. The search's result is taken only when it
        sees more of the needle.
    bar_search_thin_line : bool
        When no bar is found, look for the needle's thin specular line, all a film of
        blood leaves to see (:func:`magsuture.localize.rescue.bar_search.search_line`).
    bar_search_min_line_mm : float
        A shorter thin line is no needle (12 mm: threads are thin lines too).
    bar_search_line_fraction : float
        A sample is on the thin line where its score (the crest against the blood beside
        it) is at least this fraction of the line's 90th percentile (0.25). Higher ends
        the line sooner where it fades: under heavy blood a faint light line may go on in
        line beyond the tail (servo scene D seed 3: a quarter of the crest's score over 2 mm),
        and at 0.25 the line runs on along it.
    debias : bool
        Use the bias map (paper: yes).
    debias_alpha : float
        Bias moving-average weight (0.05; see :mod:`magsuture.localize.paper.debias`).
    debias_threshold : float
        Pixels with a larger bias are removed (paper: 0.1).
    debias_band_widths : float
        Mask pixels within this many needle widths of the detected needle's axis
        count as the needle's (not false positives) in the bias update.
    needle_length_mm, needle_diameter_mm : float
        The needle (paper: 23.5 mm, 0.7176 mm).
    tracking : bool
        Run flip correction and, with ``kalman``, the Kalman filter.
    flip_correction ... default_dt_s
        :class:`magsuture.localize.paper.tracking.TrackerConfig`.
    """

    input_size: int = 512
    roi_px: int | None = None
    crop_px: int | None = None
    crop_margin: float = DEFAULT_CROP_MARGIN
    mask_threshold: float = 0.5
    dbscan_eps: float = DEFAULT_EPS
    dbscan_min_samples: int = DEFAULT_MIN_SAMPLES
    cluster_method: str = "grid"
    n_min_factor: float = 1.0
    ransac_residual_threshold: float = 3.0
    ransac_max_trials: int = 200
    ransac_stop_probability: float = 0.999
    length_factor: float = DEFAULT_LENGTH_FACTOR
    visibility_threshold: float = 0.5
    rotate_retry: bool = True
    end_check: bool = True
    end_check_continuation: float = 0.4
    end_check_saturation: float = 0.3
    end_check_max_shortfall_mm: float = 8.0
    end_trace: bool = True
    end_trace_thread_cut: bool = True
    end_trace_min_contrast: float = 0.5
    end_trace_max_mismatch: float = 0.5
    end_trace_max_gap_mm: float = 1.0
    bar_search: bool = True
    bar_search_max_offset_mm: float = 3.0
    bar_search_max_angle_deg: float = 8.0
    bar_search_min_length_mm: float = 6.0
    bar_search_below_mm: float = 12.0
    bar_search_thin_line: bool = True
    bar_search_min_line_mm: float = 12.0
    bar_search_line_fraction: float = DEFAULT_LINE_FRACTION
    debias: bool = True
    debias_alpha: float = DEFAULT_ALPHA
    debias_threshold: float = DEFAULT_THRESHOLD
    debias_band_widths: float = 1.0
    needle_length_mm: float = NEEDLE_LENGTH_MM
    needle_diameter_mm: float = NEEDLE_DIAMETER_MM
    tracking: bool = True
    flip_correction: bool = _TRACKER_DEFAULTS.flip_correction
    flip_threshold_deg: float = _TRACKER_DEFAULTS.flip_threshold_deg
    flip_memory_s: float = _TRACKER_DEFAULTS.flip_memory_s
    flip_max_consecutive: int = _TRACKER_DEFAULTS.flip_max_consecutive
    flip_support_cap: int = _TRACKER_DEFAULTS.flip_support_cap
    kalman: bool = _TRACKER_DEFAULTS.kalman
    position_std_mm: float = _TRACKER_DEFAULTS.position_std_mm
    theta_std_deg: float = _TRACKER_DEFAULTS.theta_std_deg
    accel_std_mm_s2: float = _TRACKER_DEFAULTS.accel_std_mm_s2
    angular_accel_std_deg_s2: float = _TRACKER_DEFAULTS.angular_accel_std_deg_s2
    gate_chi2: float = _TRACKER_DEFAULTS.gate_chi2
    max_coast_frames: int = _TRACKER_DEFAULTS.max_coast_frames
    max_rejections: int = _TRACKER_DEFAULTS.max_rejections
    guess_std_factor: float = _TRACKER_DEFAULTS.guess_std_factor
    initial_speed_std_mm_s: float = _TRACKER_DEFAULTS.initial_speed_std_mm_s
    initial_turn_rate_std_deg_s: float = _TRACKER_DEFAULTS.initial_turn_rate_std_deg_s
    default_dt_s: float = _TRACKER_DEFAULTS.default_dt_s

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> ConfigError:
            return ConfigError(f"localizer option {name}: found {getattr(self, name)!r}; expected {want}")

        if int(self.input_size) < 16:
            raise bad("input_size", "an integer of at least 16 pixels")
        if self.roi_px is not None and (int(self.roi_px) % 32 or not 32 <= int(self.roi_px) < int(self.input_size)):
            raise bad("roi_px", f"a multiple of 32 below input_size ({self.input_size}), or null")
        if self.crop_px is not None and int(self.crop_px) < 1:
            raise bad("crop_px", "a positive number of frame pixels or null")
        for name in ("mask_threshold", "visibility_threshold", "debias_threshold", "end_check_saturation"):
            if not (0.0 <= float(getattr(self, name)) < 1.0):
                raise bad(name, "a number in [0, 1)")
        for name in ("end_check_continuation", "end_check_max_shortfall_mm", "end_trace_min_contrast", "end_trace_max_mismatch"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise bad(name, "a positive number")
        for name in (
            "dbscan_eps",
            "ransac_residual_threshold",
            "length_factor",
            "needle_length_mm",
            "needle_diameter_mm",
            "n_min_factor",
            "debias_band_widths",
            "bar_search_max_offset_mm",
            "bar_search_max_angle_deg",
            "bar_search_min_length_mm",
            "bar_search_below_mm",
            "bar_search_min_line_mm",
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise bad(name, "a positive number")
        if not (0.0 < float(self.bar_search_line_fraction) < 1.0):
            raise bad("bar_search_line_fraction", "a number in (0, 1)")
        if not (0.0 < float(self.debias_alpha) <= 1.0):
            raise bad("debias_alpha", "a number in (0, 1]")
        if not (0.0 < float(self.ransac_stop_probability) < 1.0):
            raise bad("ransac_stop_probability", "a number in (0, 1)")
        if not (float(self.crop_margin) >= 0.0):
            raise bad("crop_margin", "a non-negative fraction")
        if not (math.isfinite(float(self.end_trace_max_gap_mm)) and float(self.end_trace_max_gap_mm) >= 0.0):
            raise bad("end_trace_max_gap_mm", "a non-negative number of millimetres")
        for name in ("dbscan_min_samples", "ransac_max_trials"):
            if int(getattr(self, name)) < 1:
                raise bad(name, "an integer of at least 1")
        if self.cluster_method not in ("grid", "sklearn"):
            raise bad("cluster_method", "'grid' or 'sklearn'")
        if self.cluster_method == "grid" and float(self.dbscan_eps) < math.sqrt(2.0):
            raise bad("dbscan_eps", "at least 1.415 px for cluster_method 'grid' (or use 'sklearn')")
        self.tracker_config()  # validates the tracking options

    def tracker_config(self) -> TrackerConfig:
        """The tracking options as a :class:`TrackerConfig`."""
        return TrackerConfig(**{name: getattr(self, name) for name in _TRACKER_FIELDS})

    def to_mapping(self) -> dict[str, Any]:
        """Plain ``{option: value}`` (for YAML/JSON beside an output)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], *, source: str = "localizer config") -> "LocalizerConfig":
        """Options from a mapping (e.g. a YAML file); unknown keys are refused.

        Parameters
        ----------
        mapping : mapping
            Any subset of the fields; the rest keep their defaults.
        source : str
            Named in error messages (the file).
        """
        names = tuple(f.name for f in dataclasses.fields(cls))
        reject_unknown_keys(source, mapping, names)
        values = typed_options(source, cls, mapping)
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
            raise ConfigError(f"{source}: {exc}") from None
