"""Is the board flat? Its shape measured back from the views, and what a bend does to the rig.

A printed board glued to card bows by millimetres. The solve assumes a plane, and a bend is the
same in every view, so neither OpenCV's covariance nor the jackknife over views
(:mod:`.uncertainty`) sees it, while it moves the focal length, the principal point and the
stereo pose (a bowl seen nearly face-on looks much like another focal length). So each camera's
views are fitted once more with a board whose corners sag by a quadratic of their position
(three coefficients: a cylinder of any axis, a dome, a saddle), by Levenberg-Marquardt on every
intrinsic, every view's pose and the sag together, from the solution. (OpenCV's
object-releasing method, ``calibrateCameraRO``, frees every corner instead: it measured the same
bows but took 5 s of CPU per camera on 20 views of 54 corners, more than 10 times the fit here.) The sag gives
the **bow**: how far the corner where it is largest lies off the plane touching the board at
the corners' centre (the figure the simulator's ``CalibLook.bow_mm`` sets), with its standard
deviation from the fit.

When both cameras see a bow of the same sign, larger than :data:`BOW_SIGMAS` of its standard
deviation and than :data:`BOW_MIN_MM`, the board is not flat: the stereo solve is repeated on
the bent board (the two cameras' sags averaged), the difference of every parameter from the
flat-board solve is a systematic term (added in quadrature to the standard deviations, as the
lens-model term is), and the verdict says so and what to do. That term is trusted only when the
bent-board solve fits the views better than the flat one (a lower stereo reprojection RMS): a solve
that diverged (seen once on 20 views of a 9x6 board bowed 0.25 mm) would otherwise turn its own
failure into standard deviations many times the parameters' real error.

Chessboards only (the method needs every corner in every view); views with a corner missing
are left out of the check.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..board import Board
from ..corners import CornerPair
from ..errors import CalibrationError
from ..rig import ImageSize
from .solve import _N_DIST, Solution, _cv2, _rt_T, solve
from .uncertainty import _RICHER_MODEL, _params

__all__ = ["BOW_MIN_MM", "BOW_SIGMAS", "MIN_VIEWS_FLATNESS", "BoardShape", "board_shape", "bow_from_sag"]

#: A bow both cameras measure beyond this (mm, same sign) and beyond BOW_SIGMAS of its standard
#: deviation makes the board "not flat". Flat boards measured up to 0.05 mm (sigma 0.03) on the
#: development renders, where a bow of 0.5 mm already moved fx by 0.9-1.1 % (docs/calibration.md).
BOW_MIN_MM = 0.1
BOW_SIGMAS = 3.0
#: fewest views with every corner for the check
MIN_VIEWS_FLATNESS = 6


@dataclass(frozen=True, eq=False)
class BoardShape:
    """The board's shape measured from the views.

    bow_left_mm, bow_right_mm : the bow each camera's views show (mm, signed: > 0 when the
        corners away from the centre lie farther from the camera, the printed face convex)
    bow_std_mm : the larger of the two bows' standard deviations (mm, from the fits)
    points_board : (N, 3) the corners of the bent board (the two cameras' sags averaged),
        board frame, m
    shift : parameter -> its value solved on the bent board minus on the flat board
        (``fx_left`` .. ``cy_right`` px, ``baseline_m``, ``rotation_deg`` the angle between the
        two rotations); empty when the board is flat, or when the bent-board solve did not fit
        the views better than the flat one
    n_views : views the check used
    rms_flat_px, rms_bent_px : stereo reprojection RMS of the flat- and the bent-board solve on
        those views (NaN when the board is flat or a solve failed)
    """

    bow_left_mm: float
    bow_right_mm: float
    bow_std_mm: float
    points_board: np.ndarray
    n_views: int
    shift: dict[str, float] = field(default_factory=dict)
    rms_flat_px: float = float("nan")
    rms_bent_px: float = float("nan")

    @property
    def bow_mm(self) -> float:
        """The bow both cameras agree on: the smaller of the two in size when they have the
        same sign, else 0 (one camera alone is not evidence of a bend)."""
        a, b = self.bow_left_mm, self.bow_right_mm
        if not (np.isfinite(a) and np.isfinite(b)) or a * b <= 0:
            return 0.0
        return float(np.sign(a) * min(abs(a), abs(b)))

    @property
    def bent_solve_rejected(self) -> bool:
        """The board is bent but solving on its measured shape failed or did not fit the views
        better, so the bend's effect on the parameters is not known (and not in the sigmas)."""
        return self.bent and not self.shift

    @property
    def bent(self) -> bool:
        """Both cameras see the same bow, beyond its noise and beyond :data:`BOW_MIN_MM`."""
        return abs(self.bow_mm) > max(BOW_MIN_MM, BOW_SIGMAS * self.bow_std_mm)


#: Levenberg-Marquardt iterations of the sag fit (it starts at the flat solution; 3-4 converge)
SAG_ITERATIONS = 8


def _sag_basis(xy_board: np.ndarray) -> tuple[np.ndarray, float]:
    """The quadratic sag's basis (N, 3): u^2, u v, v^2 of the corners' offsets from their centre,
    in units of ``h``, half the larger extent of the corners (so a coefficient is the sag at the
    edge, metres), and ``h``."""
    xy = xy_board - 0.5 * (xy_board.min(axis=0) + xy_board.max(axis=0))
    h = float(np.max(np.abs(xy)))
    u, v = xy[:, 0] / h, xy[:, 1] / h
    return np.column_stack([u * u, u * v, v * v]), h


def bow_from_sag(coef: np.ndarray, xy_board: np.ndarray, cov: np.ndarray | None = None):
    """The bow (mm, signed) of the sag ``coef`` (3,) m (:func:`_sag_basis`): its value at the
    corner where it is largest, i.e. how far that corner lies off the plane touching the
    surface at the corners' centre; with ``cov`` (3, 3) m^2 also its standard deviation (mm)."""
    B, _ = _sag_basis(xy_board)
    sag = B @ np.asarray(coef, float)
    k = int(np.argmax(np.abs(sag)))
    if cov is None:
        return float(1e3 * sag[k])
    return float(1e3 * sag[k]), float(1e3 * np.sqrt(max(float(B[k] @ cov @ B[k]), 0.0)))


def _free_dist(model: str) -> list[int]:
    """Indices of the distortion coefficients the model solves for (OpenCV's order)."""
    return {"k1k2": [0, 1, 2, 3], "k1k2k3": [0, 1, 2, 3, 4], "rational": [0, 1, 2, 3, 4, 5, 6, 7]}[model]


def _sag_system(corners, B, K, D, poses, coef, free):
    """Residuals (M,) px and Jacobian (M, intrinsics + 6 per view + 3) of one camera's views
    seen with intrinsics ``K``, ``D``, poses (rvec, tvec) and a board of sag ``coef``."""
    cv2 = _cv2()
    n_in = 4 + len(free)
    rows, res = [], []
    for k, c in enumerate(corners):
        pts = np.zeros((len(c.ids), 3))
        pts[:, :2] = B.xy[c.ids]
        pts[:, 2] = B.basis[c.ids] @ coef
        uv, J = cv2.projectPoints(pts, poses[k][:3], poses[k][3:], K, D)
        uv2, _ = cv2.projectPoints(pts + [0.0, 0.0, 1e-6], poses[k][:3], poses[k][3:], K, D)
        J = J.reshape(-1, J.shape[-1])
        d_z = ((uv2 - uv).reshape(-1) / 1e-6)                       # d(u, v) / d(z) of each corner
        row = np.zeros((len(d_z), n_in + 6 * len(corners) + 3))
        row[:, :4] = J[:, 6:10]                                     # fx, fy, cx, cy
        row[:, 4:n_in] = J[:, 10:][:, free]
        row[:, n_in + 6 * k:n_in + 6 * k + 6] = J[:, :6]            # rvec, tvec
        row[:, -3:] = d_z[:, None] * np.repeat(B.basis[c.ids], 2, axis=0)
        rows.append(row)
        res.append((c.uv_px - uv.reshape(-1, 2)).reshape(-1))
    return np.concatenate(res), np.vstack(rows)


@dataclass(frozen=True)
class _Basis:
    xy: np.ndarray          # (N, 2) flat corners, m
    basis: np.ndarray       # (N, 3) the sag's basis (:func:`_sag_basis`)


def _sag_fit(board: Board, corners: list, model: str, K, D, T_cam_board: list):
    """One camera's views fitted with a board of quadratic sag (3 parameters) by
    Levenberg-Marquardt on every intrinsic, every pose and the sag, from the flat solution
    (``K``, ``D`` and the poses ``T_cam_board`` (4, 4) of the views). Returns the sag (3,), metres
    at the edge, and its covariance (3, 3) (the residuals' variance times the inverse normal
    matrix)."""
    cv2 = _cv2()
    obj = board.object_points()
    B = _Basis(obj[:, :2], _sag_basis(obj[:, :2])[0])
    free = _free_dist(model)
    n_in = 4 + len(free)
    K, D = np.array(K, float), np.array(D, float).reshape(-1)[:_N_DIST[model]]
    poses = [np.concatenate([cv2.Rodrigues(T[:3, :3])[0].ravel(), T[:3, 3]]) for T in T_cam_board]
    coef = np.zeros(3)
    r, J = _sag_system(corners, B, K, D, poses, coef, free)
    lam = 1e-6
    for _ in range(SAG_ITERATIONS):
        A = J.T @ J
        g = J.T @ r
        step = np.linalg.solve(A + lam * np.diag(np.diag(A)), g)
        K2 = K.copy()
        K2[0, 0] += step[0]
        K2[1, 1] += step[1]
        K2[0, 2] += step[2]
        K2[1, 2] += step[3]
        D2 = D.copy()
        D2[free] += step[4:n_in]
        poses2 = [p + step[n_in + 6 * k:n_in + 6 * k + 6] for k, p in enumerate(poses)]
        r2, J2 = _sag_system(corners, B, K2, D2, poses2, coef + step[-3:], free)
        if r2 @ r2 <= r @ r:
            K, D, poses, coef, r, J, lam = K2, D2, poses2, coef + step[-3:], r2, J2, lam / 10
            if np.max(np.abs(step[-3:])) < 1e-8:
                break
        else:                               # a step that does not lower the error is not taken
            lam *= 100
    dof = max(len(r) - J.shape[1], 1)
    cov = float(r @ r) / dof * np.linalg.pinv(J.T @ J)[-3:, -3:]
    return coef, cov


def _shift(a: Solution, b: Solution) -> dict[str, float]:
    cv2 = _cv2()
    pa, pb = _params(a), _params(b)
    out = {k: float(pa[k] - pb[k]) for k in pa}
    out["rotation_deg"] = float(np.degrees(np.linalg.norm(cv2.Rodrigues(a.R @ b.R.T)[0])))
    return out


def board_shape(views: Sequence[CornerPair], board: Board, size: ImageSize, model: str,
                sol: Solution) -> BoardShape | None:
    """The board's shape from the views ``sol`` was solved from (chessboards; every corner in both
    images); None when there are fewer than :data:`MIN_VIEWS_FLATNESS` such views or a solve
    fails. ``shift`` is filled when the board is not flat (:attr:`BoardShape.bent`) and the
    bent-board solve fits the views better than the flat one."""
    if board.kind != "chessboard":
        return None
    n = board.n_corners
    keep = [i for i, v in enumerate(views)
            if len(v.ids) == n and len(v.left.ids) == n and len(v.right.ids) == n]
    if len(keep) < MIN_VIEWS_FLATNESS:
        return None
    sub = [views[i] for i in keep]
    # start from the solution: its poses of the left camera, and through the rig the right's
    T_right_left = np.eye(4)
    T_right_left[:3, :3], T_right_left[:3, 3] = sol.R, np.asarray(sol.T).reshape(3)
    T_left_board = [_rt_T(sol.rvecs[i], sol.tvecs[i]) for i in keep]
    # k3 free too: a lens the simpler model leaves a little off must not pass for a bend
    fit_model = _RICHER_MODEL.get(model, model)
    fl = _sag_fit(board, [v.left for v in sub], fit_model, sol.K1, sol.D1, T_left_board)
    fr = _sag_fit(board, [v.right for v in sub], fit_model, sol.K2, sol.D2,
                  [T_right_left @ T for T in T_left_board])
    obj = board.object_points()
    B, _ = _sag_basis(obj[:, :2])
    pts = obj.copy()
    pts[:, 2] = B @ (0.5 * (fl[0] + fr[0]))
    (bl, sl), (br, sr) = bow_from_sag(fl[0], obj[:, :2], fl[1]), bow_from_sag(fr[0], obj[:, :2], fr[1])
    shape = BoardShape(bl, br, max(sl, sr), pts, len(sub))
    if not shape.bent:
        return shape
    try:
        flat = sol if len(sub) == len(views) else solve(sub, board, size, model)
        bent = solve(sub, board, size, model, points_board=pts)
    except CalibrationError:
        return shape
    shape = replace(shape, rms_flat_px=float(flat.rms), rms_bent_px=float(bent.rms))
    if not bent.rms < flat.rms:
        return shape
    return replace(shape, shift=_shift(bent, flat))
