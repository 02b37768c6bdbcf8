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

pytestmark = pytest.mark.slow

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
    look = random_look(np.random.default_rng(LOOK_SEED), distance_m=DISTANCE_M)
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
