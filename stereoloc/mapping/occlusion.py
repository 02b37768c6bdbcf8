"""Partly hidden trunks: an observation whose box is narrower than its tree.

A box drawn around the visible part of a trunk that something hides in part (a neighbour's
trunk, a stake, weeds, the grass at its foot) is narrower than the trunk. Its bottom-midpoint is
then off the trunk's middle by up to half the missing width, and the axis, the contact pushed
back by half the box's width, is off along the ray by up to as much. Locate cannot tell from one
pair (its σ covers the box edges' pixel noise only); the map can, once the tree's observations
are associated: a trunk's width does not change from pair to pair, occlusion only takes from it.
Measured on the tuning drives (exact boxes, 640x360 and 1280x720): observations whose width is
more than its σ below the tree's had across-ray err/σ 1.6-5.8 against 0.5-0.7 for the rest, and
1.0-1.4 once half the missing width is added to their σ (docs/mapping.md).

So per tree the reference width is an upper quantile of its observations' widths
(:data:`REFERENCE_QUANTILE`: occlusion narrows, so the widest are the trustworthy ones, and the
quantile rather than the maximum keeps one noisy wide box from counting), and an observation
``DEFICIT_SIGMAS`` or more of its width σ narrower gets half the missing width added in
quadrature to its range and across σ, and the missing width to its diameter's σ. The positions
are not moved; the graph gives such an observation less weight.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

__all__ = ["REFERENCE_QUANTILE", "DEFICIT_SIGMAS", "MIN_OBSERVATIONS", "width_deficits", "with_width_check"]

#: quantile of a tree's observed widths taken as its width
REFERENCE_QUANTILE = 0.75
#: a box narrower than the tree's width by this many of its width σ is partly hidden
DEFICIT_SIGMAS = 1.0
#: fewer observations of a tree than this: no reference width, no check
MIN_OBSERVATIONS = 3


def width_deficits(pairs, tree_of, n_trees: int) -> list:
    """Per pair, how much narrower (m) than its tree each observation's box is, where that is
    significant (``DEFICIT_SIGMAS``), else 0.

    Parameters
    ----------
    pairs : sequence of PairObservations or None
    tree_of : sequence of (K_i,) int, per pair the tree of each observation (-1: none)
    n_trees : int

    Returns
    -------
    list of (K_i,) float (None for a failed pair); 0 where the box is not narrower, its
    diameter or σ is not finite, or the tree has fewer than ``MIN_OBSERVATIONS`` widths.
    """
    widths = [[] for _ in range(n_trees)]
    for obs, ids in zip(pairs, tree_of):
        if obs is None:
            continue
        for j, d in zip(np.asarray(ids), obs.diameter_m):
            if j >= 0 and np.isfinite(d):
                widths[int(j)].append(float(d))
    ref = np.array([np.quantile(w, REFERENCE_QUANTILE) if len(w) >= MIN_OBSERVATIONS else np.nan
                    for w in widths]).reshape(n_trees)
    out = []
    for obs, ids in zip(pairs, tree_of):
        if obs is None:
            out.append(None)
            continue
        ids = np.asarray(ids, int)
        d_ref = np.where(ids >= 0, ref[np.clip(ids, 0, None)] if n_trees else np.nan, np.nan)
        with np.errstate(invalid="ignore"):
            deficit = d_ref - obs.diameter_m
            hidden = np.isfinite(deficit) & (deficit > DEFICIT_SIGMAS * obs.sigma_diameter_m)
        out.append(np.where(hidden, deficit, 0.0))
    return out


def with_width_check(pairs, tree_of, n_trees: int) -> list:
    """``pairs`` with the σ of each partly hidden observation (see the module) inflated: half
    its width deficit δ in quadrature on its range and across σ (so on its covariance, along
    and across its ray) and δ on its diameter's σ. Observations without a deficit are the same
    values; a pair without any is the same object."""
    out = []
    for obs, deficit in zip(pairs, width_deficits(pairs, tree_of, n_trees)):
        if obs is None or not np.any(deficit > 0):
            out.append(obs)
            continue
        half2 = (deficit / 2.0) ** 2
        b = obs.bearing_rad
        e_r = np.stack([np.sin(b), np.cos(b)], axis=1)
        e_t = np.stack([np.cos(b), -np.sin(b)], axis=1)
        # the ray frame's axes are orthonormal: the same δ/2 along both adds δ²/4 times the identity
        cov = obs.cov_m2 + half2[:, None, None] * (e_r[:, :, None] * e_r[:, None] + e_t[:, :, None] * e_t[:, None])
        out.append(replace(obs, cov_m2=_ro(cov), sigma_range_m=_ro(np.sqrt(obs.sigma_range_m ** 2 + half2)),
                           sigma_tangent_m=_ro(np.sqrt(obs.sigma_tangent_m ** 2 + half2)),
                           sigma_diameter_m=_ro(np.hypot(obs.sigma_diameter_m, deficit))))
    return out


def _ro(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
