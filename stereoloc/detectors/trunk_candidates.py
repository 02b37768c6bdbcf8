"""Trunk candidates of the stereo finder: runs of u-disparity columns measured as trunks.

:func:`stereoloc.detectors.stereo_finder.find_trunks` clusters the height band's points in a
u-disparity grid; this module splits each cluster into runs of well-filled columns at one
disparity (:func:`column_runs`), cuts a run where its per-column disparity, re-measured on the
images, steps (:func:`split_run`, :mod:`stereoloc.detectors.patch_disparity`), measures a piece
as a trunk (silhouette edges on the image's column profile, the disparity of its central
columns, band coverage, diameter: :func:`evaluate`), joins the two silhouette edges of a trunk
with a textureless face (:func:`merge_narrow`), keeps the best of overlapping candidates and
drops those the nearer ones hide (:func:`suppress_overlaps`).
A candidate is a dict (rectified columns ``u_left, u_right``, disparity ``d``, depth ``Z``,
``diameter``, ``coverage``, ``fill``, ``n``, ``score``, ``v_band`` and ``reason``: ``"trunk"``
or why not), what ``find_trunks(diagnostics=[])`` reports.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .patch_disparity import central_disparity, column_profile, robust_sigma, split_columns, STEP_SIGMAS

#: Gaps (m) between well-filled columns that do not split a trunk in two.
MAX_GAP_M = 0.10
#: A change of disparity larger than this many disparity bins (or 6 % of the disparity) between
#: a column and the run so far starts a new trunk. At the far end of a small-baseline rig (3-4 px
#: of disparity) two trunks 1.5 m apart in depth differ by under a pixel: 2 bins joined them
#: (cheap rig, tuning seeds 100-105 with random looks: recall 28/42 at 2 bins, 32/42 at 1.2).
JUMP_BINS = 1.2


@dataclass(frozen=True, eq=False)
class ColumnGray:
    """The grey canvas and the rectified column of its first column."""

    image: np.ndarray
    u0: int
    right: np.ndarray | None = None



def column_gray(rect_left: np.ndarray) -> np.ndarray:
    from ..disparity import to_gray

    return to_gray(rect_left).astype(np.float32)


def width_px(length_m, d, rect):
    """Columns (px) a horizontal length ``length_m`` spans at disparity ``d``."""
    return length_m * rect.fx_px * (d + rect.doffs_px) / rect.fB_px_m


def expected_rows(d, rect, height_m, s):
    """Rows a vertical surface ``height_m`` tall spans at disparity ``d`` (every ``s``-th row)."""
    return height_m * rect.fy_px * (np.asarray(d, float) + rect.doffs_px) / rect.fB_px_m / s


def column_runs(idx, uB, dB, rect, cfg, s, *, min_fill=0.5):
    """Split a cluster's points into runs of contiguous, well-filled columns of one disparity."""
    lo, hi = cfg.band_m
    u = uB[idx]
    cols = np.unique(u)
    col_of = np.searchsorted(cols, u)
    n = np.bincount(col_of, minlength=cols.size)
    dmed = np.array([np.median(dB[idx][col_of == k]) for k in range(cols.size)])
    good = n >= min_fill * expected_rows(dmed, rect, hi - lo, s)
    runs, cur = [], []
    for k in range(cols.size):
        if not good[k]:
            continue
        if cur:
            prev = cur[-1]
            # against the whole run so far: SGBM ramps the disparity smoothly between two
            # trunks of a row, which a column-to-column test would follow from one to the other
            jump = abs(dmed[k] - np.median(dmed[cur]))
            # a gap narrower than MAX_GAP_M (smooth bark without texture, a highlight) does
            # not split a trunk; a change of disparity does
            gap_px = max(2 * s, width_px(MAX_GAP_M, dmed[k], rect))
            if cols[k] - cols[prev] > gap_px or jump > max(JUMP_BINS * cfg.disparity_bin_px, 0.06 * dmed[k]):
                runs.append(cur)
                cur = []
        cur.append(k)
    if cur:
        runs.append(cur)
    out = []
    for run in runs:
        if len(run) < 2:
            continue
        d_run = float(np.median(dmed[run]))
        tol = max(2 * cfg.disparity_bin_px, 0.06 * d_run)
        m = np.isin(col_of, run) & (np.abs(dB[idx] - d_run) <= tol)
        if m.sum() >= 10:
            out.append(idx[m])
    return out


def _refine_edges(canvas: "ColumnGray", u_left, u_right, v0, v1, search_px):
    """Silhouette edges from the step in the column means of the rectified image (rows v0..v1).

    Returns the first and last trunk column; each side keeps its estimate when no clear step
    (>= 2 grey levels) is found within ``search_px``.
    """
    gray, off = canvas.image, canvas.u0
    u_left, u_right = u_left - off, u_right - off        # canvas columns
    H, W = gray.shape
    r0, r1 = int(max(0, np.floor(v0))), int(min(H, np.ceil(v1) + 1))
    c0 = int(max(1, np.floor(u_left - search_px)))
    c1 = int(min(W - 1, np.ceil(u_right + search_px) + 1))
    if r1 - r0 < 3 or c1 - c0 < 3:
        return u_left + off, u_right + off
    m = gray[r0:r1, c0 - 1:c1 + 1].mean(axis=0)      # m[i] is column c0 - 1 + i
    step = np.abs(np.diff(m))                         # step[i] between columns c0-1+i and c0+i

    def best(centre, first_col):
        lo_c = int(max(c0, np.floor(centre - search_px)))
        hi_c = int(min(c1 - 1, np.ceil(centre + search_px)))
        if hi_c < lo_c:
            return None
        ks = np.arange(lo_c, hi_c + 1)
        # edge before column k (left side: trunk starts at k) / after column k (right: ends at k)
        e = step[ks - c0] if first_col else step[ks - c0 + 1]
        j = int(np.argmax(e))
        return float(ks[j]) if e[j] >= 2.0 else None

    L = best(u_left, True)
    R = best(u_right, False)
    uL = L if L is not None else u_left
    uR = R if R is not None else u_right
    if uR < uL:
        return u_left + off, u_right + off
    return uL + off, uR + off


#: The patch re-measurement searches this far (px) around SGBM's disparity, in steps of this.
REFINE_SEARCH_PX, REFINE_STEP_PX = 1.5, 0.1
#: ... and keeps its result only when the patches correlate at least this well (ZNCC).
REFINE_MIN_ZNCC = 0.6


def _refine_disparity(canvas: "ColumnGray", u_left, u_right, v0, v1, d0):
    """Disparity (px) of the trunk's patch (rectified columns ``u_left .. u_right``, rows
    ``v0 .. v1``) by zero-mean normalised cross-correlation with the right image over sub-pixel
    shifts around ``d0`` (linear interpolation along the rows, parabola through the best three);
    None when the patch is too small, flat, or the best match is weak or at the search's end."""
    if canvas.right is None:
        return None
    L, Rimg, off = canvas.image, canvas.right, canvas.u0
    H, W = L.shape
    width = u_right - u_left
    inset = 1.0 if width >= 5 else 0.0                 # the silhouette's columns mix in the background
    c0 = int(np.ceil(u_left + inset)) - off
    c1 = int(np.floor(u_right - inset)) - off + 1
    r0, r1 = int(max(0, np.floor(v0))), int(min(H, np.ceil(v1) + 1))
    if c1 - c0 < 2 or r1 - r0 < 4 or c0 < 0 or c1 > W:
        return None
    patch = L[r0:r1, c0:c1].astype(np.float64)
    patch = patch - patch.mean()
    pn = np.sqrt((patch * patch).sum())
    if pn < 1e-6 * patch.size or patch.std() < 1.0:
        return None
    shifts = d0 + np.arange(-REFINE_SEARCH_PX, REFINE_SEARCH_PX + 1e-9, REFINE_STEP_PX)
    x = np.arange(c0, c1)[None, :] - shifts[:, None]          # right-image columns (K, w)
    if x.min() < 0 or x.max() > W - 2:
        return None
    xf = np.floor(x).astype(int)
    fr = x - xf
    strip = Rimg[r0:r1].astype(np.float64)
    vals = strip[:, xf] * (1 - fr)[None] + strip[:, xf + 1] * fr[None]     # (h, K, w)
    vals = vals - vals.mean(axis=(0, 2), keepdims=True)
    num = np.einsum("hkw,hw->k", vals, patch)
    den = np.sqrt(np.einsum("hkw,hkw->k", vals, vals)) * pn
    zncc = num / np.maximum(den, 1e-9)
    k = int(np.argmax(zncc))
    if zncc[k] < REFINE_MIN_ZNCC or k == 0 or k == len(shifts) - 1:
        return None
    a, b, c = zncc[k - 1], zncc[k], zncc[k + 1]
    den2 = a - 2 * b + c
    dk = 0.5 * (a - c) / den2 if den2 < 0 else 0.0
    return float(shifts[k] + np.clip(dk, -0.5, 0.5) * REFINE_STEP_PX)


def evaluate(idx, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray, *, min_fill=True,
             cut=(False, False)) -> dict:
    """Measure one run of columns as a trunk candidate; ``reason`` says whether it is one.
    ``min_fill=False`` (two silhouette edges of one trunk) scores the fill over the edges'
    columns only: the face between them has no points by construction. ``cut``: whether the
    left / right end is a cut of :func:`split_run` (an occlusion edge found on the per-column
    disparities, not a SGBM-widened silhouette: no half-block correction there)."""
    lo, hi = cfg.band_m
    uc, vc, dc, hc = uB[idx], vB[idx], dB[idx], hB[idx]
    sl = np.clip(((hc - lo) / (hi - lo) * n_slices).astype(int), 0, n_slices - 1)
    counts = np.bincount(sl, minlength=n_slices).astype(float)
    # depth from the upper half of the band: grass and weeds in front of the base would pull a
    # median over the whole band towards the camera
    upper = sl >= n_slices // 2
    d_med = float(np.median(dc[upper])) if upper.sum() >= 5 else float(np.median(dc))
    Z = float(rect.depth_from_disparity(d_med))
    u_left = float(uc.min()) + (0.0 if cut[0] else block_fat_px)
    u_right = float(uc.max()) + (s - 1) - (0.0 if cut[1] else block_fat_px)
    if u_right < u_left:
        u_left = u_right = 0.5 * (u_left + u_right)
    uL, uR = _refine_edges(gray, u_left, u_right, float(vc.min()), float(vc.max()),
                           search_px=block_fat_px + 2)
    if uR - uL >= 0.6 * (u_right - u_left):       # a step inside the trunk is not its edge
        u_left, u_right = uL, uR
    # SGBM's sub-pixel disparities lock onto whole pixels (a third of a pixel at 3 px is 10 % of
    # the depth on a small-baseline rig): re-measure on the images, column by column, and take
    # the median of the columns whose patch lies inside the trunk (one patch over the whole
    # width mixes in the background at the silhouette); one patch when no column is measured
    v_up = vc[upper] if upper.sum() >= 5 else vc
    half = int(round(block_fat_px))
    prof = column_profile(gray, u_left, u_right, float(v_up.min()), float(v_up.max()), d_med, half)
    d_ref = central_disparity(prof, u_left, u_right, half)
    if d_ref is None:
        d_ref = _refine_disparity(gray, u_left, u_right, float(v_up.min()), float(v_up.max()), d_med)
    if d_ref is not None:
        d_med = d_ref
        Z = float(rect.depth_from_disparity(d_med))
    width_px = u_right - u_left + 1.0
    cols = max(1.0, width_px / s)
    fill_cols = cols if min_fill else max(1.0, np.unique(uc).size)
    rows_per_slice = cfg.slice_m * rect.fy_px / Z / s
    covered = counts >= np.maximum(2.0, 0.2 * rows_per_slice * fill_cols)
    coverage = float(covered.mean())
    diameter = width_px * Z / rect.fx_px
    fill = float(idx.size / max(1.0, fill_cols * rows_per_slice * n_slices))
    score = coverage * min(1.0, fill)
    if not covered[-1]:
        reason = "below_band_top"
    elif coverage < cfg.min_coverage:
        reason = "low_coverage"
    elif not (cfg.diameter_m[0] <= diameter <= cfg.diameter_m[1]):
        reason = "width"
    elif score < cfg.min_score:
        reason = "low_score"
    else:
        reason = "trunk"
    return dict(u_left=u_left, u_right=u_right, d=d_med, Z=Z, diameter=diameter, coverage=coverage,
                fill=min(fill, 1.0), n=int(idx.size), score=score, v_band=float(np.median(vc)),
                reason=reason)


def split_run(idx, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray) -> list[tuple]:
    """One run of columns (:func:`column_runs`) measured as one or more candidates, as
    ``(point indices, candidate)`` pairs.

    Its columns' disparities re-measured on the images (:func:`column_profile`) are cut where
    they step (:func:`split_columns`): two trunks of a row, the nearer hiding part of the
    farther, that SGBM rounds to one disparity. A cut whose pieces come out at one disparity
    once measured (each piece's central median) is undone."""
    lo, hi = cfg.band_m
    uc, hc = uB[idx], hB[idx]
    upper = hc >= 0.5 * (lo + hi)
    v_up = vB[idx][upper] if upper.sum() >= 5 else vB[idx]
    d0 = float(np.median(dB[idx]))
    half = int(round(block_fat_px))
    u_a, u_b = float(uc.min()), float(uc.max()) + (s - 1)
    prof = column_profile(gray, u_a, u_b, float(v_up.min()), float(v_up.max()), d0, half)
    fB, fx, doffs = rect.fB_px_m, rect.fx_px, rect.doffs_px

    def min_width_px(d):              # the thinnest trunk at disparity d
        return width_px(cfg.diameter_m[0], d, rect)

    def relief_px(d, width_px):       # centre-to-edge disparity of one cylinder that wide
        Z = fB / (d + doffs)
        r = 0.5 * width_px * Z / fx
        return (d + doffs) * r / max(Z - r, 1e-6)

    cuts = split_columns(prof, min_width_px, relief_px, half)
    edges = [-np.inf] + cuts + [np.inf]

    def measure(b0, b1):
        """The points between edges b0 and b1, measured (ends at a cut not widened)."""
        m = idx[(uc > edges[b0]) & (uc < edges[b1])]
        return b0, b1, m, evaluate(m, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray,
                                   cut=(b0 > 0, b1 < len(edges) - 1))

    out = [p for p in (measure(i, i + 1) for i in range(len(edges) - 1)) if p[2].size >= 10]
    # undo a cut whose two sides are one trunk once measured: their central disparities agree
    # within their standard errors or within one cylinder's relief over both
    k = 0
    while k < len(out) - 1:
        (a0, a1, _, a), (b0, b1, _, b) = out[k], out[k + 1]
        if a1 == b0:
            da, db = prof.valid(a["u_left"], a["u_right"]), prof.valid(b["u_left"], b["u_right"])
            se = robust_sigma(da, db) * np.sqrt(1.0 / max(da.size, 1) + 1.0 / max(db.size, 1))
            same = max(STEP_SIGMAS * se, relief_px(max(a["d"], b["d"]), b["u_right"] - a["u_left"] + 1.0))
            if abs(a["d"] - b["d"]) <= same:
                out[k:k + 2] = [measure(a0, b1)]
                continue
        k += 1
    return [(m, c) for _, _, m, c in out]


def merge_narrow(narrow, uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray):
    """Trunks made of two neighbouring too-narrow runs at one disparity (see find_trunks)."""
    narrow = sorted(narrow, key=lambda ic: ic[1]["u_left"])
    out, used = [], set()
    for i in range(len(narrow) - 1):
        if i in used:
            continue
        (ia, a), (ib, b) = narrow[i], narrow[i + 1]
        d = 0.5 * (a["d"] + b["d"])
        if abs(a["d"] - b["d"]) > max(cfg.disparity_bin_px, 0.03 * d):
            continue
        Z = float(rect.depth_from_disparity(d))
        span_m = (b["u_right"] - a["u_left"] + 1.0) * Z / rect.fx_px
        if not cfg.diameter_m[0] <= span_m <= cfg.diameter_m[1]:
            continue
        c = evaluate(np.concatenate([ia, ib]), uB, vB, dB, hB, rect, cfg, s, n_slices, block_fat_px, gray,
                      min_fill=False)
        if c["reason"] == "trunk":
            out.append(c)
            used.update((i, i + 1))
    return out


def suppress_overlaps(cands, rect=None, cfg=None, half_px: int = 0, rejected: dict | None = None):
    """Of clusters that share columns at nearly the same depth keep the best (a trunk split in
    two by a gap in its disparities); then drop a candidate the nearer ones hide.

    A farther candidate is seen only in its columns outside the nearer candidates' and outside
    the ``half_px`` columns beside them (where SGBM widens the nearer trunk and a patch
    straddles its edge): when that is narrower than the thinnest trunk (``cfg.diameter_m[0]``
    at its disparity) it is the nearer trunk's edge measured again, not a trunk of its own.
    Without ``rect`` and ``cfg`` only the first rule applies. Hidden ones are counted in
    ``rejected["hidden"]``."""
    cands = sorted(cands, key=lambda c: -c["score"])
    kept = []
    for c in cands:
        clash = False
        for k in kept:
            overlap = min(c["u_right"], k["u_right"]) - max(c["u_left"], k["u_left"])
            if overlap > 0 and abs(c["Z"] - k["Z"]) < max(0.3, 0.05 * k["Z"]):
                clash = True
                break
        if not clash:
            kept.append(c)
    if rect is None or cfg is None:
        return kept
    out = []
    for c in sorted(kept, key=lambda c: c["Z"]):
        cols = np.arange(np.ceil(c["u_left"]), np.floor(c["u_right"]) + 1)
        seen = np.ones(cols.size, bool)
        for k in out:
            seen &= (cols < k["u_left"] - half_px) | (cols > k["u_right"] + half_px)
        if seen.sum() < width_px(cfg.diameter_m[0], c["d"], rect):
            if rejected is not None:
                rejected["hidden"] = rejected.get("hidden", 0) + 1
            continue
        out.append(c)
    return out
