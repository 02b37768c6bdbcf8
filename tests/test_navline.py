"""stereoloc.navline: row lines, centre line, heading/offset, deviation angle.

Also the modules navline is built of, through its re-exports (stereoloc.lines: Line2D and the
fits; stereoloc.rowsplit: the row split; the ground helpers of stereoloc.ground and
frames.T2_alley_G); test_compatibility_names_are_the_moved_objects pins those names.

Pure geometry first (points generated from known lines, exact expected values, planted
outliers, rigid-motion properties, degenerate input), then simulator scenes located with
stereoloc.localisation (the issue's "Done when")."""
from __future__ import annotations

import functools
import itertools
import json
import math

import numpy as np
import pytest

from stereoloc import navline as nl
from stereoloc import rowsplit
from stereoloc.errors import ValidationError
from stereoloc.frames import T_alley_G, invert_T, transform_points
from stereoloc.io.jsonio import dumps
from tolerances import HEADING_TOL_DEG, OFFSET_TOL_M

#: The seed's worst row-line deviation.
SEED_MAX_DEVIATION_DEG = 1.64
#: Noise-free geometry must come out to rounding.
EXACT = 1e-9
SPACING_M = 3.0


# -- helpers ---------------------------------------------------------------------------------
def alley_to_ground(pts_A_xz, yaw_deg, offset_m, forward_m=0.0):
    """(x, z) points on the ground of the alley frame A -> the camera's ground frame G,
    through stereoloc.frames (3D), independently of navline's 2D helpers."""
    P = np.zeros((len(pts_A_xz), 3))
    P[:, 0], P[:, 2] = pts_A_xz[:, 0], pts_A_xz[:, 1]
    G = transform_points(invert_T(T_alley_G(yaw_deg, offset_m, forward_m)), P)
    return G[:, [0, 2]]


def orchard_rows(*, yaw_deg=0.0, offset_m=0.0, spacing=SPACING_M, z=None, noise_m=0.0, seed=0,
                 forward_m=0.0):
    """Trunks of the two rows around the camera, in G: returns (points (N, 2), row (N,) 0/1)."""
    rng = np.random.default_rng(seed)
    z = np.arange(1.5, 16.0, 1.6) if z is None else np.asarray(z, float)
    zr = z + 0.7
    pA = np.concatenate([np.stack([np.full_like(z, -spacing / 2), z + forward_m], 1),
                         np.stack([np.full_like(zr, spacing / 2), zr + forward_m], 1)])
    pG = alley_to_ground(pA, yaw_deg, offset_m, forward_m)
    pG = pG + rng.normal(0.0, noise_m, pG.shape) if noise_m else pG
    return pG, np.r_[np.zeros(len(z), int), np.ones(len(zr), int)]


F_PX, CX, CY, H_M = 800.0, 639.5, 359.5, 1.0


def pinhole_uv(pG):
    """Ground points (N, 2) in G -> pixels of a level pinhole camera 1 m above the ground."""
    return np.stack([CX + F_PX * pG[:, 0] / pG[:, 1], CY + F_PX * H_M / pG[:, 1]], 1)


def R2(angle_deg):
    a = math.radians(angle_deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def assert_finite_json(nav):
    text = dumps(nav.to_dict())
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-finite {c} in JSON"))
    for line in (nav.centre, nav.left.line, nav.right.line):
        if line is not None:
            assert np.all(np.isfinite(line.point)) and np.all(np.isfinite(line.direction))


# -- signs and exact geometry ------------------------------------------------------------------
def test_signs_follow_the_alley_frame_exactly():
    """yaw_deg=+5, offset_m=+0.2 in T_alley_G -> heading +5, offset +0.2 (issue 8)."""
    p, _ = orchard_rows(yaw_deg=5.0, offset_m=0.2)
    nav = nl.navline_ground(p)
    assert nav.status == "ok"
    assert nav.heading_deg == pytest.approx(5.0, abs=EXACT)
    assert nav.offset_m == pytest.approx(0.2, abs=EXACT)
    assert nav.spacing_m == pytest.approx(SPACING_M, abs=EXACT)
    # turned right, the rows run off to the left in G
    assert nav.centre.angle_deg == pytest.approx(-5.0, abs=EXACT)
    assert nav.left.line.signed_distance([[0, 0]])[0] > 0 > nav.right.line.signed_distance([[0, 0]])[0]
    assert_finite_json(nav)


@pytest.mark.parametrize("yaw_deg,offset_m", list(itertools.product((-10.0, -4.0, 0.0, 7.0, 10.0),
                                                                     (-0.3, 0.0, 0.25))))
def test_heading_offset_with_noise(yaw_deg, offset_m):
    p, rows = orchard_rows(yaw_deg=yaw_deg, offset_m=offset_m, noise_m=0.02, seed=abs(int(yaw_deg * 7 + offset_m * 100)))
    for kw in ({}, {"parallel": True}, {"ransac_m": 0.2}, {"row_spacing_m": SPACING_M}):
        nav = nl.navline_ground(p, **kw)
        assert nav.status == "ok", kw
        np.testing.assert_array_equal(nav.labels, rows)
        assert abs(nav.heading_deg - yaw_deg) < HEADING_TOL_DEG, kw
        assert abs(nav.offset_m - offset_m) < OFFSET_TOL_M, kw
        assert abs(nav.spacing_m - SPACING_M) < 0.1, kw


def test_reference_classifier_is_the_seeds_rule():
    x = np.array([-1.6, -1.4, 1.5, -1.5, 1.4, 1.6])
    np.testing.assert_array_equal(nl.classify_reference(x, -1.6, 1.0), [0, 0, 1, 0, 1, 1])
    # the reference may sit in the right row: L1 is then the right row
    np.testing.assert_array_equal(nl.classify_reference(x, 1.5, 1.0), [0, 0, 1, 0, 1, 1])
    # |x_r - x_i| <= x_th is inclusive
    np.testing.assert_array_equal(nl.classify_reference(np.array([0.0, 1.0, 2.0]), 0.0, 1.0), [0, 0, 1])
    # nothing beyond the threshold: one group
    np.testing.assert_array_equal(nl.classify_reference(x, 0.0, 10.0), np.zeros(6, int))
    p, rows = orchard_rows(yaw_deg=-6.0, offset_m=0.1, noise_m=0.03)
    nav = nl.navline_ground(p, classify="reference")
    np.testing.assert_array_equal(nav.labels, rows)
    assert abs(nav.heading_deg + 6.0) < HEADING_TOL_DEG


def test_kmeans_split_is_the_optimal_two_split():
    """Exact 1D 2-means against brute force over all splits of the sorted values."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.concatenate([rng.normal(-1, 0.6, rng.integers(1, 8)), rng.normal(1, 0.6, rng.integers(1, 8))])
        lab = nl.classify_kmeans(x)
        s = np.sort(x)
        best = min(((s[:k] - s[:k].mean()) ** 2).sum() + ((s[k:] - s[k:].mean()) ** 2).sum()
                   for k in range(1, len(s)))
        got = sum(((x[lab == g] - x[lab == g].mean()) ** 2).sum() for g in (0, 1))
        assert got == pytest.approx(best, rel=1e-9, abs=1e-12)
        assert x[lab == 0].max() < x[lab == 1].min()
    np.testing.assert_array_equal(nl.classify_kmeans([2.0, 2.0, 2.0]), [0, 0, 0])
    # the vectorised form used by the direction search agrees, row by row
    X = rng.normal(size=(30, 9))
    X[4] = 1.5
    np.testing.assert_allclose(rowsplit._best_split_sse_many(X), [rowsplit._best_split(x)[0] for x in X], atol=1e-12)


def test_total_least_squares_against_an_optimiser():
    from scipy.optimize import minimize

    rng = np.random.default_rng(5)
    p = np.stack([rng.uniform(0, 10, 30), rng.uniform(0, 10, 30) * 0.3], 1) @ R2(37).T
    p += rng.normal(0, 0.2, p.shape)
    line = nl.fit_line(p)

    def cost(x):
        n = np.array([math.cos(x[0]), math.sin(x[0])])
        return float(np.sum((p @ n - x[1]) ** 2))

    n0 = line.normal
    ref = minimize(cost, [math.atan2(n0[1], n0[0]) + 0.05, float(n0 @ line.p) + 0.1], method="Nelder-Mead",
                   options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 5000})
    assert cost([math.atan2(n0[1], n0[0]), float(n0 @ line.p)]) <= ref.fun + 1e-9


def test_vertical_image_row_is_well_posed():
    """A row vertical in the image: the seed's y = m x + b has no finite slope; TLS is exact."""
    uv = np.stack([np.full(6, 400.0), np.linspace(300, 700, 6)], 1)
    line = nl.fit_line(uv, frame="image")
    assert line.direction == pytest.approx((0.0, -1.0), abs=EXACT)
    assert line.u_of_v() == pytest.approx((0.0, 400.0), abs=1e-6)
    assert line.v_of_u() is None
    d = line.to_dict()
    assert d["v_of_u"] is None and d["u_of_v"]["intercept_px"] == pytest.approx(400.0)
    # a horizontal line has no u(v) form; the seed's form works
    h = nl.Line2D((0.0, 10.0), (1.0, 0.0), "image")
    assert h.u_of_v() is None and h.v_of_u() == pytest.approx((0.0, 10.0))
    assert np.all(np.isnan(h.u_at_v([1.0])))


def test_bisector_solves_the_seeds_eq14():
    rng = np.random.default_rng(11)
    for _ in range(50):
        m1, m2 = rng.uniform(-3, 3, 2)
        if abs(m1 + m2) < 1e-3:
            continue
        a = nl.Line2D((100.0, 200.0), (1.0, m1), "image")
        b = nl.Line2D((500.0, 260.0), (1.0, m2), "image")
        c = nl.bisector(a, b)
        vu = c.v_of_u()
        roots = nl.bisector_slope_seed(m1, m2)
        if vu is None:
            assert any(math.isinf(r) or abs(r) > 1e6 for r in roots)
            continue
        m = vu[0]
        assert min(abs(m - r) for r in roots) < 1e-7 * max(1.0, abs(m))
        # eq. 14 itself: equal tangent angles to both rows
        assert (m - m1) / (1 + m * m1) == pytest.approx((m2 - m) / (1 + m * m2), rel=1e-6, abs=1e-9)
        # the bisector passes through the rows' intersection
        A = np.stack([a.normal, b.normal])
        x = np.linalg.solve(A, [a.normal @ a.p, b.normal @ b.p])
        assert abs(c.signed_distance([x])[0]) < 1e-6


def test_bisector_of_mirror_rows_is_vertical_without_division():
    """m1 = -m2: the seed's eq. 14 gives an infinite slope; the direction-vector bisector is
    simply vertical."""
    a = nl.Line2D((640.0, 360.0), (1.0, -0.5), "image")
    b = nl.Line2D((640.0, 360.0), (1.0, 0.5), "image")
    c = nl.bisector(a, b, anchor=(600.0, 700.0))
    assert c.direction == pytest.approx((0.0, -1.0), abs=EXACT)
    assert c.point == pytest.approx((640.0, 700.0), abs=1e-9)
    assert math.isinf(nl.bisector_slope_seed(-0.5, 0.5)[1])
    assert nl.bisector_slope_seed(0.0, 0.0) == (0.0, math.inf)
    assert all(math.isnan(r) for r in nl.bisector_slope_seed(1.0, -1.0)) is False


def test_bisector_is_equidistant_and_midline_for_parallel_rows():
    a = nl.Line2D((-1.5, 0.0), (0.1, 1.0))
    b = nl.Line2D((1.7, 0.0), (-0.05, 1.0))
    c = nl.bisector(a, b)
    pts = c.at(np.linspace(-20, 20, 9))
    np.testing.assert_allclose(a.signed_distance(pts), -b.signed_distance(pts), atol=1e-9)
    assert np.all(a.signed_distance(pts[:5]) > 0)          # between the rows near the camera
    pa = nl.Line2D((-1.5, 0.0), (0.0, 1.0))
    pb = nl.Line2D((1.5, 5.0), (0.0, -1.0))                # opposite sense: canonicalised
    mid = nl.bisector(pa, pb)
    assert mid.point == pytest.approx((0.0, 2.5)) and mid.direction == pytest.approx((0.0, 1.0))


def test_deviation_angle():
    a = nl.Line2D((0.0, 0.0), (0.0, 1.0))
    assert nl.deviation_deg(a, a) == 0.0
    assert nl.deviation_deg(a, nl.Line2D((5.0, 1.0), (1.0, 0.0))) == pytest.approx(90.0)
    b = nl.Line2D((0.0, 0.0), (math.sin(math.radians(179)), math.cos(math.radians(179))))
    assert nl.deviation_deg(a, b) == pytest.approx(1.0)
    c = nl.Line2D((3.0, 0.0), (math.sin(math.radians(3.3)), math.cos(math.radians(3.3))))
    assert nl.deviation_deg(a, c) == pytest.approx(3.3) == nl.deviation_deg(c, a)
    assert nl.SEED_CRITERION_DEG == 4.0


# -- outliers ----------------------------------------------------------------------------------
def test_ransac_rejects_a_weed_and_a_next_row_trunk():
    p, rows = orchard_rows(yaw_deg=6.0, offset_m=-0.2, noise_m=0.03, seed=2)
    weed = alley_to_ground(np.array([[0.1, 5.0]]), 6.0, -0.2)           # between the rows
    next_row = alley_to_ground(np.array([[-4.5, 9.0]]), 6.0, -0.2)      # a trunk of the next row
    q = np.concatenate([p, weed, next_row])
    planted = [len(p), len(p) + 1]
    nav = nl.navline_ground(q, ransac_m=0.25)
    assert nav.status == "ok"
    assert list(np.flatnonzero(nav.labels < 0)) == planted
    np.testing.assert_array_equal(nav.labels[:len(p)], rows)
    assert abs(nav.heading_deg - 6.0) < HEADING_TOL_DEG and abs(nav.offset_m + 0.2) < OFFSET_TOL_M
    out = nav.to_dict()
    assert sorted(out["left"]["outliers"] + out["right"]["outliers"]) == planted
    # without RANSAC the planted points pull the lines: the check above is not vacuous
    plain = nl.navline_ground(q)
    assert abs(plain.offset_m + 0.2) > OFFSET_TOL_M or abs(plain.heading_deg - 6.0) > HEADING_TOL_DEG


def test_ransac_in_the_image_rejects_a_weed_box():
    p, rows = orchard_rows(yaw_deg=-3.0, offset_m=0.15, z=np.arange(3.0, 14.0, 1.5))
    uv = pinhole_uv(p)
    weed = pinhole_uv(alley_to_ground(np.array([[0.0, 4.0]]), -3.0, 0.15))
    nav = nl.navline_image(np.concatenate([uv, weed]), ransac_px=3.0)
    assert nav.status == "ok"
    assert list(np.flatnonzero(nav.labels < 0)) == [len(uv)]
    np.testing.assert_array_equal(nav.labels[:len(uv)], rows)


def test_ransac_line_exact_inliers_and_random_trials():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 10, 40)
    p = np.stack([x, 0.5 * x + 1], 1) + rng.normal(0, 0.01, (40, 2))
    bad = [3, 17, 31]
    p[bad, 1] += [2.0, -3.0, 1.5]
    line, inl = nl.fit_line_ransac(p, 0.1, max_trials=100, rng=1)   # 780 pairs > 100: sampled
    assert list(np.flatnonzero(~inl)) == bad
    assert nl.deviation_deg(line, nl.Line2D((0, 1), (1, 0.5))) < 0.2
    line2, _ = nl.fit_line_ransac(p, 0.1)                            # all pairs
    assert nl.deviation_deg(line, line2) < 0.05
    assert nl.fit_line_ransac(p[:1], 0.1)[0] is None
    assert nl.fit_line_ransac(np.zeros((4, 2)), 0.1)[0] is None


# -- constraints -------------------------------------------------------------------------------
def test_parallel_lines_with_known_spacing_against_an_optimiser():
    from scipy.optimize import minimize

    rng = np.random.default_rng(8)
    p, rows = orchard_rows(yaw_deg=4.0, offset_m=0.1, spacing=2.8, noise_m=0.05, seed=8)
    a, b = p[rows == 0], p[rows == 1]
    la, lb = nl.fit_parallel_lines(a, b, spacing=3.0)
    assert la.direction == pytest.approx(lb.direction, abs=EXACT)
    assert lb.signed_distance([la.point])[0] == pytest.approx(-3.0, abs=1e-9)

    def cost(x):
        d = np.array([math.sin(x[0]), math.cos(x[0])])
        n = np.array([d[1], -d[0]])
        return float(np.sum((a @ n - x[1]) ** 2) + np.sum((b @ n - x[1] - 3.0) ** 2))

    th = math.atan2(la.direction[0], la.direction[1])
    mine = cost([th, float(la.normal @ la.p)])
    ref = minimize(cost, [th + 0.02, float(la.normal @ la.p) + 0.05], method="Nelder-Mead",
                   options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 4000})
    assert mine <= ref.fun + 1e-9
    # free parallel fit: direction from the pooled centred scatter
    fa, fb = nl.fit_parallel_lines(a, b)
    assert nl.deviation_deg(fa, fb) == 0.0

    def free_cost(x):
        d = np.array([math.sin(x[0]), math.cos(x[0])])
        n = np.array([d[1], -d[0]])
        return float(np.sum((a @ n - x[1]) ** 2) + np.sum((b @ n - x[2]) ** 2))

    th = math.atan2(fa.direction[0], fa.direction[1])
    mine = free_cost([th, float(fa.normal @ fa.p), float(fb.normal @ fb.p)])
    ref = minimize(free_cost, [th + 0.02, float(fa.normal @ fa.p) + 0.05,
                               float(fb.normal @ fb.p) - 0.05], method="Nelder-Mead",
                   options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 8000})
    assert mine <= ref.fun + 1e-9
    # the camera is turned 4 deg: this seed's fit says 3.847 deg (0.153 off); 20 points with
    # 5 cm noise along 14 m give a direction sd of about 0.14 deg, and seeds 20-39 stayed
    # within 0.24 deg
    assert nl.heading_offset(nl.bisector(fa, fb))[0] == pytest.approx(4.0, abs=0.3)
    assert nl.fit_parallel_lines(a[:1], b[:1]) is None


def test_one_visible_row_with_known_spacing():
    p, rows = orchard_rows(yaw_deg=3.0, offset_m=0.2)
    left_only = p[rows == 0]
    nav = nl.navline_ground(left_only, row_spacing_m=SPACING_M)
    assert nav.status == "one_row"
    assert nav.left.line is not None and nav.right.line is None
    assert nav.heading_deg == pytest.approx(3.0, abs=1e-6)
    assert nav.offset_m == pytest.approx(0.2, abs=1e-6)
    right_only = nl.navline_ground(p[rows == 1], row_spacing_m=SPACING_M)
    assert right_only.status == "one_row" and right_only.right.line is not None
    assert right_only.offset_m == pytest.approx(0.2, abs=1e-6)
    # without a known spacing: a clear status and no numbers
    nav = nl.navline_ground(left_only + np.random.default_rng(0).normal(0, 0.02, left_only.shape))
    assert nav.status == "one_row" and nav.centre is None and math.isnan(nav.heading_deg)
    assert_finite_json(nav)


# -- properties --------------------------------------------------------------------------------
@pytest.mark.parametrize("frame", ["ground", "image"])
def test_rigid_motion_of_the_points_moves_the_lines(frame):
    p, _ = orchard_rows(yaw_deg=2.0, offset_m=0.1, noise_m=0.05, seed=4)
    if frame == "image":
        p = pinhole_uv(p)
    # 2-means does not look at the camera, so any rigid motion of the points must carry over
    run = ((lambda q: nl.navline_ground(q, classify="kmeans")) if frame == "ground"
           else (lambda q: nl.navline_image(q)))
    base = run(p)
    for ang, t in ((17.0, (0.8, -2.0)), (-25.0, (-3.0, 1.5)), (0.0, (40.0, 7.0))):
        R, t = R2(ang), np.array(t)
        if frame == "image":
            R = R2(-ang)      # same visual sense in a v-down frame
        moved = run(p @ R.T + t)
        assert moved.status == "ok"
        np.testing.assert_array_equal(moved.labels, base.labels)
        for a, b in ((base.left.line, moved.left.line), (base.right.line, moved.right.line),
                     (base.centre, moved.centre)):
            ex = a.transformed(R, t)
            assert nl.deviation_deg(ex, b) < 1e-7
            assert abs(b.signed_distance([ex.point])[0]) < 1e-6 * max(1.0, abs(t).max())


def test_side_split_moves_with_the_points_while_the_camera_stays_in_the_alley():
    """The default ground split is relative to the camera: rotations about it and moves that
    keep it between the rows carry over to the lines."""
    p, rows = orchard_rows(yaw_deg=2.0, offset_m=0.1, noise_m=0.05, seed=4)
    base = nl.navline_ground(p)
    for ang, t in ((17.0, (0.3, -2.0)), (-25.0, (-0.5, 1.5)), (0.0, (0.9, 7.0))):
        R, t = R2(ang), np.array(t)
        moved = nl.navline_ground(p @ R.T + t)
        np.testing.assert_array_equal(moved.labels, rows)
        for a, b in ((base.left.line, moved.left.line), (base.right.line, moved.right.line)):
            ex = a.transformed(R, t)
            assert nl.deviation_deg(ex, b) < 1e-7 and abs(b.signed_distance([ex.point])[0]) < 1e-6
    with pytest.raises(ValidationError):
        nl.navline_image(pinhole_uv(p), classify="side")


def test_ransac_keeps_the_alleys_row_when_the_next_row_has_more_trunks():
    """Eight trunks of the next row over against six of the alley's left row: the side split
    keeps them on the left, and RANSAC keeps the nearer well-supported line."""
    p, rows = orchard_rows(yaw_deg=5.0, offset_m=0.2, noise_m=0.03, z=[2.0, 3.6, 5.2, 6.8, 8.4, 10.0])
    next_row = alley_to_ground(np.stack([np.full(8, -4.5), np.linspace(4, 14, 8)], 1), 5.0, 0.2)
    q = np.concatenate([p, next_row])
    nav = nl.navline_ground(q, ransac_m=0.25)
    assert list(np.flatnonzero(nav.labels < 0)) == list(range(len(p), len(q)))
    assert abs(nav.heading_deg - 5.0) < HEADING_TOL_DEG and abs(nav.offset_m - 0.2) < OFFSET_TOL_M
    assert abs(nav.spacing_m - SPACING_M) < 0.15
    # a 2-means split is pulled over once the next row outnumbers the alley's own
    ten = alley_to_ground(np.stack([np.full(10, -4.5), np.linspace(4, 14, 10)], 1), 5.0, 0.2)
    km = nl.navline_ground(np.concatenate([p, ten]), ransac_m=0.25, classify="kmeans")
    assert abs(km.offset_m - 0.2) > 0.5


def test_translating_ground_points_sideways_changes_only_the_offset():
    p, _ = orchard_rows(yaw_deg=0.0, offset_m=0.0, noise_m=0.02, seed=9)
    a = nl.navline_ground(p)
    b = nl.navline_ground(p + [0.25, 0.0])
    assert b.heading_deg == pytest.approx(a.heading_deg, abs=1e-9)
    assert b.offset_m == pytest.approx(a.offset_m - 0.25, abs=1e-3)


# -- degenerate input --------------------------------------------------------------------------
@pytest.mark.parametrize("case,points,status", [
    ("empty", np.zeros((0, 2)), "no_points"),
    ("all nan", np.full((3, 2), np.nan), "no_points"),
    ("one point", np.array([[1.0, 5.0]]), "too_few_points"),
    ("collinear across the rows", np.array([[-1.6, 5.0], [-1.4, 5.0], [1.4, 5.0], [1.6, 5.0]]), "collinear"),
    ("collinear along one row", np.array([[-1.5, z] for z in (2.0, 4.0, 6.0, 8.0)]), "one_row"),
    ("one row and a stray point on it", np.array([[-1.5, 2.0], [-1.5, 4.0], [-1.45, 6.0], [-1.5, 8.0]]),
     "one_row"),
    ("one point in a row", np.array([[-1.5, 2.0], [-1.5, 4.0], [-1.45, 6.0], [1.5, 3.0]]), "too_few_points"),
    ("coincident row points", np.array([[-1.5, 2.0], [-1.4, 4.0], [-1.55, 6.0], [1.5, 3.0], [1.5, 3.0]]),
     "degenerate_row"),
    ("crossing rows", np.array([[-1.5, 1.0], [1.5, 9.0], [1.5, 1.0], [-1.5, 9.0], [-0.75, 3.0], [0.75, 3.0]]),
     None),
    ("two identical points", np.array([[1.0, 5.0], [1.0, 5.0]]), "degenerate_row"),
])
def test_degenerate_input_gives_a_status_not_a_crash(case, points, status):
    for run in (nl.navline_ground, lambda q: nl.navline_image(q * 100.0),
                lambda q: nl.navline_ground(q, ransac_m=0.2, parallel=True),
                lambda q: nl.navline_ground(q, classify="reference")):
        nav = run(points)
        assert nav.status in nl.STATUSES
        if status is not None and run is nl.navline_ground:
            assert nav.status == status, case
        if nav.status != "ok":
            assert nav.centre is None or nav.status == "one_row"
            assert math.isnan(nav.heading_deg) or nav.status == "one_row"
        assert len(nav.labels) == len(points)
        assert_finite_json(nav)


def test_nan_points_are_ignored_and_noted():
    p, rows = orchard_rows(yaw_deg=1.0, offset_m=0.0)
    q = np.concatenate([p, [[np.nan, 3.0]]])
    nav = nl.navline_ground(q)
    assert nav.status == "ok" and nav.labels[-1] == -1
    assert any("non-finite" in n for n in nav.notes)
    assert nav.heading_deg == pytest.approx(1.0, abs=EXACT)


# -- several frames ----------------------------------------------------------------------------
def test_pooling_frames_gives_the_newest_frames_heading_and_offset():
    """Frames 2 m apart with changing yaw/offset; each sees only a few trunks, pooled they fit
    the rows, and the result is the newest frame's pose."""
    poses = [(-4.0, 0.25, 0.0), (-1.0, 0.15, 2.0), (3.0, 0.05, 4.0), (6.0, -0.1, 6.0)]
    rng = np.random.default_rng(21)
    pts, T2s = [], []
    for yaw, off, fwd in poses:
        zA = fwd + np.array([2.5, 4.5])
        pA = np.concatenate([np.stack([np.full(2, -1.5), zA], 1), np.stack([np.full(2, 1.5), zA + 0.8], 1)])
        pts.append(alley_to_ground(pA, yaw, off, fwd) + rng.normal(0, 0.02, (4, 2)))
        T2s.append(nl.T2_alley_G(yaw, off, fwd))
    pooled, k = nl.pool_frames(pts, T2s)
    assert pooled.shape == (16, 2) and list(np.bincount(k)) == [4, 4, 4, 4]
    nav = nl.navline_ground(pooled, parallel=True)
    assert nav.status == "ok"
    assert abs(nav.heading_deg - 6.0) < HEADING_TOL_DEG and abs(nav.offset_m + 0.1) < OFFSET_TOL_M
    # the same line seen from the first frame
    M = np.linalg.inv(T2s[0]) @ T2s[-1]
    h0, o0 = nl.heading_offset(nav.centre.transformed(M[:2, :2], M[:2, 2]))
    assert abs(h0 + 4.0) < HEADING_TOL_DEG and abs(o0 - 0.25) < OFFSET_TOL_M
    # the 2D helper is the (x, z) block of frames.T_alley_G
    pA = np.array([[0.3, 7.0]])
    T = nl.T2_alley_G(5.0, 0.2, 1.0)
    back = alley_to_ground(pA, 5.0, 0.2, 1.0)
    np.testing.assert_allclose(back @ T[:2, :2].T + T[:2, 2], pA, atol=1e-12)
    assert nl.pool_frames([], [])[0].shape == (0, 2)


def test_pooled_navline_orders_frames_and_gives_each_frames_pose():
    """navline_pooled on exact points of four frames handed over shuffled: the order keys put
    them back, the fit is the newest frame's, and every frame's heading and offset is its pose."""
    poses = [(-4.0, 0.25, 0.0), (-1.0, 0.15, 2.0), (3.0, 0.05, 4.0), (6.0, -0.1, 6.0)]
    pts, T2s = [], []
    for yaw, off, fwd in poses:
        zA = fwd + np.array([2.5, 4.5])
        pA = np.concatenate([np.stack([np.full(2, -1.5), zA], 1), np.stack([np.full(2, 1.5), zA + 0.8], 1)])
        pts.append(alley_to_ground(pA, yaw, off, fwd))
        T2s.append(nl.T2_alley_G(yaw, off, fwd))
    shuffled = [2, 0, 3, 1]
    fit = nl.navline_pooled([pts[i] for i in shuffled], [T2s[i] for i in shuffled],
                            order_keys=shuffled, parallel=True)
    assert list(fit.order) == [1, 3, 0, 2]
    assert fit.nav.status == "ok" and list(fit.n_points) == [4, 4, 4, 4]
    assert fit.nav.heading_deg == pytest.approx(6.0, abs=EXACT)
    assert fit.nav.offset_m == pytest.approx(-0.1, abs=EXACT)
    np.testing.assert_allclose(fit.heading_deg, [p[0] for p in poses], atol=EXACT)
    np.testing.assert_allclose(fit.offset_m, [p[1] for p in poses], atol=EXACT)
    np.testing.assert_array_equal(fit.points_xz_m, nl.pool_frames(pts, T2s)[0])
    with pytest.raises(ValueError):
        fit.heading_deg[0] = 0.0
    # no frames: no points, no centre line, nothing per frame
    empty = nl.navline_pooled([], [])
    assert empty.nav.status == "no_points" and len(empty.order) == 0 and len(empty.heading_deg) == 0
    # one row only: no centre line, so every frame's heading and offset is NaN
    one = nl.navline_pooled([p[:2] for p in pts], T2s)
    assert one.nav.centre is None and np.all(np.isnan(one.heading_deg))
    with pytest.raises(ValidationError) as e:
        nl.navline_pooled(pts, T2s[:2])
    assert e.value.field == "poses"


def test_compatibility_names_are_the_moved_objects():
    """stereoloc.navline still offers every name it had, as the very objects of their new homes."""
    from stereoloc import frames, ground, lines, naveval

    assert nl.Line2D is lines.Line2D and nl.fit_line is lines.fit_line
    assert nl.fit_line_ransac is lines.fit_line_ransac and nl.bisector is lines.bisector
    assert nl.classify_kmeans is rowsplit.classify_kmeans
    assert nl.lateral_direction is rowsplit.lateral_direction
    assert nl.ground_from_pixels is ground.ground_from_pixels
    assert nl.ground_line_from_image is ground.ground_line_from_image
    assert nl.T2_alley_G is frames.T2_alley_G
    assert nl.SEED_CRITERION_DEG == naveval.SEED_CRITERION_DEG == 4.0
    assert all(hasattr(nl, name) for name in nl.__all__)


# -- every raise -------------------------------------------------------------------------------
@pytest.mark.parametrize("call,field", [
    (lambda: nl.Line2D((0, 0), (0, 0)), "line.direction"),
    (lambda: nl.Line2D((np.nan, 0), (0, 1)), "line"),
    (lambda: nl.Line2D((0, 0, 0), (0, 1)), "line"),
    (lambda: nl.Line2D((0, 0), (0, 1), "camera"), "frame"),
    (lambda: nl.fit_line(np.zeros((3, 3))), "points"),
    (lambda: nl.fit_line_ransac(np.zeros((3, 2)), 0.0), "threshold"),
    (lambda: nl.fit_parallel_lines(np.eye(2), np.eye(2) + 3, spacing=-1.0), "row_spacing"),
    (lambda: nl.classify_reference([0, 1], 0.0, 0.0), "threshold"),
    (lambda: nl.classify_reference([0, 1], math.nan, 1.0), "reference"),
    (lambda: nl.navline_ground(np.eye(2), classify="hough"), "classify"),
    (lambda: nl.navline_image(np.eye(3)[:, :2] * 100, classify="side"), "classify"),
    (lambda: nl.navline_ground(np.eye(2), min_points=1), "min_points"),
    (lambda: nl.navline_ground(np.eye(2), max_heading_deg=90.0), "max_heading_deg"),
    (lambda: nl.bisector(nl.Line2D((0, 0), (0, 1)), nl.Line2D((0, 0), (0, 1), "image")), "frame"),
    (lambda: nl.deviation_deg(nl.Line2D((0, 0), (0, 1)), nl.Line2D((0, 0), (0, 1), "image")), "frame"),
    (lambda: nl.heading_offset(nl.Line2D((0, 0), (0, 1), "image")), "frame"),
    (lambda: nl.pool_frames([np.zeros((1, 2))], []), "poses"),
    (lambda: rowsplit.split_rows([0.0, 1.0], "hough", frame="ground"), "classify"),
    (lambda: rowsplit.split_rows([0.0, 1.0], "side", frame="image"), "classify"),
    (lambda: nl.image_rows(nl.navline_ground(np.eye(2)), np.zeros((2, 3))), "uv_px"),
])
def test_bad_arguments_raise_validation_errors(call, field):
    with pytest.raises(ValidationError) as e:
        call()
    assert e.value.field == field


# -- simulator scenes, positions from locate (issue 8, "Done when") ----------------------------
#: (yaw_deg, offset_m, seed): the camera yawed within +-10 deg and offset within +-0.3 m.
SIM_POSES = ((5.0, 0.2, 0), (-10.0, 0.3, 1), (10.0, -0.3, 2), (-6.0, -0.15, 4))


def located(pair):
    """locate_pair on the labelled boxes; the ok rows as (axes (N, 2), uv (N, 2), truth rows)."""
    from stereoloc.localisation import locate_pair

    truth = pair.labelled_truth()
    fixes = locate_pair(pair.rig, pair.left, pair.right, [t.box for t in truth])
    keep = [i for i, f in enumerate(fixes) if f.status == "ok"]
    axes = np.array([[fixes[i].axis_x_m, fixes[i].axis_z_m] for i in keep])
    uv = np.array([[fixes[i].u_px, fixes[i].v_px] for i in keep])
    rows = np.array([0 if truth[i].row == "left" else 1 for i in keep])
    true_axes = np.array([[truth[i].axis_x_m, truth[i].axis_z_m] for i in keep])
    return axes, uv, rows, true_axes


def projected_row(pair, x_A, z_range):
    """The true row line x = x_A of the alley frame, projected into the original left image
    (through the distortion) over ``z_range`` (alley z) and fitted with a line."""
    pose, cam = pair.pose, pair.rig.left
    zA = np.linspace(*z_range, 80)
    PA = np.stack([np.full_like(zA, x_A), np.zeros_like(zA), zA], 1)
    Pc = transform_points(invert_T(pose.T_alley_cam()), PA)
    return nl.fit_line(cam.project(Pc[Pc[:, 2] > 0.3]), frame="image")


def sim_pair(seed, yaw, off, **kw):
    import simcache

    return simcache.orchard_pair_full("example", seed, yaw_deg=yaw, offset_m=off, **kw)


@pytest.mark.slow
@pytest.mark.parametrize("yaw_deg,offset_m,seed", SIM_POSES)
def test_simulated_rows_ground_method_from_locate(yaw_deg, offset_m, seed):
    """Rows planted on straight lines (no jitter), so the alley's centre line is exact truth;
    all error comes from the located positions."""
    pair = sim_pair(seed, yaw_deg, offset_m, row_jitter_m=0.0)
    axes, uv, rows, _ = located(pair)
    assert len(axes) >= 8
    for kw in ({}, {"parallel": True}, {"ransac_m": 0.25}, {"row_spacing_m": 3.0}):
        nav = nl.navline_ground(axes, **kw)
        assert nav.status == "ok", kw
        np.testing.assert_array_equal(nav.labels, rows)
        assert abs(nav.heading_deg - yaw_deg) <= HEADING_TOL_DEG, (kw, nav.heading_deg)
        assert abs(nav.offset_m - offset_m) <= OFFSET_TOL_M, (kw, nav.offset_m)
        assert abs(nav.spacing_m - 3.0) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("yaw_deg,offset_m,seed", SIM_POSES)
def test_simulated_rows_image_method_deviation(yaw_deg, offset_m, seed):
    """The seed's measure: each image row line against the true row projected into the image
    (over the z range of that row's trunks) deviates by at most the seed's 1.64 degrees."""
    pair = sim_pair(seed, yaw_deg, offset_m, row_jitter_m=0.0)
    _, uv, rows, true_axes = located(pair)
    nav = nl.navline_image(uv)
    assert nav.status == "ok"
    np.testing.assert_array_equal(nav.labels, rows)
    T_AG = T_alley_G(yaw_deg, offset_m, pair.pose.forward_m)
    for r, side, x_A in ((0, "left", -1.5), (1, "right", 1.5)):
        P = np.zeros((np.sum(rows == r), 3))
        P[:, [0, 2]] = true_axes[rows == r]
        zA = transform_points(T_AG, P)[:, 2]
        truth = projected_row(pair, x_A, (zA.min(), zA.max()))
        dev = nl.deviation_deg(getattr(nav, side).line, truth)
        assert dev <= SEED_MAX_DEVIATION_DEG, (side, dev)


@pytest.mark.slow
def test_simulated_weed_boxes_are_rejected_by_ransac():
    """A false detection on a weed in the alley (its box from the scene's own weed ellipsoid):
    located like a trunk, it pulls the least-squares rows; RANSAC rejects exactly it."""
    from stereoloc.detection import Detection
    from stereoloc.localisation import LocateOptions, locate_pair
    from stereoloc.sim import OrchardParams, orchard_scene

    yaw, off = 5.0, 0.2
    pair = sim_pair(0, yaw, off, row_jitter_m=0.0)
    scene = orchard_scene(OrchardParams(row_jitter_m=0.0), seed=0)   # the scene of that render
    T_cam_A = invert_T(pair.pose.T_alley_cam())
    W, H = pair.rig.left.image_size.as_tuple()
    weeds = []
    for e in scene.clutter:
        c, a = np.array(e.center_m), np.array(e.semi_axes_m)
        corners = c + a * np.array(list(itertools.product((-1, 1), repeat=3)))
        Pc = transform_points(T_cam_A, corners)
        if e.kind != "weed" or abs(c[0]) > 0.8 or Pc[:, 2].min() < 2.5 or Pc[:, 2].max() > 9.0:
            continue
        uv = pair.rig.left.project(Pc)
        if uv.min() >= 0 and uv[:, 0].max() < W - 1 and uv[:, 1].max() < H - 1:
            weeds.append(Detection(*uv.min(axis=0), *uv.max(axis=0)))
    assert len(weeds) >= 2
    boxes = pair.labelled_boxes()
    for weed in weeds[:2]:
        # locate's ground-ray check already reports such a weed box as no_depth (its box bottom
        # is not a trunk's contact); switched off here: a false positive that got through
        fixes = locate_pair(pair.rig, pair.left, pair.right, boxes + [weed],
                            options=LocateOptions(ground_check=False))
        assert all(f.status == "ok" for f in fixes)
        pts = np.array([[f.axis_x_m, f.axis_z_m] for f in fixes])
        nav = nl.navline_ground(pts, ransac_m=0.25)
        assert list(np.flatnonzero(nav.labels < 0)) == [len(boxes)]
        assert abs(nav.heading_deg - yaw) <= HEADING_TOL_DEG and abs(nav.offset_m - off) <= OFFSET_TOL_M
        plain = nl.navline_ground(pts)
        assert abs(plain.heading_deg - yaw) > HEADING_TOL_DEG or abs(plain.offset_m - off) > OFFSET_TOL_M


@functools.lru_cache(maxsize=None)
def located_sequence():
    """Three frames 1.5 m apart in the default orchard (irregular rows), camera 4 deg right and
    0.2 m right of the centre line (plus the simulator's sway), each frame located with
    locate_pair: ``(sequence, [list of TrunkFix per frame])``. Shared with test_cli_navline."""
    from stereoloc.localisation import locate_pair
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_sequence
    from stereoloc.sim.rigs import example_rig

    seq = render_sequence(example_rig(), orchard_scene(OrchardParams(), seed=11), speed_mps=1.5,
                          fps=1.0, n_frames=3, start_pose=CameraPose(yaw_deg=4.0, offset_m=0.2),
                          seed=11)
    fixes = [locate_pair(pair.rig, pair.left, pair.right, pair.labelled_boxes(),
                         image_name=f"frames/{k:04d}/left.png") for k, pair in enumerate(seq)]
    return seq, fixes


@pytest.mark.slow
@pytest.mark.parametrize("frame", [0, 1, 2])
def test_irregular_rows_against_the_line_through_the_true_trunks(frame):
    """The default orchard plants trunks 4 cm (sd) off the row line: there the reference is the
    centre line fitted to the TRUE axes of the same trunks, so the check isolates locate's
    share; the rows' own irregularity is measured in docs/navigation.md."""
    seq, fixes = located_sequence()
    truth = seq[frame].labelled_truth()
    ok = [i for i, f in enumerate(fixes[frame]) if f.status == "ok"]
    axes = np.array([[fixes[frame][i].axis_x_m, fixes[frame][i].axis_z_m] for i in ok])
    true_axes = np.array([[truth[i].axis_x_m, truth[i].axis_z_m] for i in ok])
    ref = nl.navline_ground(true_axes, parallel=True)
    nav = nl.navline_ground(axes, parallel=True)
    assert nav.status == ref.status == "ok"
    assert abs(nav.heading_deg - ref.heading_deg) <= HEADING_TOL_DEG
    assert abs(nav.offset_m - ref.offset_m) <= OFFSET_TOL_M


def test_image_bisector_bias_off_centre_matches_the_docs():
    """docs/navigation.md's bias table: on the example rig (1 m high, level), the image
    bisector of perfectly fitted rows leans 11.35 deg less than the projected centre line at
    0.3 m offset, and back on the ground reports 0.094 m instead of 0.3 m; at 0 m there is none."""
    from stereoloc.sim import CameraPose
    from stereoloc.sim.rigs import example_rig

    rig = example_rig()
    cam = rig.left
    H = cam.image_size.height

    def image_line(pose, x_A):
        zA = np.linspace(3.0, 15.0, 60)
        Pc = transform_points(invert_T(pose.T_alley_cam()),
                              np.stack([np.full_like(zA, x_A), np.zeros_like(zA), zA], 1))
        uv = cam.project(Pc)
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < cam.image_size.width - 0.5) & (uv[:, 1] < H - 0.5)
        return nl.fit_line(uv[inside], frame="image")

    expected = {0.0: (0.0, 0.0), 0.1: (-3.95, -0.069), 0.2: (-7.77, -0.138), 0.3: (-11.35, -0.206)}
    for off, (bias_deg, off_err_m) in expected.items():
        pose = CameraPose(offset_m=off)
        B = nl.bisector(image_line(pose, -1.5), image_line(pose, 1.5))
        C = image_line(pose, 0.0)
        assert B.angle_deg - C.angle_deg == pytest.approx(bias_deg, abs=0.02)
        g = nl.ground_line_from_image(B, cam, pose.mount().T_G_cam(), v_px=(0.6 * H, H - 1.0))
        h, o = nl.heading_offset(g)
        assert o - off == pytest.approx(off_err_m, abs=0.002) and abs(h) < 0.01
        # closed form for a level pinhole camera at height h over rows spacing S apart
        S, hm = 3.0, 1.0
        o_bis = -hm * math.tan(0.5 * (math.atan((S / 2 - off) / hm) - math.atan((S / 2 + off) / hm)))
        assert o == pytest.approx(o_bis, abs=0.003)
    line = nl.Line2D((600.0, 400.0), (0.0, -1.0), "image")
    assert nl.ground_line_from_image(line, cam, np.eye(4), v_px=(300.0, 400.0)) is None  # above horizon
    with pytest.raises(ValidationError):
        nl.ground_line_from_image(nl.Line2D((0, 0), (0, 1)), cam, np.eye(4), v_px=(1.0, 2.0))


def test_a_row_with_too_few_points_and_a_known_spacing():
    p, rows = orchard_rows(yaw_deg=-4.0, offset_m=0.1)
    q = np.concatenate([p[rows == 0], p[rows == 1][:1]])
    nav = nl.navline_ground(q)
    assert nav.status == "too_few_points" and nav.centre is None
    nav = nl.navline_ground(q, row_spacing_m=SPACING_M)
    assert nav.status == "too_few_points"
    assert nav.heading_deg == pytest.approx(-4.0, abs=1e-6) and nav.offset_m == pytest.approx(0.1, abs=1e-6)
    assert any("left row shifted" in t for t in nav.notes)
    assert_finite_json(nav)


def test_ground_from_pixels_round_trip_and_the_horizon():
    """Ground points projected through the distorted example camera come back exactly."""
    from stereoloc.rig import Mount
    from stereoloc.sim.rigs import example_rig

    cam = example_rig().left
    mount = Mount(1.1, 8.0, -2.0)
    T_G_cam = mount.T_G_cam()
    xz = np.array([[-1.5, 3.0], [1.4, 6.0], [0.2, 12.0], [-2.0, 8.5]])
    P = np.zeros((4, 3))
    P[:, [0, 2]] = xz
    uv = cam.project(transform_points(invert_T(T_G_cam), P))
    np.testing.assert_allclose(nl.ground_from_pixels(uv, cam, T_G_cam), xz, atol=1e-6)
    sky = nl.ground_from_pixels([[640.0, 10.0], [np.nan, 3.0]], cam, T_G_cam)
    assert np.all(np.isnan(sky))


@pytest.mark.slow
@pytest.mark.parametrize("yaw_deg,offset_m,seed", SIM_POSES[:2])
def test_simulated_rows_mono_from_pixels(yaw_deg, offset_m, seed):
    """Bottom-midpoints put on the flat ground with the true mount, no stereo: the same
    tolerances hold on level, flat ground (they would not with an unknown pitch)."""
    pair = sim_pair(seed, yaw_deg, offset_m, row_jitter_m=0.0)
    _, uv, rows, _ = located(pair)
    nav = nl.navline_ground(nl.ground_from_pixels(uv, pair.rig.left, pair.rig.mount.T_G_cam()))
    assert nav.status == "ok"
    np.testing.assert_array_equal(nav.labels, rows)
    assert abs(nav.heading_deg - yaw_deg) <= HEADING_TOL_DEG
    assert abs(nav.offset_m - offset_m) <= OFFSET_TOL_M


def test_results_are_read_only_values():
    p, _ = orchard_rows(yaw_deg=1.0)
    nav = nl.navline_ground(p)
    with pytest.raises(ValueError):
        nav.labels[0] = 5
    with pytest.raises(ValueError):
        nav.left.index[0] = 5
    with pytest.raises(AttributeError):
        nav.status = "ok"
