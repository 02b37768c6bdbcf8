"""ROS ``camera_info`` YAML pairs: ``left.yaml`` + ``right.yaml`` (read/write).

R and T are not stored as such: they come back from the rectification and projection matrices.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, ValidationError
from ...frames import orthonormalize
from ...rig import CameraModel, ImageSize, StereoRig
from ..atomic import write_text_atomic
from .common import num_array, reraise, rotation_from_file, stereo_rectify_matrices, yaml_load

__all__ = ["read_ros_rig", "write_ros_rig"]

_ROS_MATS = {"camera_matrix": (3, 3), "rectification_matrix": (3, 3), "projection_matrix": (3, 4)}


def _ros_matrix(d, key, shape, p):
    node = d.get(key)
    if node is None:
        raise FileFormatError("missing", source=p, field=key)
    if isinstance(node, dict):
        data = node.get("data")
        if data is None:
            raise FileFormatError("missing data", source=p, field=f"{key}.data")
    else:
        data = node
    a = num_array(data, None, field=f"{key}.data", source=p).reshape(-1)
    if shape is not None:
        if a.size != int(np.prod(shape)):
            raise ValidationError(f"expected {int(np.prod(shape))} values ({shape[0]}x{shape[1]}), got {a.size}",
                                  source=p, field=key)
        a = a.reshape(shape)
    return a


def _read_ros_camera(p: Path, name: str):
    d = yaml_load(p)
    if not isinstance(d, dict) or "camera_matrix" not in d:
        raise FileFormatError("not a ROS camera_info YAML (no camera_matrix)", source=p, field="camera_matrix")
    try:
        size = ImageSize(d["image_width"], d["image_height"]) if "image_width" in d else None
    except (ValidationError, KeyError, TypeError, ValueError):
        raise ValidationError(f"bad image size {d.get('image_width')!r} x {d.get('image_height')!r}",
                              source=p, field="image_width") from None
    K = _ros_matrix(d, "camera_matrix", (3, 3), p)
    D = _ros_matrix(d, "distortion_coefficients", None, p) if "distortion_coefficients" in d else np.zeros(5)
    model = str(d.get("distortion_model", "plumb_bob"))
    if model == "fisheye":
        model = "equidistant"
    try:
        cam = CameraModel(K, D, size, model, name=name)
    except ValidationError as e:
        raise reraise(e, p, {f"{name}.K": "camera_matrix", f"{name}.dist": "distortion_coefficients",
                              f"{name}.distortion_model": "distortion_model"}) from None
    Rr = rotation_from_file(_ros_matrix(d, "rectification_matrix", (3, 3), p), field="rectification_matrix", source=p)
    P = _ros_matrix(d, "projection_matrix", (3, 4), p)
    return cam, Rr, P


def read_ros_rig(left: str | os.PathLike, right: str | os.PathLike) -> StereoRig:
    """Import a ROS camera_info pair; ``R, T`` are recovered from the rectification and projection
    matrices: ``p_rect = R_i p_i`` and ``P_i = K'_i [I | t_i]``, so ``R = R2^T R1`` and
    ``T = R2^T (t2 - t1)``. ROS files store few digits: R is re-orthonormalised (with a warning
    when that changes it by more than 1e-5)."""
    pl, pr = Path(left), Path(right)
    cl, R1, P1 = _read_ros_camera(pl, "left")
    cr, R2, P2 = _read_ros_camera(pr, "right")
    ts = []
    for P, p in ((P1, pl), (P2, pr)):
        A = P[:, :3]
        if abs(np.linalg.det(A)) < 1e-12:
            raise ValidationError("projection_matrix has a singular left 3x3 block", source=p, field="projection_matrix")
        ts.append(np.linalg.solve(A, P[:, 3]))
    t_rect = ts[1] - ts[0]
    if np.linalg.norm(t_rect) <= 0:
        raise ValidationError("the right camera's projection_matrix has Tx = 0: this is a mono "
                              "calibration, not one camera of a stereo pair", source=pr, field="projection_matrix")
    R = orthonormalize(R2.T @ R1)
    T = R2.T @ t_rect
    try:
        return StereoRig.from_opencv(cl, cr, R, T)
    except ValidationError as e:
        raise reraise(e, pr, {"image_size": "image_width"}) from None


def _ros_yaml(cam: CameraModel, name: str, Rr, P) -> str:
    import yaml

    def m(a):
        a = np.asarray(a, float)
        return {"rows": int(a.shape[0]), "cols": int(a.shape[1]), "data": [float(x) for x in a.reshape(-1)]}

    d = {"image_width": cam.image_size.width, "image_height": cam.image_size.height,
         "camera_name": name, "camera_matrix": m(cam.K),
         "distortion_model": "equidistant" if cam.is_fisheye else cam.distortion_model,
         "distortion_coefficients": m(cam.dist.reshape(1, -1)),
         "rectification_matrix": m(Rr), "projection_matrix": m(P)}
    return yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=200)


def write_ros_rig(rig: StereoRig, outdir: str | os.PathLike, *, alpha: float = 0.0) -> tuple[Path, Path]:
    """Write ``left.yaml`` and ``right.yaml`` (ROS camera_info; rectification from
    ``cv2.stereoRectify`` with ``CALIB_ZERO_DISPARITY``), full float precision."""
    R1, R2, P1, P2, _ = stereo_rectify_matrices(rig, alpha)
    out = Path(outdir)
    pl = write_text_atomic(out / "left.yaml", _ros_yaml(rig.left, "left", R1, P1))
    pr = write_text_atomic(out / "right.yaml", _ros_yaml(rig.right, "right", R2, P2))
    return pl, pr
