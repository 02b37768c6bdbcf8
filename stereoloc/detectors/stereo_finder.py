"""The detector-free stereo trunk finder: upright structures of trunk width standing on the ground.

No model and no training: a trunk is found from geometry alone.

1. Rectify the pair onto a canvas that covers the whole original image (the rectified view with
   ``alpha = 0`` crops the distorted borders, where trunks stand too) and compute SGBM disparity
   (:mod:`stereoloc.rectification`, :mod:`stereoloc.disparity`) on the rows that can see the
   height band; pixels without horizontal texture are dropped (SGBM's guesses there bridge
   neighbouring trunks).
2. Triangulate and fit the ground plane (:func:`stereoloc.ground.fit_ground_plane`; the rig's
   mount when the fit fails or is not wanted). Every point gets its height above the ground.
3. Keep the points in a **height band** above the ground (default 0.20-0.60 m): above grass,
   stones and the ground's own relief, below the canopy.
4. Accumulate them in a **u-disparity** grid (rectified column x disparity). An upright
   structure fills, in its columns, a number of rows close to the band's height at its depth
   (``band_height * d / B`` rows); ground clutter and the edges of the canopy do not. Occupied
   cells are joined into clusters (connected components, 8-neighbours; scipy).
5. A cluster is a trunk when its points cover the band's height (``min_coverage`` of its
   slices, and the top slice: weeds and stones end lower), its width, measured per slice
   across the viewing ray and corrected for SGBM's edge fattening, is inside the trunk
   diameter range (default 0.06-0.60 m: thinner is a stake or a wire post, wider a wall,
   a bush or a vehicle), and it is inside the working range.
6. Its box in the ORIGINAL left image: the rectified outline (edge columns, from the band's top
   (or the trunk's observed top) down to its ground contact, where the front of the trunk meets
   the locally re-estimated ground) mapped back with the rectification's point mapping
   (:meth:`Rectification.original_from_rect_left`). The box's bottom-midpoint is the front
   ground-contact point's pixel, so the boxes go through :func:`stereoloc.localisation.locate_pair`
   like any detector's.

Everything is in physical units (metres, and disparity pixels where the stereo noise lives), so
the same parameters serve any rig and resolution. Limits: a trunk hidden behind weeds taller
than the band, a canopy lower than the band, or two trunks touching at the same depth (one
wide cluster, rejected as too wide) are not found; adjust ``band_m`` and ``diameter_m``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..detection import Detection
from ..errors import DetectorError, LocalisationError, ValidationError
from .trunk_candidates import (ColumnGray, column_gray, column_runs, expected_rows, merge_narrow, split_run,
                               suppress_overlaps)

__all__ = ["StereoFinderConfig", "FoundTrunk", "FinderResult", "find_trunks", "StereoTrunkFinder"]


@dataclass(frozen=True)
class StereoFinderConfig:
    """Parameters of the stereo trunk finder (physical units).

    Parameters
    ----------
    band_m : (low, high)
        Height band above the ground where trunks are looked for, metres. Low: above grass and
        stones; high: below the canopy's underside.
    diameter_m : (min, max)
        Trunk diameters accepted, metres.
    min_distance_m, max_distance_m : float
        Working range (horizontal distance from the camera's foot point), metres.
    min_coverage : float
        Share of the band's height slices a trunk's points must cover.
    column_fill : float
        A u-disparity cell is occupied when its column holds at least this share of the rows
        an upright surface spanning the band would fill at that disparity.
    slice_m : float
        Height slice for coverage and width, metres.
    disparity_bin_px : float
        Disparity resolution of the grid, px (about twice the SGBM noise).
    min_score : float
        Lowest score kept (score = coverage x fill, in [0, 1]).
    ground : {"auto", "mount"}
        ``"auto"``: fit the ground plane per pair (falls back to the rig's mount when the fit
        fails), as locate's ``--ground auto``; ``"mount"``: use the mount. ``"fit"`` is accepted
        as an alias of ``"auto"`` (its old name) and stored as ``"auto"``.
    max_tilt_deg : float
        A fitted ground tilted more than this from the mount's is rejected (mount used).
    step_px : int
        Pixel subsampling of the disparity map (1 = every pixel).
    max_top_m : float
        How far up the trunk is followed for its box's top, metres above the ground.
    min_texture_grey_px : float
        Pixels whose SGBM window has less horizontal texture (mean |dI/dx|, grey levels per
        pixel) are not used: their disparity is SGBM's guess (:func:`texture_map`). 0 disables.
    """

    band_m: tuple[float, float] = (0.20, 0.60)
    diameter_m: tuple[float, float] = (0.06, 0.60)
    min_distance_m: float = 1.5
    max_distance_m: float = 12.0
    min_coverage: float = 0.7
    column_fill: float = 0.3
    slice_m: float = 0.05
    disparity_bin_px: float = 0.5
    min_score: float = 0.25
    ground: str = "auto"
    max_tilt_deg: float = 25.0
    step_px: int = 1
    max_top_m: float = 2.5
    min_texture_grey_px: float = 1.0

    def __post_init__(self):
        lo, hi = (float(v) for v in self.band_m)
        if not 0.0 <= lo < hi <= 5.0:
            raise ValidationError(f"need 0 <= low < high <= 5 m, got {self.band_m}", field="band_m")
        object.__setattr__(self, "band_m", (lo, hi))
        dlo, dhi = (float(v) for v in self.diameter_m)
        if not 0.0 < dlo < dhi <= 5.0:
            raise ValidationError(f"need 0 < min < max <= 5 m, got {self.diameter_m}", field="diameter_m")
        object.__setattr__(self, "diameter_m", (dlo, dhi))
        if not 0.0 < self.min_distance_m < self.max_distance_m:
            raise ValidationError(f"need 0 < min_distance_m < max_distance_m, got "
                                  f"{self.min_distance_m}, {self.max_distance_m}", field="max_distance_m")
        for name in ("min_coverage", "column_fill", "min_score"):
            v = float(getattr(self, name))
            if not 0.0 <= v <= 1.0:
                raise ValidationError(f"must be in [0, 1], got {v}", field=name)
        if not 0.0 < self.slice_m <= (hi - lo):
            raise ValidationError(f"must be in (0, band height], got {self.slice_m}", field="slice_m")
        if not self.min_texture_grey_px >= 0:
            raise ValidationError(f"must be >= 0, got {self.min_texture_grey_px}", field="min_texture_grey_px")
        if not self.disparity_bin_px > 0:
            raise ValidationError(f"must be > 0, got {self.disparity_bin_px}", field="disparity_bin_px")
        if self.ground == "fit":                 # the old name of "auto"
            object.__setattr__(self, "ground", "auto")
        if self.ground not in ("auto", "mount"):
            raise ValidationError(f"must be 'auto' or 'mount', got {self.ground!r}", field="ground")
        if int(self.step_px) != self.step_px or self.step_px < 1:
            raise ValidationError(f"must be an integer >= 1, got {self.step_px}", field="step_px")

    def replace(self, **changes) -> "StereoFinderConfig":
        return replace(self, **changes)


@dataclass(frozen=True)
class FoundTrunk:
    """One trunk found by geometry.

    Attributes
    ----------
    box : Detection
        Box in the ORIGINAL left image (bottom-midpoint = the front ground-contact pixel).
    x_m, z_m : float
        Front ground-contact point in the ground frame G (the finder's own estimate; the
        localisation refines it).
    distance_m : float
        ``sqrt(x^2 + z^2)``.
    diameter_m : float
        Width across the viewing ray, corrected for edge fattening.
    coverage : float
        Share of the band's slices covered.
    fill : float
        Valid points / pixels the trunk spans in the band.
    n_points : int
    score : float
        ``coverage * fill`` in [0, 1]: how completely the trunk's band was measured.
    """

    box: Detection
    x_m: float
    z_m: float
    distance_m: float
    diameter_m: float
    coverage: float
    fill: float
    n_points: int
    score: float


@dataclass(frozen=True, eq=False)
class FinderResult:
    """Everything :func:`find_trunks` found in one pair.

    ``ground`` is the GroundModel used (``source`` "fit" or "mount"); ``rejected`` says why
    clusters were not trunks, as ``(reason, count)``; ``flags`` holds ``"ground_fit_failed"``
    when the mount had to stand in for the fit.
    """

    trunks: tuple[FoundTrunk, ...]
    ground: object
    n_band_points: int
    rejected: tuple[tuple[str, int], ...] = field(default_factory=tuple)
    flags: tuple[str, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------------------------
def texture_map(image: np.ndarray, block_size: int) -> np.ndarray:
    """Mean absolute horizontal gradient (grey levels per pixel) over ``block_size`` windows.

    SGBM matches along rows; where a window has no horizontal texture (sky, the smooth far
    ground between trunks) its disparity is propagated from the neighbours and cannot be
    trusted (OpenCV's StereoBM calls the same test ``textureThreshold``).
    """
    import cv2

    from ..disparity import to_gray

    g = to_gray(image).astype(np.float32)
    gx = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)) / 8.0
    k = int(block_size) | 1
    return cv2.boxFilter(gx, -1, (k, k))


def _roi_rows(rect, ground, cfg) -> int:
    """First rectified row that can see the band (plus a margin for the trunk's top)."""
    top = min(cfg.max_top_m, cfg.band_m[1] + 0.5)
    xs = np.linspace(-15.0, 15.0, 31)
    zs = np.array([cfg.min_distance_m, 3.0, 6.0, cfg.max_distance_m])
    X, Z = np.meshgrid(xs, zs)
    p_G = np.stack([X.ravel(), np.full(X.size, -top), Z.ravel()], axis=1)
    T_cam_G = np.linalg.inv(ground.T_G_cam)
    p_left = p_G @ T_cam_G[:3, :3].T + T_cam_G[:3, 3]
    p_rect = rect.rect_from_left(p_left)
    ok = p_rect[:, 2] > 0.1
    if not np.any(ok):
        return 0
    v = p_rect[ok, 1] / p_rect[ok, 2] * rect.fy_px + rect.cy_px
    return int(np.clip(np.floor(v.min()) - 8, 0, rect.size.height - 1))


def _ground_model(rect, disp, rig, cfg, flags):
    from ..ground import fit_ground_plane, ground_from_mount, ground_points

    mount = rig.mount
    if cfg.ground == "auto":
        try:
            pts = ground_points(rect, disp, step_px=2, max_distance_m=cfg.max_distance_m)
            return fit_ground_plane(pts, prior_mount=mount, max_tilt_deg=cfg.max_tilt_deg)
        except LocalisationError:
            flags.append("ground_fit_failed")
    if mount is None:
        raise DetectorError("the ground plane could not be fitted and the rig has no mount "
                            "(height, pitch, roll) to fall back on", field="ground")
    return ground_from_mount(mount)


def find_trunks(rig, left_bgr: np.ndarray, right_bgr: np.ndarray, config: StereoFinderConfig | None = None,
                *, rect=None, diagnostics: list | None = None) -> FinderResult:
    """Find upright trunks in one ORIGINAL stereo pair (see the module docs).

    Parameters
    ----------
    rig : StereoRig
        Calibrated rig (its ``mount`` is the fallback ground and the ground fit's prior).
    left_bgr, right_bgr : (H, W[, 3]) uint8
        Original images of the rig's size.
    config : StereoFinderConfig, optional
    rect : Rectification, optional
        ``rectify(rig)`` when not given.
    diagnostics : list, optional
        When given, one dict per cluster is appended (rectified columns, disparity, depth,
        diameter, coverage, fill, and ``reason`` = ``"trunk"`` or why it was rejected): what to
        look at when a trunk is not found.

    Returns
    -------
    FinderResult, trunks nearest first.
    """

    from ..disparity import compute_disparity, sgbm_preset
    from ..rectification import rectify

    cfg = config or StereoFinderConfig()
    if rect is None:
        rect = rectify(rig)
    rect.check_images(left_bgr, right_bgr)
    W, H = rect.size.as_tuple()
    # no left-right check: it did not remove what SGBM smears into the textureless background
    # between trunks (the texture mask below does), and it doubles the SGBM time
    preset = sgbm_preset(rect.size, rect=rect, min_distance_m=cfg.min_distance_m)
    flags: list[str] = []
    # a canvas wider than the rectified image: trunks at the border of the ORIGINAL image can
    # lie outside the rectified view (alpha = 0 crops the distorted borders); columns u0 .. u1
    # in rectified coordinates, u0 further left by the disparity range so the border can match
    u_lo, u_hi = _original_extent_u(rect)
    u0 = int(np.floor(u_lo)) - preset.max_disparity - preset.block_size
    u1 = max(W, int(np.ceil(u_hi)) + 1)
    rl = _remap(left_bgr, _canvas_maps(rect, "left", u0, u1))
    rr = _remap(right_bgr, _canvas_maps(rect, "right", u0, u1))
    c_img = slice(-u0, -u0 + W)                  # the rectified image's own columns

    # ground first from the lower half (cheap), then the rows that can see the band
    disp = compute_disparity(rl, rr, preset, roi=(0, H // 2, u1 - u0, H - H // 2))
    ground = _ground_model(rect, np.ascontiguousarray(disp[:, c_img]), rig, cfg, flags)
    y0 = _roi_rows(rect, ground, cfg)
    if y0 < H // 2:
        disp[y0:H // 2] = compute_disparity(rl, rr, preset, roi=(0, y0, u1 - u0, H // 2 - y0))[y0:H // 2]

    s = int(cfg.step_px)
    vv, uu = np.mgrid[y0:H:s, 0:u1 - u0:s]
    dd = disp[y0:H:s, 0:u1 - u0:s]
    ok = np.isfinite(dd) & (dd + rect.doffs_px > 0)
    if cfg.min_texture_grey_px > 0:
        ok &= texture_map(rl, preset.block_size)[y0:H:s, 0:u1 - u0:s] >= cfg.min_texture_grey_px
    u, v, d = (uu[ok] + u0).astype(float), vv[ok].astype(float), dd[ok].astype(float)
    p_rect = rect.points_from_disparity(np.stack([u, v], axis=1), d)
    T_G_rect = ground.T_G_cam @ rect.T_left_rect         # one transform for all points
    p_G = p_rect @ T_G_rect[:3, :3].T + T_G_rect[:3, 3]
    h = -p_G[:, 1]
    rng = np.hypot(p_G[:, 0], p_G[:, 2])
    in_range = (rng >= cfg.min_distance_m * 0.8) & (rng <= cfg.max_distance_m * 1.1) & (p_G[:, 2] > 0)
    lo, hi = cfg.band_m
    band = in_range & (h >= lo) & (h <= hi)
    uB, vB, dB, hB = u[band], v[band], d[band], h[band]
    n_band = int(band.sum())
    rejected: dict[str, int] = {}
    if n_band == 0:
        return FinderResult((), ground, 0, (), tuple(flags))

    cands = _band_candidates(uB, vB, dB, hB, rect, cfg, preset, (u0, u1), rl, rr, rejected, diagnostics)
    cands = suppress_overlaps(cands, rect, cfg, (preset.block_size - 1) // 2, rejected)
    trunks = []
    for c in cands:
        t = _trunk_from_candidate(c, rect, ground, cfg, p_G, h, u, d, s)
        if t is None:
            _count(rejected, "out_of_range")
            continue
        trunks.append(t)
    trunks.sort(key=lambda t: t.distance_m)
    return FinderResult(tuple(trunks), ground, n_band, tuple(sorted(rejected.items())), tuple(flags))


def _band_candidates(uB, vB, dB, hB, rect, cfg, preset, cols, rl, rr, rejected: dict,
                     diagnostics: list | None) -> list[dict]:
    """The trunk candidates among the band points ``uB, vB, dB, hB`` (rectified canvas columns
    ``cols = (u0, u1)``): clusters of a u-disparity grid, split into column runs, each judged by
    :func:`evaluate`; narrow silhouette pairs merged. Rejections are counted in ``rejected``."""
    from scipy import ndimage

    u0, u1 = cols
    s = int(cfg.step_px)
    lo, hi = cfg.band_m
    # u-disparity grid of the band points; a cell is occupied when its column holds a good
    # share of the rows an upright surface spanning the band would fill at that disparity
    dbin = float(cfg.disparity_bin_px)
    d_lo = float(dB.min())
    di = np.floor((dB - d_lo) / dbin).astype(np.int64)
    ui = np.floor((uB - u0) / s).astype(np.int64)
    n_u, n_d = int((u1 - u0) // s + 1), int(di.max() + 2)
    grid = np.bincount(ui * n_d + di, minlength=n_u * n_d).reshape(n_u, n_d).astype(np.float64)
    grid = ndimage.uniform_filter1d(grid, size=3, axis=1, mode="constant") * 3.0
    d_centre = d_lo + (np.arange(n_d) + 0.5) * dbin
    # rows spanned by the band at disparity d: band height * fy / Z, with 1 / Z = (d + doffs) / (f B)
    rows_expected = expected_rows(d_centre, rect, hi - lo, s)
    occupied = grid >= np.maximum(3.0, cfg.column_fill * rows_expected)[None, :]
    labels, n_lab = ndimage.label(occupied, structure=np.ones((3, 3), bool))
    if n_lab == 0:
        return []
    point_label = labels[ui, di]

    order = np.argsort(point_label, kind="stable")
    sorted_lab = point_label[order]
    starts = np.searchsorted(sorted_lab, np.arange(1, n_lab + 1), side="left")
    ends = np.searchsorted(sorted_lab, np.arange(1, n_lab + 1), side="right")
    n_slices = max(1, int(round((hi - lo) / cfg.slice_m)))
    block_fat_px = (preset.block_size - 1) / 2.0      # SGBM widens foreground by ~half a block

    gray = ColumnGray(column_gray(rl), u0, column_gray(rr))
    cands, narrow = [], []
    for lab in range(n_lab):
        idx_all = order[starts[lab]:ends[lab]]
        if idx_all.size < 10:
            _count(rejected, "too_few_points")
            continue
        # a cluster can hold several trunks bridged by stray disparities: split it into runs of
        # columns that are filled over the band's height at one disparity
        # ... and a run into the trunks of a row SGBM put at one disparity (split_run)
        for idx, c in [p for run in column_runs(idx_all, uB, dB, rect, cfg, s)
                       for p in split_run(run, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray)]:
            if diagnostics is not None:
                diagnostics.append({k: v for k, v in c.items() if k != "v_band"})
            if c["reason"] != "trunk":
                if c["reason"] == "width" and c["diameter"] < cfg.diameter_m[0]:
                    narrow.append((idx, c))
                _count(rejected, c["reason"])
                continue
            cands.append(c)
    # a trunk whose face has no texture (in shadow, smooth bark) leaves only its two silhouette
    # edges in the band: two runs too narrow for a trunk, at one depth, a trunk's width apart
    for c in merge_narrow(narrow, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray):
        if diagnostics is not None:
            diagnostics.append({k: v for k, v in c.items() if k != "v_band"})
        cands.append(c)

    return cands


def _count(rejected: dict, reason: str) -> None:
    rejected[reason] = rejected.get(reason, 0) + 1


@lru_cache(maxsize=8)
def _canvas_maps(rect, side: str, u0: int, u1: int):
    """Remap tables of the rectified columns ``u0 .. u1`` (all rows) of ``side`` (cached per
    rectification: computing the part outside the rectified image projects every pixel)."""
    W, H = rect.size.as_tuple()
    if rect.identity or u0 >= 0 and u1 <= W:
        return rect.window_maps(side, u0, 0, u1, H)
    parts = []
    if u0 < 0:
        parts.append(rect.window_maps(side, u0, 0, 0, H))           # projected: left of the view
    parts.append(rect.window_maps(side, max(u0, 0), 0, min(u1, W), H))  # the stored maps
    if u1 > W:
        parts.append(rect.window_maps(side, W, 0, u1, H))
    return (np.ascontiguousarray(np.hstack([m[0] for m in parts]), dtype=np.float32),
            np.ascontiguousarray(np.hstack([m[1] for m in parts]), dtype=np.float32))


def _remap(image, maps):
    import cv2

    return cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0)


def _original_extent_u(rect) -> tuple[float, float]:
    """Rectified columns spanned by the ORIGINAL left image's left and right borders."""
    W, H = rect.size.as_tuple()
    ys = np.linspace(-0.5, H - 0.5, 25)
    border = np.concatenate([np.stack([np.full_like(ys, -0.5), ys], 1),
                             np.stack([np.full_like(ys, W - 0.5), ys], 1)])
    r = rect.rect_from_original_left(border)
    r = r[np.all(np.isfinite(r), axis=1)]
    if r.size == 0:
        return 0.0, float(W)
    # no wider than half an image on either side (a fisheye's rectified border runs away)
    return max(float(r[:, 0].min()), -0.5 * W), min(float(r[:, 0].max()), 1.5 * W)


def _trunk_from_candidate(c, rect, ground, cfg, p_G, h, u_all, d_all, s):
    u_mid = 0.5 * (c["u_left"] + c["u_right"])
    # the trunk's front surface at its centre column, in G
    p_rect = rect.points_from_disparity(np.array([[u_mid, c["v_band"]]]), np.array([c["d"]]))
    front_G = ground.ground_from_cam(rect.left_from_rect(p_rect))[0]
    x, z = float(front_G[0]), float(front_G[2])
    dist = math.hypot(x, z)
    if not (cfg.min_distance_m <= dist <= cfg.max_distance_m):
        return None
    # the contact is on the fitted plane (h = 0). A local ground height from the points around
    # the base was tried: grass and weeds bias it upwards (several px at 8 m)
    # follow the trunk up for the box's top: slices above the band still filled in its columns
    top_h = _observed_top(c, rect, p_G, h, u_all, d_all, cfg, s)
    T_cam_G = np.linalg.inv(ground.T_G_cam)

    def rect_px(points_G):
        p_left = points_G @ T_cam_G[:3, :3].T + T_cam_G[:3, 3]
        q = rect.rect_from_left(p_left)
        return np.stack([q[:, 0] / q[:, 2] * rect.fx_px + rect.cx_px,
                         q[:, 1] / q[:, 2] * rect.fy_px + rect.cy_px], axis=1)

    contact_r, top_r = rect_px(np.array([[x, 0.0, z], [x, -top_h, z]]))
    # the outline in the rectified image: the edge columns from the top down to the contact
    v_top, v_bot = float(top_r[1]), float(contact_r[1])
    if not v_bot > v_top:
        return None
    vs = np.linspace(v_top, v_bot, 9)
    # the axis leans in the rectified image when the camera is rolled: follow it
    lean = (top_r[0] - contact_r[0]) / (v_top - v_bot)
    cols = contact_r[0] + lean * (vs - v_bot)
    half = 0.5 * (c["u_right"] - c["u_left"]) + 0.5          # pixel-centre -> silhouette edge
    outline = np.concatenate([np.stack([cols - half, vs], 1), np.stack([cols + half, vs], 1)])
    orig = rect.original_from_rect_left(outline)
    contact_o = rect.original_from_rect_left(contact_r[None, :])[0]
    W, Hh = rect.size.as_tuple()
    xmin = float(orig[:, 0].min()) + 0.5
    xmax = float(orig[:, 0].max()) - 0.5
    if xmax < xmin:
        xmin = xmax = 0.5 * (xmin + xmax)
    ymin = float(orig[:, 1].min()) + 0.5
    # the box's last row is the last pixel row ON the trunk, as a person labels it: its centre
    # lies half a pixel above the contact point on the silhouette's edge
    ymax = float(contact_o[1]) - 0.5
    box = Detection(xmin, ymin, xmax, ymax, score=float(c["score"]), class_id=0, class_name="trunk")
    box, _ = box.clipped(W, Hh)
    if box.is_degenerate or box.is_outside(W, Hh):
        return None
    # (x, z) is the trunk's front surface seen at band height, straight above its front
    # ground-contact point (docs/conventions.md)
    return FoundTrunk(box=box, x_m=x, z_m=z, distance_m=dist, diameter_m=float(c["diameter"]),
                      coverage=float(c["coverage"]), fill=float(c["fill"]), n_points=int(c["n"]),
                      score=float(c["score"]))


def _observed_top(c, rect, p_G, h, u_all, d_all, cfg, s):
    lo, hi = cfg.band_m
    tol = max(0.5, 0.04 * c["d"])
    m = ((u_all >= c["u_left"]) & (u_all <= c["u_right"]) & (np.abs(d_all - c["d"]) < tol)
         & (h > hi) & (h < cfg.max_top_m))
    if not np.any(m):
        return hi
    cols = max(1.0, (c["u_right"] - c["u_left"]) / s + 1)
    rows_per_slice = cfg.slice_m * rect.fy_px / c["Z"] / s
    need = max(2.0, 0.2 * rows_per_slice * cols)
    counts = np.bincount(((h[m] - hi) / cfg.slice_m).astype(int),
                         minlength=int((cfg.max_top_m - hi) / cfg.slice_m) + 1)
    top = hi
    for k, n in enumerate(counts):
        if n < need:
            break
        top = hi + (k + 1) * cfg.slice_m
    return min(top, cfg.max_top_m)


class StereoTrunkFinder:
    """The stereo trunk finder as a detector: ``detect_pair(left, right) -> list[Detection]``.

    Parameters
    ----------
    rig : StereoRig
    config : StereoFinderConfig, optional
    """

    names = {0: "trunk"}
    #: Its boxes' bottom edges are its own depth estimate put on the ground, not image evidence
    #: of the contact: ``locate`` must not take the ground ray's depth from them
    #: (``LocateOptions.ground_ray_fallback``), which would only return the finder's estimate
    #: with an exact box's sigma.
    box_bottom_from_depth = True

    def __init__(self, rig, config: StereoFinderConfig | None = None):
        if rig is None:
            raise DetectorError("the stereo trunk finder needs the calibrated rig", field="rig")
        self.rig = rig
        self.config = config or StereoFinderConfig()

    def find(self, left_bgr, right_bgr) -> FinderResult:
        from ..rectification import rectify

        rect = rectify(self.rig)
        rect.check_images(left_bgr, right_bgr)
        return find_trunks(self.rig, left_bgr, right_bgr, self.config, rect=rect)

    def detect_pair(self, left_bgr, right_bgr) -> list[Detection]:
        """Boxes (ORIGINAL left image) of the trunks found, nearest first."""
        if right_bgr is None:
            raise DetectorError("the stereo trunk finder needs the right image too", field="right")
        return [t.box for t in self.find(left_bgr, right_bgr).trunks]

    def __repr__(self) -> str:
        c = self.config
        return (f"StereoTrunkFinder(band_m={c.band_m}, diameter_m={c.diameter_m}, "
                f"range_m=({c.min_distance_m}, {c.max_distance_m}))")
