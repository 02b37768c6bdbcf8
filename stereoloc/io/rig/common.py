"""What the rig readers and writers share: the warning class, field-naming re-raise, checked
numeric arrays, rotations stored with few digits, the baseline plausibility check, YAML loading,
and OpenCV's rectification matrices (the OpenCV and ROS writers both store them).

Not public API: the format modules import these; users import from :mod:`stereoloc.io.rig`.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, StereolocError, ValidationError
from ...frames import ORTHONORMAL_TOL, orthonormalize
from ...rig import DISTORTION_MODELS, ImageSize, StereoRig

#: Baselines outside this range (metres) are probably in the wrong unit: warn.
BASELINE_PLAUSIBLE_M = (0.02, 1.0)

#: Rotations that other tools store with few digits are re-orthonormalised (with a warning)
#: when they are this close to a rotation; farther off is an error.
REORTHONORMALISE_TOL = 1e-3

TRANSLATION_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


class RigFileWarning(UserWarning):
    """Something in a rig file looks wrong but could be handled (printed by the CLI)."""


def warn_rig(msg: str, source=None):
    warnings.warn(f"{source}: {msg}" if source else msg, RigFileWarning, stacklevel=3)


def reraise(e: StereolocError, source, fieldmap: dict[str, str] | None = None):
    if fieldmap and e.field in fieldmap:
        e.field = fieldmap[e.field]
    return e.with_source(source)


def rotation_from_file(R, *, field: str, source, strict: bool = False) -> np.ndarray:
    """A proper rotation from a file; re-orthonormalise small errors unless ``strict``."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValidationError(f"expected a (3, 3) rotation, got shape {R.shape}", source=source, field=field)
    if not np.all(np.isfinite(R)):
        raise ValidationError("has non-finite entries", source=source, field=field)
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if np.linalg.det(R) < 0:
        raise ValidationError("rotation has det -1 (a reflection)", source=source, field=field)
    if err <= ORTHONORMAL_TOL:
        return R
    if strict or err > REORTHONORMALISE_TOL:
        raise ValidationError(f"rotation is not orthonormal (max |R^T R - I| = {err:.2e} > "
                              f"{(ORTHONORMAL_TOL if strict else REORTHONORMALISE_TOL):.0e})",
                              source=source, field=field)
    warn_rig(f"{field}: rotation stored with few digits (max |R^T R - I| = {err:.1e}); "
          "re-orthonormalised to the nearest rotation", source)
    return orthonormalize(R)


def opencv_model_for(n: int, *, source, field) -> str:
    for name, sizes in DISTORTION_MODELS.items():
        if name != "equidistant" and n in sizes:
            return name
    raise ValidationError(f"{n} distortion coefficients fit no OpenCV model (4, 5, 8, 12 or 14)",
                          source=source, field=field)


def check_baseline(rig: StereoRig, source, hint: str):
    lo, hi = BASELINE_PLAUSIBLE_M
    b = rig.baseline_m
    if not lo <= b <= hi:
        warn_rig(f"baseline {b:.4g} m is outside {lo * 100:g} cm - {hi:g} m; {hint}", source)


def num_array(value, shape, *, field, source) -> np.ndarray:
    def conv(v):
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, bool) or v is None:
            raise ValueError
        return float(v)         # also accepts numeric strings such as "1e-5" (YAML 1.1 quirk)

    try:
        a = np.array(conv(value), dtype=float)
    except (TypeError, ValueError):
        raise ValidationError("not a numeric matrix", source=source, field=field) from None
    if shape is not None and a.shape != shape:
        raise ValidationError(f"expected shape {shape}, got {a.shape}", source=source, field=field)
    if not np.all(np.isfinite(a)):
        raise ValidationError("has non-finite entries", source=source, field=field)
    return a


def check_keys(d, allowed, *, where: str, source):
    if not isinstance(d, dict):
        raise ValidationError("must be a mapping", source=source, field=where or None)
    unknown = sorted(set(d) - allowed, key=str)
    if unknown:
        raise ValidationError(f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})",
                              source=source, field=f"{where}.{unknown[0]}" if where else str(unknown[0]))


def image_size_field(v, *, field, source) -> ImageSize | None:
    if v is None:
        return None
    try:
        w, h = v
        return ImageSize(w, h)
    except ValidationError as e:
        raise ValidationError(e.message, source=source, field=field) from None
    except (TypeError, ValueError):
        raise ValidationError(f"expected [width, height], got {v!r}", source=source, field=field) from None


def yaml_load(p: Path):
    import yaml

    if not p.is_file():
        raise FileFormatError("no such file" if not p.exists() else "not a file", source=p)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError("not a text file", source=p) from None
    if text.lstrip().startswith("%YAML:1.0") or "!!opencv-matrix" in text:
        raise FileFormatError("this is an OpenCV FileStorage file, not a stereoloc rig", source=p)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).split("\n")[0]
        raise FileFormatError(f"malformed YAML ({problem})", source=p,
                              field=f"line {mark.line + 1}" if mark is not None else None) from None


def stereo_rectify_matrices(rig: StereoRig, alpha: float = 0.0):
    import cv2

    if rig.image_size is None:
        raise ValidationError("the rig has no image size; it is needed for the rectification matrices",
                              field="image_size")
    R, T = rig.opencv_R_T()
    size = rig.image_size.as_tuple()
    if rig.left.is_fisheye:
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(rig.left.K, rig.left.dist, rig.right.K, rig.right.dist,
                                                      size, R, T, cv2.CALIB_ZERO_DISPARITY, size, 0.0, 1.0)
    else:
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(rig.left.K, rig.left.dist, rig.right.K, rig.right.dist,
                                                    size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
    return R1, R2, P1, P2, Q
