"""``stereoloc navline``: tree-row lines and the navigation centre line from located trunks."""
from __future__ import annotations

import argparse

HELP = "fit the tree rows and the navigation centre line (heading, offset) from trunks.csv"

DESCRIPTION = """\
Split the trunks of trunks.csv (from `stereoloc locate`) into the left and right tree row, fit
a line to each, and take their angle bisector as the navigation centre line.

  --method ground (default)  works in metres on the ground frame G: trunk axes
                             (axis_x_m, axis_z_m; the contact points x_m, z_m when no size is
                             known) -> heading_deg (> 0: camera turned right of the rows),
                             offset_m (> 0: camera right of the centre line), spacing_m.
  --method image             the seed's image-plane method on the box bottom-midpoints
                             (u_px, v_px): row and centre lines in pixels.
  --method mono --rig R      the bottom-midpoints put on a flat ground with the rig's left
                             camera and mount (no stereo), then as the ground method.

Rows of trunks.csv whose status is not ok are skipped and counted. With several images in
trunks.csv, --poses poses.csv (frame, yaw_deg, offset_m[, forward_m, time_s, image]; the
camera's pose in the alley or any odometry frame) pools all frames' trunks into the newest
frame; without it each image gets its own result. --truth-points marked.csv (row,u_px,v_px;
row = left/right) compares the image row lines with lines through hand-marked root points
(correct below 4 degrees, the seed's criterion).
"""

EPILOG = """\
Example: stereoloc navline --trunks trunks.csv -o nav.json --ransac --parallel
         stereoloc navline --trunks trunks.csv --method image --image left.png \\
             --annotate nav.png -o nav.json --truth-points marked.csv
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("navline", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trunks", required=True, metavar="TRUNKS",
                   help="trunks.csv, .json or .parquet from `stereoloc locate`")
    p.add_argument("--method", choices=("ground", "image", "mono"), default="ground",
                   help="ground: metres in G (default); image: the seed's pixel method; mono: "
                        "bottom-midpoints on a flat ground (needs --rig)")
    p.add_argument("--rig", metavar="RIG", help="rig file with a mount (for --method mono)")
    p.add_argument("-o", "--output", required=True, metavar="NAV.json", help="result JSON")
    p.add_argument("--image", metavar="LEFT.png", help="the original left image (for --annotate)")
    p.add_argument("--annotate", metavar="OUT.png",
                   help="draw rows (blue) and centre line (red) on --image; without an image "
                        "(ground method) a top view of the ground")
    p.add_argument("--truth-points", metavar="MARKED.csv",
                   help="hand-marked root points row,u_px,v_px to compare the image lines with")
    p.add_argument("--classify", choices=("side", "kmeans", "reference"), default=None,
                   help="row split: side of the camera (ground/mono default), 2-means on the "
                        "lateral coordinate (image default) or the seed's reference point + "
                        "threshold")
    p.add_argument("--reference-m", type=float, metavar="M",
                   help="--classify reference, ground/mono: the reference point's lateral "
                        "coordinate x, metres; default: the leftmost point")
    p.add_argument("--reference-px", type=float, metavar="PX",
                   help="--classify reference, image: the reference point's u, pixels; default: "
                        "the leftmost point")
    p.add_argument("--threshold-m", type=float, metavar="M",
                   help="--classify reference, ground/mono: lateral threshold from the reference "
                        "point, metres; default: half the row spacing when known, else half the "
                        "lateral range")
    p.add_argument("--threshold-px", type=float, metavar="PX",
                   help="--classify reference, image: lateral threshold from the reference point, "
                        "pixels; default: half the points' u range")
    # the spellings before 0.2.0: their unit is the method's (m for ground/mono, px for image)
    p.add_argument("--reference", type=float, metavar="X",
                   help="old spelling of --reference-m / --reference-px (the method's unit); "
                        "still works")
    p.add_argument("--threshold", type=float, metavar="T",
                   help="old spelling of --threshold-m / --threshold-px (the method's unit); "
                        "still works")
    p.add_argument("--no-refine", action="store_true",
                   help="keep the first split (no k-lines reassignment to the nearer row): the "
                        "seed's algorithm exactly")
    p.add_argument("--ransac", action="store_true", help="fit each row with RANSAC")
    p.add_argument("--inlier-m", type=float, default=0.25, metavar="M",
                   help="RANSAC inlier threshold on the ground, metres (default 0.25)")
    p.add_argument("--inlier-px", type=float, default=8.0, metavar="PX",
                   help="RANSAC inlier threshold in the image, pixels (default 8)")
    p.add_argument("--parallel", action="store_true", help="fit the two rows as parallel lines")
    p.add_argument("--row-spacing-m", type=float, metavar="S",
                   help="known row spacing (implies --parallel; with one row visible the "
                        "centre line is that row shifted by S/2)")
    p.add_argument("--poses", metavar="POSES.csv",
                   help="per-frame camera poses to accumulate trunks over several frames")
    p.add_argument("--min-points", type=int, default=2, metavar="N",
                   help="fewest points per row (default 2)")
    return p


def _positive(value, flag):
    from ..errors import ValidationError

    if value is not None and not (value > 0):
        raise ValidationError(f"must be > 0, got {value}", field=flag)


def run(args) -> int:
    import numpy as np

    from ..errors import ValidationError
    from ..io.jsonio import write_json
    from ..io import navfiles

    _check_args(args)
    table = navfiles.read_trunk_points(args.trunks)
    if args.method == "mono":
        table = _on_flat_ground(table, args.rig)
    image = None
    if args.image:
        from ..io.images import read_image

        image = read_image(args.image)
    marked = navfiles.read_marked_points(args.truth_points) if args.truth_points else None

    params = {"method": args.method, "classify": args.classify, "reference": args.reference,
              "threshold": args.threshold, "ransac": bool(args.ransac),
              "inlier_m": args.inlier_m if args.method != "image" else None,
              "inlier_px": args.inlier_px if args.method == "image" else None,
              "parallel": bool(args.parallel or args.row_spacing_m is not None),
              "row_spacing_m": args.row_spacing_m, "min_points": args.min_points,
              "refine": not args.no_refine}
    out = {"schema": "stereoloc.navline/1", "trunks": str(args.trunks), "rig": args.rig,
           "n_rows": table.n_rows, "n_skipped": table.n_skipped,
           "skipped": dict(table.skipped), "params": params}

    groups = table.by_image()
    if args.poses:
        if args.method == "image":
            raise ValidationError("accumulating over frames needs --method ground", field="--poses")
        pooled, nav, result = _pooled(args, groups, navfiles)
        out.update(result)
        results = [(pooled, nav)]
    elif len(groups) <= 1:
        g = groups[0] if groups else navfiles.TrunkGroup("", np.zeros((0, 2)), np.zeros((0, 2)),
                                                         np.zeros(0, int), "axis")
        nav = _solve(args, g)
        out.update(_result(nav, g, marked=marked))
        results = [(g, nav)]
    else:
        out["images"] = []
        results = []
        for g in groups:
            nav = _solve(args, g)
            out["images"].append(_result(nav, g, marked=marked))
            results.append((g, nav))
        out["status"] = "ok" if all(n.ok for _, n in results) else "partial"

    write_json(args.output, out)
    if args.annotate:
        _annotate(args, image, results[-1], marked)
    _print_summary(args, table, results)
    statuses = [n.status for _, n in results]
    return 0 if all(s == "ok" for s in statuses) else 1


def _check_args(args) -> None:
    """Option checks that need no file; fills in the default ``--classify``."""
    from ..errors import ValidationError

    _unit_flags(args)
    for flag, v in (("--inlier-m", args.inlier_m), ("--inlier-px", args.inlier_px),
                    ("--row-spacing-m", args.row_spacing_m), (args.threshold_flag, args.threshold)):
        _positive(v, flag)
    if args.min_points < 2:
        raise ValidationError(f"must be >= 2, got {args.min_points}", field="--min-points")
    if args.method == "mono" and not args.rig:
        raise ValidationError("puts pixels on the ground with a camera: give --rig", field="--method mono")
    if args.method == "image" and args.row_spacing_m is not None:
        raise ValidationError("a row spacing in metres needs --method ground", field="--row-spacing-m")
    if args.annotate and args.method == "image" and not args.image:
        raise ValidationError("the image method draws on the image: give --image",
                              field="--annotate")
    if args.classify is None:
        args.classify = "kmeans" if args.method == "image" else "side"
    if args.classify == "side" and args.method == "image":
        raise ValidationError("the side of the camera needs ground positions; use kmeans or "
                              "reference with --method image", field="--classify")


def _unit_flags(args) -> None:
    """Resolve ``--reference[-m|-px]`` / ``--threshold[-m|-px]`` into ``args.reference`` and
    ``args.threshold`` in the method's unit (m for ground and mono, px for image); the old
    unit-less spellings keep meaning the method's unit."""
    from ..errors import ValidationError

    unit, other = ("px", "m") if args.method == "image" else ("m", "px")
    for name in ("reference", "threshold"):
        old = getattr(args, name)
        mine, wrong = getattr(args, f"{name}_{unit}"), getattr(args, f"{name}_{other}")
        if wrong is not None:
            raise ValidationError(f"is for --method {'image' if other == 'px' else 'ground or mono'}; "
                                  f"with --method {args.method} give --{name}-{unit}",
                                  field=f"--{name}-{other}")
        if old is not None and mine is not None:
            raise ValidationError(f"give one of --{name} (old spelling) and --{name}-{unit}",
                                  field=f"--{name}")
        setattr(args, f"{name}_flag", f"--{name}" if old is not None else f"--{name}-{unit}")
        setattr(args, name, mine if mine is not None else old)


def _on_flat_ground(table, rig_path):
    """``table`` with its ground points replaced by the bottom-midpoints on the mount's ground."""
    from .. import ground
    from ..errors import ValidationError
    from ..io.rig import load_rig

    rig = load_rig(rig_path)
    if rig.mount is None:
        raise ValidationError("the rig has no mount (height, pitch, roll): mono needs one",
                              source=rig_path, field="mount")
    return table.with_ground(ground.ground_from_pixels(table.uv_px, rig.left,
                                                       rig.mount.T_G_cam()), "mono")


def _ground_options(args) -> dict:
    return {"classify": args.classify, "reference_m": args.reference,
            "threshold_m": args.threshold, "ransac_m": args.inlier_m if args.ransac else None,
            "parallel": args.parallel, "row_spacing_m": args.row_spacing_m,
            "min_points": args.min_points, "refine": not args.no_refine}


def _solve(args, group):
    from .. import navline as nl

    if args.method == "image":
        return nl.navline_image(group.uv_px, classify=args.classify,
                                reference_px=args.reference, threshold_px=args.threshold,
                                ransac_px=args.inlier_px if args.ransac else None,
                                parallel=args.parallel, min_points=args.min_points,
                                refine=not args.no_refine)
    return nl.navline_ground(group.xz_m, **_ground_options(args))


def _pooled(args, groups, navfiles):
    """All frames' trunks pooled into the newest frame by their poses: the pooled group, its
    NavLine and its JSON record (with each frame's heading and offset)."""
    import numpy as np

    from .. import navline as nl
    from ..errors import ValidationError

    poses = navfiles.read_poses(args.poses)
    T2_common_G = []          # per frame: its ground frame G -> the poses' common frame
    for g in groups:
        T2_common_frame = poses.T2_for(g.image)
        if T2_common_frame is None:
            raise ValidationError(f"no pose for image {g.image!r}", field="frame").with_source(args.poses)
        T2_common_G.append(T2_common_frame)
    fit = nl.navline_pooled([g.xz_m for g in groups], T2_common_G,
                            order_keys=[poses.order_of(g.image) for g in groups],
                            **_ground_options(args))
    used = [groups[i] for i in fit.order]
    # image points only for the newest frame's trunks: the one image they can be drawn on
    uv = np.concatenate([g.uv_px if k == len(used) - 1 else np.full((len(g), 2), np.nan)
                         for k, g in enumerate(used)]) if used else np.zeros((0, 2))
    pooled = navfiles.TrunkGroup(used[-1].image if used else "", uv, fit.points_xz_m,
                                 np.concatenate([g.det_id for g in used]) if used
                                 else np.zeros(0, int), "pooled")
    result = _result(fit.nav, pooled, marked=None)
    result["frames"] = [{"image": g.image, "n_points": int(n), "heading_deg": float(h),
                         "offset_m": float(o)}
                        for g, n, h, o in zip(used, fit.n_points, fit.heading_deg, fit.offset_m)]
    result["image"] = pooled.image
    result["n_frames"] = len(used)
    return pooled, fit.nav, result


def _annotate(args, image, last, marked) -> None:
    from .. import navline as nl
    from ..plots import navline as plots

    g, nav = last
    if image is not None:
        img_rows = nl.image_rows(nav, g.uv_px) if args.method != "image" else None
        plots.write_annotated(args.annotate, image, nav, uv_px=g.uv_px,
                              image_rows=img_rows, marked=marked)
    else:
        plots.write_top_view(args.annotate, nav, g.xz_m)


def _summary(nav) -> str:
    if nav.method == "ground" and nav.centre is not None:
        return (f"{nav.status}, heading {nav.heading_deg:+.2f} deg, offset "
                f"{nav.offset_m:+.3f} m, spacing {nav.spacing_m:.2f} m")
    text = f"{nav.status}, {nav.left.n_inliers} + {nav.right.n_inliers} points"
    if nav.centre is not None:
        text += f", centre line {nav.centre.angle_deg:+.1f} deg from vertical"
    return text


def _print_summary(args, table, results) -> None:
    skipped = f", {table.n_skipped} trunks skipped (status not ok)" if table.n_skipped else ""
    if len(results) == 1:
        print(f"wrote {args.output} ({_summary(results[0][1])}{skipped})")
    else:
        n_ok = sum(n.ok for _, n in results)
        print(f"wrote {args.output} ({len(results)} images, {n_ok} ok{skipped})")
    if args.annotate:
        print(f"wrote {args.annotate}")


def _result(nav, group, *, marked):
    """The JSON record of one NavLine (plus image lines and the truth comparison)."""
    from .. import navline as nl
    from ..naveval import compare_with_marked

    rec = {"image": group.image, "points": group.kind}
    rec.update(nav.to_dict())
    for side in ("left", "right"):
        row = getattr(nav, side)
        rec[side]["det_ids"] = [int(group.det_id[i]) for i in row.index[row.inliers]]
    if nav.method == "ground":
        rows = nl.image_rows(nav, group.uv_px)
        centre = (nl.bisector(rows["left"], rows["right"])
                  if rows["left"] is not None and rows["right"] is not None else None)
        rec["image_lines"] = {"left": None if rows["left"] is None else rows["left"].to_dict(),
                              "right": None if rows["right"] is None else rows["right"].to_dict(),
                              "centre": None if centre is None else centre.to_dict()}
    else:
        rows = {"left": nav.left.line, "right": nav.right.line}
    if marked is not None:
        rec["truth"] = compare_with_marked(rows, marked)
    return rec
