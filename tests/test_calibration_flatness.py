"""The board-flatness check (calibration/flatness.py): a bowed board is measured back from the
views, the standard deviations take in what the bend does, and the verdict says so.

The views are the simulator's true corners of a bowed board (``CalibLook.bow_mm``, the print
wrapped round a cylinder: the exact truth, not the check's quadratic) with Gaussian noise, on the
cheap 640x480 rig with a 9x6 board of 30 mm squares at 0.6-1.5 m. The image-level figures over
random looks are in benchmarks/bench_calibration.py --bow (docs/calibration.md).
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from stereoloc.board import Board
from stereoloc.corners import Corners, pair_corners

BOARD = Board("chessboard", 9, 6, 0.03)
N_VIEWS = 12
NOISE_PX = 0.05
#: the strong bow, and how close the check must measure it (mm)
STRONG_BOW_MM = 2.0
BOW_TOL_MM = 0.15
#: a reported sigma must cover the true error: |error| <= COVER_SIGMAS * sigma
COVER_SIGMAS = 3.0


@functools.lru_cache(maxsize=None)
def _views(bow_mm: float, seed: int = 41):
    from stereoloc.sim.calib import CalibLook, calibration_views
    from stereoloc.sim.rigs import cheap_rig

    rig = cheap_rig()
    look = CalibLook(bow_mm=bow_mm, bow_axis_deg=70.0, distance_m=(0.6, 1.5))
    views = calibration_views(rig, BOARD, N_VIEWS, seed=seed, images=False, look=look)
    rng = np.random.default_rng(seed)
    size = rig.left.image_size
    pairs = []
    for k, v in enumerate(views):
        cs = [Corners(c + rng.normal(0.0, NOISE_PX, c.shape), v.ids, size, "synthetic")
              for c in (v.corners_left, v.corners_right)]
        pairs.append(pair_corners(cs[0], cs[1], BOARD, left_name=f"left{k:02d}", right_name=f"right{k:02d}"))
    return rig, tuple(pairs)


def _shape(bow_mm: float):
    from stereoloc.calibration.flatness import board_shape
    from stereoloc.calibration.solve import solve

    rig, pairs = _views(bow_mm)
    sol = solve(list(pairs), BOARD, rig.left.image_size, "k1k2")
    return board_shape(list(pairs), BOARD, rig.left.image_size, "k1k2", sol)


def test_a_flat_board_is_measured_flat():
    shape = _shape(0.0)
    assert shape is not None and shape.n_views == N_VIEWS
    assert abs(shape.bow_left_mm) < 3 * shape.bow_std_mm + 0.02 and abs(shape.bow_right_mm) < 3 * shape.bow_std_mm + 0.02
    assert not shape.bent and shape.shift == {}


@pytest.mark.slow
@pytest.mark.parametrize("bow_mm", [STRONG_BOW_MM, -STRONG_BOW_MM])
def test_a_bowed_board_is_measured_back(bow_mm):
    shape = _shape(bow_mm)
    assert shape.bent
    for b in (shape.bow_left_mm, shape.bow_right_mm, shape.bow_mm):
        assert b == pytest.approx(bow_mm, abs=BOW_TOL_MM)
    # the bent board's corners: the sag the two cameras measured, on the flat layout
    assert np.array_equal(shape.points_board[:, :2], BOARD.object_points()[:, :2])
    assert 1e3 * np.ptp(shape.points_board[:, 2]) > 0.5 * abs(bow_mm)
    assert set(shape.shift) >= {"fx_left", "cy_right", "baseline_m", "rotation_deg"}


def test_cameras_that_disagree_are_no_evidence_of_a_bend():
    from stereoloc.calibration.flatness import BoardShape

    pts = BOARD.object_points()
    assert BoardShape(1.0, -1.0, 0.01, pts, 10).bow_mm == 0.0
    assert BoardShape(1.0, 0.8, 0.01, pts, 10).bow_mm == pytest.approx(0.8)
    assert not BoardShape(1.0, 0.8, 0.3, pts, 10).bent          # within 3 of its sigmas
    assert not BoardShape(0.1, 0.1, 0.001, pts, 10).bent        # below BOW_MIN_MM


def test_no_check_without_every_corner_or_for_charuco():
    from stereoloc.calibration.flatness import board_shape
    from stereoloc.calibration.solve import solve

    rig, pairs = _views(0.0)
    size = rig.left.image_size
    sol = solve(list(pairs), BOARD, size, "k1k2")
    assert board_shape(list(pairs[:5]), BOARD, size, "k1k2", sol) is None
    charuco = Board("charuco", 10, 7, 0.03, 0.022, "5X5_100")
    assert board_shape(list(pairs), charuco, size, "k1k2", sol) is None


def _errors_and_z(cal, rig):
    from stereoloc.frames import rotation_angle_deg

    z = {}
    for side in ("left", "right"):
        for k in ("fx", "fy", "cx", "cy"):
            e = getattr(getattr(cal.rig, side), k) - getattr(getattr(rig, side), k)
            z[f"{k}_{side}"] = abs(e) / cal.param_std[f"{k}_{side}"]
    z["baseline_m"] = abs(cal.rig.baseline_m - rig.baseline_m) / cal.param_std["baseline_m"]
    z["rotation_deg"] = rotation_angle_deg(cal.rig.R_right_left @ rig.R_right_left.T) / cal.param_std["rotation_deg"]
    return z


@pytest.mark.slow
def test_a_bowed_board_is_in_the_sigmas_and_the_verdict():
    from stereoloc.calibration import calibrate_stereo

    rig, pairs = _views(STRONG_BOW_MM)
    cal = calibrate_stereo(list(pairs), BOARD)
    assert cal.board_shape is not None and cal.board_shape.bent
    assert cal.param_std_board and set(cal.param_std_board) == set(cal.board_shape.shift)
    z = _errors_and_z(cal, rig)
    assert max(z.values()) <= COVER_SIGMAS, z
    assert cal.verdict in ("acceptable", "poor")
    assert any("the board is not flat" in r and "glue the print flat" in r for r in cal.reasons), cal.reasons
    # without the bend's term the same calibration claims far too much (what the check is for)
    assert max(abs(cal.board_shape.shift["fx_left"]), abs(cal.board_shape.shift["fx_right"])) > \
        COVER_SIGMAS * cal.param_std_jackknife["fx_left"]


@pytest.mark.slow
def test_a_flat_board_keeps_its_sigmas():
    from stereoloc.calibration import calibrate_stereo

    rig, pairs = _views(0.0)
    cal = calibrate_stereo(list(pairs), BOARD)
    assert cal.board_shape is not None and not cal.board_shape.bent
    assert cal.param_std_board == {}
    assert not any("not flat" in r for r in cal.reasons)
    assert max(_errors_and_z(cal, rig).values()) <= COVER_SIGMAS


def test_a_bent_solve_that_fits_worse_is_not_trusted(monkeypatch):
    """The bend's term comes from re-solving on the measured bent board; a re-solve that fits the
    views worse than the flat one (it diverged) must not become a standard deviation."""
    import dataclasses

    from stereoloc.calibration import flatness
    from stereoloc.calibration.quality import _board_reason

    real = flatness.solve
    trusted = _shape(STRONG_BOW_MM)
    assert trusted.bent and trusted.shift and not trusted.bent_solve_rejected
    assert trusted.rms_bent_px < trusted.rms_flat_px

    def diverged(*a, points_board=None, **kw):
        sol = real(*a, points_board=points_board, **kw)
        return sol if points_board is None else dataclasses.replace(sol, rms=sol.rms + 5.0)

    monkeypatch.setattr(flatness, "solve", diverged)
    shape = _shape(STRONG_BOW_MM)
    assert shape.bent and shape.bent_solve_rejected and shape.shift == {}
    assert shape.rms_bent_px > shape.rms_flat_px
    text = _board_reason(shape, fx_px=520.0, baseline_m=0.06)
    assert "the board is not flat" in text and "fitted the views worse" in text
    assert "glue the print flat" in text


@functools.lru_cache(maxsize=None)
def _mixed_views(detector_bow_mm: float, others_bow_mm: float = 0.0):
    """A board's views with three corner methods: the detector's corners those of a board bowed
    ``detector_bow_mm`` (same poses) with less noise, subpix and saddle those of one bowed
    ``others_bow_mm``: with a flat one, a corner bias that looks like a bow and that the held-out
    error prefers."""
    from stereoloc.sim.calib import CalibLook, calibration_views
    from stereoloc.sim.rigs import cheap_rig

    rig = cheap_rig()
    flat = calibration_views(rig, BOARD, N_VIEWS, seed=41, images=False,
                             look=CalibLook(bow_mm=others_bow_mm, bow_axis_deg=70.0, distance_m=(0.6, 1.5)))
    bent = calibration_views(rig, BOARD, N_VIEWS, seed=41, images=False,
                             look=CalibLook(bow_mm=detector_bow_mm, bow_axis_deg=70.0, distance_m=(0.6, 1.5)))
    rng = np.random.default_rng(5)
    size = rig.left.image_size
    pairs = []
    for k, (f, b) in enumerate(zip(flat, bent)):
        cs = []
        for cf, cb in ((f.corners_left, b.corners_left), (f.corners_right, b.corners_right)):
            cand = {"detector": cb + rng.normal(0.0, 0.5 * NOISE_PX, cb.shape),
                    "subpix": cf + rng.normal(0.0, NOISE_PX, cf.shape),
                    "saddle": cf + rng.normal(0.0, 2 * NOISE_PX, cf.shape)}
            cs.append(Corners(cand["detector"], f.ids, size, "synthetic", candidates=cand))
        pairs.append(pair_corners(cs[0], cs[1], BOARD, left_name=f"left{k:02d}", right_name=f"right{k:02d}"))
    return rig, tuple(pairs)


@pytest.mark.slow
def test_a_bow_only_one_corner_method_sees_is_its_bias():
    """The held-out error picks the detector's corners; they alone see a bow; the calibration
    takes the next method, whose board is flat, says why, and its focal length is the true one."""
    from stereoloc.calibration import calibrate_stereo

    rig, pairs = _mixed_views(0.8)
    cal = calibrate_stereo(list(pairs), BOARD, distortion="k1k2")
    scores = {k: v for k, v in cal.refinement_scores.items() if np.isfinite(v)}
    assert min(scores, key=scores.get) == "detector"
    assert cal.refinement == "subpix"
    assert cal.board_shape is not None and not cal.board_shape.bent
    assert any("a bias of the detector corners" in w for w in cal.warnings)
    fx = cal.rig.left.K[0, 0]
    assert abs(fx / rig.left.K[0, 0] - 1) < 0.002
    # a refinement the user chose is kept as it is
    given = calibrate_stereo(list(pairs), BOARD, distortion="k1k2", refinement="detector")
    assert given.board_shape.bent and given.refinement == "detector"
    # every method sees the bow: the board is bent, and the held-out choice stands
    _, bowed = _mixed_views(0.8, 0.8)
    cal = calibrate_stereo(list(bowed), BOARD, distortion="k1k2")
    assert cal.refinement == "detector" and cal.board_shape.bent
    assert not any("a bias of" in w for w in cal.warnings)
