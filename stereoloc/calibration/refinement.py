"""Which corner refinement a data set uses: decided on the user's own views, by held-out error.

Every chessboard detection carries its corners refined by several methods
(:data:`stereoloc.corners.REFINEMENTS`). A method that misplaces corners by a view-dependent
amount (the sector-based detector's own sub-pixel output does, by a few hundredths of a pixel
on small or blurred squares) fits the views it was calibrated on but predicts other views
worse. So each method is scored by K-fold cross-validation over views: calibrate each camera
on the other folds, fit only the board pose of each held-out view, and measure its RMS
reprojection error; the method with the lowest median over held-out views (both cameras) wins.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..board import Board
from ..corners import REFINEMENTS, CornerPair
from ..errors import CalibrationError, ValidationError
from ..rig import ImageSize
from .solve import _heldout_rms

__all__ = ["REFINEMENT_CHOICES", "REFINEMENT_FOLDS", "select_refinement", "apply_refinement",
           "flat_by_other_corners"]

#: ``refinement`` choices of :func:`stereoloc.calibration.calibrate_stereo`.
REFINEMENT_CHOICES = ("auto",) + REFINEMENTS
REFINEMENT_FOLDS = 4
#: fewest views to cross-validate over; below it ``auto`` keeps the detector's corners
MIN_VIEWS_REFINEMENT = 6
#: the model the refinements are compared with (the comparison is about corners, not lenses)
REFINEMENT_MODEL = "k1k2k3"


def _has_candidates(views: Sequence[CornerPair]) -> bool:
    return bool(views) and all(v.left.candidates is not None and v.right.candidates is not None for v in views)


def apply_refinement(views: Sequence[CornerPair], refinement: str) -> list[CornerPair]:
    """The views with every image's corners from ``refinement`` (views without candidates as they are)."""
    if refinement not in REFINEMENTS:
        raise ValidationError(f"must be one of {', '.join(REFINEMENT_CHOICES)}, got {refinement!r}",
                              field="refinement")
    return [v.refined(refinement) for v in views]


def select_refinement(views: Sequence[CornerPair], board: Board, size: ImageSize, *,
                      folds: int = REFINEMENT_FOLDS, seed: int = 0) -> tuple[str, dict[str, float]]:
    """Pick the corner refinement by K-fold cross-validation over views.

    Returns
    -------
    refinement : str
        The method of :data:`~stereoloc.corners.REFINEMENTS` with the lowest held-out error;
        ``"detector"`` when the views carry no candidates or are too few (fewer than
        :data:`MIN_VIEWS_REFINEMENT`).
    heldout_rms_px : dict
        Median RMS reprojection error (px) of the held-out views (both cameras) per method;
        NaN where a method failed to solve; empty when nothing was compared.
    """
    n = len(views)
    if n < MIN_VIEWS_REFINEMENT or not _has_candidates(views):
        return "detector", {}
    rng = np.random.default_rng(seed)
    parts = np.array_split(rng.permutation(n), min(folds, n))
    scores: dict[str, float] = {}
    for method in REFINEMENTS:
        vm = apply_refinement(views, method)
        per_view = []
        try:
            for part in parts:
                test = set(part.tolist())
                for side in ("left", "right"):
                    tr = [getattr(vm[i], side) for i in range(n) if i not in test]
                    te = [getattr(vm[i], side) for i in sorted(test)]
                    per_view.append(_heldout_rms(board, tr, te, size, REFINEMENT_MODEL))
            e = np.concatenate(per_view)
            scores[method] = float(np.median(e)) if e.size else float("nan")
        except CalibrationError:
            scores[method] = float("nan")
    finite = {k: v for k, v in scores.items() if np.isfinite(v)}
    if not finite:
        return "detector", scores
    return min(finite, key=finite.get), scores


def flat_by_other_corners(views: Sequence[CornerPair], board: Board, size: ImageSize, model: str,
                          scores: dict[str, float], chosen: str, shape):
    """Another refinement whose corners see the board flat where ``chosen``'s see it bent.

    A bow is the board's, so every corner method must see the same one. A corner bias that grows
    with the distance from the board's centre (the detector's own sub-pixel output on small,
    blurred squares) looks like a bow, and it is consistent from view to view, so the held-out
    error that picked ``chosen`` does not see it (measured: an 8x6 board of 25 mm on an unseen
    848x480 rig, the detector's corners 0.105 px held out, a bow of 0.2 mm on a flat board and the
    focal length 0.46 % off; the subpix corners 0.120 px, flat, 0.002 % off). So when ``shape``
    (:class:`~stereoloc.calibration.flatness.BoardShape` of ``chosen``) is bent, the other methods
    are tried in the order of their held-out error: the first whose board is flat and whose bow
    differs from ``chosen``'s by more than BOW_SIGMAS combined standard deviations is returned
    as ``(method, its BoardShape)``; None when every method sees the bend (a bent board) or none
    could be solved."""
    from .flatness import BOW_SIGMAS, board_shape
    from .solve import solve

    if shape is None or not shape.bent:
        return None
    for m in sorted((k for k, v in scores.items() if k != chosen and np.isfinite(v)), key=scores.get):
        vm = apply_refinement(views, m)
        try:
            other = board_shape(vm, board, size, model, solve(vm, board, size, model))
        except CalibrationError:
            continue
        if other is None or other.bent:
            continue
        if abs(shape.bow_mm - other.bow_mm) > BOW_SIGMAS * float(np.hypot(shape.bow_std_mm, other.bow_std_mm)):
            return m, other
    return None
