"""The stereo trunk finder on simulator orchard scenes with exact truth.

Scenes: two default orchards (shared with the localisation tests' cache) and one harder one:
pitched and rolled camera, three times the weeds and stones, a stake beside half the trees.
The found boxes go through the same :func:`locate_pair` as any detector's.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import simcache
from stereoloc.detectors import load_detector
from stereoloc.detectors.stereo_finder import (StereoFinderConfig, StereoTrunkFinder, find_trunks,
                                               texture_map)
from stereoloc.detmetrics import iou_matrix
from stereoloc.errors import DetectorError, ValidationError
from stereoloc.localisation import locate_pair

#: Done-when of issue 6.
MAX_RANGE_M = 9.0            # labelled trunks this close must be found ...
CONTACT_TOL_M = 0.3          # ... with the located contact this close to the true one
MIN_RECALL = 0.90
MIN_PRECISION = 0.90
MAX_MEAN_DISTANCE_ERR = 0.01
#: A found box "is a trunk" (for precision) when its contact is this close to a real trunk's
#: (or its box overlaps a real trunk's box): a far trunk located 0.4 m off is still a trunk.
IS_TRUNK_TOL = (0.3, 0.05)   # metres, share of the distance
IS_TRUNK_IOU = 0.3
#: Bottom rows of found boxes against the projected true contact, px (median).
BOTTOM_MID_TOL_PX = 2.0
#: The ground fit (open3d RANSAC) is not bit-reproducible between the first call in a process and
#: later ones (pitch differs by ~0.01 deg): bottom-midpoints of two runs agree to this, px, box
#: edges to twice it.
RERUN_TOL_PX = 1.5

SCENES = [dict(seed=1), dict(seed=2),
          dict(seed=5, pitch_deg=4.0, roll_deg=2.0, weeds_per_m=4.5, stones_per_m=1.8, stake_fraction=0.5)]


def _scene(kw):
    kw = dict(kw)
    return simcache.orchard_pair_full("example", kw.pop("seed"), **kw)


@pytest.fixture(scope="module")
def results():
    out = []
    for kw in SCENES:
        pair = _scene(kw)
        res = find_trunks(pair.rig, pair.left, pair.right)
        fixes = locate_pair(pair.rig, pair.left, pair.right, [t.box for t in res.trunks])
        out.append((pair, res, fixes))
    return out


def _match(pair, res, fixes):
    truth = pair.truth
    tx = np.array([t.x_m for t in truth])
    tz = np.array([t.z_m for t in truth])
    tb = np.array([t.box.edges() if t.box is not None else (0, 0, 0, 0) for t in truth])
    rows = []
    for t, f in zip(res.trunks, fixes):
        x, z = (f.x_m, f.z_m) if f.status == "ok" else (t.x_m, t.z_m)
        gap = np.hypot(tx - x, tz - z)
        j = int(np.argmin(gap))
        iou = float(iou_matrix([t.box.edges()], tb)[0].max())
        is_trunk = gap[j] <= max(IS_TRUNK_TOL[0], IS_TRUNK_TOL[1] * np.hypot(x, z)) or iou >= IS_TRUNK_IOU
        rows.append(dict(j=j, gap=float(gap[j]), is_trunk=is_trunk, fix=f, found=t))
    return rows


@pytest.mark.slow
def test_finds_the_labelled_trunks_within_9m(results):
    """Found = a box whose LOCATED contact (locate_pair, status ok) is within 0.3 m."""
    found = wanted = 0
    for pair, res, fixes in results:
        rows = _match(pair, res, fixes)
        hit = {r["j"] for r in rows if r["gap"] <= CONTACT_TOL_M and r["fix"].ok}
        for j, t in enumerate(pair.truth):
            if t.labelled and t.distance_m <= MAX_RANGE_M:
                wanted += 1
                found += j in hit
    assert wanted >= 25
    assert found / wanted >= MIN_RECALL, f"found {found} of {wanted}"


@pytest.mark.slow
def test_precision_nothing_that_is_no_trunk(results):
    n = real = 0
    for pair, res, fixes in results:
        rows = _match(pair, res, fixes)
        n += len(rows)
        real += sum(r["is_trunk"] for r in rows)
    assert n > 0 and real / n >= MIN_PRECISION, f"{n - real} of {n} found trunks are no trunk"


@pytest.mark.slow
def test_distance_error_of_the_found_trunks(results):
    errs = []
    for pair, res, fixes in results:
        for r in _match(pair, res, fixes):
            t = pair.truth[r["j"]]
            if r["gap"] <= CONTACT_TOL_M and t.labelled and t.distance_m <= MAX_RANGE_M and r["fix"].ok:
                errs.append(abs(r["fix"].distance_m - t.distance_m) / t.distance_m)
    assert len(errs) >= 20
    assert np.mean(errs) <= MAX_MEAN_DISTANCE_ERR, f"mean {100 * np.mean(errs):.2f} %"


@pytest.mark.slow
def test_boxes_are_in_the_original_image_at_the_contact(results):
    """The bottom row of each box is the true contact's row in the ORIGINAL image (its last
    pixel row: half a pixel above the contact), and a found box matches the label of a fully
    visible trunk: same bottom-midpoint (a fraction of the width) and a large overlap."""
    dv, du_frac, ious = [], [], []
    for pair, res, fixes in results:
        T_cam_G = np.linalg.inv(pair.pose.T_G_cam())
        for r in _match(pair, res, fixes):
            t = pair.truth[r["j"]]
            if r["gap"] > CONTACT_TOL_M:
                continue
            p = T_cam_G[:3, :3] @ np.array([t.x_m, 0.0, t.z_m]) + T_cam_G[:3, 3]
            v_contact = pair.rig.left.project(p[None])[0, 1]
            box = r["found"].box
            dv.append(abs(box.ymax + 0.5 - v_contact))
            if t.labelled and t.visible_fraction > 0.95 and not t.truncated:
                ious.append(iou_matrix([box.edges()], [t.box.edges()])[0, 0])
                du_frac.append(abs(box.bottom_mid_px[0] - t.box.bottom_mid_px[0]) / t.box.width_px)
    assert np.median(dv) <= BOTTOM_MID_TOL_PX
    assert len(ious) >= 10 and np.median(ious) >= 0.6
    assert np.median(du_frac) <= 0.1


@pytest.mark.slow
def test_found_trunks_have_trunk_geometry(results):
    cfg = StereoFinderConfig()
    for pair, res, fixes in results:
        assert res.ground.source == "fit"
        assert abs(res.ground.height_m - pair.pose.height_m) < 0.03
        for t in res.trunks:
            assert cfg.diameter_m[0] <= t.diameter_m <= cfg.diameter_m[1]
            assert cfg.min_distance_m <= t.distance_m <= cfg.max_distance_m
            assert 0 < t.score <= 1 and t.box.class_name == "trunk"
        assert [t.distance_m for t in res.trunks] == sorted(t.distance_m for t in res.trunks)


@pytest.mark.slow
def test_detector_interface_matches_find(results):
    pair, res, _ = results[0]
    det = load_detector("stereo", rig=pair.rig)
    assert isinstance(det, StereoTrunkFinder) and "band_m" in repr(det)
    again = det.detect_pair(pair.left, pair.right)
    assert len(again) == len(res.trunks)
    assert np.allclose([b.bottom_mid_px for b in again], [t.box.bottom_mid_px for t in res.trunks],
                       atol=RERUN_TOL_PX)
    assert np.allclose([b.edges() for b in again], [t.box.edges() for t in res.trunks],
                       atol=2 * RERUN_TOL_PX)
    # the confidence threshold is the finder's score threshold
    assert load_detector("stereo", rig=pair.rig, conf=0.9).config.min_score == 0.9


def test_diagnostics_explain_every_cluster():
    pair = _scene(SCENES[0])
    diag = []
    res = find_trunks(pair.rig, pair.left, pair.right, diagnostics=diag)
    reasons = {d["reason"] for d in diag}
    assert "trunk" in reasons and reasons <= {"trunk", "below_band_top", "low_coverage", "width", "low_score"}
    assert sum(d["reason"] == "trunk" for d in diag) >= len(res.trunks)


def test_blank_pair_finds_nothing_and_falls_back_to_the_mount():
    pair = _scene(SCENES[0])
    grey = np.full_like(pair.left, 120)
    res = find_trunks(pair.rig, grey, grey)
    assert res.trunks == () and res.ground.source == "mount" and res.flags == ("ground_fit_failed",)
    no_mount = dataclasses.replace(pair.rig, mount=None)
    with pytest.raises(DetectorError, match="no mount"):
        find_trunks(no_mount, grey, grey)
    # with ground="mount" the mount is used without fitting
    res = find_trunks(pair.rig, grey, grey, StereoFinderConfig(ground="mount", min_texture_grey_px=0))
    assert res.ground.source == "mount"


def test_finder_errors():
    pair = _scene(SCENES[0])
    with pytest.raises(DetectorError, match="needs the calibrated rig"):
        load_detector("stereo")
    with pytest.raises(DetectorError, match="needs the calibrated rig"):
        StereoTrunkFinder(None)
    with pytest.raises(DetectorError, match="right image"):
        StereoTrunkFinder(pair.rig).detect_pair(pair.left, None)
    with pytest.raises(DetectorError, match=".onnx"):
        load_detector("model.pt")
    with pytest.raises(ValidationError, match="rig is calibrated for"):
        StereoTrunkFinder(pair.rig).detect_pair(pair.left[:100], pair.right[:100])


@pytest.mark.parametrize("field,value", [
    ("band_m", (0.6, 0.2)), ("diameter_m", (0.0, 0.3)), ("max_distance_m", 1.0),
    ("min_coverage", 1.5), ("column_fill", -0.1), ("min_score", 2.0), ("slice_m", 1.0),
    ("min_texture_grey_px", -1.0), ("disparity_bin_px", 0.0), ("ground", "plane"), ("step_px", 0)])
def test_config_validation(field, value):
    with pytest.raises(ValidationError) as e:
        StereoFinderConfig(**{field: value})
    assert e.value.field == field


def test_ground_words_are_locates():
    """locate's words: "auto" (fit, mount as fallback) and "mount"; "fit" is the old alias."""
    assert StereoFinderConfig().ground == "auto"
    assert StereoFinderConfig(ground="fit").ground == "auto"
    assert StereoFinderConfig(ground="mount").ground == "mount"


def test_texture_map():
    flat = np.full((40, 40), 90, np.uint8)
    assert texture_map(flat, 7).max() == 0.0
    ramp = np.tile(np.arange(40, dtype=np.uint8) * 3, (40, 1))     # 3 grey levels per pixel
    assert texture_map(ramp, 7)[20, 20] == pytest.approx(3.0)
    # the finder ignores textureless pixels: a vertical ramp has no horizontal texture
    assert texture_map(ramp.T.copy(), 7)[20, 20] == pytest.approx(0.0)


# -- unseen randomised scenes (issue 13) ----------------------------------------------------------
#: Seeds never used while tuning the finder (tuning: 100-113; benchmarks/bench_spread.py: 200-205).
UNSEEN_SEEDS = (300, 301, 302, 303)


def _random_pose(seed):
    from stereoloc.sim import CameraPose

    rng = np.random.default_rng(seed + 999)
    return CameraPose(height_m=float(rng.uniform(0.6, 1.3)), pitch_deg=float(rng.uniform(-2, 8)),
                      roll_deg=float(rng.uniform(-3, 3)), yaw_deg=float(rng.uniform(-6, 6)),
                      offset_m=float(rng.uniform(-0.4, 0.4)))


@pytest.fixture(scope="module")
def unseen_results():
    from stereoloc.sim import OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.look import look_from_name

    out = []
    for seed in UNSEEN_SEEDS:
        look = look_from_name("random", seed)
        scene = orchard_scene(look.orchard_params(OrchardParams()), seed=seed, look=look)
        pair = render_pair(simcache.rig("example"), scene, _random_pose(seed), seed=seed, look=look)
        res = find_trunks(pair.rig, pair.left, pair.right)
        out.append((pair, res, locate_pair(pair.rig, pair.left, pair.right, [t.box for t in res.trunks])))
    return out


@pytest.mark.slow
def test_finder_on_unseen_random_looks(unseen_results):
    """The issue's definitions, strictly: found = an ``ok`` row within 0.3 m of a labelled
    trunk's front contact (within 9 m); real = a row within 0.3 m of some trunk (a row that is
    not ``ok`` is placed at the finder's own estimate)."""
    wanted = found = rows = real = 0
    errs = []
    for pair, res, fixes in unseen_results:
        tx = np.array([t.x_m for t in pair.truth])
        tz = np.array([t.z_m for t in pair.truth])
        hit = set()
        for t, f in zip(res.trunks, fixes):
            x, z = (f.x_m, f.z_m) if f.ok else (t.x_m, t.z_m)
            gap = np.hypot(tx - x, tz - z)
            j = int(np.argmin(gap))
            rows += 1
            if gap[j] <= CONTACT_TOL_M:
                real += 1
                tt = pair.truth[j]
                if f.ok and tt.labelled and tt.distance_m <= MAX_RANGE_M and j not in hit:
                    hit.add(j)
                    errs.append(abs(f.distance_m - tt.distance_m) / tt.distance_m)
        want = [j for j, t in enumerate(pair.truth) if t.labelled and t.distance_m <= MAX_RANGE_M]
        wanted += len(want)
        found += len(hit & set(want))
    assert wanted >= 25
    assert found / wanted >= MIN_RECALL, f"found {found} of {wanted}"
    assert real / rows >= MIN_PRECISION, f"{rows - real} of {rows} rows are no trunk"
    assert np.mean(errs) <= MAX_MEAN_DISTANCE_ERR, f"mean {100 * np.mean(errs):.2f} %"
