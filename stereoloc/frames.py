"""Rigid transforms and the frames of docs/conventions.md.

A transform is a 4x4 float64 homogeneous matrix ``T_dst_src`` that maps points from
frame ``src`` to frame ``dst``: ``p_dst = T_dst_src @ p_src``; ``T_ac = T_ab @ T_bc``.
"""
from __future__ import annotations

import numpy as np

from .errors import ValidationError

__all__ = [
    "ORTHONORMAL_TOL",
    "T_from_Rt",
    "Rt_from_T",
    "invert_T",
    "transform_points",
    "rotation_angle_deg",
    "check_rotation",
    "orthonormalize",
    "rot_x",
    "rot_y",
    "rot_z",
    "R_G_cam_from_mount",
    "T_G_cam_from_mount",
    "mount_from_R_G_cam",
    # deprecated aliases (0.2.0), removed in 0.3.0
    "T_alley_ground",
    "T2_alley_ground",
    "R_ground_cam_from_mount",
    "T_ground_cam_from_mount",
    "mount_from_R_ground_cam",
    "T_alley_G",
    "T2_alley_G",
    "contact_from_axis",
    "axis_from_contact",
]

#: Largest accepted ``max|R^T R - I|`` for a rotation matrix. Files store rotations to
#: about 6 significant digits (ROS, MATLAB tables), which gives errors near 1e-6; a real
#: scale or shear error is orders of magnitude larger.
ORTHONORMAL_TOL = 1e-5


def T_from_Rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build ``T`` (4, 4) from a rotation ``R`` (3, 3) and translation ``t`` (3,) or (3, 1)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float).reshape(3, 3)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def Rt_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split ``T`` (4, 4) into ``R`` (3, 3) and ``t`` (3,)."""
    T = np.asarray(T, dtype=float)
    return T[:3, :3].copy(), T[:3, 3].copy()


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: ``T_ba`` from ``T_ab``."""
    R, t = Rt_from_T(T)
    return T_from_Rt(R.T, -R.T @ t)


def transform_points(T_dst_src: np.ndarray, p_src: np.ndarray) -> np.ndarray:
    """Map points ``p_src`` (..., 3) from ``src`` to ``dst``."""
    p = np.asarray(p_src, dtype=float)
    return p @ T_dst_src[:3, :3].T + T_dst_src[:3, 3]


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of the rotation ``R`` about its axis, degrees in [0, 180]."""
    c = (np.trace(np.asarray(R, dtype=float)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def check_rotation(R: np.ndarray, *, field: str = "R", tol: float = ORTHONORMAL_TOL) -> np.ndarray:
    """Validate ``R`` as a proper rotation (3, 3), orthonormal within ``tol``, det +1."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValidationError(f"expected a (3, 3) rotation, got shape {R.shape}", field=field)
    if not np.all(np.isfinite(R)):
        raise ValidationError("rotation has non-finite entries", field=field)
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > tol:
        raise ValidationError(
            f"rotation is not orthonormal (max |R^T R - I| = {err:.2e} > {tol:.0e})", field=field)
    if np.linalg.det(R) < 0:
        raise ValidationError("rotation has det -1 (a reflection)", field=field)
    return R


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation to ``R`` (3, 3) in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rot_x(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rot_z(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def R_G_cam_from_mount(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Rotation from the left camera frame to the ground frame G.

    ``R_G_cam = rot_x(-pitch) @ rot_z(roll)``: the camera is pitched about G's x axis
    (pitch > 0 looks down), then rolled about its own optical axis (roll > 0 puts the
    right side down, clockwise seen from behind). The optical axis then projects onto
    G's z axis, which is what makes G's z the heading.
    """
    return rot_x(-pitch_deg) @ rot_z(roll_deg)


def T_G_cam_from_mount(height_m: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``T_G_cam`` (4, 4): left camera frame -> ground frame G.

    G's origin is on the ground below the left optical centre, so the optical centre is
    at ``(0, -height_m, 0)`` in G (y points down).
    """
    return T_from_Rt(R_G_cam_from_mount(pitch_deg, roll_deg), [0.0, -height_m, 0.0])


def mount_from_R_G_cam(R_G_cam: np.ndarray) -> tuple[float, float]:
    """Recover ``(pitch_deg, roll_deg)`` from ``R_G_cam`` (3, 3) built as in
    :func:`R_G_cam_from_mount` (the inverse of that parametrisation)."""
    R = np.asarray(R_G_cam, dtype=float)
    # R = rot_x(-p) @ rot_z(r): third column = (0, sin p, cos p); first row = (cos r, -sin r, 0)
    pitch = np.degrees(np.arctan2(R[1, 2], R[2, 2]))
    roll = np.degrees(np.arctan2(-R[0, 1], R[0, 0]))
    return float(pitch), float(roll)


# Deprecated since 0.2.0 (the ground frame is ``G`` everywhere, docs/conventions.md); removed in
# 0.3.0. Plain aliases, no warning: they are the same functions under their old names.
R_ground_cam_from_mount = R_G_cam_from_mount
T_ground_cam_from_mount = T_G_cam_from_mount
mount_from_R_ground_cam = mount_from_R_G_cam


def T_alley_G(yaw_deg: float, offset_m: float, forward_m: float = 0.0) -> np.ndarray:
    """``T_alley_G`` (4, 4): ground frame G -> alley frame.

    The alley frame has its origin on the ground on the alley's centre line, x right, y down, z along the
    rows. G is turned by ``yaw_deg`` (> 0 right of the rows, about the down axis) and sits
    ``offset_m`` right of the centre line, ``forward_m`` along it.
    """
    return T_from_Rt(rot_y(yaw_deg), [offset_m, 0.0, forward_m])


def contact_from_axis(axis_xz_m: np.ndarray, radius_m: np.ndarray | float) -> np.ndarray:
    """Front ground-contact point (..., 2) of trunks with axes ``axis_xz_m`` (..., 2) in G.

    The point on the trunk's surface on the line from G's origin (the left camera's foot
    point) to the axis: the axis pulled towards the origin by the radius.
    """
    a = np.asarray(axis_xz_m, dtype=float)
    r = np.asarray(radius_m, dtype=float)[..., None]
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return a * (1.0 - r / n)


def axis_from_contact(contact_xz_m: np.ndarray, radius_m: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`contact_from_axis`: push the contact point back by the radius."""
    c = np.asarray(contact_xz_m, dtype=float)
    r = np.asarray(radius_m, dtype=float)[..., None]
    n = np.linalg.norm(c, axis=-1, keepdims=True)
    return c * (1.0 + r / n)


def T2_alley_G(yaw_deg: float, offset_m: float, forward_m: float = 0.0) -> np.ndarray:
    """The (x, z) part of :func:`T_alley_G` as a 3x3 2D transform ``T2_alley_G``:
    ``[x_alley, z_alley, 1] = T2_alley_G @ [x_G, z_G, 1]``."""
    T_alley_G_3d = T_alley_G(yaw_deg, offset_m, forward_m)
    T2 = np.eye(3)
    T2[np.ix_([0, 1], [0, 1])] = T_alley_G_3d[np.ix_([0, 2], [0, 2])]
    T2[[0, 1], 2] = T_alley_G_3d[[0, 2], 3]
    return T2


# Deprecated since 0.2.0 (the ground frame is ``G`` in names); removed in 0.3.0.
T_alley_ground = T_alley_G
T2_alley_ground = T2_alley_G
