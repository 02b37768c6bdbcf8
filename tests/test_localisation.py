"""locate_pair on simulator scenes with exact truth: the issue's accuracy targets, box jitter,
the cheap rig, per-trunk status and flags, and the output contract."""
from __future__ import annotations

import math

import numpy as np
import pytest

import simcache
from stereoloc.detection import Detection
from stereoloc.errors import LocalisationError, ValidationError
from stereoloc.localisation import (DEFAULT_METHOD, FIELDS, METHODS, LocateOptions, TrunkFix,
                                    locate_pair)
from stereoloc.rig import Mount

# the "Done when" targets (distance errors in % of the true distance)
EXAMPLE_MEAN_PCT, EXAMPLE_MAX_PCT, EXAMPLE_MEAN_DX_M = 0.5, 1.5, 0.03
JITTER_MEAN_PCT, JITTER_PX = 1.0, 3
JITTER_SIGMA_PX = 2.0           # std of a uniform integer jitter in [-3, 3]: the boxes' declared precision
JITTER_OK_SHARE = 0.95
CHEAP_MEAN_PCT, CHEAP_MAX_PCT = 1.5, 5.0
RANGE_M = (3.0, 9.0)
EXAMPLE_SEEDS = (0, 1, 2, 3)
CHEAP_SEEDS = tuple(range(6))
EXAMPLE_OK_SHARE = 0.9         # the rest are no_depth (a stake in front), never wrong numbers
CHEAP_OK_SHARE = 0.95          # the target (a flag such as ground_ray is fine, no_depth is not)
SIGMA_SEEDS = tuple(range(36))  # example-rig pairs at 640x360 for the uncertainty check (>= 200 trunks)
SIGMA_SIZE = (640, 360)
SIGMA_RMS_RANGE = (0.8, 1.25)
TILT_SEEDS = (0, 1, 2)
AUTO_FACTOR = 1.5

CONTRACT = ("image,det_id,u_px,v_px,score,disparity_px,X_m,Y_m,Z_m,x_m,z_m,distance_m,sigma_x_m,"
            "sigma_z_m,sigma_distance_m,diameter_m,axis_x_m,axis_z_m,status,flags").split(",")


def errors(pairs, method=DEFAULT_METHOD, boxes=None, **kw):
    """Distance errors (%), |dx| (m) and statuses of the trunks in RANGE_M."""
    e, dx, st = [], [], []
    for i, pr in enumerate(pairs):
        bx = pr.labelled_boxes() if boxes is None else boxes[i]
        fixes = locate_pair(pr.rig, pr.left, pr.right, bx, method=method, **kw)
        assert len(fixes) == len(bx)
        for f, t in zip(fixes, pr.labelled_truth()):
            if not RANGE_M[0] <= t.distance_m <= RANGE_M[1]:
                continue
            st.append(f.status)
            if f.ok:
                e.append(100 * abs(f.distance_m - t.distance_m) / t.distance_m)
                dx.append(abs(f.x_m - t.x_m))
    return np.array(e), np.array(dx), st


@pytest.fixture(scope="module")
def example_pairs():
    return [simcache.orchard_pair_full("example", s) for s in EXAMPLE_SEEDS]


@pytest.fixture(scope="module")
def cheap_pairs():
    return [simcache.orchard_pair_full("cheap", s) for s in CHEAP_SEEDS]


def test_contract_fields():
    assert list(FIELDS) == CONTRACT
    assert DEFAULT_METHOD in METHODS and set(METHODS) >= {"naive", "band", "match"}


def test_band_offset_travels_with_the_fix_but_is_not_a_column(example_pairs):
    """``band_offset_m`` (TrunkFix, for the map) is set on the matcher's fixes, NaN on the ground
    ray's and SGBM's, and stays out of the output contract."""
    assert "band_offset_m" not in FIELDS
    pr = example_pairs[0]
    fixes = locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes())
    ok = [f for f in fixes if f.ok and "ground_ray" not in f.flag_set]
    assert ok and all(math.isfinite(f.band_offset_m) and abs(f.band_offset_m) < 0.1 * f.distance_m for f in ok)
    assert all(math.isnan(f.band_offset_m) for f in fixes
               if "ground_ray" in f.flag_set or f.status in ("no_depth", "bad_box"))
    band = locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes(), method="band")
    assert all(math.isnan(f.band_offset_m) for f in band)


def test_example_rig_exact_boxes(example_pairs):
    e, dx, st = errors(example_pairs)
    assert len(st) >= 20 and st.count("ok") >= EXAMPLE_OK_SHARE * len(st)
    assert e.mean() <= EXAMPLE_MEAN_PCT, e
    assert e.max() <= EXAMPLE_MAX_PCT, e
    assert dx.mean() <= EXAMPLE_MEAN_DX_M


def test_example_rig_box_jitter(example_pairs):
    rng = np.random.default_rng(7)
    boxes = []
    for pr in example_pairs:
        bs = []
        for b in pr.labelled_boxes():
            j = rng.integers(-JITTER_PX, JITTER_PX + 1, 4)
            bs.append(Detection(b.xmin + j[0], b.ymin + j[1], b.xmax + j[2], b.ymax + j[3]))
        boxes.append(bs)
    e, _, st = errors(example_pairs, boxes=boxes, options=LocateOptions(box_sigma_px=JITTER_SIGMA_PX))
    assert st.count("ok") >= JITTER_OK_SHARE * len(st)
    assert e.mean() <= JITTER_MEAN_PCT, e


def test_cheap_rig(cheap_pairs):
    e, _, st = errors(cheap_pairs)
    assert len(st) >= 20 and st.count("ok") >= CHEAP_OK_SHARE * len(st)
    assert e.mean() <= CHEAP_MEAN_PCT, e
    z = []                          # and sigma stays honest with the ground-ray rows among them
    for pr in cheap_pairs:
        for f, t in zip(locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes()), pr.labelled_truth()):
            if f.ok and RANGE_M[0] <= t.distance_m <= RANGE_M[1]:
                z.append((f.distance_m - t.distance_m) / f.sigma_distance_m)
    rms = math.sqrt(np.mean(np.square(z)))
    assert SIGMA_RMS_RANGE[0] <= rms <= SIGMA_RMS_RANGE[1], rms
    naive, _, _ = errors(cheap_pairs, method="naive")
    assert naive.mean() > 1.5 * e.mean()          # the seeds' single pixel is clearly worse


def test_cheap_rig_max_error(cheap_pairs):
    e, _, _ = errors(cheap_pairs)
    assert e.max() <= CHEAP_MAX_PCT, e.max()


@pytest.mark.parametrize("method", ["band", "band-roi"])
def test_sgbm_methods_are_sane(example_pairs, method):
    e, _, st = errors(example_pairs[:2], method=method)
    assert st.count("ok") >= 0.9 * len(st)
    assert e.mean() < 1.5


def test_diameter_and_axis(example_pairs):
    pr = example_pairs[0]
    fixes = locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes())
    for f, t in zip(fixes, pr.labelled_truth()):
        if not (f.ok and t.distance_m < 9 and t.visible_fraction > 0.95):
            continue
        assert f.diameter_m == pytest.approx(2 * t.radius_m, abs=0.03)
        assert math.hypot(f.axis_x_m - t.axis_x_m, f.axis_z_m - t.axis_z_m) < 0.1
        # the axis is the contact pushed back by the radius
        assert math.hypot(f.axis_x_m, f.axis_z_m) == pytest.approx(f.distance_m + f.diameter_m / 2, rel=1e-9)
        assert f.distance_m == pytest.approx(math.hypot(f.x_m, f.z_m))


def test_statuses_and_flags():
    pr = simcache.orchard_pair("example", 0)       # small render: statuses do not need accuracy
    W, H = pr.rig.image_size.as_tuple()
    good = pr.labelled_boxes()[0]
    boxes = [good,
             Detection(W + 10, 10, W + 40, 60),                     # outside
             Detection(50, 60, 40, 80),                             # degenerate
             good.replace(xmin=-15.0),                              # clipped at the border
             Detection(5, 5, 12, 20)]                               # sky / canopy: nothing to match
    fixes = locate_pair(pr.rig, pr.left, pr.right, boxes, image_name="left.png")
    assert [f.det_id for f in fixes] == list(range(len(boxes)))
    assert all(f.image == "left.png" for f in fixes)
    assert fixes[0].status == "ok"
    assert fixes[1].status == "bad_box" and math.isnan(fixes[1].u_px) and math.isnan(fixes[1].Z_m)
    assert fixes[2].status == "bad_box"
    assert "truncated" in fixes[3].flag_set and fixes[3].u_px == pytest.approx((0 + good.xmax) / 2)
    # a box on the sky/canopy has no trunk texture to match: no depth (measured: flag "weak")
    assert fixes[4].status == "no_depth"
    assert math.isnan(fixes[4].distance_m) and math.isnan(fixes[4].sigma_distance_m)
    near = locate_pair(pr.rig, pr.left, pr.right, [good], options=LocateOptions(max_distance_m=2.0))
    assert near[0].status in ("out_of_range", "no_depth")
    # without a mount there is no ground frame: camera-frame values only
    bare = locate_pair(pr.rig.replace(mount=None), pr.left, pr.right, [good])
    assert "no_ground" in bare[0].flag_set and math.isfinite(bare[0].Z_m) and math.isnan(bare[0].x_m)
    assert locate_pair(pr.rig, pr.left, pr.right, []) == []


def test_pair_level_errors():
    pr = simcache.orchard_pair("example", 0)
    with pytest.raises(LocalisationError, match="calibrated for"):
        locate_pair(pr.rig, pr.left[:-2], pr.right, [])
    with pytest.raises(ValidationError, match="unknown method"):
        locate_pair(pr.rig, pr.left, pr.right, [], method="magic")
    with pytest.raises(ValidationError, match="'mount', 'auto'"):
        locate_pair(pr.rig, pr.left, pr.right, [], ground="sky")
    with pytest.raises(ValidationError, match="min_distance_m"):
        LocateOptions(min_distance_m=5, max_distance_m=2)
    with pytest.raises(ValidationError, match=r"\(0, 1\]"):
        LocateOptions(central_frac=0)
    with pytest.raises(ValidationError, match="non-negative"):
        LocateOptions(box_sigma_px=-1)


# one bad value per option (today's defaults are valid: LocateOptions() constructs)
BAD_OPTIONS = {
    "min_distance_m": 0.0, "max_distance_m": 1.0, "central_frac": 1.5, "band_frac": 0.0,
    "band_max_px": 0, "max_rows": 0, "max_cols": 0, "gap_px": -1.0, "min_score": 1.5,
    "uniqueness": -0.1, "min_texture": float("nan"), "lr_check": "yes", "lr_check_margin": -1.0,
    "min_valid_frac": 2.0, "min_valid": -1, "box_sigma_px": -1.0, "sigma_d_floor_px": -0.1,
    "sigma_d_scale": 0.0, "sigma_surface_frac": -1.0, "sigma_stat_scale": float("inf"),
    "sigma_sgbm_floor_px": -1.0, "preset": "fast", "ground_step_px": 0, "prior_factor": -1.0,
    "max_sigma_rel": 0.0, "robust_passes": 1.5, "block_passes": -1, "column_check_px": -0.5,
    "column_check_rel": -0.1, "robust_k": 0.0, "robust_min_frac": 1.5, "ground_check": 1, "ground_ray_fallback": "no",
    "ground_sigma_m": -0.01, "ground_check_min": -1, "ground_model_min": 2, "ground_check_chi": -1.0,
}


def test_options_for_a_detector_that_places_box_bottoms_from_depth():
    """The stereo finder's boxes are located without the ground-ray fallback (it would return
    the finder's own depth as an ok row); a learned detector's keep the options as given."""
    from stereoloc.detectors.stereo_finder import StereoTrunkFinder

    opts = LocateOptions(box_sigma_px=0.7)
    finder = opts.for_detector(StereoTrunkFinder)
    assert finder.ground_ray_fallback is False and finder.box_sigma_px == 0.7
    assert opts.for_detector(None) is opts and opts.for_detector(object()) is opts


def test_every_option_is_validated():
    import dataclasses

    assert set(BAD_OPTIONS) == {f.name for f in dataclasses.fields(LocateOptions)}
    for name, bad in BAD_OPTIONS.items():
        with pytest.raises(ValidationError) as e:
            LocateOptions(**{name: bad})
        msg = str(e.value)
        field = "min_distance_m" if name == "max_distance_m" else name
        assert e.value.field == field and field in msg and "\n" not in msg, (name, msg)


def test_mount_override_moves_the_ground_frame():
    pr = simcache.orchard_pair("example", 0)
    b = pr.labelled_boxes()[:2]
    a = locate_pair(pr.rig, pr.left, pr.right, b)
    c = locate_pair(pr.rig, pr.left, pr.right, b, mount=Mount(1.0, 3.0, 0.0))
    assert c[0].ok and c[0].Z_m == pytest.approx(a[0].Z_m, rel=0.03) and a[0].z_m != c[0].z_m


@pytest.mark.slow
def test_uncertainty_is_calibrated():
    """RMS of error / sigma on x, z and distance in [0.8, 1.25] over >= 200 trunks."""
    pairs = [simcache.orchard_pair("example", s, size=SIGMA_SIZE) for s in SIGMA_SEEDS]
    z = []
    for pr in pairs:
        for f, t in zip(locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes()), pr.labelled_truth()):
            if f.ok and RANGE_M[0] <= t.distance_m <= RANGE_M[1]:
                z.append(((f.x_m - t.x_m) / f.sigma_x_m, (f.z_m - t.z_m) / f.sigma_z_m,
                          (f.distance_m - t.distance_m) / f.sigma_distance_m))
    z = np.array(z)
    assert len(z) >= 200
    rms = np.sqrt(np.mean(z ** 2, axis=0))
    assert np.all(rms >= SIGMA_RMS_RANGE[0]) and np.all(rms <= SIGMA_RMS_RANGE[1]), rms


@pytest.mark.slow
def test_ground_auto_with_pitch_and_roll():
    """Pitch 5 deg, roll 2 deg: the fitted ground keeps the errors within 1.5x of the known mount."""
    pairs = [simcache.orchard_pair_full("example", s, pitch_deg=5.0, roll_deg=2.0) for s in TILT_SEEDS]
    known, _, st_k = errors(pairs)
    auto, _, st_a = errors(pairs, ground="auto")
    assert st_a.count("ok") >= 0.9 * len(st_a)
    assert auto.mean() <= AUTO_FACTOR * max(known.mean(), 0.1), (auto.mean(), known.mean())
    pr = pairs[0]
    from stereoloc.ground import ground_for_pair
    from stereoloc.rectification import rectify

    g = ground_for_pair(rectify(pr.rig), pr.left, pr.right, detections=pr.labelled_boxes())
    assert g.pitch_deg == pytest.approx(5.0, abs=0.5) and g.roll_deg == pytest.approx(2.0, abs=0.5)
    assert g.height_m == pytest.approx(1.0, abs=0.03)


SMALL_SEEDS = tuple(range(12))     # example rig at 320x180: 1-2 px of disparity at 8-11 m
SMALL_MAX_PCT = 8.0                # no ok row further off than this (without the check: > 10 %)
SMALL_UNCHECKED_PCT = 10.0


def test_small_images_fail_as_status_not_wrong_numbers():
    """At 320x180 far trunks match with biased sub-pixel peaks; the ground-ray check must turn
    them into no_depth (or give them a sigma past max_sigma_rel); without it some are 6-12 % off."""
    pairs = [simcache.orchard_pair("example", s) for s in SMALL_SEEDS]
    worst = {}
    for check in (True, False):
        e = []
        for pr in pairs:
            fixes = locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes(),
                                options=LocateOptions(ground_check=check))
            e += [100 * abs(f.distance_m - t.distance_m) / t.distance_m
                  for f, t in zip(fixes, pr.labelled_truth()) if f.ok]
        worst[check] = max(e)
        if check:
            assert len(e) >= 40
    assert worst[True] <= SMALL_MAX_PCT, worst
    assert worst[False] > SMALL_UNCHECKED_PCT, worst    # the check is what makes the difference


MOUNT_ERRORS = (Mount(1.05, 0.0, 0.0), Mount(1.0, 1.5, 0.0), Mount(1.0, 0.0, 1.0))
MOUNT_ERROR_LOST_MAX = 3           # stereo-measured trunks (of ~100) the ground-ray check may lose to a wrong mount


@pytest.mark.slow
def test_ground_check_tolerates_a_wrong_mount():
    """A mount 5 cm too high, 1.5 deg pitch or 1 deg roll off shifts, tilts or scales every
    trunk's ground disparity alike: the check fits that per pair and does not reject trunks
    measured by stereo; the rows that fall back on the ground ray (fewer with a wrong mount:
    the shared error is less certain) keep an honest sigma."""
    pairs = [simcache.orchard_pair("example", s, size=SIGMA_SIZE) for s in SIGMA_SEEDS[:12]]

    def n_ok(mount):
        n, z = 0, []
        for pr in pairs:
            for f, t in zip(locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes(), mount=mount),
                            pr.labelled_truth()):
                if f.ok and "ground_ray" in f.flag_set:
                    z.append((f.distance_m - t.distance_m) / f.sigma_distance_m)
                n += f.ok and "ground_ray" not in f.flag_set
        assert not z or math.sqrt(np.mean(np.square(z))) <= SIGMA_RMS_RANGE[1], (mount, z)
        return n
    base = n_ok(None)
    for m in MOUNT_ERRORS:
        assert n_ok(m) >= base - MOUNT_ERROR_LOST_MAX, m


def _ray_check(rect, uc, d_front, d_ground, sigma):
    from stereoloc.ground import ground_from_mount, ground_ray_check

    o = LocateOptions()
    return ground_ray_check(rect, ground_from_mount(Mount(1.0, 0.0, 0.0)), uc, d_front, d_ground, sigma,
                            box_sigma_px=o.box_sigma_px, ground_sigma_m=o.ground_sigma_m,
                            min_trunks=o.ground_check_min, model_min=o.ground_model_min,
                            chi=o.ground_check_chi)


RAY_GOOD = 10                      # trunks on the ground, with a shared mount error
RAY_BIAS_PX = (1.5, 2.5, 4.0, 5.0)  # planted biased boxes (a truncated box: +5 px) among them


def test_ground_ray_check_rejects_exactly_the_planted_outliers():
    """A shared mount error (pitch: a shift, roll: a tilt across the image) and noise on ten
    trunks, plus four boxes 1.5-5 px off: exactly those four are inflated, and every good
    trunk's verdict is the same with or without them (judged against a robust consensus of
    the others, not a fit they can pull)."""
    from stereoloc.rectification import rectify
    from stereoloc.sim import example_rig

    rect = rectify(example_rig())
    rng = np.random.default_rng(3)
    n = RAY_GOOD + len(RAY_BIAS_PX)
    uc = rng.uniform(50, 1230, n)
    dg = rng.uniform(6, 14, n)             # far trunks: the ground ray is precise (2 cm of ground: 0.3 px)
    sigma = np.full(n, 0.04)
    # a mount 0.2 deg pitch and 1 deg roll off (1 m high): the ground disparity error they share
    shared = rect.fB_px_m * np.radians(0.2 + 1.0 * (uc - rect.cx_px) / rect.fx_px)
    df = dg + shared + rng.normal(0, 0.02, n) + dg * rng.normal(0, 0.01, n)   # + 1 cm of ground
    df[RAY_GOOD:] += RAY_BIAS_PX
    together = _ray_check(rect, uc, df, dg, sigma)
    assert [c[1] for c in together] == [False] * RAY_GOOD + [True] * len(RAY_BIAS_PX)
    assert all(s >= 0.8 * b for (s, *_), b in zip(together[RAY_GOOD:], RAY_BIAS_PX))
    good_only = _ray_check(rect, uc[:RAY_GOOD], df[:RAY_GOOD], dg[:RAY_GOOD], sigma[:RAY_GOOD])
    assert [c[:2] for c in together[:RAY_GOOD]] == [c[:2] for c in good_only]


def test_ground_ray_check_needs_a_consensus():
    """Four trunks that agree on nothing (0, 2.5, 5, 7.5 px off the ground ray): no shared error can
    be estimated, so nothing is judged; three that agree judge the fourth."""
    from stereoloc.rectification import rectify
    from stereoloc.sim import example_rig

    rect = rectify(example_rig())
    uc, dg, sigma = [200.0, 500.0, 800.0, 1100.0], np.array([10.0, 15.0, 20.0, 25.0]), [0.04] * 4
    assert not any(c[1] for c in _ray_check(rect, uc, dg + [0.0, 2.5, 5.0, 7.5], dg, sigma))
    assert [c[1] for c in _ray_check(rect, uc, dg + [0.0, 0.01, -0.01, 2.0], dg, sigma)] == [False] * 3 + [True]


def test_ground_ray_fallback_rows(cheap_pairs):
    """The cheap rig's narrow far trunks the stereo match gives up on take the ground ray's depth
    (status ok, flag ground_ray beside the match's failure, finite sigma); switched off, they
    are no_depth again and no row carries the flag."""
    on = [f for pr in cheap_pairs for f in locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes())]
    off = [f for pr in cheap_pairs for f in locate_pair(pr.rig, pr.left, pr.right, pr.labelled_boxes(),
                                                         options=LocateOptions(ground_ray_fallback=False))]
    ray = [k for k, f in enumerate(on) if "ground_ray" in f.flag_set]
    assert ray and all(on[k].ok and math.isfinite(on[k].sigma_distance_m) for k in ray)
    assert all(off[k].status == "no_depth" for k in ray)
    assert not any("ground_ray" in f.flag_set for f in off)
    assert all(a.ok for a, b in zip(on, off) if b.ok)      # the fallback never costs a stereo row
