"""Positioning-error report of located trunks against surveyed positions, with the Python API.

    python examples/report.py                          # two simulated positions, exact truth
    python examples/report.py --measured trunks.csv --truth truth.csv [--rig rig.yaml] -o errors.md

With no --measured, it renders two orchard positions (example rig at 640x360), locates their
labelled boxes, takes the simulator's truth as the "laser survey" (what docs/field-protocol.md
says to measure: the front ground-contact point in the ground frame G), and prints the summary.
Everything stays in memory; only the report file is written (to a temporary folder or --workdir).

Stages used: stereoloc.localisation.locate_pair -> stereoloc.evaluation.evaluate (matching per
image by an optimal gated assignment, per-trunk errors, summary, distance bins) ->
stereoloc.io.tables.format_markdown / write_report. From files: stereoloc.io.tables.read_measured
and stereoloc.io.truth.read_truth.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from stereoloc.errors import StereolocError
from stereoloc.evaluation import MeasuredTrunk, TruthTrunk, evaluate, focal_baseline_from_rig
from stereoloc.io.tables import format_markdown, read_measured, write_report


def simulated(n_positions: int = 2):
    """Measured and surveyed trunks of rendered positions, and the rig."""
    from stereoloc.localisation import locate_pair
    from stereoloc.sim import CameraPose, OrchardParams, example_rig, orchard_scene, render_pair

    rig = example_rig().scaled((640, 360))
    truth, measured = [], []
    for k in range(1, n_positions + 1):
        image = f"pos{k}_left.png"
        pair = render_pair(rig, orchard_scene(OrchardParams(), seed=20 + k), CameraPose(height_m=1.0), seed=k)
        for t in pair.labelled_truth():
            truth.append(TruthTrunk(x_m=t.x_m, z_m=t.z_m, distance_m=t.distance_m, id=str(t.id), image=image))
        for f in locate_pair(pair.rig, pair.left, pair.right, pair.labelled_boxes(), image_name=image):
            measured.append(MeasuredTrunk(x_m=f.x_m, z_m=f.z_m, distance_m=f.distance_m, image=f.image,
                                          status=f.status, det_id=str(f.det_id), sigma_x_m=f.sigma_x_m,
                                          sigma_z_m=f.sigma_z_m, sigma_distance_m=f.sigma_distance_m))
    print(f"rendered and located {n_positions} positions: {len(measured)} boxes, {len(truth)} surveyed trunks")
    return truth, measured, pair.rig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--measured", help="locate's trunks.csv (or any CSV with x_m, z_m)")
    ap.add_argument("--truth", help="truth CSV or YAML (docs/field-protocol.md)")
    ap.add_argument("--rig", help="rig file: adds the theoretical depth error per distance bin")
    ap.add_argument("--workdir", help="folder for the report (default: temporary)")
    ap.add_argument("-o", "--output", help="report file: .md, .csv, .tex or .json (default: WORKDIR/errors.md)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="stereoloc-report-") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        if args.measured:
            from stereoloc.io.rig import load_rig
            from stereoloc.io.truth import read_truth

            if not args.truth:
                ap.error("--measured needs --truth")
            measured = read_measured(args.measured)
            truth = list(read_truth(args.truth).trunks)
            rig = load_rig(args.rig) if args.rig else None
        else:
            truth, measured, rig = simulated()
        focal_px, baseline_m = focal_baseline_from_rig(rig) if rig is not None else (None, None)

        report = evaluate(truth, measured, gate_m=0.5, focal_px=focal_px, baseline_m=baseline_m)
        s = report.summary
        print(f"matched {s['matched']}, missed {s['missed']}, false positives {s['false']}")
        print(f"mean distance error {s['mean_distance_error_pct']:.2f} % "
              f"(x {s['mean_x_error_pct']:.2f} %, z {s['mean_z_error_pct']:.2f} %), "
              f"RMSE distance {s['rmse_distance_m']:.3f} m")
        print("by distance:  from_m  to_m  matched  missed  mean_error_%")
        for b in report.bins:
            print(f"              {b.lo_m:6.1f} {b.hi_m:5.1f} {b.matched:8d} {b.missed:7d}  "
                  f"{b.mean_distance_error_pct:10.2f}")
        text = format_markdown(report)
        out = write_report(report, Path(args.output) if args.output else work / "errors.md")
        print(f"wrote {out} ({len(text.splitlines())} lines of Markdown tables)")
    if not args.workdir and not args.output:
        print("(the temporary folder is removed on exit; give --workdir DIR to keep the files)")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StereolocError as e:
        print(f"report.py: error: {e}", file=sys.stderr)
        sys.exit(2)
