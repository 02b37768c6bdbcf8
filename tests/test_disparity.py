"""SGBM disparity: presets, SGBM (full frame, ROI, LR check, WLS) on synthetic shifts (the trunk-patch
matcher has its own tests: test_trunk_match.py)."""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.disparity import SgbmPreset, compute_disparity, disparity_window, sgbm_preset
from stereoloc.errors import ValidationError
from stereoloc.rectification import rectify
from stereoloc.rig import ImageSize

from test_rectification import distorted_rig, middlebury_like_rig

SGBM_MEDIAN_ERR_PX = 0.15


def textured_pair(d_px: float, shape=(120, 240), seed=0):
    """A random texture and its copy shifted left by ``d_px`` (sub-pixel via Fourier shift)."""
    import cv2

    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (shape[0], shape[1] + 64)).astype(np.float32), (0, 0), 1.2)
    F = np.fft.fft(base, axis=1)
    k = np.fft.fftfreq(base.shape[1])
    shifted = np.real(np.fft.ifft(F * np.exp(2j * np.pi * k * d_px), axis=1))   # x -> x + d
    left = np.clip(base, 0, 255).astype(np.uint8)[:, 32:32 + shape[1]]
    right = np.clip(shifted, 0, 255).astype(np.uint8)[:, 32:32 + shape[1]]
    return left, right


def test_preset_from_rig():
    rig = distorted_rig()
    p = sgbm_preset(ImageSize(1280, 720), rig=rig, min_distance_m=1.5)
    rect = rectify(rig)
    assert p.num_disparities % 16 == 0
    assert p.max_disparity >= rect.fB_px_m / 1.5
    assert p.block_size == 7 and p.p1 == 8 * 7 * 7 and p.p2 == 32 * 7 * 7
    assert sgbm_preset((640, 480)).block_size == 5
    assert sgbm_preset((4000, 3000)).block_size == 9
    c = sgbm_preset((640, 480), channels=3, block_size=3)
    assert c.p1 == 8 * 3 * 9 and c.p2 == 32 * 3 * 9
    far = sgbm_preset(ImageSize(1280, 720), rig=rig, min_distance_m=3.0)
    assert far.num_disparities < p.num_disparities
    # an already-rectified rig with doffs searches d = fB/Z - doffs
    mb = rectify(middlebury_like_rig())
    q = sgbm_preset(mb.size, rect=mb, min_distance_m=2.0, max_distance_m=5.0)
    assert q.min_disparity <= mb.disparity_from_depth(5.0) and q.max_disparity >= mb.disparity_from_depth(2.0)


def test_preset_errors():
    with pytest.raises(ValidationError, match="multiple of 16"):
        SgbmPreset(num_disparities=20)
    with pytest.raises(ValidationError, match="odd"):
        SgbmPreset(block_size=4)
    with pytest.raises(ValidationError, match="unknown mode"):
        SgbmPreset(mode="fast")
    with pytest.raises(ValidationError, match="1 or 3"):
        SgbmPreset(channels=2)
    with pytest.raises(ValidationError, match="P1 < P2"):
        SgbmPreset(p1=100, p2=50)
    with pytest.raises(ValidationError, match="positive distance"):
        sgbm_preset((640, 480), min_distance_m=0)
    with pytest.raises(ValidationError, match="larger than"):
        sgbm_preset((640, 480), min_distance_m=2, max_distance_m=1)


@pytest.mark.parametrize("d_true", [7.0, 12.4])
def test_sgbm_full_roi_lr_wls(d_true):
    left, right = textured_pair(d_true)
    p = SgbmPreset(num_disparities=32, block_size=5, p1=200, p2=800)
    d = compute_disparity(left, right, p)
    assert d.dtype == np.float32 and d.shape == left.shape
    assert np.isnan(d[:, :20]).all()                         # no partner in the right image
    inner = d[10:-10, 40:-10]
    assert abs(np.nanmedian(inner) - d_true) < SGBM_MEDIAN_ERR_PX
    roi = (120, 40, 40, 30)
    dr = compute_disparity(left, right, p, roi=roi)
    assert np.isnan(dr[:40]).all() and np.isnan(dr[:, :120]).all()
    win = dr[40:70, 120:160]
    assert abs(np.nanmedian(win) - d_true) < SGBM_MEDIAN_ERR_PX
    two = compute_disparity(left, right, p, roi=[roi, (60, 80, 20, 10)])
    assert np.isfinite(two[80:90, 60:80]).mean() > 0.8
    lr = compute_disparity(left, right, p.replace(lr_check=True))
    assert abs(np.nanmedian(lr[10:-10, 40:-10]) - d_true) < SGBM_MEDIAN_ERR_PX
    wls = compute_disparity(left, right, p.replace(wls=True))
    assert abs(np.nanmedian(wls[10:-10, 40:-10]) - d_true) < 2 * SGBM_MEDIAN_ERR_PX
    w = disparity_window(left[:, 100:], right[:, 100:], p)
    assert np.isnan(w[:, :p.max_disparity]).all()


def test_sgbm_errors():
    left, right = textured_pair(5.0)
    p = SgbmPreset(num_disparities=16)
    with pytest.raises(ValidationError, match="differ in size"):
        compute_disparity(left, right[:, :-1], p)
    with pytest.raises(ValidationError, match="differ in size"):
        disparity_window(left, right[:-1], p)
    with pytest.raises(ValidationError, match="empty ROI"):
        compute_disparity(left, right, p, roi=(0, 0, 0, 10))


def test_lr_and_wls_need_ximgproc(monkeypatch):
    import cv2

    left, right = textured_pair(5.0)
    monkeypatch.delattr(cv2, "ximgproc")
    with pytest.raises(ValidationError, match="ximgproc"):
        compute_disparity(left, right, SgbmPreset(num_disparities=16, wls=True))
