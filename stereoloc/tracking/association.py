"""Assigning a pair's observations to map trees: Mahalanobis distances gated by χ², then the
optimal one-to-one assignment (Hungarian, ``scipy.optimize.linear_sum_assignment``)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["mahalanobis2", "one_to_one", "associate"]


def mahalanobis2(r, cov) -> np.ndarray:
    """``rᵀ Σ⁻¹ r`` (N,) for residuals (N, 2) and covariances (N, 2, 2) (closed-form 2x2)."""
    r = np.asarray(r, float).reshape(-1, 2)
    c = np.asarray(cov, float).reshape(-1, 2, 2)
    a, b, d = c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]
    det = a * d - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (d * r[:, 0] ** 2 - 2 * b * r[:, 0] * r[:, 1] + a * r[:, 1] ** 2) / det
    return np.where(det > 0, out, np.inf)


def one_to_one(obs_idx, tree_idx, cost):
    """The optimal one-to-one subset of candidate pairs (minimum total cost, as many pairs as
    possible). Returns ``(obs_index, tree_index)`` arrays."""
    obs_idx, tree_idx, cost = (np.asarray(a) for a in (obs_idx, tree_idx, cost))
    if len(obs_idx) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    uo, io = np.unique(obs_idx, return_inverse=True)
    ut, it = np.unique(tree_idx, return_inverse=True)
    big = 1e6 + float(np.max(cost)) * 10.0
    m = np.full((len(uo), len(ut)), big)
    m[io, it] = cost
    r, c = linear_sum_assignment(m)
    keep = m[r, c] < big
    return uo[r[keep]].astype(int), ut[c[keep]].astype(int)


def associate(obs_xz_M, obs_cov_M, tree_xz, tree_cov, *, chi2: float = 9.21, floor_m: float = 0.0,
              max_dist_m: float = np.inf):
    """Each observation's tree (index into the trees) or -1, and its Mahalanobis d².

    Parameters
    ----------
    obs_xz_M : (K, 2), obs_cov_M : (K, 2, 2)
        Observations already mapped into M, with their covariances in M.
    tree_xz : (T, 2), tree_cov : (T, 2, 2)
    chi2 : float
        Gate on ``d²`` (χ², 2 dof).
    floor_m : float
        Isotropic σ added to every pair's covariance (unmodelled pose error).
    max_dist_m : float
        Candidates farther apart than this are not considered (cheap pre-gate).
    """
    q = np.asarray(obs_xz_M, float).reshape(-1, 2)
    p = np.asarray(tree_xz, float).reshape(-1, 2)
    out = np.full(len(q), -1, int)
    d2_out = np.full(len(q), np.inf)
    if len(q) == 0 or len(p) == 0:
        return out, d2_out
    dist = np.linalg.norm(q[:, None] - p[None], axis=2)
    oi, ti = np.nonzero(dist < max_dist_m)
    if len(oi) == 0:
        return out, d2_out
    cov = (np.asarray(obs_cov_M, float)[oi] + np.asarray(tree_cov, float)[ti] + floor_m ** 2 * np.eye(2))
    d2 = mahalanobis2(p[ti] - q[oi], cov)
    keep = d2 < chi2
    a, b = one_to_one(oi[keep], ti[keep], d2[keep])
    out[a] = b
    lookup = {(int(x), int(y)): float(v) for x, y, v in zip(oi[keep], ti[keep], d2[keep])}
    d2_out[a] = [lookup[(int(x), int(y))] for x, y in zip(a, b)]
    return out, d2_out
