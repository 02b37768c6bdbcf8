"""MATLAB ``stereoParameters`` saved as a struct in a ``.mat`` file (read only)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, ValidationError
from ...rig import CameraModel, ImageSize, StereoRig
from .common import check_baseline, num_array, reraise, rotation_from_file, warn_rig

__all__ = ["read_matlab_rig"]

#
# Conventions from MathWorks' documentation of stereoParametersToOpenCV
# (https://www.mathworks.com/help/vision/ref/stereoparameterstoopencv.html): MATLAB puts the
# centre of the upper-left pixel at (1, 1), OpenCV at (0, 0), so the converted principal point
# is the MATLAB one minus 1 in x and y; OpenCV has no skew. MATLAB multiplies row vectors from
# the left, so IntrinsicMatrix is K transposed and RotationOfCamera2 is OpenCV's R transposed;
# TranslationOfCamera2 is OpenCV's T as a row. The newer PoseCamera2 (rigidtform3d, R2022b+)
# is the pose of camera 2 in camera 1 (it maps camera-2 points to camera 1, premultiply form):
# R = PoseCamera2.R^T and T = -PoseCamera2.R^T * PoseCamera2.Translation^T (as MathWorks'
# answer "How to construct stereoParameters with intrinsic and extrinsic matrix?" builds it:
# poseCamera2 = rigidtform3d(R', -R'*t)). ImageSize is [rows cols]; lengths are in WorldUnits.
_MATLAB_UNITS = {"mm": 1e-3, "millimeters": 1e-3, "millimetres": 1e-3, "cm": 1e-2, "centimeters": 1e-2,
                 "m": 1.0, "meters": 1.0, "metres": 1.0, "in": 0.0254, "inches": 0.0254}


def _mfield(s, name):
    if isinstance(s, dict):
        return s.get(name)
    if hasattr(s, "_fieldnames"):
        return getattr(s, name) if name in s._fieldnames else None
    if isinstance(s, np.ndarray) and s.dtype.names and name in s.dtype.names:
        v = s[name]
        while isinstance(v, np.ndarray) and v.dtype == object and v.size == 1:
            v = v.item()
        return v
    return None


def _mstr(v) -> str | None:
    if v is None:
        return None
    if isinstance(v, np.ndarray):
        if v.size == 0:
            return None
        v = v.reshape(-1)[0] if v.dtype.kind in "OU" and v.size == 1 else "".join(map(str, v.reshape(-1)))
    return str(v).strip()


def read_matlab_rig(path: str | os.PathLike, *, variable: str | None = None) -> StereoRig:
    """Import a MATLAB ``stereoParameters`` saved as a struct
    (``s = toStruct(stereoParams); save('p.mat', 's')``), converted to OpenCV conventions
    (see the comment at the top of this module for the source of each conversion)."""
    import scipy.io

    p = Path(path)
    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    try:
        m = scipy.io.loadmat(str(p), squeeze_me=True, struct_as_record=False)
    except Exception as e:       # scipy raises ValueError, MatReadError, IndexError... on bad files
        raise FileFormatError(f"not a readable MATLAB .mat file ({str(e)[:100]})", source=p) from None
    s = _stereo_struct(m, variable, p)
    units = _mstr(_mfield(s, "WorldUnits"))
    cams = []
    for i, name in ((1, "left"), (2, "right")):
        cam, cam_units = _camera(s, i, name, p)
        units = units or cam_units
        cams.append(cam)
    if units is None:
        units = "mm"
        warn_rig("no WorldUnits in the file; assuming millimetres (MATLAB's default)", p)
    scale = _MATLAB_UNITS.get(units.lower())
    if scale is None:
        raise ValidationError(f"unknown unit {units!r} (expected mm, cm, m or inches)", source=p, field="WorldUnits")
    R, T = _R_T(s, scale, p)
    try:
        rig = StereoRig.from_opencv(cams[0], cams[1], R, T)
    except ValidationError as e:
        raise reraise(e, p, {"T_right_left.t": "TranslationOfCamera2", "image_size": "ImageSize"}) from None
    check_baseline(rig, p, f"check WorldUnits ({units!r})")
    return rig


def _stereo_struct(m: dict, variable: str | None, p: Path):
    """The stereoParameters struct of a loaded .mat: ``variable``, the top level, or the one
    variable that has ``CameraParameters1``."""
    names = [k for k in m if not k.startswith("__")]
    if variable is not None:
        if variable not in m:
            raise FileFormatError(f"no variable {variable!r} (has: {', '.join(names)})", source=p, field=variable)
        return m[variable]
    if "CameraParameters1" in names:
        return m                            # fields saved as top-level variables
    cands = [k for k in names if _mfield(m[k], "CameraParameters1") is not None]
    if len(cands) != 1:
        raise FileFormatError("no stereoParameters struct (a variable with CameraParameters1, "
                              "CameraParameters2 and RotationOfCamera2/PoseCamera2; save it with "
                              "s = toStruct(stereoParams); save('p.mat', 's'))", source=p,
                              field="CameraParameters1")
    return m[cands[0]]


def _camera(s, i: int, name: str, p: Path) -> tuple[CameraModel, str | None]:
    """Camera ``i`` (1 or 2) of the struct in OpenCV conventions, and its WorldUnits if any."""
    fld = f"CameraParameters{i}"
    c = _mfield(s, fld)
    if c is None:
        raise FileFormatError("missing", source=p, field=fld)
    units = _mstr(_mfield(c, "WorldUnits"))
    intr = _mfield(c, "Intrinsics")          # cameraParameters may nest cameraIntrinsics
    src = c
    if _mfield(c, "IntrinsicMatrix") is None and _mfield(c, "K") is None and intr is not None:
        src = intr
    kfield = f"{fld}.IntrinsicMatrix"
    if _mfield(src, "K") is not None:
        kfield = f"{fld}.K"
        K = num_array(_mfield(src, "K"), (3, 3), field=f"{fld}.K", source=p).copy()
    elif _mfield(src, "IntrinsicMatrix") is not None:
        K = num_array(_mfield(src, "IntrinsicMatrix"), (3, 3), field=f"{fld}.IntrinsicMatrix",
                      source=p).T.copy()
    elif _mfield(src, "FocalLength") is not None and _mfield(src, "PrincipalPoint") is not None:
        f = num_array(_mfield(src, "FocalLength"), (2,), field=f"{fld}.FocalLength", source=p)
        pp = num_array(_mfield(src, "PrincipalPoint"), (2,), field=f"{fld}.PrincipalPoint", source=p)
        sk = float(_mfield(src, "Skew") or 0.0)
        K = np.array([[f[0], sk, pp[0]], [0, f[1], pp[1]], [0, 0, 1]])
    else:
        raise FileFormatError("no IntrinsicMatrix, K or FocalLength/PrincipalPoint", source=p,
                              field=f"{fld}.IntrinsicMatrix")
    K[0, 2] -= 1.0                        # MATLAB's 1-based pixel centres -> OpenCV's 0-based
    K[1, 2] -= 1.0
    rad = _mfield(src, "RadialDistortion")
    tan = _mfield(src, "TangentialDistortion")
    rad = np.zeros(2) if rad is None else num_array(rad, None, field=f"{fld}.RadialDistortion", source=p).reshape(-1)
    tan = np.zeros(2) if tan is None else num_array(tan, None, field=f"{fld}.TangentialDistortion", source=p).reshape(-1)
    if rad.size not in (2, 3):
        raise ValidationError(f"expected 2 or 3 coefficients, got {rad.size}", source=p, field=f"{fld}.RadialDistortion")
    if tan.size != 2:
        raise ValidationError(f"expected 2 coefficients, got {tan.size}", source=p, field=f"{fld}.TangentialDistortion")
    D = np.array([rad[0], rad[1], tan[0], tan[1], rad[2] if rad.size == 3 else 0.0])
    size = None
    isz = _mfield(src, "ImageSize")
    if isz is None and src is not c:
        isz = _mfield(c, "ImageSize")
    if isz is not None and np.size(isz) > 0:
        rc = num_array(isz, (2,), field=f"{fld}.ImageSize", source=p)
        size = ImageSize(int(rc[1]), int(rc[0]))      # MATLAB: [rows cols]
    try:
        return CameraModel(K, D, size, name=name), units
    except ValidationError as e:
        raise reraise(e, p, {f"{name}.K": kfield}) from None


def _R_T(s, scale: float, p: Path) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's stereo R (3, 3) and T (3,) in metres from RotationOfCamera2/TranslationOfCamera2
    or the newer PoseCamera2."""
    pose = _mfield(s, "PoseCamera2")
    if _mfield(s, "RotationOfCamera2") is not None:
        Rm = num_array(_mfield(s, "RotationOfCamera2"), (3, 3), field="RotationOfCamera2", source=p)
        tm = _mfield(s, "TranslationOfCamera2")
        if tm is None:
            raise FileFormatError("missing", source=p, field="TranslationOfCamera2")
        tm = num_array(tm, None, field="TranslationOfCamera2", source=p).reshape(-1)
        if tm.size != 3:
            raise ValidationError(f"expected 3 values, got {tm.size}", source=p, field="TranslationOfCamera2")
        return rotation_from_file(Rm.T, field="RotationOfCamera2", source=p), tm * scale
    if pose is None:
        raise FileFormatError("no RotationOfCamera2/TranslationOfCamera2 or PoseCamera2", source=p,
                              field="RotationOfCamera2")
    A = _mfield(pose, "A")
    if A is None and isinstance(pose, np.ndarray) and pose.shape == (4, 4):
        A = pose
    if A is not None:
        A = num_array(A, (4, 4), field="PoseCamera2.A", source=p)
        Rp, tp = A[:3, :3], A[:3, 3]
    else:
        if _mfield(pose, "R") is None or _mfield(pose, "Translation") is None:
            raise FileFormatError("needs R and Translation (or A)", source=p, field="PoseCamera2")
        Rp = num_array(_mfield(pose, "R"), (3, 3), field="PoseCamera2.R", source=p)
        tp = num_array(_mfield(pose, "Translation"), None, field="PoseCamera2.Translation", source=p).reshape(-1)
        if tp.size != 3:
            raise ValidationError(f"expected 3 values, got {tp.size}", source=p, field="PoseCamera2.Translation")
    Rp = rotation_from_file(Rp, field="PoseCamera2.R", source=p)
    return Rp.T, -Rp.T @ tp * scale
