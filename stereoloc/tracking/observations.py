"""One pair's trunk observations for tracking and mapping: the trunk axes in that pair's
ground frame G with a full 2x2 covariance, and the trunk diameters with their σ.

``TrunkFix`` carries ``sigma_x_m, sigma_z_m`` and ``sigma_distance_m`` but no correlation. A
stereo fix's error is an ellipse along the ray from the camera's foot point (range from the
disparity) and across it (the bottom-midpoint's column): Σ = R diag(σ_r², σ_t²) Rᵀ with R the
ray's direction. ``σ_x² + σ_z² = σ_r² + σ_t²`` gives σ_t from the three σ of the fix. The axis
is the contact pushed back by the radius along the ray, so half the diameter's σ adds to σ_r.

Part of locate's range σ is not the pair's noise: its surface term (``sigma_surface_frac`` × radius,
the front surface's depth behind the band) and the diameter's model term describe the trunk, the
same from every pair, so fusing a tree's observations as if they were independent would count
them n times over. The map's factors take the rest, the pair's own noise (disparity, box edges):
measured on the tuning drives, the scatter of a tree's observations about their mean is 1.07-1.10
of that own σ at 3-9 m at 640x360 (0.70-0.78 at 1280x720, 1.08 at 9-12 m). What a tree's
observations really share was measured per tree (the mean error of its observations minus the
per-pair scatter's share, a one-way random-effects split): 0.10 / 0.05 of the radius along the
ray and about 0 across it for trees without a stake beside them (640x360 / 1280x720, 86 / 79
trees), 0.17-0.21 r along and 0.08 r across for the 15 % with one (18 / 6 trees). So a constant
per-trunk part (:data:`SHARED_RANGE_REL`, :data:`SHARED_TANGENT_REL`, here 0) is not what
describes them: most trees share little, a few (an occluder beside the trunk) a lot, and those
show it as a scatter beyond their own noise (:func:`stereoloc.mapping.shared.excess_scatter`).
An observation carries its total σ (``cov_m2``, ``sigma_range_m``, ``sigma_tangent_m``: what
one pair's fix is off by, for tracking) and the shared part of each (``shared_range_m``,
``shared_tangent_m``): the fused tree gets the shared part once (:mod:`stereoloc.mapping.shared`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..locate_options import LocateOptions

_SURFACE_FRAC = LocateOptions().sigma_surface_frac

__all__ = ["PairObservations", "observations_from_fixes", "DIAMETER_SIGMA_REL", "SHARED_RANGE_REL",
           "SHARED_TANGENT_REL"]

#: Relative σ of a box-width diameter beyond the box-edge noise (silhouette vs. the cylinder,
#: bark texture): a model term, kept explicit.
DIAMETER_SIGMA_REL = 0.05

#: σ of the error a tree's observations share along the ray, relative to its radius, taken as a
#: constant of every trunk: 0. Measured 0.10 / 0.05 r (640x360 / 1280x720) for the trees without
#: an occluder beside them, which their own σ at 1280x720 already over-states by more than that;
#: adding 0.05 r made the tuning drives' err/σ 0.92 / 0.81 on average instead of 0.98 / 1.05
#: (docs/mapping.md). The trunks that do share an error are found by their scatter instead.
SHARED_RANGE_REL = 0.0

#: σ of the error a tree's observations share across the ray, relative to its radius: 0 (measured
#: 0.00 / 0.01 r without an occluder beside the trunk, as above).
SHARED_TANGENT_REL = 0.0


def _ro(a, dtype=float):
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PairObservations:
    """The usable trunk observations of one pair.

    pair : int
        Index of the pair in the drive.
    image : str
        The pair's name (locate's ``image`` column).
    fix_index : (K,) int
        Index of each observation in the pair's list of fixes.
    xz_m : (K, 2) float
        Trunk axis ``(x_m, z_m)`` on the ground, this pair's G.
    cov_m2 : (K, 2, 2) float
        Covariance of ``xz_m`` (m²).
    range_m, bearing_rad : (K,) float
        Polar form of ``xz_m`` from G's origin; bearing ``atan2(x, z)`` (> 0 to the right).
    sigma_range_m, sigma_tangent_m : (K,) float
        σ along and across the ray (the pair's noise and the trunk's shared part together).
    diameter_m, sigma_diameter_m : (K,) float
    shared_range_m, shared_tangent_m : (K,) float or None
        The part of ``sigma_range_m`` / ``sigma_tangent_m`` that every observation of the same
        tree shares (fully correlated between pairs); None: none.
    band_offset_m : (K,) float or None
        Each fix's ``band_offset_m`` (:class:`~stereoloc.fixes.TrunkFix`: how much farther the
        contact is at the disparity most of its band's columns see; NaN: not measured), read per
        tree by :func:`stereoloc.mapping.shared.band_offset_bias`; None: none.
    """

    pair: int
    image: str
    fix_index: np.ndarray
    xz_m: np.ndarray
    cov_m2: np.ndarray
    range_m: np.ndarray
    bearing_rad: np.ndarray
    sigma_range_m: np.ndarray
    sigma_tangent_m: np.ndarray
    diameter_m: np.ndarray
    sigma_diameter_m: np.ndarray
    shared_range_m: np.ndarray | None = None
    shared_tangent_m: np.ndarray | None = None
    band_offset_m: np.ndarray | None = None

    def __len__(self) -> int:
        return int(len(self.fix_index))


def observations_from_fixes(pair: int, image: str, fixes, *, focal_px: float, box_sigma_px: float = 0.5,
                            sigma_floor_m: float = 0.002, use_truncated: bool = False,
                            surface_frac: float = _SURFACE_FRAC, shared_range_rel: float = SHARED_RANGE_REL,
                            shared_tangent_rel: float = SHARED_TANGENT_REL) -> PairObservations:
    """The ``ok`` fixes of one pair with a finite axis as observations.

    A ``truncated`` box (touching the image border) is left out unless ``use_truncated``: its
    bottom-midpoint is not the trunk's middle, so its position is biased by an unknown amount.

    Parameters
    ----------
    fixes : sequence of TrunkFix
        One pair's fixes, in locate's order.
    focal_px : float
        Rectified focal length, for the box-width part of the diameter's σ.
    box_sigma_px : float
        σ of one box edge (as in LocateOptions).
    sigma_floor_m : float
        Lower bound of the pair's own part of σ_r and σ_t (numerical safety for the
        information matrices).
    surface_frac : float
        Locate's surface term (``LocateOptions.sigma_surface_frac``), which the fixes' range σ
        holds and the shared part replaces.
    shared_range_rel, shared_tangent_rel : float
        The shared part along and across the ray, relative to the radius.
    """
    rows = []
    for k, f in enumerate(fixes):
        if f.status != "ok" or ("truncated" in f.flag_set and not use_truncated):
            continue
        vals = (f.axis_x_m, f.axis_z_m, f.sigma_x_m, f.sigma_z_m, f.sigma_distance_m)
        if not all(math.isfinite(v) for v in vals):
            continue
        rows.append((k, *vals, f.diameter_m, f.distance_m, f.band_offset_m))
    n = len(rows)
    a = np.array(rows, dtype=float).reshape(n, 9)
    k, ax, az, sx, sz, sd, diam, dist, band = a.T
    rng_m = np.hypot(ax, az)
    bearing = np.arctan2(ax, az)
    # diameter: two box edges at the trunk's distance, plus the relative model term and the
    # range's share (D ∝ 1/Z at a fixed pixel width)
    with np.errstate(invalid="ignore"):
        s_diam = np.sqrt((math.sqrt(2.0) * box_sigma_px * dist / float(focal_px)) ** 2
                         + (DIAMETER_SIGMA_REL * diam) ** 2 + (diam * sd / np.maximum(dist, 1e-6)) ** 2)
    s_r = np.sqrt(sd ** 2 + np.where(np.isfinite(s_diam), s_diam / 2.0, 0.0) ** 2)
    s_t = np.sqrt(np.clip(sx ** 2 + sz ** 2 - sd ** 2, 0.0, None))
    # the trunk's part: out go locate's surface term and the diameter's model term (both per
    # trunk, taken as the pair's noise there), in comes the measured shared part; the pair's own
    # noise (disparity, box edges) is what is left, at least 30 % of the total as a safeguard
    radius = np.where(np.isfinite(diam), diam / 2.0, 0.0)
    own_r2 = s_r ** 2 - (float(surface_frac) * radius) ** 2 - (DIAMETER_SIGMA_REL * radius) ** 2
    own_r = np.sqrt(np.maximum(own_r2, (0.3 * s_r) ** 2))
    own_r, own_t = np.maximum(own_r, sigma_floor_m), np.maximum(s_t, sigma_floor_m)
    sh_r, sh_t = float(shared_range_rel) * radius, float(shared_tangent_rel) * radius
    s_r, s_t = np.hypot(own_r, sh_r), np.hypot(own_t, sh_t)
    # ray direction in (x, z): (sin b, cos b); across: (cos b, -sin b)
    e_r = np.stack([np.sin(bearing), np.cos(bearing)], axis=1)
    e_t = np.stack([np.cos(bearing), -np.sin(bearing)], axis=1)
    cov = (s_r[:, None, None] ** 2 * e_r[:, :, None] * e_r[:, None, :]
           + s_t[:, None, None] ** 2 * e_t[:, :, None] * e_t[:, None, :])
    return PairObservations(pair=int(pair), image=str(image), fix_index=_ro(k, int), xz_m=_ro(np.stack([ax, az], 1)),
                            cov_m2=_ro(cov), range_m=_ro(rng_m), bearing_rad=_ro(bearing),
                            sigma_range_m=_ro(s_r), sigma_tangent_m=_ro(s_t), diameter_m=_ro(diam),
                            sigma_diameter_m=_ro(s_diam), shared_range_m=_ro(sh_r), shared_tangent_m=_ro(sh_t),
                            band_offset_m=_ro(band))
