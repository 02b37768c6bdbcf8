"""Trunk boxes + an original stereo pair -> :class:`TrunkFix` values (the ``locate`` stage).

The orchestration of the trunk pipeline; every step is a function returning a frozen value:

1. each box, checked and clipped against the image, is mapped into the rectified left image
   (:func:`stereoloc.trunk_geometry.trunk_geometry` -> ``TrunkGeometry``; ``bad_box`` when it
   has no valid geometry);
2. its disparity at the contact row (``TrunkMatch``, with a ``reason`` when there is none) by the
   ``method``: the trunk-patch matcher (:func:`stereoloc.disparity.match_trunk`) or SGBM
   (:func:`stereoloc.disparity.band_disparity`, or the single pixel of ``naive``);
3. the ground-ray check (:func:`stereoloc.ground.ground_ray_check`) inflates the standard
   deviation of contacts that disagree with the ground;
4. the front-surface model (:func:`stereoloc.trunk_geometry.front_disparity`), triangulation in
   the rectified left frame, rotation into the left camera frame (``R1^T``) and the ground frame
   G (from the mount, or ``ground="auto"``: a plane fitted to ground disparity points of the
   pair), with standard deviations propagated by the Jacobian of the whole chain -> TrunkFix.

The positioning pixel is the bottom-midpoint ``((xmin + xmax) / 2, ymax)`` of each box in the
ORIGINAL left image (docs/conventions.md). Its disparity is never read from that one pixel (it
sits on the depth edge between trunk and ground): it is the disparity of the trunk's FRONT
SURFACE at the contact row, estimated from the trunk body just above the contact and carried
down to the contact row along the trunk (a vertical line in G, whose image and disparity slope
follow from the ground model), then corrected from the centre-band average depth to the front
surface with the trunk radius.

Methods (``method=``):

``match`` (default)
    The direct trunk-patch matcher, independent of SGBM (:mod:`stereoloc.disparity.trunk_match`):
    only a few small windows are resampled from the original images.
``band``
    SGBM disparity of the whole rectified frame; the same band's values, slope-corrected to the
    contact row, median with MAD rejection and a minimum count of valid pixels.
``band-roi``
    ``band`` with SGBM computed only in windows around the boxes (widened by the disparity range).
``naive``
    The seeds' baseline: full-frame SGBM (same preset) read at the single rectified
    bottom-midpoint pixel, without the front-surface model. Kept as the honest reference.

``TrunkFix``, ``FIELDS`` and ``STATUSES`` live in :mod:`stereoloc.fixes`, ``LocateOptions`` in
:mod:`stereoloc.locate_options`, ``ground_for_pair`` in
:mod:`stereoloc.ground` and ``point_cloud`` in :mod:`stereoloc.disparity`; they are re-exported
here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .detection import Detection
from .disparity import (TrunkMatch, band_disparity, compute_disparity,
                        disparity_window, match_trunk, point_cloud, sgbm_preset)
from .errors import LocalisationError, ValidationError
from .fixes import FIELDS, STATUSES, TrunkFix
from .locate_options import LocateOptions
from .frames import axis_from_contact
from .ground import GroundModel, ground_for_pair, ground_from_mount, ground_ray_check
from .rectification import Rectification, rectify
from .rig import Mount, StereoRig
from .trunk_geometry import (TrunkGeometry, band_grid, box_outline_px, edge_base_px, front_disparity,
                             trunk_geometry, trunk_slopes)

__all__ = ["TrunkFix", "LocateOptions", "METHODS", "DEFAULT_METHOD", "STATUSES", "FIELDS",
           "locate_pair", "ground_for_pair", "point_cloud"]

METHODS = ("match", "band", "band-roi", "naive")
DEFAULT_METHOD = "match"
_NAN = float("nan")


_DEFAULT_OPTIONS = LocateOptions()


@dataclass(frozen=True, slots=True)
class _Box:
    """A detection checked against the image: its original bottom-midpoint, its flags so far and
    its geometry in the rectified left image (None: ``bad_box``)."""

    det_id: int
    det: object
    u_px: float
    v_px: float
    flags: tuple
    geom: TrunkGeometry | None


def _boxes(rect, ground, dets, pair_flags, opts) -> list[_Box]:
    """Every detection as a :class:`_Box` (clipped to the image; mapped outlines in one batch)."""
    W, H = rect.size.as_tuple()
    checked = []                                # (det_id, box, u, v, flags) of the usable boxes
    out: list = [None] * len(dets)
    for k, det in enumerate(dets):
        if not isinstance(det, Detection) or det.is_degenerate or det.is_outside(W, H):
            out[k] = _Box(k, det, _NAN, _NAN, tuple(pair_flags), None)
            continue
        box, clipped = det.clipped(W, H)
        truncated = clipped or box.xmin <= 0 or box.xmax >= W - 1 or box.ymax >= H - 1
        u, v = box.bottom_mid_px
        checked.append((k, box, u, v, tuple(pair_flags) + (("truncated",) if truncated else ())))
    if checked:
        cam, pitch = rect.rig.left, (ground.pitch_deg if ground is not None else 0.0)
        outlines = [box_outline_px(u, box, edge_base_px(cam, box, u, pitch)) for _, box, u, _, _ in checked]
        mapped = rect.rect_from_original_left(np.concatenate(outlines))
        k0 = 0
        for (k, box, u, v, flags), o in zip(checked, outlines):
            geom = trunk_geometry(rect, ground, mapped[k0:k0 + len(o)], min_distance_m=opts.min_distance_m,
                                  max_distance_m=opts.max_distance_m)
            out[k] = _Box(k, box, u, v, flags, geom)
            k0 += len(o)
    return out


def _resolve_ground(rig, rect, left, right, detections, ground, mount, opts, flags):
    mount = mount if mount is not None else rig.mount
    if isinstance(ground, GroundModel):
        return ground
    if ground == "mount":
        return ground_from_mount(mount) if mount is not None else None
    if ground == "auto":
        try:
            return ground_for_pair(rect, left, right, mount=mount, detections=detections,
                                   preset=opts.preset, step_px=opts.ground_step_px)
        except LocalisationError:
            flags.append("ground_fit_failed")
            return ground_from_mount(mount) if mount is not None else None
    raise ValidationError(f"must be 'mount', 'auto' or a GroundModel, got {ground!r}", field="ground")


def locate_pair(rig: StereoRig, left: np.ndarray, right: np.ndarray, detections, *,
                method: str = DEFAULT_METHOD, ground="mount", rect: Rectification | None = None,
                image_name: str = "", mount: Mount | None = None,
                options: LocateOptions | None = None) -> list[TrunkFix]:
    """Locate every box of one ORIGINAL (unrectified) stereo pair.

    Parameters
    ----------
    rig : StereoRig
    left, right : (H, W[, 3]) uint8
        Original images (as the cameras deliver them), of the rig's size.
    detections : sequence of Detection
        Boxes in the original left image; one output row per box, in order (``det_id``).
    method : str
        One of :data:`METHODS`.
    ground : "mount", "auto" or GroundModel
        Where G comes from: ``mount`` (``mount=`` or ``rig.mount``; without one, x/z/distance
        are NaN and rows are flagged ``no_ground``) or ``auto`` (plane fitted to this pair).
    rect : Rectification, optional
        Default ``rectify(rig)`` (cached).
    image_name : str
        The ``image`` column.
    options : LocateOptions, optional

    Returns
    -------
    list of TrunkFix, one per detection (never dropped; ``status`` says what happened).

    Raises
    ------
    LocalisationError
        The images do not match the rig's size, or are not images.
    ValidationError
        Unknown method or ground option.
    """
    if method not in METHODS:
        raise ValidationError(f"unknown method {method!r}; choose from {', '.join(METHODS)}",
                              field="method")
    opts = options or _DEFAULT_OPTIONS
    rect = rect or rectify(rig)
    try:
        rect.check_images(left, right)
    except ValidationError as e:
        raise LocalisationError(e.message, field=e.field) from None
    pair_flags: list[str] = []
    dets = list(detections)
    g = _resolve_ground(rig, rect, left, right, dets, ground, mount, opts, pair_flags)
    if g is None:
        pair_flags.append("no_ground")
    boxes = _boxes(rect, g, dets, pair_flags, opts)
    live = [b for b in boxes if b.geom is not None]
    if method == "match":
        matches = _match_all(rect, left, right, g, live, opts)
    else:
        matches = _sgbm_all(rect, left, right, live, method, opts)
    naive = method == "naive"
    fronts = {}                  # det_id -> (front disparity, radius) of the measured trunks
    for b in live:
        m = matches[b.det_id]
        if math.isfinite(m.disparity_px):
            fronts[b.det_id] = ((m.disparity_px, _NAN) if naive
                                else front_disparity(rect, b.geom, m.disparity_px, opts.central_frac, g))
    sigmas = {k: (m.sigma_px, False) for k, m in matches.items()}
    rays = {}                    # det_id -> (d_ray, sigma_ray): the ground ray's own estimate
    if not naive and g is not None and opts.ground_check:
        # a box cut by the image's bottom edge has no contact row in the image: its ground ray
        # says nothing about its disparity
        H = rect.size.as_tuple()[1]
        cands = [b for b in live if b.det.ymax < H - 1]
        checked = ground_ray_check(
            rect, g, [b.geom.uc_px for b in cands], [fronts.get(b.det_id, (_NAN,))[0] for b in cands],
            [b.geom.d_ground_px for b in cands], [sigmas[b.det_id][0] for b in cands],
            box_sigma_px=opts.box_sigma_px, ground_sigma_m=opts.ground_sigma_m,
            min_trunks=opts.ground_check_min, model_min=opts.ground_model_min, chi=opts.ground_check_chi)
        sigmas.update((b.det_id, c[:2]) for b, c in zip(cands, checked) if b.det_id in fronts)
        if opts.ground_ray_fallback:
            rays = {b.det_id: c[2:] for b, c in zip(cands, checked) if math.isfinite(c[2])}
    return _fixes(rect, g, boxes, matches, fronts, sigmas, rays, naive, opts, image_name)


def _disparity_range(rect, opts) -> tuple[int, int]:
    """Integer disparity range (px) of the working distances."""
    fB = rect.fB_px_m
    d_hi = int(math.ceil(fB / opts.min_distance_m - rect.doffs_px)) + 1
    d_lo = max(int(math.floor(fB / opts.max_distance_m - rect.doffs_px)) - 1, -int(rect.doffs_px))
    return d_lo, d_hi


def _match_all(rect, left, right, g, live, opts) -> dict[int, TrunkMatch]:
    """The trunk-patch matcher on every trunk: first within ``prior_factor`` of the ground ray's
    depth (the whole range when that fails: the prior may be wrong, a wrong mount or a slope),
    then once more with the trunk's slopes at the measured depth if they moved."""
    d_lo, d_hi = _disparity_range(rect, opts)
    out = {}
    for b in live:
        geom = b.geom
        lo, hi = d_lo, d_hi
        if np.isfinite(geom.d_ground_px) and opts.prior_factor > 1:
            # the contact ray meets the ground at Z_g: search only Z_g / f .. Z_g * f
            Zg = float(rect.depth_from_disparity(geom.d_ground_px))
            lo = max(d_lo, int(math.floor(rect.disparity_from_depth(Zg * opts.prior_factor))) - 1)
            hi = min(d_hi, int(math.ceil(rect.disparity_from_depth(Zg / opts.prior_factor))) + 1)
            if hi - lo < 4:
                lo, hi = d_lo, d_hi
        m = match_trunk(rect, left, right, geom, opts, lo, hi)
        if not m.ok and (lo, hi) != (d_lo, d_hi):
            lo, hi = d_lo, d_hi
            m = match_trunk(rect, left, right, geom, opts, lo, hi)
        if m.ok:
            slopes = trunk_slopes(rect, g, geom.uc_px, geom.vc_px, m.disparity_px)
            if slopes is not None and (abs(slopes[1] - geom.slope_d) > 0.002
                                       or abs(slopes[0] - geom.slope_u) > 0.01):
                m2 = match_trunk(rect, left, right, geom.with_slopes(*slopes), opts, lo, hi)
                m = replace(m2, partly_occluded=m2.partly_occluded or m.partly_occluded)
        out[b.det_id] = m
    return out


def _sgbm_all(rect, left, right, live, method, opts) -> dict[int, TrunkMatch]:
    """The SGBM methods (``band``, ``band-roi``, ``naive``) on every trunk."""
    preset = opts.preset
    if preset is None:
        preset = sgbm_preset(rect.size, rect=rect, min_distance_m=opts.min_distance_m)
    out = {}
    if method in ("band", "naive"):
        W, H = rect.size.as_tuple()
        rl, rr = rect.rectify_images(left, right)
        disp = compute_disparity(rl, rr, preset)
        for b in live:
            if method == "band":
                out[b.det_id] = band_disparity(disp, b.geom, opts, block_size=preset.block_size)
                continue
            xi, yi = int(round(b.geom.uc_px)), int(round(b.geom.vc_px))
            if 0 <= xi < W and 0 <= yi < H and np.isfinite(disp[yi, xi]):
                out[b.det_id] = TrunkMatch(float(disp[yi, xi]), 0.5)
            else:
                out[b.det_id] = TrunkMatch.failed("few_valid")
        return out
    half = preset.block_size // 2 + 2           # band-roi: SGBM in a window around each band
    for b in live:
        xs, ys = band_grid(b.geom, opts, dense=True)
        x0 = int(math.floor(xs.min())) - half
        x1 = int(math.ceil(xs.max())) + half + 1
        y0 = int(math.floor(ys.min())) - half
        y1 = int(math.ceil(ys.max())) + half + 1
        xa = x0 - preset.max_disparity
        wl = rect.rectify_window(left, "left", xa, y0, x1, y1)
        wr = rect.rectify_window(right, "right", xa, y0, x1, y1)
        disp = disparity_window(wl, wr, preset)
        out[b.det_id] = band_disparity(disp, b.geom, opts, x_off=xa, y_off=y0, block_size=preset.block_size)
    return out


_JAC_STEPS = np.array([0.5, 0.5, 0.01])                       # (u px, v px, d px)
_JAC_OFFSETS = np.vstack([np.zeros(3), np.diag(_JAC_STEPS)])  # the contact + 3 perturbed copies


def _fixes(rect, g, boxes, matches, fronts, sigmas, rays, naive, opts, image_name) -> list[TrunkFix]:
    """TrunkFix rows of all trunks of a pair: the status of those without a position, the
    triangulation and its Jacobian for every measured trunk together (one batch). A trunk whose
    stereo disparity failed or is too uncertain takes the ground ray's estimate ``rays`` when
    that is precise enough (flag ``ground_ray``, beside the reason the stereo one failed)."""
    out: list = [None] * len(boxes)
    todo = []                                  # (box, base, flags, d, radius, sigma_d)
    for k, b in enumerate(boxes):
        score = b.det.score if isinstance(b.det, Detection) else _NAN
        base = dict(image=image_name, det_id=b.det_id, u_px=b.u_px, v_px=b.v_px, score=score,
                    disparity_px=_NAN, X_m=_NAN, Y_m=_NAN, Z_m=_NAN, x_m=_NAN, z_m=_NAN,
                    distance_m=_NAN, sigma_x_m=_NAN, sigma_z_m=_NAN, sigma_distance_m=_NAN,
                    diameter_m=_NAN, axis_x_m=_NAN, axis_z_m=_NAN)
        if b.geom is None:
            out[k] = TrunkFix(**base, status="bad_box", flags=";".join(b.flags))
            continue
        m = matches[b.det_id]
        flags = list(b.flags) + (["partly_occluded"] if m.partly_occluded else [])
        ray = rays.get(b.det_id)
        if ray is not None and not ray[1] <= opts.max_sigma_rel * (ray[0] + rect.doffs_px):
            ray = None
        if b.det_id not in fronts:
            why = flags + ([m.reason] if m.reason else [])
            if ray is not None:
                todo.append((k, b, base, why + ["ground_ray"], ray[0],
                             front_disparity(rect, b.geom, ray[0], opts.central_frac, g)[1], ray[1]))
            else:
                out[k] = TrunkFix(**base, status="no_depth", flags=";".join(why))
            continue
        d, radius = fronts[b.det_id]
        if not (math.isfinite(d) and d + rect.doffs_px > 0):
            out[k] = TrunkFix(**base, status="no_depth", flags=";".join(flags + ["non_positive"]))
            continue
        sigma_d, mismatch = sigmas[b.det_id]
        if sigma_d > opts.max_sigma_rel * (d + rect.doffs_px) and not naive:
            extra = ["uncertain"] + (["ground_mismatch"] if mismatch else [])
            if ray is not None:
                todo.append((k, b, base, flags + extra + ["ground_ray"], ray[0], radius, ray[1]))
            else:
                out[k] = TrunkFix(**base, status="no_depth", flags=";".join(flags + extra))
            continue
        if math.isfinite(radius) and not naive:
            Zf_ = float(rect.depth_from_disparity(d))
            sigma_d = math.hypot(sigma_d, opts.sigma_surface_frac * radius * rect.fB_px_m / Zf_ ** 2)
        todo.append((k, b, base, flags, d, radius, sigma_d))
    if todo:
        _positions(rect, g, todo, opts, out)
    for k, b in enumerate(boxes):
        f = out[k]
        m = matches.get(b.det_id) if b.geom is not None else None
        if m is not None and math.isfinite(m.column_offset_px) and "ground_ray" not in f.flag_set:
            off = _band_offset_m(rect, f.disparity_px, m.column_offset_px, f.distance_m)
            if math.isfinite(off):
                out[k] = replace(f, band_offset_m=off)
    return out


def _band_offset_m(rect, d_px: float, offset_px: float, distance_m: float) -> float:
    """How much farther (m) a contact at ``distance_m`` with disparity ``d_px`` is at
    ``d_px + offset_px`` (range is proportional to ``1 / (d + doffs)``); NaN when undefined."""
    den = d_px + offset_px + rect.doffs_px
    if not (math.isfinite(den) and den > 0 and math.isfinite(distance_m)):
        return _NAN
    return float(distance_m * ((d_px + rect.doffs_px) / den - 1.0))


def _positions(rect, g, todo, opts, out) -> None:
    """Fill ``out`` with the located TrunkFix of ``todo`` (see :func:`_fixes`)."""
    # every contact and three perturbed copies: Jacobian of (x, z, distance) w.r.t. (u, v, d) of
    # the rectified contact, by forward differences
    n = len(todo)
    uvd = (np.array([[b.geom.uc_px, b.geom.vc_px, d] for _, b, _, _, d, _, _ in todo])[:, None, :]
           + _JAC_OFFSETS[None]).reshape(-1, 3)
    P_cam = rect.left_from_rect(rect.points_from_disparity(uvd[:, :2], uvd[:, 2])).reshape(n, 4, 3)
    if g is not None:
        P_g = g.ground_from_cam(P_cam.reshape(-1, 3)).reshape(n, 4, 3)
    else:
        P_g = np.full((n, 4, 3), np.nan)
    xzd = np.stack([P_g[..., 0], P_g[..., 2], np.hypot(P_g[..., 0], P_g[..., 2])], axis=-1)  # (n, 4, 3)
    J = np.swapaxes((xzd[:, 1:] - xzd[:, :1]) / _JAC_STEPS[None, :, None], 1, 2)             # (n, 3 out, 3 in)
    sig_u = opts.box_sigma_px / math.sqrt(2.0)          # midpoint of two edges
    sig_v = opts.box_sigma_px
    var_in = np.array([[sig_u ** 2, sig_v ** 2, sd ** 2] for *_, sd in todo])                 # (n, 3)
    sig = np.sqrt(np.clip(np.einsum("nij,nj->ni", J * J, var_in), 0, None))                  # diag(J C J^T)
    radii = np.array([r for *_, r, _ in todo])
    with np.errstate(invalid="ignore", divide="ignore"):
        axes = axis_from_contact(np.stack([P_g[:, 0, 0], P_g[:, 0, 2]], axis=1), radii)
    pc, pg, dist = P_cam[:, 0].tolist(), P_g[:, 0].tolist(), xzd[:, 0, 2].tolist()
    sig_l, axes_l = sig.tolist(), axes.tolist()
    for i, (k, b, base, flags, d, radius, _) in enumerate(todo):
        p_cam, p_g = pc[i], pg[i]
        Z = float(p_cam[2])
        status = "ok" if opts.min_distance_m <= Z <= opts.max_distance_m else "out_of_range"
        has_r = math.isfinite(radius)
        ax = axes_l[i] if has_r and g is not None else (_NAN, _NAN)
        base.update(disparity_px=d, X_m=float(p_cam[0]), Y_m=float(p_cam[1]), Z_m=Z,
                    x_m=float(p_g[0]), z_m=float(p_g[2]), distance_m=float(dist[i]) if g is not None else _NAN,
                    sigma_x_m=float(sig_l[i][0]), sigma_z_m=float(sig_l[i][1]),
                    sigma_distance_m=float(sig_l[i][2]),
                    diameter_m=float(2 * radius) if has_r else _NAN,
                    axis_x_m=float(ax[0]), axis_z_m=float(ax[1]))
        if g is None:
            base.update(sigma_x_m=_NAN, sigma_z_m=_NAN, sigma_distance_m=_NAN)
        out[k] = TrunkFix(**base, status=status, flags=";".join(flags))
