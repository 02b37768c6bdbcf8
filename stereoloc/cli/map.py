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

Writes in OUTDIR: trees.csv, trajectory.csv, observations.csv, rows.json, trees.geojson, map.png.
Exit status: 0 every pair processed, 1 some pairs failed (each reported), 2 a file-level fault.
See docs/mapping.md."""

EPILOG = """\
Examples:
  stereoloc sim sequence --size 640x360 --frames 20 --step-m 0.30:0.35 -o drive
  stereoloc map --rig drive/rig.yaml --pairs drive/pairs --boxes drive/boxes -o drive-map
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
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _bag_sources(args):
    from ..errors import ValidationError

    if not (args.left_topic and args.right_topic):
        raise ValidationError("--bag needs --left-topic and --right-topic", field="--left-topic")
    try:
        from ..io.bags import iter_bag_pairs
    except ImportError:
        from ..errors import StereolocError

        raise StereolocError("reading bags needs stereoloc.io.bags, which this installation lacks",
                             source=args.bag, field="--bag") from None
    for bp in iter_bag_pairs(args.bag, args.left_topic, args.right_topic, max_skew_ms=args.max_skew_ms):
        yield f"{bp.name}_left.png", (lambda bp=bp: (bp.left, bp.right, None))


def _sources(args):
    """``(name, load)`` per pair in time order; ``load()`` -> ``(left, right, left_path or None)``."""
    from .locate import _batch_items, _video_frames

    if args.bag:
        return _bag_sources(args)
    ns = argparse.Namespace(left=None, right=None, pairs=args.pairs, sbs=args.sbs)
    items = _batch_items(ns)
    if items is None:                       # a side-by-side video, decoded frame by frame
        return ((name, (lambda l=left, r=right: (l, r, None))) for name, left, right in _video_frames(args.sbs))
    return ((name, (lambda lp=lp, rp=rp: _load_item(lp, rp))) for name, lp, rp in items)


def _load_item(lp, rp):
    from ..io.images import read_image
    from ..io.pairs import split_sbs

    if rp is None:
        left, right = split_sbs(read_image(lp))
        return left, right, None
    return read_image(lp), read_image(rp), Path(lp)


def _boxes_for(args, boxes_path, name, left, left_path, rig):
    from ..errors import StereolocError
    from .locate import _box_file_for, _read_box_file

    stem = Path(name).stem
    bfile = _box_file_for(boxes_path, stem)
    if bfile is None and stem.endswith("_left"):
        bfile = _box_file_for(boxes_path, stem[:-5])
    if bfile is None:
        raise StereolocError(f"no box file named {stem}.xml/.txt/.json/.csv", source=boxes_path)
    return _read_box_file(bfile, left, left_path,
                          check_size=(left.shape[1], left.shape[0]) == rig.image_size.as_tuple())


def _odometry(path, names):
    """Per pair the relative motion from the previous pair (None where unknown)."""
    from ..io.mapfiles import read_odometry
    from ..tracking.motion import relative

    import math

    table = read_odometry(path)

    def look(name):
        stem = Path(name).stem
        for k in (name, stem, stem[:-5] if stem.endswith("_left") else None):
            if k and k in table:
                x, z, h = table[k]
                return (x, z, math.radians(h))
        return None

    poses = [look(n) for n in names]
    return [None if i == 0 or a is None or b is None else relative(a, b)
            for i, (a, b) in enumerate(zip([None] + poses[:-1], poses))]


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


def run(args) -> int:
    from ..errors import StereolocError, ValidationError
    from ..io.rigfiles import load_rig
    from ..localisation import LocateOptions, locate_pair
    from ..rectification import rectify
    from ..tracking import observations_from_fixes
    from .locate import _mount, parse_classes

    if sum(bool(getattr(args, m)) for m in ("pairs", "sbs", "bag")) != 1:
        raise ValidationError("give exactly one of --pairs, --sbs or --bag", field="--pairs")
    if args.boxes and args.detector:
        raise ValidationError("give --boxes or --detector, not both", field="--detector")
    origin = None
    if args.origin:
        from ..io.mapfiles import parse_origin

        origin = parse_origin(args.origin)
    rig = load_rig(args.rig)
    mount = _mount(args, rig)
    opts = LocateOptions(**({"box_sigma_px": args.box_sigma_px} if args.box_sigma_px is not None else {}))
    boxes_path = Path(args.boxes) if args.boxes else None
    if boxes_path is not None and not boxes_path.is_dir():
        raise StereolocError("must be a folder with one box file per left image", source=boxes_path,
                             field="--boxes")
    if args.odometry and not Path(args.odometry).is_file():
        raise StereolocError("no such file", source=args.odometry, field="--odometry")
    detector = None
    if boxes_path is None:
        from ..detectors import load_detector

        detector = load_detector(args.detector or "stereo", rig=rig, conf=args.conf, iou=args.iou,
                                 classes=parse_classes(args.classes), layout=args.layout)
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        progress = tqdm(unit="pair", desc="map", file=sys.stderr, disable=None, leave=False)
    rect = rectify(rig)
    names, fixes_per_pair, pairs, failures = [], [], [], []
    for i, (name, load) in enumerate(_sources(args)):
        names.append(name)
        fixes = []
        try:
            left, right, left_path = load()
            dets = (_boxes_for(args, boxes_path, name, left, left_path, rig) if boxes_path is not None
                    else list(detector.detect_pair(left, right)))
            fixes = locate_pair(rig, left, right, dets, ground=args.ground, rect=rect, image_name=name,
                                mount=mount, options=opts)
            pairs.append(observations_from_fixes(i, name, fixes, focal_px=rect.fx_px,
                                                 box_sigma_px=opts.box_sigma_px))
        except StereolocError as e:
            failures.append((name, str(e)))
            pairs.append(None)
            print(f"stereoloc: pair failed: {name}: {e}", file=sys.stderr)
        fixes_per_pair.append(fixes)
        if progress is not None:
            progress.update(1)
    if progress is not None:
        progress.close()
    if not names:
        raise StereolocError("the drive has no pairs", source=args.pairs or args.sbs or args.bag)
    odometry = _odometry(args.odometry, names) if args.odometry else None
    return _build_and_write(args, rig, names, fixes_per_pair, pairs, odometry, origin, failures)


def _build_and_write(args, rig, names, fixes_per_pair, pairs, odometry, origin, failures) -> int:
    from ..io import mapfiles as mf
    import dataclasses

    from ..mapping import MapOptions, build_map
    from ..plots.map import map_figure

    opts = MapOptions(method=args.solver)
    opts = dataclasses.replace(opts, graph=dataclasses.replace(
        opts.graph, odometry_sigma_m=args.odometry_sigma_m, odometry_sigma_rel=args.odometry_sigma_rel,
        odometry_sigma_deg=args.odometry_sigma_deg))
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
    print(f"wrote {out}: trees.csv ({len(tmap.trees)} trees: {n_ok} ok, {len(tmap.trees) - n_ok} tentative"
          f"{'; ' + per_row if per_row else ''}{diam}), trajectory.csv ({len(names)} pairs), observations.csv "
          f"({len(all_fixes)} fixes), rows.json, trees.geojson, map.png")
    if failures:
        print(f"stereoloc: {len(failures)} of {len(names)} pairs failed", file=sys.stderr)
        return 1
    return 0
