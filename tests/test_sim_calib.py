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


# -- a bowed board (CalibLook.bow_mm) ------------------------------------------------------------
#: SHA-256 (first 16 hex) of left, right and the true corners of small flat-board renders,
#: recorded with the renderer before bowed boards existed: a flat look must leave every byte as
#: it was. Tied to this numpy / OpenCV build (as test_sim_render.RENDER_SHA).
FLAT_CALIB_SHA = {"numpy 2.4.6, OpenCV 5.1.0, no AVX-512": {"chessboard": "27c23e9c3b4f6108",
                                                          "charuco": "2a1e02f76a08eee3"}}
#: a bent board's ray hits lie on its cylinder to this (metres; float64 closed form)
BENT_SURFACE_TOL_M = 1e-9
#: the detector finds a bent board's rendered corners within this of the true ones (median, px)
BENT_DETECT_MEDIAN_PX = 0.1


def _flat_case(kind):
    from stereoloc.board import Board
    from stereoloc.sim.calib import CalibLook

    if kind == "chessboard":
        return Board("chessboard", 9, 6, 0.03), None
    return (Board("charuco", 8, 6, 0.04, 0.03, "5X5_100"),
            CalibLook(white=0.7, gloss=0.8, motion_px=2.0, jpeg_quality=80, bow_mm=0.0))


@pytest.mark.parametrize("kind", ["chessboard", "charuco"])
def test_flat_board_renders_as_before_bows_existed(kind):
    import hashlib

    recorded = FLAT_CALIB_SHA.get(simcache.simd_platform())
    if recorded is None:                  # the renderer's bits depend on the CPU's SIMD kernels
        pytest.skip(f"calibration render hashes not recorded for {simcache.simd_platform()}")
    from stereoloc.sim import calibration_views

    board, look = _flat_case(kind)
    h = hashlib.sha256()
    for v in calibration_views(simcache.rig("cheap", (320, 240)), board, 2, seed=5, supersample=2, look=look):
        assert np.array_equal(v.points_board, board.object_points())
        for a in (v.left, v.right, v.corners_left, v.corners_right):
            h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest()[:16] == recorded[kind]


@pytest.fixture(scope="module")
def bowed_views():
    """A strongly bowed 9x6 board (8 mm over its corners), both signs, close to the cheap rig."""
    from stereoloc.board import Board
    from stereoloc.sim import calibration_views
    from stereoloc.sim.calib import CalibLook

    board = Board("chessboard", 9, 6, 0.03)
    rig = simcache.rig("cheap", None)
    out = {}
    for bow in (8.0, -8.0):
        look = CalibLook(bow_mm=bow, bow_axis_deg=30.0, distance_m=(0.45, 0.6), noise_scale=0.5)
        out[bow] = calibration_views(rig, board, 2, seed=3, supersample=2, look=look)
    return rig, board, out


def test_bowed_board_geometry_is_the_bent_print(bowed_views):
    from stereoloc.frames import transform_points
    from stereoloc.sim.calib import CalibLook, board_bend, board_points

    rig, board, views = bowed_views
    obj = board.object_points()
    for bow, vs in views.items():
        pts = views[bow][0].points_board
        assert np.array_equal(pts, board_points(board, CalibLook(bow_mm=bow, bow_axis_deg=30.0)))
        # the corner farthest from the bend line lies bow_mm off the plane, on the named side
        assert np.max(np.abs(pts[:, 2])) == pytest.approx(abs(bow) * 1e-3, rel=1e-9)
        assert np.sign(pts[np.argmax(np.abs(pts[:, 2])), 2]) == np.sign(bow)
        # the print is not stretched: neighbouring corners stay a square apart along the surface,
        # so their chord is a hair shorter, never longer
        chord = np.linalg.norm(np.diff(pts.reshape(6, 9, 3), axis=1), axis=2)
        assert np.all(chord <= board.square_size_m + 1e-12) and np.all(chord > board.square_size_m * (1 - 1e-3))
        kappa = board_bend(board, CalibLook(bow_mm=bow, bow_axis_deg=30.0))[0]
        assert abs(kappa) > 0.5                       # strongly bent: radius below 2 m
        for v in vs:
            # the true corners are the projections of the bent corners, not of the flat ones
            assert np.allclose(v.corners_left, rig.left.project(transform_points(v.T_left_board, pts)), atol=1e-9)
            flat = rig.left.project(transform_points(v.T_left_board, obj))
            assert np.max(np.linalg.norm(v.corners_left - flat, axis=1)) > 0.5


def test_bowed_board_ray_hits_lie_on_the_cylinder(bowed_views):
    from stereoloc.frames import rot_x, rot_y
    from stereoloc.sim import render as rd
    from stereoloc.sim.calib import CalibLook, _board_extent, board_bend
    from stereoloc.sim.raycast import _hit_prim, bent_from_print, print_from_bent

    rig, board, _ = bowed_views
    R = rot_x(25.0) @ rot_y(-35.0)
    c = np.array([-0.1, -0.05, 0.5])
    for bow in (8.0, -8.0):
        bend = board_bend(board, CalibLook(bow_mm=bow, bow_axis_deg=30.0))
        prims = rd.Prims.build([dict(geom=rd.GEOM_RECT, mat=rd.MAT_BOARD, c=c, s=(0, 0, 0), tint=(1, 1, 1),
                                     caster=False, R=R, ext=_board_extent(board), tex=0, bend=bend)])
        # rays from the origin through a grid of points of the bent print
        xy = np.stack(np.meshgrid(np.linspace(-0.02, 0.26, 40), np.linspace(-0.02, 0.17, 30)), -1).reshape(-1, 2)
        X = bent_from_print(xy, bend) @ R.T + c
        d = X / np.linalg.norm(X, axis=1, keepdims=True)
        t = _hit_prim(prims, 0, np.zeros(3), d[:, 0], d[:, 1], d[:, 2])
        assert np.all(np.isfinite(t))
        P = d * t[:, None]
        # each ray meets the surface where the print point it was aimed at is (float64, closed form)
        assert np.max(np.abs(P - X)) < BENT_SURFACE_TOL_M
        Pb = (P - c) @ R
        bx, by, _ = print_from_bent(Pb, bend)
        assert np.max(np.abs(np.column_stack([bx, by]) - xy)) < BENT_SURFACE_TOL_M
        # the same rays miss the flat plane's hits by millimetres: the bend is seen
        flat = rd.Prims.build([dict(geom=rd.GEOM_RECT, mat=rd.MAT_BOARD, c=c, s=(0, 0, 0), tint=(1, 1, 1),
                                    caster=False, R=R, ext=_board_extent(board), tex=0)])
        tf = _hit_prim(flat, 0, np.zeros(3), d[:, 0], d[:, 1], d[:, 2])
        assert np.nanmax(np.abs(np.where(np.isfinite(tf), tf - t, np.nan))) > 1e-3


def test_bowed_board_detected_where_the_bent_corners_project(bowed_views):
    import cv2

    from stereoloc.frames import transform_points

    rig, board, views = bowed_views
    for vs in views.values():
        for v in vs:
            ok, c = cv2.findChessboardCornersSB(cv2.cvtColor(v.left, cv2.COLOR_BGR2GRAY), board.pattern_size,
                                                flags=cv2.CALIB_CB_ACCURACY)
            assert ok
            c = c.reshape(-1, 2)
            err = _best_order(c, v.corners_left)
            flat = rig.left.project(transform_points(v.T_left_board, board.object_points()))
            assert np.median(err) < BENT_DETECT_MEDIAN_PX
            assert np.median(_best_order(c, flat)) > 2 * np.median(err)


def test_random_look_bows_some_boards_and_keeps_the_rest():
    from dataclasses import replace

    from stereoloc.sim.calib import MAX_BOW_MM, random_look

    bows = []
    for seed in range(40):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        bowed, flat = random_look(a, distance_m=(0.6, 1.5)), random_look(b, distance_m=(0.6, 1.5), max_bow_mm=0.0)
        assert replace(bowed, bow_mm=0.0, bow_axis_deg=0.0) == flat and flat.bow_mm == 0.0
        assert a.uniform() == b.uniform()            # the caller's stream is left as it was
        bows.append(bowed.bow_mm)
    bows = np.array(bows)
    assert 10 <= np.sum(bows != 0) <= 30 and np.all(np.abs(bows) <= MAX_BOW_MM)
    assert np.any(bows > 0) and np.any(bows < 0)


def test_a_bow_too_deep_is_refused():
    from stereoloc.board import Board
    from stereoloc.sim import calibration_views
    from stereoloc.sim.calib import CalibLook

    with pytest.raises(ValidationError) as e:       # 30 mm over a 9x6 board of 30 mm squares
        calibration_views(simcache.rig("cheap", (320, 240)), Board("chessboard", 9, 6, 0.03), 1, seed=0,
                          images=False, look=CalibLook(bow_mm=30.0))
    assert e.value.field == "look.bow_mm"
