"""Ray casting: distorted-pixel rays, the scene's primitives, analytic intersections.

Every pixel (or sub-pixel sample) of the ORIGINAL, distorted image is undistorted to a ray
through the camera model (``CameraModel.normalized_from_pixels``, OpenCV's iterative
undistortion, round trip < 1e-9 px; the rays are cached as float32 normalised coordinates,
which still round-trip within 3e-5 px), then intersected analytically with the ground plane
(y = 0 of the alley frame), vertical finite cylinders (trunks, stakes), axis-aligned
ellipsoids (canopies, weeds, stones) and planar rectangles (calibration boards, walls); a
rectangle may be bent round a cylinder (a bowed calibration board, :func:`bent_from_print`),
still intersected in closed form.
Rays that hit nothing see the background at infinity (depth ``inf``).

Speed comes from testing only candidate rays: each object's bounding box is projected
(in undistorted normalised coordinates, where a box's projection is the hull of its
corners) and compared with the ray bounds of 16-column blocks of each band of rows, so
an object costs only the rays that can hit it. Bands of rows bound the memory.

The trace knows nothing of light: a ``shader`` callable (:mod:`stereoloc.sim.shading`)
turns each band's hits into radiance.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..errors import ValidationError

__all__ = ["GEOM_CYL", "GEOM_ELL", "GEOM_RECT", "GEOM_TRUNK", "MAT_BARK", "MAT_WOOD", "MAT_LEAF", "MAT_WEED", "MAT_STONE",
           "MAT_BOARD", "MAT_WALL", "GROUND", "Prims", "TraceStats", "trace", "pixel_grid", "normalised_grid",
           "bent_from_print", "print_from_bent", "bent_normals"]

F32 = np.float32

# geometry kinds (GEOM_TRUNK: a tapered, leaning cylinder of elliptic section, see _trunk_quadric)
GEOM_CYL, GEOM_ELL, GEOM_RECT, GEOM_TRUNK = 0, 1, 2, 3
# materials
MAT_BARK, MAT_WOOD, MAT_LEAF, MAT_WEED, MAT_STONE, MAT_BOARD, MAT_WALL = range(7)
#: object code of the ground plane in id maps; -1 is "nothing" (background)
GROUND = 0
#: rays per band of rows (bounds the memory: ~100 bytes per ray in flight)
BAND_RAYS = 65536
#: columns per candidate block
BLOCK_COLS = 16
#: near clipping distance for projecting bounding boxes, metres
NEAR_M = 1e-3


# -- rays ---------------------------------------------------------------------------------
def pixel_grid(width: int, height: int, ss: int) -> np.ndarray:
    """Sample positions (H*ss, W*ss, 2) in pixel-centre coordinates: the centres of an
    ss x ss grid of sub-pixels in each pixel."""
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(width)[:, None] + offs[None, :]).reshape(-1)
    v = (np.arange(height)[:, None] + offs[None, :]).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


@lru_cache(maxsize=6)
def _normalised_cached(K_bytes, dist_bytes, model, width, height, ss):
    from ..rig import CameraModel

    cam = CameraModel(np.frombuffer(K_bytes).reshape(3, 3), np.frombuffer(dist_bytes), (width, height),
                      distortion_model=model)
    uv = pixel_grid(width, height, ss).reshape(-1, 2)
    xy = cam.normalized_from_pixels(uv).astype(np.float32)
    xy = xy.reshape(height * ss, width * ss, 2)
    xy.setflags(write=False)
    return xy


@lru_cache(maxsize=12)
def _grid_bounds(key):
    """Field-of-view bounds and per-band block bounds of a cached grid (see :func:`trace`)."""
    xy = _normalised_cached(*key)
    Hs, Ws = xy.shape[:2]
    fov = (float(xy[..., 0].min()), float(xy[..., 0].max()), float(xy[..., 1].min()), float(xy[..., 1].max()))
    band = max(1, BAND_RAYS // Ws)
    nblk = -(-Ws // BLOCK_COLS)
    pad = nblk * BLOCK_COLS - Ws
    blocks = []
    for r0 in range(0, Hs, band):
        r1 = min(Hs, r0 + band)
        bx = np.pad(xy[r0:r1, :, 0], ((0, 0), (0, pad)), mode="edge").reshape(r1 - r0, nblk, BLOCK_COLS)
        by = np.pad(xy[r0:r1, :, 1], ((0, 0), (0, pad)), mode="edge").reshape(r1 - r0, nblk, BLOCK_COLS)
        # float32 grid: widen by a few ulps so the float64 rays of the block stay inside
        eps = 1e-6
        blocks.append((bx.min(axis=(0, 2)) - eps, bx.max(axis=(0, 2)) + eps,
                       by.min(axis=(0, 2)) - eps, by.max(axis=(0, 2)) + eps))
    return fov, band, nblk, tuple(blocks)


def _grid_key(cam, ss):
    return (cam.K.tobytes(), cam.dist.tobytes(), cam.distortion_model, cam.image_size.width,
            cam.image_size.height, int(ss))


def normalised_grid(cam, ss: int) -> np.ndarray:
    """Undistorted normalised coordinates (H*ss, W*ss, 2) float32 of every sample of ``cam``
    (cached: the undistortion is the same for every render with this camera)."""
    if cam.image_size is None:
        raise ValidationError("camera has no image size", field=f"{cam.name}.image_size")
    return _normalised_cached(*_grid_key(cam, ss))


# -- primitives -----------------------------------------------------------------------------
@dataclass
class Prims:
    """Flat arrays of the scene's primitives (alley frame), built once per render.

    geom : (P,) GEOM_*;  mat : (P,) MAT_*;  c : (P, 3) centre (cylinder: axis on the ground);
    s : (P, 3) semi-axes (cylinder: (r, top_m, r)); tint : (P, 3); caster : (P,) bool.
    Rectangles: ``R`` (P, 3, 3) board -> alley rotation, ``c`` the board origin, ``s`` =
    (x0, x1, y0, y1) extents in board coordinates packed in ``ext`` (P, 4); ``bend`` (P, 4) or
    None: (kappa 1/m, axis angle rad, x_m, y_m) of a rectangle bent round a cylinder
    (:func:`bent_from_print`; kappa 0: flat, the plain rectangle).
    Trunks (GEOM_TRUNK): ``c`` the axis on the ground, ``s`` = (a, top, b) the semi-axes of the
    base section and the height, ``ext`` = (lean_x, lean_z, taper_per_m, angle_rad): the axis
    moves by (lean_x, lean_z) per metre of height, the semi-axes shrink by ``taper_per_m`` of
    their base value per metre, and the section's ``a`` axis points along (cos, sin) of the
    angle in the (x, z) plane.
    """

    geom: np.ndarray
    mat: np.ndarray
    c: np.ndarray
    s: np.ndarray
    tint: np.ndarray
    caster: np.ndarray
    R: np.ndarray
    ext: np.ndarray
    lo: np.ndarray = field(init=False)
    hi: np.ndarray = field(init=False)
    # board textures: mat == MAT_BOARD prims index into this list via ``tex``
    tex: np.ndarray | None = None
    textures: tuple = ()
    bend: np.ndarray | None = None

    def bent(self, j: int) -> bool:
        """True when primitive ``j`` is a rectangle bent round a cylinder."""
        return self.bend is not None and self.bend[j, 0] != 0.0

    def __post_init__(self):
        P = len(self.geom)
        lo = np.zeros((P, 3))
        hi = np.zeros((P, 3))
        for i in range(P):
            c, s = self.c[i], self.s[i]
            if self.geom[i] == GEOM_CYL:
                lo[i] = (c[0] - s[0], -s[1], c[2] - s[2])
                hi[i] = (c[0] + s[0], 0.0, c[2] + s[2])
            elif self.geom[i] == GEOM_ELL:
                lo[i], hi[i] = c - s, c + s
            elif self.geom[i] == GEOM_TRUNK:
                a, top, b = s
                lx, lz, _, ang = self.ext[i]
                ca, sa = np.cos(ang), np.sin(ang)
                ex, ez = np.hypot(a * ca, b * sa), np.hypot(a * sa, b * ca)
                tx, tz = c[0] + lx * top, c[2] + lz * top
                lo[i] = (min(c[0], tx) - ex, -top, min(c[2], tz) - ez)
                hi[i] = (max(c[0], tx) + ex, 0.0, max(c[2], tz) + ez)
            else:
                x0, x1, y0, y1 = self.ext[i]
                corners = np.array([[x0, y0, 0], [x1, y0, 0], [x0, y1, 0], [x1, y1, 0]], float)
                if self.bent(i):
                    # the sag grows with the distance from the bend line: largest at the corners
                    corners = np.vstack([corners, bent_from_print(corners[:, :2], self.bend[i])])
                w = corners @ self.R[i].T + c
                lo[i], hi[i] = w.min(0) - 1e-6, w.max(0) + 1e-6
        self.lo, self.hi = lo, hi

    def __len__(self):
        return len(self.geom)

    @staticmethod
    def build(items) -> "Prims":
        """``items``: dicts with geom, mat, c, s, tint, caster and (rects) R, ext, tex, bend."""
        P = len(items)
        R = np.zeros((P, 3, 3))
        ext = np.zeros((P, 4))
        tex = np.full(P, -1, int)
        bend = np.zeros((P, 4))
        for i, it in enumerate(items):
            R[i] = it.get("R", np.eye(3))
            ext[i] = it.get("ext", (0, 0, 0, 0))
            tex[i] = it.get("tex", -1)
            bend[i] = it.get("bend", (0, 0, 0, 0))
        arr = lambda k, dt=float, shape=(3,): np.array([it[k] for it in items], dt).reshape((P,) + shape)  # noqa: E731
        return Prims(geom=arr("geom", int, ()), mat=arr("mat", int, ()), c=arr("c"), s=arr("s"),
                     tint=arr("tint"), caster=arr("caster", bool, ()), R=R, ext=ext, tex=tex,
                     bend=bend if np.any(bend[:, 0] != 0.0) else None)


def _normalised_rects(prims: Prims, T_cam_alley: np.ndarray):
    """Bounds (P, 4) = (x0, x1, y0, y1) of each primitive's bounding box projected to
    normalised coordinates of a camera, and a (P,) mask of primitives in front of it."""
    P = len(prims)
    if P == 0:
        return np.zeros((0, 4)), np.zeros(0, bool)
    idx = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)])
    lohi = np.stack([prims.lo, prims.hi], axis=1)                   # (P, 2, 3)
    corners = np.stack([lohi[:, idx[:, k], k] for k in range(3)], axis=-1)   # (P, 8, 3)
    pc = corners @ T_cam_alley[:3, :3].T + T_cam_alley[:3, 3]
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    pts = [pc]
    za = pc[..., 2]
    ea = np.array([e[0] for e in edges])
    eb = np.array([e[1] for e in edges])
    A, B = pc[:, ea], pc[:, eb]
    zA, zB = A[..., 2], B[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (NEAR_M - zA) / (zB - zA)
    cross = ((zA - NEAR_M) * (zB - NEAR_M) < 0)
    with np.errstate(invalid="ignore"):
        X = A + f[..., None] * (B - A)
    X[~cross] = np.nan
    pts.append(X)
    allp = np.concatenate(pts, axis=1)
    z = allp[..., 2]
    ok = z >= NEAR_M * 0.999
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = np.where(ok, allp[..., 0] / z, np.nan)
        yn = np.where(ok, allp[..., 1] / z, np.nan)
    front = np.any(za > NEAR_M, axis=1)
    # a primitive entirely behind the camera has no valid point: fill with +-inf, never a candidate
    xlo = np.where(ok, xn, np.inf).min(1)
    xhi = np.where(ok, xn, -np.inf).max(1)
    ylo = np.where(ok, yn, np.inf).min(1)
    yhi = np.where(ok, yn, -np.inf).max(1)
    rect = np.stack([xlo, xhi, ylo, yhi], 1)
    front &= np.all(np.isfinite(rect), axis=1)
    return rect, front


# -- intersections (primary rays share one origin o) ----------------------------------------
def _hit_cyl(o, dx, dy, dz, c, s):
    ox, oz = o[0] - c[0], o[2] - c[2]
    r, top = s[0], s[1]
    cc = ox * ox + oz * oz - r * r
    if cc <= 0:
        return None
    a = dx * dx + dz * dz
    b = 2.0 * (ox * dx + oz * dz)
    disc = b * b - 4.0 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    y = o[1] + t * dy
    ok = (disc > 0) & (t > 0) & (y <= 0.0) & (y >= -top)
    return np.where(ok, t, np.inf)


def _hit_ell(o, dx, dy, dz, c, s):
    ox, oy, oz = (o[0] - c[0]) / s[0], (o[1] - c[1]) / s[1], (o[2] - c[2]) / s[2]
    cc = ox * ox + oy * oy + oz * oz - 1.0
    if cc <= 0:
        return None
    ex, ey, ez = dx / s[0], dy / s[1], dz / s[2]
    a = ex * ex + ey * ey + ez * ez
    b = 2.0 * (ox * ex + oy * ey + oz * ez)
    disc = b * b - 4.0 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    ok = (disc > 0) & (t > 0)
    return np.where(ok, t, np.inf)


def _hit_rect(o, dx, dy, dz, c, R, ext):
    n = R[:, 2]
    dn = dx * n[0] + dy * n[1] + dz * n[2]
    on = float(np.dot(c - o, n))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = on / dn
        px = o[0] + t * dx - c[0]
        py = o[1] + t * dy - c[1]
        pz = o[2] + t * dz - c[2]
    bx = px * R[0, 0] + py * R[1, 0] + pz * R[2, 0]
    by = px * R[0, 1] + py * R[1, 1] + pz * R[2, 1]
    ok = (t > 0) & (bx >= ext[0]) & (bx <= ext[1]) & (by >= ext[2]) & (by <= ext[3])
    return np.where(ok, t, np.inf)


# -- a rectangle bent round a cylinder (a bowed board) -----------------------------------------
# In the rectangle's own frame (x, y in its plane, z its normal) the bend line passes through
# (x_m, y_m) along the axis a = (cos, sin) of the angle; w is the distance across it (along
# p = (-sin, cos)). The print is wrapped round a cylinder of curvature kappa touching the plane
# z = 0 along that line, without stretching: the print point at distance s across the line
# lands at w = sin(kappa s) / kappa, z = (1 - cos(kappa s)) / kappa (kappa > 0: the edges bend
# towards +z). The surface is kappa (w^2 + z^2) - 2 z = 0.
def _bend_axes(bend):
    _, ang, x_m, y_m = bend
    return np.array([np.cos(ang), np.sin(ang)]), np.array([-np.sin(ang), np.cos(ang)]), np.array([x_m, y_m])


def bent_from_print(xy: np.ndarray, bend) -> np.ndarray:
    """Points (N, 3) of the bent rectangle, in its frame, of print coordinates ``xy`` (N, 2) m;
    ``bend`` = (kappa 1/m, axis angle rad, x_m, y_m), kappa != 0."""
    kappa = float(bend[0])
    a, p, m = _bend_axes(bend)
    rel = np.asarray(xy, float) - m
    v, s = rel @ a, rel @ p
    half = 0.5 * kappa * s
    w = np.sin(kappa * s) / kappa
    z = 2.0 * np.sin(half) ** 2 / kappa            # (1 - cos) / kappa without the cancellation
    return np.column_stack([m[0] + v * a[0] + w * p[0], m[1] + v * a[1] + w * p[1], z])


def print_from_bent(P: np.ndarray, bend):
    """Print coordinates (bx, by) m and the bend angle phi (rad) of points ``P`` (N, 3) on the
    bent rectangle (its frame): the inverse of :func:`bent_from_print`."""
    kappa = float(bend[0])
    a, p, m = _bend_axes(bend)
    rx, ry = P[..., 0] - m[0], P[..., 1] - m[1]
    v, w = rx * a[0] + ry * a[1], rx * p[0] + ry * p[1]
    phi = np.arctan2(kappa * w, 1.0 - kappa * P[..., 2])
    s = phi / kappa
    return m[0] + v * a[0] + s * p[0], m[1] + v * a[1] + s * p[1], phi


def bent_normals(phi: np.ndarray, bend) -> np.ndarray:
    """Unit normals (N, 3), rectangle frame, of the bent surface at bend angles ``phi`` (N,)
    (+z at the bend line)."""
    _, p, _ = _bend_axes(bend)
    sp = np.sin(phi)
    return np.column_stack([-sp * p[0], -sp * p[1], np.cos(phi)])


def _hit_bent_rect(o, dx, dy, dz, c, R, ext, bend):
    """Ray parameters of the hits with a bent rectangle: the root of the cylinder's quadratic
    next to the plane's hit (the other one is a diameter, 2 / kappa, away), in closed form."""
    kappa = float(bend[0])
    a, p, m = _bend_axes(bend)
    ob = R.T @ (o - c)
    ox, oy, oz = ob[0] - m[0], ob[1] - m[1], ob[2]
    # ray directions in the rectangle's frame
    ex = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ey = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    ez = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    ow, ew = ox * p[0] + oy * p[1], ex * p[0] + ey * p[1]
    qa = kappa * (ew * ew + ez * ez)
    qb = 2.0 * kappa * (ow * ew + oz * ez) - 2.0 * ez
    qc = kappa * (ow * ow + oz * oz) - 2.0 * oz
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        q = -0.5 * (qb + np.copysign(np.sqrt(np.maximum(disc, 0.0)), qb))
        t = qc / q                                  # the stable form of the near root
        Pb = np.stack([ob[0] + t * ex, ob[1] + t * ey, oz + t * ez], axis=-1)
        bx, by, _ = print_from_bent(Pb, bend)
    ok = ((disc >= 0) & (t > 0) & (1.0 - kappa * Pb[..., 2] > 0) & (bx >= ext[0]) & (bx <= ext[1])
          & (by >= ext[2]) & (by <= ext[3]))
    return np.where(ok, t, np.inf)


def _trunk_quadric(ox, oy, oz, dx, dy, dz, c, s, ext):
    """Coefficients of F(o + t d) = qa t^2 + qb t + qc for a GEOM_TRUNK (``ox..dz`` scalars or
    arrays), and the base semi-axis term a(t) = A0 + A1 t.

    At height h = -y the section is the ellipse q1^2 + (q2 / e)^2 = a(h)^2 about the leaning
    axis, with a(h) = a0 (1 - k h), e = b0 / a0, and (q1, q2) the point's offset from the axis
    rotated into the section's axes. Every term is linear in t, so F is a quadratic.
    """
    a0, _, b0 = s
    lx, lz, k, ang = ext
    ca, sa = np.cos(ang), np.sin(ang)
    e2 = (b0 / a0) ** 2
    # offset from the axis: x - (cx + lx h) with h = -y
    px, vx = ox - c[0] + lx * oy, dx + lx * dy
    pz, vz = oz - c[2] + lz * oy, dz + lz * dy
    P1, V1 = ca * px + sa * pz, ca * vx + sa * vz
    P2, V2 = -sa * px + ca * pz, -sa * vx + ca * vz
    A0, A1 = a0 * (1.0 + k * oy), a0 * k * dy
    qa = V1 * V1 + V2 * V2 / e2 - A1 * A1
    qb = 2.0 * (P1 * V1 + P2 * V2 / e2 - A0 * A1)
    qc = P1 * P1 + P2 * P2 / e2 - A0 * A0
    return qa, qb, qc, A0, A1


def _trunk_roots(ox, oy, oz, dx, dy, dz, c, s, ext, t_min):
    """Both crossings (t0 <= t1) of the rays with the trunk's side between the ground and its
    top, on the real (a > 0) nappe; ``inf`` where there is none."""
    qa, qb, qc, A0, A1 = _trunk_quadric(ox, oy, oz, dx, dy, dz, c, s, ext)
    top = s[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.maximum(disc, 0.0))
        # the numerically stable pair of roots
        qq = -0.5 * (qb + np.copysign(sq, qb))
        r0 = qq / qa
        r1 = qc / qq
        lin = np.abs(qa) < 1e-12
        r0 = np.where(lin, -qc / qb, r0)
        r1 = np.where(lin, np.inf, r1)
    out = []
    for r in (r0, r1):
        y = oy + r * dy
        with np.errstate(invalid="ignore"):
            ok = (disc >= 0) & np.isfinite(r) & (r > t_min) & (y <= 0.0) & (y >= -top) & (A0 + A1 * r > 0)
        out.append(np.where(ok, r, np.inf))
    return np.minimum(out[0], out[1]), np.where(np.isfinite(out[0]) & np.isfinite(out[1]),
                                                np.maximum(out[0], out[1]), np.inf)


def _hit_trunk(o, dx, dy, dz, c, s, ext):
    _, _, qc, _, _ = _trunk_quadric(o[0], o[1], o[2], 0.0, 0.0, 0.0, c, s, ext)
    if qc <= 0 and -s[1] <= o[1] <= 0:
        return None                   # the camera inside the trunk sees nothing of it
    t0, _ = _trunk_roots(o[0], o[1], o[2], dx, dy, dz, c, s, ext, 0.0)
    return t0


def trunk_normals(P, c, s, ext):
    """Outward unit normals (N, 3) of GEOM_TRUNK points ``P`` (N, 3) (gradient of F)."""
    a0, _, b0 = s
    lx, lz, k, ang = ext
    ca, sa = np.cos(ang), np.sin(ang)
    e2 = (b0 / a0) ** 2
    px = P[:, 0] - c[0] + lx * P[:, 1]
    pz = P[:, 2] - c[2] + lz * P[:, 1]
    q1, q2 = ca * px + sa * pz, -sa * px + ca * pz
    fx = 2 * q1 * ca - 2 * q2 * sa / e2
    fz = 2 * q1 * sa + 2 * q2 * ca / e2
    a = a0 * (1.0 + k * P[:, 1])
    fy = fx * lx + fz * lz - 2.0 * a * a0 * k
    n = np.stack([fx, fy, fz], 1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _hit_prim(prims, j, o, dx, dy, dz):
    g = prims.geom[j]
    if g == GEOM_CYL:
        return _hit_cyl(o, dx, dy, dz, prims.c[j], prims.s[j])
    if g == GEOM_TRUNK:
        return _hit_trunk(o, dx, dy, dz, prims.c[j], prims.s[j], prims.ext[j])
    if g == GEOM_ELL:
        return _hit_ell(o, dx, dy, dz, prims.c[j], prims.s[j])
    if prims.bent(j):
        return _hit_bent_rect(o, dx, dy, dz, prims.c[j], prims.R[j], prims.ext[j], prims.bend[j])
    return _hit_rect(o, dx, dy, dz, prims.c[j], prims.R[j], prims.ext[j])


# -- shadow rays (per-point origins) --------------------------------------------------------
def _shadow_cyl(P, L, c, s):
    ox, oz = P[:, 0] - c[0], P[:, 2] - c[2]
    r, top = s[0], s[1]
    a = L[0] * L[0] + L[2] * L[2]
    if a < 1e-12:
        return np.zeros(len(P), bool), None
    b = 2.0 * (ox * L[0] + oz * L[2])
    cc = ox * ox + oz * oz - r * r
    disc = b * b - 4.0 * a * cc
    sq = np.sqrt(np.maximum(disc, 0.0))
    t0 = (-b - sq) / (2 * a)
    t1 = (-b + sq) / (2 * a)
    # the shadow ray crosses the cylinder's side inside its height range, going up
    y0 = P[:, 1] + t0 * L[1]
    y1 = P[:, 1] + t1 * L[1]
    hit = (disc > 0) & (t1 > 1e-4) & (np.minimum(y0, y1) <= 0) & (np.maximum(y0, y1) >= -top) \
        & (np.maximum(t0, 1e-4) <= t1)
    yin = P[:, 1] + np.maximum(t0, 0) * L[1]
    hit &= yin >= -top - 1e-9
    return hit, None


def _shadow_trunk(P, L, c, s, ext):
    t0, _ = _trunk_roots(P[:, 0], P[:, 1], P[:, 2], L[0], L[1], L[2], c, s, ext, 1e-4)
    return np.isfinite(t0), None


def _shadow_ell(P, L, c, s):
    o = (P - c) / s
    e = L / s
    a = float(e @ e)
    b = 2.0 * (o @ e)
    cc = np.einsum("ij,ij->i", o, o) - 1.0
    disc = b * b - 4.0 * a * cc
    sq = np.sqrt(np.maximum(disc, 0.0))
    t0 = (-b - sq) / (2 * a)
    t1 = (-b + sq) / (2 * a)
    hit = (disc > 0) & (t1 > 1e-4)
    entry = P + np.maximum(t0, 0.0)[:, None] * L
    return hit, entry



# -- the trace --------------------------------------------------------------------------------
@dataclass
class TraceStats:
    """Per-trunk pixel statistics from a pixel-centre trace (left camera).

    For each primitive index in ``track``: the number of pixels whose ray meets its tracked
    part (ignoring occluders), the number of those where it is the first hit, and the
    inclusive box (u0, v0, u1, v1) of the visible ones."""

    n_free: dict
    n_visible: dict
    box: dict


def _add_visibility(stats: TraceStats, tracked, t_band: np.ndarray, r0: int) -> None:
    """Add one band's visibility of the tracked primitives to ``stats``: ``tracked`` holds
    ``(j, rows, cols, t)`` of the samples where primitive ``j`` (below its tracked height) is hit
    at ray parameter ``t``; a sample is visible where ``t`` is also the nearest hit ``t_band``
    (band rows, so ``r0`` is the band's first sample row)."""
    for j, rr, cc, tt in tracked:
        stats.n_free[j] += len(rr)
        vis = t_band[rr, cc] == tt
        stats.n_visible[j] += int(vis.sum())
        if vis.any():
            u0, u1 = int(cc[vis].min()), int(cc[vis].max())
            v0, v1 = int(rr[vis].min()) + r0, int(rr[vis].max()) + r0
            b = stats.box[j]
            stats.box[j] = (u0, v0, u1, v1) if b is None else (
                min(b[0], u0), min(b[1], v0), max(b[2], u1), max(b[3], v1))


def trace(cam, T_alley_cam: np.ndarray, prims: Prims, *, ss: int = 1, shader=None,
          ground: bool = True, track: dict | None = None):
    """Cast every sample ray of ``cam`` into the scene.

    Parameters
    ----------
    cam : CameraModel (with image size)
    T_alley_cam : (4, 4) camera frame -> alley frame
    prims : Prims
    ss : supersampling factor (ss x ss samples per pixel)
    shader : None for geometry only, else ``shader(o, dx, dy, dz, t, obj) -> (h, w, 3)``
        radiance of one band of rays (:func:`stereoloc.sim.shading.shade`, bound to its context)
    ground : intersect the ground plane y = 0
    track : {prim index: max height m} -- collect visibility stats of the part of these
        primitives below that height (used for the lower trunks)

    Returns
    -------
    radiance : (H*ss, W*ss, 3) float32 linear RGB, or None without ``shader``
    depth : (H*ss, W*ss) float32 Z in the camera frame, inf where nothing is hit
    obj : (H*ss, W*ss) int32: -1 nothing, 0 ground, 1 + primitive index
    stats : TraceStats or None
    """
    xy = normalised_grid(cam, ss)
    Hs, Ws = xy.shape[:2]
    R = T_alley_cam[:3, :3]
    o = T_alley_cam[:3, 3].astype(float)
    T_cam_alley = np.linalg.inv(T_alley_cam)
    rects, front = _normalised_rects(prims, T_cam_alley)
    cand = np.nonzero(front)[0]
    # primitives entirely outside the field of view never become candidates
    fov, band, nblk, blocks = _grid_bounds(_grid_key(cam, ss))
    if len(cand):
        r = rects[cand]
        keep = (r[:, 1] >= fov[0]) & (r[:, 0] <= fov[1]) & (r[:, 3] >= fov[2]) & (r[:, 2] <= fov[3])
        cand = cand[keep]
    radiance = np.zeros((Hs, Ws, 3), F32) if shader is not None else None
    depth = np.full((Hs, Ws), np.inf, F32)
    objmap = np.full((Hs, Ws), -1, np.int32)
    stats = TraceStats({}, {}, {}) if track else None
    if stats:
        for j in track:
            stats.n_free[j] = 0
            stats.n_visible[j] = 0
            stats.box[j] = None
    for bi, r0 in enumerate(range(0, Hs, band)):
        r1 = min(Hs, r0 + band)
        nb = xy[r0:r1].astype(np.float64)
        inv = 1.0 / np.sqrt(nb[..., 0] ** 2 + nb[..., 1] ** 2 + 1.0)
        cxn, cyn, czn = nb[..., 0] * inv, nb[..., 1] * inv, inv
        dx = R[0, 0] * cxn + R[0, 1] * cyn + R[0, 2] * czn
        dy = R[1, 0] * cxn + R[1, 1] * cyn + R[1, 2] * czn
        dz = R[2, 0] * cxn + R[2, 1] * cyn + R[2, 2] * czn
        tb = np.full(dx.shape, np.inf)
        ob = np.full(dx.shape, -1, np.int32)
        if ground:
            with np.errstate(divide="ignore"):
                tg = np.where(dy > 1e-12, -o[1] / dy, np.inf)
            if o[1] < 0:
                m = tg < tb
                tb[m] = tg[m]
                ob[m] = GROUND
        tracked = []
        if len(cand):
            bxl, bxh, byl, byh = blocks[bi]
            rc = rects[cand]
            ov = ((rc[:, 1:2] >= bxl[None]) & (rc[:, 0:1] <= bxh[None])
                  & (rc[:, 3:4] >= byl[None]) & (rc[:, 2:3] <= byh[None]))
            anyov = ov.any(axis=1)
            for k in np.nonzero(anyov)[0]:
                j = int(cand[k])
                row = ov[k]
                b0 = int(np.argmax(row))
                b1 = nblk - int(np.argmax(row[::-1]))
                c0, c1 = b0 * BLOCK_COLS, min(Ws, b1 * BLOCK_COLS)
                t = _hit_prim(prims, j, o, dx[:, c0:c1], dy[:, c0:c1], dz[:, c0:c1])
                if t is None:
                    continue
                sub_t = tb[:, c0:c1]
                m = t < sub_t
                sub_t[m] = t[m]
                ob[:, c0:c1][m] = j + 1
                if track and j in track:
                    y = o[1] + t * dy[:, c0:c1]
                    low = np.isfinite(t) & (-y <= track[j])
                    rr, cc = np.nonzero(low)
                    tracked.append((j, rr, cc + c0, t[rr, cc]))
        zc = np.where(np.isfinite(tb), tb * czn, np.inf)
        depth[r0:r1] = zc
        objmap[r0:r1] = ob
        _add_visibility(stats, tracked, tb, r0)
        if shader is not None:
            radiance[r0:r1] = shader(o, dx, dy, dz, tb, ob)
    return radiance, depth, objmap, stats


