"""Honest parameter standard deviations: the solver's covariance, checked by re-calibration.

OpenCV's standard deviations come from the Jacobian at the solution with the residual RMS as
the noise: they assume independent corner errors, so whatever is shared by the corners of one
view (a view-dependent corner bias, a slightly bent board, a board pose the lens model fits
badly) is missed, and they are too small by a factor of several exactly when such errors
dominate. A delete-group jackknife over views measures the spread that the views themselves
cause: the views are split into K groups, the solve is repeated K times without one group,
and ``sigma_jk^2 = (K - 1) / K * sum_k (theta_k - mean theta)^2``. The reported standard
deviation of each parameter is the larger of the two.

Rotation: the spread is that of the rotation vector of ``R_k R^T`` (its RMS length), the same
figure as the angle of the rotation error.

Lens model: neither figure sees the error of a distortion model that is too simple for the
lens, which is common to every view (``auto`` keeps ``k1k2`` when ``k3`` lowers the held-out
error by less than the corner noise, yet a small true ``k3`` moves fx by tenths of a pixel).
When the model is ``k1k2``, the solve is repeated with ``k3`` free and the difference of each
parameter is a systematic term, added in quadrature (:func:`model_std`).

Depth: what a user needs is the error of a measured distance. Points at ``depth_m`` across the
image are projected with the full solution, triangulated back with each re-solved rig, and the
jackknife spread of their depth (relative, RMS over the points) is the depth uncertainty the
calibration causes; the focal length and baseline terms bound it from below.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..board import Board
from ..corners import CornerPair
from ..errors import CalibrationError
from ..rig import ImageSize
from .solve import Solution, _cv2, solve

__all__ = ["JACKKNIFE_GROUPS", "DEPTH_CHECK_M", "jackknife_std", "model_std", "combine_std", "depth_std_pct"]

#: groups of the delete-group jackknife (fewer views: one group per view)
JACKKNIFE_GROUPS = 8
#: fewest views for the jackknife (each re-solve keeps at least MIN_PAIRS views)
MIN_VIEWS_JACKKNIFE = 6
#: the distance the depth uncertainty is stated at, metres
DEPTH_CHECK_M = 5.0


def _params(sol: Solution) -> dict[str, float]:
    out = {}
    for side, K in (("left", sol.K1), ("right", sol.K2)):
        out[f"fx_{side}"] = float(K[0, 0])
        out[f"fy_{side}"] = float(K[1, 1])
        out[f"cx_{side}"] = float(K[0, 2])
        out[f"cy_{side}"] = float(K[1, 2])
    out["baseline_m"] = float(np.linalg.norm(sol.T))
    return out


def _probe_points(sol: Solution, size: ImageSize, depth_m: float):
    """A 3x3 grid of points at ``depth_m`` over the central 80 % of the left image, and their
    images in both cameras under ``sol``: (9, 3) left frame, (9, 2), (9, 2) px."""
    cv2 = _cv2()
    W, H = size.width, size.height
    uu, vv = np.meshgrid(np.linspace(0.1, 0.9, 3) * W, np.linspace(0.1, 0.9, 3) * H)
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), sol.K1, sol.D1).reshape(-1, 2)
    X = np.column_stack([xy * depth_m, np.full(len(xy), depth_m)])
    ul = cv2.projectPoints(X, np.zeros(3), np.zeros(3), sol.K1, sol.D1)[0].reshape(-1, 2)
    ur = cv2.projectPoints(X, cv2.Rodrigues(sol.R)[0], sol.T, sol.K2, sol.D2)[0].reshape(-1, 2)
    # keep points seen in the right image too
    ok = (ur[:, 0] >= 0) & (ur[:, 0] < W) & (ur[:, 1] >= 0) & (ur[:, 1] < H)
    return X[ok], ul[ok], ur[ok]


def _depths(s: Solution, ul: np.ndarray, ur: np.ndarray) -> np.ndarray:
    """Depth (left frame Z, m) of the points seen at ``ul``/``ur`` (px), triangulated with ``s``."""
    cv2 = _cv2()
    nl = cv2.undistortPoints(ul.reshape(-1, 1, 2), s.K1, s.D1).reshape(-1, 2)
    nr = cv2.undistortPoints(ur.reshape(-1, 1, 2), s.K2, s.D2).reshape(-1, 2)
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([s.R, s.T.reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, nl.T.astype(np.float64), nr.T.astype(np.float64))
    return X[2] / X[3]


def jackknife_std(views: Sequence[CornerPair], board: Board, size: ImageSize, model: str, sol: Solution, *,
                  groups: int = JACKKNIFE_GROUPS, seed: int = 0) -> dict[str, float]:
    """Delete-group jackknife standard deviations of fx..cy of both cameras, ``baseline_m`` and
    ``rotation_deg`` over the views ``sol`` was solved from; empty when there are too few views."""
    n = len(views)
    if n < MIN_VIEWS_JACKKNIFE:
        return {}
    cv2 = _cv2()
    k = min(groups, n)
    parts = np.array_split(np.random.default_rng(seed).permutation(n), k)
    vals: dict[str, list[float]] = {}
    rotvecs = []
    X, ul, ur = _probe_points(sol, size, DEPTH_CHECK_M)
    depths = []
    for part in parts:
        out = set(part.tolist())
        try:
            s = solve([v for i, v in enumerate(views) if i not in out], board, size, model)
        except CalibrationError:
            continue
        for key, v in _params(s).items():
            vals.setdefault(key, []).append(v)
        rotvecs.append(cv2.Rodrigues(s.R @ sol.R.T)[0].reshape(3))
        depths.append(_depths(s, ul, ur) / X[:, 2])
    m = len(rotvecs)
    if m < 3:
        return {}
    std = {key: _jk_std(np.array(v)) for key, v in vals.items()}
    rv = np.array(rotvecs)
    std["rotation_deg"] = float(np.degrees(np.sqrt(sum(_jk_std(rv[:, j]) ** 2 for j in range(3)))))
    if len(X):
        dz = np.array(depths)                                   # (m, points) relative depths
        std["depth_rel"] = float(np.sqrt(np.mean([_jk_std(dz[:, j]) ** 2 for j in range(dz.shape[1])])))
    return std


def _jk_std(theta: np.ndarray) -> float:
    """Jackknife standard deviation from the leave-group-out estimates ``theta`` (m,):
    ``sqrt((m - 1) / m * sum (theta_k - mean)^2)``, with the sum taken robustly (from the MAD)
    so that one re-solve that a few views cannot constrain does not decide."""
    m = len(theta)
    mad_sd = 1.4826 * float(np.median(np.abs(theta - np.median(theta))))
    classic_sd = float(np.std(theta))
    sd = min(classic_sd, mad_sd) if mad_sd > 0 else classic_sd
    return float(np.sqrt(m - 1) * sd)


#: keys whose solver figure is not a covariance but the spread of per-view mono poses (a
#: crude estimate, far too large for small boards): the jackknife replaces it when there is one
_JACKKNIFE_ONLY = ("baseline_m", "rotation_deg")


#: the next richer distortion model whose difference is the model term
_RICHER_MODEL = {"k1k2": "k1k2k3"}


def model_std(views: Sequence[CornerPair], board: Board, size: ImageSize, model: str,
              sol: Solution) -> dict[str, float]:
    """|difference| of fx..cy, ``baseline_m`` and ``rotation_deg`` between ``sol`` and the
    solve with the next richer distortion model; empty when there is none or it fails."""
    richer = _RICHER_MODEL.get(model)
    if richer is None:
        return {}
    try:
        alt = solve(list(views), board, size, richer)
    except CalibrationError:
        return {}
    cv2 = _cv2()
    a, b = _params(alt), _params(sol)
    out = {k: float(abs(a[k] - b[k])) for k in a}
    out["rotation_deg"] = float(np.degrees(np.linalg.norm(cv2.Rodrigues(alt.R @ sol.R.T)[0])))
    return out


def combine_std(solver: dict[str, float], jackknife: dict[str, float],
                model: dict[str, float] | None = None, board: dict[str, float] | None = None) -> dict[str, float]:
    """Per key the larger of the solver's and the jackknife's standard deviation (baseline and
    rotation: the jackknife's, when there is one), with the systematic terms (the lens model's,
    a bent board's, :mod:`.flatness`) added in quadrature."""
    out = dict(solver)
    for key, v in jackknife.items():
        if key == "depth_rel" or not np.isfinite(v):
            continue
        out[key] = float(v) if key in _JACKKNIFE_ONLY else float(max(out.get(key, 0.0), v))
    for term in (model or {}, board or {}):
        for key, v in term.items():
            if key in out and np.isfinite(v):
                out[key] = float(np.hypot(out[key], v))
    return out


def depth_std_pct(std: dict[str, float], jackknife: dict[str, float], fx_px: float, baseline_m: float) -> float:
    """Relative depth error (%, one sigma) at :data:`DEPTH_CHECK_M` that the calibration's
    uncertainty causes: the jackknife's depth spread, at least the focal-length and baseline
    terms (``Z = f B / d`` scales with both); NaN when neither is known."""
    scale = float(np.hypot(std.get("fx_left", np.nan) / fx_px, std.get("baseline_m", np.nan) / baseline_m))
    jk = jackknife.get("depth_rel", np.nan)
    vals = [v for v in (scale, jk) if np.isfinite(v)]
    return float(100 * max(vals)) if vals else float("nan")
