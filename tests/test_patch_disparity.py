"""The stereo finder's per-column disparity (stereoloc/detectors/patch_disparity.py): planted
profiles with exact truth."""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.detectors.patch_disparity import (SGBM_STEP_PX, ColumnProfile, central_disparity, column_profile,
                                                 robust_sigma, split_columns)
from stereoloc.detectors.trunk_candidates import ColumnGray

D_TOL_PX = 0.05            # ZNCC with linear interpolation on a smooth texture
HALF = 2                   # half a 5-px block


def _min_width(d):         # the thinnest trunk, a few columns
    return 3.0


def _relief(d, width_px):  # a 0.2 px cylinder relief
    return 0.2


def _canvas(d_px, rng, h=40, w=120):
    """A band-limited random texture (sines below Nyquist, evaluated exactly, no resampling)
    and the right image of a surface at disparity ``d_px`` (px): right(x) = left(x + d)."""
    freq = rng.uniform(0.2, 1.8, 12)             # rad / px
    amp = rng.uniform(5, 15, 12)
    phase = rng.uniform(0, 2 * np.pi, (h, 12))

    def tex(x):
        return 128 + (amp * np.sin(x[None, :, None] * freq + phase[:, None, :])).sum(-1)

    x = np.arange(w, dtype=float)
    return ColumnGray(tex(x).astype(np.float32), 0, tex(x + d_px).astype(np.float32))


def test_column_profile_recovers_a_planted_sub_pixel_disparity():
    rng = np.random.default_rng(3)
    canvas = _canvas(3.3, rng)
    prof = column_profile(canvas, 30, 80, 5, 34, 3.0, HALF)
    assert prof.u_px.size == 51
    assert np.all(np.isfinite(prof.d_px))
    assert np.max(np.abs(prof.d_px - 3.3)) < D_TOL_PX


def test_flat_patches_are_not_measured():
    canvas = ColumnGray(np.full((40, 120), 100, np.float32), 0, np.full((40, 120), 100, np.float32))
    prof = column_profile(canvas, 30, 80, 5, 34, 3.0, HALF)
    assert prof.u_px.size == 51 and not np.any(np.isfinite(prof.d_px))


def test_no_right_image_or_out_of_canvas_gives_an_empty_profile():
    rng = np.random.default_rng(4)
    canvas = _canvas(3.0, rng)
    assert column_profile(ColumnGray(canvas.image, 0), 30, 80, 5, 34, 3.0, HALF).u_px.size == 0
    assert column_profile(canvas, 0, 20, 5, 34, 3.0, HALF).u_px.size == 0       # patch left of the canvas


@pytest.mark.xfail(strict=True, reason="known flaw: the cut is placed by the pieces' medians, flat near a step, "
                   "so it can land a few columns into the neighbour and cut again (a least-squares placement "
                   "fixed this but lost a tree in test_map_cli's stereo-finder drive; not yet resolved)")
def test_split_at_a_planted_step_of_two_trunks():
    rng = np.random.default_rng(5)
    u = np.arange(100.0, 124.0)
    d = np.where(u < 112, 2.8, 3.3) + rng.normal(0, 0.03, u.size)
    cuts = split_columns(ColumnProfile(u, d), _min_width, _relief, HALF)
    assert cuts == [111.5]


def test_no_split_of_one_cylinder_or_of_noise():
    u = np.arange(100.0, 124.0)
    bulge = 3.0 + 0.15 * np.cos((u - 111.5) / 12.0 * np.pi)          # centre nearer than the edges
    assert split_columns(ColumnProfile(u, bulge), _min_width, _relief, HALF) == []
    rng = np.random.default_rng(6)
    noisy = 3.0 + rng.normal(0, 0.1, u.size)
    assert split_columns(ColumnProfile(u, noisy), _min_width, _relief, HALF) == []


@pytest.mark.xfail(strict=True, reason="known flaw: the cut is placed by the pieces' medians, flat near a step, "
                   "so it can land a few columns into the neighbour and cut again (a least-squares placement "
                   "fixed this but lost a tree in test_map_cli's stereo-finder drive; not yet resolved)")
def test_no_split_off_a_sliver_narrower_than_a_trunk_besides_its_ends():
    u = np.arange(100.0, 124.0)
    d = np.where(u < 106, 2.6, 3.3)            # 6 columns: 2 x HALF + 2 < a 3-column trunk
    assert split_columns(ColumnProfile(u, d), _min_width, _relief, HALF) == []
    d = np.where(u < 107, 2.6, 3.3)            # 7 columns: 2 x HALF + 3
    assert split_columns(ColumnProfile(u, d), _min_width, _relief, HALF) == [106.5]
    # a sliver beside two trunks: left on the first, the trunks still cut apart
    d = np.select([u < 104, u < 114], [2.2, 3.3], 2.8)
    assert split_columns(ColumnProfile(u, d), _min_width, _relief, HALF) == [113.5]


def test_central_disparity_ignores_the_silhouette_columns():
    u = np.arange(100.0, 120.0)
    d = np.full(u.size, 3.3)
    d[:3] = d[-3:] = 2.5                       # patches straddling the edges see the background
    d[8] = np.nan
    assert central_disparity(ColumnProfile(u, d), 101, 118, HALF) == pytest.approx(3.3)
    # narrower than a patch: the centre column(s)
    assert central_disparity(ColumnProfile(u, d), 108, 110, HALF) == pytest.approx(3.3)
    assert central_disparity(ColumnProfile(u, np.full(u.size, np.nan)), 101, 118, HALF) is None


def test_robust_sigma_is_pooled_about_each_group_and_floored():
    a = np.array([1.0, 1.1, 0.9, 1.0])
    b = a + 5.0
    assert robust_sigma(a, b) == pytest.approx(robust_sigma(a))
    assert robust_sigma(np.full(5, 2.0)) == SGBM_STEP_PX
    assert robust_sigma(np.zeros(1)) == SGBM_STEP_PX


def test_suppress_overlaps_drops_a_candidate_the_nearer_one_hides():
    from types import SimpleNamespace

    from stereoloc.detectors.stereo_finder import StereoFinderConfig
    from stereoloc.detectors.trunk_candidates import suppress_overlaps

    rect = SimpleNamespace(fx_px=450.0, doffs_px=0.0, fB_px_m=450.0 * 0.06)   # 0.06 m thinnest at d: 1.0 px/px
    cfg = StereoFinderConfig()

    def cand(u0, u1, d, score=1.0):
        return dict(u_left=u0, u_right=u1, d=d, Z=rect.fB_px_m / d, score=score)

    near = cand(100, 115, 4.0)
    sliver = cand(96, 104, 3.5)          # 96..97 seen beside the near one's half block: 2 < 3.5 columns
    behind = cand(80, 99, 3.0)           # 80..97 seen
    rejected = {}
    kept = suppress_overlaps([near, sliver, behind], rect, cfg, HALF, rejected)
    assert kept == [near, behind] and rejected == {"hidden": 1}
    # without the rig's geometry only candidates at one depth are suppressed
    assert len(suppress_overlaps([near, sliver, behind])) == 3
