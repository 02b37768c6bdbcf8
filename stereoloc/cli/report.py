"""``stereoloc report``: positioning errors of measured trunks against laser ground truth."""
from __future__ import annotations

import argparse
import sys

HELP = "positioning-error tables of measured trunks against surveyed (laser) positions"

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
Where both sides give distance_m it is compared as given; otherwise distance = hypot(x, z)."""

EPILOG = """\
Example:
  stereoloc report --measured trunks.csv --truth truth.csv
  stereoloc report --measured trunks.csv --truth truth.yaml --match id --format latex -o errors.tex
  stereoloc report --measured trunks.csv --truth truth.csv --rig rig.yaml --plots report-plots"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("report", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--measured", required=True, metavar="FILE",
                   help="measured trunks: locate's CSV/JSON/Parquet, or a CSV with x_m, z_m[, id, image, distance_m]")
    p.add_argument("--truth", required=True, metavar="FILE",
                   help="surveyed trunks: CSV or YAML (docs/field-protocol.md)")
    p.add_argument("--match", choices=("position", "id"), default="position",
                   help="match by position in the ground frame (default) or by an id column on both sides")
    p.add_argument("--gate-m", type=float, default=0.5, metavar="M",
                   help="largest distance between a measurement and its trunk when matching by position "
                        "(default: 0.5)")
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
    from ..evaluation import evaluate, focal_baseline_from_rig
    from ..io.tables import format_from_suffix, format_report, read_measured, write_report
    from ..io.truth import read_truth

    rig = None
    if args.rig:
        from ..io.rigfiles import load_rig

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
    from ..io.trunks import csv_view

    with csv_view(args.measured) as measured_path:      # Parquet -> a CSV copy for read_measured
        measured = read_measured(measured_path)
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


def _pct(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.2f} %"


def _m(v) -> str:
    return "n/a" if v is None or v != v else f"{v:.3f} m"
