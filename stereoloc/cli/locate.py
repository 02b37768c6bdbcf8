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

Batches (--pairs, a --sbs folder) run on every core (--workers), or on a Dask cluster
(--scheduler), in chunks of pairs; the rows keep the pairs' order. -o DIR/ --format parquet writes
one part file per chunk, and --resume finishes a killed run. See docs/scale-out.md.

Exit status: 0 every pair processed, 1 some pairs failed (each reported), 2 a file-level fault."""

EPILOG = """\
Example:
  stereoloc locate --rig rig.yaml --left left.png --right right.png --boxes boxes.xml -o trunks.csv
  stereoloc locate --rig rig.yaml --left L.png --right R.png --boxes L.txt -o t.json --format json \\
      --annotate annotated.png --ply cloud.ply --ground auto
  stereoloc locate --rig rig.yaml --pairs frames/ --boxes labels/ -o trunks.csv --annotate annotated/
  stereoloc locate --rig rig.yaml --pairs frames/ --boxes labels/ -o trunks.parquet --workers 2
  stereoloc locate --rig rig.yaml --pairs /shared/run/ --boxes /shared/labels/ -o /shared/out/ \\
      --format parquet --scheduler tcp://10.0.0.5:8786 --resume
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
    p.add_argument("-o", "--output", required=True, metavar="FILE|DIR/",
                   help="trunk table (.csv, .json or .parquet), or with --format parquet a folder "
                        "DIR/ of part files, one per chunk of pairs (resumable)")
    p.add_argument("--format", choices=("csv", "json", "parquet"), default=None,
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
    b = p.add_argument_group("batch (--pairs, --sbs folder; docs/scale-out.md)")
    b.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the machine's cores; 1: one core, no prefetching)")
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="send the chunks to a running Dask cluster, e.g. tcp://10.0.0.5:8786 "
                        "(image paths must be visible to its workers)")
    b.add_argument("--chunk-size", type=int, default=None, metavar="PAIRS",
                   help="pairs per task and per part file (default: 8)")
    b.add_argument("--resume", action="store_true",
                   help="with -o DIR/ --format parquet: keep the parts already written, do the rest")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


#: stereo failures that exchanged images cause (the true disparity is negative)
_MATCH_FAILURES = {"weak", "range", "ambiguous", "lr_mismatch", "inconsistent", "uncertain"}


def swapped_hint(fixes) -> str:
    """A note when hardly any trunk of a run got a depth (at most a tenth) and the matcher failed
    on most of them: the commonest cause is left and right images exchanged (every disparity
    then negative, outside the range searched). Empty otherwise."""
    measured = [f for f in fixes if f.status != "bad_box"]
    n_ok = sum(f.status == "ok" for f in measured)
    if len(measured) < 3 or n_ok > 0.1 * len(measured):
        return ""
    failed = sum(bool(_MATCH_FAILURES & set(f.flags.split(";"))) for f in measured)
    if failed < 0.8 * len(measured):
        return ""
    return (f"{'none' if not n_ok else f'only {n_ok}'} of the {len(measured)} trunks got a depth (the matcher "
            f"failed on {failed}): if the left and right images are exchanged, swap them (near objects lie "
            f"further right in the left camera's image)")


def locate_options(**given):
    """LocateOptions from command-line values; a bad one is named by its flag (``--box-sigma-px``,
    not the option's field name)."""
    from ..errors import ValidationError
    from ..localisation import LocateOptions

    try:
        return LocateOptions(**given)
    except ValidationError as e:
        flag = "--" + e.field.replace("_", "-") if e.field in given else e.field
        raise ValidationError(e.message, field=flag) from None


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


def _batch_items(args):
    """``(name, left_path, right_path)`` of every pair (``right_path`` None: a side-by-side image),
    or None for a side-by-side video (decoded in this process, frame by frame)."""
    from ..errors import FileFormatError
    from ..io.images import IMAGE_SUFFIXES

    # run() has checked that exactly one of --left, --pairs, --sbs is given
    if args.left:
        return [(Path(args.left).name, str(args.left), str(args.right))]
    if args.pairs:
        from ..io.pairs import find_pairs

        pl = find_pairs(args.pairs)
        if not pl.pairs:
            raise FileFormatError("no left/right image pairs found", source=args.pairs)
        for name in pl.unpaired:
            print(f"stereoloc: note: {name}: no partner image; skipped", file=sys.stderr)
        return [(Path(lp).name, str(lp), str(rp)) for lp, rp in pl.pairs]
    sp = Path(args.sbs)
    if sp.is_dir():
        files = sorted(f for f in sp.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FileFormatError("no images in the folder", source=sp)
        return [(f.name, str(f), None) for f in files]
    if not sp.exists():
        raise FileFormatError("no such file", source=sp)
    if sp.suffix.lower() in IMAGE_SUFFIXES:
        return [(sp.name, str(sp), None)]
    return None


def _video_frames(path):
    """``(name, left, right)`` of each frame of a side-by-side video."""
    from ..io.pairs import iter_sbs_video

    sp = Path(path)
    for k, _t, left, right in iter_sbs_video(sp):
        yield f"{sp.stem}_{k:06d}", left, right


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


def _output_plan(args):
    """``(format, dataset)``: dataset is a folder of Parquet parts (``-o DIR/ --format parquet``)."""
    from ..errors import ValidationError
    from ..io.trunks import trunk_format

    out = str(args.output)
    is_dir = out.endswith(("/", "\\")) or Path(out).is_dir()
    fmt = trunk_format(out, args.format) if not is_dir else (args.format or "parquet")
    if is_dir and fmt != "parquet":
        raise ValidationError(f"-o {out} is a folder: a folder of part files needs --format parquet",
                              field="--format")
    if args.resume and not is_dir:
        raise ValidationError("--resume needs a folder output: -o DIR/ --format parquet", field="--resume")
    return fmt, is_dir


def _parts_to_do(args, chunks):
    """The chunks still to compute in the dataset folder, and the failures its parts recorded."""
    from ..errors import FileFormatError, ValidationError
    from ..io.trunks_parquet import list_parts, part_failures, part_name, remove_stale_temps

    have = list_parts(args.output)
    if have and not args.resume:
        raise ValidationError(f"{args.output} already holds {len(have)} part files: give --resume "
                              "to finish that run, or a new folder", field="--resume")
    if args.resume:
        remove_stale_temps(args.output)                      # the killed run's parts in flight
    wanted = {part_name(c.index, c.key): c for c in chunks}
    alien = sorted(set(have) - set(wanted))
    if alien:
        raise FileFormatError(f"{alien[0]} is not a part of this run (other pairs, options or "
                              "--chunk-size); use a new folder", source=args.output)
    failures = [f for name in sorted(have) for f in part_failures(have[name])]
    return [c for n, c in wanted.items() if n not in have], failures, len(have)


def _job(args, rig, mount, opts, method, boxes_path, n_chunks):
    """The LocateJob of this command line, and the workers it runs on."""
    import uuid

    from ..batch import compute_threads, default_workers
    from ..errors import ValidationError
    from .locate_job import DetectorSpec, LocateJob

    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise ValidationError(f"must be >= 1, got {workers}", field="--workers")
    threads = 1 if workers == 1 else compute_threads(workers)    # --workers 1: one core
    det = None
    if boxes_path is None:
        classes = parse_classes(args.classes)
        det = DetectorSpec(args.detector or "stereo", args.conf, args.iou,
                           tuple(classes) if classes else None, args.layout)
    # decoding straight to grey halves the JPEG cost; locate itself only uses grey (it converts
    # colour after sampling). Colour stays for drawings, point clouds and detectors.
    grey = boxes_path is not None and not args.annotate and not args.ply
    local = args.scheduler is None
    if local:
        workers = min(workers, max(1, n_chunks))
        if args.workers is None:               # fewer chunks than cores: OpenCV gets the rest
            threads = compute_threads(workers)
    else:
        threads = 1                            # a Dask worker runs one task per thread
    return LocateJob(token=uuid.uuid4().hex, rig=rig, method=method, ground=args.ground, mount=mount,
                     options=opts, boxes=str(boxes_path) if boxes_path is not None else None,
                     detector=det, grey=grey, annotate=args.annotate, ply=args.ply,
                     batch=bool(args.pairs or args.sbs), threads=threads,
                     prefetch=(workers > 1 or not local)), workers


def _progress(args, total):
    if args.no_progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="pair", desc="locate", file=sys.stderr, disable=None, leave=False)


def _run_video(job, args):
    """A side-by-side video: frames decoded here, located one after another."""
    from ..errors import StereolocError

    rect, det = job._state()
    fixes, failures, n = [], [], 0
    bar = _progress(args, None)
    for name, left, right in _video_frames(args.sbs):
        n += 1
        try:
            fixes.extend(job.locate(rect, det, name, left, right, None))
        except StereolocError as e:
            failures.append((name, str(e)))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if n == 0:
        raise StereolocError("the video has no frames", source=args.sbs)
    return fixes, failures, n


def _run_batch(job, args, items, workers, dataset):
    """Chunks through :func:`stereoloc.batch.run_chunks`; returns (fixes, status counts, failures,
    n_pairs, parts kept). With a dataset output the fixes are on disk and not returned."""
    import dataclasses
    from collections import Counter

    from ..batch import DEFAULT_CHUNK_SIZE, make_chunks, run_chunks
    from ..io.trunks_parquet import write_part

    chunks = make_chunks(items, [it[0] for it in items], args.chunk_size or DEFAULT_CHUNK_SIZE,
                         salt=job.fingerprint())
    failures, kept = [], 0
    if dataset:
        chunks, failures, kept = _parts_to_do(args, chunks)
    bar = _progress(args, sum(len(c) for c in chunks))
    done, counts = {}, Counter()
    try:
        for chunk, res in run_chunks(job, chunks, workers=workers, scheduler=args.scheduler,
                                     on_done=(lambda c: bar.update(len(c))) if bar else None):
            counts.update(f.status for f in res.fixes)
            if dataset:        # written as it completes: a killed run keeps every finished chunk
                write_part(args.output, chunk.index, chunk.key, res.fixes, res.failures)
                res = dataclasses.replace(res, fixes=())     # a dataset's rows stay on disk only
            done[chunk.index] = res
    finally:
        if bar is not None:
            bar.close()
    fixes = [f for i in sorted(done) for f in done[i].fixes]
    failures += [f for i in sorted(done) for f in done[i].failures]
    return fixes, counts, failures, len(items), kept


def run(args) -> int:
    from collections import Counter

    from ..errors import StereolocError, ValidationError
    from ..io.rig import load_rig
    from ..io.trunks import write_trunks
    from ..localisation import DEFAULT_METHOD, METHODS

    if sum(bool(getattr(args, m)) for m in ("left", "pairs", "sbs")) != 1:
        raise ValidationError("give exactly one of --left/--right, --pairs or --sbs", field="--left")
    if args.left and not args.right:
        raise ValidationError("--left needs --right", field="--right")
    method = args.method or DEFAULT_METHOD
    if method not in METHODS:
        raise ValidationError(f"unknown method {method!r}; choose from {', '.join(METHODS)}",
                              field="--method")
    if args.boxes and args.detector:
        raise ValidationError("give --boxes or --detector, not both", field="--detector")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ValidationError(f"must be >= 1, got {args.chunk_size}", field="--chunk-size")
    fmt, dataset = _output_plan(args)
    rig = load_rig(args.rig)
    mount = _mount(args, rig)
    opt_kw = dict(min_distance_m=args.min_distance_m, max_distance_m=args.max_distance_m)
    if args.box_sigma_px is not None:
        opt_kw["box_sigma_px"] = args.box_sigma_px
    opts = locate_options(**opt_kw)
    batch = bool(args.pairs or args.sbs)
    boxes_path = Path(args.boxes) if args.boxes else None
    if boxes_path is not None and not boxes_path.exists():
        raise StereolocError("no such file or folder", source=boxes_path, field="--boxes")
    if boxes_path is not None and batch and not boxes_path.is_dir():
        raise ValidationError("in batch mode --boxes must be a folder with one box file per left image",
                              field="--boxes")
    items = _batch_items(args)
    from ..batch import DEFAULT_CHUNK_SIZE

    n_chunks = -(-len(items) // (args.chunk_size or DEFAULT_CHUNK_SIZE)) if items else 1
    job, workers = _job(args, rig, mount, opts, method, boxes_path, n_chunks)
    if job.detector is not None:
        job._state()               # a bad model file is a file-level fault, said before any work
    kept = 0
    if items is None:
        import dataclasses

        if args.resume:
            raise ValidationError("a video is decoded in order in this process and written at the end: "
                                  "--resume is for folders of pairs", field="--resume")
        if dataset:
            _parts_to_do(args, [])          # refuses a folder that holds parts already
        job = dataclasses.replace(job, prefetch=False)
        fixes, failures, n_pairs = _run_video(job, args)
        counts = Counter(f.status for f in fixes)
        if dataset:
            from ..batch import make_chunks
            from ..io.trunks_parquet import write_part

            c = make_chunks([0], [args.sbs], 1)[0]
            write_part(args.output, 0, c.key, fixes, failures)
    else:
        fixes, counts, failures, n_pairs, kept = _run_batch(job, args, items, workers, dataset)
    for name, msg in failures:
        print(f"stereoloc: pair failed: {name}: {msg}", file=sys.stderr)
    out = Path(args.output) if dataset else write_trunks(args.output, fixes, format=fmt)
    summary = ", ".join(f"{counts[s]} {s}" for s in ("ok", "no_depth", "out_of_range", "bad_box") if counts[s])
    n_fixes = sum(counts.values())
    what = f"{n_fixes} trunk{'s' if n_fixes != 1 else ''}" + (f": {summary}" if summary else "")
    pairs_txt = f" from {n_pairs - len(failures)} of {n_pairs} pairs" if batch else ""
    kept_txt = f"; {kept} part files kept from before, not counted here" if kept else ""
    print(f"wrote {out} ({what}{pairs_txt}{kept_txt})")
    hint = swapped_hint(fixes)
    if hint:
        print(f"stereoloc: note: {hint}", file=sys.stderr)
    if args.annotate:
        print(f"wrote {args.annotate}")
    if args.ply:
        print(f"wrote {args.ply}")
    if failures:
        print(f"stereoloc: {len(failures)} of {n_pairs} pairs failed", file=sys.stderr)
        return 1
    return 0
