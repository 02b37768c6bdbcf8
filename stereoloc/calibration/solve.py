"""The solve: each camera alone, the stereo extrinsics, a joint refinement; outliers; the
distortion model.

Each time it runs (:func:`solve`):

1. each camera alone (``cv2.calibrateCameraExtended``, every corner it saw);
2. the stereo extrinsics with both intrinsics fixed (``cv2.stereoCalibrateExtended`` with
   ``CALIB_FIX_INTRINSIC``, corners seen in both images);
3. a joint refinement of everything (``CALIB_USE_INTRINSIC_GUESS``).

Single corners the detector misplaced (residual above 6 robust sigmas and 1 px, at most 20 %
of a view's corners) are dropped from both images of their view after the first solve.

Flags are always explicit (OpenCV 5 changed defaults): zero skew is imposed with
``CALIB_FIX_SKEW``; the distortion model adds its own flags (:data:`DISTORTION_FLAGS`).

Outliers: gross ones first (pairs whose two images disagree with the rig the other views agree
on: mislabelled or swapped files; see ``_prescreen``). Then, after each solve, every view's error
(the larger of its left and right RMS reprojection errors in the joint solution) is compared
with ``median + k * 1.4826 * MAD`` of all views' errors (k = :data:`OUTLIER_MAD_K`; at least
:data:`OUTLIER_MIN_EXCESS_PX` above the median and at least :data:`OUTLIER_FLOOR_PX`); the worst
view above it is dropped and the solve repeats until none is.

Distortion model ``"auto"``: the candidates of :data:`DISTORTION_CHOICES` are compared by
K-fold cross-validation over views (train on the other views, fit only the pose of each
held-out view, measure its reprojection RMS); the simplest model whose held-out RMS is within
:data:`MODEL_SELECTION_TOL` (and :data:`MODEL_SELECTION_MIN_GAIN_PX`) of the best wins.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..board import Board
from ..corners import CornerPair
from ..errors import CalibrationError
from ..rig import ImageSize

#: ``--distortion`` choices. ``k1k2``: k1 k2 p1 p2 (k3 held at 0); ``k1k2k3``: OpenCV's
#: 5-coefficient plumb-bob; ``rational``: k1..k6 p1 p2 (wide-angle lenses).
DISTORTION_CHOICES = ("auto", "k1k2", "k1k2k3", "rational")
_MODELS = ("k1k2", "k1k2k3", "rational")          # simplest first
DISTORTION_FLAGS = {"k1k2": ("CALIB_FIX_K3",), "k1k2k3": (), "rational": ("CALIB_RATIONAL_MODEL",)}
_ROS_MODEL = {"k1k2": "plumb_bob", "k1k2k3": "plumb_bob", "rational": "rational_polynomial"}
_N_DIST = {"k1k2": 5, "k1k2k3": 5, "rational": 8}

#: Fewest usable pairs the solve accepts, and fewer than which it warns.
MIN_PAIRS = 4
RECOMMENDED_PAIRS = 10
#: Fewest views for cross-validated model selection (below it ``auto`` takes ``k1k2``).
MIN_VIEWS_MODEL_SELECTION = 8
MODEL_SELECTION_FOLDS = 3
#: A more complex model must lower the held-out RMS by more than this fraction AND by more
#: than MODEL_SELECTION_MIN_GAIN_PX to be chosen: a gain of a thousandth of a pixel (far below
#: the corner noise) is what an over-fitted rational model with huge cancelling numerator and
#: denominator coefficients wins by on a few views, while a lens that needs the rational model
#: gains tenths of a pixel.
MODEL_SELECTION_TOL = 0.01
MODEL_SELECTION_MIN_GAIN_PX = 0.01

#: Outlier rule: ``error > median + OUTLIER_MAD_K * 1.4826 * MAD`` and
#: ``error > median + OUTLIER_MIN_EXCESS_PX``.
OUTLIER_MAD_K = 3.0
OUTLIER_MIN_EXCESS_PX = 0.1
#: A view whose error is below this is never an outlier: on clean images (median 0.06 px) a
#: 0.18 px view is "3 MAD above" yet harmless, and leaving it out only loses coverage.
OUTLIER_FLOOR_PX = 0.25
MAX_REJECTION_ROUNDS = 8
#: Single-corner outliers: residual above this many robust sigmas and above the minimum.
CORNER_OUTLIER_SIGMA = 6.0
CORNER_OUTLIER_MIN_PX = 1.0
CORNER_OUTLIER_MAX_FRACTION = 0.2
#: Gross-outlier pre-screen (see ``_prescreen``).
PRESCREEN_MAD_K = 10.0
PRESCREEN_RATIO = 10.0

#: Solver stopping criterion (count, eps).
CRITERIA = (100, 1e-12)


def _cv2():
    import cv2

    return cv2


def _flags(*names: str) -> int:
    cv2 = _cv2()
    f = 0
    for n in names:
        f |= getattr(cv2, n)
    return f


def _base_flags(model: str) -> int:
    return _flags("CALIB_FIX_SKEW", *DISTORTION_FLAGS[model])


def _criteria():
    cv2 = _cv2()
    return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, CRITERIA[0], CRITERIA[1])



@dataclass
class Solution:
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    rms: float
    per_view: np.ndarray            # (n, 2) RMS left/right
    n_common: np.ndarray            # (n,)
    rvecs: list
    tvecs: list
    std_left: np.ndarray
    std_right: np.ndarray
    mono_rms: tuple[float, float]
    rel_baselines: np.ndarray       # per-view baseline from the mono poses
    rel_R: list



# --------------------------------------------------------------------------------------
# solve
# --------------------------------------------------------------------------------------
def _obj(board: Board, ids: np.ndarray, points_board: np.ndarray | None = None) -> np.ndarray:
    pts = board.object_points() if points_board is None else points_board
    return np.ascontiguousarray(pts[ids].reshape(-1, 1, 3), dtype=np.float32)


def _img(uv: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(uv).reshape(-1, 1, 2), dtype=np.float32)


def _mono(board: Board, corners: list, size: ImageSize, model: str, points_board: np.ndarray | None = None):
    cv2 = _cv2()
    obj = [_obj(board, c.ids, points_board) for c in corners]
    img = [_img(c.uv_px) for c in corners]
    K = D = None
    flags = _base_flags(model)
    if points_board is not None:
        # a board that is not flat needs a starting guess: the flat board's solution
        _, K, D, *_ = _mono(board, corners, size, model)
        flags |= _flags("CALIB_USE_INTRINSIC_GUESS")
    try:
        rms, K, D, rvecs, tvecs, std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
            obj, img, size.as_tuple(), K, D, flags=flags, criteria=_criteria())
    except cv2.error as e:
        raise CalibrationError(f"camera calibration failed: {str(e).strip().splitlines()[-1]}",
                               field="views") from None
    return float(rms), K, D.reshape(-1), rvecs, tvecs, std_in.reshape(-1), per_view.reshape(-1)


def _rt_T(rvec, tvec) -> np.ndarray:
    cv2 = _cv2()
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, float).reshape(3)
    return T


def solve(views: Sequence[CornerPair], board: Board, size: ImageSize, model: str, *,
          points_board: np.ndarray | None = None) -> Solution:
    """Mono, stereo and joint solve of ``views``; ``points_board`` (N, 3) m replaces the board's
    flat corners (``board.object_points()``) by measured ones (a board that is not flat)."""
    cv2 = _cv2()
    rms_l, K1, D1, rv_l, tv_l, std_l, _ = _mono(board, [v.left for v in views], size, model, points_board)
    rms_r, K2, D2, rv_r, tv_r, std_r, _ = _mono(board, [v.right for v in views], size, model, points_board)
    obj = [_obj(board, v.ids, points_board) for v in views]
    il = [_img(v.uv_left_px) for v in views]
    ir = [_img(v.uv_right_px) for v in views]
    crit = _criteria()
    try:
        out = cv2.stereoCalibrateExtended(obj, il, ir, K1, D1, K2, D2, size.as_tuple(), None, None,
                                          flags=_flags("CALIB_FIX_INTRINSIC") | _base_flags(model),
                                          criteria=crit)
        R0, T0 = out[5], out[6]
        out = cv2.stereoCalibrateExtended(obj, il, ir, K1.copy(), D1.copy(), K2.copy(), D2.copy(),
                                          size.as_tuple(), R0, T0,
                                          flags=_flags("CALIB_USE_INTRINSIC_GUESS") | _base_flags(model),
                                          criteria=crit)
    except cv2.error as e:
        raise CalibrationError(f"stereo calibration failed: {str(e).strip().splitlines()[-1]}",
                               field="views") from None
    rms, K1j, D1j, K2j, D2j, R, T, _E, _F, rvecs, tvecs, per_view = out
    # relative pose per view from the two mono poses: an empirical spread of the extrinsics
    rel_b, rel_R = [], []
    for a, b, c, d in zip(rv_l, tv_l, rv_r, tv_r):
        T_rl = _rt_T(c, d) @ np.linalg.inv(_rt_T(a, b))
        rel_b.append(np.linalg.norm(T_rl[:3, 3]))
        rel_R.append(T_rl[:3, :3])
    return Solution(K1j, D1j.reshape(-1), K2j, D2j.reshape(-1), R, T.reshape(3), float(rms),
                     np.asarray(per_view).reshape(-1, 2), np.array([len(v.ids) for v in views]),
                     list(rvecs), list(tvecs), std_l, std_r, (rms_l, rms_r), np.array(rel_b), rel_R)


def robust_threshold(errors: np.ndarray, *, k: float = OUTLIER_MAD_K,
                     min_excess_px: float = OUTLIER_MIN_EXCESS_PX,
                     floor_px: float = OUTLIER_FLOOR_PX) -> float:
    """``max(median + k * 1.4826 * MAD, median + min_excess_px, floor_px)`` of ``errors`` (px)."""
    e = np.asarray(errors, float)
    med = float(np.median(e))
    mad = float(np.median(np.abs(e - med))) * 1.4826
    return max(med + k * mad, med + min_excess_px, floor_px)


def _view_errors(sol: Solution) -> np.ndarray:
    return sol.per_view.max(axis=1)


def _prescreen(views: list[CornerPair], board: Board, size: ImageSize, model: str, *, min_pairs: int):
    """Drop views whose two images disagree grossly with the rig (mislabelled or swapped files).

    Each view's relative pose (from the two mono board poses) is a hypothesis for the rig;
    the one with the least median error over all views (LMedS) is the reference, and a view
    is dropped when the right corners it predicts are off by more than
    ``max(median + PRESCREEN_MAD_K MAD, PRESCREEN_RATIO * median)``. This keeps gross
    outliers from biasing the first joint solve (which would spread their error over good
    views).
    """
    cv2 = _cv2()
    n = len(views)
    if n <= min_pairs:
        return list(views), []
    _, _K1, _D1, rv_l, tv_l, _, _ = _mono(board, [v.left for v in views], size, model)
    _, K2, D2, rv_r, tv_r, _, _ = _mono(board, [v.right for v in views], size, model)
    T_lb = [_rt_T(a, b) for a, b in zip(rv_l, tv_l)]
    T_rb = [_rt_T(a, b) for a, b in zip(rv_r, tv_r)]
    hyps = [T_rb[i] @ np.linalg.inv(T_lb[i]) for i in range(n)]
    obj = [board.object_points()[v.ids] for v in views]
    E = np.zeros((n, n))
    for h, T_h in enumerate(hyps):
        for j in range(n):
            T = T_h @ T_lb[j]
            rvec = cv2.Rodrigues(T[:3, :3])[0]
            proj, _ = cv2.projectPoints(obj[j].reshape(-1, 1, 3), rvec, T[:3, 3], K2, D2)
            E[h, j] = np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - views[j].uv_right_px) ** 2, axis=1)))
    best = int(np.argmin(np.median(E, axis=1)))
    e = E[best]
    med = float(np.median(e))
    mad = float(np.median(np.abs(e - med))) * 1.4826
    thr = max(med + PRESCREEN_MAD_K * mad, PRESCREEN_RATIO * med, med + OUTLIER_MIN_EXCESS_PX)
    bad = [j for j in np.argsort(-e) if e[j] > thr][: max(0, n - min_pairs)]
    out = [(views[j], float(e[j]),
            f"left and right images disagree: the board pose in the right image is {e[j]:.1f} px "
            f"off the rig the other views agree on (median {med:.2f} px); are the files paired "
            "correctly and the cameras triggered together?") for j in sorted(bad)]
    keep = [v for j, v in enumerate(views) if j not in set(bad)]
    return keep, out


def _reject_loop(views: list[CornerPair], board: Board, size: ImageSize, model: str, *,
                 reject: bool, min_pairs: int, prescreen: bool = True):
    """Screen gross outliers, drop misplaced single corners, then while the worst view is
    above the robust threshold, drop it and solve again.

    One view per round (backward elimination): dropping all views above the threshold at
    once would also drop good views whose error a bad view inflated.
    """
    rejected: list[tuple[CornerPair, float, str]] = []
    active = list(views)
    dropped = 0
    if reject and prescreen:
        active, rejected = _prescreen(active, board, size, model, min_pairs=min_pairs)
    rounds = 0
    thr = float("nan")
    max_rounds = max(MAX_REJECTION_ROUNDS, len(views) // 3)
    sol = solve(active, board, size, model)
    if reject:
        active, dropped = _prune_corners(sol, active, board)
        if dropped:
            sol = solve(active, board, size, model)
    while reject:
        rounds += 1
        if rounds > max_rounds or len(active) <= min_pairs:
            break
        err = _view_errors(sol)
        thr = robust_threshold(err)
        i = int(np.argmax(err))
        if err[i] <= thr:
            break
        med = float(np.median(err))
        el, er = sol.per_view[i]
        rejected.append((active[i], float(err[i]),
                         f"outlier: reprojection error {err[i]:.2f} px (left {el:.2f}, right {er:.2f}) "
                         f"above the outlier threshold {thr:.2f} px (median of the views {med:.2f} px)"))
        del active[i]
        sol = solve(active, board, size, model)
    return sol, active, rejected, thr, max(rounds, 1), dropped


def _corner_residuals(sol: Solution, views: Sequence[CornerPair], board: Board):
    """Per-corner reprojection error norms (px) in the joint solution: [(left (M,), right (M,)), ...]."""
    cv2 = _cv2()
    out = []
    for i, v in enumerate(views):
        obj = board.object_points()[v.ids].reshape(-1, 1, 3)
        T_lb = _rt_T(sol.rvecs[i], sol.tvecs[i])
        T_rl = np.eye(4)
        T_rl[:3, :3] = sol.R
        T_rl[:3, 3] = sol.T
        res = []
        for K, D, T, uv in ((sol.K1, sol.D1, T_lb, v.uv_left_px), (sol.K2, sol.D2, T_rl @ T_lb, v.uv_right_px)):
            proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, D)
            res.append(np.linalg.norm(proj.reshape(-1, 2) - uv, axis=1))
        out.append(tuple(res))
    return out


def _prune_corners(sol: Solution, views: list[CornerPair], board: Board):
    """Leave out single corners the detector misplaced (glare, a mis-read marker).

    A corner goes when its residual in either image is above ``CORNER_OUTLIER_SIGMA`` robust
    sigmas of all residuals and above :data:`CORNER_OUTLIER_MIN_PX`; it is dropped from both
    images of its view. Returns the new views and the number of corners dropped.
    """
    res = _corner_residuals(sol, views, board)
    allr = np.concatenate([np.concatenate(r) for r in res])
    sigma = float(np.median(allr)) / 1.1774           # median of a 2D Gaussian's norm = 1.1774 sigma
    thr = max(CORNER_OUTLIER_SIGMA * sigma, CORNER_OUTLIER_MIN_PX)
    out, dropped = [], 0
    for v, (rl, rr) in zip(views, res):
        bad = (rl > thr) | (rr > thr)
        # a view with many bad corners is a bad view, for the view-level test to judge
        if not bad.any() or bad.sum() > CORNER_OUTLIER_MAX_FRACTION * len(v.ids) or len(v.ids) - bad.sum() < 6:
            out.append(v)
            continue
        keep_ids = v.ids[~bad]
        gone = set(v.ids[bad].tolist())
        left = v.left.subset(np.array([i for i in v.left.ids if i not in gone], dtype=np.int64))
        right = v.right.subset(np.array([i for i in v.right.ids if i not in gone], dtype=np.int64))
        out.append(CornerPair(v.left_name, v.right_name, left, right, keep_ids))
        dropped += int(bad.sum())
    return out, dropped


# --------------------------------------------------------------------------------------
# model selection
# --------------------------------------------------------------------------------------
def _heldout_rms(board, train, test, size, model) -> np.ndarray:
    """RMS reprojection error (px) of each test view, its pose fitted with the train views' intrinsics."""
    cv2 = _cv2()
    _, K, D, *_ = _mono(board, train, size, model)
    out = []
    for c in test:
        obj = _obj(board, c.ids)
        img = _img(c.uv_px)
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, D, flags=cv2.SOLVEPNP_IPPE)     # planar board
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, D, rvec, tvec, _criteria())
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
        out.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - c.uv_px) ** 2, axis=1)))))
    return np.array(out)


#: How far beyond the image corner (in undistorted radius) a model must stay monotonic.
MONOTONIC_MARGIN = 1.1


def _radial_monotonic(K: np.ndarray, D: np.ndarray, size: ImageSize, uv_px: np.ndarray) -> bool:
    """True when the radial distortion ``r_d(r)`` increases (and stays positive) from the
    centre out to ``MONOTONIC_MARGIN`` times the larger of the undistorted radius of the
    observed corners ``uv_px`` (N, 2) and the pinhole radius of the image corners."""
    cv2 = _cv2()
    W, H = size.width, size.height
    xy = cv2.undistortPoints(np.ascontiguousarray(uv_px.reshape(-1, 1, 2), dtype=np.float64), K, D, None, None,
                             None, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)).reshape(-1, 2)
    corners = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
    pin = (corners - K[:2, 2]) / np.diag(K)[:2]
    r_max = MONOTONIC_MARGIN * float(max(np.max(np.linalg.norm(xy, axis=1)), np.max(np.linalg.norm(pin, axis=1))))
    if not np.isfinite(r_max):
        return False
    d = np.zeros(8)
    d[:min(8, len(D))] = np.asarray(D).reshape(-1)[:8]
    k1, k2, _p1, _p2, k3, k4, k5, k6 = d
    r = np.linspace(0.0, r_max, 400)
    r2 = r * r
    radial = (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3) / (1 + k4 * r2 + k5 * r2 ** 2 + k6 * r2 ** 3)
    rd = r * radial
    return bool(np.all(np.diff(rd) > 0) and np.all(radial > 0))


def select_distortion_model(views: Sequence[CornerPair], board: Board, size: ImageSize, *,
                            folds: int = MODEL_SELECTION_FOLDS, seed: int = 0) -> tuple[str, dict[str, float]]:
    """Pick the distortion model by K-fold cross-validation over views.

    Returns
    -------
    model : str
        The simplest of ``k1k2, k1k2k3, rational`` whose held-out RMS (both cameras) is within
        :data:`MODEL_SELECTION_TOL` or :data:`MODEL_SELECTION_MIN_GAIN_PX` of the lowest, among the models whose radial mapping
        (fitted to all views) stays monotonic beyond the image corners.
    heldout_rms_px : dict
        Median over held-out views (both cameras) of their RMS error per model, px (NaN when
        a model failed to solve or folds back). The median keeps one view far from all the
        others (which every model predicts badly) from deciding.
    """
    n = len(views)
    if n < MIN_VIEWS_MODEL_SELECTION:
        return "k1k2", {}
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    parts = np.array_split(order, min(folds, n))
    scores: dict[str, float] = {}
    for model in _MODELS:
        sq = []
        try:
            for part in parts:
                test = set(part.tolist())
                tr = [views[i] for i in range(n) if i not in test]
                te = [views[i] for i in sorted(test)]
                for side in ("left", "right"):
                    sq.append(_heldout_rms(board, [getattr(v, side) for v in tr],
                                                 [getattr(v, side) for v in te], size, model))
            per_view = np.concatenate(sq)
            scores[model] = float(np.median(per_view)) if per_view.size else float("nan")
        except CalibrationError:
            scores[model] = float("nan")
    # a model must also behave where there are no corners: its radial mapping must stay
    # monotonic out to beyond the image corners (a fold-back there is over-fitting)
    for model in _MODELS:
        if model == "k1k2" or not np.isfinite(scores.get(model, np.nan)):
            continue
        for side in ("left", "right"):
            try:
                _, K, D, *_ = _mono(board, [getattr(v, side) for v in views], size, model)
            except CalibrationError:
                scores[model] = float("nan")
                break
            uv = np.concatenate([getattr(v, side).uv_px for v in views])
            if not _radial_monotonic(K, D, size, uv):
                scores[model] = float("nan")
                break
    finite = {k: v for k, v in scores.items() if np.isfinite(v)}
    if not finite:
        return "k1k2", scores
    best = min(finite.values())
    for model in _MODELS:
        if model in finite and finite[model] <= max(best * (1.0 + MODEL_SELECTION_TOL),
                                                    best + MODEL_SELECTION_MIN_GAIN_PX):
            return model, scores
    return "k1k2", scores      # pragma: no cover (the best always qualifies)
