"""SGBM disparity: presets, (ROI) SGBM disparity, a trunk band read from it, and point clouds.

All disparities are in pixels of the RECTIFIED images, ``d = u_left - u_right``, with depth
``Z = f B / (d + doffs)`` (see :class:`stereoloc.rectification.Rectification`). Invalid is NaN.

- :func:`sgbm_preset` chooses SGBM parameters from the image size and the rig: the block size
  grows with the resolution, ``P1 = 8 cn bs^2``, ``P2 = 32 cn bs^2`` (OpenCV's recommendation),
  and the disparity range covers everything from ``max_distance_m`` to the nearest working
  distance ``min_distance_m`` (rounded up to a multiple of 16).
- :func:`compute_disparity` runs SGBM (optionally with a left-right check and a WLS filter from
  ``cv2.ximgproc``) on a whole rectified pair or only on a region of interest: the ROI is
  widened to the left by the disparity range, so the values inside it are the same as a full
  frame's (up to SGBM's path aggregation reaching less far).
- :func:`band_disparity` reads a trunk's disparity from an SGBM map: the trunk band's values
  carried down to the contact row, median with MAD rejection (``locate --method band``).
- :func:`point_cloud` triangulates a full-frame SGBM map into coloured 3D points (``locate --ply``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ValidationError
from ..rig import ImageSize
from ..trunk_geometry import band_grid
from .trunk_match import TrunkMatch

__all__ = ["SgbmPreset", "sgbm_preset", "compute_disparity", "disparity_window", "to_gray",
           "SGBM_MODES", "band_disparity", "point_cloud"]

SGBM_MODES = {"sgbm": 0, "hh": 1, "3way": 2, "hh4": 3}  # cv2.STEREO_SGBM_MODE_*


@dataclass(frozen=True)
class SgbmPreset:
    """SGBM parameters (OpenCV names, pixels; ``min_disparity``/``num_disparities`` in px).

    ``lr_check`` invalidates pixels whose right-to-left disparity disagrees by more than
    ``lr_max_diff_px``; ``wls`` runs the ximgproc weighted-least-squares filter (dense output,
    smoothed edges) with ``wls_lambda`` and ``wls_sigma``.
    """

    min_disparity: int = 0
    num_disparities: int = 128
    block_size: int = 5
    p1: int = 200
    p2: int = 800
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    mode: str = "3way"
    channels: int = 1
    lr_check: bool = False
    lr_max_diff_px: float = 1.0
    wls: bool = False
    wls_lambda: float = 8000.0
    wls_sigma: float = 1.5

    def __post_init__(self):
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValidationError(f"must be a positive multiple of 16, got {self.num_disparities}",
                                  field="num_disparities")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValidationError(f"must be odd and >= 1, got {self.block_size}", field="block_size")
        if self.mode not in SGBM_MODES:
            raise ValidationError(f"unknown mode {self.mode!r}; known: {', '.join(SGBM_MODES)}",
                                  field="mode")
        if self.channels not in (1, 3):
            raise ValidationError(f"must be 1 or 3, got {self.channels}", field="channels")
        if not 0 < self.p1 < self.p2:
            raise ValidationError(f"need 0 < P1 < P2, got P1={self.p1}, P2={self.p2}", field="p1")

    @property
    def max_disparity(self) -> int:
        """One past the largest disparity searched (px)."""
        return self.min_disparity + self.num_disparities

    def replace(self, **changes) -> "SgbmPreset":
        return replace(self, **changes)

    def matcher(self):
        """A ``cv2.StereoSGBM`` with these parameters."""
        import cv2

        return cv2.StereoSGBM.create(
            minDisparity=int(self.min_disparity), numDisparities=int(self.num_disparities),
            blockSize=int(self.block_size), P1=int(self.p1), P2=int(self.p2),
            disp12MaxDiff=int(self.disp12_max_diff), preFilterCap=int(self.pre_filter_cap),
            uniquenessRatio=int(self.uniqueness_ratio),
            speckleWindowSize=int(self.speckle_window_size), speckleRange=int(self.speckle_range),
            mode=SGBM_MODES[self.mode])


def _block_size_for(size: ImageSize) -> int:
    w = size.width
    if w <= 1000:
        return 5
    if w <= 2000:
        return 7
    return 9


def sgbm_preset(size: ImageSize | tuple[int, int], *, rig=None, rect=None,
                min_distance_m: float = 1.5, max_distance_m: float | None = None,
                channels: int = 1, block_size: int | None = None, **overrides) -> SgbmPreset:
    """The SGBM preset for images of ``size`` taken with ``rig``.

    Parameters
    ----------
    size : ImageSize or (width, height)
    rig : StereoRig, optional
        Gives the disparity range (via its rectification). Without a rig (and ``rect``) the
        range is a quarter of the image width.
    rect : Rectification, optional
        Use this rectification instead of computing ``rectify(rig)``.
    min_distance_m : float
        Nearest working distance: the largest disparity searched is ``f B / min - doffs``.
    max_distance_m : float, optional
        Farthest distance of interest; sets ``min_disparity`` (default: 0 px, i.e. infinity
        for rigs rectified with zero-disparity alignment).
    channels : int
        1 (grey, faster) or 3 (colour); enters P1/P2.
    block_size : int, optional
        Odd matching block size; default 5 up to 1000 px wide, 7 up to 2000, else 9.
    **overrides
        Any other :class:`SgbmPreset` field (``lr_check=True``, ``wls=True``, ...).
    """
    if not isinstance(size, ImageSize):
        size = ImageSize(*size)
    if not (min_distance_m > 0 and math.isfinite(min_distance_m)):
        raise ValidationError(f"must be a positive distance, got {min_distance_m}", field="min_distance_m")
    if max_distance_m is not None and not max_distance_m > min_distance_m:
        raise ValidationError(f"must be larger than min_distance_m ({min_distance_m}), got {max_distance_m}",
                              field="max_distance_m")
    bs = int(block_size) if block_size is not None else _block_size_for(size)
    if rect is None and rig is not None:
        from ..rectification import rectify

        rect = rectify(rig)
    if rect is not None:
        d_hi = rect.fB_px_m / min_distance_m - rect.doffs_px + 2.0
        d_lo = 0.0 if max_distance_m is None else rect.fB_px_m / max_distance_m - rect.doffs_px - 2.0
        d_lo = min(d_lo, 0.0) if rect.doffs_px <= 0 else d_lo
        min_d = int(math.floor(d_lo))
    else:
        d_hi = size.width / 4.0
        min_d = 0
    num = int(math.ceil(max(d_hi - min_d, 16) / 16.0) * 16)
    cn = int(channels)
    fields = dict(min_disparity=min_d, num_disparities=num, block_size=bs, p1=8 * cn * bs * bs,
                  p2=32 * cn * bs * bs, channels=cn)
    fields.update(overrides)
    return SgbmPreset(**fields)


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 grey (H, W) from BGR (H, W, 3) or grey input."""
    import cv2

    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _prepare(image: np.ndarray, preset: SgbmPreset) -> np.ndarray:
    if preset.channels == 1:
        return to_gray(image)
    if image.ndim == 2:
        import cv2

        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return image


def _sgbm(left: np.ndarray, right: np.ndarray, preset: SgbmPreset) -> np.ndarray:
    """SGBM (+ optional LR check / WLS) on two same-size rectified images -> float32, NaN invalid."""
    import cv2

    L = _prepare(left, preset)
    R = _prepare(right, preset)
    matcher = preset.matcher()
    raw = matcher.compute(L, R)
    invalid_raw = (preset.min_disparity - 1) * 16
    if preset.wls or preset.lr_check:
        if not hasattr(cv2, "ximgproc"):
            raise ValidationError("the WLS filter and LR check need opencv-contrib (cv2.ximgproc)",
                                  field="wls")
        right_matcher = cv2.ximgproc.createRightMatcher(matcher)
        raw_r = right_matcher.compute(R, L)
    if preset.wls:
        wls = cv2.ximgproc.createDisparityWLSFilter(matcher)
        wls.setLambda(float(preset.wls_lambda))
        wls.setSigmaColor(float(preset.wls_sigma))
        filt = wls.filter(raw, L, disparity_map_right=raw_r)
        conf = wls.getConfidenceMap()
        d = filt.astype(np.float32) / 16.0
        if conf is not None and conf.shape == d.shape:
            d[conf <= 0] = np.nan
    else:
        d = raw.astype(np.float32) / 16.0
        d[raw <= invalid_raw] = np.nan
    if preset.lr_check:
        dr = -raw_r.astype(np.float32) / 16.0          # right matcher yields negative disparities
        dr[raw_r <= -preset.max_disparity * 16] = np.nan
        h, w = d.shape
        cols = np.arange(w, dtype=np.float32)[None, :] - np.nan_to_num(d, nan=-1e6)
        ci = np.rint(cols).astype(np.int64)
        ok = (ci >= 0) & (ci < w) & np.isfinite(d)
        back = np.full(d.shape, np.nan, np.float32)
        rr = np.nonzero(ok)
        back[rr] = dr[rr[0], ci[rr]]
        d[~(np.abs(back - d) <= preset.lr_max_diff_px)] = np.nan
    return d


def disparity_window(rect_left: np.ndarray, rect_right: np.ndarray, preset: SgbmPreset) -> np.ndarray:
    """SGBM disparity (h, w) float32 (NaN invalid) of two same-size rectified WINDOWS.

    Columns ``< preset.max_disparity`` of the window cannot be matched (their partners lie left of
    the window) and are NaN; callers widen their windows to the left by that much.
    """
    if rect_left.shape[:2] != rect_right.shape[:2]:
        raise ValidationError(f"left and right windows differ in size: {rect_left.shape[:2]} vs "
                              f"{rect_right.shape[:2]}", field="rect_right")
    d = _sgbm(rect_left, rect_right, preset)
    d[:, :max(0, preset.max_disparity)] = np.nan
    return d


def compute_disparity(rect_left: np.ndarray, rect_right: np.ndarray, preset: SgbmPreset, *,
                      roi: tuple[int, int, int, int] | list | None = None) -> np.ndarray:
    """SGBM disparity of a rectified pair.

    Parameters
    ----------
    rect_left, rect_right : (H, W[, 3]) uint8, rectified left / right images
    preset : SgbmPreset
    roi : (x, y, w, h) or list of them, optional
        Compute only these rectangles of the left image (each widened to the left by the
        disparity range and by the block size, so the values inside are matched normally).

    Returns
    -------
    (H, W) float32
        Disparity in px (``u_left - u_right``); NaN where invalid or outside the ROIs.
    """
    if rect_left.shape[:2] != rect_right.shape[:2]:
        raise ValidationError(f"left and right images differ in size: {rect_left.shape[:2]} vs "
                              f"{rect_right.shape[:2]}", field="rect_right")
    if roi is None:
        return _sgbm(rect_left, rect_right, preset)
    H, W = rect_left.shape[:2]
    rois = [roi] if np.ndim(roi) == 1 and len(roi) == 4 and np.isscalar(roi[0]) else list(roi)
    out = np.full((H, W), np.nan, np.float32)
    half = preset.block_size // 2 + 1
    for r in rois:
        x, y, w, h = (int(round(v)) for v in r)
        if w <= 0 or h <= 0:
            raise ValidationError(f"empty ROI {tuple(r)}", field="roi")
        x0, x1 = max(0, x), min(W, x + w)
        y0, y1 = max(0, y), min(H, y + h)
        if x1 <= x0 or y1 <= y0:
            continue
        xa = max(0, x0 - preset.max_disparity - half)
        ya, yb = max(0, y0 - half), min(H, y1 + half)
        xb = min(W, x1 + half)
        d = _sgbm(rect_left[ya:yb, xa:xb], rect_right[ya:yb, xa:xb], preset)
        if xa > 0:
            d[:, :min(d.shape[1], preset.max_disparity)] = np.nan
        out[y0:y1, x0:x1] = d[y0 - ya:y1 - ya, x0 - xa:x1 - xa]
    return out


def band_disparity(disp: np.ndarray, geom, opts, *, x_off: int = 0, y_off: int = 0,
                   block_size: int = 5) -> TrunkMatch:
    """A trunk's disparity at its contact row from an SGBM map (``locate --method band``).

    Parameters
    ----------
    disp : (h, w) float32
        SGBM disparity (px, NaN invalid) of the rectified window whose top-left pixel is
        ``(x_off, y_off)`` of the rectified left image (the full frame: 0, 0).
    geom : TrunkGeometry
        The trunk in the rectified left image.
    opts : LocateOptions
        The band (``band_frac``, ``central_frac``, ...), ``min_valid`` / ``min_valid_frac``,
        ``sigma_d_scale`` and ``sigma_sgbm_floor_px``.
    block_size : int
        SGBM's block size: values are correlated over a block (about one independent value each).

    Returns
    -------
    TrunkMatch
        The band's values carried down to the contact row along the trunk, median after MAD
        rejection; ``reason="few_valid"`` with too few valid values.
    """
    xs, ys = band_grid(geom, opts, dense=True)
    xi = np.rint(xs).astype(int) - x_off
    yi = np.rint(ys).astype(int) - y_off
    h, w = disp.shape
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    vals = np.full(xs.shape, np.nan)
    vals[inside] = disp[yi[inside], xi[inside]]
    vals = vals - geom.slope_d * (ys - geom.vc_px)     # carry each sample down to the contact row
    v = vals[np.isfinite(vals)]
    need = max(opts.min_valid, int(math.ceil(opts.min_valid_frac * vals.size)))
    if v.size < need:
        return TrunkMatch.failed("few_valid")
    med = float(np.median(v))
    mad = 1.4826 * float(np.median(np.abs(v - med)))
    keep = v[np.abs(v - med) <= max(3.0 * mad, 0.5)]
    if keep.size < need:
        return TrunkMatch.failed("few_valid")
    med = float(np.median(keep))
    spread = 1.4826 * float(np.median(np.abs(keep - med)))
    n_eff = max(1.0, keep.size / float(block_size * block_size))
    sig = 1.2533 * max(spread, 1.0 / 16) / math.sqrt(n_eff)
    return TrunkMatch(med, math.sqrt((opts.sigma_d_scale * sig) ** 2 + opts.sigma_sgbm_floor_px ** 2))


def point_cloud(rect, left: np.ndarray, right: np.ndarray, *, preset: SgbmPreset | None = None,
                max_distance_m: float = 20.0, step_px: int = 2):
    """Coloured 3D points of an ORIGINAL pair: ``(points (N, 3) left camera frame m, colors (N, 3)
    uint8 RGB)``.

    Full-frame SGBM of the rectified pair (``rect``: a Rectification); every ``step_px``-th pixel
    with a valid disparity closer than ``max_distance_m`` (for ``locate --ply``).
    """
    rl, rr = rect.rectify_images(left, right)
    if preset is None:
        preset = sgbm_preset(rect.size, rect=rect)
    disp = compute_disparity(rl, rr, preset)
    H, W = disp.shape
    vv, uu = np.mgrid[0:H:step_px, 0:W:step_px]
    dd = disp[0:H:step_px, 0:W:step_px]
    ok = np.isfinite(dd)
    p = rect.left_from_rect(rect.points_from_disparity(
        np.stack([uu[ok], vv[ok]], axis=1).astype(float), dd[ok]))
    col = rl[0:H:step_px, 0:W:step_px][ok]
    if col.ndim == 1:
        col = np.repeat(col[:, None], 3, axis=1)
    else:
        col = col[:, ::-1]
    keep = np.all(np.isfinite(p), axis=1) & (p[:, 2] > 0) & (p[:, 2] < max_distance_m)
    return p[keep], np.ascontiguousarray(col[keep], dtype=np.uint8)
