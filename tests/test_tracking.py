"""Tracking: rigid 2D motion fits, RANSAC with planted outliers, gated one-to-one association,
observations' σ ellipses."""
import math

import numpy as np
import pytest

from stereoloc.localisation import LocateOptions, TrunkFix
from stereoloc.tracking import (associate, compose, estimate_motion, local_from_map, map_from_local,
                                observations_from_fixes, relative, track, weighted_rigid_fit)
from stereoloc.tracking.observations import (DIAMETER_SIGMA_REL, SHARED_RANGE_REL, SHARED_TANGENT_REL,
                                            PairObservations)

SURFACE_FRAC = LocateOptions().sigma_surface_frac     # locate's trunk-surface term, relative to the radius


def test_compose_relative_round_trip_and_heading_sign():
    a, b = np.array([0.3, 1.2, math.radians(4.0)]), np.array([0.05, 0.33, math.radians(-2.0)])
    np.testing.assert_allclose(relative(a, compose(a, b)), b, atol=1e-12)
    # heading > 0 turned right: the pair's forward axis points to +x in M
    fwd = map_from_local(np.array([0.0, 0.0, math.radians(30.0)]), [[0.0, 1.0]])[0]
    assert fwd[0] == pytest.approx(0.5) and fwd[1] == pytest.approx(math.sqrt(3) / 2)
    p = np.array([[1.0, 2.0], [-3.0, 5.0]])
    np.testing.assert_allclose(local_from_map(a, map_from_local(a, p)), p, atol=1e-12)


def test_weighted_rigid_fit_exact_and_degenerate():
    rng = np.random.default_rng(3)
    pose = np.array([0.2, 0.4, math.radians(-3.0)])
    q = rng.uniform(-5, 5, (6, 2))
    np.testing.assert_allclose(weighted_rigid_fit(q, map_from_local(pose, q), rng.uniform(1, 9, 6)), pose,
                               atol=1e-12)
    assert weighted_rigid_fit(q[:1], q[:1]) is None
    assert weighted_rigid_fit(np.ones((3, 2)), np.ones((3, 2))) is None


def test_weighted_fit_follows_the_weights():
    pose = np.zeros(3)
    q = np.array([[-1.5, 3.0], [1.5, 4.0], [-1.5, 6.0], [1.5, 7.0]])
    p = map_from_local(pose, q)
    p[3] += [0.2, 0.0]                      # one bad point, nearly zero weight
    fit = weighted_rigid_fit(q, p, [1, 1, 1, 1e-9])
    np.testing.assert_allclose(fit, pose, atol=1e-6)


def _orchard(n=10):
    z = np.arange(n) * 1.6 + 2.0
    return np.concatenate([np.column_stack([np.full(n, -1.5), z]), np.column_stack([np.full(n, 1.5), z + 0.7])])


def test_estimate_motion_rejects_planted_outliers():
    rng = np.random.default_rng(0)
    trees = _orchard()
    true = np.array([0.04, 0.33, math.radians(1.5)])
    vis = np.nonzero((trees[:, 1] > 2.0) & (trees[:, 1] < 10.0))[0]
    q = local_from_map(true, trees[vis]) + rng.normal(0, 0.005, (len(vis), 2))
    q[1] += [0.35, 0.1]                     # two planted outliers
    q[4] += [-0.3, 0.25]
    cov = np.tile(np.eye(2) * 0.005 ** 2, (len(q), 1, 1))
    tcov = np.tile(np.eye(2) * 0.003 ** 2, (len(trees), 1, 1))
    est = estimate_motion(q, cov, trees, tcov, np.array([0.0, 0.30, 0.0]), floor_m=0.0)
    assert est.status == "ok"
    assert set(est.obs_index.tolist()) == set(range(len(q))) - {1, 4}
    np.testing.assert_array_equal(est.tree_index, vis[est.obs_index])
    assert np.hypot(*(est.pose[:2] - true[:2])) < 0.01
    assert abs(math.degrees(est.pose[2] - true[2])) < 0.2


def test_estimate_motion_without_candidates_keeps_the_prediction():
    pred = np.array([0.0, 0.3, 0.0])
    est = estimate_motion(np.array([[10.0, 10.0]]), np.eye(2)[None] * 1e-4, np.array([[0.0, 1.0]]),
                          np.eye(2)[None] * 1e-4, pred)
    assert est.status == "predicted" and np.array_equal(est.pose, pred)


def test_associate_is_one_to_one_and_gated():
    trees = np.array([[0.0, 5.0], [0.0, 6.0], [3.0, 5.0]])
    tcov = np.tile(np.eye(2) * 0.01 ** 2, (3, 1, 1))
    obs = np.array([[0.01, 5.0], [0.0, 5.02], [0.02, 6.01], [9.0, 9.0]])
    ocov = np.tile(np.eye(2) * 0.01 ** 2, (4, 1, 1))
    which, d2 = associate(obs, ocov, trees, tcov, chi2=9.21)
    # two observations near tree 0: only the closer one gets it; the far one gets nothing
    assert which[2] == 1 and which[3] == -1
    assert sorted(which[:2].tolist()) == [-1, 0] and which[0] == 0
    assert np.isinf(d2[3])


def _fix(k, x, z, *, status="ok", flags="", sx=0.01, sz=0.05, sd=0.05, diam=0.2):
    d = math.hypot(x, z)
    return TrunkFix(image="a", det_id=k, u_px=0, v_px=0, score=1, disparity_px=10, X_m=x, Y_m=1, Z_m=z, x_m=x,
                    z_m=z, distance_m=d, sigma_x_m=sx, sigma_z_m=sz, sigma_distance_m=sd, diameter_m=diam,
                    axis_x_m=x * (1 + 0.1 / d), axis_z_m=z * (1 + 0.1 / d), status=status, flags=flags)


def test_observations_ray_covariance_and_filtering():
    fixes = [_fix(0, 0.0, 5.0), _fix(1, 1.0, 4.0, status="no_depth"), _fix(2, -1.5, 6.0, flags="truncated"),
             _fix(3, -2.0, 6.0, sx=0.02, sz=0.06, sd=0.06)]
    obs = observations_from_fixes(0, "a", fixes, focal_px=500.0)
    assert obs.fix_index.tolist() == [0, 3]
    # straight ahead: the range σ is along z, the tangential σ along x
    c0 = obs.cov_m2[0]
    r = 0.1                                                    # half the fixes' diameter
    sh_r, sh_t = SHARED_RANGE_REL * r, SHARED_TANGENT_REL * r
    assert obs.shared_range_m[0] == pytest.approx(sh_r) and obs.shared_tangent_m[0] == pytest.approx(sh_t)
    assert c0[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert math.sqrt(c0[0, 0]) == pytest.approx(math.hypot(0.01, sh_t))
    # along the ray: locate's σ and half the diameter's, with the trunk's terms (locate's surface
    # term and the diameter's model term) replaced by the measured shared part
    own2 = 0.05 ** 2 + (obs.sigma_diameter_m[0] / 2) ** 2 - (SURFACE_FRAC * r) ** 2 - (DIAMETER_SIGMA_REL * r) ** 2
    assert math.sqrt(c0[1, 1]) == pytest.approx(math.sqrt(own2 + sh_r ** 2))
    # the pair's own part and the shared part make up the total
    assert obs.sigma_range_m[0] ** 2 == pytest.approx(own2 + sh_r ** 2)
    own2_3 = 0.02 ** 2 + 0.06 ** 2 + (obs.sigma_diameter_m[1] / 2) ** 2 - (SURFACE_FRAC * r) ** 2 - (DIAMETER_SIGMA_REL * r) ** 2
    assert np.trace(obs.cov_m2[1]) == pytest.approx(own2_3 + sh_r ** 2 + sh_t ** 2)
    # the major axis lies along the ray
    w, v = np.linalg.eigh(obs.cov_m2[1])
    ray = obs.xz_m[1] / np.linalg.norm(obs.xz_m[1])
    assert abs(float(v[:, 1] @ ray)) > 0.99
    assert len(observations_from_fixes(0, "a", fixes, focal_px=500.0, use_truncated=True)) == 3


def test_track_follows_a_noise_free_drive():
    trees = _orchard(14)
    poses = [np.array([0.05 * math.sin(i / 3), 0.32 * i, math.radians(2.0 * math.sin(i / 4))]) for i in range(15)]
    pairs = []
    for i, p in enumerate(poses):
        loc = local_from_map(p, trees)
        vis = np.nonzero((loc[:, 1] > 1.5) & (loc[:, 1] < 9.0))[0]
        n = len(vis)
        cov = np.tile(np.eye(2) * 1e-4, (n, 1, 1))
        r = np.linalg.norm(loc[vis], axis=1)
        pairs.append(PairObservations(i, f"{i}", vis, loc[vis], cov, r, np.arctan2(loc[vis, 0], loc[vis, 1]),
                                      np.full(n, 0.01), np.full(n, 0.01), np.full(n, 0.2), np.full(n, 0.01)))
    tr = track(pairs)
    np.testing.assert_allclose(tr.poses, np.array(poses), atol=1e-6)
    # one map tree per true tree seen
    seen = set(int(j) for o in pairs for j in o.fix_index)
    assert tr.n_trees == len(seen)
    for o, ids in zip(pairs, tr.tree_of):
        np.testing.assert_allclose(tr.tree_xz[ids], trees[o.fix_index], atol=1e-6)
