"""A tree map against a survey: per-tree errors, missed, duplicated and false trees.

The map is what ``stereoloc map`` writes (``trees.csv``: one tree per row, its trunk axis on the
ground in the map frame M with its σ); the survey is the trees' positions measured by a total
station or RTK (ids optional). They are matched **by position**: an optimal one-to-one
assignment (:func:`stereoloc.evaluation.assign_gated`) of the map's ``ok`` trees to the surveyed
trees within a gate (0.25 m by default). Then every map tree left over is classified:

- **duplicate**: a surveyed tree that is already matched lies within its *region* (the gate, or
  3 σ of the map tree: Mahalanobis distance <= 3 with its ``sigma_x_m, sigma_z_m``): the map has
  that tree twice;
- **mislocated**: the nearest surveyed tree in its region is unmatched (the map has the tree,
  but farther off than the gate);
- **false**: no surveyed tree within its region, ``max(gate, 3 σ)``: a tree that is not there.

Surveyed trees without a match are **missed**. Map trees whose ``status`` is not ``ok``
(``tentative``: seen once) are left out and counted by status.

When the survey is in another frame (RTK easting/northing, a total station's own axes),
:func:`align_survey` finds the rigid 2D motion ``T2_map_survey`` first: candidate motions from
pairs of trees whose spacings agree (RANSAC-like, every candidate scored by the trees it brings
within the gate), then least squares on the matched trees weighted by the map's 1/σ², iterated
with the matching and robust to outliers (Huber weights on the σ-normalised residuals). When
another distinct motion fits nearly as well (a regular grid, one straight row), the alignment
says it is ambiguous. Only rotation and translation: a survey in another scale or handedness
is a different problem (a wrong unit or a mirrored axis) and is not hidden.

Stages::

    match_trees(survey, trees, gate_m) -> TreeMatching
    align_survey(survey, trees, gate_m) -> Alignment
    evaluate_map(survey, trees, gate_m=0.25, align=False) -> MapReport
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from .errors import ValidationError
from .evaluation import assign_gated

__all__ = [
    "DEFAULT_MAP_GATE_M",
    "REGION_SIGMAS",
    "SurveyTree",
    "MapTree",
    "TreeMatching",
    "TreeError",
    "Alignment",
    "MapReport",
    "match_trees",
    "align_survey",
    "se2_fit",
    "evaluate_map",
]

#: Gate of the matching: a map tree farther than this from a surveyed tree is not that tree.
#: Trunks stand 1.4 - 2 m apart in a row; the map's errors are centimetres.
DEFAULT_MAP_GATE_M = 0.25
#: A map tree "has a true tree nearby" within max(gate, REGION_SIGMAS σ).
REGION_SIGMAS = 3.0
OK = "ok"
#: The row of a tree that has none, in the counts per row.
NO_ROW = "(no row)"
_NAN = float("nan")


@dataclass(frozen=True)
class SurveyTree:
    """A surveyed tree: trunk axis at ``(x_m, z_m)`` in the survey's frame; ``id``, ``row`` and
    ``diameter_m`` when the survey gives them; ``line`` in the file, for messages."""

    x_m: float
    z_m: float
    id: str | None = None
    row: str | None = None
    diameter_m: float = _NAN
    line: int | None = None

    @property
    def label(self) -> str:
        return self.id if self.id is not None else f"line {self.line}" if self.line else "?"


@dataclass(frozen=True)
class MapTree:
    """A tree of the map (a row of ``trees.csv``): trunk axis ``(x_m, z_m)`` in M with its 1-σ
    ``sigma_x_m, sigma_z_m`` (NaN when unknown), ``diameter_m``, ``observations`` (pairs it was
    seen in), ``status`` (``ok`` or why not)."""

    x_m: float
    z_m: float
    tree_id: str | None = None
    row: str | None = None
    sigma_x_m: float = _NAN
    sigma_z_m: float = _NAN
    diameter_m: float = _NAN
    sigma_diameter_m: float = _NAN
    observations: int = 0
    status: str = OK
    line: int | None = None

    @property
    def label(self) -> str:
        return self.tree_id if self.tree_id is not None else f"line {self.line}" if self.line else "?"


@dataclass(frozen=True)
class TreeMatching:
    """The outcome of :func:`match_trees`: ``pairs`` = (survey index, map index, distance) in
    survey order; ``duplicates`` / ``mislocated`` = (map index, survey index) of the nearest
    surveyed tree; ``false`` = map indices; ``missed`` = survey indices; ``excluded`` = map trees
    left out, by status. Map indices point into the full ``trees`` list."""

    pairs: tuple[tuple[int, int, float], ...]
    missed: tuple[int, ...]
    duplicates: tuple[tuple[int, int], ...]
    mislocated: tuple[tuple[int, int], ...]
    false: tuple[int, ...]
    excluded: dict[str, int] = field(default_factory=dict)
    gate_m: float = DEFAULT_MAP_GATE_M


@dataclass(frozen=True)
class TreeError:
    """One row of the per-tree table (survey minus nothing: ``dx_m = x_map - x_survey`` in M).

    ``err_over_sigma`` = ``sqrt(((dx/σx)^2 + (dz/σz)^2) / 2)``, the per-axis RMS of the
    normalised error: about 1 for a map whose σ are right."""

    survey_id: str | None
    tree_id: str | None
    row: str | None
    x_survey_m: float
    z_survey_m: float
    x_map_m: float
    z_map_m: float
    dx_m: float
    dz_m: float
    error_m: float
    sigma_x_m: float
    sigma_z_m: float
    err_over_sigma: float
    observations: int
    diameter_survey_m: float = _NAN
    diameter_map_m: float = _NAN
    diameter_error_m: float = _NAN


@dataclass(frozen=True)
class Alignment:
    """A rigid 2D motion from the survey's frame into M: ``p_map = R(angle) p_survey + t``.

    ``T2_map_survey`` : (3, 3) float, homogeneous; ``inliers`` = matched trees it was fitted to;
    ``rms_residual_m`` their RMS distance after the fit; ``iterations`` of match + fit.
    ``ambiguous``: another distinct motion (the runner-up, with ``runner_up_inliers`` and
    ``runner_up_rms_m``) fits nearly as well, so the alignment cannot be trusted."""

    T2_map_survey: np.ndarray
    angle_deg: float
    tx_m: float
    tz_m: float
    inliers: int
    rms_residual_m: float
    iterations: int
    ambiguous: bool = False
    runner_up_inliers: int = 0
    runner_up_rms_m: float = _NAN

    def apply(self, xz: np.ndarray) -> np.ndarray:
        """(N, 2) survey points -> (N, 2) points in M."""
        p = np.asarray(xz, dtype=float).reshape(-1, 2)
        return p @ self.T2_map_survey[:2, :2].T + self.T2_map_survey[:2, 2]

    def to_dict(self) -> dict:
        return {"angle_deg": self.angle_deg, "tx_m": self.tx_m, "tz_m": self.tz_m,
                "inliers": self.inliers, "rms_residual_m": self.rms_residual_m,
                "iterations": self.iterations, "ambiguous": self.ambiguous,
                "runner_up_inliers": self.runner_up_inliers, "runner_up_rms_m": self.runner_up_rms_m,
                "T2_map_survey": np.asarray(self.T2_map_survey).tolist()}


@dataclass(frozen=True)
class MapReport:
    """What ``stereoloc report --map`` prints. :meth:`to_dict` is its JSON
    ``{"summary", "rows", "rows_by_row", "missed", "duplicates", "mislocated", "false", "alignment"}``."""

    rows: tuple[TreeError, ...]
    summary: dict
    by_row: tuple[dict, ...]
    missed: tuple[dict, ...]
    duplicates: tuple[dict, ...]
    mislocated: tuple[dict, ...]
    false: tuple[dict, ...]
    matching: TreeMatching
    alignment: Alignment | None = None

    def to_dict(self) -> dict:
        return {"summary": dict(self.summary), "rows": [asdict(r) for r in self.rows],
                "rows_by_row": [dict(r) for r in self.by_row],
                "missed": list(self.missed), "duplicates": list(self.duplicates),
                "mislocated": list(self.mislocated), "false": list(self.false),
                "alignment": None if self.alignment is None else self.alignment.to_dict()}


# -- matching ----------------------------------------------------------------------------------
def _xy(items) -> np.ndarray:
    return np.array([[t.x_m, t.z_m] for t in items], dtype=float).reshape(-1, 2)


def _mahalanobis(d: np.ndarray, sx: float, sz: float) -> np.ndarray:
    """(K, 2) offsets -> (K,) Mahalanobis distances with a diagonal σ (inf when σ unknown)."""
    if not (math.isfinite(sx) and math.isfinite(sz) and sx > 0 and sz > 0):
        return np.full(len(d), np.inf)
    return np.hypot(d[:, 0] / sx, d[:, 1] / sz)


def _check_gate(gate_m: float) -> None:
    if not (isinstance(gate_m, (int, float)) and math.isfinite(gate_m) and gate_m > 0):
        raise ValidationError(f"must be a positive distance, got {gate_m!r}", field="gate_m")


def _valid(trees: Sequence[MapTree]) -> tuple[list[int], dict[str, int]]:
    keep, excluded = [], Counter()
    for i, t in enumerate(trees):
        status = (t.status or OK).strip()
        if status != OK:
            excluded[status] += 1
        elif not (math.isfinite(t.x_m) and math.isfinite(t.z_m)):
            excluded["no_position"] += 1
        else:
            keep.append(i)
    return keep, dict(sorted(excluded.items()))


def match_trees(survey: Sequence[SurveyTree], trees: Sequence[MapTree], *,
                gate_m: float = DEFAULT_MAP_GATE_M, survey_xz: np.ndarray | None = None) -> TreeMatching:
    """Match the map's ``ok`` trees to the surveyed ones and classify the rest (module docstring).

    Parameters
    ----------
    survey : sequence of SurveyTree
    trees : sequence of MapTree
    gate_m : float
        Largest distance of a matched pair, m.
    survey_xz : (N, 2) float, optional
        The survey's positions in M when they differ from the trees' own (after an alignment).
    """
    from scipy.spatial import cKDTree

    _check_gate(gate_m)
    S = _xy(survey) if survey_xz is None else np.asarray(survey_xz, dtype=float).reshape(-1, 2)
    valid, excluded = _valid(trees)
    M = _xy([trees[i] for i in valid])
    kd_survey = cKDTree(S) if len(S) else None
    matched_survey: dict[int, int] = {}          # survey index -> index into valid
    pairs: tuple = ()
    if len(S) and len(M):
        # Only trees with a partner within the gate enter the assignment (a whole block surveyed
        # and a short drive mapped stay cheap).
        d, _ = cKDTree(M).query(S, distance_upper_bound=gate_m)
        si = np.flatnonzero(np.isfinite(d))
        mj = np.flatnonzero(np.isfinite(kd_survey.query(M, distance_upper_bound=gate_m)[0]))
        if si.size and mj.size:
            cost = np.linalg.norm(S[si][:, None, :] - M[mj][None, :, :], axis=2)
            r, k = assign_gated(cost, gate_m)
            matched_survey = {int(si[i]): int(mj[j]) for i, j in zip(r, k)}
            pairs = tuple((i, valid[j], float(np.hypot(*(S[i] - M[j]))))
                          for i, j in sorted(matched_survey.items()))
    used = set(matched_survey.values())
    duplicates, mislocated, false = [], [], []
    for j, mi in enumerate(valid):
        if j in used:
            continue
        t = trees[mi]
        sig = max(t.sigma_x_m, t.sigma_z_m) if t.sigma_x_m > 0 and t.sigma_z_m > 0 else 0.0
        cand = np.asarray(kd_survey.query_ball_point(M[j], max(gate_m, REGION_SIGMAS * sig)), dtype=int) \
            if kd_survey is not None else np.zeros(0, int)
        d = S[cand] - M[j]
        dist = np.hypot(d[:, 0], d[:, 1])
        inside = (dist <= gate_m) | (_mahalanobis(d, t.sigma_x_m, t.sigma_z_m) <= REGION_SIGMAS)
        if not inside.any():
            false.append(mi)
            continue
        near = int(cand[np.flatnonzero(inside)[np.argmin(dist[inside])]])
        (duplicates if near in matched_survey else mislocated).append((mi, near))
    missed = tuple(i for i in range(len(S)) if i not in matched_survey)
    return TreeMatching(pairs, missed, tuple(duplicates), tuple(mislocated), tuple(false), excluded,
                        float(gate_m))


# -- alignment ---------------------------------------------------------------------------------
def se2_fit(src_xz: np.ndarray, dst_xz: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted least-squares rigid 2D motion ``dst ≈ R src + t`` (Kabsch/Umeyama without scale).

    Parameters
    ----------
    src_xz, dst_xz : (N, 2) float, N >= 2
    weights : (N,) float >= 0, optional

    Returns
    -------
    (3, 3) float: ``T2_dst_src``, homogeneous.
    """
    a = np.asarray(src_xz, dtype=float).reshape(-1, 2)
    b = np.asarray(dst_xz, dtype=float).reshape(-1, 2)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=float)
    if len(a) < 2 or len(a) != len(b) or w.sum() <= 0:
        raise ValidationError(f"need >= 2 weighted point pairs, got {len(a)}", field="se2_fit")
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    H = ((a - ca) * w[:, None]).T @ (b - cb)
    # 2D: the best rotation angle in closed form (no reflection possible).
    ang = math.atan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    c, s = math.cos(ang), math.sin(ang)
    R = np.array([[c, -s], [s, c]])
    T = np.eye(3)
    T[:2, :2] = R
    T[:2, 2] = cb - R @ ca
    return T


# In the alignment helpers below, ``T`` is one 3x3 ``T2_map_survey`` (a survey (x, z) -> the map's
# frame, as Alignment.T2_map_survey), ``Ts`` an (H, 3, 3) stack of candidate ones; ``S`` and ``M``
# are the survey's and the map's (N, 2) tree positions in metres. The short names keep the
# batched array expressions readable.
def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``p`` (N, 2) moved by the 2D transform ``T`` (3, 3)."""
    return p @ T[:2, :2].T + T[:2, 2]


#: Longest tree pair a candidate motion is made from (a few plant spacings, a row or two across).
_PAIR_MAX_M = 15.0
#: Map tree pairs tried, and candidate motions scored at most (each map pair gives one motion
#: per survey pair of the same spacing, in both orientations).
_MAP_PAIRS = 200
_MAX_HYPOTHESES = 20_000
#: Candidates are first scored on this many map trees, and the best _FULL_SCORE on all of them.
_PROBE_TREES = 24
_FULL_SCORE = 500


def _close_pairs(P: np.ndarray, gate_m: float):
    """Index pairs (i < j) of points between 2 gates and ``_PAIR_MAX_M`` apart, and their lengths:
    long enough to fix the angle, short enough to lie inside both the map and the survey."""
    from scipy.spatial import cKDTree

    ij = cKDTree(P).query_pairs(_PAIR_MAX_M, output_type="ndarray").reshape(-1, 2)
    length = np.linalg.norm(P[ij[:, 0]] - P[ij[:, 1]], axis=1)
    keep = length >= 2 * gate_m
    return ij[keep], length[keep]


def _motions_from_pairs(src0, src1, dst0, dst1) -> np.ndarray:
    """(H, 3, 3) rigid motions taking each src segment onto its dst segment (the 2-point least
    squares: the directions aligned, the midpoints on each other)."""
    ds, dd = src1 - src0, dst1 - dst0
    ang = np.arctan2(dd[:, 1], dd[:, 0]) - np.arctan2(ds[:, 1], ds[:, 0])
    c, s = np.cos(ang), np.sin(ang)
    ms, md = 0.5 * (src0 + src1), 0.5 * (dst0 + dst1)
    T = np.zeros((len(ang), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1], T[:, 2, 2] = c, -s, s, c, 1.0
    T[:, 0, 2] = md[:, 0] - (c * ms[:, 0] - s * ms[:, 1])
    T[:, 1, 2] = md[:, 1] - (s * ms[:, 0] + c * ms[:, 1])
    return T


def _candidates(S: np.ndarray, M: np.ndarray, gate_m: float, rng, max_hypotheses: int):
    """Candidate motions survey -> map, from map tree pairs and survey tree pairs of the same
    spacing (within a gate); yields (H, 3, 3) batches."""
    m_ij, _ = _close_pairs(M, gate_m)
    s_ij, s_len = _close_pairs(S, gate_m)
    if not len(m_ij) or not len(s_ij):
        return
    m_ij = m_ij[rng.permutation(len(m_ij))[:_MAP_PAIRS]]
    order = np.argsort(s_len)
    s_sorted = s_len[order]
    total = 0
    for a, b in m_ij:
        length = float(np.linalg.norm(M[a] - M[b]))
        lo, hi = np.searchsorted(s_sorted, [length - gate_m, length + gate_m])
        if hi <= lo:
            continue
        cand = s_ij[order[lo:hi]]
        s0 = np.concatenate([cand[:, 0], cand[:, 1]])     # both orientations of each survey pair
        s1 = np.concatenate([cand[:, 1], cand[:, 0]])
        n = len(s0)
        yield _motions_from_pairs(S[s0], S[s1], np.broadcast_to(M[a], (n, 2)), np.broadcast_to(M[b], (n, 2)))
        total += n
        if total >= max_hypotheses:
            break


def _score(Ts: np.ndarray, M: np.ndarray, kd_survey, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per motion: map trees with a surveyed tree within the gate, and their summed squared gaps
    (the map moved into the survey's frame: the map is usually the smaller set)."""
    counts, sums = [], []
    step = max(1, 2_000_000 // max(len(M), 1))
    for k in range(0, len(Ts), step):
        T = Ts[k:k + step]
        R, t = T[:, :2, :2], T[:, :2, 2]
        P = np.einsum("hji,hnj->hni", R, M[None, :, :] - t[:, None, :])      # R^T (m - t)
        d, _ = kd_survey.query(P.reshape(-1, 2), distance_upper_bound=gate_m)
        d = d.reshape(len(T), len(M))
        hit = np.isfinite(d)
        counts.append(hit.sum(axis=1))
        sums.append(np.where(hit, d * d, 0.0).sum(axis=1))
    return np.concatenate(counts), np.concatenate(sums)


def _gated_pairs(T: np.ndarray, S: np.ndarray, M: np.ndarray, kd_map, gate_m: float):
    """Optimal gated assignment of the survey moved by ``T`` to the map; only trees that have a
    partner within the gate enter the cost matrix (a survey of a whole block stays cheap)."""
    P = _apply(T, S)
    d, _ = kd_map.query(P, distance_upper_bound=gate_m)
    si = np.flatnonzero(np.isfinite(d))
    if si.size == 0:
        return si, si
    near = sorted({j for lst in kd_map.query_ball_point(P[si], gate_m) for j in lst})
    mj = np.asarray(near, dtype=int)
    r, k = assign_gated(np.linalg.norm(P[si][:, None, :] - M[mj][None, :, :], axis=2), gate_m)
    return si[r], mj[k]


def _refine(T: np.ndarray, S, M, kd_map, gate_m: float, max_iterations: int, w_map: np.ndarray):
    """Match + robust weighted least squares until the motion stops moving:
    ``(T, inliers, rms, iterations)``. ``w_map`` (per map tree, 1/σ² up to a factor) lets the
    well-placed trees weigh more; Huber weights on the σ-normalised residuals damp the rest."""
    it = 0
    for it in range(1, max_iterations + 1):
        r, k = _gated_pairs(T, S, M, kd_map, gate_m)
        if len(r) < 2:
            break
        w = w_map[k].copy()
        for _ in range(5):
            T_new = se2_fit(S[r], M[k], w)
            res = np.linalg.norm(_apply(T_new, S[r]) - M[k], axis=1) * np.sqrt(w_map[k])
            delta = max(1.4826 * float(np.median(res)), 1e-9)
            w = w_map[k] * np.where(res <= delta, 1.0, delta / np.maximum(res, 1e-300))
        moved = np.abs(T_new - T).max()
        T = T_new
        if moved < 1e-9:
            break
    r, k = _gated_pairs(T, S, M, kd_map, gate_m)
    res = np.linalg.norm(_apply(T, S[r]) - M[k], axis=1)
    return T, int(len(r)), float(np.sqrt(np.mean(res ** 2))) if len(res) else _NAN, it


#: Distinct candidate motions refined before choosing (the best raw score can be a neighbour
#: of the right motion, one plant spacing along the row).
_REFINED_CANDIDATES = 6


def _distinct(Ta: np.ndarray, Tb: np.ndarray, M: np.ndarray, gate_m: float) -> bool:
    """Two motions differ when they put some map tree's survey partner more than a gate apart."""
    Pa = (M - Ta[:2, 2]) @ Ta[:2, :2]          # map -> survey under the inverse motions
    Pb = (M - Tb[:2, 2]) @ Tb[:2, :2]
    return bool(np.max(np.linalg.norm(Pa - Pb, axis=1)) > gate_m)


def align_survey(survey: Sequence[SurveyTree], trees: Sequence[MapTree], *,
                 gate_m: float = DEFAULT_MAP_GATE_M, rng=None, max_hypotheses: int = _MAX_HYPOTHESES,
                 max_iterations: int = 20) -> Alignment:
    """The rigid 2D motion from the survey's frame into M (see the module docstring).

    Candidate motions (from tree pairs of equal spacing) are scored by the map trees they bring
    within the gate of a surveyed tree; the best few distinct ones are refined, and the one with
    the most trees and then the smallest residual wins. When another distinct motion fits almost
    as well (a regular grid, a single straight row), :attr:`Alignment.ambiguous` is set.

    Raises
    ------
    ValidationError
        When fewer than 2 ``ok`` map trees or surveyed trees are given, or no motion brings at
        least 2 trees within the gate.
    """
    from scipy.spatial import cKDTree

    _check_gate(gate_m)
    rng = np.random.default_rng(0) if rng is None else rng
    S = _xy(survey)
    valid, _ = _valid(trees)
    M = _xy([trees[i] for i in valid])
    if len(S) < 2 or len(M) < 2:
        raise ValidationError(f"aligning needs >= 2 surveyed and >= 2 ok map trees, got {len(S)} and "
                              f"{len(M)}", field="--align")
    kd_map, kd_survey = cKDTree(M), cKDTree(S)
    var = np.array([trees[i].sigma_x_m ** 2 + trees[i].sigma_z_m ** 2 for i in valid], dtype=float)
    known = np.isfinite(var) & (var > 0)
    # 1/σ² relative to the median tree; trees without σ count as a median one.
    ref = float(np.median(var[known])) if known.any() else 1.0
    w_map = np.where(known, ref / np.where(known, var, 1.0), 1.0)
    batches = list(_candidates(S, M, gate_m, rng, max_hypotheses))
    Ts = np.concatenate(batches) if batches else np.zeros((0, 3, 3))
    if len(Ts) > _FULL_SCORE and len(M) > _PROBE_TREES:
        # Coarse to fine: every candidate on a sample of the map's trees, the best on all.
        probe = M[rng.choice(len(M), size=_PROBE_TREES, replace=False)]
        c, q = _score(Ts, probe, kd_survey, gate_m)
        Ts = Ts[np.lexsort((np.arange(len(Ts)), q, -c))[:_FULL_SCORE]]
    counts, sums = _score(Ts, M, kd_survey, gate_m) if len(Ts) else (np.zeros(0, int), np.zeros(0))
    rank = np.lexsort((np.arange(len(Ts)), sums, -counts))
    scored = [(-int(counts[h]), float(sums[h]), int(h), Ts[h]) for h in rank[:2000]]
    if not scored or -scored[0][0] < 2:
        raise ValidationError("no rigid motion brings 2 or more surveyed trees within the gate of "
                              "map trees; are both in metres, with x right and z forward (or "
                              "easting/northing)?", field="--align")
    picked: list[np.ndarray] = []
    for n, _, _, T in scored:
        if -n < 2 or len(picked) == _REFINED_CANDIDATES:
            break
        if all(_distinct(T, P, M, gate_m) for P in picked):
            picked.append(T)
    refined = []
    for T in picked:
        T2, n, rms, it = _refine(T, S, M, kd_map, gate_m, max_iterations, w_map)
        if all(_distinct(T2, R[0], M, gate_m) for R in refined):
            refined.append((T2, n, rms, it))
    refined.sort(key=lambda x: (-x[1], x[2]))
    T, n, rms, it = refined[0]
    runner = refined[1] if len(refined) > 1 else None
    # "Almost as well": nearly as many trees, and a residual not clearly worse than the best's.
    ambiguous = runner is not None and runner[1] >= 0.9 * n and runner[2] <= 2.0 * rms + 0.005
    return Alignment(T, math.degrees(math.atan2(T[1, 0], T[0, 0])), float(T[0, 2]), float(T[1, 2]),
                     n, rms, it, ambiguous=bool(ambiguous),
                     runner_up_inliers=runner[1] if runner else 0,
                     runner_up_rms_m=runner[2] if runner else _NAN)


# -- the report --------------------------------------------------------------------------------
def _rms(a) -> float:
    a = np.asarray(list(a), dtype=float)
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else _NAN


def _mean(a) -> float:
    a = np.asarray(list(a), dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else _NAN


def _tree_rows(survey, trees, S, m: TreeMatching) -> list[TreeError]:
    rows = []
    for i, j, dist in m.pairs:
        s, t = survey[i], trees[j]
        dx, dz = t.x_m - S[i, 0], t.z_m - S[i, 1]
        nerr = (math.sqrt(((dx / t.sigma_x_m) ** 2 + (dz / t.sigma_z_m) ** 2) / 2)
                if t.sigma_x_m > 0 and t.sigma_z_m > 0 else _NAN)      # NaN σ compares False
        rows.append(TreeError(
            survey_id=s.id, tree_id=t.tree_id, row=s.row if s.row is not None else t.row,
            x_survey_m=float(S[i, 0]), z_survey_m=float(S[i, 1]), x_map_m=t.x_m, z_map_m=t.z_m,
            dx_m=float(dx), dz_m=float(dz), error_m=dist, sigma_x_m=t.sigma_x_m, sigma_z_m=t.sigma_z_m,
            err_over_sigma=nerr, observations=t.observations, diameter_survey_m=s.diameter_m,
            diameter_map_m=t.diameter_m, diameter_error_m=t.diameter_m - s.diameter_m))
    return rows


def _by_row(survey, trees, m: TreeMatching) -> list[dict]:
    """Tree counts per row: surveyed, in the map (``ok``), matched."""
    rows: dict[str, dict] = {}

    def entry(name):
        name = name or NO_ROW
        return rows.setdefault(name, {"row": name, "surveyed": 0, "map_ok": 0, "matched": 0})

    for s in survey:
        entry(s.row)["surveyed"] += 1
    valid, _ = _valid(trees)
    for i in valid:
        entry(trees[i].row)["map_ok"] += 1
    for i, _, _ in m.pairs:
        entry(survey[i].row)["matched"] += 1
    return sorted(rows.values(), key=lambda r: r["row"])


def _summary(rows: list[TreeError], m: TreeMatching, n_survey: int, n_trees: int) -> dict:
    n_ok = len(m.pairs) + len(m.duplicates) + len(m.mislocated) + len(m.false)
    s = {
        "surveyed": n_survey, "map_trees": n_trees, "map_ok": n_ok,
        "matched": len(m.pairs), "missed": len(m.missed), "duplicates": len(m.duplicates),
        "duplicated_trees": len({i for _, i in m.duplicates}), "mislocated": len(m.mislocated),
        "false": len(m.false), "excluded": dict(m.excluded),
        "excluded_total": int(sum(m.excluded.values())), "gate_m": m.gate_m,
        "recall": len(m.pairs) / n_survey if n_survey else _NAN,
        "precision": len(m.pairs) / n_ok if n_ok else _NAN,
        "false_rate": len(m.false) / n_ok if n_ok else _NAN,
        "rms_error_m": _rms(r.error_m for r in rows),
        "mean_error_m": _mean(r.error_m for r in rows),
        "max_error_m": max((r.error_m for r in rows), default=_NAN),
        "rms_dx_m": _rms(r.dx_m for r in rows), "rms_dz_m": _rms(r.dz_m for r in rows),
        "bias_x_m": _mean(r.dx_m for r in rows), "bias_z_m": _mean(r.dz_m for r in rows),
        "rms_err_over_sigma": _rms(r.err_over_sigma for r in rows),
        "rms_diameter_error_m": _rms(r.diameter_error_m for r in rows),
    }
    return s


def evaluate_map(survey: Sequence[SurveyTree], trees: Sequence[MapTree], *,
                 gate_m: float = DEFAULT_MAP_GATE_M, align: bool = False,
                 survey_margin_m: float | None = None, rng=None) -> MapReport:
    """Match a map to a survey (after aligning the survey into M with ``align``) and tabulate.

    ``survey_margin_m``: leave out (count as ``outside``) the surveyed trees farther than this
    from every map tree, for a survey of a whole block and a drive through part of it.

    Raises
    ------
    ValidationError
        When the survey is empty, the gate or margin is not positive, or the alignment fails.
    """
    if not survey:
        raise ValidationError("the survey has no trees", field="truth")
    _check_gate(gate_m)
    if survey_margin_m is not None and not (math.isfinite(survey_margin_m) and survey_margin_m > 0):
        raise ValidationError(f"must be a positive distance, got {survey_margin_m!r}", field="survey_margin_m")
    alignment = align_survey(survey, trees, gate_m=gate_m, rng=rng) if align else None
    S = _xy(survey) if alignment is None else alignment.apply(_xy(survey))
    outside = 0
    if survey_margin_m is not None:
        from scipy.spatial import cKDTree

        placed = _xy([t for t in trees if math.isfinite(t.x_m) and math.isfinite(t.z_m)])
        d = (cKDTree(placed).query(S)[0] if len(placed) else np.full(len(S), np.inf))
        keep = np.flatnonzero(d <= survey_margin_m)
        outside = len(S) - len(keep)
        survey, S = [survey[i] for i in keep], S[keep]
    m = match_trees(survey, trees, gate_m=gate_m, survey_xz=S)
    rows = _tree_rows(survey, trees, S, m)
    summary = _summary(rows, m, len(survey), len(trees))
    summary["aligned"] = alignment is not None
    summary["alignment_ambiguous"] = bool(alignment is not None and alignment.ambiguous)
    summary["outside"] = outside
    summary["survey_margin_m"] = survey_margin_m

    def srec(i):
        s = survey[i]
        return {"survey_id": s.id, "row": s.row, "x_m": float(S[i, 0]), "z_m": float(S[i, 1]),
                "x_survey_m": s.x_m, "z_survey_m": s.z_m}

    def trec(j, i=None):
        t = trees[j]
        d = {"tree_id": t.tree_id, "row": t.row, "x_m": t.x_m, "z_m": t.z_m, "sigma_x_m": t.sigma_x_m,
             "sigma_z_m": t.sigma_z_m, "observations": t.observations}
        if i is not None:
            d.update(near_survey_id=survey[i].id,
                     distance_m=float(math.hypot(t.x_m - S[i, 0], t.z_m - S[i, 1])))
        return d

    return MapReport(tuple(rows), summary, tuple(_by_row(survey, trees, m)),
                     tuple(srec(i) for i in m.missed),
                     tuple(trec(j, i) for j, i in m.duplicates),
                     tuple(trec(j, i) for j, i in m.mislocated),
                     tuple(trec(j) for j in m.false), m, alignment)

