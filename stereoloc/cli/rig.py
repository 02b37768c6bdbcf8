"""``stereoloc rig show|import|export|scale``: inspect and convert stereo rig files."""
from __future__ import annotations

import argparse
import sys

HELP = "show, import, export or rescale a stereo rig file"

#: What ``rig export --to`` writes (as :data:`stereoloc.io.rig.EXPORT_FORMATS`; kept here so that
#: ``--help`` does not import the I/O package; tests/test_cli_rig.py checks they agree).
EXPORT_FORMATS = ("opencv", "ros", "kalibr", "stereoloc")

DESCRIPTION = """\
Inspect and convert stereo rig calibrations.

  show    print image size, focal lengths, principal points, baseline, the angle between
          the cameras, distortion and the mount of any rig file
  import  convert a calibration from OpenCV (stereo_calib's intrinsics.yml + extrinsics.yml),
          ROS (left.yaml + right.yaml), MATLAB (stereoParameters struct .mat), Kalibr
          (camchain.yaml), Middlebury (calib.txt) or explicit rectified numbers into a stereoloc
          rig.yaml
  export  write a stereoloc rig as OpenCV, ROS or Kalibr files
  scale   the same rig at another resolution of the same aspect ratio

Every RIG argument accepts a stereoloc YAML or any importable format when it is unambiguous
(a folder holding intrinsics.yml + extrinsics.yml, left.yaml + right.yaml, camchain.yaml,
calib.txt or one .mat, or one of those files).
"""

EPILOG = """\
Examples:
  stereoloc rig show calib/rigs/seed_table2_1280x720.yaml
  stereoloc rig import --opencv intrinsics.yml extrinsics.yml --image-size 640x480 --translation-unit mm -o rig.yaml
  stereoloc rig import --matlab stereoParams.mat --height-m 1.0 --pitch-deg 5 -o rig.yaml
  stereoloc rig import --rectified --focal-px 700 --cx-px 640 --cy-px 360 --baseline-m 0.12 --image-size 1280x720 -o zed.yaml
  stereoloc rig export rig.yaml --to ros ros_calib/
  stereoloc rig scale rig.yaml --image-size 640x360 -o rig_640.yaml
"""


def _add_size_unit(p, *, unit=True):
    p.add_argument("--image-size", metavar="WxH", help="image size, for files that carry none (OpenCV)")
    if unit:
        p.add_argument("--translation-unit", choices=("m", "mm"), default="m",
                       help="unit of OpenCV's T (the square size's unit at calibration; default m)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("rig", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="rig_command", metavar="ACTION")
    sub.required = True

    s = sub.add_parser("show", help="print a rig's parameters", epilog="Example: stereoloc rig show rig.yaml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("rig", metavar="RIG", help="rig file or folder (any importable format)")
    _add_size_unit(s)

    i = sub.add_parser("import", help="convert another tool's calibration to a stereoloc rig.yaml",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = i.add_mutually_exclusive_group(required=True)
    src.add_argument("--opencv", nargs=2, metavar=("INTRINSICS", "EXTRINSICS"),
                     help="OpenCV stereo_calib files (.yml, .yaml or .xml)")
    src.add_argument("--ros", nargs=2, metavar=("LEFT", "RIGHT"), help="ROS camera_info YAML pair")
    src.add_argument("--matlab", metavar="FILE.mat", help="MATLAB stereoParameters saved as a struct")
    src.add_argument("--kalibr", metavar="CAMCHAIN", help="Kalibr camchain.yaml")
    src.add_argument("--middlebury", metavar="CALIB", help="Middlebury calib.txt (already rectified)")
    src.add_argument("--rectified", action="store_true",
                     help="an already-rectified rig from --focal-px --cx-px [--cx-right-px] --cy-px --baseline-m")
    src.add_argument("--any", metavar="RIG", help="any importable file or folder (format detected)")
    i.add_argument("--focal-px", type=float, help="--rectified: focal length, pixels")
    # --cx, --cx-right, --cy: the spellings before 0.2.0, kept as aliases (CHANGELOG.md)
    i.add_argument("--cx-px", "--cx", dest="cx_px", type=float, metavar="CX0",
                   help="--rectified: left principal point x, pixels (old spelling --cx still works)")
    i.add_argument("--cx-right-px", "--cx-right", dest="cx_right_px", type=float, metavar="CX1",
                   help="--rectified: right principal point x, pixels (default: same as --cx-px; "
                        "old spelling --cx-right still works)")
    i.add_argument("--cy-px", "--cy", dest="cy_px", type=float, metavar="CY",
                   help="--rectified: principal point y, pixels (old spelling --cy still works)")
    i.add_argument("--baseline-m", type=float, help="--rectified: baseline, metres")
    _add_size_unit(i)
    i.add_argument("--height-m", type=float, help="add a mount: left optical centre's height above ground, m")
    i.add_argument("--pitch-deg", type=float, default=0.0, help="mount pitch, > 0 looks down (default 0)")
    i.add_argument("--roll-deg", type=float, default=0.0, help="mount roll, > 0 right side down (default 0)")
    i.add_argument("-o", "--output", required=True, metavar="RIG.yaml", help="stereoloc rig file to write")

    e = sub.add_parser("export", help="write a rig as OpenCV, ROS or Kalibr files",
                       epilog="Example: stereoloc rig export rig.yaml --to opencv opencv_calib/",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("rig", metavar="RIG", help="rig file or folder (any importable format)")
    e.add_argument("outdir", metavar="OUTDIR", help="folder to write into")
    e.add_argument("--to", required=True, choices=EXPORT_FORMATS,
                   help="opencv: intrinsics.yml + extrinsics.yml; ros: left.yaml + right.yaml; "
                        "kalibr: camchain.yaml; stereoloc: rig.yaml")
    _add_size_unit(e)

    c = sub.add_parser("scale", help="the rig at another resolution of the same aspect ratio",
                       epilog="Example: stereoloc rig scale rig.yaml --image-size 640x360 -o rig_640.yaml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("rig", metavar="RIG", help="rig file or folder (any importable format)")
    c.add_argument("--image-size", required=True, metavar="WxH", help="the new image size")
    c.add_argument("--from-size", metavar="WxH", help="the rig's size, when its file carries none")
    c.add_argument("--translation-unit", choices=("m", "mm"), default="m", help=argparse.SUPPRESS)
    c.add_argument("-o", "--output", required=True, metavar="OUT.yaml", help="stereoloc rig file to write")
    return p


def describe_rig(rig) -> str:
    """A human-readable summary of a rig (what ``stereoloc rig show`` prints)."""
    import numpy as np

    lines = []
    size = rig.image_size
    lines.append(f"image size      {size if size is not None else 'unknown (taken from the first pair)'}")
    for name in ("left", "right"):
        c = getattr(rig, name)
        lines.append(f"{name:<6}  focal   fx {c.fx_px:.3f} px, fy {c.fy_px:.3f} px"
                     + (f", skew {c.K[0, 1]:.4g}" if c.K[0, 1] else ""))
        lines.append(f"        centre  cx {c.cx_px:.3f} px, cy {c.cy_px:.3f} px (pixel-centre coordinates)")
        d = ", ".join(f"{v:.6g}" for v in c.dist)
        lines.append(f"        dist    {c.distortion_model}: [{d}]")
    t = rig.t_right_left_m
    lines.append(f"baseline        {rig.baseline_m * 1000:.3f} mm  (t_right_left = "
                 f"[{t[0] * 1000:.3f}, {t[1] * 1000:.3f}, {t[2] * 1000:.3f}] mm)")
    R = rig.R_right_left
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(R).as_rotvec(degrees=True)
    lines.append(f"rotation        {rig.rotation_angle_deg:.4f} deg between the cameras "
                 f"(rotation vector [{rv[0]:.4f}, {rv[1]:.4f}, {rv[2]:.4f}] deg)")
    fB = 0.5 * (rig.left.fx_px + rig.right.fx_px) * rig.baseline_m
    res = "; ".join(f"at {z:g} m {fB / z:.1f} px (1 px = {z * z / fB * 100:.1f} cm)" for z in (2.0, 5.0, 10.0))
    lines.append(f"disparity       {res}")
    if rig.mount is not None:
        m = rig.mount
        lines.append(f"mount           height {m.height_m:.3f} m, pitch {m.pitch_deg:.2f} deg, roll {m.roll_deg:.2f} deg")
    else:
        lines.append("mount           none (give --height-m to 'rig import', or fit the ground in 'locate')")
    q = rig.quality
    if q is not None:
        parts = []
        for label, v in (("rms stereo", q.rms_stereo_px), ("rms left", q.rms_left_px),
                         ("rms right", q.rms_right_px), ("epipolar rms", q.epipolar_rms_px)):
            if v is not None and np.isfinite(v):
                parts.append(f"{label} {v:.3f} px")
        if q.views_used is not None:
            parts.append(f"{q.views_used} views used, {len(q.views_rejected)} rejected")
        if q.verdict:
            parts.append(f"verdict {q.verdict}")
        lines.append("calibration     " + ("; ".join(parts) if parts else "(quality block present, empty)"))
        if q.date:
            lines.append(f"calibrated      {q.date}")
    return "\n".join(lines)


#: A library error's ``field`` (the parameter's name) -> the flag of this command that set it.
#: Only errors without a ``source`` are mapped: in a file's error the field is the file's key.
FLAG_OF_FIELD = {"focal_px": "--focal-px", "cx_px": "--cx-px", "cy_px": "--cy-px", "cx_right_px": "--cx-right-px",
                 "baseline_m": "--baseline-m", "translation_unit": "--translation-unit", "to": "--to"}


def _with_flag(e):
    """``e`` with its field named as this command's flag (when it stands for one)."""
    if e.source is None and e.field in FLAG_OF_FIELD:
        e.field = FLAG_OF_FIELD[e.field]
    return e


def _size(text, field="--image-size"):
    if text is None:
        return None
    from ..rig import parse_image_size

    return parse_image_size(text, field=field)


def _load(args, path):
    from ..io.rig import load_rig

    return load_rig(path, image_size=_size(getattr(args, "image_size", None)),
                    translation_unit=getattr(args, "translation_unit", "m"))


def _import(args):
    from ..errors import ValidationError
    from ..io import rig as rf
    from ..rig import Mount, rig_rectified

    size = _size(args.image_size)
    if not args.rectified:
        for flag in ("focal_px", "cx_px", "cx_right_px", "cy_px", "baseline_m"):
            if getattr(args, flag) is not None:
                raise ValidationError("only with --rectified", field="--" + flag.replace("_", "-"))
    if args.opencv:
        rig = rf.read_opencv_rig(*args.opencv, image_size=size, translation_unit=args.translation_unit)
    elif args.ros:
        rig = rf.read_ros_rig(*args.ros)
    elif args.matlab:
        rig = rf.read_matlab_rig(args.matlab)
    elif args.kalibr:
        rig = rf.read_kalibr_rig(args.kalibr)
    elif args.middlebury:
        rig = rf.rig_from_middlebury_calib(args.middlebury)
    elif args.rectified:
        rig = rig_rectified(focal_px=args.focal_px, cx_px=args.cx_px, cy_px=args.cy_px, baseline_m=args.baseline_m,
                            cx_right_px=args.cx_right_px, image_size=size)
    else:
        rig = rf.load_rig(args.any, image_size=size, translation_unit=args.translation_unit)
    if size is not None and rig.image_size is None:
        rig = rig.with_image_size(size)
    elif size is not None and rig.image_size != size:
        raise ValidationError(f"the file says {rig.image_size}, not {size} (use 'stereoloc rig scale')",
                              field="--image-size")
    if args.height_m is not None:
        rig = rig.replace(mount=Mount(args.height_m, args.pitch_deg, args.roll_deg))
    elif args.pitch_deg or args.roll_deg:
        raise ValidationError("a mount needs --height-m", field="--height-m")
    out = rf.save_rig(rig, args.output)
    print(f"wrote {out} (baseline {rig.baseline_m * 1000:.2f} mm, "
          f"{rig.image_size if rig.image_size else 'no image size'})")
    return 0


def run(args) -> int:
    import warnings

    from ..errors import ValidationError
    from ..io.rig import RigFileWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RigFileWarning)
        try:
            return _run(args)
        except ValidationError as e:
            _with_flag(e)
            raise
        finally:
            for w in caught:
                if issubclass(w.category, RigFileWarning):
                    print(f"stereoloc: warning: {w.message}", file=sys.stderr)
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _run(args) -> int:
    from ..errors import ValidationError
    from ..io import rig as rf

    cmd = args.rig_command
    if cmd == "show":
        rig = _load(args, args.rig)
        print(describe_rig(rig))
        return 0
    if cmd == "import":
        return _import(args)
    if cmd == "export":
        rig = _load(args, args.rig)
        try:
            files = rf.export_rig(rig, args.to, args.outdir)
        except ValidationError as e:
            if e.source is None and e.field == "image_size":     # OpenCV/ROS need the rectification
                e.message += " (give --image-size WxH)"
            raise
        print("wrote " + ", ".join(str(f) for f in files))
        return 0
    # cmd == "scale" (argparse allows nothing else)
    rig = _load(argparse.Namespace(image_size=args.from_size, translation_unit=args.translation_unit), args.rig)
    if rig.image_size is None:
        raise ValidationError("the rig has no image size to scale from; give --from-size WxH",
                              field="--from-size")
    new = rig.scaled(_size(args.image_size))
    out = rf.save_rig(new, args.output, note=f"scaled from {rig.image_size} to {new.image_size}")
    print(f"wrote {out} ({rig.image_size} -> {new.image_size}, fx {rig.left.fx_px:.2f} -> {new.left.fx_px:.2f} px)")
    return 0
