"""The rig's rigid 2D motion between pairs, from the trunks themselves.

A pose ``(x_m, z_m, heading_rad)`` of a pair in the map frame M maps a point ``q`` of that
pair's ground frame G into M: ``p = t + R(h) q`` with ``R(h) = [[cos h, sin h], [-sin h,
cos h]]`` acting on ``(x, z)`` (heading > 0 turned right, docs/conventions.md).

:func:`estimate_motion` is RANSAC over the candidate (observation, tree) pairs near the
predicted pose: each hypothesis comes from two candidates (a 2-point rigid fit) or one (a
translation at the predicted heading), is scored MSAC-style by the Mahalanobis distances of
all candidates, and the best is refined by weighted Procrustes (:func:`weighted_rigid_fit`,
weights 1/σ²) on its one-to-one inliers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .association import mahalanobis2, one_to_one

__all__ = ["rotation", "compose", "relative", "map_from_local", "local_from_map", "weighted_rigid_fit",
           "MotionEstimate", "estimate_motion"]


def rotation(heading_rad: float) -> np.ndarray:
    """``R(h)`` (2, 2): the pair's G axes into M, on ``(x, z)`` vectors."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.array([[c, s], [-s, c]])


def compose(a, b) -> np.ndarray:
    """Pose ``b`` (given in the frame of pose ``a``) in M: ``a ∘ b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = a[:2] + rotation(a[2]) @ b[:2]
    return np.array([t[0], t[1], a[2] + b[2]])


def relative(a, b) -> np.ndarray:
    """Pose ``b`` in the frame of pose ``a``: ``a⁻¹ ∘ b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = rotation(a[2]).T @ (b[:2] - a[:2])
    return np.array([t[0], t[1], _wrap(b[2] - a[2])])


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def map_from_local(pose, q_xz) -> np.ndarray:
    """Points (N, 2) of the pose's G in M."""
    q = np.asarray(q_xz, float).reshape(-1, 2)
    return q @ rotation(pose[2]).T + np.asarray(pose[:2], float)


def local_from_map(pose, p_xz) -> np.ndarray:
    """Points (N, 2) of M in the pose's G."""
    p = np.asarray(p_xz, float).reshape(-1, 2)
    return (p - np.asarray(pose[:2], float)) @ rotation(pose[2])


def weighted_rigid_fit(q_local, p_map, weights=None) -> np.ndarray | None:
    """The pose minimising ``Σ w |p - (t + R(h) q)|²`` (closed form; None for < 2 points or
    all points at one place: the rotation is then undetermined).

    q_local, p_map : (N, 2) float, the same points in the pair's G and in M.
    weights : (N,) float, e.g. ``1/σ²``.
    """
    q, p = np.asarray(q_local, float).reshape(-1, 2), np.asarray(p_map, float).reshape(-1, 2)
    w = np.ones(len(q)) if weights is None else np.asarray(weights, float).reshape(-1)
    if len(q) < 2 or not np.all(np.isfinite(w)) or w.sum() <= 0:
        return None
    w = w / w.sum()
    qc, pc = q - w @ q, p - w @ p
    if float(w @ np.sum(qc ** 2, axis=1)) < 1e-12:
        return None
    num = float(w @ (pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0]))
    den = float(w @ (pc[:, 0] * qc[:, 0] + pc[:, 1] * qc[:, 1]))
    h = float(np.arctan2(num, den))
    t = w @ p - rotation(h) @ (w @ q)
    return np.array([t[0], t[1], h])


@dataclass(frozen=True, eq=False)
class MotionEstimate:
    """The result of :func:`estimate_motion`.

    pose : (3,) float, the pair's pose in M.
    obs_index, tree_index : (I,) int, the one-to-one inlier pairs the pose was refined on.
    n_candidates : int, candidate pairs inside the prediction gate.
    status : ``"ok"`` (≥ 2 inliers, rigid fit), ``"translation_only"`` (1 inlier, predicted
        heading) or ``"predicted"`` (no inlier: the prediction).
    """

    pose: np.ndarray
    obs_index: np.ndarray
    tree_index: np.ndarray
    n_candidates: int
    status: str


def _hyp_2pt(q, p, c_obs, c_tree, pairs):
    """2-point rigid fits (H, 3) from candidate index pairs (H, 2)."""
    q1, q2 = q[c_obs[pairs[:, 0]]], q[c_obs[pairs[:, 1]]]
    p1, p2 = p[c_tree[pairs[:, 0]]], p[c_tree[pairs[:, 1]]]
    dq, dp = q2 - q1, p2 - p1
    num = dp[:, 0] * dq[:, 1] - dp[:, 1] * dq[:, 0]
    den = dp[:, 0] * dq[:, 0] + dp[:, 1] * dq[:, 1]
    h = np.arctan2(num, den)
    qm, pm = (q1 + q2) / 2, (p1 + p2) / 2
    c, s = np.cos(h), np.sin(h)
    tx = pm[:, 0] - (c * qm[:, 0] + s * qm[:, 1])
    tz = pm[:, 1] - (-s * qm[:, 0] + c * qm[:, 1])
    return np.stack([tx, tz, h], axis=1)


def _score(hyps, q, cq, p, cp, c_obs, c_tree, chi2):
    """MSAC score of each hypothesis (H,): Σ over observations of max(0, 1 - d²/χ²)."""
    c, s = np.cos(hyps[:, 2])[:, None], np.sin(hyps[:, 2])[:, None]
    qo = q[c_obs]                                                        # (C, 2)
    px = hyps[:, 0:1] + c * qo[None, :, 0] + s * qo[None, :, 1]          # (H, C)
    pz = hyps[:, 1:2] - s * qo[None, :, 0] + c * qo[None, :, 1]
    r = np.stack([p[c_tree][None, :, 0] - px, p[c_tree][None, :, 1] - pz], axis=-1)   # (H, C, 2)
    # the observation's covariance rotated into M: R C Rᵀ, per hypothesis
    a, b, d = cq[c_obs, 0, 0][None], cq[c_obs, 0, 1][None], cq[c_obs, 1, 1][None]
    sxx = c * c * a + 2 * c * s * b + s * s * d + cp[c_tree, 0, 0][None]
    szz = s * s * a - 2 * c * s * b + c * c * d + cp[c_tree, 1, 1][None]
    sxz = -c * s * a + (c * c - s * s) * b + c * s * d + cp[c_tree, 0, 1][None]
    det = sxx * szz - sxz ** 2
    d2 = (szz * r[..., 0] ** 2 - 2 * sxz * r[..., 0] * r[..., 1] + sxx * r[..., 1] ** 2) / det
    gain = np.clip(1.0 - d2 / chi2, 0.0, None)                          # (H, C)
    n_obs = int(c_obs.max()) + 1
    best = np.zeros((len(hyps), n_obs))
    for j in range(n_obs):      # per observation: its best candidate (a few per observation)
        m = c_obs == j
        if m.any():
            best[:, j] = gain[:, m].max(axis=1)
    return best.sum(axis=1)


def _inliers(pose, q, cq, p, cp, c_obs, c_tree, chi2):
    R = rotation(pose[2])
    pred = map_from_local(pose, q[c_obs])
    cov = np.einsum("ij,njk,lk->nil", R, cq[c_obs], R) + cp[c_tree]
    d2 = mahalanobis2(p[c_tree] - pred, cov)
    keep = d2 < chi2
    return one_to_one(c_obs[keep], c_tree[keep], d2[keep])


def estimate_motion(obs_xz, obs_cov, tree_xz, tree_cov, pose_pred, *, gate_m: float = 0.8,
                    chi2: float = 9.21, floor_m: float = 0.03, trials: int = 150,
                    rng: np.random.Generator | int | None = 0) -> MotionEstimate:
    """The pair's pose in M from its observations and the map's trees.

    Parameters
    ----------
    obs_xz : (K, 2), obs_cov : (K, 2, 2)
        The pair's trunk axes in its own G and their covariances.
    tree_xz : (M, 2), tree_cov : (M, 2, 2)
        The map's current trees in M and their covariances.
    pose_pred : (3,)
        The predicted pose (constant velocity, or the odometry).
    gate_m : float
        A candidate pair is an observation within this distance of a tree at the predicted pose.
    chi2 : float
        Mahalanobis inlier gate (χ² with 2 dof; 9.21 = 99 %).
    floor_m : float
        Isotropic σ added to every candidate's covariance: the tracker's tree estimates ignore
        the pose uncertainty and the correlation between consecutive observations.
    """
    rng = np.random.default_rng(rng)
    q, p = np.asarray(obs_xz, float).reshape(-1, 2), np.asarray(tree_xz, float).reshape(-1, 2)
    cq = np.asarray(obs_cov, float).reshape(-1, 2, 2)
    cp = np.asarray(tree_cov, float).reshape(-1, 2, 2) + floor_m ** 2 * np.eye(2)
    pose_pred = np.asarray(pose_pred, float)
    empty = np.zeros(0, int)
    if len(q) == 0 or len(p) == 0:
        return MotionEstimate(pose_pred, empty, empty, 0, "predicted")
    pred = map_from_local(pose_pred, q)
    dist = np.linalg.norm(pred[:, None, :] - p[None, :, :], axis=2)
    c_obs, c_tree = np.nonzero(dist < gate_m)
    if len(c_obs) == 0:
        return MotionEstimate(pose_pred, empty, empty, 0, "predicted")
    hyps = [pose_pred[None]]
    # 1-point: translation at the predicted heading
    Rp = rotation(pose_pred[2])
    hyps.append(np.column_stack([p[c_tree] - q[c_obs] @ Rp.T, np.full(len(c_obs), pose_pred[2])]))
    nc = len(c_obs)
    if nc >= 2:
        i, j = np.triu_indices(nc, 1)
        if len(i) > trials:
            sel = rng.choice(len(i), trials, replace=False)
            i, j = i[sel], j[sel]
        ok = ((c_obs[i] != c_obs[j]) & (c_tree[i] != c_tree[j])
              & (np.linalg.norm(q[c_obs[i]] - q[c_obs[j]], axis=1) > 0.3))
        if ok.any():
            h2 = _hyp_2pt(q, p, c_obs, c_tree, np.stack([i[ok], j[ok]], 1))
            # a 2-point fit turning far from the prediction is a wrong pairing
            h2 = h2[np.abs(_wrap(h2[:, 2] - pose_pred[2])) < np.radians(15.0)]
            hyps.append(h2)
    hyps = np.concatenate(hyps)
    scores = _score(hyps, q, cq, p, cp, c_obs, c_tree, chi2)
    pose = hyps[int(np.argmax(scores))]
    status = "predicted"
    oi, ti = empty, empty
    for _ in range(3):
        oi, ti = _inliers(pose, q, cq, p, cp, c_obs, c_tree, chi2)
        if len(oi) == 0:
            status = "predicted"
            break
        w = 2.0 / (np.trace(cq[oi], axis1=1, axis2=2) + np.trace(cp[ti], axis1=1, axis2=2))
        fit = weighted_rigid_fit(q[oi], p[ti], w) if len(oi) >= 2 else None
        if fit is None:
            t = p[ti].mean(0) - (q[oi] @ rotation(pose[2]).T).mean(0)
            pose, status = np.array([t[0], t[1], pose[2]]), "translation_only"
        else:
            pose, status = fit, "ok"
    return MotionEstimate(np.asarray(pose, float), oi, ti, nc, status)
