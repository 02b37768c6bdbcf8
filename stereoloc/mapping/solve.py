"""Solving the map's factor graph and reading the estimate with its marginal covariances.

:func:`solve` feeds the graph to iSAM2 pair by pair (the incremental solver: each update
touches the recent part of the Bayes tree, so a drive's cost grows about linearly with its
length) or, with ``method="lm"``, optimises it in one batch with Levenberg-Marquardt (the
reference). :func:`read_estimate` asks for every marginal covariance explicitly.

The marginals come from ``gtsam.Marginals`` on the whole graph at the final estimate (one
elimination in a fill-reducing order, whose tree is shallow), not from iSAM2's Bayes tree: there
a variable's marginal costs the depth of its clique, which for the oldest part of a long drive
grows with the drive, and reading them all grew with the square of its length (measured:
benchmarks/bench_map.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError
from .graph import PRIOR_SIGMA, MapProblem, pose_from_pose2

__all__ = ["Solution", "MapEstimate", "solve", "read_estimate", "with_scale_uncertainty"]


@dataclass(frozen=True, eq=False)
class Solution:
    """``values``: the optimised gtsam.Values; ``marginals``: an object with
    ``marginalCovariance(key)`` (the iSAM2 instance or gtsam.Marginals); ``method``."""

    values: object
    marginals: object
    method: str


@dataclass(frozen=True, eq=False)
class MapEstimate:
    """The estimate in M.

    poses : (N, 3) float, ``(x_m, z_m, heading_rad)``; NaN for a pair without a pose
    pose_cov : (N, 3, 3) float, covariance of ``(x_m, z_m, heading_rad)`` in M
    tree_xz : (T, 2) float, tree axes in M (NaN for a tree without a landmark)
    tree_cov : (T, 2, 2) float
    """

    poses: np.ndarray
    pose_cov: np.ndarray
    tree_xz: np.ndarray
    tree_cov: np.ndarray


def _reanchored(values, isam, problem: MapProblem, prev):
    """The new variables' initial values moved rigidly so the previous pose's initial value
    becomes iSAM2's current estimate of it: over a long drive the tracker's and the
    optimiser's poses drift apart by metres, and a tree initialised metres off its
    observation would be linearised where the robust kernel gives it no weight."""
    import gtsam

    if prev is None:
        return values
    key = int(problem.pose_keys[prev])
    C = isam.calculateEstimatePose2(key).compose(problem.values[prev].atPose2(key).inverse())
    out = gtsam.Values()
    for k in values.keys():
        if gtsam.Symbol(k).chr() == ord("x"):
            out.insert(k, C.compose(values.atPose2(k)))
        else:
            out.insert(k, C.transformFrom(values.atPoint2(k)))
    return out


def _isam2_params():
    import gtsam

    params = gtsam.ISAM2Params()
    # relinearise a variable when it moved 0.1 (m or rad) from its linearisation point,
    # checked every 10 updates (GTSAM's usual setting). A 1 cm threshold made the updates
    # of a long drive grow (measured 1 -> 60 ms per pair over 1,500 pairs): the small
    # moves of old variables kept re-eliminating the tree from the start of the drive.
    params.setRelinearizeThreshold(0.1)
    params.relinearizeSkip = 10
    params.setFactorization("QR")       # Cholesky reported indeterminate systems on kilometre drives
    return params


def _full_isam2_pass(problem: MapProblem, extra_updates: int):
    """iSAM2 over the whole drive, pair by pair: the estimate of every variable."""
    import gtsam

    isam = gtsam.ISAM2(_isam2_params())
    prev = None
    for i, (g, v) in enumerate(zip(problem.factors, problem.values)):
        if g.size() or v.size():
            isam.update(g, _reanchored(v, isam, problem, prev))
        if problem.pose_keys[i]:
            prev = i
    for _ in range(extra_updates):
        isam.update()
    return isam.calculateEstimate()


def _windowed_isam2_pass(problem: MapProblem, window_pairs: int, extra_updates: int):
    """iSAM2 pair by pair, restarted every ``window_pairs`` pairs on the last ``window_pairs``
    pairs only: the new instance gets those pairs' factors and variables (poses and the trees
    they saw) at the current estimate and a prior holding the window's first pose where it is
    (what lies farther behind is fixed), so an update's cost does not grow with the drive.
    Returns every variable's last estimate: the initial values of the batch polish on the
    whole graph (which lets the far part move again)."""
    import gtsam

    prior = gtsam.noiseModel.Diagonal.Sigmas(np.full(3, PRIOR_SIGMA))
    out = gtsam.Values()
    isam, prev, start = gtsam.ISAM2(_isam2_params()), None, 0
    for i, (g, v) in enumerate(zip(problem.factors, problem.values)):
        if i - start >= 2 * window_pairs and prev is not None:
            _store(out, isam.calculateEstimate())
            start = i - window_pairs
            first = next((k for k in range(start, i) if problem.pose_keys[k]), None)
            if first is not None:
                isam = _restarted(problem, out, first, i, prior)
        if g.size() or v.size():
            v = _reanchored(v, isam, problem, prev)
            known = isam.getLinearizationPoint()
            for key in g.keyVector():          # a tree seen before the window, not in it yet
                if not v.exists(key) and not known.exists(key):
                    v.insert(key, _value(out, key))
            isam.update(g, v)
        if problem.pose_keys[i]:
            prev = i
    for _ in range(extra_updates):
        isam.update()
    _store(out, isam.calculateEstimate())
    return out


def _restarted(problem: MapProblem, out, first: int, end: int, prior):
    """A new iSAM2 on the factors of pairs ``first..end-1`` (those on earlier poses left out)
    at the estimate ``out``, with ``X(first)`` held by ``prior``."""
    import gtsam

    isam = gtsam.ISAM2(_isam2_params())
    old = {int(k) for k in problem.pose_keys[:first] if k}
    g0, v0 = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k in range(first, end):
        fk = problem.factors[k]
        for m in range(fk.size()):
            f = fk.at(m)
            if old.isdisjoint(f.keys()):
                g0.add(f)
                for key in f.keys():
                    if not v0.exists(key):
                        v0.insert(key, _value(out, key))
    key = int(problem.pose_keys[first])
    g0.add(gtsam.PriorFactorPose2(key, out.atPose2(key), prior))
    isam.update(g0, v0)
    return isam


def _value(values, key):
    import gtsam

    return values.atPose2(key) if gtsam.Symbol(key).chr() == ord("x") else values.atPoint2(key)


def _store(out, values):
    for key in values.keys():
        if out.exists(key):
            out.update(key, _value(values, key))
        else:
            out.insert(key, _value(values, key))


def solve(problem: MapProblem, *, method: str = "isam2", extra_updates: int = 2, polish: int = 3,
          window_pairs: int | None = 100) -> Solution:
    """Optimise ``problem``.

    ``method="isam2"``: incremental, pair by pair; with ``window_pairs`` on a sliding window of
    that many to twice that many pairs (constant cost per pair: the full iSAM2's update grew
    0.3 -> 5 ms per pair over a 5,000-pair drive, measured), ``None`` over the whole drive
    (``extra_updates`` empty updates at the end let the last relinearisations settle). Then at most ``polish``
    batch Levenberg-Marquardt iterations on the whole graph (each one sparse elimination,
    linear in the drive's length; 0: none). ``method="lm"``: batch LM from the tracker's
    initial values (the reference)."""
    import gtsam

    graph = gtsam.NonlinearFactorGraph()
    for g in problem.factors:
        graph.push_back(g)
    if method == "isam2":
        if window_pairs is not None and window_pairs < 1:
            raise ValidationError(f"must be >= 1 or None, got {window_pairs!r}", field="window_pairs")
        values = (_full_isam2_pass(problem, extra_updates) if window_pairs is None
                  else _windowed_isam2_pass(problem, int(window_pairs), extra_updates))
        if polish:
            # the variables that moved less than the threshold are still linearised where they
            # were first put, and a window does not see later pairs: a few batch
            # iterations on the whole graph from the incremental estimate
            lm = gtsam.LevenbergMarquardtParams()
            lm.setMaxIterations(polish)
            values = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
        return Solution(values, gtsam.Marginals(graph, values), "isam2")
    if method == "lm":
        init = gtsam.Values()
        for v in problem.values:
            init.insert(v)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        values = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()
        return Solution(values, gtsam.Marginals(graph, values), "lm")
    raise ValidationError(f"must be isam2 or lm, got {method!r}", field="method")


def with_scale_uncertainty(est: MapEstimate, scale_sigma: float) -> MapEstimate:
    """``est`` with a common range scale error of relative σ ``scale_sigma`` in its covariances.

    A scale error s of every range (bearings unaffected) is the whole map scaled by 1 + s about
    M's origin (the first pose, fixed): a position p moves by s p, so its covariance gains
    ``scale_sigma² p pᵀ`` (first order; headings unaffected). The graph's own marginals are kept
    for what compares nearby trees (the duplicate merge), where the term cancels.
    """
    if scale_sigma <= 0.0:
        return est
    s2 = float(scale_sigma) ** 2
    pose_cov = est.pose_cov.copy()
    p = est.poses[:, :2]
    pose_cov[:, :2, :2] += s2 * p[:, :, None] * p[:, None, :]
    t = est.tree_xz
    return MapEstimate(est.poses, pose_cov, t, est.tree_cov + s2 * t[:, :, None] * t[:, None, :])


def read_estimate(problem: MapProblem, solution: Solution, *, covariances: bool = True) -> MapEstimate:
    """Poses and trees in M with their marginal covariances in the graph (NaN where absent);
    see :func:`with_scale_uncertainty` for the drive's common scale error."""
    vals, marg = solution.values, solution.marginals
    n, t = len(problem.pose_keys), problem.n_trees
    poses = np.full((n, 3), np.nan)
    pose_cov = np.full((n, 3, 3), np.nan)
    for i, key in enumerate(problem.pose_keys):
        key = int(key)
        if key == 0 or not vals.exists(key):
            continue
        p = vals.atPose2(key)
        poses[i] = pose_from_pose2(p)
        if covariances:
            c = np.asarray(marg.marginalCovariance(key))     # body frame (x, y, θ) of the pose
            R = np.array([[np.cos(p.theta()), -np.sin(p.theta())], [np.sin(p.theta()), np.cos(p.theta())]])
            J = np.eye(3)
            J[:2, :2] = R
            J[2, 2] = -1.0                                    # heading = -θ
            pose_cov[i] = J @ c @ J.T
    tree_xz = np.full((t, 2), np.nan)
    tree_cov = np.full((t, 2, 2), np.nan)
    for j, key in enumerate(problem.tree_keys):
        key = int(key)
        if not vals.exists(key):
            continue
        tree_xz[j] = np.asarray(vals.atPoint2(key))
        if covariances:
            tree_cov[j] = np.asarray(marg.marginalCovariance(key))
    return MapEstimate(poses, pose_cov, tree_xz, tree_cov)
