"""Quality of a solved calibration: per-view figures, the epipolar and square-size checks,
coverage, parameter standard deviations and the verdict with what to do about it.

Everything here reads a solution (:class:`~stereoloc.calibration.solve.Solution`); nothing
solves again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..board import Board
from ..rig import ImageSize
from .solve import RECOMMENDED_PAIRS, Solution, _cv2

# Verdict thresholds: (acceptable above, poor above).
RMS_LIMITS_PX = (0.5, 1.0)
EPIPOLAR_LIMITS_PX = (0.5, 1.0)
SQUARE_SIZE_LIMITS = (0.005, 0.02)        # relative error of the measured square size
FOCAL_STD_LIMITS = (0.005, 0.02)          # std(fx) / fx
COVERAGE_SPAN_LIMITS = (0.75, 0.5)        # fraction of width/height spanned (acceptable below, poor below)
#: ROS camera_calibration's targets for the spread of X, Y, size and skew over the views.
SPREAD_TARGETS = {"x": 0.7, "y": 0.7, "size": 0.4, "skew": 0.5}
HEATMAP_CELLS_X = 16


@dataclass(frozen=True)
class ViewError:
    """Per-view figures of the final solution (pixels; square size in metres)."""

    left: str
    right: str
    n_corners: int
    rms_left_px: float
    rms_right_px: float
    epipolar_rms_px: float
    square_size_m: float
    distance_m: float

    @property
    def error_px(self) -> float:
        """The figure outliers are judged by: the larger of the two RMS errors."""
        return max(self.rms_left_px, self.rms_right_px)


@dataclass(frozen=True, eq=False)
class Coverage:
    """How well one camera's image is covered by the corners of the views used.

    ``heatmap`` (GY, GX) counts corners per cell. ``span_u``/``span_v`` are the covered
    fraction of the width / height (min..max of all corners); ``u_min``.. are fractions of
    the image size. ``x, y, size, skew`` are ROS camera_calibration's per-view figures
    (each in [0, 1]; their spread over the views is what counts).
    """

    camera: str
    heatmap: np.ndarray
    cells_covered: float
    u_min: float
    u_max: float
    v_min: float
    v_max: float
    x: tuple[float, ...]
    y: tuple[float, ...]
    size: tuple[float, ...]
    skew: tuple[float, ...]
    uv_px: np.ndarray

    @property
    def span_u(self) -> float:
        return self.u_max - self.u_min

    @property
    def span_v(self) -> float:
        return self.v_max - self.v_min

    def spread(self) -> dict[str, float]:
        """max - min of each per-view figure."""
        out = {}
        for k in ("x", "y", "size", "skew"):
            v = getattr(self, k)
            out[k] = float(max(v) - min(v)) if v else 0.0
        return out


# --------------------------------------------------------------------------------------
# quality figures
# --------------------------------------------------------------------------------------
def _rectified(uv, K, D, R1, P1):
    cv2 = _cv2()
    if len(uv) == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(np.ascontiguousarray(np.asarray(uv, float).reshape(-1, 1, 2)), K, D, None, R1, P1,
                              (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
    return out.reshape(-1, 2)


def _similarity_scale(src: np.ndarray, dst: np.ndarray) -> float:
    """Scale of the least-squares similarity (Umeyama) taking ``src`` (N, 3) onto ``dst``."""
    a = src - src.mean(axis=0)
    b = dst - dst.mean(axis=0)
    var_a = float(np.sum(a * a))
    if var_a <= 0:
        return float("nan")
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    return float((S[0] + S[1] + d * S[2]) / var_a)


def _coverage(camera: str, corners: list, size: ImageSize, board: Board, K=None, D=None) -> Coverage:
    cv2 = _cv2()
    W, H = size.width, size.height
    gx = HEATMAP_CELLS_X
    gy = max(1, int(round(gx * H / W)))
    uv = np.concatenate([c.uv_px for c in corners]) if corners else np.zeros((0, 2))
    hm, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=(gy, gx), range=((-0.5, H - 0.5), (-0.5, W - 0.5)))
    xs, ys, ss, ks = [], [], [], []
    for c in corners:
        p = c.uv_px.astype(np.float32)
        area = float(cv2.contourArea(cv2.convexHull(p)))
        border = np.sqrt(area)
        ss.append(float(np.sqrt(area / (W * H))))
        xs.append(float(np.clip((p[:, 0].mean() - border / 2) / max(W - border, 1.0), 0, 1)))
        ys.append(float(np.clip((p[:, 1].mean() - border / 2) / max(H - border, 1.0), 0, 1)))
        obj = board.object_points()[c.ids][:, :2]
        uv_ideal = c.uv_px
        if K is not None:
            # skew is a perspective figure: take the lens distortion out first
            uv_ideal = cv2.undistortPoints(np.ascontiguousarray(c.uv_px.reshape(-1, 1, 2)), K, D, None, None, K,
                                           (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)).reshape(-1, 2)
        Hm, _ = cv2.findHomography(obj, uv_ideal, 0)
        if Hm is None:
            ks.append(0.0)
            continue
        o = obj.mean(axis=0)
        s = board.square_size_m
        q = cv2.perspectiveTransform(np.array([[o, o + [s, 0], o + [0, s]]], dtype=np.float64), Hm)[0]
        a, b = q[1] - q[0], q[2] - q[0]
        ang = np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1))
        ks.append(float(min(1.0, 2.0 * abs(np.pi / 2 - ang))))
    return Coverage(camera, hm.astype(np.int64), float(np.mean(hm > 0)),
                    float((uv[:, 0].min() + 0.5) / W), float((uv[:, 0].max() + 0.5) / W),
                    float((uv[:, 1].min() + 0.5) / H), float((uv[:, 1].max() + 0.5) / H),
                    tuple(xs), tuple(ys), tuple(ss), tuple(ks), uv)


def _param_std(sol: Solution, model: str) -> dict[str, float]:
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
    keep = {"k1k2": 8, "k1k2k3": 9, "rational": 12}[model]
    out = {}
    for side, std in (("left", sol.std_left), ("right", sol.std_right)):
        for n, v in zip(names[:keep], std[:keep]):
            if n == "k3" and model == "k1k2":
                continue
            out[f"{n}_{side}"] = float(v)
    n = len(sol.rel_baselines)
    if n >= 2:
        out["baseline_m"] = float(np.std(sol.rel_baselines, ddof=1) / np.sqrt(n))
        angs = [np.degrees(np.arccos(np.clip((np.trace(Ri @ sol.R.T) - 1) / 2, -1, 1))) for Ri in sol.rel_R]
        out["rotation_deg"] = float(np.sqrt(np.mean(np.square(angs))) / np.sqrt(n))
    return out


def _edge_advice(cov: Coverage, axis: str) -> str:
    if axis == "u":
        lo, hi, names = cov.u_min, 1.0 - cov.u_max, ("left", "right")
    else:
        lo, hi, names = cov.v_min, 1.0 - cov.v_max, ("top", "bottom")
    if lo > 0.1 and hi > 0.1:
        return f"add views near the {names[0]} and {names[1]} edges"
    return f"add views near the {names[0] if lo >= hi else names[1]} edge"


def depth_advice(covs, n_views: int, depth_pct: float, target_pct: float) -> str:
    """What to add so that 3 sigma of the calibration's depth error fits the target."""
    factor = (3 * depth_pct / target_pct) ** 2
    left = covs[0]
    sp = left.spread()
    tips = []
    if sp["size"] < SPREAD_TARGETS["size"]:
        tips.append("the board closer to the cameras (filling most of the image)")
    if sp["skew"] < SPREAD_TARGETS["skew"]:
        tips.append("the board tilted by 30-45 degrees")
    if min(left.span_u, left.span_v) < 0.9 or left.cells_covered < 0.6:
        tips.append("the board in the corners of the image")
    more = (f"about {int(np.ceil(n_views * factor))} views like these (the error falls as 1/sqrt(views))"
            if factor <= 4 else f"{factor:.0f} times as many views like these")
    if tips:
        return "views with " + ", with ".join(tips) + f"; otherwise {more}"
    return more


def _board_reason(shape, fx_px: float, baseline_m: float) -> str:
    """The verdict's reason for a board that is not flat (a :class:`.flatness.BoardShape`)."""
    text = (f"the board is not flat: its corners bow {abs(shape.bow_mm):.2f} mm off a plane (a bent board fitted "
            f"to the views: {shape.bow_left_mm:+.2f} mm in the left camera, {shape.bow_right_mm:+.2f} mm in the right, "
            f"+-{shape.bow_std_mm:.2f} mm)")
    sh = shape.shift
    if sh:
        f_pct = 100 * max(abs(sh[k]) for k in ("fx_left", "fy_left", "fx_right", "fy_right")) / fx_px
        pp = max(abs(sh[k]) for k in ("cx_left", "cy_left", "cx_right", "cy_right"))
        text += (f"; modelling the bend moves the focal length by {f_pct:.2f} %, the principal point by "
                 f"{pp:.1f} px, the baseline by {100 * abs(sh['baseline_m']) / baseline_m:.2f} % and the rotation "
                 f"by {sh['rotation_deg']:.3f} deg, which the standard deviations include")
    elif np.isfinite(shape.rms_bent_px):
        text += (f"; solving on the bent board fitted the views worse ({shape.rms_bent_px:.2f} px RMS against "
                 f"{shape.rms_flat_px:.2f} px flat), so what the bend does to the parameters is not known and not "
                 "in the standard deviations")
    return text + (": glue the print flat on something rigid (float glass, an aluminium or dibond plate) and "
                   "take the views again")


def _verdict(*, rms, epi, sq_rel, pairs, n_rejected, n_total, covs, std, K1, depth=None, board=None):
    """The verdict and its reasons. ``depth`` = (depth std %, target %, at m); ``board`` =
    (BoardShape or None, baseline m)."""
    level = 0
    reasons = []

    def flag(lv, text):
        nonlocal level
        level = max(level, lv)
        reasons.append(text)

    if rms > RMS_LIMITS_PX[0]:
        flag(1 if rms <= RMS_LIMITS_PX[1] else 2,
             f"stereo reprojection RMS is {rms:.2f} px (good <= {RMS_LIMITS_PX[0]} px): use sharp, evenly lit "
             "images, a flat rigid board, and check the board size options")
    if np.isfinite(epi) and epi > EPIPOLAR_LIMITS_PX[0]:
        flag(1 if epi <= EPIPOLAR_LIMITS_PX[1] else 2,
             f"rectified corners differ by {epi:.2f} px RMS in row (good <= {EPIPOLAR_LIMITS_PX[0]} px): "
             "the extrinsics are off; take views with the board at several distances and angles, "
             "and make sure the two cameras are triggered together")
    if np.isfinite(sq_rel) and abs(sq_rel) > SQUARE_SIZE_LIMITS[0]:
        flag(1 if abs(sq_rel) <= SQUARE_SIZE_LIMITS[1] else 2,
             f"the square size measured by triangulation differs from the given one by {100 * sq_rel:+.1f} %: "
             "the stereo geometry and the single cameras disagree; check that the board is flat and "
             "rigid and that the two cameras are triggered together")
    if pairs < RECOMMENDED_PAIRS:
        flag(1, f"only {pairs} pairs used: take {RECOMMENDED_PAIRS}-30 views covering the whole image")
    if n_total and n_rejected > 0.3 * n_total:
        flag(1, f"{n_rejected} of {n_total} views were left out: check focus, motion blur and "
                "that left/right files are paired correctly")
    for axis, what in (("u", "width"), ("v", "height")):
        spans = [cov.span_u if axis == "u" else cov.span_v for cov in covs]
        worst = int(np.argmin(spans))
        if spans[worst] < COVERAGE_SPAN_LIMITS[0]:
            flag(1 if spans[worst] >= COVERAGE_SPAN_LIMITS[1] else 2,
                 f"corners cover only {' / '.join(f'{100 * s:.0f} %' for s in spans)} of the "
                 f"{' / '.join(c.camera for c in covs)} image {what}: " + _edge_advice(covs[worst], axis))
    for cov in covs:
        sp = cov.spread()
        if cov.camera == "left":
            if sp["size"] < 0.5 * SPREAD_TARGETS["size"]:
                flag(1, "the board appears at nearly one size in every view: add views with the board "
                        "closer to and farther from the cameras")
            if sp["skew"] < 0.5 * SPREAD_TARGETS["skew"]:
                flag(1, "the board is nearly parallel to the image in every view: add views with the "
                        "board tilted by 30-45 degrees left/right and up/down")
    if board is not None and board[0] is not None and board[0].bent:
        flag(1, _board_reason(board[0], float(K1[0, 0]), board[1]))
    fx_rel = std.get("fx_left", float("nan")) / K1[0, 0]
    if np.isfinite(fx_rel) and fx_rel > FOCAL_STD_LIMITS[0]:
        flag(1 if fx_rel <= FOCAL_STD_LIMITS[1] else 2,
             f"the focal length is uncertain ({100 * fx_rel:.2f} % std): add tilted views and views "
             "filling the image")
    if depth is not None:
        d_pct, target, at_m = depth
        if np.isfinite(d_pct) and 3 * d_pct > target:
            flag(1 if d_pct <= target else 2,
                 f"the calibration alone leaves a depth error of {d_pct:.2f} % (1 sigma; {3 * d_pct:.2f} % at "
                 f"3 sigma) at {at_m:g} m, more than the {target:g} % needed: add "
                 + depth_advice(covs, pairs, d_pct, target))
    verdict = ("good", "acceptable", "poor")[level]
    if not reasons:
        reasons.append("all checks passed")
    return verdict, tuple(reasons)


@dataclass(frozen=True)
class StereoChecks:
    """The physical checks of a solution (ROS camera_calibration's two): the rectified row
    difference of the same corner (epipolar RMS, px) and the board's square size measured back
    by triangulation (median over views and its spread, metres); ``views`` per view."""

    views: tuple[ViewError, ...]
    epipolar_rms_px: float
    square_size_measured_m: float
    square_size_std_m: float


def stereo_checks(sol: Solution, views, board: Board, size: ImageSize) -> StereoChecks:
    """Rectify every used view's corners with the solution, and triangulate them.

    Parameters
    ----------
    sol : Solution
    views : sequence of CornerPair
        The views ``sol`` was solved from, in the same order.
    """
    cv2 = _cv2()
    R1, R2, P1, P2, _Q, _r1, _r2 = cv2.stereoRectify(sol.K1, sol.D1, sol.K2, sol.D2, size.as_tuple(),
                                                     sol.R, sol.T.reshape(3, 1),
                                                     flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    view_errs = []
    all_dv = []
    sq = []
    obj_all = board.object_points()
    for i, v in enumerate(views):
        rl = _rectified(v.uv_left_px, sol.K1, sol.D1, R1, P1)
        rr = _rectified(v.uv_right_px, sol.K2, sol.D2, R2, P2)
        dv = rl[:, 1] - rr[:, 1]
        all_dv.append(dv)
        X = cv2.triangulatePoints(P1, P2, rl.T.astype(np.float64), rr.T.astype(np.float64))
        X = (X[:3] / X[3]).T
        s = _similarity_scale(obj_all[v.ids], X) * board.square_size_m
        sq.append(s)
        view_errs.append(ViewError(v.left_name, v.right_name, int(len(v.ids)), float(sol.per_view[i, 0]),
                                   float(sol.per_view[i, 1]), float(np.sqrt(np.mean(dv ** 2))), float(s),
                                   float(np.linalg.norm(np.asarray(sol.tvecs[i]).reshape(3)))))
    dv = np.concatenate(all_dv)
    sq = np.array(sq)
    return StereoChecks(tuple(view_errs), float(np.sqrt(np.mean(dv ** 2))), float(np.median(sq)),
                        float(np.std(sq, ddof=1)) if len(sq) > 1 else float("nan"))
