"""The fused tree map: track, build the graph, solve, merge duplicate trees, re-solve, and
read the trees (position and covariance, fused diameter, status), the trajectory and the rows.

A tree seen in ``min_pairs`` (2) or more pairs is ``ok``; one seen once is ``tentative``; one
seen only farther than ``confirm_max_m`` is ``far`` (its position and σ are kept, but at that
range a stereo fix's error is a few percent and an occasional bad disparity there is not
covered by its σ: such fixes make a second copy of a tree that the σ-gated merge cannot join). Two
trees are merged when they are within ``merge_max_m`` and ``merge_chi2`` (Mahalanobis with both
covariances) of each other and were never seen in the same pair, so no tree is counted twice.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..tracking import TrackOptions, Tracks, track
from .graph import GraphOptions, build_graph, range_scale_sigma
from .occlusion import with_width_check
from .rows import RowsResult, fit_rows, inventory
from .shared import with_shared_errors
from .solve import read_estimate, solve, with_scale_uncertainty

__all__ = ["MapOptions", "MapTree", "MapPose", "TreeMap", "build_map", "fuse_diameters", "merge_duplicates"]


@dataclass(frozen=True)
class MapOptions:
    """Tuning of :func:`build_map`; ``method`` is ``isam2`` (default) or ``lm``. The default
    ``graph.range_scale_sigma`` is :func:`~stereoloc.mapping.graph.range_scale_sigma` of a rig
    without a calibration block (locate's part only): pass the rig's for a calibrated rig.
    ``width_check``: inflate the σ of partly hidden observations, boxes narrower than their tree
    (:mod:`stereoloc.mapping.occlusion`); ``scatter_gate``: the χ² quantile above which a tree's
    excess scatter is added to its σ as an error its observations share
    (:func:`stereoloc.mapping.shared.excess_scatter`), None: not at all; ``band_gate``: the
    two-sided Student-t quantile beyond which a tree's mean band offset is added to its σ along
    its rays as an error its observations share (:func:`stereoloc.mapping.shared.band_offset_bias`),
    None: not at all."""

    track: TrackOptions = field(default_factory=TrackOptions)
    graph: GraphOptions = field(default_factory=lambda: GraphOptions(range_scale_sigma=range_scale_sigma()))
    method: str = "isam2"
    min_pairs: int = 2
    merge_max_m: float = 1.0
    merge_chi2: float = 13.8
    merge_floor_m: float = 0.05
    rows_ransac_m: float = 0.3
    confirm_max_m: float = 12.0
    width_check: bool = True
    scatter_gate: float | None = 0.95
    band_gate: float | None = 0.95


@dataclass(frozen=True)
class MapTree:
    """One tree of the map (a row of trees.csv); positions are the trunk axis in M."""

    tree_id: int
    row: str
    x_m: float
    z_m: float
    sigma_x_m: float
    sigma_z_m: float
    cov_xz_m2: float
    diameter_m: float
    sigma_diameter_m: float
    observations: int
    first_image: str
    last_image: str
    status: str


@dataclass(frozen=True)
class MapPose:
    """One pair's pose (a row of trajectory.csv): the left camera's foot point in M."""

    image: str
    x_m: float
    z_m: float
    heading_deg: float
    sigma_x_m: float
    sigma_z_m: float
    sigma_heading_deg: float
    status: str


@dataclass(frozen=True, eq=False)
class TreeMap:
    """The result of :func:`build_map`.

    trees : tuple of MapTree (ids 1.. in order of first sight)
    trajectory : tuple of MapPose, one per input pair
    tree_of_fix : tuple of dict, per pair ``{fix index: tree_id}``
    rows : RowsResult
    inventory : dict (see :func:`stereoloc.mapping.rows.inventory`)
    """

    trees: tuple
    trajectory: tuple
    tree_of_fix: tuple
    rows: RowsResult
    inventory: dict


def fuse_diameters(tree_ids, diam, sigma, n_trees):
    """Inverse-variance mean diameter per tree and its σ (NaN without a finite observation)."""
    ids = np.asarray(tree_ids, int)
    d, s = np.asarray(diam, float), np.asarray(sigma, float)
    good = np.isfinite(d) & np.isfinite(s) & (s > 0)
    w = np.zeros(len(d))
    w[good] = 1.0 / s[good] ** 2
    sw = np.bincount(ids, weights=w, minlength=n_trees)
    swd = np.bincount(ids, weights=w * np.where(good, d, 0.0), minlength=n_trees)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sw > 0, swd / sw, np.nan), np.where(sw > 0, 1.0 / np.sqrt(sw), np.nan)


def merge_duplicates(tracks: Tracks, tree_xz, tree_cov, *, max_m: float, chi2: float,
                     floor_m: float = 0.0) -> tuple[Tracks, int]:
    """Merge trees that are one tree (close within their σ, never seen in the same pair).

    ``floor_m``: isotropic σ added to the pair's covariance (a tree first seen far away and
    tracked apart carries a bias its σ does not show)."""
    n = tracks.n_trees
    seen_with = [set() for _ in range(n)]
    for ids in tracks.tree_of:
        s = set(int(j) for j in ids if j >= 0)
        for j in s:
            seen_with[j] |= s
    parent = list(range(n))

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    good = np.all(np.isfinite(tree_xz), axis=1)
    order = np.argsort(tree_xz[:, 1]) if n else np.zeros(0, int)
    merged = 0
    for ia, a in enumerate(order):
        if not good[a]:
            continue
        for b in order[ia + 1:]:
            if tree_xz[b, 1] - tree_xz[a, 1] > max_m:
                break
            if not good[b] or np.linalg.norm(tree_xz[a] - tree_xz[b]) > max_m:
                continue
            ra, rb = root(int(a)), root(int(b))
            if ra == rb or rb in seen_with[ra] or ra in seen_with[rb]:
                continue
            r = tree_xz[a] - tree_xz[b]
            c = tree_cov[a] + tree_cov[b] + floor_m ** 2 * np.eye(2)
            if not np.all(np.isfinite(c)) or float(r @ np.linalg.solve(c, r)) > chi2:
                continue
            parent[rb] = ra
            seen_with[ra] |= seen_with[rb]
            merged += 1
    if not merged:
        return tracks, 0
    roots = np.array([root(j) for j in range(n)])
    uniq, new = np.unique(roots, return_inverse=True)
    tree_of = tuple(np.where(ids >= 0, new[np.clip(ids, 0, None)], -1) for ids in tracks.tree_of)
    return replace(tracks, tree_of=tree_of, n_trees=int(len(uniq))), merged


def _solve(pairs, tracks, odometry, opts: MapOptions):
    problem = build_graph(pairs, tracks, odometry=odometry, options=opts.graph)
    return problem, read_estimate(problem, solve(problem, method=opts.method))


def build_map(pairs, *, odometry=None, options: MapOptions | None = None, names=None) -> TreeMap:
    """The tree map of a drive from each pair's observations (None for a failed pair).

    ``odometry``: per pair the relative motion from the previous pair, or None (see
    :func:`stereoloc.tracking.track`); ``names``: per pair its image name (default: the
    observations' ``image``; "" for a failed pair).
    """
    opts = options or MapOptions()
    if names is None:
        names = [p.image if p is not None else "" for p in pairs]

    def checked(tr):
        """The observations with the width check against the trees of ``tr``."""
        return with_width_check(pairs, tr.tree_of, tr.n_trees) if opts.width_check else pairs

    tracks = track(pairs, odometry=odometry, options=opts.track)
    obs = checked(tracks)
    problem, est = _solve(obs, tracks, odometry, opts)
    tracks2, merged = merge_duplicates(tracks, est.tree_xz, est.tree_cov, max_m=opts.merge_max_m,
                                       chi2=opts.merge_chi2, floor_m=opts.merge_floor_m)
    if merged:
        tracks = replace(tracks2, poses=np.where(np.isfinite(est.poses), est.poses, tracks.poses))
        obs = checked(tracks)
        problem, est = _solve(obs, tracks, odometry, opts)
    # the merge above compares nearby trees (a common scale error cancels, and so does a trunk's
    # own error for two copies of one tree); the map's σ carry both
    if opts.graph.shared_errors:
        est = with_shared_errors(est, obs, tracks.tree_of, scatter_gate=opts.scatter_gate,
                                 band_gate=opts.band_gate)
    est = with_scale_uncertainty(est, problem.range_scale_sigma)
    return _read_map(obs, tracks, problem, est, opts, list(names))


def _read_map(pairs, tracks, problem, est, opts: MapOptions, names) -> TreeMap:
    t = problem.n_trees
    n_pairs_seen = np.zeros(t, int)
    first, last = np.full(t, -1), np.full(t, -1)
    diam_i, diam, sdiam = [], [], []
    near = np.full(t, np.inf)
    for i, obs in enumerate(pairs):
        if obs is None:
            continue
        ids = tracks.tree_of[i]
        for k, j in enumerate(ids):
            if j < 0:
                continue
            n_pairs_seen[j] += 1
            near[j] = min(near[j], float(obs.range_m[k]))
            first[j] = i if first[j] < 0 else first[j]
            last[j] = i
            diam_i.append(j)
            diam.append(obs.diameter_m[k])
            sdiam.append(obs.sigma_diameter_m[k])
    d_f, s_f = fuse_diameters(diam_i, diam, sdiam, t)
    # ids 1.. in order of first sight; a landmark that ended up without observations is dropped
    order = [j for j in np.argsort(first, kind="stable") if first[j] >= 0]
    new_id = {int(j): k + 1 for k, j in enumerate(order)}
    ok = (n_pairs_seen >= opts.min_pairs) & (near <= opts.confirm_max_m)
    status = np.where(n_pairs_seen < opts.min_pairs, "tentative", np.where(ok, "ok", "far"))
    rows = fit_rows(est.tree_xz, ok, est.poses, ransac_m=opts.rows_ransac_m)
    trees = []
    for j in order:
        c = est.tree_cov[j]
        trees.append(MapTree(tree_id=new_id[int(j)], row=str(rows.labels[j]), x_m=float(est.tree_xz[j, 0]),
                             z_m=float(est.tree_xz[j, 1]), sigma_x_m=float(math.sqrt(c[0, 0])),
                             sigma_z_m=float(math.sqrt(c[1, 1])), cov_xz_m2=float(c[0, 1]),
                             diameter_m=float(d_f[j]), sigma_diameter_m=float(s_f[j]),
                             observations=int(n_pairs_seen[j]), first_image=names[first[j]],
                             last_image=names[last[j]], status=str(status[j])))
    traj = []
    for i, obs in enumerate(pairs):
        p, c = est.poses[i], est.pose_cov[i]
        st = "failed" if obs is None else ("ok" if tracks.motion_status[i] in ("ok", "first") else
                                            tracks.motion_status[i])
        traj.append(MapPose(image=names[i], x_m=float(p[0]), z_m=float(p[1]), heading_deg=math.degrees(p[2]),
                            sigma_x_m=float(math.sqrt(c[0, 0])), sigma_z_m=float(math.sqrt(c[1, 1])),
                            sigma_heading_deg=math.degrees(math.sqrt(c[2, 2])), status=st))
    tree_of_fix = []
    for i, obs in enumerate(pairs):
        if obs is None:
            tree_of_fix.append({})
            continue
        tree_of_fix.append({int(obs.fix_index[k]): new_id[int(j)] for k, j in enumerate(tracks.tree_of[i])
                            if j >= 0})
    labels = np.array([tr.row for tr in trees], dtype=object)
    inv = inventory(labels, [tr.diameter_m for tr in trees], [tr.status == "ok" for tr in trees])
    return TreeMap(tuple(trees), tuple(traj), tuple(tree_of_fix), rows, inv)
