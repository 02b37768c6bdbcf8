"""The disparity stage: SGBM (:mod:`.sgbm`) and the trunk-patch matcher (:mod:`.trunk_match`).

All disparities are in pixels of the RECTIFIED images, ``d = u_left - u_right``, with depth
``Z = f B / (d + doffs)`` (see :class:`stereoloc.rectification.Rectification`). Invalid is NaN.

- :mod:`.sgbm`: :func:`sgbm_preset`, :func:`compute_disparity` (whole frame or ROIs),
  :func:`disparity_window`, :func:`band_disparity` (a trunk's disparity read from an SGBM map),
  :func:`point_cloud`.
- :mod:`.trunk_match`: :func:`match_trunk`, the direct matcher of one trunk's band (no SGBM),
  returning a frozen :class:`TrunkMatch`.
"""
from .sgbm import (SGBM_MODES, SgbmPreset, band_disparity, compute_disparity, disparity_window,
                   point_cloud, sgbm_preset, to_gray)
from .trunk_match import REASONS, TrunkMatch, match_trunk

__all__ = ["SgbmPreset", "sgbm_preset", "compute_disparity", "disparity_window", "to_gray",
           "SGBM_MODES", "band_disparity", "point_cloud", "TrunkMatch", "match_trunk", "REASONS"]
