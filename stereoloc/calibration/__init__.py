"""Stereo calibration from board corners (the stage after the rig, before rectification).

- :mod:`.stage`: :func:`calibrate_stereo`, the entry point, and its result
  :class:`StereoCalibration`;
- :mod:`.solve`: mono + stereo + joint solve, outlier views and corners, the distortion model;
- :mod:`.refinement`: which corner refinement a data set uses (held-out error on its views);
- :mod:`.quality`: per-view figures, epipolar and square-size checks, coverage, the solver's
  standard deviations, the verdict;
- :mod:`.uncertainty`: the jackknife over views that makes the standard deviations honest, and
  the depth error they cause.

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
from .refinement import REFINEMENT_CHOICES, apply_refinement, select_refinement
from .stage import DEPTH_TARGET_PCT, StereoCalibration, calibrate_stereo
from .uncertainty import DEPTH_CHECK_M, JACKKNIFE_GROUPS, combine_std, depth_std_pct, jackknife_std

__all__ = [
    "DISTORTION_CHOICES",
    "MIN_PAIRS",
    "RECOMMENDED_PAIRS",
    "ViewError",
    "Coverage",
    "StereoCalibration",
    "calibrate_stereo",
    "select_distortion_model",
    "select_refinement",
    "robust_threshold",
    "REFINEMENT_CHOICES",
]
