"""A trunk in the RECTIFIED left image: contact, silhouette edges, image slope, cylinder model.

The box comes from the ORIGINAL left image (docs/conventions.md); :func:`trunk_geometry` maps it
into the rectified left image as a frozen :class:`TrunkGeometry`: the contact (the rectified
bottom-midpoint, re-centred between the silhouette edges), the edges at the contact row, the
top, and how a VERTICAL trunk (a vertical line in G) runs in the rectified pair: its column
``du/dv`` and its disparity ``dd/dv`` per row. The disparity stage reads the trunk band
(:func:`band_grid`) from this value; :func:`front_disparity` turns the band's depth into the
depth of the trunk's front surface (a cylinder whose radius follows from the silhouette width).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

__all__ = ["TrunkGeometry", "trunk_geometry", "box_outline_px", "edge_base_px", "trunk_slopes", "band_grid",
           "front_disparity", "N_EDGE"]

_NAN = float("nan")

#: points per box side in :func:`box_outline_px`
N_EDGE = 9
_EDGE_FRACS = np.linspace(0.0, 1.0, N_EDGE)


@dataclass(frozen=True, slots=True)
class TrunkGeometry:
    """One trunk in the rectified left image (px).

    ``uc_px, vc_px``: the contact; ``ul_px, ur_px``: the silhouette edges at the contact row;
    ``vtop_px``: the box top's row; ``slope_u``: ``du/dv`` of the trunk's image, ``slope_d``:
    ``dd/dv`` of its disparity (both per row, towards smaller v); ``d_ground_px``: the disparity
    where the contact pixel's ray meets the ground (NaN without a ground frame or out of range).
    """

    uc_px: float
    vc_px: float
    ul_px: float
    ur_px: float
    vtop_px: float
    slope_u: float = 0.0
    slope_d: float = 0.0
    d_ground_px: float = _NAN

    def with_slopes(self, slope_u: float, slope_d: float) -> "TrunkGeometry":
        return replace(self, slope_u=slope_u, slope_d=slope_d)


def _proj(P, x, y, z):
    """Pixel of a rectified-left-frame point through a (3, 4) projection given as nested lists."""
    w = P[2][0] * x + P[2][1] * y + P[2][2] * z + P[2][3]
    return ((P[0][0] * x + P[0][1] * y + P[0][2] * z + P[0][3]) / w,
            (P[1][0] * x + P[1][1] * y + P[1][2] * z + P[1][3]) / w)


@lru_cache(maxsize=4)
def _slope_constants(rect, ground):
    """What :func:`trunk_slopes` needs of a pair's rectification and ground frame, as nested
    lists (computed once per pair, not once per trunk): G's up axis in the rectified frame (the
    rectified camera's without a ground frame) and the two projections. (Both values hash by
    identity; the cache holds the last few pairs', and so keeps at most 4 rectifications
    alive.)"""
    up = ground.up_cam.tolist() if ground is not None else [0.0, -1.0, 0.0]
    R1 = rect.R1.tolist()
    ur = [R1[i][0] * up[0] + R1[i][1] * up[1] + R1[i][2] * up[2] for i in range(3)]
    return ur, rect.P1.tolist(), rect.P2.tolist()


def trunk_slopes(rect, ground, uc_px: float, vc_px: float, d_px: float):
    """``(slope_u, slope_d)`` of the vertical trunk through the rectified contact at disparity
    ``d_px`` (G's up axis from ``ground``, or the rectified camera's without one); None when the
    disparity is not usable or the trunk's image is degenerate.

    (Scalar arithmetic: this runs for every box, and NumPy's per-call cost dominates on 3-vectors.)
    """
    if not (math.isfinite(d_px) and d_px + rect.doffs_px > 0):
        return None
    ur, P1, P2 = _slope_constants(rect, ground)
    Z = rect.fB_px_m / (d_px + rect.doffs_px)
    X = (uc_px - rect.cx_px) * Z / rect.fx_px
    Y = (vc_px - rect.cy_px) * Z / rect.fy_px
    step = 0.05 * Z
    ul0, vl0 = _proj(P1, X, Y, Z)
    ur0, _ = _proj(P2, X, Y, Z)
    X1, Y1, Z1 = X + step * ur[0], Y + step * ur[1], Z + step * ur[2]
    ul1, vl1 = _proj(P1, X1, Y1, Z1)
    ur1, _ = _proj(P2, X1, Y1, Z1)
    dv = vl1 - vl0
    if abs(dv) < 1e-6:
        return None
    return (ul1 - ul0) / dv, ((ul1 - ur1) - (ul0 - ur0)) / dv


def box_outline_px(u_px: float, box, base_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Original-image points (2 + 2 * N_EDGE, 2) of a box: bottom-mid (column ``u_px``), top-mid,
    the two sides (at the pixel edges, so the silhouette's outer boundary).

    ``base_px``: how far above the box's bottom row each side's silhouette edge ends (left,
    right; :func:`edge_base_px`); the side is sampled from the top down to there only, since
    below it the silhouette is the narrower foot of the trunk, not its edge."""
    h = box.ymax - box.ymin
    bl, br = (min(max(float(b), 0.0), 0.5 * h) for b in base_px)
    return np.concatenate([
        [[u_px, box.ymax], [u_px, box.ymin]],
        np.stack([np.full(N_EDGE, box.xmin - 0.5), box.ymin + (h - bl) * _EDGE_FRACS], axis=1),
        np.stack([np.full(N_EDGE, box.xmax + 0.5), box.ymin + (h - br) * _EDGE_FRACS], axis=1)])


def edge_base_px(cam, box, u_px: float, pitch_deg: float = 0.0) -> tuple[float, float]:
    """Rows (original image, px) between a trunk box's bottom (the front ground contact) and the
    ground points of its two silhouette edges (left, right).

    The edges are the trunk's tangent lines seen from the camera; they meet the ground at the
    tangent points, which lie farther than the front contact: the nearer the image centre an
    edge is, the farther (at a bearing θ, half-angle α: the contact's depth over the edge's is
    ``(1 - sin α) cos θ / (cos α cos(θ ∓ α))``), so its end is higher in the image (5 px for the
    inner edge of a trunk at 3.5 m and 25° at 640x360, 1.8 px for the outer one). A box side
    sampled down to the box's bottom row there lies inside the edge's extension: taking it as
    the edge made a near trunk 0.4-0.6 px too narrow on its inner side and moved its centre
    outwards (bearings of trunks at 3-4.5 m 0.1 % too wide, which a drive turned into a 0.1 %
    too long map). A pinhole approximation from ``cam``'s K (distortion changes it by a few
    per cent of a few pixels); ``pitch_deg`` > 0 (looking down) raises the horizon."""
    K = cam.K
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    below = (box.ymax - cy) / fy + math.tan(math.radians(pitch_deg))   # depression of the contact
    if not below > 0:
        return 0.0, 0.0
    th = math.atan((u_px - cx) / fx)
    al = 0.5 * (box.xmax - box.xmin + 1) / fx * math.cos(th) ** 2
    if not 0 < al < 0.5:
        return 0.0, 0.0
    out = []
    for phi in (th - al, th + al):
        ratio = (1 - math.sin(al)) * math.cos(th) / (math.cos(al) * math.cos(phi))
        out.append(max(0.0, fy * below * (1.0 - ratio)))
    return out[0], out[1]


@lru_cache(maxsize=4)
def _down_rect(rect, ground) -> list:
    """G's down axis in the rectified frame (row 1 of R_G_cam @ R1^T), once per pair."""
    return (ground.T_G_cam[1, :3] @ rect.R1.T).tolist()


def _ground_disparity(rect, ground, uc_px, vc_px, min_distance_m, max_distance_m) -> float:
    """Disparity where the rectified pixel's ray meets the ground; NaN when it does not, or
    outside the working range."""
    if ground is None:
        return _NAN
    rx, ry = (uc_px - rect.cx_px) / rect.fx_px, (vc_px - rect.cy_px) / rect.fy_px
    down = _down_rect(rect, ground)
    ray_down = down[0] * rx + down[1] * ry + down[2]
    if ray_down <= 1e-6:
        return _NAN
    Z = ground.height_m / ray_down     # the ray (rx, ry, 1) has rectified z = 1
    if not min_distance_m <= Z <= max_distance_m:
        return _NAN
    return float(rect.disparity_from_depth(Z))


def trunk_geometry(rect, ground, outline_rect_px: np.ndarray, *, min_distance_m: float,
                   max_distance_m: float) -> TrunkGeometry | None:
    """The trunk's geometry from its box outline mapped into the rectified left image.

    The contact row is the rectified bottom-midpoint. The silhouette edges are NOT the mapped box
    corners: lens distortion bends the trunk's (straight) edges, so the box's vertical sides
    touch the silhouette at one row only. Mapped into the rectified image, each side becomes a
    curve that lies outside the trunk and touches its straight edge; the edge is the curve's
    extreme (measured across the trunk's image direction). The contact column is the centre of
    the two edges by angle (the axis ray of a cylinder bisects its tangent rays).

    Parameters
    ----------
    outline_rect_px : (2 + 2 * N_EDGE, 2) float
        :func:`box_outline_px` mapped into the rectified left image.
    min_distance_m, max_distance_m : float
        Working range of the ground-ray disparity ``d_ground_px``.

    Returns
    -------
    TrunkGeometry, or None when the mapped box is degenerate (no height, or edges crossed).
    """
    r = outline_rect_px.tolist()        # 2 + 2 N_EDGE points: Python floats beat NumPy's calls
    uc, vc = r[0]
    vtop = r[1][1]
    if not vc > vtop:
        return None
    d_ground = _ground_disparity(rect, ground, uc, vc, min_distance_m, max_distance_m)
    slope_u, slope_d = trunk_slopes(rect, ground, uc, vc, d_ground) or (0.0, 0.0)
    L, R = r[2:2 + N_EDGE], r[2 + N_EDGE:]

    def edges(sl, sr):
        """The left side's extreme and the right side's, across the trunk's image direction."""
        return max(x - sl * (y - vc) for x, y in L), min(x - sr * (y - vc) for x, y in R)

    el, er = edges(slope_u, slope_u)
    if not er > el:
        return None
    # each edge with its own image slope: vertical lines converge towards their vanishing point
    # (a camera pitched 4 deg: the two edges of a near trunk differ by 0.004 px per row, 0.5 px
    # over the box's height)
    sl = trunk_slopes(rect, ground, el, vc, d_ground)
    sr = trunk_slopes(rect, ground, er, vc, d_ground)
    if sl is not None and sr is not None:
        el, er = edges(sl[0], sr[0])
        if not er > el:
            return None
    a = 0.5 * (math.atan((el - rect.cx_px) / rect.fx_px) + math.atan((er - rect.cx_px) / rect.fx_px))
    return TrunkGeometry(rect.cx_px + rect.fx_px * math.tan(a), vc, el, er, vtop, slope_u, slope_d,
                         d_ground)


def band_grid(geom: TrunkGeometry, opts, *, min_cols: int = 3, dense: bool = False):
    """Rectified sample positions (rows, cols) of the trunk band: (h, w) float arrays.

    The band spans ``opts.band_frac`` of the box height above the contact (at most
    ``band_max_px`` rows, taken every ``row_step`` rows so that at most ``max_rows`` remain),
    ``gap_px`` (or 2 % of the height) above the contact, and the central ``central_frac`` of its
    width (at most ``max_cols`` columns, the central ones), sheared along the trunk's image
    direction; ``dense`` keeps every row and column (SGBM bands). ``opts``: LocateOptions.
    """
    half = 0.5 * (geom.ur_px - geom.ul_px)
    height = geom.vc_px - geom.vtop_px
    n_rows = int(min(max(round(opts.band_frac * height), 3), opts.band_max_px))
    step = 1 if dense else max(1, int(math.ceil(n_rows / opts.max_rows)))
    gap = max(opts.gap_px, 0.02 * height)
    rows = geom.vc_px - gap - np.arange(0, n_rows, step, dtype=float)
    n_cols = max(min_cols, int(round(2 * half * opts.central_frac)))
    if not dense:
        n_cols = min(n_cols, opts.max_cols)
    cols = np.arange(n_cols, dtype=float) - (n_cols - 1) / 2.0
    centre = 0.5 * (geom.ul_px + geom.ur_px) + geom.slope_u * (rows - geom.vc_px)
    xs = centre[:, None] + cols[None, :]
    ys = np.repeat(rows[:, None], xs.shape[1], axis=1)
    return xs, ys


def front_offset(central_frac: float) -> float:
    """1 - mean(sqrt(1 - t^2)) over t in [-c, c]: how far (in radii) the centre band's mean
    depth lies behind the front surface of a cylinder."""
    c = float(central_frac)
    mean = (0.5 * (c * math.sqrt(1 - c * c) + math.asin(c))) / c
    return 1.0 - mean


def front_disparity(rect, geom: TrunkGeometry, d_body_px: float, central_frac: float, ground=None):
    """``(d_front_px, radius_m)``: the contact's front-surface disparity and the trunk radius,
    from the disparity ``d_body_px`` of the band (the central ``central_frac`` of the width):
    radius from the silhouette, then the band's mean depth -> front surface. NaN radius (and
    ``d_body_px`` unchanged) when the depth is not finite.

    The silhouette's edges are the tangent planes through the camera centre; a vertical
    trunk's are vertical in G, so the half-angle α between them is half the difference of the
    edge rays' azimuths in G (``ground``: a GroundModel; without one, in the rectified frame),
    and ``sin α = r / ρ`` with ρ the horizontal distance from the camera to the axis, ``ρ - r``
    that of the front contact: ``r = (ρ - r) sin α / (1 - sin α)``. (The on-axis form
    ``tan α = w / 2 f`` of the silhouette width ``w`` overestimated an off-axis trunk's radius
    by about 1 / cos of its bearing: measured +10 % at 3 m, 1.5 m to the side, which pushed the
    axis 1 cm too far.)
    """
    Zb = float(rect.depth_from_disparity(d_body_px))
    if not math.isfinite(Zb):
        return d_body_px, _NAN
    fx, fy, cx, cy = rect.fx_px, rect.fy_px, rect.cx_px, rect.cy_px
    yr = (geom.vc_px - cy) / fy
    # rectified left frame -> G (R1 rotates the left camera frame into the rectified one)
    R_G_rect = None if ground is None else (ground.T_G_cam[:3, :3] @ rect.R1.T).tolist()

    def horizontal(u):
        """(x, z) in G (or the rectified frame) of the rectified ray through (u, vc) of depth 1."""
        xr = (u - cx) / fx
        if R_G_rect is None:
            return xr, 1.0
        (r00, r01, r02), _, (r20, r21, r22) = R_G_rect
        return r00 * xr + r01 * yr + r02, r20 * xr + r21 * yr + r22

    xl, zl = horizontal(geom.ul_px)
    xr_, zr = horizontal(geom.ur_px)
    xc, zc = horizontal(geom.uc_px)
    s = math.sin(0.5 * (math.atan2(xr_, zr) - math.atan2(xl, zl)))
    rho_per_z = math.hypot(xc, zc)       # horizontal distance per metre of rectified depth on the contact ray
    off = front_offset(central_frac)
    Zf = Zb
    radius = _NAN
    for _ in range(2):
        radius = Zf * rho_per_z * s / max(1e-9, 1 - s)
        Zf = Zb - off * radius / rho_per_z
    return float(rect.disparity_from_depth(Zf)), radius
