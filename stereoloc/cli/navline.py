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
    p.add_argument("--reference", type=float, metavar="X",
                   help="lateral coordinate of the reference point (u_px, or metres across the "
                        "rows); default: the leftmost point")
    p.add_argument("--threshold", type=float, metavar="T",
                   help="reference threshold (px or m); default: half the row spacing when "
                        "known, else half the lateral range")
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

    from .. import navline as nl
    from ..errors import ValidationError
    from ..io.jsonio import write_json
    from ..io import navfiles

    for flag, v in (("--inlier-m", args.inlier_m), ("--inlier-px", args.inlier_px),
                    ("--row-spacing-m", args.row_spacing_m), ("--threshold", args.threshold)):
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
    from ..io.trunks import csv_view

    with csv_view(args.trunks) as trunks_path:          # Parquet -> a CSV copy for the reader
        table = navfiles.read_trunk_points(trunks_path)
    if args.method == "mono":
        from ..io.rigfiles import load_rig

        rig = load_rig(args.rig)
        if rig.mount is None:
            raise ValidationError("the rig has no mount (height, pitch, roll): mono needs one",
                                  source=args.rig, field="mount")
        table = table.with_ground(nl.ground_from_pixels(table.uv_px, rig.left,
                                                        rig.mount.T_ground_cam()), "mono")
    image = None
    if args.image:
        from ..io.images import read_image

        image = read_image(args.image)
    marked = navfiles.read_marked_points(args.truth_points) if args.truth_points else None

    def solve(group):
        if args.method == "image":
            return nl.navline_image(group.uv_px, classify=args.classify,
                                    reference_px=args.reference, threshold_px=args.threshold,
                                    ransac_px=args.inlier_px if args.ransac else None,
                                    parallel=args.parallel, min_points=args.min_points,
                                    refine=not args.no_refine)
        return nl.navline_ground(group.xz_m, classify=args.classify, reference_m=args.reference,
                                 threshold_m=args.threshold,
                                 ransac_m=args.inlier_m if args.ransac else None,
                                 parallel=args.parallel, row_spacing_m=args.row_spacing_m,
                                 min_points=args.min_points, refine=not args.no_refine)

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
        poses = navfiles.read_poses(args.poses)
        T2s, used = [], []
        for g in groups:
            T2 = poses.T2_for(g.image)
            if T2 is None:
                raise ValidationError(f"no pose for image {g.image!r}", field="frame").with_source(args.poses)
            T2s.append(T2)
            used.append(g)
        order = np.argsort([poses.order_of(g.image) for g in used], kind="stable")
        used = [used[i] for i in order]
        T2s = [T2s[i] for i in order]
        pooled_xz, frame_idx = nl.pool_frames([g.xz_m for g in used], T2s)
        # image points only for the newest frame's trunks: the one image they can be drawn on
        uv = np.concatenate([g.uv_px if k == len(used) - 1 else np.full((len(g), 2), np.nan)
                             for k, g in enumerate(used)]) if used else np.zeros((0, 2))
        pooled = navfiles.TrunkGroup(used[-1].image if used else "", uv, pooled_xz,
                                     np.concatenate([g.det_id for g in used]) if used
                                     else np.zeros(0, int), "pooled")
        nav = solve(pooled)
        result = _result(nav, pooled, marked=None)
        result["frames"] = []
        T_new = T2s[-1] if T2s else np.eye(3)
        for k, (g, T2) in enumerate(zip(used, T2s)):
            item = {"image": g.image, "n_points": int(np.count_nonzero(frame_idx == k)),
                    "heading_deg": float("nan"), "offset_m": float("nan")}
            if nav.centre is not None:
                M = np.linalg.inv(T2) @ T_new      # newest frame's G -> this frame's G
                c = nav.centre.transformed(M[:2, :2], M[:2, 2])
                item["heading_deg"], item["offset_m"] = nl.heading_offset(c)
            result["frames"].append(item)
        result["image"] = pooled.image
        out.update(result)
        out["n_frames"] = len(used)
        results = [(pooled, nav)]
    elif len(groups) <= 1:
        g = groups[0] if groups else navfiles.TrunkGroup("", np.zeros((0, 2)), np.zeros((0, 2)),
                                                         np.zeros(0, int), "axis")
        nav = solve(g)
        out.update(_result(nav, g, marked=marked))
        results = [(g, nav)]
    else:
        out["images"] = []
        results = []
        for g in groups:
            nav = solve(g)
            out["images"].append(_result(nav, g, marked=marked))
            results.append((g, nav))
        out["status"] = "ok" if all(n.ok for _, n in results) else "partial"

    write_json(args.output, out)
    if args.annotate:
        from ..plots import navline as plots

        g, nav = results[-1]
        if image is not None:
            img_rows = _image_rows(nav, g) if args.method != "image" else None
            plots.write_annotated(args.annotate, image, nav, uv_px=g.uv_px,
                                  image_rows=img_rows, marked=marked)
        else:
            plots.write_top_view(args.annotate, nav, g.xz_m)

    def summary(nav):
        if nav.method == "ground" and nav.centre is not None:
            return (f"{nav.status}, heading {nav.heading_deg:+.2f} deg, offset "
                    f"{nav.offset_m:+.3f} m, spacing {nav.spacing_m:.2f} m")
        text = f"{nav.status}, {nav.left.n_inliers} + {nav.right.n_inliers} points"
        if nav.centre is not None:
            text += f", centre line {nav.centre.angle_deg:+.1f} deg from vertical"
        return text

    skipped = f", {table.n_skipped} trunks skipped (status not ok)" if table.n_skipped else ""
    if len(results) == 1:
        print(f"wrote {args.output} ({summary(results[0][1])}{skipped})")
    else:
        n_ok = sum(n.ok for _, n in results)
        print(f"wrote {args.output} ({len(results)} images, {n_ok} ok{skipped})")
    if args.annotate:
        print(f"wrote {args.annotate}")
    statuses = [n.status for _, n in results]
    return 0 if all(s == "ok" for s in statuses) else 1


def _image_rows(nav, group):
    """Image lines through the (u, v) of each ground row's inliers (None where unavailable)."""
    import numpy as np

    from .. import navline as nl

    rows = {}
    for row in (nav.left, nav.right):
        idx = row.index[row.inliers]
        uv = group.uv_px[idx] if len(idx) else np.zeros((0, 2))
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        rows[row.side] = nl.fit_line(uv, frame="image") if len(uv) >= 2 else None
    return rows


def _result(nav, group, *, marked):
    """The JSON record of one NavLine (plus image lines and the truth comparison)."""
    from .. import navline as nl

    rec = {"image": group.image, "points": group.kind}
    rec.update(nav.to_dict())
    for side in ("left", "right"):
        row = getattr(nav, side)
        rec[side]["det_ids"] = [int(group.det_id[i]) for i in row.index[row.inliers]]
    rows = None
    if nav.method == "ground":
        rows = _image_rows(nav, group)
        centre = (nl.bisector(rows["left"], rows["right"])
                  if rows["left"] is not None and rows["right"] is not None else None)
        rec["image_lines"] = {"left": None if rows["left"] is None else rows["left"].to_dict(),
                              "right": None if rows["right"] is None else rows["right"].to_dict(),
                              "centre": None if centre is None else centre.to_dict()}
    else:
        rows = {"left": nav.left.line, "right": nav.right.line}
    if marked is not None:
        rec["truth"] = _compare_truth(rows, marked)
    return rec


def _compare_truth(rows, marked):
    from .. import navline as nl

    out = {"criterion_deg": nl.SEED_CRITERION_DEG}
    truth_lines = {}
    for side in ("left", "right"):
        pts = marked.get(side)
        tl = nl.fit_line(pts, frame="image") if pts is not None and len(pts) >= 2 else None
        truth_lines[side] = tl
        line = rows.get(side)
        if tl is None:
            out[side] = {"status": "too_few_marked_points", "deviation_deg": None, "correct": None}
        elif line is None:
            out[side] = {"status": "no_row_line", "deviation_deg": None, "correct": False}
        else:
            dev = nl.deviation_deg(line, tl)
            out[side] = {"status": "ok", "deviation_deg": dev,
                         "correct": bool(dev < nl.SEED_CRITERION_DEG),
                         "marked_line": tl.to_dict()}
    if all(truth_lines[s] is not None and rows.get(s) is not None for s in ("left", "right")):
        c_alg = nl.bisector(rows["left"], rows["right"])
        c_true = nl.bisector(truth_lines["left"], truth_lines["right"])
        out["centre"] = {"deviation_deg": nl.deviation_deg(c_alg, c_true),
                         "marked_line": c_true.to_dict()}
    vals = [out[s]["correct"] for s in ("left", "right") if out[s]["correct"] is not None]
    out["all_correct"] = bool(vals) and all(vals)
    return out
