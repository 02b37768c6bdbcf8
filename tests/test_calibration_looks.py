"""Calibration on renders of a random look (sim.calib.random_look): the corner refinement chosen
on the user's own views, and standard deviations that cover the true error.

The cheap 640x480 rig with a 9x6 board of 30 mm squares at 0.6-1.5 m is the case where the
sector-based detector's own sub-pixel corners are biased (fx 0.4-0.7 % off on 20 views of
random looks; see docs/calibration.md). Small scale for the suite: 12 views, one look seed that
is not among the tuning seeds (1-4); the spread over seeds is in benchmarks/bench_calibration.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.board import Board
from stereoloc.calibration import calibrate_stereo
from stereoloc.corners import REFINEMENTS, detect_corners_many, pair_corners

LOOK_SEED = 31
N_VIEWS = 12
DISTANCE_M = (0.6, 1.5)
#: a reported sigma must cover the true error: |error| <= COVER_SIGMAS * sigma
COVER_SIGMAS = 3.0
#: and stay below this fraction of the value it describes (no inflating to get coverage)
MAX_SIGMA_FRACTION = 0.01


@pytest.fixture(scope="session")
def cheap_look_set():
    from stereoloc.sim.calib import calibration_views, random_look
    from stereoloc.sim.rigs import cheap_rig

    rig = cheap_rig()
    board = Board("chessboard", 9, 6, 0.03)
    # a flat board: this look is the one the test was written on (random_look bows half the looks
    # since; a bowed board is tested in test_calibration_flatness.py)
    look = random_look(np.random.default_rng(LOOK_SEED), distance_m=DISTANCE_M, max_bow_mm=0.0)
    views = calibration_views(rig, board, N_VIEWS, seed=LOOK_SEED, look=look, supersample=1)
    L = detect_corners_many([v.left for v in views], board, progress=False)
    R = detect_corners_many([v.right for v in views], board, progress=False)
    pairs = [pair_corners(a, b, board, left_name=f"left{k:02d}", right_name=f"right{k:02d}")
             for k, (a, b) in enumerate(zip(L, R))]
    return rig, board, views, pairs


@pytest.fixture(scope="session")
def cheap_look_result(cheap_look_set):
    _, board, _, pairs = cheap_look_set
    return calibrate_stereo(pairs, board)


def _true_rms(views, pairs, method):
    e = []
    for v, p in zip(views, pairs):
        if len(p.ids) == 0:
            continue
        q = p.refined(method)
        e += [q.uv_left_px - v.corners_left[p.ids], q.uv_right_px - v.corners_right[p.ids]]
    return float(np.sqrt(np.mean(np.concatenate(e) ** 2)))


@pytest.mark.slow
def test_the_held_out_choice_is_the_most_accurate_refinement(cheap_look_set, cheap_look_result):
    _, _, views, pairs = cheap_look_set
    assert sum(1 for p in pairs if len(p.ids)) >= 8
    true_rms = {m: _true_rms(views, pairs, m) for m in REFINEMENTS}
    assert set(cheap_look_result.refinement_scores) == set(REFINEMENTS)
    assert cheap_look_result.refinement == min(true_rms, key=true_rms.get), (true_rms, cheap_look_result.refinement_scores)


def _truth_and_estimates(rig, est):
    truth, value = {}, {}
    for side in ("left", "right"):
        a, b = getattr(est, side), getattr(rig, side)
        for k in ("fx", "fy", "cx", "cy"):
            truth[f"{k}_{side}"] = getattr(b, k)
            value[f"{k}_{side}"] = getattr(a, k)
    truth["baseline_m"], value["baseline_m"] = rig.baseline_m, est.baseline_m
    return truth, value


@pytest.mark.slow
def test_reported_sigmas_cover_the_true_error(cheap_look_set, cheap_look_result):
    from stereoloc.frames import rotation_angle_deg

    rig = cheap_look_set[0]
    res = cheap_look_result
    truth, value = _truth_and_estimates(rig, res.rig)
    std = res.param_std
    for k in truth:
        assert abs(value[k] - truth[k]) <= COVER_SIGMAS * std[k], (k, value[k] - truth[k], std[k])
        assert std[k] <= MAX_SIGMA_FRACTION * abs(value[k]), (k, std[k], value[k])
    rot_err = rotation_angle_deg(res.rig.R_right_left @ rig.R_right_left.T)
    assert rot_err <= COVER_SIGMAS * std["rotation_deg"], (rot_err, std["rotation_deg"])
    # the report's figures are the honest ones
    assert res.rig.quality.param_std == std and np.isfinite(res.depth_std_pct)


# -- the looks themselves (fast: a small rig, 2 views) ------------------------------------------
@pytest.fixture(scope="module")
def small_rig():
    from stereoloc.sim.rigs import cheap_rig

    return cheap_rig().scaled((320, 240))


def test_default_look_renders_exactly_the_original_views(small_rig):
    from stereoloc.sim.calib import CalibLook, calibration_views

    board = Board("chessboard", 9, 6, 0.03)
    a = calibration_views(small_rig, board, 2, seed=5, supersample=1)
    b = calibration_views(small_rig, board, 2, seed=5, supersample=1, look=CalibLook())
    for x, y in zip(a, b):
        assert np.array_equal(x.T_left_board, y.T_left_board)
        assert np.array_equal(x.left, y.left) and np.array_equal(x.right, y.right)


def test_a_look_changes_print_contrast_and_keeps_the_poses(small_rig):
    from stereoloc.sim.calib import CalibLook, calibration_views

    board = Board("chessboard", 9, 6, 0.03)
    plain = calibration_views(small_rig, board, 2, seed=5, supersample=1, noise=False)
    grey = calibration_views(small_rig, board, 2, seed=5, supersample=1, noise=False,
                             look=CalibLook(white=0.6, black=0.25, defocus_px=1.0, jpeg_quality=75))

    def contrast(v):
        uv = v.corners_left
        (u0, v0), (u1, v1) = np.nanmin(uv, axis=0).astype(int), np.nanmax(uv, axis=0).astype(int)
        patch = v.left[v0:v1, u0:u1].astype(float).mean(axis=2)
        return np.percentile(patch, 95) - np.percentile(patch, 5)

    for p, g in zip(plain, grey):
        assert np.array_equal(p.T_left_board, g.T_left_board)
        assert contrast(g) < 0.7 * contrast(p)


def test_distance_range_and_random_lens(small_rig):
    from stereoloc.calibration.solve import _radial_monotonic
    from stereoloc.sim.calib import CalibLook, calibration_views, random_lens_rig

    board = Board("chessboard", 9, 6, 0.03)
    views = calibration_views(small_rig, board, 6, seed=7, images=False, look=CalibLook(distance_m=(0.6, 1.5)))
    centre = board.object_points().mean(axis=0)
    z = [(v.T_left_board[:3, :3] @ centre + v.T_left_board[:3, 3])[2] for v in views]
    assert 0.5 <= min(z) and max(z) <= 1.6
    rng = np.random.default_rng(3)
    for _ in range(5):
        lens = random_lens_rig(small_rig, rng, strength=1.2)
        assert np.array_equal(lens.left.K, small_rig.left.K) and np.array_equal(lens.T_right_left, small_rig.T_right_left)
        for cam in (lens.left, lens.right):
            assert -0.55 <= cam.dist[0] <= -0.05
            corners = np.array([[0.0, 0.0], [cam.image_size.width - 1.0, cam.image_size.height - 1.0]])
            assert _radial_monotonic(cam.K, cam.dist, cam.image_size, corners)
