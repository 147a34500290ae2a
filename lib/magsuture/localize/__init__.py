"""Needle localization, the classical half (paper Sec. III-B to III-D): numpy, OpenCV, scikit-learn.

The paper's chain, :mod:`magsuture.localize.paper`: pre-processing, the bias map, DBSCAN,
RANSAC, Algorithm 1, error correction and tracking across frames.

The steps msx adds beyond it, :mod:`magsuture.localize.rescue`: following the needle past
the mask in the full-resolution frame, checking the visible ends, searching for the bar near
an expected pose, and reading the tip from the ends' shape (EndNet).

Around them:

* :mod:`~magsuture.localize.pipeline`: :class:`Localizer` and :func:`analyse_mask`, the chain run frame after frame.
* :mod:`~magsuture.localize.config`: :class:`LocalizerConfig`, every parameter with the paper's defaults.
* :mod:`~magsuture.localize.result`: :class:`Status`, :class:`PoseEstimate`, :class:`LocalizationResult`.
* :mod:`~magsuture.localize.expectation`: a prior pose (a closed loop's prediction) that limits the search.
* :mod:`~magsuture.localize.runtime`: :func:`~magsuture.localize.runtime.open_localizer`, a model opened for it.
* :mod:`~magsuture.localize.offline`: a whole video into ``poses.h5``; :mod:`~magsuture.localize.overlay`: drawing it.

The network itself is any ``runner`` callable (see :mod:`magsuture.nn.export`); nothing
here imports torch.
"""

from __future__ import annotations

from magsuture.localize.paper.clusters import Clusters, cluster_mask, cluster_points, n_min_from_width
from magsuture.localize.paper.correction import CenterBasis, CorrectedPose, correct_pose
from magsuture.localize.paper.debias import BiasMap
from magsuture.localize.expectation import Expectation, expectation_region
from magsuture.localize.paper.needle_points import NeedlePoints, extreme_points_along, grow_needle_points
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.pipeline import Localizer, MaskAnalysis, Runner, analyse_mask, localize_mask
from magsuture.localize.paper.preprocess import IMAGENET_MEAN, IMAGENET_STD, NetGeometry, PreprocessedFrame, Preprocessor
from magsuture.localize.paper.ransac import LineFit, fit_line_lsq, fit_line_ransac
from magsuture.localize.result import STAGE_NAMES, LocalizationResult, PoseEstimate, Status, TrackStatus, status_names
from magsuture.localize.paper.tracking import PoseKalman, Tracker, TrackerConfig, TrackOutput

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
