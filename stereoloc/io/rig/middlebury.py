"""Middlebury ``calib.txt``: an already-rectified pair (read only)."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ...errors import FileFormatError, ValidationError
from ...frames import T_from_Rt
from ...rig import CameraModel, ImageSize, StereoRig
from .common import reraise, warn_rig

__all__ = ["rig_from_middlebury_calib"]

_MB_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def rig_from_middlebury_calib(path: str | os.PathLike) -> StereoRig:
    """Import a Middlebury ``calib.txt`` (cam0, cam1 in pixels, baseline in mm, width, height;
    doffs = cx1 - cx0 is checked against the matrices). Tolerates the real files' irregular
    spacing (``" doffs= 32.778"``, ``isint=0``, ``[ a 0 b ; 0 a c ; 0 0 1 ]``)."""
    p = Path(path)
    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise FileFormatError("not a text file", source=p) from None
    vals: dict[str, str] = {}
    for m in re.finditer(r"(\w+)\s*=\s*(\[[^\]]*\]|[^\s\[]+)", text):
        vals[m.group(1).strip()] = m.group(2).strip()
    for k in ("cam0", "cam1", "baseline"):
        if k not in vals:
            raise FileFormatError("missing (not a Middlebury calib.txt?)", source=p, field=k)

    def matrix(k):
        body = vals[k]
        if not (body.startswith("[") and body.endswith("]")):
            raise FileFormatError(f"expected [ a 0 b ; 0 a c ; 0 0 1 ], got {body[:40]!r}", source=p, field=k)
        rows = [r.split() for r in body[1:-1].split(";")]
        try:
            a = np.array([[float(x) for x in r] for r in rows], dtype=float)
        except ValueError:
            raise FileFormatError(f"not numeric: {body[:60]!r}", source=p, field=k) from None
        if a.shape != (3, 3):
            raise ValidationError(f"expected a 3x3 matrix, got {a.shape}", source=p, field=k)
        return a

    def number(k):
        if k not in vals:
            return None
        if not re.fullmatch(_MB_NUM, vals[k]):
            raise FileFormatError(f"expected a number, got {vals[k]!r}", source=p, field=k)
        return float(vals[k])

    K0, K1 = matrix("cam0"), matrix("cam1")
    baseline_m = number("baseline") / 1000.0
    w, h = number("width"), number("height")
    size = ImageSize(int(w), int(h)) if w and h else None
    doffs = number("doffs")
    if doffs is not None and abs((K1[0, 2] - K0[0, 2]) - doffs) > 0.01:
        warn_rig(f"doffs = {doffs} but cx1 - cx0 = {K1[0, 2] - K0[0, 2]:.3f}; using the matrices", p)
    try:
        left = CameraModel(K0, np.zeros(5), size, name="left")
        right = CameraModel(K1, np.zeros(5), size, name="right")
        return StereoRig(left, right, T_from_Rt(np.eye(3), [-baseline_m, 0.0, 0.0]))
    except ValidationError as e:
        raise reraise(e, p, {"left.K": "cam0", "right.K": "cam1", "T_right_left.t": "baseline"}) from None
