"""``stereoloc detect``: run a trunk detector over images and write one box file per image."""
from __future__ import annotations

import argparse

HELP = "run a YOLO ONNX model (or the stereo trunk finder) over images; write VOC or YOLO boxes"
DESCRIPTION = """\
Detect trunks in every image of a folder or glob and write one box file per image into the
output folder, named after the image: <stem>.xml (Pascal VOC as LabelImg writes it, with a
<score> element per object) or <stem>.txt (YOLO 'cls cx cy w h conf', the confidence as 6th
column as Ultralytics' save_conf writes it, plus classes.txt). Open the folder in LabelImg
to correct the boxes, then use them as labels or as `stereoloc locate --boxes`.

--detector is a YOLO model exported to ONNX (YOLOv5, YOLOv8/v11, end-to-end exports; the
layout is read from the model, --layout overrides), or 'stereo' for the detector-free stereo
trunk finder, which needs the right images (--right, or paired by name in --images)
and --rig.
"""
EPILOG = """\
Example:
  stereoloc detect --detector trunks.onnx --images 'field/left/*.png' -o boxes --format voc
  stereoloc detect --detector stereo --rig rig.yaml --images field/left --right field/right -o boxes
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("detect", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--detector", required=True, metavar="MODEL.onnx|stereo",
                   help="an ONNX model file, or 'stereo' for the stereo trunk finder")
    p.add_argument("--images", required=True, metavar="DIR_OR_GLOB",
                   help="(left) images: a folder or a quoted glob")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the box files")
    p.add_argument("--format", choices=("voc", "yolo"), default="voc",
                   help="voc: <stem>.xml with <score> (default); yolo: <stem>.txt with conf")
    p.add_argument("--conf", type=float, default=0.25, metavar="C", help="confidence threshold (0.25)")
    p.add_argument("--iou", type=float, default=0.45, metavar="I", help="NMS IoU threshold (0.45)")
    p.add_argument("--classes", nargs="+", metavar="CLASS",
                   help="keep only these classes (names from the model, or ids)")
    p.add_argument("--layout", choices=("v5", "v8", "e2e"),
                   help="force the model's output layout (default: read from the model)")
    p.add_argument("--providers", nargs="+", metavar="EP",
                   help="onnxruntime execution providers (default CPUExecutionProvider)")
    p.add_argument("--right", metavar="DIR_OR_GLOB",
                   help="right images (stereo finder; default: paired by name inside --images)")
    p.add_argument("--rig", metavar="RIG.yaml", help="calibrated rig (stereo finder)")
    return p


def list_images(spec: str):
    """Images of a folder (sorted) or a glob; a missing folder or an empty match is an error."""
    import glob
    from pathlib import Path

    from ..errors import FileFormatError
    from ..io.images import IMAGE_SUFFIXES

    p = Path(spec)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
    elif p.is_file():
        files = [p]
    else:
        files = sorted(Path(f) for f in glob.glob(spec) if Path(f).suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileFormatError("no images found (a folder, a file or a quoted glob)", source=spec,
                              field="--images")
    return files


def _stereo_pairs(args):
    from ..errors import ValidationError
    from ..io.pairs import find_pairs

    pl = find_pairs(args.images, args.right) if args.right else find_pairs(args.images)
    if not pl.pairs:
        raise ValidationError("no stereo pairs found (give --right, or a folder holding both "
                              "left and right images)", field="--images")
    return list(pl.pairs), list(pl.unpaired)


def run(args) -> int:
    import sys
    import time
    from pathlib import Path

    from ..detectors import STEREO, load_detector
    from ..errors import StereolocError, ValidationError
    from ..io.atomic import write_text_atomic
    from ..io.boxes import write_voc, write_yolo
    from ..io.images import read_image
    from ..rig import ImageSize

    stereo = args.detector.strip().lower() == STEREO
    rig = None
    if stereo:
        if not args.rig:
            raise ValidationError("the stereo finder needs the calibrated rig", field="--rig")
        from ..io.rig import load_rig

        rig = load_rig(args.rig)
        pairs, unpaired = _stereo_pairs(args)
    else:
        pairs, unpaired = [(p, None) for p in list_images(args.images)], []
    det = load_detector(args.detector, rig=rig, conf=args.conf, iou=args.iou, classes=args.classes,
                        layout=args.layout, providers=args.providers)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    suffix = ".xml" if args.format == "voc" else ".txt"
    n_files = n_boxes = 0
    failed = []
    t_total = 0.0
    for left_path, right_path in pairs:
        try:
            left = read_image(left_path)
            right = read_image(right_path) if right_path is not None else None
            t0 = time.perf_counter()
            dets = det.detect_pair(left, right)
            t_total += time.perf_counter() - t0
            size = ImageSize(left.shape[1], left.shape[0])
            target = out / (Path(left_path).stem + suffix)
            if args.format == "voc":
                write_voc(target, dets, image_path=Path(left_path).resolve(), image_size=size)
            else:
                write_yolo(target, dets, image_size=size, with_conf=True)
        except StereolocError as e:
            failed.append(f"{left_path}: {e}" if e.source is None else str(e))
            continue
        n_files += 1
        n_boxes += len(dets)
    if args.format == "yolo":
        names = getattr(det, "names", None) or {0: "trunk"}
        top = max(names) if names else 0
        write_text_atomic(out / "classes.txt",
                          "".join(f"{names.get(i, f'class{i}')}\n" for i in range(top + 1)))
    for msg in failed:
        print(f"stereoloc: warning: {msg}", file=sys.stderr)
    for p in unpaired:
        print(f"stereoloc: warning: {p}: no partner image; skipped", file=sys.stderr)
    ms = 1000.0 * t_total / max(n_files, 1)
    print(f"wrote {n_files} {args.format.upper()} box files to {out} ({n_boxes} boxes, "
          f"{ms:.0f} ms per image)" + (f"; {len(failed)} images failed" if failed else ""))
    return 1 if failed or unpaired else 0
