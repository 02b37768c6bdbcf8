"""Calibrate a stereo rig from chessboard pairs with the Python API.

    python examples/calibrate.py                       # simulated views, compared with the truth
    python examples/calibrate.py --views shots/ --board-file seed_8x12_40mm -o rig.yaml

With no --views, it renders calibration views of the seed's 8x12-square, 40 mm board with the
simulator's example rig (640x360, so it takes seconds) into a temporary folder (or --workdir),
calibrates from them and prints the recovered parameters next to the true ones.

Stages used: stereoloc.sim.calibration_views -> stereoloc.corners.detect_corners / pair_corners
-> stereoloc.calibration.calibrate_stereo -> stereoloc.io.calibreport (rig + report files).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from stereoloc.calibration import calibrate_stereo
from stereoloc.corners import detect_corners, pair_corners
from stereoloc.errors import StereolocError
from stereoloc.io.boardfiles import load_board
from stereoloc.io.calibreport import save_calibrated_rig, write_calibration_report
from stereoloc.io.images import read_image, write_image
from stereoloc.io.pairs import find_pairs


def render_views(folder: Path, board, n_views: int):
    """Simulated calibration views (leftNN.png / rightNN.png) and the true rig."""
    from stereoloc.sim import calibration_views, example_rig

    rig = example_rig().scaled((640, 360))
    views = calibration_views(rig, board, n_views, seed=1, supersample=1)
    for k, v in enumerate(views, 1):
        write_image(folder / f"left{k:02d}.png", v.left)
        write_image(folder / f"right{k:02d}.png", v.right)
    print(f"rendered {len(views)} calibration views of {board.describe()} into {folder}/")
    return rig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", help="folder of left/right board images (default: render them)")
    ap.add_argument("--board-file", default="seed_8x12_40mm", help="board YAML or shipped board name")
    ap.add_argument("--n-views", type=int, default=8, help="views to render when --views is not given")
    ap.add_argument("--workdir", help="folder for rendered views and outputs (default: a temporary one)")
    ap.add_argument("-o", "--output", help="rig file to write (default: WORKDIR/rig.yaml)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="stereoloc-calib-") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        board = load_board(args.board_file)
        true_rig = None
        views_dir = Path(args.views) if args.views else work / "views"
        if not args.views:
            views_dir.mkdir(exist_ok=True)
            true_rig = render_views(views_dir, board, args.n_views)

        pairs = find_pairs(views_dir)
        corner_pairs = []
        for left_path, right_path in pairs.pairs:
            left = detect_corners(read_image(left_path, grayscale=True), board)
            right = detect_corners(read_image(right_path, grayscale=True), board)
            corner_pairs.append(pair_corners(left, right, board, left_name=left_path.name,
                                             right_name=right_path.name))
        found = sum(p.left.found and p.right.found for p in corner_pairs)
        print(f"board found in both images of {found} of {len(corner_pairs)} pairs")

        cal = calibrate_stereo(corner_pairs, board)     # distortion model chosen by cross-validation
        q = cal.quality
        print(f"calibrated from {q.views_used} pairs ({len(cal.rejected)} left out), "
              f"distortion model {cal.distortion}")
        print(f"RMS stereo {q.rms_stereo_px:.3f} px, epipolar {q.epipolar_rms_px:.3f} px, "
              f"square size measured {1000 * q.square_size_measured_m:.2f} mm "
              f"(given {1000 * q.square_size_given_m:.2f} mm)")
        print(f"verdict: {q.verdict}")
        for reason in q.reasons:
            print(f"  - {reason}")

        est = cal.rig
        if true_rig is not None:
            print("parameter      true      calibrated")
            for name, t, e in (("left fx px", true_rig.left.fx_px, est.left.fx_px),
                               ("left cx px", true_rig.left.cx_px, est.left.cx_px),
                               ("right fx px", true_rig.right.fx_px, est.right.fx_px),
                               ("baseline mm", 1000 * true_rig.baseline_m, 1000 * est.baseline_m)):
                print(f"{name:12s} {t:9.2f} {e:12.2f}")

        out = Path(args.output) if args.output else work / "rig.yaml"
        save_calibrated_rig(cal, out)
        written = write_calibration_report(cal, out.parent / f"{out.stem}_report", figures=False)
        print(f"wrote {out} and {', '.join(p.name for p in written)}")
    if not args.workdir and not (args.views and args.output):
        print("(the temporary folder is removed on exit; give --workdir DIR to keep the files)")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StereolocError as e:          # a user's mistake: one line, exit 2
        print(f"calibrate.py: error: {e}", file=sys.stderr)
        sys.exit(2)
