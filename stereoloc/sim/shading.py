"""Shading: sun and sky, shadows, ambient occlusion, surface albedos (texture sampling).

Lambert with a sun and a hemispherical ambient term; hard shadows of trunks, stakes and
canopies (with light gaps through the foliage) are found with shadow rays, culled by
projecting the casters along the sun direction. Albedos come from the procedural textures
(:mod:`stereoloc.sim.textures`, functions of the world point) and, for calibration boards,
from the board's print filtered over the sample's footprint. Radiance is linear.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import textures as tx
from .raycast import (GEOM_CYL, GEOM_ELL, GEOM_TRUNK, GROUND, MAT_BARK, MAT_BOARD, MAT_LEAF, MAT_STONE, MAT_WALL,
                      MAT_WEED, MAT_WOOD, Prims, _shadow_cyl, _shadow_ell, _shadow_trunk, bent_normals,
                      print_from_bent, trunk_normals)

__all__ = ["LightPreset", "LIGHTS", "sun_direction", "shading_context", "shade"]

F32 = np.float32

#: trunks darken the ambient light on the ground within this distance of their surface, metres
AO_RADIUS_M = 0.25
#: share of the sky a canopy hides from the ground below it
CANOPY_SKY_OCCLUSION = 0.55
#: haze: radiance fades to the sky colour over this distance, metres
HAZE_M = 350.0


@dataclass(frozen=True)
class LightPreset:
    """Sun and sky for one light level. Irradiances are relative (moderate sun = 1)."""

    name: str
    sun_elevation_deg: float
    sun_irradiance: float
    ambient: float
    sky_radiance: float
    exposure: float          # linear radiance -> fraction of full scale
    shot_noise: float        # variance per unit signal (fraction of full scale)
    read_noise: float        # standard deviation, fraction of full scale


LIGHTS = {
    "low": LightPreset("low", 14.0, 0.45, 0.30, 0.22, 2.4, 2.0e-3, 4.0e-3),
    "moderate": LightPreset("moderate", 38.0, 1.0, 0.40, 0.36, 2.2, 6.0e-4, 1.6e-3),
    "strong": LightPreset("strong", 62.0, 1.9, 0.50, 0.75, 2.2, 4.0e-4, 1.2e-3),
}


# -- shading ----------------------------------------------------------------------------------
def sun_direction(light: LightPreset, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun in the alley frame (y down, so its y is negative)."""
    e, a = np.radians(light.sun_elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)])


def _shadow_factor(ctx, prims, P, n, own):
    """Fraction (N,) of sunlight reaching points ``P`` (N, 3) with normals ``n``."""
    L = ctx["sun"]
    vis = np.ones(len(P), F32)
    casters = ctx["casters"]
    if len(P) == 0 or len(casters) == 0:
        return vis
    Po = P + n * 2e-3
    # oblique projection along the sun onto y = 0: a point can only be shadowed by a caster
    # whose projected bounds contain its own projection
    f = Po[:, 1] / L[1]
    qx = Po[:, 0] - f * L[0]
    qz = Po[:, 2] - f * L[2]
    order = np.argsort(qz, kind="stable")
    qz_s = qz[order]
    qbox = ctx["qbox"]
    tables = ctx["tables"]
    for k, j in enumerate(casters):
        i0, i1 = np.searchsorted(qz_s, [qbox[k, 2], qbox[k, 3]])
        if i1 <= i0:
            continue
        idx = order[i0:i1]
        idx = idx[(qx[idx] >= qbox[k, 0]) & (qx[idx] <= qbox[k, 1]) & (own[idx] != j + 1)]
        if len(idx) == 0:
            continue
        if prims.geom[j] == GEOM_CYL:
            hit, _ = _shadow_cyl(Po[idx], L, prims.c[j], prims.s[j])
            vis[idx[hit]] = 0.0
        elif prims.geom[j] == GEOM_TRUNK:
            hit, _ = _shadow_trunk(Po[idx], L, prims.c[j], prims.s[j], prims.ext[j])
            vis[idx[hit]] = 0.0
        else:
            hit, entry = _shadow_ell(Po[idx], L, prims.c[j], prims.s[j])
            if hit.any():
                e = entry[hit].astype(F32)
                gaps = tx.fbm3(e[:, 0], e[:, 1], e[:, 2], tables, wavelength_m=0.25, octaves=3, first=11)
                trans = F32(0.75) * tx._smoothstep(0.45, 0.8, gaps)
                vis[idx[hit]] *= trans
    return vis


def _ground_ambient(ctx, prims, P):
    """Ambient factor (N,) of ground points ``P`` (N, 3): the sky hidden by canopies right
    above, and the darkening near a trunk's base (a crude ambient occlusion)."""
    f = np.ones(len(P), F32)
    order = np.argsort(P[:, 2], kind="stable")
    zs = P[order, 2]
    for k, j in enumerate(ctx["occ"]):
        x0, x1, z0, z1 = ctx["obox"][k]
        i0, i1 = np.searchsorted(zs, [z0, z1])
        if i1 <= i0:
            continue
        idx = order[i0:i1]
        idx = idx[(P[idx, 0] >= x0) & (P[idx, 0] <= x1)]
        if len(idx) == 0:
            continue
        c, s = prims.c[j], prims.s[j]
        if prims.mat[j] == MAT_LEAF:
            inside = ((P[idx, 0] - c[0]) / s[0]) ** 2 + ((P[idx, 2] - c[2]) / s[2]) ** 2 < 1.0
            f[idx[inside]] *= F32(1.0 - CANOPY_SKY_OCCLUSION)
        else:
            d = np.hypot(P[idx, 0] - c[0], P[idx, 2] - c[2]) - s[0]
            t = np.clip(d / AO_RADIUS_M, 0.0, 1.0)
            f[idx] *= (F32(0.45) + F32(0.55) * (t * (2.0 - t))).astype(F32)
    return f


def shading_context(prims: Prims, light: LightPreset, sun_azimuth_deg: float, tables, *,
                    row_x_m=(-1.5, 1.5), shadows: bool = True, ground_kind: str = "orchard", style=None):
    """The shading context of one render: sun direction, shadow casters and their culling boxes,
    ambient occluders, noise tables; ``style`` (a Look, None = the default) for the textures."""
    L = sun_direction(light, sun_azimuth_deg)
    casters = np.nonzero(prims.caster)[0] if shadows else np.zeros(0, int)
    qbox = np.zeros((len(casters), 4))
    for k, j in enumerate(casters):
        lo, hi = prims.lo[j], prims.hi[j]
        cs = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        f = cs[:, 1] / L[1]
        qx = cs[:, 0] - f * L[0]
        qz = cs[:, 2] - f * L[2]
        qbox[k] = (qx.min() - 1e-3, qx.max() + 1e-3, qz.min() - 1e-3, qz.max() + 1e-3)
    # ambient occluders of the ground: canopies overhead (sky hidden) and trunk bases
    # (contact darkening); their ground footprints, widened by the darkening radius
    occ = np.nonzero(prims.caster & ((prims.mat == MAT_LEAF) | (prims.mat == MAT_BARK)))[0] if shadows \
        else np.zeros(0, int)
    obox = np.array([(prims.lo[j, 0] - AO_RADIUS_M, prims.hi[j, 0] + AO_RADIUS_M,
                      prims.lo[j, 2] - AO_RADIUS_M, prims.hi[j, 2] + AO_RADIUS_M) for j in occ]).reshape(-1, 4)
    return {"sun": L, "light": light, "casters": casters, "qbox": qbox, "tables": tables, "occ": occ, "obox": obox,
            "row_x_m": row_x_m, "ground_kind": ground_kind, "style": style,
            "bark_roughness": 0.0 if style is None else float(style.bark_roughness)}


def shade(ctx, prims, o, dx, dy, dz, tb, ob, cam, ss):
    """Linear RGB radiance (h, w, 3) of one band of rays: directions ``dx, dy, dz`` (h, w) from
    ``o``, hit distances ``tb`` and object codes ``ob`` (:func:`stereoloc.sim.raycast.trace`)."""
    light = ctx["light"]
    tables = ctx["tables"]
    L = ctx["sun"]
    shape = dx.shape
    obf = ob.reshape(-1)
    tf = tb.reshape(-1)
    D = np.stack([dx.reshape(-1), dy.reshape(-1), dz.reshape(-1)], axis=1)
    sky_rgb = np.array((0.62, 0.72, 0.92)) * light.sky_radiance
    tree_rgb = np.array((0.05, 0.08, 0.035)) * (light.ambient + 0.5 * light.sun_irradiance)
    res = np.zeros((len(obf), 3), F32)
    bg = np.nonzero(obf < 0)[0]
    if len(bg):
        res[bg] = tx.background_radiance(D[bg], tables, sky_rgb, tree_rgb)
    hit = np.nonzero(obf >= 0)[0]
    if len(hit) == 0:
        return res.reshape(shape + (3,))
    oh = obf[hit]
    kind = np.where(oh == GROUND, -1, prims.mat[np.maximum(oh - 1, 0)])
    # group the hits by material once: every material then works on a contiguous slice
    order = np.argsort(kind, kind="stable")
    hit, oh, kind = hit[order], oh[order], kind[order]
    Dh = D[hit]
    th = tf[hit]
    Ph = o + Dh * th[:, None]
    pix_rad = 1.0 / (cam.fx_px * ss)
    n = np.zeros_like(Ph)
    alb = np.zeros((len(hit), 3), F32)
    mats, starts = np.unique(kind, return_index=True)
    ends = np.append(starts[1:], len(kind))
    ground_sl = None
    for mat, a, b in zip(mats, starts, ends):
        sl = slice(int(a), int(b))
        Pm = Ph[sl]
        Dm = Dh[sl]
        if mat == -1:
            ground_sl = sl
            n[sl] = (0.0, -1.0, 0.0)
            cosi = np.maximum(np.abs(Dm[:, 1]), 0.05)
            fp = (th[sl] * pix_rad / cosi).astype(F32)
            if ctx["ground_kind"] == "orchard":
                alb[sl] = tx.ground_albedo(Pm[:, 0], Pm[:, 2], tables, fp, row_x_m=ctx["row_x_m"],
                                           style=ctx.get("style"))
            else:
                alb[sl] = tx.plain_albedo(Pm[:, 0], Pm[:, 2], tables, fp, np.array((0.9, 0.85, 0.8), F32))
            continue
        j = oh[sl] - 1
        nn = _surface_normals(prims, j, Pm, Dm)
        rough = ctx.get("bark_roughness", 0.0)
        if mat == MAT_BARK and rough > 0:
            nn = _roughen(nn, Pm, tables, rough)
        n[sl] = nn
        cosi = np.maximum(np.abs(np.einsum("ij,ij->i", nn, Dm)), 0.1)
        fp = (th[sl] * pix_rad / cosi).astype(F32)
        tint = prims.tint[j].astype(F32)
        x, y, z = Pm[:, 0], Pm[:, 1], Pm[:, 2]
        if mat == MAT_BARK:
            alb[sl] = tx.bark_albedo(x, y, z, tables, fp, tint, style=ctx.get("style"))
        elif mat == MAT_WOOD:
            alb[sl] = tx.wood_albedo(x, y, z, tables, fp, tint)
        elif mat == MAT_LEAF:
            alb[sl] = tx.leaf_albedo(x, y, z, tables, fp, tint, style=ctx.get("style"))
        elif mat == MAT_WEED:
            alb[sl] = tx.weed_albedo(x, y, z, tables, fp, tint)
        elif mat == MAT_STONE:
            alb[sl] = tx.stone_albedo(x, y, z, tables, fp, tint)
        elif mat == MAT_WALL:
            alb[sl] = tx.plain_albedo(x + z, y, tables, fp, tint, wavelength_m=0.25)
        elif mat == MAT_BOARD:
            alb[sl] = _board_albedo(ctx, prims, j, Pm, Dm, th[sl], dx, dy, dz, hit[sl], shape)
    ndl = np.maximum(n @ L, 0.0).astype(F32)
    leaf = np.nonzero(mats == MAT_LEAF)[0]
    if len(leaf):
        sl = slice(int(starts[leaf[0]]), int(ends[leaf[0]]))
        P = Ph[sl].astype(F32)
        bump = tx.fbm3(P[:, 0], P[:, 1], P[:, 2], tables, wavelength_m=0.1, octaves=2, first=13)
        ndl[sl] = np.clip(ndl[sl] * (F32(0.7) + F32(0.5) * bump) + F32(0.1) * (bump + 1), 0, 1)
    sun_vis = _shadow_factor(ctx, prims, Ph, n, oh) if len(ctx["casters"]) else np.ones(len(Ph), F32)
    sky_w = (F32(0.6) + F32(0.4) * (-n[:, 1]).astype(F32))
    if ground_sl is not None and len(ctx["occ"]):
        sky_w[ground_sl] *= _ground_ambient(ctx, prims, Ph[ground_sl])
    irr = F32(light.ambient) * sky_w + F32(light.sun_irradiance) * ndl * sun_vis
    rad = alb * irr[:, None]
    haze = np.exp(-th / HAZE_M).astype(F32)[:, None]
    rad = rad * haze + (F32(1) - haze) * (sky_rgb.astype(F32) * F32(0.8))
    res[hit] = rad
    return res.reshape(shape + (3,))


def _surface_normals(prims, j: np.ndarray, P: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Unit surface normals (N, 3), alley frame, at the hits ``P`` (N, 3) of rays with directions
    ``D`` (N, 3) on primitives ``j`` (N,), all of one geometry (the hits are grouped by
    material, and a material has one geometry); a flat primitive's normal faces the ray."""
    c = prims.c[j]
    s = prims.s[j]
    geom = prims.geom[j[0]]
    if geom == GEOM_CYL:
        nn = np.stack([(P[:, 0] - c[:, 0]) / s[:, 0], np.zeros(len(P)), (P[:, 2] - c[:, 2]) / s[:, 0]], 1)
    elif geom == GEOM_ELL:
        nn = (P - c) / (s * s)
    elif geom == GEOM_TRUNK:
        nn = np.zeros_like(P)
        for jj in np.unique(j):
            m = j == jj
            nn[m] = trunk_normals(P[m], prims.c[jj], prims.s[jj], prims.ext[jj])
    else:
        nn = prims.R[j][:, :, 2].copy()
        if prims.bend is not None:
            nn = _bent_rect_normals(prims, j, P, nn)
        flip = np.einsum("ij,ij->i", nn, D) > 0
        nn[flip] *= -1
    nn /= np.linalg.norm(nn, axis=1, keepdims=True)
    return nn


def _bent_print(prims, jj: int, P: np.ndarray):
    """Print coordinates (bx, by) and bend angles of hits ``P`` (M, 3, alley frame) on the bent
    rectangle ``jj``."""
    Pb = (P - prims.c[jj]) @ prims.R[jj]          # alley -> the rectangle's frame
    return print_from_bent(Pb, prims.bend[jj])


def _bent_rect_normals(prims, j: np.ndarray, P: np.ndarray, nn: np.ndarray, print_xy=None) -> np.ndarray:
    """``nn`` (N, 3) with the hits on bent rectangles given their surface's local normal; with
    ``print_xy`` = (bx, by) (N,) arrays, those hits' print coordinates are written there too."""
    nn = nn.copy()
    for jj in np.unique(j):
        if prims.bent(int(jj)):
            m = j == jj
            bx, by, phi = _bent_print(prims, int(jj), P[m])
            nn[m] = bent_normals(phi, prims.bend[jj]) @ prims.R[jj].T
            if print_xy is not None:
                print_xy[0][m], print_xy[1][m] = bx, by
    return nn


def _roughen(n, P, tables, amount):
    """Bark relief as a normal perturbation (the silhouette stays the exact surface, so the
    truth does not move): three noise fields tilt the normal by up to ~``amount`` rad."""
    P = P.astype(F32)
    g = np.stack([tx.fbm3(P[:, 0], P[:, 1], P[:, 2], tables, wavelength_m=0.03, octaves=2,
                          stretch=(1.0, 4.0, 1.0), first=k) for k in (1, 4, 7)], 1).astype(float)
    g -= np.einsum("ij,ij->i", g, n)[:, None] * n
    out = n + amount * g
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _board_albedo(ctx, prims, j, P, D, t, dx, dy, dz, flat_idx, shape):
    """Albedo of board hits: chessboard squares filtered analytically over the sample's
    footprint, or a ChArUco image sampled with trilinear mip-mapping."""
    R = prims.R[j]                           # (M, 3, 3)
    c = prims.c[j]
    rel = P - c
    bx = np.einsum("ij,ij->i", rel, R[:, :, 0])
    by = np.einsum("ij,ij->i", rel, R[:, :, 1])
    # footprint: derivative of the hit point with respect to the sample grid
    gdx = [np.gradient(a, axis=ax).reshape(-1)[flat_idx] for ax in (1, 0) for a in (dx, dy, dz)]
    Du = np.stack(gdx[0:3], 1)
    Dv = np.stack(gdx[3:6], 1)
    nrm = R[:, :, 2]
    if prims.bend is not None:
        # a bent board: the print coordinates are lengths along the surface, the footprint is
        # taken on the local tangent plane
        nrm = _bent_rect_normals(prims, j, P, nrm, print_xy=(bx, by))
    dn = np.einsum("ij,ij->i", D, nrm)
    dn = np.where(np.abs(dn) < 1e-9, 1e-9, dn)

    def dP(dd):
        return t[:, None] * (dd - (np.einsum("ij,ij->i", dd, nrm) / dn)[:, None] * D)

    Pu, Pv = dP(Du), dP(Dv)
    wx = np.abs(np.einsum("ij,ij->i", Pu, R[:, :, 0])) + np.abs(np.einsum("ij,ij->i", Pv, R[:, :, 0]))
    wy = np.abs(np.einsum("ij,ij->i", Pu, R[:, :, 1])) + np.abs(np.einsum("ij,ij->i", Pv, R[:, :, 1]))
    wx = np.maximum(wx, 1e-7)
    wy = np.maximum(wy, 1e-7)
    info = prims.textures[int(prims.tex[j[0]])]
    white, black = info["white"], info["black"]
    if info["kind"] == "chessboard":
        s = info["square_m"]
        x0, x1, y0, y1 = info["area"]
        cover = 0.5 * (_box_ind(bx, wx, x0, x1) * _box_ind(by, wy, y0, y1)
                       + _box_wave(bx, wx, s, x0, x1) * _box_wave(by, wy, s, y0, y1))
        cover = np.clip(cover, 0.0, 1.0)
        a = white + (black - white) * cover
    else:
        a = white * _sample_mip(info, bx, by, np.maximum(wx, wy))
    return np.repeat(a.astype(F32)[:, None], 3, axis=1) * prims.tint[j].astype(F32)


def _tri(u):
    """Integral of the +-1 square wave of period 2 that is +1 on [0, 1)."""
    m = np.mod(u, 2.0)
    return np.where(m < 1.0, m, 2.0 - m)


def _wave_integral(x, s):
    # square wave s(x) = +1 where floor(x / s) is even; its integral is s * tri(x / s)
    return s * _tri(x / s)


def _box_wave(x, w, s, x0, x1):
    a = np.clip(x - w / 2, x0, x1)
    b = np.clip(x + w / 2, x0, x1)
    return (_wave_integral(b, s) - _wave_integral(a, s)) / w


def _box_ind(x, w, x0, x1):
    a = np.clip(x - w / 2, x0, x1)
    b = np.clip(x + w / 2, x0, x1)
    return (b - a) / w


def _sample_mip(info, bx, by, w_m):
    """Trilinear mip-mapped lookup of a board image (values in [0, 1])."""
    pyr = info["pyramid"]
    px_per_m = info["px_per_m"]
    u = (bx - info["origin_m"][0]) * px_per_m - 0.5
    v = (by - info["origin_m"][1]) * px_per_m - 0.5
    lev = np.clip(np.log2(np.maximum(w_m * px_per_m, 1e-6)), 0, len(pyr) - 1)
    l0 = np.floor(lev).astype(int)
    fr = lev - l0
    out = np.zeros(len(bx))
    for L in range(len(pyr)):
        use0 = l0 == L
        use1 = (l0 + 1 == L) & (fr > 0)
        sel = use0 | use1
        if not sel.any():
            continue
        img = pyr[L]
        sc = 2.0 ** L
        uu = (u[sel] + 0.5) / sc - 0.5
        vv = (v[sel] + 0.5) / sc - 0.5
        val = _bilinear(img, uu, vv)
        wgt = np.where(use0[sel], 1.0 - fr[sel], fr[sel])
        out[sel] += wgt * val
    # magnified binary print: re-sharpen the bilinear ramp to the sample's footprint
    fp_tex = w_m * px_per_m
    mag = fp_tex < 1.0
    out[mag] = np.clip((out[mag] - 0.5) / np.maximum(fp_tex[mag], 0.05) + 0.5, 0.0, 1.0)
    return out


def _bilinear(img, u, v):
    H, W = img.shape
    u = np.clip(u, 0, W - 1.000001)
    v = np.clip(v, 0, H - 1.000001)
    u0 = np.floor(u).astype(int)
    v0 = np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    flat = img.reshape(-1)
    i = v0 * W + u0
    a, b, c, d = flat[i], flat[i + 1], flat[i + W], flat[i + W + 1]
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv
