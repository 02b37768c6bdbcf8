"""Kalibr ``camchain.yaml``: pinhole cameras with radtan or equidistant distortion (read/write)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ...errors import FileFormatError, ValidationError
from ...frames import T_from_Rt
from ...rig import CameraModel, StereoRig
from ..atomic import write_text_atomic
from .common import image_size_field, num_array, reraise, rotation_from_file, yaml_load

__all__ = ["read_kalibr_rig", "write_kalibr_rig"]


def read_kalibr_rig(path: str | os.PathLike, *, cams: tuple[str, str] = ("cam0", "cam1")) -> StereoRig:
    """Import a Kalibr ``camchain.yaml`` (pinhole with radtan or equidistant distortion);
    ``cam1.T_cn_cnm1`` maps cam0 points to cam1, i.e. ``T_right_left``."""
    p = Path(path)
    d = yaml_load(p)
    if not isinstance(d, dict) or cams[0] not in d or cams[1] not in d:
        raise FileFormatError(f"not a Kalibr camchain (needs {cams[0]} and {cams[1]})", source=p, field=cams[1])
    out = []
    for key, name in zip(cams, ("left", "right")):
        c = d[key]
        if not isinstance(c, dict):
            raise FileFormatError("must be a mapping", source=p, field=key)
        model = c.get("camera_model", "pinhole")
        if model != "pinhole":
            raise FileFormatError(f"camera_model {model!r} is not supported (pinhole only)", source=p,
                                  field=f"{key}.camera_model")
        for k in ("intrinsics", "distortion_coeffs"):
            if k not in c:
                raise FileFormatError("missing", source=p, field=f"{key}.{k}")
        fu, fv, pu, pv = num_array(c["intrinsics"], (4,), field=f"{key}.intrinsics", source=p)
        D = num_array(c["distortion_coeffs"], None, field=f"{key}.distortion_coeffs", source=p).reshape(-1)
        dm = c.get("distortion_model", "radtan")
        if dm == "radtan":
            model_name = "plumb_bob"
        elif dm == "equidistant":
            model_name = "equidistant"
        else:
            raise FileFormatError(f"distortion_model {dm!r} is not supported (radtan or equidistant)",
                                  source=p, field=f"{key}.distortion_model")
        size = None
        if c.get("resolution") is not None:
            size = image_size_field(c["resolution"], field=f"{key}.resolution", source=p)
        try:
            out.append(CameraModel([[fu, 0, pu], [0, fv, pv], [0, 0, 1]], D, size, model_name, name=name))
        except ValidationError as e:
            raise reraise(e, p, {f"{name}.K": f"{key}.intrinsics", f"{name}.dist": f"{key}.distortion_coeffs"}) from None
    if "T_cn_cnm1" not in d[cams[1]]:
        raise FileFormatError("missing", source=p, field=f"{cams[1]}.T_cn_cnm1")
    # Kalibr's T_cn_cnm1 maps cam0 (left) points into cam1 (right): our T_right_left
    T_right_left = num_array(d[cams[1]]["T_cn_cnm1"], (4, 4), field=f"{cams[1]}.T_cn_cnm1", source=p)
    R_right_left = rotation_from_file(T_right_left[:3, :3], field=f"{cams[1]}.T_cn_cnm1", source=p)
    try:
        return StereoRig(out[0], out[1], T_from_Rt(R_right_left, T_right_left[:3, 3]))
    except ValidationError as e:
        raise reraise(e, p, {"T_right_left.t": f"{cams[1]}.T_cn_cnm1", "image_size": f"{cams[1]}.resolution"}) from None


def write_kalibr_rig(rig: StereoRig, path: str | os.PathLike) -> Path:
    """Write a Kalibr ``camchain.yaml`` (pinhole-radtan, or pinhole-equidistant for fisheye)."""
    import yaml

    d = {}
    for key, cam in (("cam0", rig.left), ("cam1", rig.right)):
        if cam.K[0, 1] != 0:
            raise ValidationError("Kalibr's pinhole model has no skew", field=f"{cam.name}.K")
        if cam.is_fisheye:
            dm, D = "equidistant", cam.dist
        else:
            if cam.distortion_model != "plumb_bob" or (cam.dist.size == 5 and cam.dist[4] != 0):
                raise ValidationError("Kalibr's radtan model holds k1 k2 p1 p2 only; this camera has "
                                      f"{cam.dist.size} coefficients with k3 or more non-zero",
                                      field=f"{cam.name}.dist")
            dm, D = "radtan", cam.dist[:4]
        c: dict[str, Any] = {}
        if key == "cam1":
            c["T_cn_cnm1"] = rig.T_right_left.tolist()
        c.update({"camera_model": "pinhole", "intrinsics": [cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px],
                  "distortion_model": dm, "distortion_coeffs": [float(x) for x in D],
                  "cam_overlaps": [1 if key == "cam0" else 0],
                  "rostopic": f"/{key}/image_raw"})
        if cam.image_size is not None:
            c["resolution"] = [cam.image_size.width, cam.image_size.height]
        d[key] = c
    return write_text_atomic(path, yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=200))
