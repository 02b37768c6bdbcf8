"""The map's factor graph (GTSAM): poses ``X(i)`` (``Pose2``) of the pairs and landmarks
``L(j)`` (``Point2``) of the trees.

Frames: GTSAM's ``Pose2(x, y, θ)`` is built on ``(x_m, z_m)`` of the ground frame with
``θ = -heading`` (heading > 0 turned right, docs/conventions.md), so a pair's ``(x, z)`` maps
into M by ``Pose2.transformFrom`` exactly as :func:`stereoloc.tracking.motion.map_from_local`.

Factors, one small named kind each:

- ``PriorFactorPose2`` on ``X(0)``: M is the first pair's ground frame (σ :data:`PRIOR_SIGMA`).
- ``BearingRangeFactor2D`` per observation: the trunk axis seen from the pair's foot point, its
  bearing σ = σ_t / range and range σ = σ_r of the pair's own noise (the ray model of
  :mod:`stereoloc.tracking.observations`, without the part a tree's observations share:
  :mod:`stereoloc.mapping.shared`), optionally inflated for an equicorrelation of a tree's
  repeated observations (``obs_correlation``), under a robust kernel (Huber by default).
- ``BetweenFactorPose2`` for the given odometry (``odometry_sigma_*``), else a weak motion prior
  (the tracker's motion, σ ``weak_sigma_*``) that only keeps a pair seeing fewer than two trees
  determined.

Not in the graph: a SCALE error common to the whole drive (the map's error growing in proportion
to the distance from M's origin). It scales the whole map about M's origin, so the trunks alone
cannot observe it and no factor could estimate it; its σ (``range_scale_sigma``, from
:func:`range_scale_sigma`) travels in :class:`MapProblem` and
:func:`stereoloc.mapping.solve.with_scale_uncertainty` adds it to the marginals. It has two
parts: the rig's calibration (``Z = f B / d`` scales with the focal length and the baseline, whose
σ a calibrated rig file carries) and what locate's fixes of near trunks share from pair to pair,
measured on simulated drives with the true rig (:data:`LOCATE_SCALE_SIGMA`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError

#: σ (m, m, rad) of the prior that makes M the first pair's frame: tight against every other
#: σ, loose enough that the information matrix of a kilometre-long drive stays well
#: conditioned for the Cholesky factorisation (1e-6 made iSAM2 report an indeterminate system)
PRIOR_SIGMA = 1e-4

#: Relative σ of the drive scale that locate's fixes carry with an exact rig: the
#: method-of-moments estimate (each drive's fitted scale squared, minus its variance) over 8
#: tuning drives (640x360, 20 pairs, exact boxes, seeds 1-3 of both drives, 13, 14), whose
#: scales were -0.17 to +0.04 % (mean -0.08 %) after the silhouette fixes of 0.2.0 (+0.10 % mean
#: before, when near trunks' bearings were 0.1 % too wide). What is left is several near-range
#: effects of either sign (stakes hiding a trunk's outer edge, a few mm of contact range), not one
#: bias that a correction could remove.
LOCATE_SCALE_SIGMA = 0.0009

__all__ = ["PRIOR_SIGMA", "LOCATE_SCALE_SIGMA", "GraphOptions", "MapProblem", "build_graph", "own_sigmas", "pose2_from_pose",
           "pose_from_pose2", "range_scale_sigma"]


def range_scale_sigma(rig=None, *, locate_sigma: float = LOCATE_SCALE_SIGMA) -> float:
    """Relative σ of the drive's common scale error: the rig's calibration part and locate's.

    The rig's part is ``hypot(σ_fx / fx, σ_B / B)`` of the left focal length and the baseline
    from ``rig.quality.param_std`` (keys ``fx_left``, ``baseline_m``; a rig without a quality
    block, such as the simulator's true rig, contributes 0): every depth ``Z = f B / d`` scales
    with both, the same in every pair of the drive. ``locate_sigma``: locate's own part.
    """
    parts = [float(locate_sigma)]
    q = getattr(rig, "quality", None)
    std = dict(q.param_std) if q is not None and q.param_std else {}
    if std:
        for key, value in (("fx_left", rig.left.fx_px), ("baseline_m", rig.baseline_m)):
            s = std.get(key)
            if s is not None and value and math.isfinite(float(s)) and float(s) >= 0:
                parts.append(float(s) / float(value))
    return float(math.sqrt(sum(p * p for p in parts)))


@dataclass(frozen=True)
class GraphOptions:
    """Noise and robustness of :func:`build_graph`.

    - ``robust``: ``"huber"``, ``"cauchy"`` or ``"none"``; ``robust_k`` its threshold in σ.
    - ``obs_correlation``: ρ of the RANGE errors of one tree's observations from different pairs
      (the same bark and trunk surface give the disparity the same bias from pair to pair):
      each observation's range σ is scaled by ``sqrt(1 + ρ (n - 1))`` for a tree seen ``n``
      times, so the fused σ is that of the mean of ``n`` equicorrelated measurements. The
      bearing (the box's column: independent pixel rounding per pair) is not inflated unless
      ``bearing_correlation`` says so. 0 by default: measured 0.05 at 640x360 and 0.42 at
      1280x720 on the tuning drives, so no one ρ describes them (docs/mapping.md, "The map's σ").
    - ``odometry_sigma_m``, ``odometry_sigma_rel``, ``odometry_sigma_deg``: the given odometry's
      σ per step: ``sigma_m + sigma_rel * step`` on each of x and z, and on the heading.
    - ``weak_sigma_m``, ``weak_sigma_deg``: the weak motion prior without odometry.
    - ``range_scale_sigma``: relative σ of the drive's common range scale error (see the
      module's docstring); 0 leaves it out.
    - ``shared_errors``: the factors carry only the pairs' own noise of each observation (its
      σ without the part the tree's observations share, which
      :func:`stereoloc.mapping.shared.with_shared_errors` adds to the fused tree once); False:
      the whole σ (then ``obs_correlation`` is the only model of what they share).
    """

    robust: str = "huber"
    robust_k: float = 2.0
    obs_correlation: float = 0.0
    bearing_correlation: float = 0.0
    odometry_sigma_m: float = 0.01
    odometry_sigma_rel: float = 0.02
    odometry_sigma_deg: float = 0.5
    weak_sigma_m: float = 0.5
    weak_sigma_deg: float = 10.0
    range_scale_sigma: float = 0.0
    shared_errors: bool = True

    def __post_init__(self):
        if self.robust not in ("huber", "cauchy", "none"):
            raise ValidationError(f"must be huber, cauchy or none, got {self.robust!r}", field="robust")
        for name in ("obs_correlation", "bearing_correlation"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValidationError(f"must be in [0, 1), got {v!r}", field=name)
        if not (math.isfinite(self.range_scale_sigma) and self.range_scale_sigma >= 0.0):
            raise ValidationError(f"must be finite and >= 0, got {self.range_scale_sigma!r}",
                                  field="range_scale_sigma")


@dataclass(frozen=True, eq=False)
class MapProblem:
    """The graph, split per pair in time order so iSAM2 can take it pair by pair.

    factors : tuple of gtsam.NonlinearFactorGraph, the new factors of each pair
    values : tuple of gtsam.Values, the new variables of each pair with their initial values
    pose_keys : (N,) int, ``X(i)`` of every pair (a failed pair has no pose: key 0)
    tree_keys : (T,) int, ``L(j)``
    obs_pair, obs_index, obs_tree : (O,) int, every observation in the graph: its pair, its index
        in that pair's observations, its tree
    range_scale_sigma : float, the options' common range scale σ (for the marginals)
    """

    factors: tuple
    values: tuple
    pose_keys: np.ndarray
    tree_keys: np.ndarray
    obs_pair: np.ndarray
    obs_index: np.ndarray
    obs_tree: np.ndarray
    n_trees: int
    range_scale_sigma: float = 0.0


def own_sigmas(obs) -> tuple[np.ndarray, np.ndarray]:
    """The pair's own part of each observation's range and across σ (m): the total without
    the part the tree's observations share (:mod:`stereoloc.mapping.shared`)."""
    if obs.shared_range_m is None:
        return obs.sigma_range_m, obs.sigma_tangent_m
    return (np.sqrt(obs.sigma_range_m ** 2 - obs.shared_range_m ** 2),
            np.sqrt(obs.sigma_tangent_m ** 2 - obs.shared_tangent_m ** 2))


def pose2_from_pose(pose):
    import gtsam

    return gtsam.Pose2(float(pose[0]), float(pose[1]), -float(pose[2]))


def pose_from_pose2(p) -> np.ndarray:
    return np.array([p.x(), p.y(), -p.theta()])


def _robust(base, opts: GraphOptions):
    import gtsam

    if opts.robust == "none":
        return base
    est = gtsam.noiseModel.mEstimator
    kernel = est.Huber.Create(opts.robust_k) if opts.robust == "huber" else est.Cauchy.Create(opts.robust_k)
    return gtsam.noiseModel.Robust.Create(kernel, base)


def build_graph(pairs, tracks, *, odometry=None, options: GraphOptions | None = None) -> MapProblem:
    """The factor graph of a drive.

    Parameters
    ----------
    pairs : sequence of PairObservations or None (failed pair)
    tracks : Tracks
        The tracker's association (``tree_of``) and initial poses; a tree's initial position is
        its first observation mapped through that pair's initial pose.
    odometry : sequence of (3,) or None, optional
        Per pair the relative motion from the previous pair (see :func:`stereoloc.tracking.track`).
    """
    import gtsam
    from gtsam.symbol_shorthand import L, X

    from ..tracking.motion import map_from_local, relative

    opts = options or GraphOptions()
    n = len(pairs)
    n_obs_tree = np.zeros(tracks.n_trees, int)
    for i, obs in enumerate(pairs):
        if obs is not None and len(obs):
            np.add.at(n_obs_tree, tracks.tree_of[i][tracks.tree_of[i] >= 0], 1)
    inflate_r = np.sqrt(1.0 + opts.obs_correlation * np.maximum(n_obs_tree - 1, 0))
    inflate_b = np.sqrt(1.0 + opts.bearing_correlation * np.maximum(n_obs_tree - 1, 0))
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.full(3, PRIOR_SIGMA))
    weak = gtsam.noiseModel.Diagonal.Sigmas(np.array([opts.weak_sigma_m, opts.weak_sigma_m,
                                                      np.radians(opts.weak_sigma_deg)]))
    factors, values = [], []
    pose_keys = np.zeros(n, np.int64)
    tree_seen = np.zeros(tracks.n_trees, bool)
    o_pair, o_idx, o_tree = [], [], []
    prev = None
    for i, obs in enumerate(pairs):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if obs is None:
            factors.append(g)
            values.append(v)
            continue
        key = X(i)
        pose_keys[i] = key
        v.insert(key, pose2_from_pose(tracks.poses[i]))
        if prev is None:
            g.add(gtsam.PriorFactorPose2(key, gtsam.Pose2(), prior))
        else:
            odo = odometry[i] if odometry is not None and i - prev == 1 else None
            if odometry is not None and odo is not None:
                step = float(np.hypot(odo[0], odo[1]))
                s = opts.odometry_sigma_m + opts.odometry_sigma_rel * step
                noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([s, s, np.radians(opts.odometry_sigma_deg)]))
                g.add(gtsam.BetweenFactorPose2(X(prev), key, pose2_from_pose(odo), noise))
            else:
                rel = relative(tracks.poses[prev], tracks.poses[i])
                g.add(gtsam.BetweenFactorPose2(X(prev), key, pose2_from_pose(rel), weak))
        prev = i
        ids = tracks.tree_of[i]
        own_r, own_t = own_sigmas(obs) if opts.shared_errors else (obs.sigma_range_m, obs.sigma_tangent_m)
        for k in range(len(obs)):
            j = int(ids[k])
            if j < 0:
                continue
            if not tree_seen[j]:
                p = map_from_local(tracks.poses[i], obs.xz_m[k])[0]
                v.insert(L(j), np.array(p, float))
                tree_seen[j] = True
            x, z = obs.xz_m[k]
            r = float(np.hypot(x, z))
            sig = np.array([own_t[k] / r * inflate_b[j], own_r[k] * inflate_r[j]])
            noise = _robust(gtsam.noiseModel.Diagonal.Sigmas(sig), opts)
            g.add(gtsam.BearingRangeFactor2D(key, L(j), gtsam.Rot2(float(np.arctan2(z, x))), r, noise))
            o_pair.append(i)
            o_idx.append(k)
            o_tree.append(j)
        factors.append(g)
        values.append(v)
    return MapProblem(factors=tuple(factors), values=tuple(values), pose_keys=pose_keys,
                      tree_keys=np.array([L(j) for j in range(tracks.n_trees)], np.int64),
                      obs_pair=np.array(o_pair, int), obs_index=np.array(o_idx, int),
                      obs_tree=np.array(o_tree, int), n_trees=int(tracks.n_trees),
                      range_scale_sigma=float(opts.range_scale_sigma))
