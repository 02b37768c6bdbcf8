"""The trunk-patch matcher: a trunk's disparity at its contact row, without SGBM.

:func:`match_trunk` is the default method of ``locate`` (docs/locating.md). The trunk band (the
central part of the box width, rows above the contact, sheared along the trunk's image
direction: :func:`stereoloc.trunk_geometry.band_grid`) is sampled from the ORIGINAL left image,
correlated (ZNCC) along the epipolar line in the right image with the disparity slope of a
vertical trunk built in, and refined to sub-pixel by Gauss-Newton alignment with gain and
offset (``T ~ g S(x - d) + o``). Then, against occluders (a weed, a stake, a branch stub):

1. each block of the band (rows x three column groups) gets its own shift by one Gauss-Newton
   step; blocks that disagree are dropped and the rest re-aligned (flag ``partly_occluded``);
2. the column groups over the whole height must agree (``occluded`` when they do not: a thin
   occluder in front of the trunk spans every row, and no choice among them is safe);
3. pixels whose residual is an outlier are dropped and the band re-aligned.

Only a few small windows are resampled (:meth:`~stereoloc.rectification.Rectification.sample_gray`):
no full-frame remap. The result is a frozen :class:`TrunkMatch`; a failure is its ``reason``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..trunk_geometry import TrunkGeometry, band_grid

__all__ = ["TrunkMatch", "match_trunk", "REASONS"]

#: why a trunk got no disparity (TrunkMatch.reason; they become TrunkFix flags)
REASONS = ("flat", "weak", "range", "ambiguous", "lr_mismatch", "inconsistent", "occluded",
           "few_valid")

_NAN = float("nan")
_SUM = np.add.reduce


@dataclass(frozen=True, slots=True)
class TrunkMatch:
    """The disparity of a trunk's band at its contact row (rectified px), or why there is none.

    ``disparity_px``: of the band (the trunk's centre band, not yet its front surface), NaN on
    failure; ``sigma_px``: its standard deviation (the precision model of
    :class:`~stereoloc.localisation.LocateOptions`); ``reason``: one of :data:`REASONS`, ``""``
    when the match succeeded; ``partly_occluded``: blocks of the band were dropped;
    ``column_offset_px``: the median of the band's per-column shifts (each column over the whole
    band height, one Gauss-Newton step from ``disparity_px``) minus ``disparity_px``, NaN when
    fewer than 3 columns have one. The alignment weights pixels by their gradient energy, so a
    few strong edges (an occluder's silhouette in front of part of the band) can pull it away
    from what most columns see; the median column does not follow them
    (:func:`stereoloc.mapping.shared.band_offset_bias` reads it per tree).
    """

    disparity_px: float
    sigma_px: float
    reason: str = ""
    partly_occluded: bool = False
    column_offset_px: float = _NAN

    @property
    def ok(self) -> bool:
        return not self.reason

    @classmethod
    def failed(cls, reason: str, *, partly_occluded: bool = False) -> "TrunkMatch":
        return cls(_NAN, _NAN, reason, partly_occluded)


def match_trunk(rect, left: np.ndarray, right: np.ndarray, geom: TrunkGeometry, opts,
                d_lo: int, d_hi: int) -> TrunkMatch:
    """Match one trunk's band between the ORIGINAL images of a pair.

    Parameters
    ----------
    rect : Rectification
    left, right : (H, W[, 3]) uint8
        The original images.
    geom : TrunkGeometry
        The trunk in the rectified left image.
    opts : LocateOptions
        The band and the matcher's thresholds (``min_texture``, ``min_score``, ``uniqueness``,
        ``lr_check``, ``block_passes``, ``column_check_px``, ``robust_passes``, ...) and the
        precision model (``sigma_d_scale``, ``sigma_d_floor_px``, ``sigma_stat_scale``).
    d_lo, d_hi : int
        Disparity range searched (rectified px).

    Returns
    -------
    TrunkMatch
    """
    xs, ys = band_grid(geom, opts)
    T = rect.sample_gray(left, "left", xs, ys)
    # T.std(), written out in the same float32 operations
    Tc = T - _SUM(T, axis=None) / np.float32(T.size)
    if float(np.sqrt(_SUM(Tc * Tc, axis=None) / np.float32(T.size))) < opts.min_texture:
        return TrunkMatch.failed("flat")
    peak = _integer_peak(rect, left, right, geom, opts, xs, ys, T, d_lo, d_hi)
    if isinstance(peak, str):
        return TrunkMatch.failed(peak)
    d, S = peak
    return _refine(T, S, d, d_lo, d_hi, rect.doffs_px, opts)


def _integer_peak(rect, left, right, geom, opts, xs, ys, T, d_lo, d_hi):
    """ZNCC of the band along the epipolar line: ``(d, strip)`` with the parabola-refined peak
    ``d`` and the right strip (h, n + d_hi - d_lo) float32, or the failure reason."""
    import cv2

    dy = ys[:, :1] - geom.vc_px              # (h, 1), negative above the contact
    n = xs.shape[1]
    span = d_hi - d_lo
    j = np.arange(n + span, dtype=float)[None, :]
    sx = xs[:, :1] - geom.slope_d * dy - d_hi + j
    S = rect.sample_gray(right, "right", sx, np.repeat(ys[:, :1], sx.shape[1], axis=1))
    res = cv2.matchTemplate(S, T, cv2.TM_CCOEFF_NORMED).reshape(-1)
    res[~np.isfinite(res)] = -1.0
    i = int(np.argmax(res))
    best = float(res[i])
    if best < opts.min_score:
        return "weak"
    if i == 0 or i == res.size - 1:
        return "range"
    # best score more than 2 positions from the peak (the two sides of it)
    lo_part, hi_part = res[:max(i - 2, 0)], res[i + 3:]
    far_any = lo_part.size > 0 or hi_part.size > 0
    if far_any:
        second = float(max(lo_part.max() if lo_part.size else -np.inf,
                           hi_part.max() if hi_part.size else -np.inf))
    else:
        second = -1.0
    if opts.uniqueness > 0 and far_any and best - second < opts.uniqueness:
        return "ambiguous"
    if opts.lr_check and best - second < opts.lr_check_margin:
        # reverse match: the right patch at the found disparity, searched along the left image,
        # must come back to the trunk (catches a look-alike neighbour or repeated texture)
        d_int = d_hi - i
        Rt = np.ascontiguousarray(S[:, i:i + n])
        jl = np.arange(n + span, dtype=float)[None, :]
        lx = xs[:, :1] - d_int + d_lo + jl
        Ls = rect.sample_gray(left, "left", lx, np.repeat(ys[:, :1], lx.shape[1], axis=1))
        back = cv2.matchTemplate(Ls, Rt, cv2.TM_CCOEFF_NORMED).reshape(-1)
        back[~np.isfinite(back)] = -1.0
        if abs((d_lo + int(np.argmax(back))) - d_int) > 1:
            return "lr_mismatch"
    a_, b_, c_ = float(res[i - 1]), best, float(res[i + 1])
    den = a_ - 2 * b_ + c_
    return float(d_hi - i - (0.5 * (a_ - c_) / den if den < 0 else 0.0)), S


def _refine(T, S, d, d_lo, d_hi, doffs_px, opts) -> TrunkMatch:
    """Sub-pixel alignment of template T (h, n) against strip S from the integer peak ``d``,
    with the occlusion checks of the module docstring.

    The strip holds rectified right samples at columns ``x - slope_d * dy - d_hi + j``, so the
    shift ``d`` is the uniform fractional column offset ``j = c + d_hi - d`` of S for template
    column c (linear interpolation)."""
    h, n = T.shape
    T64 = T.astype(np.float64)
    S64 = _Strip(S.astype(np.float64))
    d, ok, var_stat, sol = _gn_align(T64, S64, d, d_hi, n, None)
    if not ok:
        return TrunkMatch.failed("weak")
    c_edges = _even_edges(n, min(3, n))
    blocks = _drop_blocks(T64, S64, d, d_hi, var_stat, sol, c_edges, opts)
    if isinstance(blocks, str):
        return TrunkMatch.failed(blocks)
    d, var_stat, sol, mask, occluded, red, d_red, kept = blocks
    if len(c_edges) >= 3 and opts.column_check_px > 0:
        # a thin occluder standing in front of the trunk (a stake) spans every row: the column
        # groups then disagree over the whole height
        if red is not None and d == d_red:      # same shift: the column sums are the blocks' sums
            cs = _shifts_from_sums(red.sum(axis=0, keepdims=True), d)
        else:
            cs = _block_shifts(T64, S64, d, d_hi, n, np.array([0, h]), c_edges)
        tol = max(opts.column_check_px, opts.column_check_rel * (d + doffs_px))
        cs = cs.tolist()
        if all(math.isfinite(c) for c in cs) and max(cs) - min(cs) > tol:
            return TrunkMatch.failed("occluded", partly_occluded=occluded)
    d, var_stat = _drop_pixels(T64, S64, d, d_hi, var_stat, sol, mask, opts)
    var_emp = _var_of_mean(kept.tolist()) if kept.size >= 3 else 0.0
    if not d_lo - 1 <= d <= d_hi + 1:
        return TrunkMatch.failed("range", partly_occluded=occluded)
    # The spread of the blocks' shifts measures everything that moves the estimate (noise,
    # texture, the cylinder, interpolation), which the statistical variance of one alignment does
    # not (neighbouring pixels are correlated); it is the calibrated one (docs/locating.md).
    # With fewer than 3 blocks the statistical variance, inflated, stands in.
    v = var_emp if kept.size >= 3 else (opts.sigma_stat_scale ** 2) * var_stat
    cols = _block_shifts(T64, S64, d, d_hi, n, np.array([0, h]), np.arange(n + 1))
    cols = cols[np.isfinite(cols)]
    offset = _median(cols) - d if cols.size >= 3 else _NAN
    return TrunkMatch(d, math.sqrt(opts.sigma_d_scale ** 2 * v + opts.sigma_d_floor_px ** 2),
                      partly_occluded=occluded, column_offset_px=offset)


def _drop_blocks(T64, S64, d, d_hi, var_stat, sol, c_edges, opts):
    """Per-block shifts (rows x column groups); blocks that disagree with the median by more
    than 3 MAD (0.15 px at least) are dropped and the rest re-aligned, ``opts.block_passes``
    times. Returns ``(d, var_stat, sol, mask, occluded, block_sums, d_of_sums, kept_shifts)``
    or the failure reason."""
    h, n = T64.shape
    r_edges = _even_edges(h, min(max(h // 8, 1), 6))
    mask = np.ones((h, n), bool)
    occluded = False
    red = None
    d_red = _NAN
    kept = np.zeros(0)
    for _ in range(opts.block_passes):
        red = _block_sums(T64, S64, d, d_hi, n, r_edges, c_edges)
        d_red = d
        shifts = (_shifts_from_sums(red, d) if red is not None
                  else np.full((len(r_edges) - 1) * (len(c_edges) - 1), np.nan))
        good = np.isfinite(shifts)
        nb = len(shifts)
        if not (nb >= 3 and np.count_nonzero(good) >= 2):
            kept = shifts[good]
            break
        med = float(_median(shifts[good]))
        mad = 1.4826 * float(_median(np.abs(shifts[good] - med)))
        keep = good & (np.abs(shifts - med) <= max(3.0 * mad, 0.15))
        n_keep = np.count_nonzero(keep)
        if n_keep < max(2, nb // 2):
            return "inconsistent"
        kept = shifts[keep]
        if n_keep == nb:
            break
        # pixels of the kept blocks (blocks are ordered row-major over r_edges x c_edges)
        kb = keep.reshape(len(r_edges) - 1, len(c_edges) - 1)
        m = np.repeat(np.repeat(kb, np.diff(r_edges), axis=0), np.diff(c_edges), axis=1)
        d, ok, var_stat, sol = _gn_align(T64, S64, med if abs(med - d) > 0.3 else d, d_hi, n, m)
        if not ok:
            return "weak"
        mask = m
        occluded = True
    return d, var_stat, sol, mask, occluded, red, d_red, kept


def _drop_pixels(T64, S64, d, d_hi, var_stat, sol, mask, opts):
    """Pixel-level robust re-weighting: drop pixels whose residual at the trunk's shift is an
    outlier (the edge of an occluder that straddles blocks), then re-align; ``(d, var_stat)``."""
    n = T64.shape[1]
    for _ in range(opts.robust_passes):
        smp = _interp(S64, d, d_hi, n)
        if smp is None:
            break
        g_, o_, _ = sol
        r = T64 - (g_ * smp[0] + o_)
        rm = r[mask]
        sr = 1.4826 * float(_median(np.abs(rm - _median(rm))))
        inl = mask & (np.abs(r) <= opts.robust_k * max(sr, 1.0))
        n_in, n_all = np.count_nonzero(inl), np.count_nonzero(mask)
        if n_in == n_all:      # no outlier (inl is a subset of mask): the alignment stands
            break
        # re-align only for a real cluster of outliers (a Gaussian tail alone is ~0.3 %)
        if not (n_all - n_in >= opts.robust_min_frac * n_all and n_in >= 0.5 * n_all):
            break
        d2, ok2, var2, sol2 = _gn_align(T64, S64, d, d_hi, n, inl)
        if not ok2:
            break
        d, mask, var_stat, sol = d2, inl, var2, sol2
    return d, var_stat


def _even_edges(length: int, parts: int) -> np.ndarray:
    """``np.linspace(0, length, parts + 1).astype(int)`` (for a handful of parts)."""
    step = length / parts
    return np.array([int(k * step) for k in range(parts)] + [int(length)])


def _var_of_mean(vals: list) -> float:
    """Sample variance (ddof 1) of a few values divided by their count."""
    n = len(vals)
    m = sum(vals) / n
    return sum((v - m) ** 2 for v in vals) / (n - 1) / n


def _median(a) -> float:
    """Median of a small array (sorted; NaNs sort last)."""
    a = np.sort(np.asarray(a, dtype=float), axis=None)
    m = a.size // 2
    return float(a[m]) if a.size % 2 else 0.5 * float(a[m - 1] + a[m])


class _Strip:
    """Right-image strip samples (h, m) float64, prepared once per match for its interpolation
    windows: ``q`` (4, h, m - 3) holds, at column k - 1, the samples and their forward
    differences at strip column k, and the central x-difference (the derivative, at strip
    columns 1 .. m - 2) and its forward difference at column k - 1, so the window of the shift
    with integer part k is ``q[:, :, k - 1:k - 1 + n]`` (:meth:`window`, :func:`_interp`)."""

    __slots__ = ("m", "q")

    def __init__(self, s: np.ndarray):
        self.m = m = s.shape[1]
        dx = 0.5 * (s[:, 2:] - s[:, :-2])
        q = np.empty((4, s.shape[0], max(m - 3, 0)))
        q[0] = s[:, 1:m - 2]
        q[1] = (s[:, 1:] - s[:, :-1])[:, 1:m - 2]
        q[2] = dx[:, :m - 3]
        q[3] = dx[:, 1:] - dx[:, :-1]
        self.q = q

    def window(self, k: int, n: int, mask) -> np.ndarray:
        """(4, N): the samples, their forward differences, the derivatives and their forward
        differences of window k (integer part of the shift) at the template pixels ``mask``
        (all when None), flattened row-major."""
        w = self.q[:, :, k - 1:k - 1 + n]
        return w.reshape(4, -1) if mask is None else w[:, mask]


def _interp(S64: _Strip, d, d_hi, n):
    """Strip samples and their x-derivative (h, n) at the uniform shift ``d``; None outside."""
    jf = d_hi - d
    k = int(math.floor(jf))
    f = jf - k
    if k < 1 or k + n + 2 > S64.m:
        return None
    # linear interpolant a1 + f * (a2 - a1); its derivative from central differences at both
    # neighbours
    w = S64.q[:, :, k - 1:k - 1 + n]
    return w[0] + f * w[1], w[2] + f * w[3]


def _block_sums(T64, S64, d, d_hi, n, r_edges, c_edges):
    """Per-block sums (n_row_blocks, n_col_blocks, 9) of the Gauss-Newton normal equations at
    the common shift ``d``: S0^2, S0, S0 Sx, 1, Sx, Sx^2, S0 T, T, Sx T; None outside the strip."""
    smp = _interp(S64, d, d_hi, n)
    if smp is None:
        return None
    S0, Sx = smp
    terms = np.empty((9,) + S0.shape)          # the nine products, written in place
    np.multiply(S0, S0, out=terms[0])
    terms[1] = S0
    np.multiply(S0, Sx, out=terms[2])
    terms[3] = 1.0
    terms[4] = Sx
    np.multiply(Sx, Sx, out=terms[5])
    np.multiply(S0, T64, out=terms[6])
    terms[7] = T64
    np.multiply(Sx, T64, out=terms[8])
    red = np.add.reduceat(np.add.reduceat(terms, r_edges[:-1], axis=1), c_edges[:-1], axis=2)
    return red.transpose(1, 2, 0)


def _shifts_from_sums(red, d) -> np.ndarray:
    """One Gauss-Newton step per block from :func:`_block_sums` (..., 9): each block's own shift
    (px), NaN where its system is singular or its gain is <= 0.2 (Cramer's rule).

    Python floats: a band has at most 18 blocks, too few for NumPy's per-call cost to pay off.
    """
    out = []
    for a, b, c, e, f, i, v0, v1, v2 in red.reshape(-1, 9).tolist():
        m0 = e * i - f * f
        m1 = b * i - f * c
        m2 = b * f - e * c
        det = a * m0 - b * m1 + c * m2
        r = _NAN
        if math.isfinite(det) and abs(det) > 1e-12 * abs(a * e * i):
            g = (v0 * m0 - b * (v1 * i - f * v2) + c * (v1 * f - e * v2)) / det
            if g > 0.2:
                x2 = (a * (e * v2 - f * v1) - b * (b * v2 - v1 * c) + v0 * m2) / det
                r = d - x2 / g
        out.append(r)
    return np.array(out)


def _block_shifts(T64, S64, d, d_hi, n, r_edges, c_edges) -> np.ndarray:
    """Each block's own shift (px) by one Gauss-Newton step from ``d``; NaN where undefined."""
    red = _block_sums(T64, S64, d, d_hi, n, r_edges, c_edges)
    if red is None:
        return np.full((len(r_edges) - 1) * (len(c_edges) - 1), np.nan)
    return _shifts_from_sums(red, d)


def _gn_align(T64, S64, d, d_hi, n, mask, iters: int = 6, tol_px: float = 2e-3):
    """Gauss-Newton shift of the template pixels ``mask`` (h, n) bool, or all pixels when
    ``mask`` is None, against strip S.

    Returns ``(d, ok, var_px2, (gain, offset, e))``: the shift, whether it converged to a
    positive gain inside the strip, its statistical variance and the last linear solution.

    Within one interpolation window (integer part k of the shift) the samples and derivatives
    are linear in the fraction f (``S0 = A + f B``, ``Sx = C + f D``), so every sum of the
    normal equations is a polynomial in f of the window's moments (the Gram matrix of A, B, C,
    D, their products with T, their sums): those are computed once per window, and the
    iterations, which mostly stay in one window, are scalar arithmetic."""
    Tf = T64.ravel() if mask is None else T64[mask]
    N = Tf.size
    sT = float(_SUM(Tf))
    sol = AtA = None
    g = 1.0
    m = S64.m
    k_win = None
    f = 0.0
    for _ in range(iters):
        jf = d_hi - d
        k = int(math.floor(jf))
        f = jf - k
        if k < 1 or k + n + 2 > m:
            return d, False, _NAN, sol
        if k != k_win:
            M = S64.window(k, n, mask)                              # (4, N): A, B, C, D
            (gaa, gab, gac, gad), (_, gbb, gbc, gbd), (_, _, gcc, gcd), (_, _, _, gdd) = (M @ M.T).tolist()
            ta, tb, tc, td = (M @ Tf).tolist()
            sa, sb, sc, sd = _SUM(M, axis=1).tolist()
            k_win = k
        # normal equations of T ~ g S0 + o + e Sx, written out (3x3)
        s0, sx = sa + f * sb, sc + f * sd
        s00 = gaa + f * (2.0 * gab + f * gbb)
        s0x = gac + f * (gad + gbc + f * gbd)
        sxx = gcc + f * (2.0 * gcd + f * gdd)
        AtA = ((s00, s0, s0x), (s0, N, sx), (s0x, sx, sxx))
        sol = _solve3(AtA, (ta + f * tb, sT, tc + f * td))
        if sol is None:
            return d, False, _NAN, sol
        g, o, e = sol
        if not g > 0.2:
            return d, False, _NAN, sol
        # T = g S(x - d - delta) + o ~ g S0 - g delta Sx + o  ->  e = -g delta
        delta = max(-1.0, min(1.0, float(-e / g)))
        d += delta
        if abs(delta) < tol_px:
            break
    # the residual of the last linear solution, at the window and fraction it was solved at
    r = Tf - (g * (M[0] + f * M[1]) + o + e * (M[2] + f * M[3]))
    s2 = float(r.dot(r)) / max(1, N - 3)
    (a, b_, c), (_, e_, f_), (_, _, i) = AtA
    det = a * (e_ * i - f_ * f_) - b_ * (b_ * i - f_ * c) + c * (b_ * f_ - e_ * c)
    var = s2 * (a * e_ - b_ * b_) / det / (g * g) if det != 0 else 1.0   # (AtA^-1)[2, 2]
    return d, True, var, sol


def _solve3(M, v):
    """Solve the symmetric 3x3 system ``M x = v`` (Cramer's rule); None when singular."""
    (a, b, c), (_, e, f), (_, _, i) = M
    det = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c)
    if not det or not math.isfinite(det) or abs(det) < 1e-12 * abs(a * e * i):
        return None
    x0 = (v[0] * (e * i - f * f) - b * (v[1] * i - f * v[2]) + c * (v[1] * f - e * v[2])) / det
    x1 = (a * (v[1] * i - f * v[2]) - v[0] * (b * i - f * c) + c * (b * v[2] - v[1] * c)) / det
    x2 = (a * (e * v[2] - f * v[1]) - b * (b * v[2] - v[1] * c) + v[0] * (b * f - e * c)) / det
    return (x0, x1, x2)
