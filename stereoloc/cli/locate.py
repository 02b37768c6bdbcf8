"""``stereoloc locate``: trunk positions from stereo pairs and trunk boxes."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "locate trunks: boxes + a stereo pair -> contact points in the camera and ground frames"

DESCRIPTION = """\
Locate each trunk box of a stereo pair: the box's bottom-midpoint (original left image) is the
trunk's ground contact; its disparity is measured on the trunk body just above the contact
(never on the one pixel between trunk and ground), triangulated, and expressed in the left
camera frame (X, Y, Z) and in the orchard ground frame G (x right, z forward, origin on the
ground below the left camera; distance = sqrt(x^2 + z^2)), with standard deviations, the trunk
diameter and axis. Every box gives one row; status says ok, no_depth, out_of_range or bad_box.

Boxes come from --boxes (Pascal VOC .xml, YOLO .txt, COCO .json or CSV; in batch mode a folder
with one file per left image, named after its stem), from --detector (an ONNX model or
"stereo"), or, when neither is given, from the stereo trunk finder.

Methods (--method): match (default; direct ZNCC matcher on the trunk band, the fastest and most
accurate), band (SGBM band median), band-roi (the same with SGBM only around the boxes), naive
(the seeds' single bottom-midpoint pixel of a full-frame SGBM; a baseline). See docs/locating.md.

The ground frame comes from the rig's mount, the --mount-* options, or --ground auto (a plane
fitted per pair to ground disparity points).

Exit status: 0 every pair processed, 1 some pairs failed (each reported), 2 a file-level fault."""

EPILOG = """\
Example:
  stereoloc locate --rig rig.yaml --left left.png --right right.png --boxes boxes.xml -o trunks.csv
  stereoloc locate --rig rig.yaml --left L.png --right R.png --boxes L.txt -o t.json --format json \\
      --annotate annotated.png --ply cloud.ply --ground auto
  stereoloc locate --rig rig.yaml --pairs frames/ --boxes labels/ -o trunks.csv --annotate annotated/
  stereoloc locate --rig rig.yaml --sbs run.mp4 --detector model.onnx -o trunks.csv"""


def _read_box_file(path, left, left_path, check_size=True):
    """Boxes of one left image; a file that states a different image size (VOC ``<size>``,
    COCO ``width/height``: boxes drawn on a resized or letterboxed copy) is a file-level fault."""
    from ..errors import FileFormatError
    from ..io.boxes import read_boxes

    h, w = left.shape[:2]
    boxes = read_boxes(path, image_size=(w, h), image_path=left_path)
    size = boxes.image_size
    if check_size and size is not None and (size.width, size.height) != (w, h):
        shown = Path(left_path).name if left_path else "the left image"
        raise FileFormatError(f"the boxes were made on a {size.width}x{size.height} image but {shown} is "
                              f"{w}x{h} (a resized or letterboxed copy?); the boxes would be misplaced",
                              source=path, field="size")
    return list(boxes)


def parse_classes(tokens):
    """``--classes`` values (space- and/or comma-separated names or ids) -> list of int | str,
    or None when not given."""
    if not tokens:
        return None
    if isinstance(tokens, str):
        tokens = [tokens]
    out = [c.strip() for tok in tokens for c in tok.split(",") if c.strip()]
    return [int(c) if c.lstrip("-").isdigit() else c for c in out] or None


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("locate", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", required=True, metavar="RIG", help="rig file (any format 'stereoloc rig' reads)")
    src = p.add_argument_group("images (one of)")
    src.add_argument("--left", metavar="IMAGE", help="left image of one pair")
    src.add_argument("--right", metavar="IMAGE", help="right image of one pair (with --left)")
    src.add_argument("--pairs", metavar="DIR", help="folder (or glob) of pairs, paired by name as in calibrate")
    src.add_argument("--sbs", metavar="PATH",
                     help="side-by-side frames: one image, a folder of images, or a video file")
    box = p.add_argument_group("boxes (one of; default: the stereo trunk finder)")
    box.add_argument("--boxes", metavar="FILE|DIR",
                     help="box file (VOC .xml, YOLO .txt, COCO .json, CSV); a folder in batch mode")
    box.add_argument("--detector", metavar="SPEC", help="an ONNX model file, or 'stereo'")
    box.add_argument("--conf", type=float, default=0.25, help="detector confidence threshold (default: 0.25)")
    box.add_argument("--iou", type=float, default=0.45, help="detector NMS IoU (default: 0.45)")
    box.add_argument("--classes", nargs="+", metavar="CLASS",
                     help="keep only these classes (names from the model, or ids), as in detect; "
                          "a comma-separated list works too")
    box.add_argument("--layout", metavar="NAME", help="ONNX output layout, when it cannot be detected")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="trunk table (CSV or JSON)")
    p.add_argument("--format", choices=("csv", "json"), default=None,
                   help="output format (default: from the -o suffix, else csv)")
    p.add_argument("--annotate", metavar="PNG|DIR",
                   help="annotated left image (a folder in batch mode: one PNG per pair)")
    p.add_argument("--ply", metavar="PLY|DIR", help="coloured point cloud (left camera frame; a folder in batch mode)")
    p.add_argument("--method", default=None, metavar="M",
                   help="match (default), band, band-roi or naive")
    g = p.add_argument_group("ground frame")
    g.add_argument("--ground", choices=("mount", "auto"), default="mount",
                   help="mount (rig file / --mount-*) or auto (plane fitted per pair)")
    g.add_argument("--mount-height-m", type=float, metavar="M", help="height of the left optical centre")
    g.add_argument("--mount-pitch-deg", type=float, metavar="DEG", help="pitch, > 0 looks down")
    g.add_argument("--mount-roll-deg", type=float, metavar="DEG", help="roll, > 0 right side down")
    t = p.add_argument_group("tuning")
    t.add_argument("--min-distance-m", type=float, default=1.5, help="nearest working distance (default: 1.5)")
    t.add_argument("--max-distance-m", type=float, default=40.0, help="farthest working distance (default: 40)")
    t.add_argument("--box-sigma-px", type=float, default=None,
                   help="standard deviation of the box edges for the uncertainty (default: 0.5)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


class _PairFailure(Exception):
    pass


def _mount(args, rig):
    from ..errors import ValidationError
    from ..rig import Mount

    given = [args.mount_height_m, args.mount_pitch_deg, args.mount_roll_deg]
    if all(v is None for v in given):
        return rig.mount
    base = rig.mount
    h = args.mount_height_m if args.mount_height_m is not None else (base.height_m if base else None)
    if h is None:
        raise ValidationError("the rig has no mount: give --mount-height-m too", field="--mount-height-m")
    pitch = args.mount_pitch_deg if args.mount_pitch_deg is not None else (base.pitch_deg if base else 0.0)
    roll = args.mount_roll_deg if args.mount_roll_deg is not None else (base.roll_deg if base else 0.0)
    return Mount(h, pitch, roll)


def _box_file_for(folder: Path, stem: str) -> Path | None:
    for suf in (".xml", ".txt", ".json", ".csv"):
        p = folder / (stem + suf)
        if p.is_file():
            return p
    return None


def _split_sbs(image):
    try:
        from ..io.pairs import split_sbs
    except ImportError:
        split_sbs = None
    if split_sbs is not None:
        return split_sbs(image)
    w = image.shape[1]
    return image[:, : w // 2], image[:, w // 2: 2 * (w // 2)]


def _iter_sources(args):
    """Yield (name, loader) where loader() -> (left, right, left_path_or_None)."""
    from ..errors import FileFormatError, ValidationError
    from ..io.images import IMAGE_SUFFIXES, read_image

    # run() has checked that exactly one of --left, --pairs, --sbs is given
    if args.left:
        if not args.right:
            raise ValidationError("--left needs --right", field="--right")
        lp, rp = Path(args.left), Path(args.right)
        yield lp.name, (lambda: (read_image(lp), read_image(rp), lp))
        return
    if args.pairs:
        from ..io.pairs import find_pairs

        pl = find_pairs(args.pairs)
        if not pl.pairs:
            raise FileFormatError("no left/right image pairs found", source=args.pairs)
        for name in pl.unpaired:
            print(f"stereoloc: note: {name}: no partner image; skipped", file=sys.stderr)
        for lp, rp in pl.pairs:
            yield Path(lp).name, (lambda lp=lp, rp=rp: (read_image(lp), read_image(rp), Path(lp)))
        return
    sp = Path(args.sbs)
    if sp.is_dir():
        files = sorted(f for f in sp.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FileFormatError("no images in the folder", source=sp)
        for f in files:
            def load(f=f):
                a, b = _split_sbs(read_image(f))
                return a, b, None
            yield f.name, load
        return
    if not sp.exists():
        raise FileFormatError("no such file", source=sp)
    if sp.suffix.lower() in IMAGE_SUFFIXES:
        def load1():
            a, b = _split_sbs(read_image(sp))
            return a, b, None
        yield sp.name, load1
        return
    try:
        from ..io.pairs import iter_sbs_video
    except ImportError:
        iter_sbs_video = None
    if iter_sbs_video is not None:
        for item in iter_sbs_video(sp):
            k, left, right = item[0], item[-2], item[-1]
            yield f"{sp.stem}_{k:06d}", (lambda l=left, r=right: (l, r, None))
        return
    import cv2

    cap = cv2.VideoCapture(str(sp))
    if not cap.isOpened():
        raise FileFormatError("not a readable video or image", source=sp)
    k = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            a, b = _split_sbs(frame)
            yield f"{sp.stem}_{k:06d}", (lambda l=a, r=b: (l, r, None))
            k += 1
    finally:
        cap.release()
    if k == 0:
        raise FileFormatError("the video has no frames", source=sp)


def write_ply(path, points, colors) -> Path:
    """Binary little-endian PLY with float xyz and uchar rgb (atomic)."""
    import numpy as np

    from ..io.atomic import atomic_path

    n = int(points.shape[0])
    header = ("ply\nformat binary_little_endian 1.0\ncomment stereoloc locate: left camera frame, metres\n"
              f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    rec["r"], rec["g"], rec["b"] = colors[:, 0], colors[:, 1], colors[:, 2]
    p = Path(path)
    with atomic_path(p) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(rec.tobytes())
    return p


def run(args) -> int:
    from collections import Counter

    from ..errors import StereolocError, ValidationError
    from ..io.images import write_image
    from ..io.rig import load_rig
    from ..io.trunks import write_trunks
    from ..localisation import DEFAULT_METHOD, METHODS, LocateOptions, locate_pair
    from ..plots.annotate import annotate_image
    from ..rectification import rectify

    if sum(bool(getattr(args, m)) for m in ("left", "pairs", "sbs")) != 1:
        raise ValidationError("give exactly one of --left/--right, --pairs or --sbs", field="--left")
    method = args.method or DEFAULT_METHOD
    if method not in METHODS:
        raise ValidationError(f"unknown method {method!r}; choose from {', '.join(METHODS)}",
                              field="--method")
    if args.boxes and args.detector:
        raise ValidationError("give --boxes or --detector, not both", field="--detector")
    rig = load_rig(args.rig)
    mount = _mount(args, rig)
    opt_kw = dict(min_distance_m=args.min_distance_m, max_distance_m=args.max_distance_m)
    if args.box_sigma_px is not None:
        opt_kw["box_sigma_px"] = args.box_sigma_px
    opts = LocateOptions(**opt_kw)
    batch = bool(args.pairs or args.sbs)
    boxes_path = Path(args.boxes) if args.boxes else None
    if boxes_path is not None and not boxes_path.exists():
        raise StereolocError("no such file or folder", source=boxes_path, field="--boxes")
    if boxes_path is not None and batch and not boxes_path.is_dir():
        raise ValidationError("in batch mode --boxes must be a folder with one box file per left image",
                              field="--boxes")

    detector = None
    if boxes_path is None:
        spec = args.detector or "stereo"
        from ..detectors import load_detector

        classes = parse_classes(args.classes)
        detector = load_detector(spec, rig=rig, conf=args.conf, iou=args.iou, classes=classes,
                                 layout=args.layout)

    rect = None
    all_fixes, failures, n_pairs = [], [], 0
    from ..io.images import IMAGE_SUFFIXES

    is_video = bool(args.sbs) and Path(args.sbs).is_file() and Path(args.sbs).suffix.lower() not in IMAGE_SUFFIXES
    sources = _iter_sources(args) if is_video else list(_iter_sources(args))
    progress = None
    if not args.no_progress:
        try:
            from tqdm import tqdm

            progress = tqdm(total=len(sources) if isinstance(sources, list) else None, unit="pair",
                            desc="locate", file=sys.stderr, disable=None, leave=False)
        except ImportError:
            progress = None
    for name, load in sources:
        n_pairs += 1
        try:
            left, right, left_path = load()
            if rect is None:
                rect = rectify(rig)
            if boxes_path is not None:
                bfile = boxes_path
                if boxes_path.is_dir():
                    stem = Path(name).stem
                    bfile = _box_file_for(boxes_path, stem)
                    if bfile is None:
                        raise StereolocError(f"no box file named {stem}.xml/.txt/.json/.csv",
                                             source=boxes_path)
                # (an image of the wrong size for the rig is locate_pair's error, said first)
                dets = _read_box_file(bfile, left, left_path,
                                      check_size=(left.shape[1], left.shape[0]) == rig.image_size.as_tuple())
            else:
                dets = list(detector.detect_pair(left, right))
            fixes = locate_pair(rig, left, right, dets, method=method, ground=args.ground, rect=rect,
                                image_name=name, mount=mount, options=opts)
            all_fixes.extend(fixes)
            if args.annotate:
                out = Path(args.annotate)
                target = (out / (Path(name).stem + ".png")) if batch else out
                write_image(target, annotate_image(left, dets, fixes))
            if args.ply:
                from ..localisation import point_cloud

                pts, cols = point_cloud(rect, left, right)
                out = Path(args.ply)
                write_ply((out / (Path(name).stem + ".ply")) if batch else out, pts, cols)
        except StereolocError as e:
            if not batch:
                raise
            failures.append((name, str(e)))
            print(f"stereoloc: pair failed: {name}: {e}", file=sys.stderr)
        finally:
            if progress is not None:
                progress.update(1)
    if progress is not None:
        progress.close()
    out = write_trunks(args.output, all_fixes, format=args.format)
    counts = Counter(f.status for f in all_fixes)
    summary = ", ".join(f"{counts[s]} {s}" for s in ("ok", "no_depth", "out_of_range", "bad_box") if counts[s])
    what = f"{len(all_fixes)} trunk{'s' if len(all_fixes) != 1 else ''}" + (f": {summary}" if summary else "")
    pairs_txt = f" from {n_pairs - len(failures)} of {n_pairs} pairs" if batch else ""
    print(f"wrote {out} ({what}{pairs_txt})")
    if args.annotate:
        print(f"wrote {args.annotate}")
    if args.ply:
        print(f"wrote {args.ply}")
    if failures:
        print(f"stereoloc: {len(failures)} of {n_pairs} pairs failed", file=sys.stderr)
        return 1
    return 0
