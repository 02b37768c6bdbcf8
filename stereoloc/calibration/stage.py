"""The calibration stage: :func:`calibrate_stereo` (board corners -> a calibrated rig with its
quality block). It takes :class:`~stereoloc.corners.CornerPair` values (one per view) and returns a
:class:`StereoCalibration`; no files are read or written here (see :mod:`stereoloc.io.calibreport`).
The solve and outlier rules are in :mod:`.solve`, the checks and the verdict in :mod:`.quality`.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..board import Board, board_to_dict
from ..corners import MIN_CHARUCO_CORNERS, CornerPair
from ..errors import CalibrationError, ValidationError
from ..rig import CalibrationQuality, CameraModel, ImageSize, RejectedView, StereoRig
from .flatness import BoardShape, board_shape
from .quality import Coverage, ViewError, _coverage, _param_std, _verdict, stereo_checks
from .refinement import REFINEMENT_CHOICES, apply_refinement, flat_by_other_corners, select_refinement
from .uncertainty import DEPTH_CHECK_M, combine_std, depth_std_pct, jackknife_std, model_std
from .solve import (DISTORTION_CHOICES, MIN_PAIRS, MIN_VIEWS_MODEL_SELECTION, RECOMMENDED_PAIRS, _N_DIST,
                    _ROS_MODEL, _cv2, _reject_loop, select_distortion_model)

__all__ = ["StereoCalibration", "calibrate_stereo", "DEPTH_TARGET_PCT"]

#: Default depth accuracy a user needs at DEPTH_CHECK_M (%), from the calibration alone: the
#: seed's whole distance-error budget is about 1.4 %, and the calibration should use at most
#: about a third of it.
DEPTH_TARGET_PCT = 0.5


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """What :func:`calibrate_stereo` found.

    ``rig`` carries the quality block. ``views`` are the views used, ``rejected`` all views
    left out (no board, too few common corners, outliers) with reasons, ``rejected_error_px``
    the outliers' errors (NaN for views never solved). ``model_selection`` maps each tried
    distortion model to its held-out RMS (px); empty when the model was given.
    ``refinement`` is the corner refinement used and ``refinement_scores`` each compared
    method's held-out RMS (px). ``param_std`` are the honest standard deviations (the larger of
    ``param_std_solver``, OpenCV's covariance, and ``param_std_jackknife``, a re-calibration
    over groups of views, with ``param_std_model``, the lens-model term, added in quadrature;
    see :mod:`.uncertainty`), and ``param_std_board``, a bent board's term (:mod:`.flatness`:
    each parameter's shift when the board's measured shape replaces the plane; empty when the
    board is flat or was not checked), in quadrature; ``board_shape`` is that measurement (None
    when not made); ``depth_std_pct`` the relative depth error (1 sigma, %) they cause at
    ``depth_check_m``.
    """

    rig: StereoRig
    board: Board
    image_size: ImageSize
    distortion: str
    model_selection: dict[str, float]
    views: tuple[ViewError, ...]
    rejected: tuple[RejectedView, ...]
    rejected_error_px: tuple[float, ...]
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float
    epipolar_rms_px: float
    square_size_measured_m: float
    square_size_std_m: float
    param_std: dict[str, float]
    coverage_left: Coverage
    coverage_right: Coverage
    verdict: str
    reasons: tuple[str, ...]
    warnings: tuple[str, ...]
    outlier_threshold_px: float = float("nan")
    rounds: int = 1
    corners_dropped: int = 0
    refinement: str = "detector"
    refinement_scores: dict[str, float] = field(default_factory=dict)
    param_std_solver: dict[str, float] = field(default_factory=dict)
    param_std_jackknife: dict[str, float] = field(default_factory=dict)
    param_std_model: dict[str, float] = field(default_factory=dict)
    depth_std_pct: float = float("nan")
    depth_check_m: float = DEPTH_CHECK_M
    depth_target_pct: float = float("nan")
    param_std_board: dict[str, float] = field(default_factory=dict)
    board_shape: BoardShape | None = None

    @property
    def quality(self) -> CalibrationQuality:
        return self.rig.quality


def _check_sizes(pairs: Sequence[CornerPair], image_size: ImageSize | None) -> ImageSize:
    size = image_size
    first = None
    for p in pairs:
        a, b = p.left.image_size, p.right.image_size
        if a != b:
            raise CalibrationError(f"left image is {a} but right image {p.right_name} is {b}",
                                   source=p.left_name, field="image_size")
        if size is None:
            size, first = a, p.left_name
        elif a != size:
            where = f" (first image {first} is {size})" if first else f" (expected {size})"
            raise CalibrationError(f"image is {a}{where}", source=p.left_name, field="image_size")
    if size is None:
        raise CalibrationError("no views given", field="views")
    return size


def _min_common(board: Board) -> int:
    return board.n_corners if board.kind == "chessboard" else MIN_CHARUCO_CORNERS


def _usable(pairs: Sequence[CornerPair], board: Board):
    """Views with the board in both images and enough common corners; the others as rejected."""
    usable: list[CornerPair] = []
    rejected: list[RejectedView] = []
    need = _min_common(board)
    for p in pairs:
        reason = ""
        if not p.left.found:
            reason = f"no board in the left image ({p.left.reason})"
        elif not p.right.found:
            reason = f"no board in the right image ({p.right.reason})"
        elif len(p.ids) < need:
            reason = f"only {len(p.ids)} corners seen in both images (need {need})"
        if reason:
            rejected.append(RejectedView(p.left_name, p.right_name, reason))
        else:
            usable.append(p)
    return usable, rejected


def _solve_model(usable, board, size, distortion, *, reject, min_pairs, seed, warnings):
    """The outlier loop with the given distortion model, or (``auto``) with k1k2k3 first, then the
    cross-validated model on the views that survived. Returns (model, scores, loop outputs)."""
    if distortion != "auto":
        return distortion, {}, _reject_loop(usable, board, size, distortion, reject=reject, min_pairs=min_pairs)
    sol, active, out, thr, rounds, dropped1 = _reject_loop(usable, board, size, "k1k2k3",
                                                           reject=reject, min_pairs=min_pairs)
    model, model_scores = select_distortion_model(active, board, size, seed=seed)
    if not model_scores:
        warnings.append(f"fewer than {MIN_VIEWS_MODEL_SELECTION} views: distortion model k1k2 "
                        "taken without cross-validation")
    sol, active, out2, thr2, rounds2, dropped = _reject_loop(active, board, size, model, reject=reject,
                                                             min_pairs=min_pairs, prescreen=False)
    thr = thr2 if np.isfinite(thr2) else thr
    return model, model_scores, (sol, active, out + out2, thr, rounds + rounds2 - 1, dropped + dropped1)


def calibrate_stereo(pairs: Sequence[CornerPair], board: Board, *, image_size: ImageSize | None = None,
                     distortion: str = "auto", reject_outliers: bool = True,
                     min_pairs: int = MIN_PAIRS, seed: int = 0, refinement: str = "auto",
                     depth_target_pct: float = DEPTH_TARGET_PCT, jackknife: bool = True) -> StereoCalibration:
    """Calibrate a stereo rig from board corners.

    Parameters
    ----------
    pairs : sequence of CornerPair
        One per view (see :func:`stereoloc.corners.pair_corners`); views whose board was not
        found in one image are reported as rejected.
    board : Board
        The board; its ``square_size_m`` sets the scale (metres).
    image_size : ImageSize, optional
        Checked against every view; default: that of the first view.
    distortion : {"auto", "k1k2", "k1k2k3", "rational"}
    reject_outliers : bool
        Iterative median + 3 MAD rejection of views.
    min_pairs : int
        Fewest usable pairs (>= 4); fewer raise :class:`~stereoloc.errors.CalibrationError`.
    refinement : {"auto", "detector", "subpix", "saddle"}
        Corner refinement; ``auto`` picks the one with the lowest held-out reprojection error
        on these views (:func:`~stereoloc.calibration.refinement.select_refinement`).
    depth_target_pct : float
        The depth accuracy needed at :data:`~stereoloc.calibration.uncertainty.DEPTH_CHECK_M`
        (%): the verdict says when the calibration's own uncertainty (3 sigma) exceeds it.
    jackknife : bool
        Re-calibrate over groups of views to check the solver's standard deviations (on by
        default; off only to save time where the figures are not used).

    Returns
    -------
    StereoCalibration
        ``rig`` is the calibrated rig (``T_right_left`` in metres) with its quality block.
    """
    if distortion not in DISTORTION_CHOICES:
        raise ValidationError(f"must be one of {', '.join(DISTORTION_CHOICES)}, got {distortion!r}",
                              field="distortion")
    if min_pairs < MIN_PAIRS:
        raise ValidationError(f"must be >= {MIN_PAIRS}, got {min_pairs}", field="min_pairs")
    if refinement not in REFINEMENT_CHOICES:
        raise ValidationError(f"must be one of {', '.join(REFINEMENT_CHOICES)}, got {refinement!r}",
                              field="refinement")
    if not (np.isfinite(depth_target_pct) and depth_target_pct > 0):
        raise ValidationError(f"must be a positive number, got {depth_target_pct!r}", field="depth_target_pct")
    size = _check_sizes(pairs, image_size)
    usable, rejected = _usable(pairs, board)
    rejected_err = [float("nan")] * len(rejected)
    if len(usable) < min_pairs:
        raise CalibrationError(f"only {len(usable)} usable pairs (of {len(pairs)}) with the board in both "
                               f"images; need at least {min_pairs}", field="views")
    warnings = []
    if len(usable) < RECOMMENDED_PAIRS:
        warnings.append(f"only {len(usable)} usable pairs; {RECOMMENDED_PAIRS} or more give a more "
                        "reliable calibration")
    ref_scores: dict[str, float] = {}
    auto = refinement == "auto"
    if auto:
        refinement, ref_scores = select_refinement(usable, board, size, seed=seed)
    rest = dict(distortion=distortion, reject=reject_outliers, min_pairs=min_pairs, seed=seed,
                depth_target_pct=depth_target_pct, jackknife=jackknife)
    result, active = _calibrate_refined(pairs, board, size, apply_refinement(usable, refinement), rejected,
                                        rejected_err, warnings, refinement, ref_scores, **rest)
    # a bow that only one corner method sees is that method's bias, not the board's
    alt = flat_by_other_corners(active, board, size, result.distortion, ref_scores, refinement,
                                result.board_shape) if auto else None
    if alt is not None:
        m, flat = alt
        b = result.board_shape
        note = (f"the {refinement} corners see the board bowed {b.bow_mm:+.2f} mm (+-{b.bow_std_mm:.2f}), the "
                f"{m} corners see it flat ({flat.bow_left_mm:+.2f} / {flat.bow_right_mm:+.2f} mm): a bias of the "
                f"{refinement} corners, not a bent board; the {m} corners are used")
        result, _ = _calibrate_refined(pairs, board, size, apply_refinement(usable, m), rejected, rejected_err,
                                       warnings + [note], m, ref_scores, **rest)
    return result


def _calibrate_refined(pairs, board, size, usable, rejected, rejected_err, warnings, refinement, ref_scores, *,
                       distortion, reject, min_pairs, seed, depth_target_pct, jackknife,
                       ) -> tuple[StereoCalibration, list[CornerPair]]:
    """:func:`calibrate_stereo` from the usable views with their corners refined by
    ``refinement``: the outlier loop and model choice, the checks, the standard deviations and
    the verdict. Returns the calibration and the views it used (their corners)."""
    rejected, rejected_err, warnings = list(rejected), list(rejected_err), list(warnings)
    model, model_scores, (sol, active, out, thr, rounds, dropped) = _solve_model(
        usable, board, size, distortion, reject=reject, min_pairs=min_pairs, seed=seed, warnings=warnings)
    for p, err, reason in out:
        rejected.append(RejectedView(p.left_name, p.right_name, reason))
        rejected_err.append(err)

    chk = stereo_checks(sol, active, board, size)
    n = sol.n_common.astype(float)
    rms_l = float(np.sqrt(np.sum(n * sol.per_view[:, 0] ** 2) / n.sum()))
    rms_r = float(np.sqrt(np.sum(n * sol.per_view[:, 1] ** 2) / n.sum()))
    cov_l = _coverage("left", [v.left for v in active], size, board, sol.K1, sol.D1)
    cov_r = _coverage("right", [v.right for v in active], size, board, sol.K2, sol.D2)
    std_solver = _param_std(sol, model)
    std_jk = jackknife_std(active, board, size, model, sol, seed=seed) if jackknife else {}
    std_model = model_std(active, board, size, model, sol) if jackknife else {}
    shape = board_shape(active, board, size, model, sol) if jackknife else None
    std_board = {k: abs(v) for k, v in shape.shift.items()} if shape is not None else {}
    std = combine_std(std_solver, std_jk, std_model, std_board)
    baseline_m = float(np.linalg.norm(sol.T))
    depth_pct = depth_std_pct(std, std_jk, float(sol.K1[0, 0]), baseline_m)
    verdict, reasons = _verdict(rms=sol.rms, epi=chk.epipolar_rms_px,
                                sq_rel=chk.square_size_measured_m / board.square_size_m - 1.0,
                                pairs=len(active), n_rejected=len(rejected), n_total=len(pairs),
                                covs=(cov_l, cov_r), std=std, K1=sol.K1,
                                depth=(depth_pct, depth_target_pct, DEPTH_CHECK_M),
                                board=(shape, baseline_m))
    rig = _rig(sol, model, size, board, chk, active, rejected, std, verdict, reasons, rms_l, rms_r)
    return StereoCalibration(
        rig=rig, board=board, image_size=size, distortion=model, model_selection=model_scores,
        views=chk.views, rejected=tuple(rejected), rejected_error_px=tuple(rejected_err),
        rms_left_px=rms_l, rms_right_px=rms_r, rms_stereo_px=float(sol.rms), epipolar_rms_px=chk.epipolar_rms_px,
        square_size_measured_m=chk.square_size_measured_m, square_size_std_m=chk.square_size_std_m, param_std=std,
        coverage_left=cov_l, coverage_right=cov_r, verdict=verdict, reasons=reasons,
        warnings=tuple(warnings), outlier_threshold_px=float(thr), rounds=rounds, corners_dropped=dropped,
        refinement=refinement, refinement_scores=ref_scores, param_std_solver=std_solver,
        param_std_jackknife=std_jk, param_std_model=std_model, depth_std_pct=depth_pct,
        depth_target_pct=float(depth_target_pct), param_std_board=std_board, board_shape=shape), active


def _rig(sol, model, size, board, chk, active, rejected, std, verdict, reasons, rms_l, rms_r) -> StereoRig:
    """The calibrated rig with its quality block."""
    from .. import __version__

    cv2 = _cv2()
    quality = CalibrationQuality(
        rms_left_px=rms_l, rms_right_px=rms_r, rms_stereo_px=float(sol.rms), epipolar_rms_px=chk.epipolar_rms_px,
        square_size_given_m=board.square_size_m, square_size_measured_m=chk.square_size_measured_m,
        views_used=len(active), views_rejected=tuple(rejected),
        date=_dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        board=board_to_dict(board), distortion_model=model, param_std=std, verdict=verdict,
        reasons=reasons, software=f"stereoloc {__version__}, OpenCV {cv2.__version__}")
    nd = _N_DIST[model]
    left = CameraModel(sol.K1, sol.D1[:nd], size, _ROS_MODEL[model], name="left")
    right = CameraModel(sol.K2, sol.D2[:nd], size, _ROS_MODEL[model], name="right")
    return StereoRig.from_opencv(left, right, sol.R, sol.T, quality=quality)
