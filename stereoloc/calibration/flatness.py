"""Is the board flat? Its shape measured back from the views, and what a bend does to the rig.

A printed board glued to card bows by millimetres. The solve assumes a plane, and a bend is the
same in every view, so neither OpenCV's covariance nor the jackknife over views
(:mod:`.uncertainty`) sees it, while it moves the focal length, the principal point and the
stereo pose (a bowl seen nearly face-on looks much like another focal length). So each camera's
views are fitted once more with a board whose corners sag by a quadratic of their position
(three coefficients: a cylinder of any axis, a dome, a saddle), by Gauss-Newton on every
intrinsic, every view's pose and the sag together, from the flat solve. (OpenCV's
object-releasing method, ``calibrateCameraRO``, frees every corner instead: it measured the same
bows but took 5 s of CPU per camera on 20 views of 54 corners, more than 10 times the fit here.) The sag gives
the **bow**: how far the corner where it is largest lies off the plane touching the board at
the corners' centre (the figure the simulator's ``CalibLook.bow_mm`` sets), with its standard
deviation from the fit.

When both cameras see a bow of the same sign, larger than :data:`BOW_SIGMAS` of its standard
deviation and than :data:`BOW_MIN_MM`, the board is not flat: the stereo solve is repeated on
the bent board (the two cameras' sags averaged), the difference of every parameter from the
flat-board solve is a systematic term (added in quadrature to the standard deviations, as the
lens-model term is), and the verdict says so and what to do.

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
from .solve import _N_DIST, Solution, _base_flags, _criteria, _cv2, _img, _obj, solve
from .uncertainty import _params

__all__ = ["BOW_MIN_MM", "BOW_SIGMAS", "MIN_VIEWS_FLATNESS", "BoardShape", "board_shape", "bow_from_sag"]

#: A bow both cameras measure beyond this (mm, same sign) and beyond BOW_SIGMAS of its standard
#: deviation makes the board "not flat". Flat boards measured up to 0.05 mm (sigma 0.03) on the
#: development renders, where a bow of 0.5 mm already moved fx by 0.9-1.1 % (docs/calibration.md).
BOW_MIN_MM = 0.1
BOW_SIGMAS = 3.0
#: the lens model of the sag fits: the check is about the board, not the lens (the refinement
#: comparison uses the same); a rational fit that diverges would take the check with it
SHAPE_MODEL = "k1k2k3"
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
        two rotations); empty when the board is flat
    n_views : views the check used
    """

    bow_left_mm: float
    bow_right_mm: float
    bow_std_mm: float
    points_board: np.ndarray
    n_views: int
    shift: dict[str, float] = field(default_factory=dict)

    @property
    def bow_mm(self) -> float:
        """The bow both cameras agree on: the smaller of the two in size when they have the
        same sign, else 0 (one camera alone is not evidence of a bend)."""
        a, b = self.bow_left_mm, self.bow_right_mm
        if not (np.isfinite(a) and np.isfinite(b)) or a * b <= 0:
            return 0.0
        return float(np.sign(a) * min(abs(a), abs(b)))

    @property
    def bent(self) -> bool:
        """Both cameras see the same bow, beyond its noise and beyond :data:`BOW_MIN_MM`."""
        return abs(self.bow_mm) > max(BOW_MIN_MM, BOW_SIGMAS * self.bow_std_mm)


#: Gauss-Newton iterations of the sag fit (it starts at the flat solution; 3-4 converge)
SAG_ITERATIONS = 6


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


def _sag_fit(board: Board, corners: list, size: ImageSize, model: str):
    """One camera's views fitted with a board of quadratic sag (3 parameters) by Gauss-Newton on
    every intrinsic, every pose and the sag, from the flat board's solve. Returns the sag (3,)
    metres at the edge and its covariance (3, 3) (the residuals' variance times the inverse
    normal matrix), or None when the flat solve fails."""
    cv2 = _cv2()
    obj = board.object_points()
    B, _ = _sag_basis(obj[:, :2])
    try:
        _, K, D, rvecs, tvecs = cv2.calibrateCamera([_obj(board, c.ids) for c in corners],
                                                    [_img(c.uv_px) for c in corners], size.as_tuple(), None, None,
                                                    flags=_base_flags(model), criteria=_criteria())[:5]
    except cv2.error:
        return None
    D = D.reshape(-1)[:_N_DIST[model]].astype(float)
    free = _free_dist(model)
    poses = [np.concatenate([np.ravel(r), np.ravel(t)]).astype(float) for r, t in zip(rvecs, tvecs)]
    coef = np.zeros(3)
    n_in = 4 + len(free)
    for _ in range(SAG_ITERATIONS):
        P = obj.copy()
        P[:, 2] = B @ coef
        dz = np.zeros_like(P)
        dz[:, 2] = 1e-6
        rows, res = [], []
        for k, c in enumerate(corners):
            pts = P[c.ids]
            uv, J = cv2.projectPoints(pts, poses[k][:3], poses[k][3:], K, D)
            uv2, _ = cv2.projectPoints(pts + dz[c.ids], poses[k][:3], poses[k][3:], K, D)
            J = J.reshape(-1, J.shape[-1])
            d_z = ((uv2 - uv).reshape(-1, 2) / 1e-6).reshape(-1)          # d(u, v) / d(z) per corner
            Jq = d_z[:, None] * np.repeat(B[c.ids], 2, axis=0)
            row = np.zeros((len(d_z), n_in + 6 * len(corners) + 3))
            row[:, :4] = J[:, 6:10]                                     # fx, fy, cx, cy
            row[:, 4:n_in] = J[:, 10:][:, free]
            row[:, n_in + 6 * k:n_in + 6 * k + 6] = J[:, :6]            # rvec, tvec
            row[:, -3:] = Jq
            rows.append(row)
            res.append((c.uv_px - uv.reshape(-1, 2)).reshape(-1))
        J, r = np.vstack(rows), np.concatenate(res)
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        K = K.copy()
        K[0, 0] += step[0]
        K[1, 1] += step[1]
        K[0, 2] += step[2]
        K[1, 2] += step[3]
        D[free] += step[4:n_in]
        for k in range(len(corners)):
            poses[k] = poses[k] + step[n_in + 6 * k:n_in + 6 * k + 6]
        coef = coef + step[-3:]
        if np.max(np.abs(step[-3:])) < 1e-8:
            break
    dof = max(len(r) - J.shape[1], 1)
    resid = r - J @ step                  # the last step's linear prediction of the residuals
    cov = float(resid @ resid) / dof * np.linalg.pinv(J.T @ J)[-3:, -3:]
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
    fails. ``shift`` is filled when the board is not flat (:attr:`BoardShape.bent`)."""
    if board.kind != "chessboard":
        return None
    n = board.n_corners
    keep = [i for i, v in enumerate(views)
            if len(v.ids) == n and len(v.left.ids) == n and len(v.right.ids) == n]
    if len(keep) < MIN_VIEWS_FLATNESS:
        return None
    sub = [views[i] for i in keep]
    fl = _sag_fit(board, [v.left for v in sub], size, SHAPE_MODEL)
    fr = _sag_fit(board, [v.right for v in sub], size, SHAPE_MODEL)
    if fl is None or fr is None:
        return None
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
    return replace(shape, shift=_shift(bent, flat))
