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
    T = pair.rig.mount.T_ground_cam()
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


#: SHA-256 (first 16 hex) of left, right, depth and object map of small default-look renders,
#: recorded before sim/render.py was split into raycast / shading / sensor (issue 12): the split
#: and the default Look must leave every byte as it was. Tied to this numpy / OpenCV build; a
#: change that alters the images on purpose records new values and says why.
RENDER_SHA = {
    ("example", 0): "938ad754137f4c7e",
    ("cheap", 3): "22f7b215c2169f9d",
    ("example", 5): "7ef5bf421c35ad6a",
}


@pytest.mark.parametrize("rig_name,seed", list(RENDER_SHA))
def test_default_look_renders_byte_identical(rig_name, seed):
    import hashlib

    kw = {("example", 0): {}, ("cheap", 3): dict(light="strong", supersample=2, blur=0.7, jpeg_quality=80),
          ("example", 5): dict(light="low", bayer=True)}[(rig_name, seed)]
    size = (320, 180) if rig_name == "example" else (320, 240)
    rig = simcache.rig(rig_name, size)
    pose = CameraPose(pitch_deg=2.0, roll_deg=-1.0, yaw_deg=3.0)
    p = render_pair(rig, orchard_scene(OrchardParams(), seed=seed), pose, seed=seed, **kw)
    h = hashlib.sha256()
    for a in (p.left, p.right, p.depth_left, p.objects_left):
        h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest()[:16] == RENDER_SHA[(rig_name, seed)]
