"""``stereoloc calibrate``: calibrate a stereo rig from folders of board images."""
from __future__ import annotations

import argparse
import sys

from .boardopts import add_board_arguments, board_from_args

HELP = "calibrate a stereo rig from chessboard / ChArUco image pairs, with a quality report"

DESCRIPTION = """\
Calibrate a stereo rig from image pairs of a chessboard or ChArUco board.

Left and right images are paired by file name (left01/right01, 0_left/0_right, L/R
suffixes, or the same name in two folders); --sbs takes side-by-side frames instead.
Each camera is solved alone, then the stereo extrinsics with the intrinsics fixed, then
everything jointly. Views whose error is far above the others (median + 3 MAD) are left
out and reported. The rig is written as stereoloc YAML with a quality block; the report
folder gets report.md, report.json and figures (per-pair errors, coverage, view spread)
and a verdict with what to do about it. See docs/calibration.md.
"""

EPILOG = """\
Example:
  stereoloc calibrate --left shots/left --right shots/right \\
      --board-file seed_8x12_40mm -o calib/rig.yaml --report-dir calib/report
  stereoloc calibrate --left 'cap/*_left.png' --right 'cap/*_right.png' \\
      --board chessboard --board-size 9x6 --square-size-m 0.025 -o rig.yaml
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("calibrate", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("images")
    g.add_argument("--left", required=True, metavar="DIR|GLOB",
                   help="left images: a folder or a glob (with --sbs: the side-by-side frames)")
    g.add_argument("--right", metavar="DIR|GLOB", default=None,
                   help="right images: a folder or a glob (omit when both are in --left's folder)")
    g.add_argument("--sbs", action="store_true", help="--left holds side-by-side frames (left half | right half)")
    add_board_arguments(p)
    s = p.add_argument_group("solve")
    s.add_argument("--distortion", choices=("auto", "k1k2", "k1k2k3", "rational"), default="auto",
                   help="lens distortion model; auto compares them on held-out views (default auto)")
    s.add_argument("--refinement", choices=("auto", "detector", "subpix", "saddle"), default="auto",
                   help="corner refinement; auto compares them on held-out views (default auto)")
    s.add_argument("--depth-target-pct", type=float, default=0.5, metavar="PCT",
                   help="depth accuracy needed at 5 m from the calibration alone, %% (default 0.5); the "
                        "verdict says when 3 sigma of the calibration's depth error is above it")
    s.add_argument("--keep-all", action="store_true", help="do not reject outlier views")
    s.add_argument("--min-pairs", type=int, default=4, metavar="N",
                   help="fewest usable pairs to calibrate from (default 4, at least 4)")
    s.add_argument("--workers", type=int, default=None, metavar="N",
                   help="detection threads (default: up to 2)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", default="rig.yaml", metavar="RIG.yaml",
                   help="rig file to write (default rig.yaml)")
    o.add_argument("--report-dir", default=None, metavar="DIR",
                   help="report folder (default: <output name>_report next to the rig file)")
    o.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    o.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _images(spec: str):
    import glob
    from pathlib import Path

    from ..errors import FileFormatError
    from ..io.images import IMAGE_SUFFIXES

    p = Path(spec)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    else:
        files = sorted(Path(f) for f in glob.glob(spec) if Path(f).suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileFormatError("no images found", source=spec, field="--left")
    return files


def _print_result(cal, board) -> None:
    """What the solve found, for the terminal (warnings to stderr)."""
    from pathlib import Path

    for w in cal.warnings:
        print(f"warning: {w}", file=sys.stderr)
    outliers = [r for r, e in zip(cal.rejected, cal.rejected_error_px) if e == e]
    print(f"calibrated from {len(cal.views)} pairs ({len(outliers)} outliers left out), "
          f"distortion model {cal.distortion}")
    for r in outliers:
        print(f"  left out {Path(r.left).name} / {Path(r.right).name}: {r.reason}")
    if cal.corners_dropped:
        print(f"  left out {cal.corners_dropped} single misplaced corners")
    sq_rel = cal.square_size_measured_m / board.square_size_m - 1
    print(f"RMS left {cal.rms_left_px:.3f} px, right {cal.rms_right_px:.3f} px, stereo {cal.rms_stereo_px:.3f} px; "
          f"epipolar {cal.epipolar_rms_px:.3f} px")
    print(f"baseline {cal.rig.baseline_m * 1000:.2f} mm; square size measured {cal.square_size_measured_m * 1000:.3f} mm "
          f"(given {board.square_size_m * 1000:.3f} mm, {100 * sq_rel:+.2f} %)")
    if cal.refinement_scores:
        print(f"corner refinement {cal.refinement} (held-out RMS " + ", ".join(
            f"{k} {v:.3f} px" for k, v in cal.refinement_scores.items()) + ")")
    print(f"depth error from the calibration at {cal.depth_check_m:g} m: {cal.depth_std_pct:.2f} % (1 sigma)")
    print(f"verdict: {cal.verdict}")
    for r in cal.reasons:
        print(f"  - {r}")


def _sources(args):
    """The image pairs to read: names, left and right sources, their loaders, unpaired images."""
    from ..errors import ValidationError
    from ..io.images import read_image

    unpaired: list[str] = []
    if args.sbs:
        if args.right:
            raise ValidationError("--sbs takes only --left (side-by-side frames)", field="--right")
        from ..io.pairs import split_sbs

        frames = _images(args.left)
        names = [(f"{f}#left", f"{f}#right") for f in frames]

        def load_l(f):
            return split_sbs(read_image(f, grayscale=True))[0]

        def load_r(f):
            return split_sbs(read_image(f, grayscale=True))[1]

        src_l, src_r = frames, frames
    else:
        from ..io.pairs import find_pairs

        pl = find_pairs(args.left, args.right)
        unpaired = [str(u) for u in pl.unpaired]
        if not pl.pairs:
            where = args.left if not args.right or args.right == args.left else f"{args.left} and {args.right}"
            raise ValidationError("no left/right image pairs found (names such as left01/right01, "
                                  "0_left/0_right, or the same names in two folders)",
                                  source=where)
        src_l = [a for a, _ in pl.pairs]
        src_r = [b for _, b in pl.pairs]
        names = [(str(a), str(b)) for a, b in pl.pairs]

        def load_l(f):
            return read_image(f, grayscale=True)

        load_r = load_l

    return names, src_l, src_r, load_l, load_r, unpaired


def run(args) -> int:
    from pathlib import Path

    from ..calibration import calibrate_stereo
    from ..corners import detect_corners_many, pair_corners
    from ..errors import CalibrationError, StereolocError, ValidationError
    from ..io.calibreport import save_calibrated_rig, write_calibration_report

    board = board_from_args(args)
    if args.min_pairs < 4:
        raise ValidationError(f"must be at least 4, got {args.min_pairs}", field="--min-pairs")
    if not args.depth_target_pct > 0:
        raise ValidationError(f"must be a positive number, got {args.depth_target_pct}", field="--depth-target-pct")
    if args.workers is not None and args.workers < 1:
        raise ValidationError(f"must be at least 1, got {args.workers}", field="--workers")
    names, src_l, src_r, load_l, load_r, unpaired = _sources(args)
    print(f"found {len(names)} pairs" + (f" ({len(unpaired)} images without a partner)" if unpaired else ""))
    for u in unpaired:
        print(f"  unpaired: {u}")
    progress = False if args.no_progress else None
    det_l = detect_corners_many(src_l, board, load=load_l, workers=args.workers, progress=progress, desc="left")
    det_r = detect_corners_many(src_r, board, load=load_r, workers=args.workers, progress=progress, desc="right")

    pairs = []
    unreadable = []
    for (nl, nr), a, b in zip(names, det_l, det_r):
        bad = [e for e in (a, b) if isinstance(e, StereolocError)]
        if bad:
            for e in bad:
                unreadable.append(str(e))
            continue
        pairs.append(pair_corners(a, b, board, left_name=nl, right_name=nr))
    for u in unreadable:
        print(f"  unreadable: {u}", file=sys.stderr)
    n_found = sum(1 for p in pairs if p.left.found and p.right.found)
    print(f"board found in both images of {n_found} of {len(names)} pairs")
    for p in pairs:
        if not (p.left.found and p.right.found):
            side, c = ("left", p.left) if not p.left.found else ("right", p.right)
            print(f"  skipped {Path(p.left_name).name} / {Path(p.right_name).name}: {side}: {c.reason}")
    if not pairs:
        from ..errors import CalibrationError

        raise CalibrationError("no readable image pairs", source=args.left, field="--left")

    try:
        cal = calibrate_stereo(pairs, board, distortion=args.distortion, reject_outliers=not args.keep_all,
                               min_pairs=args.min_pairs, refinement=args.refinement,
                               depth_target_pct=args.depth_target_pct)
    except CalibrationError as e:
        if e.source is not None:
            raise
        # name the images the user gave rather than the library's "views"
        raise CalibrationError(e.message, source=args.left) from None
    _print_result(cal, board)

    out = Path(args.output)
    save_calibrated_rig(cal, out)
    print(f"wrote {out}")
    report_dir = Path(args.report_dir) if args.report_dir else out.parent / f"{out.stem}_report"
    inputs = {"left": args.left, "right": args.right, "sbs": bool(args.sbs), "distortion": args.distortion,
              "keep_all": bool(args.keep_all), "refinement": args.refinement,
              "depth_target_pct": args.depth_target_pct, "unreadable": unreadable}
    example = None
    if not args.no_figures and cal.views:
        # the pair with the median error, rectified, for checking rows by eye
        v = sorted(cal.views, key=lambda x: x.error_px)[len(cal.views) // 2]
        k = names.index((v.left, v.right))
        try:
            example = (load_l(src_l[k]), load_r(src_r[k]))
        except StereolocError:
            example = None
    figures = None
    if not args.no_figures:
        from ..plots.calibration import calibration_figures

        figures = calibration_figures(cal, example)
    written = write_calibration_report(cal, report_dir, unpaired=unpaired, inputs=inputs, figures=figures)
    n_png = sum(1 for w in written if w.suffix == ".png")
    print(f"wrote {report_dir}/ (report.md, report.json" + (f", {n_png} figures)" if n_png else ")"))
    return 0
