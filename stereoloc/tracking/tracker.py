"""The tracking front end: one pass over the drive's pairs in order.

For each pair: predict its pose (the last motion repeated, or the given odometry's relative
motion), estimate the pose from the trunks (:func:`~stereoloc.tracking.motion.estimate_motion`),
assign the observations to the map's recent trees (:func:`~stereoloc.tracking.association.associate`),
and start a new tree for every observation left over. The trees' positions here are an
information-weighted running mean in M that ignores the pose uncertainty: good enough to
associate; the factor graph (:mod:`stereoloc.mapping`) makes the estimate. Only trees seen in
the last ``window_pairs`` pairs are matched, so the cost per pair does not grow with the drive.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .association import associate
from .motion import compose, estimate_motion, map_from_local, relative, rotation

__all__ = ["TrackOptions", "Tracks", "track"]


@dataclass(frozen=True)
class TrackOptions:
    """Tuning of :func:`track`.

    - ``gate_m``: prediction gate of the motion RANSAC (m).
    - ``chi2``: Mahalanobis gate (χ², 2 dof) of the inliers and the association.
    - ``floor_m``: isotropic σ added to each candidate pair (the front end's unmodelled pose
      error and the correlation of consecutive observations).
    - ``window_pairs``: trees not seen in this many pairs are no longer matched.
    - ``seed``: the RANSAC's random stream.
    """

    gate_m: float = 0.8
    chi2: float = 9.21
    floor_m: float = 0.03
    window_pairs: int = 25
    seed: int = 0


@dataclass(frozen=True, eq=False)
class Tracks:
    """What the front end found.

    poses : (N, 3) float, each pair's pose ``(x_m, z_m, heading_rad)`` in M (initial values).
    motion_status : tuple of str, per pair: ``ok``, ``translation_only``, ``predicted``, ``first``
        or ``failed`` (no observations object: the pair could not be processed).
    tree_of : tuple of (K_i,) int arrays, per pair the tree of each observation.
    n_trees : int
    tree_xz : (T, 2) float, the front end's tree positions in M.
    """

    poses: np.ndarray
    motion_status: tuple
    tree_of: tuple
    n_trees: int
    tree_xz: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def track(pairs, *, odometry=None, options: TrackOptions | None = None) -> Tracks:
    """Track the trunks through a drive.

    Parameters
    ----------
    pairs : sequence of PairObservations or None
        In time order; ``None`` for a pair that failed (it gets the predicted pose).
    odometry : sequence of (3,) or None, optional
        Per pair, the relative motion from the previous pair (``relative(prev, this)`` in the
        odometry's frame); ``None`` entries (and the first) are not used.
    options : TrackOptions, optional
    """
    opts = options or TrackOptions()
    rng = np.random.default_rng(opts.seed)
    n = len(pairs)
    poses = np.zeros((n, 3))
    status, tree_of = [], []
    cap = 64                          # grown by doubling: appending stays O(1) per tree
    info = np.zeros((cap, 2, 2))      # information matrices of the trees (M)
    vec = np.zeros((cap, 2))          # information vectors
    last_seen = np.full(cap, -1)
    n_trees, lo = 0, 0                # trees [0, lo) are all out of the window
    last_motion = np.zeros(3)
    for i, obs in enumerate(pairs):
        if i == 0:
            pred = np.zeros(3)
        elif odometry is not None and odometry[i] is not None:
            pred = compose(poses[i - 1], odometry[i])
        else:
            pred = compose(poses[i - 1], last_motion)
        if obs is None or len(obs) == 0:
            poses[i] = pred
            status.append("failed" if obs is None else ("first" if i == 0 else "predicted"))
            tree_of.append(np.zeros(0 if obs is None else len(obs), int) - 1)
            if i > 0:
                last_motion = relative(poses[i - 1], poses[i])
            continue
        while lo < n_trees and last_seen[lo] < i - opts.window_pairs:
            lo += 1
        active = lo + np.nonzero(last_seen[lo:n_trees] >= i - opts.window_pairs)[0]
        tree_cov = np.linalg.inv(info[active]) if len(active) else np.zeros((0, 2, 2))
        tree_xz = np.einsum("nij,nj->ni", tree_cov, vec[active]) if len(active) else np.zeros((0, 2))
        if i == 0:
            pose, st = np.zeros(3), "first"
        else:
            est = estimate_motion(obs.xz_m, obs.cov_m2, tree_xz, tree_cov, pred, gate_m=opts.gate_m,
                                  chi2=opts.chi2, floor_m=opts.floor_m, rng=rng)
            pose, st = est.pose, est.status
        poses[i] = pose
        status.append(st)
        R = rotation(pose[2])
        q_M = map_from_local(pose, obs.xz_m)
        c_M = np.einsum("ij,njk,lk->nil", R, obs.cov_m2, R)
        which, _ = associate(q_M, c_M, tree_xz, tree_cov, chi2=opts.chi2, floor_m=opts.floor_m,
                             max_dist_m=opts.gate_m)
        ids = np.where(which >= 0, active[np.clip(which, 0, None)] if len(active) else -1, -1)
        new = np.nonzero(ids < 0)[0]
        if len(new):
            while n_trees + len(new) > cap:
                cap *= 2
                info = np.concatenate([info, np.zeros_like(info)])
                vec = np.concatenate([vec, np.zeros_like(vec)])
                last_seen = np.concatenate([last_seen, np.full(len(last_seen), -1)])
            ids[new] = n_trees + np.arange(len(new))
            n_trees += len(new)
        inv_c = np.linalg.inv(c_M)
        np.add.at(info, ids, inv_c)
        np.add.at(vec, ids, np.einsum("nij,nj->ni", inv_c, q_M))
        last_seen[ids] = i
        tree_of.append(ids.astype(int))
        if i > 0:
            last_motion = relative(poses[i - 1], poses[i])
    info, vec, last_seen = info[:n_trees], vec[:n_trees], last_seen[:n_trees]
    tree_xz = np.einsum("nij,nj->ni", np.linalg.inv(info), vec) if len(info) else np.zeros((0, 2))
    return Tracks(poses=poses, motion_status=tuple(status), tree_of=tuple(tree_of), n_trees=len(last_seen),
                  tree_xz=tree_xz)
