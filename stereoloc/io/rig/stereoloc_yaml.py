"""The stereoloc rig file: ``rig.yaml`` with ``schema_version: 1`` (read and write).

Matrices are lists of rows, floats at ``repr`` precision (a written rig loads back equal);
unknown keys are rejected and every fault names the key (``left.K_px``, ``mount.height_m``).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import FileFormatError, ValidationError
from ...frames import T_from_Rt
from ...rig import CalibrationQuality, CameraModel, Mount, RejectedView, StereoRig
from ..atomic import write_text_atomic
from .common import check_keys, image_size_field, num_array, reraise, rotation_from_file, yaml_load

__all__ = ["RIG_SCHEMA_VERSION", "rig_to_dict", "rig_from_dict", "read_stereoloc_rig", "save_rig"]

RIG_SCHEMA_VERSION = 1

_TOP_KEYS = {"schema_version", "image_size_px", "left", "right", "R_right_left", "t_right_left_m",
             "mount", "quality", "note"}
_CAM_KEYS = {"K_px", "distortion_model", "dist"}
_MOUNT_KEYS = {"height_m", "pitch_deg", "roll_deg"}
_QUALITY_KEYS = {f for f in CalibrationQuality.__dataclass_fields__}


def rig_to_dict(rig: StereoRig) -> dict[str, Any]:
    """The stereoloc YAML schema (``schema_version: 1``) of ``rig`` as plain Python values."""
    size = rig.image_size
    d: dict[str, Any] = {"schema_version": RIG_SCHEMA_VERSION,
                         "image_size_px": None if size is None else [size.width, size.height]}
    for name in ("left", "right"):
        c = getattr(rig, name)
        d[name] = {"K_px": c.K.tolist(), "distortion_model": c.distortion_model, "dist": c.dist.tolist()}
    R, t = rig.opencv_R_T()
    d["R_right_left"] = R.tolist()
    d["t_right_left_m"] = t.reshape(3).tolist()
    if rig.mount is not None:
        d["mount"] = {"height_m": rig.mount.height_m, "pitch_deg": rig.mount.pitch_deg,
                      "roll_deg": rig.mount.roll_deg}
    if rig.quality is not None:
        q = rig.quality
        qd = {}
        for f in CalibrationQuality.__dataclass_fields__:
            v = getattr(q, f)
            if f == "views_rejected":
                v = [{"left": r.left, "right": r.right, "reason": r.reason} for r in v]
            elif f == "reasons":
                v = list(v)
            elif f == "param_std":
                v = {str(k): float(x) for k, x in v.items()}
            elif isinstance(v, (np.floating, np.integer)):
                v = v.item()
            qd[f] = v
        d["quality"] = qd
    return d


def rig_from_dict(d: dict[str, Any], *, source=None) -> StereoRig:
    """Build a rig from the stereoloc YAML schema; unknown keys and bad values name the field."""
    check_keys(d, _TOP_KEYS, where="", source=source)
    if "schema_version" not in d:
        raise ValidationError("missing (expected schema_version: 1)", source=source, field="schema_version")
    if d["schema_version"] != RIG_SCHEMA_VERSION:
        raise ValidationError(f"unsupported schema_version {d['schema_version']!r} (this stereoloc reads 1)",
                              source=source, field="schema_version")
    for k in ("left", "right", "R_right_left", "t_right_left_m"):
        if k not in d:
            raise ValidationError("missing required key", source=source, field=k)
    size = image_size_field(d.get("image_size_px"), field="image_size_px", source=source)
    cams = {}
    for name in ("left", "right"):
        c = d[name]
        check_keys(c, _CAM_KEYS, where=name, source=source)
        for k in ("K_px", "dist"):
            if k not in c:
                raise ValidationError("missing required key", source=source, field=f"{name}.{k}")
        K = num_array(c["K_px"], (3, 3), field=f"{name}.K_px", source=source)
        dist = num_array(c["dist"], None, field=f"{name}.dist", source=source)
        if dist.ndim != 1:
            raise ValidationError(f"expected a list of coefficients, got shape {dist.shape}", source=source,
                                  field=f"{name}.dist")
        try:
            cams[name] = CameraModel(K, dist, size, str(c.get("distortion_model", "plumb_bob")), name=name)
        except ValidationError as e:
            raise reraise(e, source, {f"{name}.K": f"{name}.K_px"}) from None
    R = rotation_from_file(num_array(d["R_right_left"], (3, 3), field="R_right_left", source=source),
                  field="R_right_left", source=source, strict=True)
    t = num_array(d["t_right_left_m"], (3,), field="t_right_left_m", source=source)
    mount = None
    if d.get("mount") is not None:
        m = d["mount"]
        check_keys(m, _MOUNT_KEYS, where="mount", source=source)
        if "height_m" not in m:
            raise ValidationError("missing required key", source=source, field="mount.height_m")
        try:
            mount = Mount(**m)
        except ValidationError as e:
            raise e.with_source(source) from None
    quality = None
    if d.get("quality") is not None:
        q = d["quality"]
        check_keys(q, _QUALITY_KEYS, where="quality", source=source)
        q = dict(q)
        try:
            rej = q.get("views_rejected") or []
            q["views_rejected"] = tuple(RejectedView(**r) for r in rej)
            q["reasons"] = tuple(q.get("reasons") or ())
            q["param_std"] = {str(k): float(v) for k, v in (q.get("param_std") or {}).items()}
        except (TypeError, ValueError, AttributeError):
            raise ValidationError("views_rejected needs left, right, reason; param_std numbers",
                                  source=source, field="quality") from None
        try:
            quality = CalibrationQuality(**q)
        except ValidationError as e:
            raise e.with_source(source) from None
    try:
        return StereoRig(cams["left"], cams["right"], T_from_Rt(R, t), mount=mount, quality=quality)
    except ValidationError as e:
        raise reraise(e, source, {"T_right_left.R": "R_right_left", "T_right_left.t": "t_right_left_m",
                                   "image_size": "image_size_px"}) from None


def read_stereoloc_rig(p: Path) -> StereoRig:
    d = yaml_load(p)
    if not isinstance(d, dict):
        raise FileFormatError("not a stereoloc rig (expected a mapping with schema_version: 1)", source=p)
    return rig_from_dict(d, source=str(p))


def save_rig(rig: StereoRig, path: str | os.PathLike, *, note: str | None = None) -> Path:
    """Write ``rig`` as stereoloc YAML (``schema_version: 1``), atomically.

    Floats are written with ``repr`` precision, so :func:`load_rig` returns an equal rig.
    Matrices are lists of rows.
    """
    import yaml

    d = rig_to_dict(rig)
    if note:
        d["note"] = str(note)
    body = yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=120)
    head = (f"# stereoloc stereo rig: baseline {rig.baseline_m * 1000:.2f} mm, "
            f"{rig.rotation_angle_deg:.3f} deg between the cameras\n"
            "# frames and units: docs/conventions.md (T_right_left maps left-camera points to the right "
            "camera, metres;\n# K in OpenCV pixel-centre coordinates; dist in OpenCV order)\n")
    return write_text_atomic(path, head + body)
