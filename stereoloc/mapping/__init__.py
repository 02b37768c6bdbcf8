"""The orchard map: a GTSAM factor graph over the pairs' poses and the trees, solved with
iSAM2, the fused tree map with covariances, the rows and the inventory."""
from .graph import GraphOptions, MapProblem, build_graph
from .rows import RowsResult, fit_rows, inventory, row_name
from .solve import MapEstimate, Solution, read_estimate, solve, with_scale_uncertainty
from .trees import MapOptions, MapPose, MapTree, TreeMap, build_map, fuse_diameters, merge_duplicates

__all__ = ["GraphOptions", "MapProblem", "build_graph", "Solution", "MapEstimate", "solve", "read_estimate",
           "with_scale_uncertainty",
           "MapOptions", "MapTree", "MapPose", "TreeMap", "build_map", "fuse_diameters", "merge_duplicates",
           "RowsResult", "fit_rows", "inventory", "row_name"]
