"""The orchard map: a GTSAM factor graph over the pairs' poses and the trees, solved with
iSAM2, the fused tree map with covariances, the rows and the inventory."""
from .graph import LOCATE_SCALE_SIGMA, GraphOptions, MapProblem, build_graph, range_scale_sigma
from .rows import RowsResult, fit_rows, inventory, row_name
from .shared import band_offset_bias, excess_scatter, shared_tree_covariance, with_shared_errors
from .solve import MapEstimate, Solution, read_estimate, solve, with_scale_uncertainty
from .trees import MapOptions, MapPose, MapTree, TreeMap, build_map, fuse_diameters, merge_duplicates

__all__ = ["LOCATE_SCALE_SIGMA", "GraphOptions", "MapProblem", "build_graph", "range_scale_sigma", "Solution", "MapEstimate", "solve", "read_estimate",
           "with_scale_uncertainty", "excess_scatter", "band_offset_bias", "shared_tree_covariance", "with_shared_errors",
           "MapOptions", "MapTree", "MapPose", "TreeMap", "build_map", "fuse_diameters", "merge_duplicates",
           "RowsResult", "fit_rows", "inventory", "row_name"]
