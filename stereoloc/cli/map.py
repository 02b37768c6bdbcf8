"""``stereoloc map``: a drive's pairs -> a tree map (trees, trajectory, rows, inventory)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "map a drive: track trunks across pairs, odometry from the trunks, a fused tree map with σ"

DESCRIPTION = """\
Locate the trunks of every pair of a drive (in time order), track them from pair to pair
(the rig's 2D motion from the trunks themselves: RANSAC + weighted Procrustes; association by
Mahalanobis gate + Hungarian), and fuse everything in a GTSAM factor graph (poses X(i), trees
L(j), robust bearing-range factors from each fix's σ, iSAM2). The map frame M is the ground
frame G of the first pair (x right, z forward, origin on the ground below the left camera).

A tree seen in 2 or more pairs is 'ok', once 'tentative'. Rows: left / right for the alley's
two rows, left_2 / right_2 ... further out. --odometry FILE (CSV image,x_m,z_m,heading_deg in
any fixed frame, heading > 0 to the right; only relative motion is used) is fused when given.

The pairs are located in chunks on every core (--workers) or a Dask cluster (--scheduler),
put back in time order, and tracked and fused here; a bag or a video is decoded and located in
this process. --sequences DIR maps each drive DIR/<drive>/ (pairs/, and boxes/ unless
--detector) as one task into OUTDIR/<drive>/; a failed drive is reported, the others mapped.

Writes in OUTDIR: trees.csv, trajectory.csv, observations.csv, rows.json, trees.geojson, map.png.
Exit status: 0 every pair processed, 1 some pairs (or drives) failed (each reported), 2 a
file-level fault.
See docs/mapping.md."""

EPILOG = """\
Examples:
  stereoloc sim sequence --size 640x360 --frames 20 --step-m 0.30:0.35 -o drive
  stereoloc map --rig drive/rig.yaml --pairs drive/pairs --boxes drive/boxes -o drive-map
  stereoloc map --rig rig.yaml --sequences drives/ --scheduler tcp://10.0.0.5:8786 -o maps/
  stereoloc map --rig rig.yaml --bag run.bag --left-topic /cam/left --right-topic /cam/right \\
      --detector stereo --origin 46.52,6.57,12.5 -o map-out"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("map", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", required=True, metavar="RIG", help="rig file (any format 'stereoloc rig' reads)")
    src = p.add_argument_group("the drive (one of)")
    src.add_argument("--pairs", metavar="DIR", help="folder of pairs in time order (names sorted naturally)")
    src.add_argument("--sbs", metavar="PATH", help="side-by-side frames: a folder of images or a video file")
    src.add_argument("--bag", metavar="BAG", help="ROS 1 / ROS 2 bag (with --left-topic and --right-topic)")
    src.add_argument("--left-topic", metavar="T", help="left image topic of --bag")
    src.add_argument("--right-topic", metavar="T", help="right image topic of --bag")
    src.add_argument("--max-skew-ms", type=float, default=10.0, help="bag pairing tolerance (default 10)")
    box = p.add_argument_group("boxes (one of; default: the stereo trunk finder)")
    box.add_argument("--boxes", metavar="DIR", help="folder with one box file per left image, named after its stem")
    box.add_argument("--detector", metavar="SPEC", help="an ONNX model file, or 'stereo'")
    box.add_argument("--conf", type=float, default=0.25, help="detector confidence threshold (default: 0.25)")
    box.add_argument("--iou", type=float, default=0.45, help="detector NMS IoU (default: 0.45)")
    box.add_argument("--classes", nargs="+", metavar="CLASS", help="keep only these classes (as in locate)")
    box.add_argument("--layout", metavar="NAME", help="ONNX output layout, when it cannot be detected")
    g = p.add_argument_group("ground frame (as in locate)")
    g.add_argument("--ground", choices=("mount", "auto"), default="mount",
                   help="mount (rig file / --mount-*) or auto (plane fitted per pair)")
    g.add_argument("--mount-height-m", type=float, metavar="M", help="height of the left optical centre")
    g.add_argument("--mount-pitch-deg", type=float, metavar="DEG", help="pitch, > 0 looks down")
    g.add_argument("--mount-roll-deg", type=float, metavar="DEG", help="roll, > 0 right side down")
    m = p.add_argument_group("map")
    m.add_argument("--odometry", metavar="FILE", help="CSV image,x_m,z_m,heading_deg (relative motion used)")
    m.add_argument("--odometry-sigma-m", type=float, default=0.01, metavar="M",
                   help="odometry σ per step on x and z, plus --odometry-sigma-rel x the step (default 0.01)")
    m.add_argument("--odometry-sigma-rel", type=float, default=0.02, metavar="R", help="default 0.02")
    m.add_argument("--odometry-sigma-deg", type=float, default=0.5, metavar="DEG",
                   help="odometry heading σ per step (default 0.5)")
    m.add_argument("--origin", metavar="LAT,LON,HEADING",
                   help="georeference trees.geojson: M's origin and the compass bearing of its z axis")
    m.add_argument("--solver", choices=("isam2", "lm"), default="isam2",
                   help="incremental iSAM2 (default) or batch Levenberg-Marquardt")
    m.add_argument("--box-sigma-px", type=float, default=None, help="σ of the box edges (default: 0.5)")
    b = p.add_argument_group("batch (the per-pair locate stage; the map itself runs here, in order)")
    b.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the machine's cores; 1: one core)")
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running dask.distributed scheduler, e.g. tcp://10.0.0.5:8786 "
                        "(the files must be visible to its workers)")
    b.add_argument("--sequences", metavar="DIR",
                   help="map every drive DIR/<drive>/ (pairs/ and boxes/ in each), one task per drive, "
                        "into OUTDIR/<drive>/")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _odometry(path, table, names):
    """Per pair the relative motion from the previous pair (None where unknown) from the
    odometry ``table`` read from ``path``, and how many of the pairs it has a pose for; a table
    that names none of them is a fault of the file (exit 2), not a map without odometry."""
    from ..errors import StereolocError
    from ..tracking.motion import relative

    import math

    def look(name):
        stem = Path(name).stem
        for k in (name, stem, stem[:-5] if stem.endswith("_left") else None):
            if k and k in table:
                x, z, h = table[k]
                return (x, z, math.radians(h))
        return None

    poses = [look(n) for n in names]
    matched = sum(p is not None for p in poses)
    if not matched:
        first = next(iter(table), None)
        raise StereolocError(f"none of the drive's {len(names)} images has a row (the image column names them, "
                             f"e.g. {Path(names[0]).name!r}; the file's first is {first!r})", source=path,
                             field="image")
    steps = [None if i == 0 or a is None or b is None else relative(a, b)
             for i, (a, b) in enumerate(zip([None] + poses[:-1], poses))]
    return steps, matched


def _rows_doc(tmap, names) -> dict:
    r = tmap.rows
    return {"schema_version": 1, "frame": "map frame M = ground frame G of the first pair (x_m right, z_m forward)",
            "status": r.status, "spacing_m": r.spacing_m,
            "centre": None if r.centre is None else r.centre.to_dict(),
            "rows": {name: {"line": line.to_dict(),
                            "trees": int(sum(1 for t in tmap.trees if t.row == name and t.status == "ok"))}
                     for name, line in r.lines.items()},
            "pairs": [{"image": n, "heading_deg": float(h), "offset_m": float(o)}
                      for n, h, o in zip(names, r.heading_deg, r.offset_m)],
            "inventory": tmap.inventory}


def _bag_items(args):
    """``(name, left, right)`` of each pair of ``--bag``, decoded in time order (BGR8, the pixels
    the extracted folder would hold)."""
    from ..errors import ValidationError
    from ..io.bags import iter_bag_pairs

    if not (args.left_topic and args.right_topic):
        raise ValidationError("--bag needs --left-topic and --right-topic", field="--left-topic")
    for bp in iter_bag_pairs(args.bag, args.left_topic, args.right_topic, max_skew_ms=args.max_skew_ms,
                             bgr8=True):
        yield f"{bp.name}_left.png", bp.left, bp.right


def _map_job(args, rig, mount, opts, boxes_path, n_chunks):
    """locate's job for this command line (the same workers, threads, decoding), as a
    :class:`MapLocateJob`; and the number of workers."""
    import dataclasses

    from ..localisation import DEFAULT_METHOD
    from .locate import _job
    from .map_job import MapLocateJob

    ns = argparse.Namespace(**vars(args), annotate=None, ply=None)
    job, workers = _job(ns, rig, mount, opts, DEFAULT_METHOD, boxes_path, n_chunks)
    fields = {f.name: getattr(job, f.name) for f in dataclasses.fields(job)}
    return MapLocateJob(**{**fields, "batch": True}), workers


def _progress(args, total, unit="pair"):
    if args.no_progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc="map", file=sys.stderr, disable=None, leave=False)


def _locate_drive(args, rig, mount, opts, boxes_path):
    """Every pair of the drive located: ``(names, fixes per pair, {name: failure message})``.

    Folders run on the batch engine (chunks on ``--workers`` processes or the ``--scheduler``
    cluster), put back in time order; a bag or a video is decoded here in order and located
    chunk by chunk in this process."""
    import dataclasses

    from ..batch import DEFAULT_CHUNK_SIZE, Chunk, make_chunks, run_chunks
    from .locate import _batch_items
    from .map_job import fixes_by_pair

    items = None
    if not args.bag:
        items = _batch_items(argparse.Namespace(left=None, right=None, pairs=args.pairs, sbs=args.sbs))
    n_chunks = -(-len(items) // DEFAULT_CHUNK_SIZE) if items else 1
    job, workers = _map_job(args, rig, mount, opts, boxes_path, n_chunks)
    if job.detector is not None:
        job._state()               # a bad model file is a file-level fault, said before any work
    names, per_pair, failed = [], [], {}
    if items is not None:
        chunks = make_chunks(items, [it[0] for it in items], DEFAULT_CHUNK_SIZE, salt=job.fingerprint())
        bar = _progress(args, len(items))
        done = {}
        try:
            for chunk, res in run_chunks(job, chunks, workers=workers, scheduler=args.scheduler,
                                         on_done=(lambda c: bar.update(len(c))) if bar else None):
                done[chunk.index] = (chunk, res)
        finally:
            if bar is not None:
                bar.close()
        outcomes = [done[i] for i in sorted(done)]
    else:
        # a bag's images take the folder's grey decoding (the same map as its extracted
        # folder); a video's frames stay as decoded, as `locate --sbs VIDEO` takes them
        job = dataclasses.replace(job, prefetch=False, grey=job.grey and bool(args.bag))
        outcomes = _locate_stream(args, _bag_items(args) if args.bag else _video(args.sbs), job,
                                  DEFAULT_CHUNK_SIZE, Chunk)
    for chunk, res in outcomes:
        cn = [it[0] for it in chunk.items]
        fx, fl = fixes_by_pair(cn, res)
        names += cn
        per_pair += fx
        failed.update(fl)
    return names, per_pair, failed


def _video(path):
    from .locate import _video_frames

    return _video_frames(path)


def _locate_stream(args, frames, job, size, chunk_cls):
    """``(chunk, outcome)`` of decoded frames ``(name, left, right)``, ``size`` at a time, here."""
    bar = _progress(args, None)
    out, buf = [], []

    def flush():
        c = chunk_cls(len(out), "", tuple(buf))
        out.append((c, job(c)))
        if bar is not None:
            bar.update(len(c))
        buf.clear()

    try:
        for fr in frames:
            buf.append(fr)
            if len(buf) == size:
                flush()
        if buf:
            flush()
    finally:
        if bar is not None:
            bar.close()
    return out


def _check_args(args):
    from ..errors import StereolocError, ValidationError

    if sum(bool(getattr(args, m)) for m in ("pairs", "sbs", "bag")) != 1:
        raise ValidationError("give exactly one of --pairs, --sbs, --bag or --sequences", field="--pairs")
    if args.boxes and args.detector:
        raise ValidationError("give --boxes or --detector, not both", field="--detector")
    if args.workers is not None and args.workers < 1:
        raise ValidationError(f"must be >= 1, got {args.workers}", field="--workers")
    if args.boxes is not None and not Path(args.boxes).is_dir():
        raise StereolocError("must be a folder with one box file per left image", source=args.boxes,
                             field="--boxes")
    if args.odometry and not Path(args.odometry).is_file():
        raise StereolocError("no such file", source=args.odometry, field="--odometry")
    import math

    for flag, v, positive in (("--odometry-sigma-m", args.odometry_sigma_m, False),
                              ("--odometry-sigma-rel", args.odometry_sigma_rel, False),
                              ("--odometry-sigma-deg", args.odometry_sigma_deg, True)):
        if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
            raise ValidationError(f"must be {'> 0' if positive else '>= 0'}, got {v}", field=flag)
    if not args.odometry_sigma_m + args.odometry_sigma_rel > 0:
        raise ValidationError("--odometry-sigma-m and --odometry-sigma-rel cannot both be 0 (an exact "
                              "odometry step has no σ to weight it by)", field="--odometry-sigma-m")


def map_drive(args):
    """Map one drive as the command line says: ``(exit code, summary line, failed pairs)``; the
    failed pairs are ``(name, message)`` in time order."""
    from ..errors import StereolocError
    from ..io.rigfiles import load_rig
    from ..tracking import observations_from_fixes
    from .locate import _mount, locate_options, swapped_hint

    _check_args(args)
    origin = None
    if args.origin:
        from ..io.mapfiles import parse_origin

        origin = parse_origin(args.origin)
    rig = load_rig(args.rig)
    mount = _mount(args, rig)
    odometry_table = None
    if args.odometry:                          # a malformed file fails before any pair is located
        from ..io.mapfiles import read_odometry

        odometry_table = read_odometry(args.odometry)
    opts = locate_options(**({"box_sigma_px": args.box_sigma_px} if args.box_sigma_px is not None else {}))
    boxes_path = Path(args.boxes) if args.boxes else None
    names, fixes_per_pair, failed = _locate_drive(args, rig, mount, opts, boxes_path)
    if not names:
        raise StereolocError("the drive has no pairs", source=args.pairs or args.sbs or args.bag)
    from ..rectification import rectify

    focal_px = rectify(rig).fx_px
    pairs = [None if n in failed else observations_from_fixes(i, n, fx, focal_px=focal_px,
                                                             box_sigma_px=opts.box_sigma_px)
             for i, (n, fx) in enumerate(zip(names, fixes_per_pair))]
    failures = [(n, failed[n]) for n in names if n in failed]
    odometry, matched = (_odometry(args.odometry, odometry_table, names) if args.odometry else (None, 0))
    summary = _build_and_write(args, rig, names, fixes_per_pair, pairs, odometry, origin)
    hint = swapped_hint([f for fx in fixes_per_pair for f in fx])
    if hint:
        print(f"stereoloc: note: {hint}", file=sys.stderr)
    if args.odometry:
        summary += f"; odometry for {matched} of {len(names)} pairs"
    if failures:
        summary += f"; {len(failures)} of {len(names)} pairs failed"
    return (1 if failures else 0), summary, failures


def _run_sequences(args) -> int:
    """Every drive of ``--sequences DIR`` as one task (pool process or Dask worker)."""
    from ..batch import default_workers, make_chunks, run_chunks
    from ..errors import StereolocError, ValidationError
    from ..io.pairs import _natural as natural_key
    from ..io.rigfiles import load_rig
    from .map_job import DriveJob

    for opt in ("pairs", "sbs", "bag", "odometry"):
        if getattr(args, opt):
            raise ValidationError(f"--sequences maps the drives of a folder: not with --{opt}",
                                  field="--sequences")
    if args.boxes and args.detector:
        raise ValidationError("give --boxes or --detector, not both", field="--detector")
    root = Path(args.sequences)
    if not root.is_dir():
        raise StereolocError("must be a folder of drive folders", source=root, field="--sequences")
    drives = sorted((d.name for d in root.iterdir() if d.is_dir()), key=natural_key)
    if not drives:
        raise StereolocError("holds no drive folders", source=root, field="--sequences")
    load_rig(args.rig)                      # a bad rig is the whole run's fault: said once, here
    if args.origin:
        from ..io.mapfiles import parse_origin

        parse_origin(args.origin)
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise ValidationError(f"must be >= 1, got {workers}", field="--workers")
    keep = {k: v for k, v in vars(args).items() if v is None or isinstance(v, (str, int, float, bool, list))}
    keep["classes"] = tuple(keep["classes"]) if keep.get("classes") else None
    job = DriveJob(tuple(sorted(keep.items())))
    out = Path(args.output)
    items = [(d, str(root / d), str(out / d)) for d in drives]
    bar = _progress(args, len(items), unit="drive")
    done = {}
    try:
        for chunk, res in run_chunks(job, make_chunks(items, drives, 1), workers=min(workers, len(items)),
                                     scheduler=args.scheduler,
                                     on_done=(lambda c: bar.update(len(c))) if bar else None):
            done[chunk.index] = res
    finally:
        if bar is not None:
            bar.close()
    outcomes = [o for i in sorted(done) for o in done[i]]
    for o in outcomes:
        for name, msg in o.failures:
            print(f"stereoloc: {o.drive}: pair failed: {name}: {msg}", file=sys.stderr)
        if o.error:
            print(f"stereoloc: drive failed: {o.drive}: {o.error}", file=sys.stderr)
        else:
            print(f"{o.drive}: {o.summary}")
    bad = [o.drive for o in outcomes if o.code != 0]
    n_failed = sum(1 for o in outcomes if o.error)
    print(f"mapped {len(outcomes) - n_failed} of {len(outcomes)} drives into {out}/"
          + (f"; not clean: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


def run(args) -> int:
    if args.sequences:
        return _run_sequences(args)
    code, summary, failures = map_drive(args)
    for name, msg in failures:
        print(f"stereoloc: pair failed: {name}: {msg}", file=sys.stderr)
    print(summary)
    return code


def _build_and_write(args, rig, names, fixes_per_pair, pairs, odometry, origin) -> str:
    from ..io import mapfiles as mf
    import dataclasses

    from ..mapping import MapOptions, build_map, range_scale_sigma
    from ..plots.map import map_figure

    opts = MapOptions(method=args.solver)
    # the rig file's calibration σ (focal length, baseline) is part of the drive's scale σ
    opts = dataclasses.replace(opts, graph=dataclasses.replace(
        opts.graph, odometry_sigma_m=args.odometry_sigma_m, odometry_sigma_rel=args.odometry_sigma_rel,
        odometry_sigma_deg=args.odometry_sigma_deg, range_scale_sigma=range_scale_sigma(rig)))
    tmap = build_map(pairs, odometry=odometry, options=opts, names=names)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    all_fixes, tree_ids = [], []
    for fixes, lut in zip(fixes_per_pair, tmap.tree_of_fix):
        for k, f in enumerate(fixes):
            all_fixes.append(f)
            tree_ids.append(lut.get(k, -1))
    mf.write_trees(out / "trees.csv", tmap.trees)
    mf.write_trajectory(out / "trajectory.csv", tmap.trajectory)
    mf.write_observations(out / "observations.csv", all_fixes, tree_ids)
    mf.write_rows_json(out / "rows.json", _rows_doc(tmap, names))
    mf.write_trees_geojson(out / "trees.geojson", tmap.trees, origin=origin)
    mf.write_map_png(out / "map.png", map_figure(tmap.trees, tmap.trajectory, tmap.rows))
    n_ok = sum(t.status == "ok" for t in tmap.trees)
    inv = tmap.inventory
    per_row = ", ".join(f"{k} {v['count']}" for k, v in inv["rows"].items())
    dm = inv["all"]["diameter_mean_m"]
    diam = f"; diameter mean {dm * 100:.1f} cm" if dm is not None else ""
    return (f"wrote {out}: trees.csv ({len(tmap.trees)} trees: {n_ok} ok, {len(tmap.trees) - n_ok} tentative"
            f"{'; ' + per_row if per_row else ''}{diam}), trajectory.csv ({len(names)} pairs), observations.csv "
            f"({len(all_fixes)} fixes), rows.json, trees.geojson, map.png")
