"""``stereoloc report``: positioning errors of measured trunks against laser ground truth."""
from __future__ import annotations

import argparse
import sys

HELP = "error tables of measured trunks (or a tree map) against surveyed positions"

DESCRIPTION = """\
Match measured trunk positions (the output of 'stereoloc locate', or any CSV with x_m, z_m and
optionally id, image, distance_m) to surveyed ones (a truth CSV or YAML, see
docs/field-protocol.md) and print the error tables: per trunk (measured and actual distance, x
and z, error in % of the actual value, absolute errors in m), a summary (mean = the papers'
"inaccuracy" row, median, max, RMSE, mean absolute error; matched / missed / false positives)
and errors per distance bin.

Matching is per image (or group) by an optimal one-to-one assignment in the ground frame with
a distance gate, or with --match id by an 'id' column on both sides (locate's det_id is a box
index, never a trunk id). Rows whose status is not ok are left out and counted by status.
Where both sides give distance_m it is compared as given; otherwise distance = hypot(x, z).

With --map trees.csv (the output of 'stereoloc map') instead of --measured, the truth is a
survey of tree positions (x_m, z_m or easting_m, northing_m; id optional): the map's ok trees
are matched to it by position (gate 0.25 m by default) and the report lists the error per
tree (dx, dz, distance, error/sigma), the missed, duplicated, mislocated and false trees, the
tree counts per row and a summary (RMS error, recall, precision, RMS error/sigma). --align
first fits the rigid 2D motion from the survey's frame into the map's (robust, iterated with
the matching), for a survey in another frame."""

EPILOG = """\
Example:
  stereoloc report --measured trunks.csv --truth truth.csv
  stereoloc report --measured trunks.csv --truth truth.yaml --match id --format latex -o errors.tex
  stereoloc report --measured trunks.csv --truth truth.csv --rig rig.yaml --plots report-plots
  stereoloc report --map map/trees.csv --truth trees_truth.csv
  stereoloc report --map map/trees.csv --truth rtk_survey.csv --align -o map_errors.md"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("report", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--measured", metavar="FILE",
                      help="measured trunks: locate's CSV/JSON/Parquet, or a CSV with x_m, z_m[, id, image, distance_m]")
    what.add_argument("--map", metavar="TREES_CSV",
                      help="a tree map: the trees.csv of 'stereoloc map' (then --truth is a survey of trees)")
    p.add_argument("--truth", required=True, metavar="FILE",
                   help="surveyed trunks: CSV or YAML (docs/field-protocol.md); with --map, a CSV of "
                        "tree positions")
    p.add_argument("--align", action="store_true",
                   help="with --map: fit the rigid 2D motion from the survey's frame into the map's first")
    p.add_argument("--survey-margin-m", type=float, metavar="M",
                   help="with --map: leave out surveyed trees farther than M from every map tree "
                        "(a survey of the whole block, a drive through part of it)")
    p.add_argument("--match", choices=("position", "id"), default="position",
                   help="match by position in the ground frame (default) or by an id column on both sides")
    p.add_argument("--gate-m", type=float, default=None, metavar="M",
                   help="largest distance between a measurement and its trunk when matching by position "
                        "(default: 0.5; with --map 0.25)")
    p.add_argument("--format", choices=("markdown", "csv", "latex", "json"), default=None,
                   help="output format (default: from the -o suffix .md/.csv/.tex/.json, else markdown)")
    p.add_argument("-o", "--output", metavar="FILE", help="write the report to FILE instead of printing it")
    p.add_argument("--plots", metavar="DIR", help="write PNG figures (error vs distance, top view) into DIR")
    p.add_argument("--rig", metavar="RIG",
                   help="rig file: adds the theoretical depth error sigma_Z = Z^2 sigma_d / (f B) and "
                        "gives the mount height for slant ranges")
    p.add_argument("--focal-px", type=float, metavar="PX",
                   help="rectified focal length for sigma_Z, when there is no rig file (with --baseline-m)")
    p.add_argument("--baseline-m", type=float, metavar="M", help="baseline for sigma_Z (with --focal-px)")
    p.add_argument("--sigma-disparity-px", type=float, default=0.25, metavar="PX",
                   help="disparity noise for sigma_Z (default: 0.25)")
    p.add_argument("--bin-m", type=float, default=1.0, metavar="M",
                   help="width of the distance bins (default: 1.0)")
    p.add_argument("--distance-kind", choices=("horizontal", "slant"),
                   help="how the truth's distance_m was measured, when the file does not say "
                        "(default: horizontal)")
    p.add_argument("--mount-height-m", type=float, metavar="M",
                   help="height of the left optical centre for slant ranges, when the truth file and "
                        "the rig give none")
    return p


def run(args) -> int:
    from ..errors import ValidationError

    if args.map:
        return _run_map(args)
    if args.align or args.survey_margin_m is not None:
        raise ValidationError("is for a tree map (give --map)",
                              field="--align" if args.align else "--survey-margin-m")
    if args.gate_m is None:
        args.gate_m = 0.5
    from ..evaluation import evaluate, focal_baseline_from_rig
    from ..io.tables import format_from_suffix, format_report, read_measured, write_report
    from ..io.truth import read_truth

    rig = None
    if args.rig:
        from ..io.rig import load_rig

        rig = load_rig(args.rig)
    focal_px = baseline_m = None
    if (args.focal_px is None) != (args.baseline_m is None):
        raise ValidationError("give both --focal-px and --baseline-m, or neither",
                              field="--focal-px" if args.focal_px is None else "--baseline-m")
    if args.focal_px is not None:
        if not (args.focal_px > 0 and args.baseline_m > 0):
            raise ValidationError("must be positive", field="--focal-px/--baseline-m")
        focal_px, baseline_m = args.focal_px, args.baseline_m
    elif rig is not None:
        focal_px, baseline_m = focal_baseline_from_rig(rig)
    if not args.sigma_disparity_px >= 0:
        raise ValidationError(f"must be >= 0, got {args.sigma_disparity_px}", field="--sigma-disparity-px")

    height = args.mount_height_m
    if height is None and rig is not None and rig.mount is not None:
        height = rig.mount.height_m
    truth = read_truth(args.truth, distance_kind=args.distance_kind, mount_height_m=height)
    for note in truth.notes:
        print(f"stereoloc: note: {note}", file=sys.stderr)
    if truth.skipped:
        print(f"stereoloc: note: {args.truth}: {truth.skipped} rows with labelled = false left out "
              f"({len(truth.trunks)} surveyed trunks)", file=sys.stderr)
    measured = read_measured(args.measured)
    report = evaluate(truth.trunks, measured, match_mode=args.match, gate_m=args.gate_m,
                      bin_m=args.bin_m, focal_px=focal_px, baseline_m=baseline_m,
                      sigma_disparity_px=args.sigma_disparity_px)

    fmt = args.format or (format_from_suffix(args.output) if args.output else None) or "markdown"
    s = report.summary
    if args.output:
        write_report(report, args.output, fmt)
        print(f"wrote {args.output} ({fmt}: {s['matched']} matched, {s['missed']} missed, "
              f"{s['false']} false positives)")
        print("mean error: distance {}, x {}, z {}; RMSE distance {}".format(
            _pct(s["mean_distance_error_pct"]), _pct(s["mean_x_error_pct"]),
            _pct(s["mean_z_error_pct"]), _m(s["rmse_distance_m"])))
    else:
        text = format_report(report, fmt)
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
    if args.plots:
        from ..plots.report import write_report_plots

        paths = write_report_plots(report, args.plots)
        # With the report on stdout, keep stdout clean for pipes: say it on stderr.
        print(f"wrote {len(paths)} plots to {args.plots} ({', '.join(p.name for p in paths)})",
              file=sys.stdout if args.output else sys.stderr)
    return 0


def _run_map(args) -> int:
    from ..errors import ValidationError
    from ..evaluation_map import DEFAULT_MAP_GATE_M, evaluate_map
    from ..io.mapreport import format_map_report, write_map_report
    from ..io.survey import read_survey_csv, read_trees_csv
    from ..io.tables import format_from_suffix

    for opt, default in (("match", "position"), ("plots", None), ("rig", None), ("focal_px", None),
                         ("baseline_m", None), ("distance_kind", None), ("mount_height_m", None)):
        if getattr(args, opt) != default:
            raise ValidationError("is for trunk reports (--measured), not for --map",
                                  field="--" + opt.replace("_", "-"))
    survey = read_survey_csv(args.truth)
    trees = read_trees_csv(args.map)
    report = evaluate_map(survey, trees, gate_m=DEFAULT_MAP_GATE_M if args.gate_m is None else args.gate_m,
                          align=args.align, survey_margin_m=args.survey_margin_m)
    a = report.alignment
    if a is not None and a.ambiguous:
        print(f"stereoloc: warning: {args.truth}: the alignment is ambiguous (another motion fits "
              f"{a.runner_up_inliers} trees with RMS {a.runner_up_rms_m:.3f} m, the chosen one {a.inliers} "
              f"with {a.rms_residual_m:.3f} m): a regular grid or one straight row cannot be aligned "
              "by shape; survey a few trees in the map frame", file=sys.stderr)
    fmt = args.format or (format_from_suffix(args.output) if args.output else None) or "markdown"
    s = report.summary
    if args.output:
        write_map_report(report, args.output, fmt)
        print(f"wrote {args.output} ({fmt}: {s['matched']} of {s['surveyed']} surveyed trees matched, "
              f"{s['missed']} missed, {s['duplicates']} duplicates, {s['false']} false trees)")
        print(f"RMS error {_m(s['rms_error_m'])}, RMS error/sigma "
              + ("n/a" if s["rms_err_over_sigma"] != s["rms_err_over_sigma"] else f"{s['rms_err_over_sigma']:.2f}")
              + (f"; survey aligned: {report.alignment.angle_deg:.3f} deg, "
                 f"({report.alignment.tx_m:.3f}, {report.alignment.tz_m:.3f}) m" if report.alignment else ""))
    else:
        text = format_map_report(report, fmt)
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
    return 0


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.2f} %"


def _m(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.3f} m"
