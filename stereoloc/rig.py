"""Camera and stereo-rig values: ``CameraModel``, ``Mount``, ``CalibrationQuality``, ``StereoRig``.

All are frozen dataclasses validated on construction; every error names the field.
Frames and units follow docs/conventions.md: the right camera's pose is
``T_right_left`` (4, 4), mapping points from the left camera frame to the right one,
in metres.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ValidationError
from .frames import Rt_from_T, check_rotation, invert_T, rotation_angle_deg

__all__ = [
    "ImageSize",
    "DISTORTION_MODELS",
    "CameraModel",
    "Mount",
    "RejectedView",
    "CalibrationQuality",
    "StereoRig",
    "parse_image_size",
    "rig_rectified",
]

#: Distortion models (ROS names). ``plumb_bob``: OpenCV k1 k2 p1 p2 [k3];
#: ``rational_polynomial``: k1 k2 p1 p2 k3 k4 k5 k6 (OpenCV's rational model, optionally
#: followed by s1..s4 thin prism and tx ty tilt, as OpenCV orders them);
#: ``equidistant``: fisheye k1 k2 k3 k4 (cv2.fisheye).
DISTORTION_MODELS = {
    "plumb_bob": (4, 5),
    "rational_polynomial": (8, 12, 14),
    "equidistant": (4,),
}


@dataclass(frozen=True)
class ImageSize:
    """Image size in pixels."""

    width: int
    height: int

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not float(v).is_integer() or int(v) <= 0:
                raise ValidationError(f"must be a positive integer, got {v!r}", field=f"image_size.{name}")
            object.__setattr__(self, name, int(v))

    def as_tuple(self) -> tuple[int, int]:
        """``(width, height)``, the order OpenCV wants."""
        return (self.width, self.height)

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"


def parse_image_size(text: str, *, field: str = "image_size") -> ImageSize:
    """Parse ``"WxH"`` (e.g. ``"1280x720"``)."""
    try:
        w, h = str(text).lower().split("x")
        return ImageSize(int(w), int(h))
    except (ValueError, TypeError):
        raise ValidationError(f"expected WxH such as 1280x720, got {text!r}", field=field) from None


def _matrix(value, shape, field_name) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError("not a numeric matrix", field=field_name) from None
    if a.shape != shape:
        if a.size == int(np.prod(shape)) and len(shape) == 1:
            a = a.reshape(shape)
        else:
            raise ValidationError(f"expected shape {shape}, got {a.shape}", field=field_name)
    if not np.all(np.isfinite(a)):
        raise ValidationError("has non-finite entries", field=field_name)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A pinhole camera with lens distortion.

    Parameters
    ----------
    K : (3, 3) float
        Intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels, principal point
        in pixel-centre coordinates ((0, 0) is the centre of the top-left pixel; OpenCV's
        convention).
    dist : (N,) float
        Distortion coefficients in OpenCV's order for ``distortion_model``.
    image_size : ImageSize or None
        Size of the images this model describes; ``None`` when a file carried none (it is
        then taken from the first image pair it is used on).
    distortion_model : str
        One of :data:`DISTORTION_MODELS`.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: ImageSize | None = None
    distortion_model: str = "plumb_bob"
    name: str = "camera"

    def __post_init__(self):
        f = self.name
        K = _matrix(self.K, (3, 3), f"{f}.K")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValidationError(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}",
                                  field=f"{f}.K")
        if abs(K[1, 0]) > 0 or abs(K[2, 0]) > 0 or abs(K[2, 1]) > 0 or abs(K[2, 2] - 1.0) > 1e-9:
            raise ValidationError("expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] (is it transposed?)",
                                  field=f"{f}.K")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValidationError(f"unknown distortion model {self.distortion_model!r}; "
                                  f"known: {', '.join(DISTORTION_MODELS)}", field=f"{f}.distortion_model")
        try:
            d = np.array(self.dist, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValidationError("not a numeric vector", field=f"{f}.dist") from None
        if not np.all(np.isfinite(d)):
            raise ValidationError("has non-finite entries", field=f"{f}.dist")
        allowed = DISTORTION_MODELS[self.distortion_model]
        if d.size == 0:
            d = np.zeros(allowed[0])
        if d.size not in allowed:
            raise ValidationError(f"{self.distortion_model} takes {' or '.join(map(str, allowed))} "
                                  f"coefficients, got {d.size}", field=f"{f}.dist")
        d.setflags(write=False)
        size = self.image_size
        if size is not None and not isinstance(size, ImageSize):
            size = ImageSize(*size)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "image_size", size)

    # -- derived values -------------------------------------------------------------
    @property
    def fx_px(self) -> float:
        """Focal length along x, pixels (``K[0, 0]``)."""
        return float(self.K[0, 0])

    @property
    def fy_px(self) -> float:
        """Focal length along y, pixels (``K[1, 1]``)."""
        return float(self.K[1, 1])

    @property
    def cx_px(self) -> float:
        """Principal point x (column), pixels, pixel-centre coordinates (``K[0, 2]``)."""
        return float(self.K[0, 2])

    @property
    def cy_px(self) -> float:
        """Principal point y (row), pixels, pixel-centre coordinates (``K[1, 2]``)."""
        return float(self.K[1, 2])

    # Deprecated since 0.2.0 (units in names, like ``Rectification.fx_px``); removed in 0.3.0.
    @property
    def fx(self) -> float:
        """Deprecated alias of :attr:`fx_px`."""
        return self.fx_px

    @property
    def fy(self) -> float:
        """Deprecated alias of :attr:`fy_px`."""
        return self.fy_px

    @property
    def cx(self) -> float:
        """Deprecated alias of :attr:`cx_px`."""
        return self.cx_px

    @property
    def cy(self) -> float:
        """Deprecated alias of :attr:`cy_px`."""
        return self.cy_px

    @property
    def is_fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    def replace(self, **changes) -> "CameraModel":
        return dataclasses.replace(self, **changes)

    def with_image_size(self, size: ImageSize | tuple[int, int]) -> "CameraModel":
        size = size if isinstance(size, ImageSize) else ImageSize(*size)
        return self.replace(image_size=size)

    def scaled(self, size: ImageSize | tuple[int, int]) -> "CameraModel":
        """The same camera read out at another resolution of the same aspect ratio.

        Pixel-centre coordinates scale about the image's outer corner (-0.5, -0.5):
        ``u' = (u + 0.5) * s - 0.5``. Distortion coefficients act on normalised
        coordinates and do not change.
        """
        size = size if isinstance(size, ImageSize) else ImageSize(*size)
        if self.image_size is None:
            raise ValidationError("camera has no image size to scale from", field=f"{self.name}.image_size")
        sx = size.width / self.image_size.width
        sy = size.height / self.image_size.height
        if abs(sx - sy) > 0.5 / min(self.image_size.width, self.image_size.height) + 1e-3 * sx:
            raise ValidationError(f"aspect ratio differs: {self.image_size} -> {size}", field="image_size")
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return self.replace(K=K, image_size=size)

    # -- geometry -------------------------------------------------------------------
    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project points ``p_cam`` (N, 3), camera frame, metres, to distorted pixels (N, 2)."""
        import cv2

        p = np.ascontiguousarray(np.asarray(p_cam, dtype=np.float64).reshape(-1, 1, 3))
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        z = np.zeros(3)
        if self.is_fisheye:
            uv, _ = cv2.fisheye.projectPoints(p, z, z, self.K, self.dist)
        else:
            uv, _ = cv2.projectPoints(p, z, z, self.K, self.dist)
        return uv.reshape(-1, 2)

    def normalized_from_pixels(self, uv_px: np.ndarray) -> np.ndarray:
        """Undistort pixels ``uv_px`` (N, 2) to normalised coordinates ``(x/z, y/z)`` (N, 2).

        Uses OpenCV's iterative undistortion with a tight stopping criterion; the round trip
        through :meth:`project` is below 1e-3 px inside the image for real lenses.
        """
        import cv2

        uv = np.ascontiguousarray(np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2))
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        if self.is_fisheye:
            xy = cv2.fisheye.undistortPoints(uv, self.K, self.dist,
                                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
        else:
            # OpenCV 5 folded undistortPointsIter into undistortPoints(criteria=...)
            xy = cv2.undistortPoints(uv, self.K, self.dist, None, None, None,
                                     (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
        return xy.reshape(-1, 2)

    def rays_from_pixels(self, uv_px: np.ndarray) -> np.ndarray:
        """Unit rays (N, 3) in the camera frame through distorted pixels ``uv_px`` (N, 2)."""
        xy = self.normalized_from_pixels(uv_px)
        r = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def __eq__(self, other):
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (np.array_equal(self.K, other.K) and np.array_equal(self.dist, other.dist)
                and self.image_size == other.image_size
                and self.distortion_model == other.distortion_model)

    __hash__ = None


@dataclass(frozen=True)
class Mount:
    """How the rig sits on the vehicle: the LEFT optical centre's height and attitude.

    ``height_m`` above the ground (> 0); ``pitch_deg`` > 0 looks down; ``roll_deg`` > 0 puts
    the right side down (clockwise seen from behind). See
    :func:`stereoloc.frames.T_G_cam_from_mount`.
    """

    height_m: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self):
        for name in ("height_m", "pitch_deg", "roll_deg"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValidationError(f"must be a number, got {v!r}", field=f"mount.{name}") from None
            if not np.isfinite(v):
                raise ValidationError("must be finite", field=f"mount.{name}")
            object.__setattr__(self, name, v)
        if not 0 < self.height_m < 20:
            raise ValidationError(f"must be in (0, 20) m, got {self.height_m}", field="mount.height_m")
        if abs(self.pitch_deg) >= 90:
            raise ValidationError(f"must be in (-90, 90) deg, got {self.pitch_deg}", field="mount.pitch_deg")
        if abs(self.roll_deg) >= 90:
            raise ValidationError(f"must be in (-90, 90) deg, got {self.roll_deg}", field="mount.roll_deg")

    def T_G_cam(self) -> np.ndarray:
        """``T_G_cam`` (4, 4): left camera frame -> orchard ground frame G."""
        from .frames import T_G_cam_from_mount

        return T_G_cam_from_mount(self.height_m, self.pitch_deg, self.roll_deg)

    def T_ground_cam(self) -> np.ndarray:
        """Deprecated alias of :meth:`T_G_cam` (since 0.2.0; removed in 0.3.0)."""
        return self.T_G_cam()


@dataclass(frozen=True)
class RejectedView:
    """A calibration view left out, and why (``reason`` is one human-readable line)."""

    left: str
    right: str
    reason: str


@dataclass(frozen=True)
class CalibrationQuality:
    """What a calibration measured about itself (schema fixed; unknown values are ``None``).

    RMS values are reprojection errors in pixels; ``epipolar_rms_px`` is the RMS row
    difference of corresponding corners after rectification; ``square_size_measured_m``
    is the board's square size measured back by triangulation. ``board`` is the board
    definition as a plain dict (see :mod:`stereoloc.board`); ``date`` is ISO 8601.
    ``param_std`` maps parameter names (``fx_left``, ``baseline_m``, ...) to standard
    deviations; ``verdict`` is ``good``, ``acceptable`` or ``poor`` with ``reasons``.
    """

    rms_left_px: float | None = None
    rms_right_px: float | None = None
    rms_stereo_px: float | None = None
    epipolar_rms_px: float | None = None
    square_size_given_m: float | None = None
    square_size_measured_m: float | None = None
    views_used: int | None = None
    views_rejected: tuple[RejectedView, ...] = ()
    date: str | None = None
    board: dict[str, Any] | None = None
    distortion_model: str | None = None
    param_std: dict[str, float] = field(default_factory=dict)
    verdict: str | None = None
    reasons: tuple[str, ...] = ()
    software: str | None = None

    def __post_init__(self):
        rej = tuple(v if isinstance(v, RejectedView) else RejectedView(**v) for v in self.views_rejected)
        object.__setattr__(self, "views_rejected", rej)
        object.__setattr__(self, "reasons", tuple(str(r) for r in self.reasons))
        if self.verdict not in (None, "good", "acceptable", "poor"):
            raise ValidationError(f"must be good, acceptable or poor, got {self.verdict!r}",
                                  field="quality.verdict")


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two cameras and the pose of the right one relative to the left.

    Parameters
    ----------
    left, right : CameraModel
    T_right_left : (4, 4) float
        Maps points from the left camera frame to the right camera frame, metres.
        (OpenCV's ``stereoCalibrate`` ``R, T`` with ``x_right = R x_left + T``.)
    mount : Mount, optional
    quality : CalibrationQuality, optional
    """

    left: CameraModel
    right: CameraModel
    T_right_left: np.ndarray
    mount: Mount | None = None
    quality: CalibrationQuality | None = None

    def __post_init__(self):
        for name in ("left", "right"):
            if not isinstance(getattr(self, name), CameraModel):
                raise ValidationError("must be a CameraModel", field=name)
        if self.left.name != "left":
            object.__setattr__(self, "left", self.left.replace(name="left"))
        if self.right.name != "right":
            object.__setattr__(self, "right", self.right.replace(name="right"))
        T_right_left = _matrix(self.T_right_left, (4, 4), "T_right_left")
        if not np.allclose(T_right_left[3], [0, 0, 0, 1]):
            raise ValidationError("last row must be [0, 0, 0, 1]", field="T_right_left")
        check_rotation(T_right_left[:3, :3], field="T_right_left.R")
        if np.linalg.norm(T_right_left[:3, 3]) <= 0:
            raise ValidationError("baseline is zero", field="T_right_left.t")
        object.__setattr__(self, "T_right_left", T_right_left)
        a, b = self.left.image_size, self.right.image_size
        if a is not None and b is not None and a != b:
            raise ValidationError(f"left and right image sizes differ: {a} vs {b}", field="image_size")

    # -- derived values ---------------------------------------------------------------
    @property
    def R_right_left(self) -> np.ndarray:
        return self.T_right_left[:3, :3]

    @property
    def t_right_left_m(self) -> np.ndarray:
        return self.T_right_left[:3, 3]

    @property
    def T_left_right(self) -> np.ndarray:
        return invert_T(self.T_right_left)

    @property
    def baseline_m(self) -> float:
        """Distance between the optical centres, metres."""
        return float(np.linalg.norm(self.t_right_left_m))

    @property
    def rotation_angle_deg(self) -> float:
        """Angle of the rotation between the two cameras, degrees."""
        return rotation_angle_deg(self.R_right_left)

    @property
    def image_size(self) -> ImageSize | None:
        return self.left.image_size or self.right.image_size

    def replace(self, **changes) -> "StereoRig":
        return dataclasses.replace(self, **changes)

    def with_image_size(self, size: ImageSize | tuple[int, int]) -> "StereoRig":
        """Fill in a missing image size (files such as OpenCV's intrinsics.yml carry none)."""
        return self.replace(left=self.left.with_image_size(size), right=self.right.with_image_size(size))

    def scaled(self, size: ImageSize | tuple[int, int]) -> "StereoRig":
        """The same rig read out at another resolution of the same aspect ratio."""
        return self.replace(left=self.left.scaled(size), right=self.right.scaled(size), quality=None)

    def opencv_R_T(self) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's stereo ``R`` (3, 3) and ``T`` (3, 1) column, metres (the boundary form)."""
        R, t = Rt_from_T(self.T_right_left)
        return R, t.reshape(3, 1)

    @classmethod
    def from_opencv(cls, left: CameraModel, right: CameraModel, R, T, **kw) -> "StereoRig":
        """Build from OpenCV's ``R, T`` (``x_right = R x_left + T``), T in metres."""
        from .frames import T_from_Rt

        return cls(left, right, T_from_Rt(np.asarray(R, float), np.asarray(T, float).reshape(3)), **kw)

    def __eq__(self, other):
        if not isinstance(other, StereoRig):
            return NotImplemented
        return (self.left == other.left and self.right == other.right
                and np.array_equal(self.T_right_left, other.T_right_left)
                and self.mount == other.mount and self.quality == other.quality)

    __hash__ = None


#: The parameters of :func:`rig_rectified`, as a ValidationError's ``field`` names them.
RECTIFIED_RIG_FIELDS = ("focal_px", "cx_px", "cy_px", "baseline_m", "cx_right_px")


def rig_rectified(*, focal_px: float, cx_px: float, cy_px: float, baseline_m: float,
                  cx_right_px: float | None = None, image_size=None) -> StereoRig:
    """An already-rectified rig (ZED, RealSense, OAK streams, Middlebury): no distortion, R = I,
    the right camera ``baseline_m`` to the right; ``cx_right_px`` may differ from ``cx_px``
    (Middlebury's ``doffs = cx1 - cx0``).

    Raises
    ------
    ValidationError
        With ``field`` = the parameter's name (one of :data:`RECTIFIED_RIG_FIELDS`; a camera
        matrix that does not validate is blamed on ``focal_px``).
    """
    from .frames import T_from_Rt

    for name, v in (("focal_px", focal_px), ("cx_px", cx_px), ("cy_px", cy_px), ("baseline_m", baseline_m)):
        if v is None:
            raise ValidationError("required for a rectified rig", field=name)
    if not (math.isfinite(baseline_m) and baseline_m > 0):
        raise ValidationError(f"must be > 0, got {baseline_m}", field="baseline_m")
    cx1 = cx_px if cx_right_px is None else cx_right_px
    size = None if image_size is None else (image_size if isinstance(image_size, ImageSize) else ImageSize(*image_size))
    try:
        left = CameraModel([[focal_px, 0, cx_px], [0, focal_px, cy_px], [0, 0, 1]], np.zeros(5), size, name="left")
        right = CameraModel([[focal_px, 0, cx1], [0, focal_px, cy_px], [0, 0, 1]], np.zeros(5), size, name="right")
    except ValidationError as e:
        raise ValidationError(e.message, field="focal_px") from None
    return StereoRig(left, right, T_from_Rt(np.eye(3), [-baseline_m, 0.0, 0.0]))
