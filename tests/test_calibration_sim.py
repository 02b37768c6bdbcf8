"""Calibration from rendered simulator views (images -> corners -> rig), against the true rig.

The issue's "Done when": >= 20 pairs of a 1280x720 rig with real-world distortion and sensor
noise, the seed's 8x12-square board (7x11 inner corners) and a 10x7-square one (9x6 inner
corners); fx, fy within 0.2 %, cx, cy within 1.5 px, baseline within 0.2 %, rotation between the
cameras within 0.05 deg; 3 planted bad views exactly rejected; ChArUco from partly out-of-frame
views recovers the rig as well.

The seed board runs at the full 1280x720. To fit the suite's time budget the 9x6 and the
ChArUco boards run at 960x540 (the example rig scaled); the relative tolerances stay, the
principal-point tolerance (pixels) is scaled with the image: 1.5 px at 1280 wide is 1.125 px
at 960, as strict in angle. (At 640x360 the detector misplaces corners of steep views of the
small 9x6 board by up to 3 px, and fx came out 0.37 % off: resolution does matter.)
"""
from __future__ import annotations

import numpy as np
import pytest

import simcache
from calibsynth import rotation_error_deg
from stereoloc.calibration import calibrate_stereo
from stereoloc.corners import detect_corners_many, pair_corners

from tolerances import BASELINE_TOL, FOCAL_TOL, PRINCIPAL_TOL_PX_AT_1280, ROTATION_TOL_DEG
N_VIEWS = 20
#: corner accuracy the detector reaches on the renders (px RMS per coordinate)
CORNER_RMS_PX = 0.1


def _detect(views, board, names=None):
    L = detect_corners_many([v.left for v in views], board, workers=2, progress=False)
    R = detect_corners_many([v.right for v in views], board, workers=2, progress=False)
    names = names or [(f"left{k:02d}.png", f"right{k:02d}.png") for k in range(len(views))]
    return [pair_corners(a, b, board, left_name=n[0], right_name=n[1]) for a, b, n in zip(L, R, names)]


def _assert_recovers(est, truth):
    tol_px = PRINCIPAL_TOL_PX_AT_1280 * truth.image_size.width / 1280
    for a, b in ((est.left, truth.left), (est.right, truth.right)):
        assert abs(a.fx_px / b.fx_px - 1) <= FOCAL_TOL and abs(a.fy_px / b.fy_px - 1) <= FOCAL_TOL, (a.K, b.K)
        assert abs(a.cx_px - b.cx_px) <= tol_px and abs(a.cy_px - b.cy_px) <= tol_px, (a.K, b.K)
    assert abs(est.baseline_m / truth.baseline_m - 1) <= BASELINE_TOL, (est.baseline_m, truth.baseline_m)
    assert rotation_error_deg(est.R_right_left, truth.R_right_left) <= ROTATION_TOL_DEG


def _corner_errors(views, pairs, board):
    out = []
    for v, p in zip(views, pairs):
        if len(p.ids) == 0:
            continue
        for uv, truth in ((p.uv_left_px, v.corners_left), (p.uv_right_px, v.corners_right)):
            e = uv - truth[p.ids]
            if board.is_symmetric_180:                  # our numbering may start at either end
                e2 = uv[::-1] - truth[p.ids]
                if np.abs(e2).max() < np.abs(e).max():
                    e = e2
            out.append(e)
    return np.concatenate(out)


# -- the seed board at full resolution, with planted bad views ------------------------------
@pytest.fixture(scope="module")
def seed_full():
    import cv2

    board = simcache.board("seed7x11")
    truth = simcache.rig("example", None)
    views = simcache.calib_views("example", "seed7x11", N_VIEWS, 0, size=None, supersample=1)
    pairs = _detect(views, board)
    # planted: two mislabelled pairs (the right image of another view) and one view whose left
    # image is smeared by motion (a one-sided 12 px streak: the board moved during the exposure
    # of one camera only)
    k = np.zeros((1, 12), np.float32)
    k[0, :] = 1.0 / 12
    smeared = cv2.filter2D(views[3].left, -1, k, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    planted_imgs = [(views[2].left, views[9].right), (views[11].left, views[4].right), (smeared, views[3].right)]
    planted_names = [("left02.png", "mislabelled_right09.png"), ("left11.png", "mislabelled_right04.png"),
                     ("blurred_left03.png", "right03.png")]
    L = detect_corners_many([a for a, _ in planted_imgs], board, progress=False)
    R = detect_corners_many([b for _, b in planted_imgs], board, progress=False)
    planted = [pair_corners(a, b, board, left_name=n[0], right_name=n[1]) for a, b, n in zip(L, R, planted_names)]
    return board, truth, views, pairs, planted


@pytest.mark.slow
def test_seed_board_corners_are_accurate(seed_full):
    board, truth, views, pairs, _ = seed_full
    assert sum(1 for p in pairs if len(p.ids) == board.n_corners) >= N_VIEWS - 1
    e = _corner_errors(views, pairs, board)
    assert np.sqrt(np.mean(e ** 2)) < CORNER_RMS_PX


@pytest.mark.slow
def test_seed_board_1280x720_recovers_rig_and_rejects_exactly_the_planted(seed_full):
    board, truth, views, pairs, planted = seed_full
    assert all(p.left.found and p.right.found for p in planted)
    mixed = pairs[:5] + planted[:1] + pairs[5:12] + planted[1:2] + pairs[12:] + planted[2:]
    res = calibrate_stereo(mixed, board)
    outliers = sorted((r.left, r.right) for r, e in zip(res.rejected, res.rejected_error_px) if np.isfinite(e))
    assert outliers == sorted((p.left_name, p.right_name) for p in planted), res.rejected
    # views without a board (if the detector missed one) are listed, not counted as outliers
    missing = [p for p in pairs if not (p.left.found and p.right.found)]
    assert len(res.rejected) == len(planted) + len(missing)
    assert res.rig.quality.views_used == N_VIEWS - len(missing)
    _assert_recovers(res.rig, truth)
    q = res.rig.quality
    assert abs(q.square_size_measured_m / board.square_size_m - 1) < 0.002
    assert q.epipolar_rms_px < 0.2 and q.rms_stereo_px < 0.2


# -- a 10x7-square board (9x6 inner corners) ----------------------------------------------
@pytest.mark.slow
def test_9x6_board_recovers_rig():
    board = simcache.board("chess9x6")
    truth = simcache.rig("example", (960, 540))
    views = simcache.calib_views("example", "chess9x6", N_VIEWS, 1, size=(960, 540), supersample=1)
    pairs = _detect(views, board)
    assert np.sqrt(np.mean(_corner_errors(views, pairs, board) ** 2)) < CORNER_RMS_PX
    res = calibrate_stereo(pairs, board)
    _assert_recovers(res.rig, truth)
    # at this resolution the detector misplaces a few corners of some steep views by 0.5-3 px;
    # any view left out as an outlier must be one of those (its worst true corner error is
    # well above a typical view's)
    worst = {}
    for v, p in zip(views, pairs):
        worst[p.left_name] = max(np.abs(p.uv_left_px - v.corners_left[p.ids]).max(),
                                 np.abs(p.uv_right_px - v.corners_right[p.ids]).max())
    typical = np.median(list(worst.values()))
    for r in res.rejected:
        assert worst[r.left] > 2 * typical, (r, worst[r.left], typical)


# -- ChArUco with the board partly out of frame -----------------------------------------------
@pytest.mark.slow
def test_charuco_partial_views_recover_rig():
    board = simcache.board("charuco8x6")
    truth = simcache.rig("example", (960, 540))
    views = simcache.calib_views("example", "charuco8x6", N_VIEWS, 2, partial=True, size=(960, 540),
                                 supersample=1)
    pairs = _detect(views, board)
    used = [p for p in pairs if len(p.ids) > 0]
    assert sum(1 for p in used if len(p.ids) < board.n_corners) >= 5      # really partial views
    assert len(used) >= N_VIEWS - 4          # a few views show too little of the board
    res = calibrate_stereo(pairs, board)
    _assert_recovers(res.rig, truth)
