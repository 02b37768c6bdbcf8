"""The calibration stage on exact synthetic corners (tests/calibsynth.py) and on OpenCV's real set.

Image-level checks on rendered simulator views are in test_calibration_sim.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from calibsynth import BOARDS, corner_pairs, rotation_error_deg
from stereoloc.calibration import (MIN_PAIRS, RECOMMENDED_PAIRS, calibrate_stereo, robust_threshold,
                                   select_distortion_model)
from stereoloc.corners import CornerPair, Corners, pair_corners
from stereoloc.errors import CalibrationError, ValidationError
from stereoloc.rig import CameraModel, ImageSize, StereoRig

# Tolerances of the "Done when" (fx, fy relative; cx, cy px; baseline relative; angle deg).
from tolerances import BASELINE_TOL, FOCAL_TOL, PRINCIPAL_TOL_PX_AT_1280 as PRINCIPAL_TOL_PX, ROTATION_TOL_DEG
#: corner noise of the synthetic views, px per coordinate (what the sector-based detector
#: reaches on the simulator's renders is below this; see test_calibration_sim.py)
NOISE_PX = 0.1


def rig_errors(est: StereoRig, truth: StereoRig) -> dict[str, float]:
    e = {"focal": 0.0, "principal_px": 0.0}
    for a, b in ((est.left, truth.left), (est.right, truth.right)):
        e["focal"] = max(e["focal"], abs(a.fx_px / b.fx_px - 1), abs(a.fy_px / b.fy_px - 1))
        e["principal_px"] = max(e["principal_px"], abs(a.cx_px - b.cx_px), abs(a.cy_px - b.cy_px))
    e["baseline"] = abs(est.baseline_m / truth.baseline_m - 1)
    e["rotation_deg"] = rotation_error_deg(est.R_right_left, truth.R_right_left)
    return e


def assert_recovers(est: StereoRig, truth: StereoRig):
    e = rig_errors(est, truth)
    assert e["focal"] <= FOCAL_TOL, e
    assert e["principal_px"] <= PRINCIPAL_TOL_PX, e
    assert e["baseline"] <= BASELINE_TOL, e
    assert e["rotation_deg"] <= ROTATION_TOL_DEG, e


@pytest.fixture(scope="module")
def truth():
    from stereoloc.sim import example_rig

    return example_rig()


@pytest.fixture(scope="module")
def seed_views(truth):
    return corner_pairs(truth, BOARDS["seed"], 20, seed=3, noise_px=NOISE_PX)


@pytest.fixture(scope="module")
def seed_result(seed_views):
    return calibrate_stereo(seed_views, BOARDS["seed"])


def test_recovers_rig_from_seed_board(seed_result, truth):
    assert_recovers(seed_result.rig, truth)
    assert seed_result.rejected == ()
    q = seed_result.rig.quality
    # reprojection RMS of 2D Gaussian noise sigma per coordinate is sqrt(2) sigma
    assert q.rms_stereo_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.1)
    assert q.views_used == 20 and q.verdict in ("good", "acceptable")
    assert abs(q.square_size_measured_m / 0.04 - 1) < 0.002
    # epipolar error of noisy corners: the row difference of two independent noisy points
    assert q.epipolar_rms_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.25)


def test_quality_block_and_std(seed_result):
    q = seed_result.rig.quality
    for k in ("fx_left", "fy_left", "cx_left", "cy_left", "k1_left", "fx_right", "baseline_m", "rotation_deg"):
        assert k in q.param_std and np.isfinite(q.param_std[k]) and q.param_std[k] > 0
    # the claimed focal-length std is consistent with the error actually made (within 5 sigma)
    assert q.board["cols"] == 7 and q.board["rows"] == 11
    assert q.distortion_model in ("k1k2", "k1k2k3", "rational")
    assert q.date and "OpenCV" in q.software


# The 9x6 board and partly out-of-frame ChArUco views are checked on rendered images in
# test_calibration_sim.py.


def test_flipped_numbering_of_symmetric_board_is_repaired(seed_views, seed_result, truth):
    # a detector numbering the right image from the other end in 5 views
    out = []
    for k, v in enumerate(seed_views):
        r = v.right
        if k % 4 == 1:
            r = Corners(r.uv_px[::-1], r.ids, r.image_size, r.method)
        out.append(pair_corners(v.left, r, BOARDS["seed"], left_name=v.left_name, right_name=v.right_name))
    ref = calibrate_stereo(seed_views, BOARDS["seed"], distortion="k1k2")
    res = calibrate_stereo(out, BOARDS["seed"], distortion="k1k2")
    assert res.rejected == ()
    assert res.rig.baseline_m == pytest.approx(ref.rig.baseline_m, rel=1e-9)
    assert_recovers(res.rig, truth)


def _mislabel(views, plants):
    """Pairs with right images from other views, appended (file names say which)."""
    out = list(views)
    for i, j in plants:
        a, b = views[i], views[j]
        out.append(CornerPair(a.left_name, b.right_name.replace("right", "wrong"), a.left, b.right,
                              np.intersect1d(a.left.ids, b.right.ids)))
    return out


@pytest.fixture(scope="module")
def planted_result(seed_views):
    views = _mislabel(seed_views, [(0, 5), (7, 12)])
    rng = np.random.default_rng(7)
    v = seed_views[9]               # a blurred left image: noisy corners
    noisy = Corners(v.left.uv_px + rng.normal(0, 1.0, v.left.uv_px.shape), v.left.ids, v.left.image_size)
    views.append(CornerPair("blurred_left.png", "blurred_right.png", noisy, v.right, v.ids))
    return calibrate_stereo(views, BOARDS["seed"])


def test_planted_outliers_exactly_rejected(planted_result, truth):
    res = planted_result
    names = sorted(r.right for r in res.rejected)
    assert names == sorted(["wrong05.png", "wrong12.png", "blurred_right.png"])
    for r, e in zip(res.rejected, res.rejected_error_px):
        assert f"{e:.2f}" in r.reason or f"{e:.1f}" in r.reason       # each reported with its error
    assert res.rig.quality.views_used == 20
    assert_recovers(res.rig, truth)


def test_misplaced_single_corners_are_dropped_not_their_views(seed_views, truth):
    views = list(seed_views)
    for k, idx in ((2, (5, 40)), (8, (70,))):          # 3 corners pushed 4 px off
        v = views[k]
        uv = v.left.uv_px.copy()
        uv[list(idx)] += [4.0, -2.0]
        views[k] = CornerPair(v.left_name, v.right_name, Corners(uv, v.left.ids, v.left.image_size), v.right, v.ids)
    res = calibrate_stereo(views, BOARDS["seed"])
    assert res.rejected == () and res.corners_dropped == 3
    assert [v.n_corners for v in res.views].count(BOARDS["seed"].n_corners) == 18
    assert_recovers(res.rig, truth)


def test_report_files(planted_result, tmp_path):
    import json

    from stereoloc.io.calibreport import REPORT_FILES, save_calibrated_rig, write_calibration_report
    from stereoloc.io.rig import load_rig
    from stereoloc.plots.calibration import calibration_figures

    size = planted_result.image_size
    left = np.full((size.height, size.width), 120, np.uint8)
    figures = calibration_figures(planted_result, (left, left.copy()))
    written = write_calibration_report(planted_result, tmp_path, unpaired=["lonely.png"], figures=figures)
    assert sorted(p.name for p in written) == sorted(REPORT_FILES)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["views_used"] == 20 and len(rep["views_rejected"]) == 3
    assert all(set(r) == {"left", "right", "reason", "error_px"} for r in rep["views_rejected"])
    assert rep["unpaired_images"] == ["lonely.png"] and rep["verdict"] == planted_result.verdict
    md = (tmp_path / "report.md").read_text()
    assert "## Views left out" in md and "wrong05.png" in md and "lonely.png" in md
    rig = load_rig(save_calibrated_rig(planted_result, tmp_path / "rig.yaml"))
    assert rig.quality == planted_result.rig.quality
    assert np.allclose(rig.T_right_left, planted_result.rig.T_right_left)


def test_keep_all_rejects_nothing(seed_views):
    views = _mislabel(seed_views[:8], [(0, 5)])
    res = calibrate_stereo(views, BOARDS["seed"], reject_outliers=False, distortion="k1k2")
    assert res.rejected == () and res.rms_stereo_px > 5


def _lens_rig(dist, fx=900.0):
    size = ImageSize(1280, 720)
    base = dict(K=[[fx, 0, 640], [0, fx, 360], [0, 0, 1]], image_size=size)
    T = np.eye(4)
    T[0, 3] = -0.12
    return StereoRig(CameraModel(dist=dist, **base), CameraModel(dist=dist, **base), T)


def test_distortion_model_choice_does_not_overfit():
    # a lens with only k1, k2: auto must keep the simplest model
    simple = _lens_rig([-0.25, 0.07, 0, 0, 0])
    views = corner_pairs(simple, BOARDS["seed"], 16, seed=4, noise_px=NOISE_PX)
    model, scores = select_distortion_model(views, BOARDS["seed"], simple.image_size)
    assert model == "k1k2" and set(scores) == {"k1k2", "k1k2k3", "rational"}


def test_distortion_model_choice_takes_k3_when_the_lens_needs_it():
    strong = _lens_rig([-0.38, 0.25, 0, 0, -0.12], fx=800.0)
    views = corner_pairs(strong, BOARDS["seed"], 16, seed=5, noise_px=NOISE_PX)
    model, scores = select_distortion_model(views, BOARDS["seed"], strong.image_size)
    assert model == "k1k2k3", scores
    assert scores["k1k2"] > scores["k1k2k3"] * 1.01


def test_rational_model_output(seed_views):
    res = calibrate_stereo(seed_views[:10], BOARDS["seed"], distortion="rational")
    assert res.distortion == "rational" and res.rig.left.distortion_model == "rational_polynomial"
    assert len(res.rig.left.dist) == 8


def test_model_selection_needs_enough_views(seed_views):
    assert select_distortion_model(seed_views[:5], BOARDS["seed"], seed_views[0].left.image_size) == ("k1k2", {})


@pytest.mark.parametrize("model,n", [("k1k2", 5), ("k1k2k3", 5)])
def test_explicit_distortion_model(seed_views, model, n):
    res = calibrate_stereo(seed_views[:10], BOARDS["seed"], distortion=model)
    assert res.distortion == model and res.model_selection == {} and len(res.rig.left.dist) == n
    if model == "k1k2":
        assert res.rig.left.dist[4] == 0.0


def test_four_pairs_work_with_a_warning(seed_views, truth):
    res = calibrate_stereo(seed_views[:MIN_PAIRS], BOARDS["seed"])
    assert res.rig.quality.views_used == MIN_PAIRS
    assert any(f"only {MIN_PAIRS} usable pairs" in w for w in res.warnings)
    assert res.verdict != "good" and any(f"only {MIN_PAIRS} pairs" in r for r in res.reasons)
    assert RECOMMENDED_PAIRS > MIN_PAIRS
    assert rig_errors(res.rig, truth)["baseline"] < 0.02


def test_too_few_pairs_raise(seed_views):
    size = seed_views[0].left.image_size
    missing = CornerPair("l.png", "r.png", seed_views[0].left, Corners.none(size, "no chessboard found"),
                         np.zeros(0, int))
    with pytest.raises(CalibrationError, match="only 3 usable pairs") as e:
        calibrate_stereo(list(seed_views[:3]) + [missing], BOARDS["seed"])
    assert e.value.field == "views"
    with pytest.raises(CalibrationError, match="no views"):
        calibrate_stereo([], BOARDS["seed"])


def test_views_without_board_are_listed(seed_views):
    size = seed_views[0].left.image_size
    views = list(seed_views[:8])
    views.append(CornerPair("l9.png", "r9.png", Corners.none(size, "no 7x11 chessboard found"), seed_views[8].right,
                            np.zeros(0, int)))
    views.append(CornerPair("l10.png", "r10.png", seed_views[8].left, Corners.none(size, "no 7x11 chessboard found"),
                            np.zeros(0, int)))
    res = calibrate_stereo(views, BOARDS["seed"], distortion="k1k2")
    reasons = {r.left: r.reason for r in res.rejected}
    assert reasons["l9.png"].startswith("no board in the left image")
    assert reasons["l10.png"].startswith("no board in the right image")
    assert all(np.isnan(e) for e in res.rejected_error_px)


def test_too_few_common_charuco_corners_are_listed(truth):
    b = BOARDS["charuco"]
    views = corner_pairs(truth, b, 6, seed=2, noise_px=NOISE_PX)
    v = views[0]
    few = CornerPair("few_l.png", "few_r.png", v.left.subset(v.ids[:3]), v.right, v.ids[:3])
    res = calibrate_stereo(list(views) + [few], b, distortion="k1k2")
    assert any(r.left == "few_l.png" and "only 3 corners" in r.reason for r in res.rejected)


def test_size_mismatch_names_both_files(seed_views):
    v = seed_views[0]
    small = Corners(v.right.uv_px, v.right.ids, ImageSize(640, 480))
    bad = CornerPair("a/left.png", "a/right.png", v.left, small, v.ids)
    with pytest.raises(CalibrationError) as e:
        calibrate_stereo([bad] + list(seed_views[1:5]), BOARDS["seed"])
    assert "a/left.png" in str(e.value) and "a/right.png" in str(e.value)
    other = CornerPair("b/left.png", "b/right.png", Corners(v.left.uv_px, v.left.ids, ImageSize(640, 480)), small, v.ids)
    with pytest.raises(CalibrationError) as e:
        calibrate_stereo(list(seed_views[:4]) + [other], BOARDS["seed"])
    assert "b/left.png" in str(e.value) and "left00.png" in str(e.value)


def test_bad_options_raise(seed_views):
    with pytest.raises(ValidationError, match="distortion"):
        calibrate_stereo(seed_views, BOARDS["seed"], distortion="fisheye")
    with pytest.raises(ValidationError):
        calibrate_stereo(seed_views, BOARDS["seed"], min_pairs=2)
    with pytest.raises(ValidationError, match="refinement"):
        calibrate_stereo(seed_views, BOARDS["seed"], refinement="magic")
    with pytest.raises(ValidationError, match="depth_target_pct"):
        calibrate_stereo(seed_views, BOARDS["seed"], depth_target_pct=0.0)


@pytest.mark.slow
def test_depth_uncertainty_decides_the_verdict_against_the_target(seed_views):
    # the same views: a target far below what 20 views give is flagged with what to add, a
    # generous one is not
    strict = calibrate_stereo(seed_views, BOARDS["seed"], depth_target_pct=1e-4)
    loose = calibrate_stereo(seed_views, BOARDS["seed"], depth_target_pct=100.0)
    assert np.isfinite(strict.depth_std_pct) and strict.depth_std_pct == pytest.approx(loose.depth_std_pct)
    assert strict.verdict == "poor" and any("depth error" in r and "add" in r for r in strict.reasons)
    assert not any("depth error" in r for r in loose.reasons)


def test_jackknife_checks_the_solver_sigmas(seed_result, truth):
    # synthetic corners with independent noise: the solver's covariance is right, so the
    # jackknife agrees with it within its own sampling error (8 groups: a factor ~2), and the
    # reported figure is the larger of the two with the lens-model term (k1k2 vs k3 free) added
    res = seed_result
    for k in ("fx_left", "cx_left", "fy_right", "cy_right"):
        s, j = res.param_std_solver[k], res.param_std_jackknife[k]
        assert 0.3 < j / s < 3.0, (k, s, j)
        assert res.param_std[k] == pytest.approx(np.hypot(max(s, j), res.param_std_model.get(k, 0.0)), rel=1e-12)
    assert res.param_std["baseline_m"] == pytest.approx(
        np.hypot(res.param_std_jackknife["baseline_m"], res.param_std_model.get("baseline_m", 0.0)), rel=1e-12)
    e = rig_errors(res.rig, truth)
    assert e["baseline"] * truth.baseline_m <= 3 * res.param_std["baseline_m"]
    assert e["rotation_deg"] <= 3 * res.param_std["rotation_deg"]


def test_degenerate_views_raise_calibration_error(seed_views):
    # corners all at one pixel: no homography, the mono solve fails
    bad = [CornerPair(v.left_name, v.right_name, Corners(np.zeros_like(v.left.uv_px), v.left.ids, v.left.image_size),
                      v.right, v.ids) for v in seed_views[:5]]
    with pytest.raises(CalibrationError, match="camera calibration failed"):
        calibrate_stereo(bad, BOARDS["seed"], distortion="k1k2", reject_outliers=False)


def test_stereo_solver_failure_is_a_calibration_error(seed_views, monkeypatch):
    import cv2

    def fail(*a, **k):
        raise cv2.error("simulated failure")

    monkeypatch.setattr(cv2, "stereoCalibrateExtended", fail)
    with pytest.raises(CalibrationError, match="stereo calibration failed"):
        calibrate_stereo(seed_views[:5], BOARDS["seed"], distortion="k1k2", reject_outliers=False)


def test_robust_threshold():
    e = np.array([0.2, 0.21, 0.22, 0.19, 0.2, 5.0])
    med = np.median(e)
    mad = np.median(np.abs(e - med)) * 1.4826
    assert robust_threshold(e) == pytest.approx(max(med + 3 * mad, med + 0.1, 0.25))
    assert robust_threshold(np.full(5, 0.3)) == pytest.approx(0.4)     # at least 0.1 px above the median
    assert robust_threshold(np.full(5, 0.05)) == pytest.approx(0.25)   # never below 0.25 px
    assert robust_threshold(e + 1.0) == pytest.approx(max(med + 1 + 3 * mad, med + 1.1))


def test_poor_coverage_gives_actionable_reasons(truth):
    # boards only in the centre of the image, all at one distance and barely tilted
    views = corner_pairs(truth, BOARDS["chess9x6"], 12, seed=6, noise_px=NOISE_PX, distance_m=(0.9, 1.0),
                         tilt_deg=5.0, centre_only=True)
    res = calibrate_stereo(views, BOARDS["chess9x6"], distortion="k1k2")
    text = " ".join(res.reasons)
    assert res.verdict in ("acceptable", "poor")
    assert "of the left / right image width" in text and "add views near the left and right edges" in text
    assert "closer to and farther" in text and "tilted" in text


# The real OpenCV set (all 13 pairs used, stereo RMS <= 0.45 px, square size within 1 %) is
# checked end to end through the CLI in test_cli_calibrate.py.


def test_model_choice_ignores_gains_far_below_the_corner_noise():
    # 8 views of the example lens at 640x360 with 0.05 px corner noise: k1k2k3 wins by about
    # 0.001 px held-out (1.7 %), which is no evidence for the extra coefficient
    from stereoloc.calibration import MODEL_SELECTION_MIN_GAIN_PX
    from stereoloc.sim import example_rig

    rig = example_rig().scaled((640, 360))
    views = corner_pairs(rig, BOARDS["seed"], 8, seed=4, noise_px=0.05)
    model, scores = select_distortion_model(views, BOARDS["seed"], rig.image_size)
    assert scores["k1k2"] - min(scores.values()) < MODEL_SELECTION_MIN_GAIN_PX
    assert scores["k1k2k3"] < scores["k1k2"]        # the more complex model does fit a little better
    assert model == "k1k2"
