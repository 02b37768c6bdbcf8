"""Which rig format a path holds, the one loader of any rig (:func:`load_rig`) and the one
exporter (:func:`export_rig`): the only place that knows every format module."""
from __future__ import annotations

import os
import re
from pathlib import Path

from ...errors import FileFormatError, ValidationError
from ...rig import ImageSize, StereoRig
from .kalibr import read_kalibr_rig, write_kalibr_rig
from .matlab import read_matlab_rig
from .middlebury import rig_from_middlebury_calib
from .opencv import CV_SUFFIXES, read_opencv_rig, write_opencv_rig
from .ros import read_ros_rig, write_ros_rig
from .stereoloc_yaml import read_stereoloc_rig, save_rig

__all__ = ["detect_rig_format", "load_rig", "export_rig", "EXPORT_FORMATS"]

#: What :func:`export_rig` writes.
EXPORT_FORMATS = ("opencv", "ros", "kalibr", "stereoloc")


def _find(folder: Path, stems: tuple[str, ...], suffixes=CV_SUFFIXES) -> Path | None:
    for s in stems:
        for suf in suffixes:
            c = folder / f"{s}{suf}"
            if c.is_file():
                return c
    return None


def _sniff_yaml(p: Path) -> str:
    try:
        head = p.read_text(encoding="utf-8", errors="replace")[:20000]
    except OSError:
        return "unknown"
    if head.lstrip().startswith("%YAML:1.0") or "!!opencv-matrix" in head:
        if re.search(r"^\s*M1\s*:", head, re.M):
            return "opencv-intrinsics"
        if re.search(r"^\s*R\s*:", head, re.M) and re.search(r"^\s*T\s*:", head, re.M):
            return "opencv-extrinsics"
        return "opencv"
    if re.search(r"^schema_version\s*:", head, re.M):
        return "stereoloc"
    if re.search(r"^cam0\s*:", head, re.M) and re.search(r"^cam1\s*:", head, re.M):
        return "kalibr"
    if re.search(r"^camera_matrix\s*:", head, re.M):
        return "ros-camera"
    return "unknown"


def _sniff_opencv_other(p: Path) -> str:
    """OpenCV FileStorage as XML or JSON: which of the two stereo_calib files it is."""
    try:
        head = p.read_text(encoding="utf-8", errors="replace")[:20000]
    except OSError:
        return "unknown"
    if re.search(r'<M1[\s>]|"M1"\s*:', head):
        return "opencv-intrinsics"
    if re.search(r'<R[\s>]|"R"\s*:', head) and re.search(r'<T[\s>]|"T"\s*:', head):
        return "opencv-extrinsics"
    return "unknown"


def detect_rig_format(path: str | os.PathLike) -> tuple[str, tuple[Path, ...]]:
    """Which rig format ``path`` holds, and its files: ``("stereoloc", (rig.yaml,))``,
    ``("opencv", (intrinsics, extrinsics))``, ``("ros", (left, right))``, ``("kalibr", (camchain,))``,
    ``("matlab", (file.mat,))`` or ``("middlebury", (calib.txt,))``. Raises when ambiguous."""
    p = Path(path)
    if not p.exists():
        raise FileFormatError("no such file or folder", source=p)
    if p.is_dir():
        found = []
        rigy = _find(p, ("rig",), (".yaml", ".yml"))
        if rigy is not None and _sniff_yaml(rigy) == "stereoloc":
            found.append(("stereoloc", (rigy,)))
        pi, pe = _find(p, ("intrinsics",)), _find(p, ("extrinsics",))
        if pi and pe:
            found.append(("opencv", (pi, pe)))
        pl, pr = _find(p, ("left",), (".yaml", ".yml")), _find(p, ("right",), (".yaml", ".yml"))
        if pl and pr:
            found.append(("ros", (pl, pr)))
        cc = sorted(p.glob("*camchain*.yaml"))
        if len(cc) == 1:
            found.append(("kalibr", (cc[0],)))
        if (p / "calib.txt").is_file():
            found.append(("middlebury", (p / "calib.txt",)))
        mats = sorted(p.glob("*.mat"))
        if len(mats) == 1:
            found.append(("matlab", (mats[0],)))
        if not found:
            raise FileFormatError("no rig found in this folder (expected rig.yaml, intrinsics+extrinsics, "
                                  "left.yaml+right.yaml, camchain.yaml, calib.txt or one .mat)", source=p)
        if len(found) > 1:
            raise FileFormatError("ambiguous: the folder holds " + " and ".join(f[0] for f in found)
                                  + " rigs; name the file(s)", source=p)
        return found[0]
    suf = p.suffix.lower()
    if suf == ".mat":
        return "matlab", (p,)
    if suf == ".txt":
        return "middlebury", (p,)
    if suf in (".yaml", ".yml", ".xml", ".json"):
        kind = _sniff_yaml(p) if suf in (".yaml", ".yml") else _sniff_opencv_other(p)
        if kind in ("stereoloc", "kalibr"):
            return kind, (p,)
        if kind == "opencv-intrinsics":
            pe = _find(p.parent, (p.stem.replace("intrinsics", "extrinsics"), "extrinsics"))
            if pe is None:
                raise FileFormatError("an OpenCV intrinsics file without extrinsics.yml next to it", source=p)
            return "opencv", (p, pe)
        if kind == "opencv-extrinsics":
            pi = _find(p.parent, (p.stem.replace("extrinsics", "intrinsics"), "intrinsics"))
            if pi is None:
                raise FileFormatError("an OpenCV extrinsics file without intrinsics.yml next to it", source=p)
            return "opencv", (pi, p)
        if kind == "ros-camera":
            raise FileFormatError("one camera of a ROS camera_info pair: give the folder holding left.yaml "
                                  "and right.yaml, or --ros LEFT RIGHT", source=p)
        if suf in (".yaml", ".yml"):
            return "stereoloc", (p,)       # let the strict reader say what is wrong
    raise FileFormatError("unknown rig file type (expected a stereoloc .yaml, an OpenCV .yml/.xml pair, "
                          "ROS left/right .yaml, a Kalibr camchain.yaml, a MATLAB .mat or a Middlebury calib.txt)",
                          source=p)


def load_rig(path: str | os.PathLike, *, image_size=None, translation_unit: str = "m") -> StereoRig:
    """Load a rig from a stereoloc YAML, or from any importable format when unambiguous.

    Parameters
    ----------
    path : path-like
        A stereoloc ``rig.yaml``; a folder holding ``intrinsics.yml`` + ``extrinsics.yml``,
        ``left.yaml`` + ``right.yaml``, a ``camchain.yaml``, a ``calib.txt`` or one ``.mat``;
        or one of those files.
    image_size : ImageSize or (W, H), optional
        Fills in a missing image size (OpenCV files carry none), or checks a present one.
    translation_unit : {"m", "mm"}
        Unit of OpenCV's T (the board's square unit at calibration).
    """
    fmt, files = detect_rig_format(path)
    if fmt == "stereoloc":
        rig = read_stereoloc_rig(files[0])
    elif fmt == "opencv":
        rig = read_opencv_rig(files[0], files[1], image_size=image_size, translation_unit=translation_unit)
    elif fmt == "ros":
        rig = read_ros_rig(*files)
    elif fmt == "kalibr":
        rig = read_kalibr_rig(files[0])
    elif fmt == "matlab":
        rig = read_matlab_rig(files[0])
    else:
        rig = rig_from_middlebury_calib(files[0])
    if image_size is not None:
        size = image_size if isinstance(image_size, ImageSize) else ImageSize(*image_size)
        if rig.image_size is None:
            rig = rig.with_image_size(size)
        elif rig.image_size != size:
            raise ValidationError(f"the rig is for {rig.image_size} images, not {size} (use 'stereoloc rig "
                                  "scale' for another resolution)", source=files[0], field="image_size")
    return rig


def export_rig(rig: StereoRig, to: str, outdir: str | os.PathLike) -> tuple[Path, ...]:
    """Write ``rig`` as ``opencv`` (intrinsics.yml, extrinsics.yml), ``ros`` (left.yaml,
    right.yaml), ``kalibr`` (camchain.yaml) or ``stereoloc`` (rig.yaml) into ``outdir``."""
    out = Path(outdir)
    if to == "opencv":
        return write_opencv_rig(rig, out)
    if to == "ros":
        return write_ros_rig(rig, out)
    if to == "kalibr":
        return (write_kalibr_rig(rig, out / "camchain.yaml"),)
    if to == "stereoloc":
        return (save_rig(rig, out / "rig.yaml"),)
    raise ValidationError(f"unknown format {to!r} ({', '.join(EXPORT_FORMATS)})", field="to")
