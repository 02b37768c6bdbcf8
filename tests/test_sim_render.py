"""Orchard renders: geometry is exact, truth is consistent, output is deterministic."""
from __future__ import annotations

import numpy as np
import pytest

import simcache
from stereoloc.errors import ValidationError
from stereoloc.sim import TRUTH_COLUMNS, CameraPose, OrchardParams, orchard_scene, render_pair
from stereoloc.sim.orchard import LABEL_MAX_DISTANCE_M, LABEL_MIN_BOX_PX, LABEL_MIN_VISIBLE
from stereoloc.sim.render import normalised_grid

ROUND_TRIP_PX = 0.01
DEPTH_REL_TOL = 0.01          # relative depth error allowed at a contact (pixel quantisation)
GROUND_NCC_MIN = 0.9


@pytest.mark.parametrize("name", ["example", "cheap"])
def test_pixel_ray_round_trip(name):
    rig = simcache.rig(name)
    for cam in (rig.left, rig.right):
        xy = normalised_grid(cam, 1)[::7, ::7].reshape(-1, 2).astype(float)
        W, H = cam.image_size.as_tuple()
        u, v = np.meshgrid(np.arange(W)[::7], np.arange(H)[::7])
        uv = np.stack([u.ravel(), v.ravel()], 1)
        p = np.concatenate([xy, np.ones((len(xy), 1))], 1)
        err = np.abs(cam.project(p) - uv).max()
        # float32 cache of the normalised coordinates still round-trips far below 0.01 px
        assert err < ROUND_TRIP_PX, err


def test_truth_columns_exact():
    assert TRUTH_COLUMNS == tuple("id,row,axis_x_m,axis_z_m,radius_m,x_m,z_m,X_m,Y_m,Z_m,distance_m,"
                                  "xmin,ymin,xmax,ymax,visible_fraction,truncated,labelled".split(","))
    pair = simcache.orchard_pair()
    assert tuple(pair.truth[0].as_row()) == TRUTH_COLUMNS


def test_depth_at_labelled_contacts_matches_truth():
    pair = simcache.orchard_pair_full(noise=False)
    lab = pair.labelled_truth()
    assert len(lab) >= 6
    for t in lab:
        u, v = pair.rig.left.project(np.array([[t.X_m, t.Y_m, t.Z_m]]))[0]
        iu, iv = int(round(u)), int(round(v))
        win = pair.depth_left[max(iv - 1, 0):iv + 2, max(iu - 1, 0):iu + 2]
        assert np.min(np.abs(win - t.Z_m)) < DEPTH_REL_TOL * t.Z_m, (t.id, t.Z_m, win)
        # the box's bottom-midpoint sits on the contact point (a labeller's positioning point)
        bu, bv = t.box.bottom_mid_px
        assert abs(bv - v) < 2.0 and abs(bu - u) < t.box.width_px / 2 + 1


def test_truth_frames_consistent():
    pair = simcache.orchard_pair(yaw_deg=4.0, offset_m=0.3, pitch_deg=3.0, roll_deg=-2.0)
    T = pair.rig.mount.T_G_cam()
    for t in pair.truth:
        p_g = T[:3, :3] @ np.array([t.X_m, t.Y_m, t.Z_m]) + T[:3, 3]
        assert np.allclose(p_g, [t.x_m, 0.0, t.z_m], atol=1e-9)
        assert np.isclose(t.distance_m, np.hypot(t.x_m, t.z_m))
        assert np.isclose(np.hypot(t.axis_x_m, t.axis_z_m) - t.radius_m, t.distance_m)
    assert pair.rig.mount.pitch_deg == 3.0 and pair.rig.mount.roll_deg == -2.0


def test_label_rule():
    pair = simcache.orchard_pair_full(noise=False)
    W, H = pair.rig.image_size.as_tuple()
    for t in pair.truth:
        if t.labelled:
            assert t.contact_visible and t.visible_fraction >= LABEL_MIN_VISIBLE
            assert t.box.height_px >= LABEL_MIN_BOX_PX and t.distance_m <= LABEL_MAX_DISTANCE_M
        if t.box is not None:
            b = t.box
            assert float(b.xmin).is_integer() and 0 <= b.xmin <= b.xmax <= W - 1
            assert t.truncated == (b.xmin == 0 or b.ymin == 0 or b.xmax == W - 1 or b.ymax == H - 1)
    # trunks beyond the distance limit are visible but not labelled
    assert any(t.box is not None and t.distance_m > LABEL_MAX_DISTANCE_M for t in pair.truth)
    assert len(pair.labelled_boxes()) == len(pair.labelled_truth())


def _ncc(a, b):
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum() + 1e-12))


def test_ground_point_lands_on_same_texture_in_right_view():
    import cv2

    pair = simcache.orchard_pair_full(noise=False)
    rig = pair.rig
    gl = cv2.cvtColor(pair.left, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gr = cv2.cvtColor(pair.right, cv2.COLOR_BGR2GRAY).astype(np.float32)
    xy = normalised_grid(rig.left, 1)
    rng = np.random.default_rng(0)
    H, W = gl.shape
    half = 7
    scores = []
    ground = pair.objects_left == 0
    while len(scores) < 40:
        v, u = int(rng.integers(H // 2, H - 20)), int(rng.integers(20, W - 20))
        if not ground[v - half:v + half + 1, u - half:u + half + 1].all():
            continue
        Z = float(pair.depth_left[v, u])
        p = np.array([xy[v, u, 0] * Z, xy[v, u, 1] * Z, Z])
        pr = rig.T_right_left[:3, :3] @ p + rig.T_right_left[:3, 3]
        ur, vr = rig.right.project(pr[None])[0]
        if not (half + 1 < ur < W - half - 2 and half + 1 < vr < H - half - 2):
            continue
        pl = gl[v - half:v + half + 1, u - half:u + half + 1]
        prr = cv2.getRectSubPix(gr, (2 * half + 1, 2 * half + 1), (float(ur), float(vr)))
        if pl.std() < 2.0:
            continue
        scores.append(_ncc(pl, prr))
    scores = np.array(scores)
    assert np.median(scores) > GROUND_NCC_MIN, np.round(scores, 2)
    assert np.mean(scores > GROUND_NCC_MIN) > 0.8


def test_trunks_and_ground_are_textured():
    pair = simcache.orchard_pair_full(noise=False)
    t = max(pair.labelled_truth(), key=lambda t: t.box.width_px)
    b = t.box
    import cv2

    g = cv2.cvtColor(pair.left, cv2.COLOR_BGR2GRAY).astype(float)
    patch = g[int(b.ymin):int(b.ymax) + 1, int(b.xmin) + 3:int(b.xmax) - 2]
    # horizontal gradients inside the bark (furrows), not a flat colour
    assert np.std(np.diff(patch, axis=1)) > 2.0


def test_same_seed_identical_different_seed_differs():
    a = simcache.orchard_pair(seed=3)
    sc = orchard_scene(OrchardParams(), seed=3)
    b = render_pair(simcache.rig("example", simcache.SMALL), sc, CameraPose(), seed=3)
    assert a.left.tobytes() == b.left.tobytes() and a.right.tobytes() == b.right.tobytes()
    assert a.depth_left.tobytes() == b.depth_left.tobytes()
    c = simcache.orchard_pair(seed=4)
    assert a.left.tobytes() != c.left.tobytes()
    assert [t.axis_z_m for t in a.truth] != [t.axis_z_m for t in c.truth]


def test_left_right_noise_independent():
    a = simcache.orchard_pair(seed=5)
    clean = simcache.orchard_pair(seed=5, noise=False)
    nl = a.left.astype(float) - clean.left
    nr = a.right.astype(float) - clean.right
    assert nl.std() > 0.5 and nr.std() > 0.5
    # same pixel grid, different cameras: the noise fields are uncorrelated
    assert abs(np.corrcoef(nl.ravel(), nr.ravel())[0, 1]) < 0.05


def test_light_levels_and_clipping():
    low = simcache.orchard_pair(light="low", noise=False)
    mod = simcache.orchard_pair(light="moderate", noise=False)
    strong = simcache.orchard_pair(light="strong", noise=False)
    assert low.left.mean() < mod.left.mean() < strong.left.mean()
    assert (strong.left == 255).mean() > 0.01 > (mod.left == 255).mean()


def test_supersampling_smooths_edges():
    a = simcache.orchard_pair(noise=False)
    b = simcache.orchard_pair(noise=False, supersample=2)
    assert a.left.shape == b.left.shape
    assert np.array_equal(a.depth_left, b.depth_left)       # depth is from pixel centres
    assert 0 < np.abs(a.left.astype(int) - b.left).mean() < 20


@pytest.mark.parametrize("kw, field", [
    (dict(light="dark"), "light"), (dict(supersample=0), "supersample"), (dict(blur=-1.0), "blur"),
    (dict(jpeg_quality=0), "jpeg_quality")])
def test_bad_render_arguments(kw, field):
    sc = orchard_scene(OrchardParams(n_trees_per_row=2), seed=0)
    with pytest.raises(ValidationError) as e:
        render_pair(simcache.rig("example", simcache.SMALL), sc, CameraPose(), **kw)
    assert e.value.field == field


def test_bad_rig_and_params():
    sc = orchard_scene(OrchardParams(n_trees_per_row=2), seed=0)
    with pytest.raises(ValidationError) as e:
        render_pair("rig", sc, CameraPose())
    assert e.value.field == "rig"
    with pytest.raises(ValidationError) as e:
        render_pair(simcache.rig().replace(left=simcache.rig().left.replace(image_size=None),
                                           right=simcache.rig().right.replace(image_size=None)), sc)
    assert e.value.field == "rig.image_size"
    with pytest.raises(ValidationError) as e:
        OrchardParams(plant_spacing_m=(1.8, 1.4))
    assert e.value.field == "orchard.plant_spacing_m"
    with pytest.raises(ValidationError) as e:
        OrchardParams(radius_m=(0.1, 0.8))
    assert e.value.field == "orchard.radius_m"
    with pytest.raises(ValidationError) as e:
        OrchardParams(n_trees_per_row=0)
    assert e.value.field == "orchard.n_trees_per_row"
    with pytest.raises(ValidationError) as e:
        OrchardParams(weeds_per_m="x")
    assert e.value.field == "orchard.weeds_per_m"
    with pytest.raises(ValidationError) as e:
        OrchardParams(radius_m=5)
    assert e.value.field == "orchard.radius_m"
    with pytest.raises(ValidationError) as e:
        CameraPose(pitch_deg=80)
    assert e.value.field == "pose.pitch_deg"


def test_rig_by_name_unknown():
    from stereoloc.sim import rig_by_name

    with pytest.raises(ValidationError):
        rig_by_name("nope")


def test_candidate_culling_loses_no_hit():
    """The banded, bounds-culled trace equals a brute-force test of every ray against every
    primitive (an independent, slow reference)."""
    from stereoloc.sim.orchard import scene_prims
    from stereoloc.sim.render import _hit_prim, trace

    rig = simcache.rig("example", (160, 90))
    pose = CameraPose(yaw_deg=-20.0, offset_m=0.9, pitch_deg=6.0, roll_deg=3.0, forward_m=1.0)
    scene = orchard_scene(OrchardParams(n_trees_per_row=8, row_start_m=-2.0), seed=9)
    prims, _ = scene_prims(scene)
    T = pose.T_alley_cam()
    _, depth, obj, _ = trace(rig.left, T, prims, ss=1)
    xy = normalised_grid(rig.left, 1).astype(float)
    d = np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=2)
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    dz_cam = d[..., 2]
    d = d @ T[:3, :3].T
    o = T[:3, 3]
    best = np.where(d[..., 1] > 0, -o[1] / np.where(d[..., 1] > 0, d[..., 1], 1), np.inf)
    for j in range(len(prims)):
        t = _hit_prim(prims, j, o, d[..., 0], d[..., 1], d[..., 2])
        if t is not None:
            best = np.minimum(best, t)
    ref = np.where(np.isfinite(best), best * dz_cam, np.inf).astype(np.float32)
    assert np.array_equal(np.isfinite(ref), np.isfinite(depth))
    fin = np.isfinite(ref)
    assert np.allclose(depth[fin], ref[fin], rtol=1e-6)
    assert len(np.unique(obj)) > 10          # the view really contains many objects


def test_blur_and_jpeg_options():
    sc = orchard_scene(OrchardParams(n_trees_per_row=10), seed=2)
    rig = simcache.rig("example", simcache.SMALL)
    base = render_pair(rig, sc, CameraPose(), noise=False)
    blurred = render_pair(rig, sc, CameraPose(), noise=False, blur=1.5)
    jpeg = render_pair(rig, sc, CameraPose(), noise=False, jpeg_quality=40)

    def grad_energy(img):
        g = img.astype(float).mean(axis=2)
        return np.mean(np.abs(np.diff(g, axis=1)))

    assert grad_energy(blurred.left) < 0.7 * grad_energy(base.left)
    diff = np.abs(jpeg.left.astype(int) - base.left)
    assert 0.5 < diff.mean() < 10
    assert np.array_equal(jpeg.depth_left, base.depth_left)


def test_normalised_grid_needs_image_size():
    cam = simcache.rig().left.replace(image_size=None)
    with pytest.raises(ValidationError) as e:
        normalised_grid(cam, 1)
    assert e.value.field == "left.image_size"


def test_bayer_mosaic_option():
    sc = orchard_scene(OrchardParams(n_trees_per_row=10), seed=2)
    rig = simcache.rig("example", simcache.SMALL)
    base = render_pair(rig, sc, CameraPose(), noise=False)
    bay = render_pair(rig, sc, CameraPose(), noise=False, bayer=True)
    diff = np.abs(bay.left.astype(int) - base.left)
    assert 0.3 < diff.mean() < 8
    assert abs(bay.left.mean() - base.left.mean()) < 2.0        # demosaicing keeps the exposure


#: SHA-256 (first 16 hex) of left, right, depth and object map of small default-look renders, per
#: platform (see simcache.simd_platform). First recorded before sim/render.py was split into raycast /
#: shading / sensor (issue 12, on an AVX-512 machine whose exact builds were not noted): the split
#: and the default Look must leave every byte as it was. On an AVX2 machine two of the three
#: renders differ in a few pixels (float rounding of numpy's SIMD kernels), so the hashes are
#: kept per platform and the test skips on a platform nobody recorded; a change that alters the
#: images on purpose records new values and says why.
RENDER_SHA = {
    "numpy 2.4.6, OpenCV 5.1.0, no AVX-512": {
        ("example", 0): "f6b89d575a8c6080",
        ("cheap", 3): "22f7b215c2169f9d",
        ("example", 5): "33f7cd59edbdc181",
    },
}
RENDER_CASES = [("example", 0), ("cheap", 3), ("example", 5)]


@pytest.mark.parametrize("rig_name,seed", RENDER_CASES)
def test_default_look_renders_byte_identical(rig_name, seed):
    import hashlib

    recorded = RENDER_SHA.get(simcache.simd_platform())
    if recorded is None:
        pytest.skip(f"render hashes not recorded for {simcache.simd_platform()}")
    kw = {("example", 0): {}, ("cheap", 3): dict(light="strong", supersample=2, blur=0.7, jpeg_quality=80),
          ("example", 5): dict(light="low", bayer=True)}[(rig_name, seed)]
    size = (320, 180) if rig_name == "example" else (320, 240)
    rig = simcache.rig(rig_name, size)
    pose = CameraPose(pitch_deg=2.0, roll_deg=-1.0, yaw_deg=3.0)
    p = render_pair(rig, orchard_scene(OrchardParams(), seed=seed), pose, seed=seed, **kw)
    h = hashlib.sha256()
    for a in (p.left, p.right, p.depth_left, p.objects_left):
        h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest()[:16] == recorded[(rig_name, seed)]


# -- looks (issue 13): variety with exact truth ---------------------------------------------------
def _shaped_look():
    from stereoloc.sim.look import Look

    return Look(name="shaped", taper_per_m=(0.1, 0.3), lean_deg=8.0, ellipticity=(0.55, 0.8), bark_roughness=0.4,
                moss=0.4, bark_scale=1.5, bark_stretch=2.0, bark_contrast=1.4, grass_cover=0.3,
                sun_elevation_deg=12.0, sun_azimuth_deg=5.0, overcast=0.3, defocus_px=0.6, motion_px=2.0,
                noise_scale=1.5, jpeg_quality=80, gain_right=0.9, distortion_scale=0.8)


def test_sample_look_is_seeded_and_varied():
    from stereoloc.sim.look import DEFAULT_LOOK, Look, look_from_name, sample_look

    a = sample_look(np.random.default_rng(3))
    assert a == sample_look(np.random.default_rng(3))
    looks = [look_from_name("random", s) for s in range(12)]
    assert len({lk.bark_scale for lk in looks}) == 12 and not any(lk.is_default for lk in looks)
    # every varied quantity really varies across seeds
    for f in ("lean_deg", "sun_elevation_deg", "noise_scale", "gain_right", "distortion_scale", "weed_scale"):
        assert np.ptp([getattr(lk, f) for lk in looks]) > 0, f
    assert look_from_name("default", 5) is DEFAULT_LOOK and Look().is_default
    assert Look().texture_style is None and Look().orchard_params(OrchardParams()) == OrchardParams()


@pytest.mark.parametrize("field,value", [("lean_deg", 45.0), ("taper_per_m", (0.3, 0.1)), ("ellipticity", (0.1, 1.0)),
                                         ("vignetting", (0.2,)), ("bark_colour", (1.0, 1.0)), ("jpeg_quality", 0),
                                         ("sun_elevation_deg", 1.0), ("base_weed_fraction", 2.0)])
def test_look_validation(field, value):
    from stereoloc.sim.look import Look

    with pytest.raises(ValidationError) as e:
        Look(**{field: value})
    assert e.value.field == f"look.{field}"
    from stereoloc.sim.look import look_from_name

    with pytest.raises(ValidationError, match="'default' or 'random'"):
        look_from_name("pretty", 0)


def test_trunk_quadric_hits_and_normals():
    """A GEOM_TRUNK hit lies on the surface (F = 0, inside the height range) and its normal is
    the gradient of F (central differences), for a tapered, leaning, elliptic trunk."""
    from stereoloc.sim.raycast import _hit_trunk, _trunk_quadric, trunk_normals

    c, s, ext = np.array([0.2, 0.0, 5.0]), np.array([0.12, 1.6, 0.07]), np.array([0.08, -0.05, 0.25, 0.7])
    o = np.array([0.0, -1.0, 0.0])
    rng = np.random.default_rng(0)
    tgt = np.stack([rng.uniform(0.0, 0.4, 400), rng.uniform(-1.7, 0.0, 400), np.full(400, 5.0)], 1)
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = _hit_trunk(o, d[:, 0], d[:, 1], d[:, 2], c, s, ext)
    hit = np.isfinite(t)
    assert 50 < hit.sum() < 400
    P = o + t[hit, None] * d[hit]
    F = _trunk_quadric(P[:, 0], P[:, 1], P[:, 2], 0.0, 0.0, 0.0, c, s, ext)[2]
    assert np.abs(F).max() < 1e-9 and (P[:, 1] <= 0).all() and (P[:, 1] >= -s[1]).all()
    n = trunk_normals(P, c, s, ext)
    h = 1e-6
    g = np.stack([(_trunk_quadric(*(P + h * e).T, 0.0, 0.0, 0.0, c, s, ext)[2]
                   - _trunk_quadric(*(P - h * e).T, 0.0, 0.0, 0.0, c, s, ext)[2]) / (2 * h) for e in np.eye(3)], 1)
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    assert np.abs(n - g).max() < 1e-5
    assert (np.einsum("ij,ij->i", n, d[hit]) < 0).all()       # facing the camera


@pytest.fixture(scope="module")
def shaped_pair():
    look = _shaped_look()
    scene = orchard_scene(look.orchard_params(OrchardParams()), seed=4, look=look)
    return render_pair(simcache.rig("example", (640, 360)), scene, CameraPose(pitch_deg=3.0, yaw_deg=2.0),
                       noise=False, look=look, seed=4)


def test_shaped_trunks_truth_is_exact(shaped_pair):
    """Tapered, leaning, elliptic trunks: the front contact is on the trunk's section at the
    ground, on the line from the camera's foot point to the axis, and the left depth map sees
    the trunk's surface at the contact's pixel."""
    pair = shaped_pair
    scene = pair.scene
    assert all(not t.is_cylinder for t in scene.trunks)
    assert pair.rig.left.dist[0] == pytest.approx(0.8 * simcache.rig("example", (640, 360)).left.dist[0])
    T_alley_G = pair.pose.T_alley_G()
    n_checked = 0
    for t, tt in zip(scene.trunks, pair.truth):
        con_a = T_alley_G[:3, :3] @ np.array([tt.x_m, 0.0, tt.z_m]) + T_alley_G[:3, 3]
        # on the elliptic section at the ground
        cth, sth = np.cos(t.section_angle_rad), np.sin(t.section_angle_rad)
        dx, dz = con_a[0] - t.x_m, con_a[2] - t.z_m
        q1, q2 = cth * dx + sth * dz, -sth * dx + cth * dz
        assert (q1 / t.radius_m) ** 2 + (q2 / t.minor_radius_m) ** 2 == pytest.approx(1.0, abs=1e-9)
        # on the line from the foot point (G's origin) to the axis, in front of the axis
        ax = np.array([tt.axis_x_m, tt.axis_z_m])
        con = np.array([tt.x_m, tt.z_m])
        assert abs(ax[0] * con[1] - ax[1] * con[0]) < 1e-9 and np.linalg.norm(con) < np.linalg.norm(ax)
        assert np.isclose(np.linalg.norm(ax) - tt.radius_m, tt.distance_m)
        if tt.labelled:
            u, v = pair.rig.left.project(np.array([[tt.X_m, tt.Y_m, tt.Z_m]]))[0]
            iu, iv = int(round(u)), int(round(v))
            win = pair.depth_left[max(iv - 1, 0):iv + 2, max(iu - 1, 0):iu + 2]
            assert np.min(np.abs(win - tt.Z_m)) < DEPTH_REL_TOL * tt.Z_m, (tt.id, tt.Z_m, win)
            n_checked += 1
    assert n_checked >= 4


def test_shaped_look_changes_the_images_not_the_layout(shaped_pair):
    base = simcache.orchard_pair("example", 4, (640, 360), noise=False, pitch_deg=3.0, yaw_deg=2.0)
    look_scene, plain = shaped_pair.scene, base.scene
    assert [(t.x_m, t.z_m, t.radius_m) for t in look_scene.trunks] == [(t.x_m, t.z_m, t.radius_m)
                                                                        for t in plain.trunks]
    assert np.abs(shaped_pair.left.astype(int) - base.left.astype(int)).mean() > 5


def test_cli_orchard_look_random(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "stereoloc", "sim", "orchard", "--rig", "cheap", "--size", "160x120",
                        "--look", "random", "--seed", "7", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "look random-7" in r.stdout and (out / "truth.csv").exists()
