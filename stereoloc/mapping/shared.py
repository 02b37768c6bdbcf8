"""The error a tree's observations share, in the fused tree's covariance.

Part of an observation's error can belong to the trunk, not to the pair: the same from every
pair it is seen from, so fusing the tree's observations averages the pairs' own noise but not
that part. The graph's factors carry only the pairs' own noise
(:func:`stereoloc.mapping.graph.build_graph`) and the shared part is added once to each tree's
marginal here. It has two sources: a constant part of every trunk (``shared_range_m``,
``shared_tangent_m`` of :class:`~stereoloc.tracking.observations.PairObservations`; 0 by default,
see there) and what a tree's own observations show. An occluder beside the trunk (a stake,
weeds) biases the disparity and the edges; where that bias changes as the view moves, those
observations scatter beyond their own noise (:func:`excess_scatter`), and the mean of that bias
over the pairs does not average away. Measured on the tuning drives: at 1280x720 the trees with
a stake beside them shared 0.21 of the radius along the ray (0.05 for the others) and their
observations' Q/dof had a median of 2.3 (0.6 for the others). Where the bias is about the same
in every view (a stake standing in front of part of the band from every pair), the scatter does
not show it, but each band does: its fit, which weights pixels by their gradient energy, follows
the occluder's strong silhouette edges, while most of its columns see the trunk behind
(``TrunkFix.band_offset_m``). A tree whose observations' band offsets agree in sign beyond their
scatter shares that offset (:func:`band_offset_bias`).

A tree's fused position is (to first order) the information-weighted mean of its observations
in M, ``p = A⁻¹ Σ_k W_k y_k`` with ``A = Σ_k W_k``. An error ``b`` common to all of them, seen
by observation ``k`` as ``s_k e_k b`` (``e_k`` the ray's or the across direction in M, ``s_k``
that observation's shared σ, ``b ~ N(0, 1)``), moves ``p`` by ``g b`` with ``g = A⁻¹ Σ_k W_k e_k
s_k``: its covariance gains ``g gᵀ`` for the along-ray part and likewise for the across part.
The poses are left as they are: each sees several trees, whose shared errors are independent.
"""
from __future__ import annotations

import numpy as np

from ..tracking.motion import local_from_map, rotation
from .graph import own_sigmas
from .solve import MapEstimate

__all__ = ["excess_scatter", "band_offset_bias", "shared_tree_covariance", "with_shared_errors"]


def shared_tree_covariance(pairs, tree_of, headings_rad, n_trees: int, tree_extra=None) -> np.ndarray:
    """Per tree, the covariance (m²) its observations' shared error adds to the fused position.

    Parameters
    ----------
    pairs : sequence of PairObservations or None
    tree_of : sequence of (K_i,) int, per pair the tree of each observation (-1: none)
    headings_rad : (N,) float, each pair's heading in M (NaN for a pair without a pose)
    n_trees : int
    tree_extra : (n_trees, 2) float, optional
        Per tree a further shared σ (m) along and across the rays of all its observations (in
        quadrature with theirs): :func:`excess_scatter`.

    Returns
    -------
    (n_trees, 2, 2) float; zeros for a tree without observations or without shared σ.
    """
    A = np.zeros((n_trees, 2, 2))
    G = np.zeros((n_trees, 2, 2))               # columns: along-ray and across parts of A g
    for obs, ids, h in zip(pairs, tree_of, headings_rad):
        if obs is None or not len(obs) or not np.isfinite(h):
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
        sh_r, sh_t = ((obs.shared_range_m[keep], obs.shared_tangent_m[keep]) if obs.shared_range_m is not None
                      else (np.zeros(len(j)), np.zeros(len(j))))
        if tree_extra is not None:
            sh_r, sh_t = np.hypot(sh_r, tree_extra[j, 0]), np.hypot(sh_t, tree_extra[j, 1])
        np.add.at(A, j, W)
        np.add.at(G, j, np.stack([W @ e_r[..., None] * sh_r[:, None, None],
                                  W @ e_t[..., None] * sh_t[:, None, None]], 2)[..., 0])
    out = np.zeros((n_trees, 2, 2))
    seen = np.linalg.det(A) > 0
    g = np.linalg.solve(A[seen], G[seen])          # (T, 2, 2): columns g_r, g_t
    out[seen] = g @ np.swapaxes(g, 1, 2)
    return out


def excess_scatter(pairs, tree_of, est: MapEstimate, *, gate_p: float = 0.0) -> np.ndarray:
    """Per tree, the σ (m) along and across the rays of the scatter of its observations about
    the fused tree beyond their own noise: the DerSimonian-Laird random-effects estimate
    ``τ² = max(0, Q - (n - 1)) / (S1 - S2 / S1)`` with ``Q = Σ w_k res_k²``, ``w_k`` = 1 / own σ²,
    ``S1 = Σ w_k``, ``S2 = Σ w_k²``, per direction; 0 for a tree seen fewer than 3 times, and
    where ``Q`` is below the ``gate_p`` quantile of χ² with ``n - 1`` degrees of freedom (the
    truncation at 0 alone gives a tree without any excess a positive τ² half the time).

    An error that belongs to the trunk and to where it is seen from (a stake or weeds beside it,
    biasing the disparity or the edges as the view changes) scatters the observations more than
    their own noise, and its mean over the pairs does not average away: it is taken as shared
    with this σ.

    Returns
    -------
    (n_trees, 2) float
    """
    n = len(est.tree_xz)
    acc = np.zeros((n, 2, 4))                  # per direction: n, Σw, Σw², Σw res²
    for obs, ids, pose in zip(pairs, tree_of, est.poses):
        if obs is None or not len(obs) or not np.all(np.isfinite(pose)):
            continue
        ids = np.asarray(ids)
        keep = (ids >= 0) & np.all(np.isfinite(est.tree_xz[np.clip(ids, 0, None)]), axis=1)
        if not keep.any():
            continue
        j = ids[keep]
        res = obs.xz_m[keep] - local_from_map(pose, est.tree_xz[j])
        b = obs.bearing_rad[keep]
        along = res[:, 0] * np.sin(b) + res[:, 1] * np.cos(b)
        across = res[:, 0] * np.cos(b) - res[:, 1] * np.sin(b)
        own_r, own_t = own_sigmas(obs)
        for d, (r_k, s_k) in enumerate(((along, own_r[keep]), (across, own_t[keep]))):
            w = 1.0 / s_k ** 2
            np.add.at(acc[:, d], j, np.stack([np.ones_like(w), w, w * w, w * r_k * r_k], 1))
    cnt, s1, s2, q = np.moveaxis(acc, 2, 0)
    from scipy.stats import chi2

    with np.errstate(invalid="ignore", divide="ignore"):
        tau2 = np.maximum(q - (cnt - 1.0), 0.0) / (s1 - s2 / s1)
        gate = chi2.ppf(gate_p, np.maximum(cnt - 1.0, 1.0)) if gate_p > 0 else 0.0
    return np.sqrt(np.where((cnt >= 3) & np.isfinite(tau2) & (q > gate), tau2, 0.0))


def band_offset_bias(pairs, tree_of, n_trees: int, *, gate_p: float = 0.95) -> np.ndarray:
    """Per tree, the σ (m) along its rays of a range bias its bands show in every view: the
    mean of its observations' band offsets (``band_offset_m``: how much farther the contact is
    at the disparity most of the band's columns see than at the band's fit), weighted by
    1 / own σ², when it differs from 0 beyond the two-sided ``gate_p`` quantile of Student's t
    with ``n - 1`` degrees of freedom (its standard error from the offsets' own weighted scatter
    about the mean); 0 for a tree with fewer than 3 measured offsets or below the gate.

    One band's offset is mostly noise (the median of a few columns against a fit over all of
    them); a trunk that an occluder stands in front of from every view gives offsets of one sign
    in all its pairs. The fit may lie anywhere between the two, so the mean offset, with its
    standard error in quadrature (``sqrt(mean² + se²)``), is taken as the σ of an error all the
    tree's observations share.

    Returns
    -------
    (n_trees,) float
    """
    acc = np.zeros((n_trees, 4))                  # n, Σw, Σw o, Σw o²
    for obs, ids in zip(pairs, tree_of):
        if obs is None or not len(obs) or obs.band_offset_m is None:
            continue
        ids = np.asarray(ids)
        o = obs.band_offset_m
        keep = (ids >= 0) & np.isfinite(o)
        if not keep.any():
            continue
        w = 1.0 / own_sigmas(obs)[0][keep] ** 2
        ok = o[keep]
        np.add.at(acc, ids[keep], np.stack([np.ones_like(w), w, w * ok, w * ok * ok], 1))
    from scipy.stats import t as student_t

    cnt, s1, s1o, s1o2 = acc.T
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1o / s1
        se2 = np.maximum(s1o2 / s1 - mean ** 2, 0.0) * cnt / np.maximum(cnt - 1.0, 1.0) / cnt
        t = np.abs(mean) / np.sqrt(se2)
        crit = student_t.ppf(0.5 + gate_p / 2.0, np.maximum(cnt - 1.0, 1.0))
    return np.where((cnt >= 3) & np.isfinite(mean) & (t > crit), np.sqrt(mean ** 2 + se2), 0.0)


def with_shared_errors(est: MapEstimate, pairs, tree_of, *, scatter_gate: float | None = 0.95,
                       band_gate: float | None = 0.95) -> MapEstimate:
    """``est`` with each tree's shared observation error in its covariance (see the module);
    with ``scatter_gate`` (not None) also its excess scatter (:func:`excess_scatter`, that gate),
    with ``band_gate`` (not None) the bias its bands show (:func:`band_offset_bias`, that gate).
    Along the rays the larger of the two is taken: both estimate the σ of one shared error (the
    scatter from how much the bias varies, which the module takes as its size; the bands from
    its mean), so adding them would count a stake twice."""
    n = len(est.tree_xz)
    extra = excess_scatter(pairs, tree_of, est, gate_p=scatter_gate) if scatter_gate is not None else None
    if band_gate is not None:
        band = band_offset_bias(pairs, tree_of, n, gate_p=band_gate)
        extra = np.zeros((n, 2)) if extra is None else extra.copy()
        extra[:, 0] = np.maximum(extra[:, 0], band)
    add = shared_tree_covariance(pairs, tree_of, est.poses[:, 2], n, extra)
    return MapEstimate(est.poses, est.pose_cov, est.tree_xz, est.tree_cov + add)
