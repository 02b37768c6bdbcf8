"""Rendering orchard stereo pairs with exact per-trunk truth."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..detection import Detection
from ..errors import ValidationError
from ..frames import contact_from_axis, invert_T, transform_points
from ..rig import StereoRig
from . import render as rd
from .scenes import CameraPose, Scene
from .textures import noise_tables

__all__ = ["RenderedTrunk", "TrunkTruth", "RenderedPair", "render_pair", "scene_prims", "LABEL_MIN_BOX_PX",
           "LABEL_MAX_DISTANCE_M", "LABEL_MIN_VISIBLE", "TRUTH_COLUMNS"]

#: The "a person would box it" rule: contact visible, at least this share of the lower trunk
#: visible, a box at least this tall, within this distance of the camera's foot point.
LABEL_MIN_VISIBLE = 0.5
LABEL_MIN_BOX_PX = 12
LABEL_MAX_DISTANCE_M = 12.0
#: the lower trunk (what the box covers) ends at the canopy's underside, at most this high
LOWER_TRUNK_MAX_M = 1.0

TRUTH_COLUMNS = ("id", "row", "axis_x_m", "axis_z_m", "radius_m", "x_m", "z_m", "X_m", "Y_m", "Z_m",
                 "distance_m", "xmin", "ymin", "xmax", "ymax", "visible_fraction", "truncated", "labelled")


@dataclass(frozen=True)
class RenderedTrunk:
    """The truth of one trunk of a rendered pair (the columns of truth.csv).

    Named like :class:`RenderedPair` (and unlike the evaluation's :class:`~stereoloc.evaluation.
    TruthTrunk`, a surveyed reference point: a different value); ``TrunkTruth`` is its name
    before 0.2.0, kept as a deprecated alias.

    ``axis_x_m, axis_z_m``: the trunk's centre on the ground in G; ``radius_m``: the distance
    from that centre to the trunk's surface at the ground towards the camera's foot point (the
    radius; for an elliptic section, its radius in that direction); ``x_m, z_m``: the front
    ground-contact point in G (docs/conventions.md); ``X_m, Y_m, Z_m``: the same point in the
    left camera frame; ``distance_m = sqrt(x^2 + z^2)``; ``box``: the tight inclusive box of
    the visible lower trunk in the original left image (None when no pixel of it is visible);
    ``visible_fraction``: visible / unoccluded pixels of the lower trunk inside the frame (NaN
    when it is not in the frame); ``truncated``: the box touches the image border;
    ``labelled``: a person would box it (see LABEL_*).
    """

    id: int
    row: str
    axis_x_m: float
    axis_z_m: float
    radius_m: float
    x_m: float
    z_m: float
    X_m: float
    Y_m: float
    Z_m: float
    distance_m: float
    box: Detection | None
    visible_fraction: float
    truncated: bool
    labelled: bool
    contact_visible: bool = False

    def as_row(self) -> dict:
        b = self.box
        nan = float("nan")
        return {"id": self.id, "row": self.row, "axis_x_m": self.axis_x_m, "axis_z_m": self.axis_z_m,
                "radius_m": self.radius_m, "x_m": self.x_m, "z_m": self.z_m, "X_m": self.X_m,
                "Y_m": self.Y_m, "Z_m": self.Z_m, "distance_m": self.distance_m,
                "xmin": b.xmin if b else nan, "ymin": b.ymin if b else nan,
                "xmax": b.xmax if b else nan, "ymax": b.ymax if b else nan,
                "visible_fraction": self.visible_fraction, "truncated": int(self.truncated),
                "labelled": int(self.labelled)}


#: Deprecated alias (before 0.2.0) of :class:`RenderedTrunk`; removed in 0.3.0.
TrunkTruth = RenderedTrunk


@dataclass(frozen=True, eq=False)
class RenderedPair:
    """A rendered stereo pair and its truth.

    left, right : (H, W, 3) uint8 BGR, original (distorted) images
    depth_left : (H, W) float32, Z (metres) in the left camera frame of the surface seen by
        each left pixel's centre ray; inf where nothing (sky, far tree line)
    truth : tuple of RenderedTrunk, in scene order
    rig : the true rig, with ``mount`` set from the pose
    pose : the CameraPose of the left camera in the alley
    """

    left: np.ndarray
    right: np.ndarray
    depth_left: np.ndarray
    truth: tuple
    rig: StereoRig
    pose: CameraPose
    scene: Scene | None = None
    light: str = "moderate"
    supersample: int = 1
    seed: int = 0
    objects_left: np.ndarray | None = None

    def labelled_truth(self) -> list[RenderedTrunk]:
        return [t for t in self.truth if t.labelled]

    def labelled_boxes(self) -> list[Detection]:
        return [t.box for t in self.truth if t.labelled]


def scene_prims(scene: Scene):
    """The scene as flat primitive arrays; also the primitive index of each trunk."""
    items = []
    trunk_prim = []
    for t in scene.trunks:
        trunk_prim.append(len(items))
        if t.is_cylinder:
            items.append(dict(geom=rd.GEOM_CYL, mat=rd.MAT_BARK, c=(t.x_m, 0.0, t.z_m),
                              s=(t.radius_m, t.top_m, t.radius_m), tint=t.tint, caster=True))
        else:
            b = t.radius_m if t.minor_radius_m is None else t.minor_radius_m
            items.append(dict(geom=rd.GEOM_TRUNK, mat=rd.MAT_BARK, c=(t.x_m, 0.0, t.z_m),
                              s=(t.radius_m, t.top_m, b), tint=t.tint, caster=True,
                              ext=(t.lean_x, t.lean_z, t.taper_per_m, t.section_angle_rad)))
    for s in scene.stakes:
        items.append(dict(geom=rd.GEOM_CYL, mat=rd.MAT_WOOD, c=(s.x_m, 0.0, s.z_m),
                          s=(s.radius_m, s.top_m, s.radius_m), tint=s.tint, caster=True))
    for e in scene.canopies:
        items.append(dict(geom=rd.GEOM_ELL, mat=rd.MAT_LEAF, c=e.center_m, s=e.semi_axes_m, tint=e.tint,
                          caster=True))
    for e in scene.clutter:
        mat = rd.MAT_WEED if e.kind == "weed" else rd.MAT_STONE
        items.append(dict(geom=rd.GEOM_ELL, mat=mat, c=e.center_m, s=e.semi_axes_m, tint=e.tint,
                          caster=False))
    return rd.Prims.build(items), trunk_prim


def _check_render_args(rig, light, supersample, blur, jpeg_quality):
    if not isinstance(rig, StereoRig):
        raise ValidationError("must be a StereoRig", field="rig")
    if rig.image_size is None:
        raise ValidationError("the rig has no image size", field="rig.image_size")
    if light not in rd.LIGHTS:
        raise ValidationError(f"must be one of {', '.join(rd.LIGHTS)}, got {light!r}", field="light")
    if isinstance(supersample, bool) or not float(supersample).is_integer() or not 1 <= int(supersample) <= 8:
        raise ValidationError(f"must be an integer in [1, 8], got {supersample!r}", field="supersample")
    if not (np.isfinite(blur) and 0 <= blur <= 20):
        raise ValidationError(f"must be in [0, 20] px, got {blur!r}", field="blur")
    if jpeg_quality is not None and not (1 <= int(jpeg_quality) <= 100):
        raise ValidationError(f"must be in [1, 100], got {jpeg_quality!r}", field="jpeg_quality")


def render_pair(rig: StereoRig, scene: Scene, pose: CameraPose = CameraPose(), *, light: str = "moderate",
                supersample: int = 1, noise: bool = True, blur: float = 0.0,
                jpeg_quality: int | None = None, seed: int = 0, shadows: bool = True,
                bayer: bool = False, look=None) -> RenderedPair:
    """Render the left and right images of ``scene`` seen from ``pose`` with ``rig``.

    Parameters
    ----------
    rig : StereoRig with image size (its mount is replaced by the pose's)
    scene : from :func:`stereoloc.sim.orchard_scene`
    pose : CameraPose of the LEFT camera in the alley
    light : "low", "moderate" or "strong" (strong clips highlights)
    supersample : N -> N x N samples per pixel, averaged in linear radiance
    noise : sensor noise (independent in the two cameras)
    blur : Gaussian lens blur, sigma in pixels (0 = none)
    jpeg_quality : JPEG-compress both images at this quality (None = lossless)
    seed : seed of the sensor noise (the scene has its own seed)
    shadows : cast sun shadows (off only to study their effect)
    bayer : pass each image through an RGGB Bayer mosaic and bilinear demosaicing
    look : a :class:`stereoloc.sim.look.Look` (default: the scene's, else the original look):
        light, sensors, textures and lens; its defocus adds to ``blur``, its JPEG quality
        applies when ``jpeg_quality`` is None. The pair's ``rig`` is the rig rendered with.
    """
    from .look import DEFAULT_LOOK

    _check_render_args(rig, light, supersample, blur, jpeg_quality)
    look = look if look is not None else (scene.look if scene.look is not None else DEFAULT_LOOK)
    ss = int(supersample)
    lp = look.light_preset(rd.LIGHTS[light])
    rig = look.lens_rig(rig).replace(mount=pose.mount())
    T_alley_left = pose.T_alley_cam()
    T_alley_right = T_alley_left @ rig.T_left_right
    prims, trunk_prim = scene_prims(scene)
    tables = noise_tables(scene.texture_seed)
    sun_az = scene.sun_azimuth_deg if look.sun_azimuth_deg is None else look.sun_azimuth_deg
    ctx = rd.shading_context(prims, lp, sun_az, tables, row_x_m=scene.row_x_m, shadows=shadows,
                             style=look.texture_style)
    track = {trunk_prim[i]: min(t.height_m, LOWER_TRUNK_MAX_M) for i, t in enumerate(scene.trunks)}
    if ss == 1:
        rad_l, depth, obj, stats = rd.trace(rig.left, T_alley_left, prims, ss=1, shade=ctx, track=track)
    else:
        rad_l, _, _, _ = rd.trace(rig.left, T_alley_left, prims, ss=ss, shade=ctx)
        _, depth, obj, stats = rd.trace(rig.left, T_alley_left, prims, ss=1, track=track)
    rad_r, _, _, _ = rd.trace(rig.right, T_alley_right, prims, ss=ss, shade=ctx)
    ss_seq = np.random.SeedSequence([int(seed), 0x5E45])
    rng_l, rng_r = (np.random.default_rng(s) for s in ss_seq.spawn(2))
    sensor_l, sensor_r = look.sensors()
    kw = dict(noise=noise, blur=blur + look.defocus_px, bayer=bayer,
              jpeg_quality=jpeg_quality if jpeg_quality is not None else look.jpeg_quality)
    if look.motion_px > 0 or look.noise_scale != 1.0:
        kw.update(motion_px=look.motion_px, motion_angle_deg=look.motion_angle_deg, noise_scale=look.noise_scale)
    left = rd.expose(rd.downsample(rad_l, ss), rig.left, sensor_l, lp, rng=rng_l, **kw)
    right = rd.expose(rd.downsample(rad_r, ss), rig.right, sensor_r, lp, rng=rng_r, **kw)
    truth = _truth(rig, scene, pose, prims, trunk_prim, stats, T_alley_left)
    return RenderedPair(left=left, right=right, depth_left=depth, truth=truth, rig=rig, pose=pose,
                        scene=scene, light=light, supersample=ss, seed=int(seed), objects_left=obj)


def _truth(rig, scene, pose, prims, trunk_prim, stats, T_alley_left):
    W, H = rig.image_size.as_tuple()
    T_G_alley = invert_T(pose.T_alley_G())
    T_left_G = invert_T(pose.T_G_cam())
    n = len(scene.trunks)
    if n == 0:
        return ()
    ax_alley = np.array([[t.x_m, 0.0, t.z_m] for t in scene.trunks])
    ax_g = transform_points(T_G_alley, ax_alley)
    # the section's radius on the line from the camera's foot point to the axis (a circle's
    # radius; an ellipse's radius in that direction): the front contact is exact for both
    foot_alley = pose.T_alley_G()[:3, 3]
    toward = ax_alley[:, [0, 2]] - foot_alley[[0, 2]]
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    r = np.array([t.radius_towards(*toward[i]) for i, t in enumerate(scene.trunks)])
    con_xz = contact_from_axis(ax_g[:, [0, 2]], r)
    con_g = np.stack([con_xz[:, 0], np.zeros(n), con_xz[:, 1]], 1)
    con_cam = transform_points(T_left_G, con_g)
    con_alley = transform_points(pose.T_alley_G(), con_g)
    # contact visibility: the ray to the contact point meets no other object first
    o = T_alley_left[:3, 3]
    vec = con_alley - o
    dist = np.linalg.norm(vec, axis=1)
    d = vec / dist[:, None]
    first = np.full(n, np.inf)
    for j in range(len(prims)):
        t = rd._hit_prim(prims, j, o, d[:, 0], d[:, 1], d[:, 2])
        if t is None:
            continue
        t = np.where(np.array(trunk_prim) == j, np.inf, t)
        first = np.minimum(first, t)
    uv = rig.left.project(np.where(con_cam[:, 2:3] > 0, con_cam, np.nan))
    in_frame = (con_cam[:, 2] > 0) & np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -0.5) \
        & (uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)
    contact_visible = in_frame & (first >= dist * (1 - 1e-9) - 1e-6)
    out = []
    for i, t in enumerate(scene.trunks):
        j = trunk_prim[i]
        nf, nv, b = stats.n_free[j], stats.n_visible[j], stats.box[j]
        vf = nv / nf if nf > 0 else float("nan")
        box = None if b is None else Detection(b[0], b[1], b[2], b[3], class_name="trunk")
        trunc = bool(b is not None and (b[0] <= 0 or b[1] <= 0 or b[2] >= W - 1 or b[3] >= H - 1))
        distance = float(np.hypot(con_xz[i, 0], con_xz[i, 1]))
        labelled = bool(contact_visible[i] and box is not None and vf >= LABEL_MIN_VISIBLE
                        and box.height_px >= LABEL_MIN_BOX_PX and distance <= LABEL_MAX_DISTANCE_M)
        out.append(RenderedTrunk(id=t.id, row=t.row, axis_x_m=float(ax_g[i, 0]), axis_z_m=float(ax_g[i, 2]),
                              radius_m=float(r[i]), x_m=float(con_xz[i, 0]), z_m=float(con_xz[i, 1]),
                              X_m=float(con_cam[i, 0]), Y_m=float(con_cam[i, 1]), Z_m=float(con_cam[i, 2]),
                              distance_m=distance, box=box, visible_fraction=float(vf), truncated=trunc,
                              labelled=labelled, contact_visible=bool(contact_visible[i])))
    return tuple(out)
