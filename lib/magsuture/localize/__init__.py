"""Needle localization, the classical half (paper Sec. III-B to III-D): numpy, OpenCV, scikit-learn.

* :mod:`~magsuture.localize.preprocess`: crop, circle mask, resize, normalise; network <-> frame pixels.
* :mod:`~magsuture.localize.debias`: the bias map of persistent false positives.
* :mod:`~magsuture.localize.clusters`: DBSCAN of mask pixels, clusters below ``N_min`` dropped.
* :mod:`~magsuture.localize.ransac`: a vectorised RANSAC line fit.
* :mod:`~magsuture.localize.needle_points`: Algorithm 1 and the visible ends.
* :mod:`~magsuture.localize.correction`: heading from the class bits, centre from the visible end.
* :mod:`~magsuture.localize.tracking`: flip correction and a Kalman filter over frames.
* :mod:`~magsuture.localize.expectation`: a prior pose (a closed loop's prediction) that limits the search.
* :mod:`~magsuture.localize.config`: :class:`LocalizerConfig`, every parameter with the paper's defaults.
* :mod:`~magsuture.localize.result`: :class:`Status`, :class:`PoseEstimate`, :class:`LocalizationResult`.
* :mod:`~magsuture.localize.pipeline`: :class:`Localizer` and :func:`localize_mask`.

The network itself is any ``runner`` callable (see :mod:`magsuture.nn.export`); nothing
here imports torch.
"""

from __future__ import annotations

from magsuture.localize.clusters import Clusters, cluster_mask, cluster_points, n_min_from_width
from magsuture.localize.correction import CenterBasis, CorrectedPose, correct_pose
from magsuture.localize.debias import BiasMap
from magsuture.localize.expectation import Expectation, expectation_region
from magsuture.localize.needle_points import NeedlePoints, extreme_points_along, grow_needle_points
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.pipeline import Localizer, MaskAnalysis, Runner, analyse_mask, localize_mask
from magsuture.localize.preprocess import IMAGENET_MEAN, IMAGENET_STD, NetGeometry, PreprocessedFrame, Preprocessor
from magsuture.localize.ransac import LineFit, fit_line_lsq, fit_line_ransac
from magsuture.localize.result import STAGE_NAMES, LocalizationResult, PoseEstimate, Status, TrackStatus, status_names
from magsuture.localize.tracking import PoseKalman, Tracker, TrackerConfig, TrackOutput

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "NetGeometry",
    "PreprocessedFrame",
    "Preprocessor",
    "BiasMap",
    "Expectation",
    "expectation_region",
    "Clusters",
    "cluster_mask",
    "cluster_points",
    "n_min_from_width",
    "LineFit",
    "fit_line_ransac",
    "fit_line_lsq",
    "NeedlePoints",
    "grow_needle_points",
    "extreme_points_along",
    "CenterBasis",
    "CorrectedPose",
    "correct_pose",
    "TrackerConfig",
    "PoseKalman",
    "TrackOutput",
    "Tracker",
    "Status",
    "TrackStatus",
    "STAGE_NAMES",
    "status_names",
    "PoseEstimate",
    "LocalizationResult",
    "LocalizerConfig",
    "MaskAnalysis",
    "Runner",
    "analyse_mask",
    "localize_mask",
    "Localizer",
]
