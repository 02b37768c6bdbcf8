"""Stereo calibration from board corners (the stage after the rig, before rectification).

- :mod:`.stage`: :func:`calibrate_stereo`, the entry point, and its result
  :class:`StereoCalibration`;
- :mod:`.solve`: mono + stereo + joint solve, outlier views and corners, the distortion model;
- :mod:`.quality`: per-view figures, epipolar and square-size checks, coverage, parameter
  standard deviations, the verdict.

Everything public is re-exported here (``from stereoloc.calibration import calibrate_stereo``).
"""
from __future__ import annotations

from .quality import (COVERAGE_SPAN_LIMITS, EPIPOLAR_LIMITS_PX, FOCAL_STD_LIMITS, HEATMAP_CELLS_X,
                      RMS_LIMITS_PX, SPREAD_TARGETS, SQUARE_SIZE_LIMITS, Coverage, StereoChecks, ViewError,
                      stereo_checks)
from .solve import (CORNER_OUTLIER_MAX_FRACTION, CORNER_OUTLIER_MIN_PX, CORNER_OUTLIER_SIGMA, CRITERIA,
                    DISTORTION_CHOICES, DISTORTION_FLAGS, MAX_REJECTION_ROUNDS, MIN_PAIRS,
                    MIN_VIEWS_MODEL_SELECTION, MODEL_SELECTION_FOLDS, MODEL_SELECTION_MIN_GAIN_PX,
                    MODEL_SELECTION_TOL, MONOTONIC_MARGIN, OUTLIER_FLOOR_PX, OUTLIER_MAD_K,
                    OUTLIER_MIN_EXCESS_PX, PRESCREEN_MAD_K, PRESCREEN_RATIO, RECOMMENDED_PAIRS, Solution,
                    robust_threshold, select_distortion_model, solve)
from .stage import StereoCalibration, calibrate_stereo

__all__ = [
    "DISTORTION_CHOICES",
    "MIN_PAIRS",
    "RECOMMENDED_PAIRS",
    "ViewError",
    "Coverage",
    "StereoCalibration",
    "calibrate_stereo",
    "select_distortion_model",
    "robust_threshold",
]
