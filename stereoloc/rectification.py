"""Stereo rectification: the ``Rectification`` value, its maps, and point mapping.

``rectify(rig)`` computes, once per rig (cached on the rig's parameters), OpenCV's
``stereoRectify`` rotations ``R1, R2`` (original camera frame -> rectified frame), the
rectified projections ``P1, P2``, ``Q``, the valid-pixel ROIs and the remap tables of both
cameras. Frames and pixels follow docs/conventions.md: ``p_rect_left = R1 @ p_left``; all pixel
positions are pixel-centre coordinates, and every function says which image they live in.

Already-rectified rigs (Middlebury: identity rotation, no distortion, same focal length and
``cy`` in both cameras, a purely horizontal baseline) are recognised and NOT re-sampled: their
images are used as they are, ``R1 = R2 = I``, and the cameras may keep different principal
points ``cx``; the difference is the disparity offset ``doffs_px = cx_right - cx_left``, so that
depth is ``Z = f B / (d + doffs_px)`` everywhere in stereoloc.

For speed the localisation never rectifies whole frames: :meth:`Rectification.rectify_window`
remaps only a window of the rectified image (slices of the precomputed maps, or maps computed
on the fly by projection where the window leaves the rectified canvas), and the trunk-patch
matcher samples only the positions it needs: :meth:`Rectification.original_coords` maps
rectified positions to the original image, :meth:`Rectification.sample_gray` interpolates the
original image there.
"""
from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .errors import ValidationError
from .frames import T_from_Rt
from .rig import CameraModel, ImageSize, StereoRig

__all__ = ["Rectification", "rectify", "clear_rectification_cache"]

#: Tolerance for recognising an already-rectified rig (rotation entries, relative offsets).
_RECTIFIED_TOL = 1e-9
#: Undistortion stopping criterion (OpenCV 5 folded undistortPointsIter into undistortPoints).
_UNDISTORT_CRITERIA = (3, 50, 1e-12)  # COUNT | EPS
_CACHE_SIZE = 8

_cache: "OrderedDict[tuple, Rectification]" = OrderedDict()
_cache_lock = threading.Lock()


@dataclass(frozen=True, eq=False)
class Rectification:
    """A rig's rectification (a value: nothing in it changes after :func:`rectify`).

    Attributes
    ----------
    R1, R2 : (3, 3) float
        Rotations original left/right camera frame -> rectified left/right frame.
    P1, P2 : (3, 4) float
        Projections of the rectified left frame into the rectified left/right images (pixels).
    Q : (4, 4) float
        OpenCV's disparity-to-depth matrix: ``(u, v, d, 1) -> (X, Y, Z, W)`` in the rectified
        left frame (includes the principal-point difference ``doffs_px``).
    size : ImageSize
        Size of the rectified images (the same as the originals).
    roi_left, roi_right : tuple[int, int, int, int]
        ``(x, y, w, h)`` rectangle of the valid rectified pixels of each image.
    focal_px : float
        Rectified focal length (``P1[0, 0]``), pixels.
    baseline_m : float
        Distance between the optical centres, metres.
    doffs_px : float
        ``cx_right - cx_left`` of the rectified cameras (0 for rigs rectified here with
        zero-disparity alignment; the Middlebury ``doffs`` for already-rectified rigs).
    identity : bool
        True for an already-rectified rig: the images are used as they are.
    maps_left, maps_right : tuple of two (H, W) float32 or None
        ``remap`` tables: rectified pixel -> original pixel (None when ``identity``).
    rig : StereoRig
        The rig this rectifies.
    alpha : float
        OpenCV's free scaling parameter used.
    """

    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    size: ImageSize
    roi_left: tuple[int, int, int, int]
    roi_right: tuple[int, int, int, int]
    focal_px: float
    baseline_m: float
    doffs_px: float
    identity: bool
    maps_left: tuple[np.ndarray, np.ndarray] | None
    maps_right: tuple[np.ndarray, np.ndarray] | None
    rig: StereoRig
    alpha: float = 0.0

    # -- derived values ------------------------------------------------------------------
    @property
    def fx_px(self) -> float:
        return float(self.P1[0, 0])

    @property
    def fy_px(self) -> float:
        return float(self.P1[1, 1])

    @property
    def cx_px(self) -> float:
        """Principal point column of the rectified LEFT image."""
        return float(self.P1[0, 2])

    @property
    def cy_px(self) -> float:
        return float(self.P1[1, 2])

    @property
    def fB_px_m(self) -> float:
        """``f * B`` (pixel metres): ``Z = fB / (d + doffs)``."""
        return self.focal_px * self.baseline_m

    @property
    def T_left_rect(self) -> np.ndarray:
        """(4, 4) rectified left frame -> original left camera frame (``R1^T``)."""
        return T_from_Rt(self.R1.T, np.zeros(3))

    def disparity_from_depth(self, Z_m):
        """Disparity (px) of points at depth ``Z_m`` (rectified left frame, metres)."""
        if isinstance(Z_m, float):
            return self.fB_px_m / Z_m - self.doffs_px if Z_m != 0 else math.copysign(math.inf, Z_m)
        return self.fB_px_m / np.asarray(Z_m, dtype=float) - self.doffs_px

    def depth_from_disparity(self, disparity_px):
        """Depth ``Z`` (m, rectified left frame) from disparity; NaN where ``d + doffs <= 0``."""
        if isinstance(disparity_px, float):
            d = disparity_px + self.doffs_px
            return self.fB_px_m / d if d > 0 else math.nan
        d = np.asarray(disparity_px, dtype=float) + self.doffs_px
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(d > 0, self.fB_px_m / d, np.nan)

    # -- points ----------------------------------------------------------------------------
    def points_from_disparity(self, uv_rect_px: np.ndarray, disparity_px) -> np.ndarray:
        """Triangulate rectified left pixels with their disparities.

        Parameters
        ----------
        uv_rect_px : (N, 2) float, rectified left image
        disparity_px : (N,) float

        Returns
        -------
        (N, 3) float, rectified left frame, metres (NaN where the disparity is unusable).
        """
        uv = np.asarray(uv_rect_px, dtype=float).reshape(-1, 2)
        Z = self.depth_from_disparity(np.asarray(disparity_px, dtype=float).reshape(-1))
        X = (uv[:, 0] - self.cx_px) * Z / self.fx_px
        Y = (uv[:, 1] - self.cy_px) * Z / self.fy_px
        return np.stack([X, Y, Z], axis=1)

    def left_from_rect(self, p_rect: np.ndarray) -> np.ndarray:
        """Points (N, 3) rectified left frame -> original left camera frame (``R1^T p``)."""
        return np.asarray(p_rect, dtype=float) @ self.R1

    def rect_from_left(self, p_left: np.ndarray) -> np.ndarray:
        """Points (N, 3) original left camera frame -> rectified left frame (``R1 p``)."""
        return np.asarray(p_left, dtype=float) @ self.R1.T

    def project_rect(self, p_rect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project rectified-left-frame points (N, 3) into both rectified images.

        Returns ``(uv_left (N, 2), uv_right (N, 2))``.
        """
        p = np.asarray(p_rect, dtype=float).reshape(-1, 3)
        h = np.concatenate([p, np.ones((p.shape[0], 1))], axis=1)
        out = []
        for P in (self.P1, self.P2):
            q = h @ P.T
            out.append(q[:, :2] / q[:, 2:3])
        return out[0], out[1]

    def _cam(self, side: str) -> tuple[CameraModel, np.ndarray, np.ndarray]:
        if side == "left":
            return self.rig.left, self.R1, self.P1
        if side == "right":
            return self.rig.right, self.R2, self.P2
        raise ValidationError(f"side must be 'left' or 'right', got {side!r}", field="side")

    def rect_from_original(self, uv_px: np.ndarray, side: str = "left") -> np.ndarray:
        """Original (distorted) pixels (N, 2) of camera ``side`` -> rectified pixels (N, 2)."""
        import cv2

        uv = np.ascontiguousarray(np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2))
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        cam, R, P = self._cam(side)
        if self.identity:
            return uv.reshape(-1, 2).copy()
        if cam.is_fisheye:
            out = cv2.fisheye.undistortPoints(uv, cam.K, cam.dist, R=R, P=P[:3, :3],
                                              criteria=_UNDISTORT_CRITERIA)
        else:
            out = cv2.undistortPoints(uv, cam.K, cam.dist, None, R, P[:3, :3], _UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def original_from_rect(self, uv_rect_px: np.ndarray, side: str = "left") -> np.ndarray:
        """Rectified pixels (N, 2) of camera ``side`` -> original (distorted) pixels (N, 2).

        The exact inverse of :meth:`rect_from_original`: the rectified ray is rotated back into
        the camera frame and projected with the camera's distortion.
        """
        uv = np.asarray(uv_rect_px, dtype=np.float64).reshape(-1, 2)
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        if self.identity:
            return uv.copy()
        cam, R, P = self._cam(side)
        K = P[:3, :3]
        rays = np.stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1],
                         np.ones(uv.shape[0])], axis=1)
        return cam.project(rays @ R)   # R^T applied to row vectors

    def rect_from_original_left(self, uv_px):
        """Original left pixels (N, 2) -> rectified left pixels (N, 2)."""
        return self.rect_from_original(uv_px, "left")

    def original_from_rect_left(self, uv_rect_px):
        """Rectified left pixels (N, 2) -> original left pixels (N, 2)."""
        return self.original_from_rect(uv_rect_px, "left")

    def rect_from_original_right(self, uv_px):
        """Original right pixels (N, 2) -> rectified right pixels (N, 2)."""
        return self.rect_from_original(uv_px, "right")

    def original_from_rect_right(self, uv_rect_px):
        """Rectified right pixels (N, 2) -> original right pixels (N, 2)."""
        return self.original_from_rect(uv_rect_px, "right")

    # -- images ----------------------------------------------------------------------------
    def check_images(self, left: np.ndarray, right: np.ndarray) -> None:
        """Raise :class:`ValidationError` unless both images have the rig's size."""
        W, H = self.size.as_tuple()
        for name, img in (("left", left), ("right", right)):
            if img is None or getattr(img, "ndim", 0) not in (2, 3):
                raise ValidationError("not an image array", field=name)
            if img.shape[:2] != (H, W):
                raise ValidationError(
                    f"image is {img.shape[1]}x{img.shape[0]} but the rig is calibrated for {self.size}"
                    f" (use a rig for this resolution, or 'stereoloc rig scale')", field=name)

    def rectify_images(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectify a whole original pair; an already-rectified rig returns the images unchanged."""
        import cv2

        self.check_images(left, right)
        if self.identity:
            return left, right
        out = []
        for img, (mx, my) in ((left, self.maps_left), (right, self.maps_right)):
            out.append(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        return out[0], out[1]

    def window_maps(self, side: str, x0: int, y0: int, x1: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        """Remap tables (h, w) float32 for the rectified window ``[x0, x1) x [y0, y1)`` of ``side``.

        Inside the rectified canvas these are views into the precomputed maps; where the window
        leaves the canvas the tables are computed by projection (:meth:`original_from_rect`), so
        a trunk at the border of the original image can still be rectified.
        """
        W, H = self.size.as_tuple()
        if x1 <= x0 or y1 <= y0:
            raise ValidationError(f"empty window [{x0}, {x1}) x [{y0}, {y1})", field="window")
        if self.identity:
            xs = np.arange(x0, x1, dtype=np.float32)
            ys = np.arange(y0, y1, dtype=np.float32)
            return np.broadcast_to(xs, (y1 - y0, x1 - x0)).copy(), np.broadcast_to(ys[:, None], (y1 - y0, x1 - x0)).copy()
        maps = self.maps_left if side == "left" else self.maps_right
        if 0 <= x0 and 0 <= y0 and x1 <= W and y1 <= H:
            return maps[0][y0:y1, x0:x1], maps[1][y0:y1, x0:x1]
        uu, vv = np.meshgrid(np.arange(x0, x1, dtype=float), np.arange(y0, y1, dtype=float))
        return self.original_coords(side, uu, vv)

    def original_coords(self, side: str, xs_rect_px: np.ndarray, ys_rect_px: np.ndarray):
        """Original-image coordinates ``(x, y)`` (float32 arrays of ``xs_rect_px``'s shape) of
        rectified positions of ``side`` (any shape, fractional positions allowed).

        Inside the rectified canvas the precomputed maps are interpolated (they are smooth: exact
        to ~1e-4 px); positions outside it are projected (:meth:`original_from_rect`).
        """
        import cv2

        xs, ys = xs_rect_px, ys_rect_px
        if self.identity:
            return xs.astype(np.float32), ys.astype(np.float32)
        W, H = self.size.as_tuple()
        # ufunc reductions: for the few hundred positions of a trunk band, the ndarray methods'
        # Python wrappers cost more than the work
        if (_MIN(xs, axis=None) >= 0 and _MIN(ys, axis=None) >= 0 and _MAX(xs, axis=None) <= W - 1
                and _MAX(ys, axis=None) <= H - 1):
            mx, my = self.maps_left if side == "left" else self.maps_right
            X = xs.astype(np.float32)
            Y = ys.astype(np.float32)
            return (cv2.remap(mx, X, Y, cv2.INTER_LINEAR),
                    cv2.remap(my, X, Y, cv2.INTER_LINEAR))
        src = self.original_from_rect(np.stack([xs.ravel(), ys.ravel()], axis=1), side)
        return (src[:, 0].reshape(xs.shape).astype(np.float32),
                src[:, 1].reshape(xs.shape).astype(np.float32))

    def sample_gray(self, image: np.ndarray, side: str, xs_rect_px: np.ndarray,
                    ys_rect_px: np.ndarray) -> np.ndarray:
        """Grey float32 samples (shape of ``xs_rect_px``) of the rectified ``side`` image at
        rectified positions, interpolated straight from the ORIGINAL ``image`` (H, W[, 3]) uint8
        (bilinear; positions beyond the image replicate its border)."""
        import cv2

        mx, my = self.original_coords(side, xs_rect_px, ys_rect_px)
        patch = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if patch.ndim == 3:
            patch = cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY)
        return patch.astype(np.float32)

    def rectify_window(self, image: np.ndarray, side: str, x0: int, y0: int, x1: int, y1: int,
                       *, border_value: float = 0) -> np.ndarray:
        """The window ``[x0, x1) x [y0, y1)`` (rectified pixel indices) of the rectified image
        of ``side``, remapped from the ORIGINAL ``image``; pixels with no source are
        ``border_value``."""
        import cv2

        x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
        if self.identity:
            H, W = image.shape[:2]
            if 0 <= x0 and 0 <= y0 and x1 <= W and y1 <= H:
                return image[y0:y1, x0:x1]
        mx, my = self.window_maps(side, x0, y0, x1, y1)
        return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=border_value)


_MIN, _MAX = np.minimum.reduce, np.maximum.reduce


def _rig_key(rig: StereoRig, alpha: float) -> tuple:
    parts = [float(alpha)]
    for cam in (rig.left, rig.right):
        parts += [cam.K.tobytes(), cam.dist.tobytes(), cam.distortion_model,
                  None if cam.image_size is None else cam.image_size.as_tuple()]
    parts.append(np.asarray(rig.T_right_left).tobytes())
    return tuple(parts)


def _already_rectified(rig: StereoRig) -> bool:
    L, R = rig.left, rig.right
    t = rig.t_right_left_m
    tol = _RECTIFIED_TOL
    return (np.max(np.abs(rig.R_right_left - np.eye(3))) <= tol
            and abs(t[1]) <= tol * abs(t[0]) and abs(t[2]) <= tol * abs(t[0])
            and not L.has_distortion and not R.has_distortion
            and abs(L.fx_px - R.fx_px) <= tol * L.fx_px and abs(L.fy_px - R.fy_px) <= tol * L.fy_px
            and abs(L.cy_px - R.cy_px) <= 1e-6 and L.K[0, 1] == 0 and R.K[0, 1] == 0)


def clear_rectification_cache() -> None:
    """Forget every cached :class:`Rectification` (tests; memory)."""
    with _cache_lock:
        _cache.clear()


def rectify(rig: StereoRig, *, alpha: float = 0.0) -> Rectification:
    """Rectify ``rig``: rotations, projections, Q, valid ROIs and remap tables (cached).

    Parameters
    ----------
    rig : StereoRig
        Must carry its image size.
    alpha : float
        OpenCV's free scaling in [0, 1]: 0 keeps only valid pixels (zoomed), 1 keeps every
        source pixel (black borders). Ignored for already-rectified rigs.

    Returns
    -------
    Rectification
        The same object for the same rig parameters (computed once).

    Raises
    ------
    ValidationError
        The rig has no image size, ``alpha`` is outside [0, 1], or the cameras are not side
        by side with the right camera on the right (vertical rigs are not supported).
    """
    import cv2

    if not isinstance(rig, StereoRig):
        raise ValidationError("expected a StereoRig", field="rig")
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ValidationError(f"must be in [0, 1], got {alpha}", field="alpha")
    size = rig.image_size
    if size is None:
        raise ValidationError("the rig has no image size; give one (e.g. --image-size 1280x720)",
                              field="image_size")
    key = _rig_key(rig, alpha)
    with _cache_lock:
        hit = _cache.get(key)
        if hit is not None:
            _cache.move_to_end(key)
            return hit

    W, H = size.as_tuple()
    Lc, Rc = rig.left, rig.right
    if _already_rectified(rig):
        tx = float(rig.t_right_left_m[0])
        R1 = np.eye(3)
        R2 = np.eye(3)
        P1 = np.zeros((3, 4))
        P1[:, :3] = Lc.K
        P2 = np.zeros((3, 4))
        P2[:, :3] = Rc.K
        P2[0, 3] = Rc.fx_px * tx
        Q = np.array([[1, 0, 0, -Lc.cx_px], [0, 1, 0, -Lc.cy_px], [0, 0, 0, Lc.fx_px],
                      [0, 0, -1.0 / tx, (Lc.cx_px - Rc.cx_px) / tx]])
        roi = (0, 0, W, H)
        identity = True
        maps_l = maps_r = None
        roi_l = roi_r = roi
    else:
        Rm, T = rig.opencv_R_T()
        if Lc.is_fisheye or Rc.is_fisheye:
            if not (Lc.is_fisheye and Rc.is_fisheye):
                raise ValidationError("mixing fisheye and pinhole cameras is not supported",
                                      field="distortion_model")
            R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
                Lc.K, Lc.dist, Rc.K, Rc.dist, (W, H), Rm, T, cv2.CALIB_ZERO_DISPARITY,
                balance=alpha)
            roi_l = roi_r = (0, 0, W, H)
            maps_l = cv2.fisheye.initUndistortRectifyMap(Lc.K, Lc.dist, R1, P1[:3, :3], (W, H), cv2.CV_32FC1)
            maps_r = cv2.fisheye.initUndistortRectifyMap(Rc.K, Rc.dist, R2, P2[:3, :3], (W, H), cv2.CV_32FC1)
        else:
            R1, R2, P1, P2, Q, roi_l, roi_r = cv2.stereoRectify(
                Lc.K, Lc.dist, Rc.K, Rc.dist, (W, H), Rm, T,
                flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
            maps_l = cv2.initUndistortRectifyMap(Lc.K, Lc.dist, R1, P1[:3, :3], (W, H), cv2.CV_32FC1)
            maps_r = cv2.initUndistortRectifyMap(Rc.K, Rc.dist, R2, P2[:3, :3], (W, H), cv2.CV_32FC1)
        identity = False
        if abs(P2[1, 3]) > 1e-9 * max(1.0, abs(P2[0, 3])):
            raise ValidationError("the cameras are stacked vertically; only side-by-side rigs are "
                                  "supported", field="T_right_left")
    if P2[0, 3] >= 0:
        raise ValidationError("the right camera is not to the right of the left one "
                              "(are left and right swapped?)", field="T_right_left")
    focal = float(P1[0, 0])
    baseline = float(-P2[0, 3] / P2[0, 0])
    for m in (maps_l, maps_r):
        if m is not None:
            for a in m:
                a.setflags(write=False)
    rect = Rectification(
        R1=np.asarray(R1, float), R2=np.asarray(R2, float), P1=np.asarray(P1, float),
        P2=np.asarray(P2, float), Q=np.asarray(Q, float), size=size,
        roi_left=tuple(int(v) for v in roi_l), roi_right=tuple(int(v) for v in roi_r),
        focal_px=focal, baseline_m=baseline, doffs_px=float(P2[0, 2] - P1[0, 2]),
        identity=identity, maps_left=None if maps_l is None else tuple(maps_l),
        maps_right=None if maps_r is None else tuple(maps_r), rig=rig, alpha=alpha)
    with _cache_lock:
        _cache[key] = rect
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return rect
