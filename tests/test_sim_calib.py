"""Rendered calibration views: detectors find the true corners; true corners give the true rig."""
from __future__ import annotations

import numpy as np
import pytest

import simcache
from stereoloc.errors import ValidationError

SB_MEDIAN_PX = 0.1         # Done-when: findChessboardCornersSB within 0.1 px (median)
CHARUCO_MEDIAN_PX = 0.15
CALIB_K_PX = 1e-2          # calibrating on exact corners recovers K to this (pixels)
CALIB_DIST = 1e-3
CALIB_R = 1e-5
CALIB_T_M = 1e-5


def _crit():
    import cv2

    return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 300, 1e-14)


def _best_order(found, true):
    e1 = np.linalg.norm(found - true, axis=1)
    e2 = np.linalg.norm(found[::-1] - true, axis=1)
    return e1 if np.median(e1) <= np.median(e2) else e2


@pytest.mark.slow
def test_chessboard_corners_found_where_projected():
    import cv2

    views = simcache.calib_views("example", "chess9x6", 4, seed=0)
    board = simcache.board("chess9x6")
    medians = []
    for v in views:
        assert np.all(np.isfinite(v.corners_left)) and np.all(np.isfinite(v.corners_right))
        for img, true in ((v.left, v.corners_left), (v.right, v.corners_right)):
            g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            ok, c = cv2.findChessboardCornersSB(g, board.pattern_size, flags=cv2.CALIB_CB_ACCURACY)
            assert ok
            medians.append(np.median(_best_order(c.reshape(-1, 2), true)))
    assert np.median(medians) < SB_MEDIAN_PX, medians


@pytest.mark.slow
def test_charuco_partial_views_detected_at_true_corners():
    import cv2

    views = simcache.calib_views("example", "charuco8x6", 5, seed=1, partial=True, supersample=1)
    board = simcache.board("charuco8x6")
    det = cv2.aruco.CharucoDetector(board.cv2_charuco_board())
    errs, partial, found = [], 0, 0
    for v in views:
        inside = np.isfinite(v.corners_left[:, 0])
        partial += int(not inside.all())
        cc, ci, _, _ = det.detectBoard(cv2.cvtColor(v.left, cv2.COLOR_BGR2GRAY))
        if ci is None or len(ci) < 6:
            continue
        found += 1
        ci = ci.ravel()
        assert inside[ci].all()                 # nothing detected where truth says out of frame
        errs.extend(np.linalg.norm(cc.reshape(-1, 2) - v.corners_left[ci], axis=1))
    assert partial >= 2 and found >= 3
    assert np.median(errs) < CHARUCO_MEDIAN_PX


def test_opencv_calibration_on_true_corners_returns_true_rig():
    import cv2

    views = simcache.calib_views("example", "chess9x6", 14, seed=2, size=None, images=False)
    rig = simcache.rig("example")
    obj = [simcache.board("chess9x6").object_points().astype(np.float32)] * len(views)
    size = rig.image_size.as_tuple()
    res = {}
    for side in ("left", "right"):
        pts = [getattr(v, f"corners_{side}").astype(np.float32) for v in views]
        rms, K, d, _, _ = cv2.calibrateCamera(obj, pts, size, None, None, flags=0, criteria=_crit())
        cam = getattr(rig, side)
        assert rms < 1e-3
        assert np.abs(K - cam.K).max() < CALIB_K_PX
        assert np.abs(d.ravel() - cam.dist).max() < CALIB_DIST
        res[side] = (pts, K, d)
    out = cv2.stereoCalibrate(obj, res["left"][0], res["right"][0], res["left"][1], res["left"][2],
                              res["right"][1], res["right"][2], size, flags=cv2.CALIB_FIX_INTRINSIC,
                              criteria=_crit())
    R, T = out[5], out[6]
    assert np.abs(R - rig.R_right_left).max() < CALIB_R
    assert np.abs(T.ravel() - rig.t_right_left_m).max() < CALIB_T_M
    # the poses cover the field: board centres reach every image quadrant
    W, H = size
    c = np.array([np.nanmean(v.corners_left, 0) for v in views])
    assert {(x > W / 2, y > H / 2) for x, y in c} == {(a, b) for a in (0, 1) for b in (0, 1)}


def test_views_deterministic_and_light_varies():
    from stereoloc.sim import calibration_views

    def views(seed):
        return calibration_views(simcache.rig("example", (320, 180)), simcache.board("chess9x6"), 2, seed=seed,
                                 supersample=1)

    a, b, c = views(0), views(0), views(1)
    assert all(x.left.tobytes() == y.left.tobytes() and x.right.tobytes() == y.right.tobytes()
               for x, y in zip(a, b))
    assert np.array_equal(a[0].T_left_board, b[0].T_left_board)
    assert not np.array_equal(a[0].T_left_board, c[0].T_left_board)
    assert a[0].light_scale != a[1].light_scale


def test_calibration_view_arguments():
    from stereoloc.sim import calibration_views

    rig = simcache.rig("example", (640, 360))
    board = simcache.board("chess9x6")
    with pytest.raises(ValidationError) as e:
        calibration_views(rig, board, 0, seed=0)
    assert e.value.field == "n_views"
    with pytest.raises(ValidationError) as e:
        calibration_views("x", board, 1, seed=0)
    assert e.value.field == "rig"
    with pytest.raises(ValidationError) as e:
        calibration_views(rig, "board", 1, seed=0)
    assert e.value.field == "board"
    with pytest.raises(ValidationError) as e:
        calibration_views(rig, board, 1, seed=0, supersample=0)
    assert e.value.field == "supersample"
    from stereoloc.board import Board

    with pytest.raises(ValidationError) as e:      # a 0.9 m-square board cannot fit both views
        calibration_views(rig, Board("chessboard", 9, 6, 0.9), 1, seed=0, images=False)
    assert e.value.field == "board"
