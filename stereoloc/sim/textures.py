"""Procedural textures: functions of the 3D WORLD point (alley frame A, metres).

Because every albedo is a function of the point on the surface, the left and right views
see the same surface pattern (what stereo matching relies on), at the correct disparity.
Noise is value noise on a random lattice (seeded tables), summed over octaves (fBm). Each
octave is faded out where the pixel's footprint on the surface exceeds half its wavelength,
the way a camera integrates detail smaller than a pixel (a procedural mip-map); the
renderer's supersampling comes on top of that.

All arrays are float32; colours are linear RGB albedos in [0, 1].
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["NoiseTables", "noise_tables", "fbm2", "fbm3", "ground_albedo", "bark_albedo",
           "leaf_albedo", "weed_albedo", "stone_albedo", "wood_albedo", "plain_albedo", "background_radiance"]

_N2 = 256          # 2D lattice period (cells)
_N3 = 64           # 3D lattice period (cells)
F32 = np.float32


class NoiseTables:
    """Random lattice values in [-1, 1] for 2D and 3D value noise (one set per seed)."""

    def __init__(self, seed: int):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E57]))
        self.t2 = rng.uniform(-1.0, 1.0, _N2 * _N2).astype(F32)
        self.t3 = rng.uniform(-1.0, 1.0, _N3 ** 3).astype(F32)
        # per-octave rotations and offsets break the lattice's alignment between octaves
        self.angles = rng.uniform(0, 2 * np.pi, 16)
        self.offsets = rng.uniform(0, 1000.0, (16, 3))


@lru_cache(maxsize=8)
def noise_tables(seed: int) -> NoiseTables:
    return NoiseTables(seed)


def _fade(f):
    return f * f * f * (f * (f * F32(6) - F32(15)) + F32(10))


def _noise2(x, z, t2):
    xf = np.floor(x)
    zf = np.floor(z)
    fx = _fade(x - xf)
    fz = _fade(z - zf)
    xi = xf.astype(np.int32) & (_N2 - 1)
    zi = zf.astype(np.int32) & (_N2 - 1)
    x1 = (xi + 1) & (_N2 - 1)
    z0 = zi * _N2
    z1 = ((zi + 1) & (_N2 - 1)) * _N2
    a = np.take(t2, z0 + xi)
    b = np.take(t2, z0 + x1)
    c = np.take(t2, z1 + xi)
    d = np.take(t2, z1 + x1)
    ab = a + (b - a) * fx
    cd = c + (d - c) * fx
    return ab + (cd - ab) * fz


def _noise3(x, y, z, t3):
    xf, yf, zf = np.floor(x), np.floor(y), np.floor(z)
    fx, fy, fz = _fade(x - xf), _fade(y - yf), _fade(z - zf)
    m = _N3 - 1
    xi = xf.astype(np.int32) & m
    yi = yf.astype(np.int32) & m
    zi = zf.astype(np.int32) & m
    x1 = (xi + 1) & m
    y0 = yi * _N3
    y1 = ((yi + 1) & m) * _N3
    z0 = zi * (_N3 * _N3)
    z1 = ((zi + 1) & m) * (_N3 * _N3)

    def lerp_x(yy, zz):
        a = np.take(t3, zz + yy + xi)
        return a + (np.take(t3, zz + yy + x1) - a) * fx

    a0 = lerp_x(y0, z0)
    a1 = lerp_x(y1, z0)
    b0 = lerp_x(y0, z1)
    b1 = lerp_x(y1, z1)
    a = a0 + (a1 - a0) * fy
    b = b0 + (b1 - b0) * fy
    return a + (b - a) * fz


def _lod_weight(wavelength_m, footprint_m):
    """1 where the pixel footprint is below half the wavelength, 0 above one wavelength."""
    if footprint_m is None:
        return F32(1.0)
    return np.clip(F32(wavelength_m) / footprint_m - F32(1.0), 0.0, 1.0).astype(F32)


def fbm2(x, z, tables: NoiseTables, *, wavelength_m: float, octaves: int, gain: float = 0.5,
         footprint_m=None, first: int = 0):
    """Fractal value noise of a surface point ``(x, z)`` (N,) metres; about zero mean,
    amplitude ~1. ``footprint_m`` (N,) is the pixel's size on the surface (anti-aliasing)."""
    out = np.zeros(np.shape(x), F32)
    amp = F32(1.0)
    # normalise by all octaves, computed or skipped, so the amplitude never depends on the LOD
    norm = float(sum(gain ** k for k in range(octaves)))
    for k in range(octaves):
        wl = wavelength_m / (2.0 ** k)
        a = tables.angles[first + k]
        ox, _, oz = tables.offsets[first + k]
        c, s = F32(np.cos(a) / wl), F32(np.sin(a) / wl)
        u = x * c - z * s + F32(ox)
        v = x * s + z * c + F32(oz)
        w = _lod_weight(wl, footprint_m)
        if np.ndim(w) and not w.any():
            break          # every sample is past this octave's resolution, and the finer ones too
        out += (amp * w) * _noise2(u, v, tables.t2)
        amp = F32(amp * gain)
    return out / F32(norm * 0.5)


def fbm3(x, y, z, tables: NoiseTables, *, wavelength_m: float, octaves: int, gain: float = 0.5,
         stretch=(1.0, 1.0, 1.0), footprint_m=None, first: int = 0):
    """Fractal 3D value noise of points (N,) each coordinate, metres. ``stretch`` scales the
    wavelength per axis (e.g. bark furrows: long along the trunk axis y)."""
    out = np.zeros(np.shape(x), F32)
    amp = F32(1.0)
    # normalise by all octaves, computed or skipped, so the amplitude never depends on the LOD
    norm = float(sum(gain ** k for k in range(octaves)))
    sx, sy, sz = (F32(1.0 / s) for s in stretch)
    for k in range(octaves):
        wl = wavelength_m / (2.0 ** k)
        ox, oy, oz = tables.offsets[first + k]
        f = F32(1.0 / wl)
        w = _lod_weight(wl * min(stretch), footprint_m)
        if np.ndim(w) and not w.any():
            break
        out += (amp * w) * _noise3(x * (f * sx) + F32(ox), y * (f * sy) + F32(oy),
                                   z * (f * sz) + F32(oz), tables.t3)
        amp = F32(amp * gain)
    return out / F32(norm * 0.5)


def _smoothstep(e0, e1, x):
    t = np.clip((x - F32(e0)) / F32(e1 - e0), 0.0, 1.0)
    return t * t * (F32(3) - F32(2) * t)


def _mix(c0, c1, t):
    c0 = np.asarray(c0, F32)
    c1 = np.asarray(c1, F32)
    return c0 + (c1 - c0) * t[..., None]


def ground_albedo(x, z, tables: NoiseTables, footprint_m, *, row_x_m: tuple[float, float], style=None):
    """Soil and grass albedo (N, 3) at ground points ``(x, z)`` of the alley frame.

    Near the rows (the herbicide strips, ~0.5 m either side of a row line) the ground is mostly
    bare soil; the alley between them is mostly grass, in patches. Texture at several scales:
    metre-size colour patches, decimetre clods and tufts, millimetre grain. ``style`` (a
    :class:`stereoloc.sim.look.Look`, None = the default look) scales the patterns
    (``ground_scale``), shifts the grass cover (``grass_cover``) and tints soil and grass.
    """
    x = x.astype(F32)
    z = z.astype(F32)
    sc = 1.0 if style is None else float(style.ground_scale)
    cover_shift = 0.0 if style is None else float(style.grass_cover)
    # distance to the nearest row line -> how grassy the ground is allowed to be
    d_row = np.minimum(np.abs(x - F32(row_x_m[0])), np.abs(x - F32(row_x_m[1])))
    grass_bias = _smoothstep(0.35, 0.9, d_row) * F32(0.9) - F32(0.45)
    if cover_shift != 0.0:
        grass_bias = grass_bias + F32(cover_shift)
    patches = fbm2(x, z, tables, wavelength_m=1.6 * sc, octaves=3, footprint_m=footprint_m, first=0)
    cover = _smoothstep(-0.15, 0.25, patches * F32(0.6) + grass_bias)

    soil_n = fbm2(x, z, tables, wavelength_m=0.5 * sc, octaves=7, gain=0.6, footprint_m=footprint_m, first=3)
    soil = _mix((0.16, 0.11, 0.075), (0.30, 0.22, 0.15), _smoothstep(-0.9, 0.9, soil_n))
    # pebbles / dry clods: bright specks where the fine noise peaks
    specks = _smoothstep(0.45, 0.75, fbm2(x, z, tables, wavelength_m=0.04 * sc, octaves=2,
                                          footprint_m=footprint_m, first=10))
    soil = _mix(soil, (0.38, 0.33, 0.27), specks * F32(0.7))
    if style is not None and tuple(style.soil_colour) != (1.0, 1.0, 1.0):
        soil = soil * np.asarray(style.soil_colour, F32)

    # grass: blades give strong fine-scale contrast, elongated along the alley (mowing)
    blades = fbm2(x * F32(1.0), z * F32(0.45), tables, wavelength_m=0.05 * sc, octaves=3, gain=0.55,
                  footprint_m=footprint_m, first=12)
    tone = fbm2(x, z, tables, wavelength_m=0.35 * sc, octaves=2, footprint_m=footprint_m, first=7)
    grass = _mix((0.035, 0.075, 0.02), (0.13, 0.20, 0.05), _smoothstep(-0.8, 0.8, blades + F32(0.4) * tone))
    dry = _smoothstep(0.2, 0.8, tone)
    grass = _mix(grass, (0.20, 0.19, 0.09), dry * F32(0.5))
    if style is not None and tuple(style.grass_colour) != (1.0, 1.0, 1.0):
        grass = grass * np.asarray(style.grass_colour, F32)
    return _mix(soil, grass, cover)


def bark_albedo(x, y, z, tables: NoiseTables, footprint_m, tint, style=None):
    """Bark (N, 3): vertical furrows (noise stretched along the trunk axis, y), plates,
    lichen patches and fine grain. ``tint`` (N, 3) varies per trunk. ``style`` (a Look, None =
    the default look) sets the furrows' scale, elongation and contrast, the lichen cover, moss
    patches near the base and the bark colour."""
    x = x.astype(F32)
    y = y.astype(F32)
    z = z.astype(F32)
    sc = 1.0 if style is None else float(style.bark_scale)
    stretch = 5.0 if style is None else float(style.bark_stretch)
    furrows = fbm3(x, y, z, tables, wavelength_m=0.05 * sc, octaves=4, gain=0.55, stretch=(1.0, stretch, 1.0),
                   footprint_m=footprint_m, first=0)
    grain = fbm3(x, y, z, tables, wavelength_m=0.012 * sc, octaves=2, footprint_m=footprint_m, first=5)
    # furrows between bark plates: dark, narrow; plates: lighter, with fine grain
    plates = _smoothstep(-0.45, 0.35, furrows * F32(1.3) + F32(0.4) * grain)
    dark, light = (0.025, 0.02, 0.016), (0.16, 0.125, 0.095)
    if style is not None and style.bark_contrast != 1.0:
        k = float(style.bark_contrast)
        mid = [0.5 * (a + b) for a, b in zip(dark, light)]
        dark = tuple(max(0.004, m + k * (a - m)) for a, m in zip(dark, mid))
        light = tuple(m + k * (b - m) for b, m in zip(light, mid))
    base = _mix(dark, light, plates)
    lichen_amount = 0.35 if style is None else float(style.lichen)
    lichen = _smoothstep(0.35, 0.7, fbm3(x, y, z, tables, wavelength_m=0.12 * sc, octaves=3,
                                         footprint_m=footprint_m, first=8))
    base = _mix(base, (0.20, 0.21, 0.15), lichen * F32(lichen_amount))
    if style is not None and style.moss > 0:
        # moss: green patches, denser near the ground (the damp base of a trunk)
        m = fbm3(x, y, z, tables, wavelength_m=0.09, octaves=3, footprint_m=footprint_m, first=3)
        low = _smoothstep(-0.9, -0.1, y)         # 1 at the ground, 0 above 0.9 m
        cover = _smoothstep(0.55 - float(style.moss), 0.85 - float(style.moss), m + F32(0.3) * low)
        base = _mix(base, (0.07, 0.13, 0.03), cover * F32(0.9))
    # soil splash darkens the lowest few centimetres
    splash = _smoothstep(-0.12, 0.0, y)       # y is down: 0 at the ground
    base = base * (F32(1.0) - F32(0.35) * splash)[:, None]
    if style is not None and tuple(style.bark_colour) != (1.0, 1.0, 1.0):
        base = base * np.asarray(style.bark_colour, F32)
    return base * tint


def leaf_albedo(x, y, z, tables: NoiseTables, footprint_m, tint, style=None):
    """Foliage (N, 3): leaf-sized blobs with dark gaps between them (``style.leaf_scale``
    scales the leaves)."""
    x = x.astype(F32)
    y = y.astype(F32)
    z = z.astype(F32)
    sc = 1.0 if style is None else float(style.leaf_scale)
    leaves = fbm3(x, y, z, tables, wavelength_m=0.08 * sc, octaves=4, gain=0.6, footprint_m=footprint_m, first=2)
    c = _mix((0.012, 0.03, 0.008), (0.10, 0.19, 0.05), _smoothstep(-0.6, 0.6, leaves))
    sunlit = _smoothstep(0.5, 0.9, leaves)
    c = _mix(c, (0.18, 0.24, 0.07), sunlit * F32(0.5))
    return c * tint


def weed_albedo(x, y, z, tables: NoiseTables, footprint_m, tint):
    n = fbm3(x.astype(F32), y.astype(F32), z.astype(F32), tables, wavelength_m=0.03, octaves=3,
             stretch=(1.0, 3.0, 1.0), footprint_m=footprint_m, first=6)
    return _mix((0.03, 0.07, 0.015), (0.16, 0.22, 0.06), _smoothstep(-0.7, 0.7, n)) * tint


def stone_albedo(x, y, z, tables: NoiseTables, footprint_m, tint):
    n = fbm3(x.astype(F32), y.astype(F32), z.astype(F32), tables, wavelength_m=0.06, octaves=4,
             footprint_m=footprint_m, first=9)
    return _mix((0.14, 0.13, 0.12), (0.42, 0.40, 0.36), _smoothstep(-0.8, 0.8, n)) * tint


def wood_albedo(x, y, z, tables: NoiseTables, footprint_m, tint):
    """Weathered wooden stakes: fine vertical grain."""
    n = fbm3(x.astype(F32), y.astype(F32), z.astype(F32), tables, wavelength_m=0.02, octaves=3,
             stretch=(1.0, 8.0, 1.0), footprint_m=footprint_m, first=4)
    return _mix((0.20, 0.17, 0.12), (0.42, 0.37, 0.28), _smoothstep(-0.8, 0.8, n)) * tint


def plain_albedo(u, v, tables: NoiseTables, footprint_m, tint, *, wavelength_m=0.4):
    """A painted / concrete surface (N, 3) as a function of two surface coordinates (walls,
    floors of calibration scenes): mottled at several scales, moderate contrast."""
    n = fbm2(u.astype(F32), v.astype(F32), tables, wavelength_m=wavelength_m, octaves=6, gain=0.6,
             footprint_m=footprint_m, first=1)
    return _mix((0.25, 0.24, 0.22), (0.55, 0.53, 0.49), _smoothstep(-0.9, 0.9, n)) * tint


def background_radiance(d_alley, tables: NoiseTables, sky_rgb, treeline_rgb):
    """Radiance (N, 3) of rays ``d_alley`` (N, 3) that hit nothing: a distant tree line with a
    ragged top, then sky. Both are at infinity (depth ``inf``), so they have no disparity."""
    d = d_alley.astype(F32)
    elev = -np.arcsin(np.clip(d[:, 1], -1.0, 1.0))            # y is down
    az = np.arctan2(d[:, 0], d[:, 2]).astype(F32)
    top = np.radians(F32(3.0)) + np.radians(F32(2.0)) * fbm2(az * F32(8.0), np.zeros_like(az), tables,
                                                               wavelength_m=1.0, octaves=4, first=0)
    leaves = fbm2(az * F32(60.0), elev * F32(60.0), tables, wavelength_m=1.0, octaves=3, first=4)
    trees = np.asarray(treeline_rgb, F32) * (F32(0.6) + F32(0.35) * leaves)[:, None]
    grad = _smoothstep(0.0, 0.8, elev)
    sky = np.asarray(sky_rgb, F32) * (F32(1.0) - F32(0.3) * grad)[:, None]
    clouds = _smoothstep(0.1, 0.6, fbm2(az * F32(3.0), elev * F32(6.0), tables, wavelength_m=1.0, octaves=4,
                                         first=8))
    sky = sky + (clouds * F32(0.25))[:, None] * np.asarray(sky_rgb, F32)
    return np.where((elev < top)[:, None], trees, sky).astype(F32)
