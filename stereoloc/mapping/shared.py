"""The error a tree's observations share, in the fused tree's covariance.

Part of every observation's error belongs to the trunk, not to the pair: the front surface's
depth behind the band the disparity is measured on, and where the silhouette's edges lie on the
bark, are the same from every pair (``shared_range_m``, ``shared_tangent_m`` of
:class:`~stereoloc.tracking.observations.PairObservations`). Fusing a tree's observations
averages the pairs' own noise but not that part, so the graph's factors carry only the pairs'
noise (:func:`stereoloc.mapping.graph.build_graph`) and the shared part is added once to each
tree's marginal here.

A tree's fused position is (to first order) the information-weighted mean of its observations
in M, ``p = A⁻¹ Σ_k W_k y_k`` with ``A = Σ_k W_k``. An error ``b`` common to all of them, seen
by observation ``k`` as ``s_k e_k b`` (``e_k`` the ray's or the across direction in M, ``s_k``
that observation's shared σ, ``b ~ N(0, 1)``), moves ``p`` by ``g b`` with ``g = A⁻¹ Σ_k W_k e_k
s_k``: its covariance gains ``g gᵀ`` for the along-ray part and likewise for the across part.
The poses are left as they are: each sees several trees, whose shared errors are independent.
"""
from __future__ import annotations

import numpy as np

from ..tracking.motion import rotation
from .graph import own_sigmas
from .solve import MapEstimate

__all__ = ["shared_tree_covariance", "with_shared_errors"]


def shared_tree_covariance(pairs, tree_of, headings_rad, n_trees: int) -> np.ndarray:
    """Per tree, the covariance (m²) its observations' shared error adds to the fused position.

    Parameters
    ----------
    pairs : sequence of PairObservations or None
    tree_of : sequence of (K_i,) int, per pair the tree of each observation (-1: none)
    headings_rad : (N,) float, each pair's heading in M (NaN for a pair without a pose)
    n_trees : int

    Returns
    -------
    (n_trees, 2, 2) float; zeros for a tree without observations or without shared σ.
    """
    A = np.zeros((n_trees, 2, 2))
    G = np.zeros((n_trees, 2, 2))               # columns: along-ray and across parts of A g
    for obs, ids, h in zip(pairs, tree_of, headings_rad):
        if obs is None or not len(obs) or obs.shared_range_m is None or not np.isfinite(h):
            continue
        keep = np.asarray(ids) >= 0
        if not keep.any():
            continue
        j = np.asarray(ids)[keep]
        R = rotation(float(h))
        b = obs.bearing_rad[keep]
        e_r = np.stack([np.sin(b), np.cos(b)], 1) @ R.T
        e_t = np.stack([np.cos(b), -np.sin(b)], 1) @ R.T
        own_r, own_t = own_sigmas(obs)
        own_r2, own_t2 = own_r[keep] ** 2, own_t[keep] ** 2
        # information of the pair's own noise, the graph factors' (the ray model in M)
        W = (e_r[:, :, None] * e_r[:, None] / own_r2[:, None, None]
             + e_t[:, :, None] * e_t[:, None] / own_t2[:, None, None])
        np.add.at(A, j, W)
        np.add.at(G, j, np.stack([W @ e_r[..., None] * obs.shared_range_m[keep, None, None],
                                  W @ e_t[..., None] * obs.shared_tangent_m[keep, None, None]], 2)[..., 0])
    out = np.zeros((n_trees, 2, 2))
    seen = np.linalg.det(A) > 0
    g = np.linalg.solve(A[seen], G[seen])          # (T, 2, 2): columns g_r, g_t
    out[seen] = g @ np.swapaxes(g, 1, 2)
    return out


def with_shared_errors(est: MapEstimate, pairs, tree_of) -> MapEstimate:
    """``est`` with each tree's shared observation error in its covariance (see the module)."""
    add = shared_tree_covariance(pairs, tree_of, est.poses[:, 2], len(est.tree_xz))
    return MapEstimate(est.poses, est.pose_cov, est.tree_xz, est.tree_cov + add)
