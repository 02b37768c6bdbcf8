"""OpenCV FileStorage, as the ``stereo_calib`` sample writes it: ``intrinsics.yml`` (M1 D1 M2 D2)
and ``extrinsics.yml`` (R T; R1 R2 P1 P2 Q on export), as .yml, .yaml, .xml or .json (read/write).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, ValidationError
from ...rig import CameraModel, ImageSize, StereoRig
from .common import (TRANSLATION_UNITS, check_baseline, opencv_model_for, reraise, rotation_from_file,
                     stereo_rectify_matrices)

__all__ = ["CV_SUFFIXES", "read_opencv_rig", "write_opencv_rig"]

CV_SUFFIXES = (".yml", ".yaml", ".xml", ".json")


def _fs_open(p: Path):
    import cv2

    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except Exception as e:      # cv2.error, or SystemError from the Python binding on a parse error
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else "unreadable"
        raise FileFormatError(f"not a readable OpenCV FileStorage file ({msg[:120]})", source=p) from None
    if not fs.isOpened():
        raise FileFormatError("not a readable OpenCV FileStorage file", source=p)
    return fs


def _fs_mat(fs, key: str, p: Path, *, required=True):
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        if required:
            raise FileFormatError(f"missing matrix {key}", source=p, field=key)
        return None
    import cv2

    try:
        m = node.mat()
    except cv2.error:
        m = None
    if m is None:
        raise FileFormatError("not an OpenCV matrix (!!opencv-matrix)", source=p, field=key)
    return np.asarray(m, dtype=float)


def _fs_int(fs, key):
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        return None
    v = node.real()
    return int(v) if v and float(v).is_integer() else None


def read_opencv_rig(intrinsics: str | os.PathLike, extrinsics: str | os.PathLike, *, image_size=None,
                    translation_unit: str = "m") -> StereoRig:
    """Import OpenCV's stereo_calib output: ``intrinsics`` (M1 D1 M2 D2) and ``extrinsics`` (R T).

    These files carry no image size (unless written by stereoloc, which adds ``image_width`` /
    ``image_height``): pass ``image_size``, or the rig takes it from the first pair it is used on.
    OpenCV's T is in the unit of the board's square size: ``translation_unit`` is ``m`` (the
    default) or ``mm``; a baseline outside 2 cm - 1 m gives a :class:`RigFileWarning`.
    """
    pi, pe = Path(intrinsics), Path(extrinsics)
    if translation_unit not in TRANSLATION_UNITS:
        raise ValidationError(f"must be m or mm, got {translation_unit!r}", field="translation_unit")
    fi = _fs_open(pi)
    fe = _fs_open(pe)
    if image_size is None:
        w, h = _fs_int(fi, "image_width"), _fs_int(fi, "image_height")
        image_size = ImageSize(w, h) if w and h else None
    elif not isinstance(image_size, ImageSize):
        image_size = ImageSize(*image_size)
    cams = []
    for i, name in ((1, "left"), (2, "right")):
        M = _fs_mat(fi, f"M{i}", pi)
        D = _fs_mat(fi, f"D{i}", pi)
        if M.shape != (3, 3):
            raise ValidationError(f"expected shape (3, 3), got {M.shape}", source=pi, field=f"M{i}")
        if min(D.shape) != 1 and D.size:
            raise ValidationError(f"expected a 1xN or Nx1 vector, got {D.shape}", source=pi, field=f"D{i}")
        D = D.reshape(-1)
        model = opencv_model_for(D.size, source=pi, field=f"D{i}")
        try:
            cams.append(CameraModel(M, D, image_size, model, name=name))
        except ValidationError as e:
            raise reraise(e, pi, {f"{name}.K": f"M{i}", f"{name}.dist": f"D{i}"}) from None
    R = _fs_mat(fe, "R", pe)
    T = _fs_mat(fe, "T", pe)
    if R.shape == (3, 1) or R.shape == (1, 3):       # a Rodrigues vector, as some tools store it
        import cv2

        R = cv2.Rodrigues(R.reshape(3))[0]
    R = rotation_from_file(R, field="R", source=pe)
    if T.size != 3:
        raise ValidationError(f"expected 3 values, got shape {T.shape}", source=pe, field="T")
    T = T.reshape(3) * TRANSLATION_UNITS[translation_unit]
    try:
        rig = StereoRig.from_opencv(cams[0], cams[1], R, T)
    except ValidationError as e:
        raise reraise(e, pe, {"T_right_left.t": "T", "T_right_left.R": "R"}) from None
    check_baseline(rig, pe, "OpenCV's T is in the board's square units: check --translation-unit "
                             "(m or mm) and the square size used in calibration")
    return rig


def write_opencv_rig(rig: StereoRig, outdir: str | os.PathLike, *, ext: str = ".yml") -> tuple[Path, Path]:
    """Write ``intrinsics<ext>`` (M1 D1 M2 D2, plus image_width/height) and ``extrinsics<ext>``
    (R T R1 R2 P1 P2 Q; T in metres) the way OpenCV's stereo_calib sample does."""
    import cv2

    from ..atomic import atomic_path

    if ext not in CV_SUFFIXES:
        raise ValidationError(f"must be one of {', '.join(CV_SUFFIXES)}", field="ext")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    pi, pe = out / f"intrinsics{ext}", out / f"extrinsics{ext}"
    with atomic_path(pi) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("M1", rig.left.K)
        fs.write("D1", rig.left.dist.reshape(1, -1))
        fs.write("M2", rig.right.K)
        fs.write("D2", rig.right.dist.reshape(1, -1))
        if rig.image_size is not None:
            fs.write("image_width", rig.image_size.width)
            fs.write("image_height", rig.image_size.height)
        fs.release()
    R, T = rig.opencv_R_T()
    rect = stereo_rectify_matrices(rig) if rig.image_size is not None else None
    with atomic_path(pe) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("R", R)
        fs.write("T", T)
        if rect is not None:
            for k, v in zip(("R1", "R2", "P1", "P2", "Q"), rect):
                fs.write(k, v)
        fs.release()
    return pi, pe
