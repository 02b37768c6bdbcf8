"""Ground frame: from the mount, from a plane, RANSAC fit with planted outliers."""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.errors import LocalisationError, ValidationError
from stereoloc.frames import T_G_cam_from_mount, invert_T, transform_points
from stereoloc.ground import fit_ground_plane, ground_from_mount, ground_from_plane, ground_points
from stereoloc.rectification import rectify
from stereoloc.rig import Mount

from test_rectification import distorted_rig

ANGLE_TOL_DEG = 0.1
HEIGHT_TOL_M = 0.005


def ground_cloud(mount: Mount, n=3000, noise_m=0.005, n_out=600, seed=0):
    """Points on the ground in front of a camera with ``mount`` (left camera frame), plus
    planted outliers above the ground (trunks, weeds)."""
    rng = np.random.default_rng(seed)
    g = np.stack([rng.uniform(-3, 3, n), rng.normal(0, noise_m, n), rng.uniform(2, 10, n)], axis=1)
    out = np.stack([rng.uniform(-3, 3, n_out), -rng.uniform(0.1, 1.5, n_out), rng.uniform(2, 10, n_out)], axis=1)
    T_cam_g = invert_T(T_G_cam_from_mount(mount.height_m, mount.pitch_deg, mount.roll_deg))
    return transform_points(T_cam_g, np.concatenate([g, out])), n


def test_from_mount_is_the_conventions_transform():
    m = Mount(1.2, 4.0, -1.5)
    g = ground_from_mount(m)
    assert np.allclose(g.T_G_cam, T_G_cam_from_mount(1.2, 4.0, -1.5))
    assert g.source == "mount" and g.mount == m
    assert np.allclose(g.up_cam, -g.T_G_cam[1, :3])
    with pytest.raises(ValidationError, match="Mount"):
        ground_from_mount((1.0, 0, 0))


@pytest.mark.parametrize("mount", [Mount(1.0), Mount(1.0, 5.0, 2.0), Mount(0.7, -3.0, -4.0)])
def test_fit_recovers_mount_with_outliers(mount):
    pts, n_in = ground_cloud(mount)
    g = fit_ground_plane(pts, seed=1, prior_mount=Mount(1.0))
    assert g.source == "fit"
    assert abs(g.height_m - mount.height_m) < HEIGHT_TOL_M
    assert abs(g.pitch_deg - mount.pitch_deg) < ANGLE_TOL_DEG
    assert abs(g.roll_deg - mount.roll_deg) < ANGLE_TOL_DEG
    assert 0.9 * n_in <= g.n_inliers <= n_in + 20           # the planted outliers are rejected
    assert g.rms_m < 0.01
    again = fit_ground_plane(pts, seed=1)
    assert np.allclose(again.T_G_cam, g.T_G_cam)   # seeded: reproducible


def test_plane_normal_either_way():
    a = ground_from_plane([0, -1, 0], 1.0)
    b = ground_from_plane([0, 2, 0], -2.0)
    assert np.allclose(a.T_G_cam, b.T_G_cam)
    assert a.height_m == pytest.approx(1.0) and a.pitch_deg == pytest.approx(0.0, abs=1e-12)


def test_errors():
    with pytest.raises(ValidationError, match="zero"):
        ground_from_plane([0, 0, 0], 1.0)
    with pytest.raises(LocalisationError, match="through the camera"):
        ground_from_plane([0, 1, 0], 0.0)
    with pytest.raises(LocalisationError, match="straight down"):
        ground_from_plane([0, 0, 1], -1.0)
    with pytest.raises(LocalisationError, match="only 10 ground points"):
        fit_ground_plane(np.zeros((10, 3)))
    pts, _ = ground_cloud(Mount(1.0, 30.0, 0.0))
    with pytest.raises(LocalisationError, match="tilted"):
        fit_ground_plane(pts, prior_mount=Mount(1.0), max_tilt_deg=10)
    sparse, _ = ground_cloud(Mount(1.0), n=150, n_out=150)
    with pytest.raises(LocalisationError, match="on the ground plane"):
        fit_ground_plane(sparse, min_inliers=200)


def test_ground_points_from_disparity():
    rig = distorted_rig()
    rect = rectify(rig)
    W, H = rect.size.as_tuple()
    # exact disparity of a level ground plane 1 m below the rectified left camera
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        Z = np.where(vv > rect.cy_px + 1, rect.fy_px * 1.0 / (vv - rect.cy_px), np.nan)
    disp = rect.disparity_from_depth(Z).astype(np.float32)
    pts = ground_points(rect, disp, exclude_boxes_rect=[(600, 400, 700, 720)], step_px=4)
    assert len(pts) > 1000
    p_rect = rect.rect_from_left(pts)
    assert np.allclose(p_rect[:, 1], 1.0, atol=1e-6)
    uv = rect.project_rect(p_rect)[0]
    assert not np.any((uv[:, 0] > 601) & (uv[:, 0] < 699) & (uv[:, 1] > 401))
    assert pts[:, 2].max() < 12.0


def test_numpy_ransac_without_open3d(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_open3d(name, *a, **kw):
        if name == "open3d":
            raise ImportError("no open3d")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_open3d)
    mount = Mount(1.1, 3.0, 1.0)
    pts, _ = ground_cloud(mount, n=1500, n_out=300)
    g = fit_ground_plane(pts, seed=2, num_iterations=200)
    assert abs(g.pitch_deg - 3.0) < ANGLE_TOL_DEG and abs(g.height_m - 1.1) < HEIGHT_TOL_M


def test_renamed_ground_names_keep_their_old_spelling():
    g = ground_from_mount(Mount(1.1, 3.0, 1.0))
    assert g.T_ground_cam is g.T_G_cam                     # deprecated alias (CHANGELOG 0.2.0)
    from stereoloc.sim import example_rig

    rect = rectify(example_rig().scaled((320, 180)))
    disp = np.full((180, 320), 20.0, np.float32)
    assert np.array_equal(ground_points(rect, disp, step=3), ground_points(rect, disp, step_px=3))


def test_weighted_least_squares_singular_designs():
    """The ground check's small weighted least squares: a one-column design solved in scalars,
    a singular one reported as None, and the chi-square falling back to lstsq's minimum-norm
    fit (the same residuals) where the normal equations are singular."""
    from stereoloc.ground import _wchi2, _wls

    rng = np.random.default_rng(3)
    X = np.column_stack([np.ones(6), rng.normal(size=6), rng.normal(size=6)])
    y, w = rng.normal(size=6), rng.uniform(0.5, 2.0, 6)
    b, C = _wls(X, w, y)
    ref = np.linalg.lstsq(X * np.sqrt(w)[:, None], y * np.sqrt(w), rcond=None)[0]
    np.testing.assert_allclose(b, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(C, np.linalg.inv(X.T @ (X * w[:, None])), rtol=1e-10)
    b1, C1 = _wls(X[:, :1], w, y)
    assert b1[0] == pytest.approx(np.sum(w * y) / np.sum(w)) and C1[0, 0] == pytest.approx(1 / np.sum(w))
    assert _wls(np.zeros((4, 1)), np.ones(4), np.ones(4)) is None
    twin = np.column_stack([X[:, 1], X[:, 1], X[:, 1]])          # rank 1: singular normal matrix
    assert _wls(twin, w, y) is None
    m = np.ones(6, bool)
    e = y - X[:, 1] * (np.sum(w * X[:, 1] * y) / np.sum(w * X[:, 1] ** 2))
    assert _wchi2(twin, y, 1.0 / w, m) == pytest.approx(float(e @ (w * e)), rel=1e-9)


def test_batched_chi2_drop_equals_the_one_at_a_time_one():
    """The ground check's chi-square drop for many consensus sets at once equals it one set at a
    time: on sets of 4 rows or more (the full model's consensus has at least 4), and through the
    one-at-a-time fallback when the full design is singular (every trunk at the image centre:
    the tilt column is zero and the normal equations have no inverse)."""
    from stereoloc.ground import _chi2_drop, _chi2_drop_all

    rng = np.random.default_rng(3)
    X = np.column_stack([np.ones(7), rng.uniform(-0.5, 0.5, 7), rng.uniform(5, 40, 7)])
    y = rng.normal(0, 0.2, 7)
    var = rng.uniform(0.01, 0.05, 7)
    keeps = np.ones((3, 7), bool)
    keeps[1, 2] = False
    keeps[2, 4:] = False
    one = np.array([_chi2_drop(X, y, var, k) for k in keeps])
    assert np.allclose(_chi2_drop_all(X, y, var, keeps), one, rtol=1e-9, atol=1e-12)
    assert np.all(one >= -1e-9)                          # more parameters never fit worse
    Xs = X.copy()
    Xs[:, 1] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.inv(np.einsum("r,rp,rq->pq", 1.0 / var, Xs, Xs))
    one = np.array([_chi2_drop(Xs, y, var, k) for k in keeps])
    assert np.allclose(_chi2_drop_all(Xs, y, var, keeps), one, rtol=1e-9, atol=1e-12)
