"""Disparity of the stereo finder's candidates re-measured on the images, column by column.

SGBM's sub-pixel disparities lock onto whole pixels, and its blocks spill a trunk's disparity
half a block over the background: at the far end of a small-baseline rig (3-4 px of disparity)
two trunks of a row 1.5 m apart in depth come out of SGBM at nearly the same disparity, as one
candidate. Here every column of a candidate gets its own disparity, by zero-mean normalised
cross-correlation (ZNCC) of a block-wide patch with the right image over sub-pixel shifts
(:func:`column_profile`). From that profile:

- :func:`split_columns` cuts a run of columns where the disparity steps by more than the
  profile's noise and more than a single cylinder's centre-to-edge relief allows;
- :func:`central_disparity` is the median over the columns whose patch lies inside the trunk
  (a single patch over the SGBM-widened width mixes in the background behind the trunk).

Columns are those of the grey canvas of :class:`~stereoloc.detectors.trunk_candidates.ColumnGray`
(rectified column = canvas column + ``u0``), rows those of the rectified image.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The re-measurement searches this far (px) around the candidate's disparity, in steps of this.
SEARCH_PX, STEP_PX = 1.5, 0.1
#: ... and keeps a column only when its patch correlates at least this well (ZNCC).
MIN_ZNCC = 0.6
#: SGBM's sub-pixel step (px): the finest disparity difference its input can carry, the floor
#: of the profile's noise.
SGBM_STEP_PX = 1.0 / 16
#: A step is a cut when it exceeds this many robust standard deviations of the profile.
STEP_SIGMAS = 4.0
#: 1.4826 x median absolute deviation = the standard deviation of a normal distribution.
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True, eq=False)
class ColumnProfile:
    """Per-column disparity of a candidate.

    Attributes
    ----------
    u_px : (N,) float
        Rectified columns (patch centres).
    d_px : (N,) float
        Disparity of the patch centred there, NaN where the match was weak, flat or at the
        search's end.
    """

    u_px: np.ndarray
    d_px: np.ndarray

    def valid(self, lo: float = -np.inf, hi: float = np.inf) -> np.ndarray:
        """Finite disparities of the columns ``lo <= u <= hi``."""
        m = (self.u_px >= lo) & (self.u_px <= hi) & np.isfinite(self.d_px)
        return self.d_px[m]


def column_profile(canvas, u_left: float, u_right: float, v0: float, v1: float, d0: float,
                   half_px: int) -> ColumnProfile:
    """ZNCC disparity of every column ``u_left .. u_right`` (rectified), each from a patch of
    ``2 half_px + 1`` columns and the rows ``v0 .. v1``, searched within :data:`SEARCH_PX` of
    ``d0`` (linear interpolation along the right image's rows, parabola through the best three).
    """
    L, R, off = canvas.image, canvas.right, canvas.u0
    empty = ColumnProfile(np.zeros(0), np.zeros(0))
    if R is None:
        return empty
    H, W = L.shape
    c_lo, c_hi = int(np.ceil(u_left)) - off, int(np.floor(u_right)) - off
    r0, r1 = int(max(0, np.floor(v0))), int(min(H, np.ceil(v1) + 1))
    a, b = c_lo - half_px, c_hi + half_px + 1                   # patch columns a .. b - 1
    if c_hi < c_lo or r1 - r0 < 4 or a < 0 or b > W:
        return empty
    shifts = d0 + np.arange(-SEARCH_PX, SEARCH_PX + 1e-9, STEP_PX)
    x = np.arange(a, b)[None, :] - shifts[:, None]              # right-image columns (K, w)
    if x.min() < 0 or x.max() > W - 2:
        return empty
    right = _sample(R[r0:r1], x)                                # (h, K, w)
    left = L[r0:r1, a:b].astype(np.float64)                     # (h, w)
    k = 2 * half_px + 1

    def win(col_sums):
        """Sums over the k-column windows of per-column sums (..., w) -> (..., n)."""
        c = np.cumsum(col_sums, axis=-1)
        c = np.concatenate([np.zeros(c.shape[:-1] + (1,)), c], axis=-1)
        return c[..., k:] - c[..., :-k]

    n = float((r1 - r0) * k)
    sl, sll = win(left.sum(0)), win((left * left).sum(0))
    sr, srr = win(right.sum(0)), win((right * right).sum(0))
    slr = win(np.einsum("hkw,hw->kw", right, left))
    var_l = sll - sl * sl / n
    var_r = srr - sr * sr / n
    zncc = (slr - sr * sl[None] / n) / np.sqrt(np.maximum(var_l[None] * var_r, 1e-12))   # (K, n)
    best = np.argmax(zncc, axis=0)
    cols = np.arange(zncc.shape[1])
    zb = zncc[best, cols]
    inner = (best > 0) & (best < len(shifts) - 1)
    za = zncc[np.clip(best - 1, 0, None), cols]
    zc = zncc[np.clip(best + 1, None, len(shifts) - 1), cols]
    den = za - 2 * zb + zc
    dk = np.where(den < 0, 0.5 * (za - zc) / np.where(den < 0, den, -1.0), 0.0)
    d = shifts[best] + np.clip(dk, -0.5, 0.5) * STEP_PX
    # a patch without texture (std under a grey level) matches anything
    ok = inner & (zb >= MIN_ZNCC) & (var_l / n >= 1.0)
    return ColumnProfile(np.arange(c_lo, c_hi + 1, dtype=float) + off, np.where(ok, d, np.nan))


def _sample(rows: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``rows`` (h, W) linearly interpolated at columns ``x`` (K, w) -> (h, K, w)."""
    rows = rows.astype(np.float64)
    xf = np.floor(x).astype(int)
    fr = x - xf
    return rows[:, xf] * (1 - fr)[None] + rows[:, xf + 1] * fr[None]


def robust_sigma(*groups: np.ndarray) -> float:
    """Robust standard deviation (MAD) of the groups' values about each group's own median,
    pooled; floored at SGBM's sub-pixel step."""
    dev = np.concatenate([np.abs(g - np.median(g)) for g in groups if g.size] or [np.zeros(0)])
    if dev.size < 2:
        return SGBM_STEP_PX
    return max(MAD_TO_SIGMA * float(np.median(dev)), SGBM_STEP_PX)


def central_disparity(profile: ColumnProfile, u_left: float, u_right: float, half_px: int) -> float | None:
    """Median disparity of the columns whose patch lies inside ``u_left .. u_right``; the
    column(s) nearest the centre when the trunk is narrower than a patch. None without any."""
    inside = profile.valid(u_left + half_px, u_right - half_px)
    if inside.size == 0:
        mid = 0.5 * (u_left + u_right)
        inside = profile.valid(np.floor(mid), np.ceil(mid))
    return float(np.median(inside)) if inside.size else None


def split_columns(profile: ColumnProfile, min_width_px, relief_px, half_px: int) -> list[float]:
    """Rectified columns where a run of columns holds two structures at different depths.

    A cut between columns k and k + 1 needs, on either side, a piece at least
    ``min_width_px(d)`` columns wide (the thinnest trunk at the piece's disparity ``d``) besides
    ``half_px`` columns at each of its ends (where the patches straddle a cut, or SGBM widened
    the run by half a block: a piece made of those is the neighbour's edge), with two measured
    columns, and a difference of the pieces' median disparities above
    :data:`STEP_SIGMAS` robust standard deviations of the columns about their piece's median
    (pooled over both pieces) and above
    ``relief_px(d, width_px)`` (what one cylinder as wide as the run varies from its centre to
    its edge). The strongest cut is taken, then each piece is searched again. Returns the cut
    positions (half-integer columns between the pieces), ascending.
    """
    u, d = profile.u_px, profile.d_px
    if u.size < 2:
        return []
    width = float(u[-1] - u[0] + 1)
    best, best_ratio = None, 1.0
    for k in range(u.size - 1):
        a, b = d[:k + 1], d[k + 1:]
        a, b = a[np.isfinite(a)], b[np.isfinite(b)]
        if a.size < 2 or b.size < 2:
            continue
        ma, mb = float(np.median(a)), float(np.median(b))
        if k + 1 - 2 * half_px < min_width_px(ma) or u.size - k - 1 - 2 * half_px < min_width_px(mb):
            continue
        step = abs(ma - mb)
        sigma = robust_sigma(a, b)
        need = max(STEP_SIGMAS * sigma, relief_px(max(ma, mb), width))
        if step / need > best_ratio:
            best, best_ratio = k, step / need
    if best is None:
        return []
    cut = 0.5 * (u[best] + u[best + 1])
    left = ColumnProfile(u[:best + 1], d[:best + 1])
    right = ColumnProfile(u[best + 1:], d[best + 1:])
    return (split_columns(left, min_width_px, relief_px, half_px) + [cut]
            + split_columns(right, min_width_px, relief_px, half_px))
