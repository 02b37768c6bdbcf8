"""Tracking trunks across the pairs of a drive: observations with covariances, the rig's 2D
motion between pairs from the trunks themselves (RANSAC + weighted Procrustes), and the
association of each observation to a map tree (Mahalanobis gate + Hungarian assignment).

The map frame M is the ground frame G of the drive's first pair; a pose ``(x_m, z_m,
heading_rad)`` maps a point of its pair's G into M (see :mod:`stereoloc.tracking.motion`).
"""
from .association import associate, mahalanobis2
from .motion import (compose, estimate_motion, map_from_local, local_from_map, relative, rotation,
                     weighted_rigid_fit, MotionEstimate)
from .observations import PairObservations, observations_from_fixes
from .tracker import TrackOptions, Tracks, track

__all__ = ["PairObservations", "observations_from_fixes", "associate", "mahalanobis2", "compose",
           "relative", "rotation", "map_from_local", "local_from_map", "weighted_rigid_fit",
           "estimate_motion", "MotionEstimate", "TrackOptions", "Tracks", "track"]
