"""The trunk-patch matcher (stereoloc.disparity.trunk_match) on its own.

Its Gauss-Newton pieces against plain NumPy references (np.linalg.solve / lstsq, np.interp) on
random inputs including singular and NaN blocks, and match_trunk against known sub-pixel shifts
of a textured strip seen by a rig whose rectification is the identity.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stereoloc.disparity import REASONS, TrunkMatch, match_trunk
from stereoloc.disparity import trunk_match as tm
from stereoloc.frames import T_from_Rt
from stereoloc.localisation import LocateOptions
from stereoloc.rectification import rectify
from stereoloc.rig import CameraModel, ImageSize, StereoRig
from stereoloc.trunk_geometry import TrunkGeometry

# the references use another factorisation (LU vs Cramer's rule): agreement to rounding
REF_RTOL, REF_ATOL = 1e-9, 1e-9
SHIFT_ERR_PX = 0.03            # textured strip, no noise: the sub-pixel shift is recovered to this
SIZE = (260, 140)
F_PX, BASELINE_M = 300.0, 0.1
D_LO, D_HI = 0, 24


def identity_rig():
    s = ImageSize(*SIZE)
    K = np.array([[F_PX, 0, 130.0], [0, F_PX, 70.0], [0, 0, 1]])
    return StereoRig(CameraModel(K, [], s), CameraModel(K, [], s), T_from_Rt(np.eye(3), [-BASELINE_M, 0, 0]))


def textured_pair(d_px: float, seed: int = 0, shape=(SIZE[1], SIZE[0])):
    """A blurred random texture and its copy with right(x) = left(x + d) (Fourier shift)."""
    import cv2

    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (shape[0], shape[1] + 64)).astype(np.float32), (0, 0), 1.5)
    F = np.fft.fft(base, axis=1)
    k = np.fft.fftfreq(base.shape[1])
    shifted = np.real(np.fft.ifft(F * np.exp(2j * np.pi * k * d_px), axis=1))
    left = np.clip(base, 0, 255).astype(np.uint8)[:, 32:32 + shape[1]]
    right = np.clip(shifted, 0, 255).astype(np.uint8)[:, 32:32 + shape[1]]
    return left, right


GEOM = TrunkGeometry(uc_px=130.0, vc_px=120.0, ul_px=118.0, ur_px=142.0, vtop_px=30.0)


# ---- NumPy references ------------------------------------------------------------------------

def ref_block_shifts(red: np.ndarray, d: float) -> np.ndarray:
    """Each block's normal equations solved by np.linalg.solve; NaN where singular (the module's
    rule: |det| <= 1e-12 |a e i| or not finite) or the gain is <= 0.2."""
    out = []
    for a, b, c, e, f, i, v0, v1, v2 in red.reshape(-1, 9):
        M = np.array([[a, b, c], [b, e, f], [c, f, i]])
        if not np.all(np.isfinite(M)):
            out.append(np.nan)
            continue
        det = np.linalg.det(M)
        if not (np.isfinite(det) and abs(det) > 1e-12 * abs(a * e * i)):
            out.append(np.nan)
            continue
        x = np.linalg.solve(M, np.array([v0, v1, v2]))
        out.append(d - x[2] / x[0] if x[0] > 0.2 else np.nan)
    return np.array(out)


def ref_block_sums(T, S, d, d_hi, r_edges, c_edges):
    """Per-block sums of the nine normal-equation terms, by np.interp and slicing."""
    h, n = T.shape
    m = S.shape[1]
    cols = np.arange(n) + (d_hi - d)
    S0 = np.array([np.interp(cols, np.arange(m), S[r]) for r in range(h)])
    dx = 0.5 * (S[:, 2:] - S[:, :-2])
    Sx = np.array([np.interp(cols, np.arange(1, m - 1), dx[r]) for r in range(h)])
    terms = [S0 * S0, S0, S0 * Sx, np.ones_like(S0), Sx, Sx * Sx, S0 * T, T, Sx * T]
    out = np.zeros((len(r_edges) - 1, len(c_edges) - 1, 9))
    for bi in range(len(r_edges) - 1):
        for bj in range(len(c_edges) - 1):
            sl = (slice(r_edges[bi], r_edges[bi + 1]), slice(c_edges[bj], c_edges[bj + 1]))
            out[bi, bj] = [t[sl].sum() for t in terms]
    return out, S0, Sx


def ref_gn_align(T, S, d, d_hi, mask=None, iters=6, tol_px=2e-3):
    """Gauss-Newton T ~ g S(x - d) + o with np.linalg.lstsq on [S0, 1, Sx]."""
    h, n = T.shape
    m = S.shape[1]
    keep = np.ones(T.shape, bool) if mask is None else mask
    for _ in range(iters):
        cols = np.arange(n) + (d_hi - d)
        S0 = np.array([np.interp(cols, np.arange(m), S[r]) for r in range(h)])
        dx = 0.5 * (S[:, 2:] - S[:, :-2])
        Sx = np.array([np.interp(cols, np.arange(1, m - 1), dx[r]) for r in range(h)])
        A = np.stack([S0[keep], np.ones(keep.sum()), Sx[keep]], axis=1)
        g, o, e = np.linalg.lstsq(A, T[keep], rcond=None)[0]
        delta = float(np.clip(-e / g, -1.0, 1.0))
        d += delta
        if abs(delta) < tol_px:
            break
    return d


def random_band(rng, h=24, n=12, m=40, shift=7.3):
    """A template and a strip that holds it at a fractional shift, with noise."""
    S = rng.uniform(0, 255, (h, m))
    S = 0.5 * (S + np.roll(S, 1, axis=1))           # some smoothness: a well-posed shift
    cols = np.arange(n) + shift
    T = np.array([np.interp(cols, np.arange(m), S[r]) for r in range(h)]) * 0.9 + 5.0
    return T + rng.normal(0, 2.0, T.shape), S


# ---- the Gauss-Newton pieces -----------------------------------------------------------------

def test_block_sums_match_numpy():
    rng = np.random.default_rng(1)
    for k in range(30):
        T, S = random_band(rng, shift=rng.uniform(3, 20))
        d_hi, d = 24, 24 - rng.uniform(4, 18)
        r_edges, c_edges = tm._even_edges(T.shape[0], 3), tm._even_edges(T.shape[1], 3)
        red = tm._block_sums(T, tm._Strip(S), d, d_hi, T.shape[1], r_edges, c_edges)
        ref, _, _ = ref_block_sums(T, S, d, d_hi, r_edges, c_edges)
        np.testing.assert_allclose(red, ref, rtol=REF_RTOL, atol=REF_ATOL * np.abs(ref).max())
    # outside the strip: no sums
    assert tm._block_sums(T, tm._Strip(S), 24 - 35.0, 24, T.shape[1], r_edges, c_edges) is None


def test_block_shifts_match_numpy_including_singular_and_nan_blocks():
    rng = np.random.default_rng(2)
    n_singular = n_nan = n_neg = n_ok = 0
    for k in range(400):
        shift = rng.uniform(3, 20)
        T, S = random_band(rng, shift=shift)
        kind = k % 5
        if kind == 1:                     # a flat block: Sx = 0 -> singular
            S[:8, :] = 100.0
        elif kind == 2:                   # NaN in the template
            T[rng.integers(0, T.shape[0]), rng.integers(0, T.shape[1])] = np.nan
        elif kind == 3:                   # NaN in the strip, inside the part the shift reads
            S[rng.integers(0, S.shape[0]), int(shift) + 1 + rng.integers(0, T.shape[1])] = np.nan
        elif kind == 4:                   # an inverted block: gain < 0
            T[8:16] = -T[8:16]
        d_hi = 24
        d = d_hi - shift + rng.uniform(-0.5, 0.5)      # near the planted shift: gains near 0.9
        r_edges, c_edges = tm._even_edges(T.shape[0], 3), tm._even_edges(T.shape[1], 3)
        red, _, _ = ref_block_sums(T, S, d, d_hi, r_edges, c_edges)
        got = tm._shifts_from_sums(red, d)
        ref = ref_block_shifts(red, d)
        assert np.array_equal(np.isnan(got), np.isnan(ref)), (k, got, ref)
        fin = np.isfinite(ref)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=REF_RTOL, atol=REF_ATOL)
        n_ok += int(fin.sum())
        n_singular += kind == 1 and bool(np.isnan(got[:3]).all())
        n_nan += kind in (2, 3) and bool(np.isnan(got).any())
        n_neg += kind == 4 and bool(np.isnan(got[3:6]).all())
    # every planted fault was actually hit (and rejected), and most blocks were solvable
    assert n_singular == 80 and n_neg == 80 and n_nan == 160 and n_ok > 2000


def test_singular_and_nan_sums_give_nan():
    ok = np.array([50.0, 10.0, 1.0, 4.0, 0.5, 9.0, 60.0, 12.0, 2.0])
    zero = np.zeros(9)
    nan = ok.copy()
    nan[6] = np.nan
    got = tm._shifts_from_sums(np.stack([ok, zero, nan])[None], 3.0)
    assert math.isfinite(got[0]) and np.isnan(got[1]) and np.isnan(got[2])
    assert got[0] == pytest.approx(ref_block_shifts(ok[None], 3.0)[0], rel=REF_RTOL)


def test_gauss_newton_alignment_matches_lstsq():
    rng = np.random.default_rng(3)
    for k in range(40):
        shift = rng.uniform(3, 20)
        T, S = random_band(rng, shift=shift)
        mask = None if k % 2 else rng.uniform(size=T.shape) > 0.2
        d_hi = 24
        d0 = d_hi - shift + rng.uniform(-0.4, 0.4)
        d, ok, var, sol = tm._gn_align(T, tm._Strip(S), d0, d_hi, T.shape[1], mask)
        assert ok and var > 0 and sol[0] > 0.2
        assert d == pytest.approx(ref_gn_align(T, S, d0, d_hi, mask), abs=1e-9)
        assert d == pytest.approx(d_hi - shift, abs=0.05)      # and it found the planted shift


def test_gauss_newton_alignment_failures():
    rng = np.random.default_rng(4)
    T, S = random_band(rng)
    flat = np.full_like(S, 80.0)
    assert not tm._gn_align(T, tm._Strip(flat), 17.0, 24, T.shape[1], None)[1]          # singular
    assert not tm._gn_align(-T, tm._Strip(S), 24 - 7.3, 24, T.shape[1], None)[1]        # gain < 0
    assert not tm._gn_align(T, tm._Strip(S), 24 - 40.0, 24, T.shape[1], None)[1]        # outside


def test_solve3_matches_numpy():
    rng = np.random.default_rng(5)
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        M = A @ A.T + 0.1 * np.eye(3)
        v = rng.normal(size=3)
        x = tm._solve3(tuple(map(tuple, M.tolist())), tuple(v.tolist()))
        np.testing.assert_allclose(x, np.linalg.solve(M, v), rtol=1e-8, atol=1e-10)
    assert tm._solve3(((1.0, 2.0, 3.0), (2.0, 4.0, 6.0), (3.0, 6.0, 9.0)), (1.0, 1.0, 1.0)) is None


def test_small_helpers():
    for length, parts in ((24, 3), (40, 6), (7, 3), (5, 5)):
        assert tm._even_edges(length, parts).tolist() == np.linspace(0, length, parts + 1).astype(int).tolist()
    v = [0.3, -1.2, 2.5, 0.1]
    assert tm._var_of_mean(v) == pytest.approx(np.var(v, ddof=1) / len(v), rel=1e-12)
    for a in ([3.0], [1.0, 5.0], [4.0, -2.0, 7.5, 0.0, 1.0]):
        assert tm._median(np.array(a)) == np.median(a)


# ---- match_trunk on a textured strip ----------------------------------------------------------

@pytest.fixture(scope="module")
def rect():
    r = rectify(identity_rig())
    assert r.identity
    return r


@pytest.mark.parametrize("d_true", [6.0, 10.3, 13.55, 17.8])
def test_known_subpixel_shifts(rect, d_true):
    left, right = textured_pair(d_true, seed=int(10 * d_true))
    m = match_trunk(rect, left, right, GEOM, LocateOptions(), D_LO, D_HI)
    assert isinstance(m, TrunkMatch) and m.ok and m.reason == "" and not m.partly_occluded
    assert abs(m.disparity_px - d_true) < SHIFT_ERR_PX, m
    assert 0 < m.sigma_px < 0.2


def test_partly_occluded_band_still_matches(rect):
    """An occluder over the band's lower rows at another disparity: blocks dropped, shift kept."""
    d_true = 11.4
    left, right = textured_pair(d_true, seed=3)
    occ_l, occ_r = textured_pair(4.0, seed=99)
    rows = slice(110, 119)
    left[rows, 110:150] = occ_l[rows, 110:150]
    right[rows, 106:146] = occ_r[rows, 106:146]
    m = match_trunk(rect, left, right, GEOM, LocateOptions(), D_LO, D_HI)
    assert m.ok and m.partly_occluded
    assert abs(m.disparity_px - d_true) < 2 * SHIFT_ERR_PX, m


def _with_stake(left, right, d_stake, seed, cols=(132, 137)):
    """A bright textured bar over every row of ``cols`` (inside the band's right third), at the
    disparity ``d_stake``: a stake standing in front of part of the trunk."""
    bar_l, bar_r = (np.clip(0.5 * b.astype(float) + 140, 0, 255) for b in textured_pair(d_stake, seed=seed))
    xs = np.arange(left.shape[1], dtype=float)
    prof = ((xs >= cols[0]) & (xs < cols[1])).astype(float)
    m_l, m_r = prof, np.interp(xs + d_stake, xs, prof)
    return ((left * (1 - m_l) + bar_l * m_l).astype(np.uint8), (right * (1 - m_r) + bar_r * m_r).astype(np.uint8))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_column_offset_sees_the_trunk_behind_a_stake(rect, seed):
    """The band's fit weights pixels by their gradient energy, so a high-contrast stake in front
    of a fifth of the band pulls it to the stake's disparity (measured +0.55 to +0.60 px here); the
    median column still sees the trunk: ``column_offset_px`` is that difference, and about 0 on
    the bare trunk (measured within 0.01 px)."""
    d_true = 11.4
    left, right = textured_pair(d_true, seed=seed)
    clean = match_trunk(rect, left, right, GEOM, LocateOptions(), D_LO, D_HI)
    assert clean.ok and abs(clean.column_offset_px) < 0.03, clean
    m = match_trunk(rect, *_with_stake(left, right, d_true + 0.6, 100 + seed), GEOM, LocateOptions(), D_LO, D_HI)
    assert m.ok and m.disparity_px - d_true > 0.3, m
    assert abs(m.disparity_px + m.column_offset_px - d_true) < 0.1, m


def test_failures_are_reasons(rect):
    left, right = textured_pair(10.0, seed=1)
    flat = np.full_like(left, 128)
    assert match_trunk(rect, flat, right, GEOM, LocateOptions(), D_LO, D_HI).reason == "flat"
    rng = np.random.default_rng(9)
    noise = rng.integers(0, 255, right.shape, dtype=np.uint8)
    weak = match_trunk(rect, left, noise, GEOM, LocateOptions(min_score=0.9), D_LO, D_HI)
    assert weak.reason == "weak"
    # the true disparity lies beyond the searched range: the peak sits at the border
    out = match_trunk(rect, left, right, GEOM, LocateOptions(min_score=0.0), 18, 24)
    assert out.reason == "range"
    stripes = np.tile(np.array([0, 255, 255, 0, 0, 0], np.uint8), SIZE[0] // 6 + 1)[None, :SIZE[0]]
    stripes = np.repeat(stripes, SIZE[1], axis=0)
    # period 6 px, true disparity 9: peaks at 3, 9, 15, 21 px, equally good
    amb = match_trunk(rect, stripes, np.roll(stripes, -9, axis=1), GEOM, LocateOptions(), D_LO, D_HI)
    assert amb.reason == "ambiguous"
    for m in (weak, out, amb):
        assert not m.ok and math.isnan(m.disparity_px) and m.reason in REASONS


def test_match_is_a_frozen_value():
    m = TrunkMatch.failed("weak")
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.reason = ""
    assert not m.ok and TrunkMatch(3.0, 0.1).ok
    assert math.isnan(m.column_offset_px) and math.isnan(TrunkMatch(3.0, 0.1).column_offset_px)
