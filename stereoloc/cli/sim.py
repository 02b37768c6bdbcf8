"""``stereoloc sim``: render calibration views, orchard pairs and driving sequences."""
from __future__ import annotations

import argparse
from pathlib import Path

from .boardopts import add_board_arguments

HELP = "simulate stereo data with exact truth: calibration views, orchard pairs, sequences"

DESCRIPTION = """\
Render stereo images with a known rig by ray casting every pixel of the distorted image:
  calib     chessboard / ChArUco views and their true corners, the true rig
  orchard   one pair in an orchard alley: truth.csv (every trunk), VOC/YOLO boxes of the
            trunks a person would label, the left depth map, the rig with its mount
  sequence  the rig driving down the alley: one orchard folder per frame, poses.csv, the flat
            pairs/ and boxes/ folders for 'stereoloc map', and the true map trees_truth.csv and
            trajectory_truth.csv in the map frame M (the first pair's ground frame)
The same --seed gives byte-identical output. See docs/simulator.md.
"""

EPILOG = """\
Examples:
  stereoloc sim calib --rig example --views 20 --board-file chess_10x7_25mm -o sim-calib
  stereoloc sim calib --rig cheap --views 20 --look random --bow-mm 1.5 -o sim-calib-bowed
  stereoloc sim orchard --rig example --seed 3 --pitch-deg 5 --light strong -o sim-orchard
  stereoloc sim orchard --rig cheap --seed 1 --plant-spacing-m 1.2:1.5 --radius-m 0.04:0.08 -o cheap
  stereoloc sim orchard --rig example --look random --seed 7 -o sim-orchard-look7
  stereoloc sim sequence --rig example --seed 2 --speed-mps 1.2 --fps 4 --frames 8 -o sim-seq
  stereoloc sim sequence --size 640x360 --frames 20 --step-m 0.30:0.35 -o drive   (a mapping drive)
"""

DEFAULT_BOARD = "chess_10x7_25mm"


def _common(p, *, supersample_default):
    g = p.add_argument_group("camera and rendering")
    g.add_argument("--rig", default="example", metavar="RIG",
                   help="built-in rig 'example' (1280x720) or 'cheap' (640x480), or a rig file (default example)")
    g.add_argument("--size", metavar="WxH", default=None,
                   help="render at this size (the rig is scaled; same aspect ratio), e.g. 640x360")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument("--supersample", type=int, default=supersample_default, metavar="N",
                   help=f"N x N samples per pixel for anti-aliasing (default {supersample_default})")
    g.add_argument("--no-noise", action="store_true", help="no sensor noise")
    g.add_argument("--blur-px", type=float, default=0.0, metavar="SIGMA", help="Gaussian lens blur (default 0)")
    g.add_argument("--jpeg-quality", type=int, default=None, metavar="Q", help="JPEG-compress the images")
    g.add_argument("--bayer", action="store_true",
                   help="pass the images through a Bayer mosaic and demosaicing (colour fringes)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")


def _scene_options(p):
    g = p.add_argument_group("camera pose (signs of docs/conventions.md)")
    g.add_argument("--height-m", type=float, default=None, help="left optical centre above the ground "
                                                                "(default: the rig's mount, else 1.0)")
    g.add_argument("--pitch-deg", type=float, default=None, help="> 0 looks down (default: the rig's mount, else 0)")
    g.add_argument("--roll-deg", type=float, default=None, help="> 0 right side down (default: rig's mount, else 0)")
    g.add_argument("--yaw-deg", type=float, default=0.0, help="> 0 turned right of the rows (default 0)")
    g.add_argument("--offset-m", type=float, default=0.0, help="> 0 right of the alley's centre line (default 0)")
    g.add_argument("--forward-m", type=float, default=0.0, help="position along the rows (default 0)")
    o = p.add_argument_group("orchard")
    o.add_argument("--row-spacing-m", type=float, default=3.0, help="distance between the rows (default 3.0)")
    o.add_argument("--plant-spacing-m", default="1.4:1.8", metavar="MIN:MAX", help="default 1.4:1.8")
    o.add_argument("--radius-m", default="0.05:0.12", metavar="MIN:MAX", help="trunk radius (default 0.05:0.12)")
    o.add_argument("--trunk-height-m", default="0.6:1.0", metavar="MIN:MAX",
                   help="clear trunk height below the canopy (default 0.6:1.0)")
    o.add_argument("--no-canopy", action="store_true", help="bare trunks")
    o.add_argument("--weeds-per-m", type=float, default=1.5, help="weeds per metre of alley (default 1.5)")
    o.add_argument("--stones-per-m", type=float, default=0.6, help="stones per metre of alley (default 0.6)")
    o.add_argument("--trees-per-row", type=int, default=30, help="planting positions per row (default 30)")
    o.add_argument("--light", choices=("low", "moderate", "strong"), default="moderate",
                   help="light level; strong clips highlights (default moderate)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("sim", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="sim_command", metavar="WHAT")
    c = sub.add_parser("calib", help="calibration views of a chessboard or ChArUco board",
                       description="Render stereo views of a calibration board at random poses visible in "
                                   "both cameras, with the true corners and the true rig.",
                       epilog="Example: stereoloc sim calib --rig example --views 20 -o sim-calib",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(c, supersample_default=2)
    c.add_argument("--views", type=int, default=20, metavar="N", help="number of views (default 20)")
    c.add_argument("--partial", action="store_true",
                   help="let the board run out of the frame (for ChArUco)")
    c.add_argument("--no-light-variation", action="store_true", help="same exposure and sun in every view")
    c.add_argument("--look", choices=("default", "random"), default="default",
                   help="'random': print contrast, gloss, blur, noise, JPEG, vignetting, gain mismatch, tone curve "
                        "and (in half of the looks) a bow drawn from --seed (docs/simulator.md); default: the "
                        "simulator's own look")
    c.add_argument("--bow-mm", type=float, default=None, metavar="MM",
                   help="bow the board: the corner farthest from the bend line lies MM off the plane touching "
                        "the board along it (> 0: edges away from the camera; 0: flat; default: the look's)")
    c.add_argument("--bow-axis-deg", type=float, default=0.0, metavar="DEG",
                   help="direction of the bend line in the board plane, degrees from the board's x axis "
                        "(default 0)")
    add_board_arguments(c, default_board_file=DEFAULT_BOARD)
    o = sub.add_parser("orchard", help="one stereo pair in an orchard alley with truth",
                       description="Render one stereo pair in an orchard alley; write the images, truth.csv, "
                                   "VOC and YOLO boxes of the labelled trunks, depth_left.npy and rig.yaml.",
                       epilog="Example: stereoloc sim orchard --rig example --seed 3 -o sim-orchard",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(o, supersample_default=1)
    _scene_options(o)
    o.add_argument("--overlay", action="store_true", help="also write overlay.png (the truth drawn on the left image)")
    o.add_argument("--look", choices=("default", "random"), default="default",
                   help="'random': textures, trunk shapes, clutter, light, sensors and lens drawn from --seed "
                        "(docs/simulator.md, Looks); default: the simulator's own look")
    s = sub.add_parser("sequence", help="the rig driving down the alley",
                       description="Render a sequence of pairs while the rig drives down the alley (with a "
                                   "slow seeded sway of yaw, offset, roll and pitch); poses.csv gives each "
                                   "frame's pose in the alley.",
                       epilog="Example: stereoloc sim sequence --seed 2 --speed-mps 1.2 --fps 4 --frames 8 -o seq",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(s, supersample_default=1)
    _scene_options(s)
    s.add_argument("--speed-mps", type=float, default=1.0, help="driving speed (default 1.0)")
    s.add_argument("--fps", type=float, default=5.0, help="frame rate (default 5)")
    s.add_argument("--frames", type=int, default=10, metavar="N", help="number of frames (default 10)")
    s.add_argument("--no-sway", action="store_true", help="drive perfectly straight and level")
    d = s.add_argument_group("mapping drive (instead of --speed-mps/--fps: one pair every STEP metres)")
    d.add_argument("--step-m", metavar="MIN:MAX", default=None,
                   help="distance between pairs, uniform in the range (e.g. 0.30:0.35)")
    d.add_argument("--sway-offset-m", type=float, default=0.12, help="lateral sway amplitude (default 0.12)")
    d.add_argument("--sway-yaw-deg", type=float, default=3.0, help="yaw sway amplitude (default 3)")
    return p


def _load_rig(args):
    from pathlib import Path

    from ..rig import parse_image_size
    from ..sim.rigs import RIG_NAMES, rig_by_name

    if args.rig in RIG_NAMES and not Path(args.rig).exists():
        rig = rig_by_name(args.rig)
    else:
        from ..io.rig import load_rig

        rig = load_rig(args.rig)
        if rig.image_size is None:
            from ..errors import ValidationError

            raise ValidationError("the rig has no image size; the simulator needs one", source=args.rig,
                                  field="image_size")
    if args.size:
        size = parse_image_size(args.size, field="--size")
        rig = rig.scaled(size)
    return rig


def _render_kw(args):
    return dict(supersample=args.supersample, noise=not args.no_noise, blur=args.blur_px,
                jpeg_quality=args.jpeg_quality, bayer=args.bayer)


def _scene_and_pose(args, rig):
    from ..sim import CameraPose, OrchardParams, orchard_scene
    from ..sim.scenes import parse_range

    m = rig.mount
    pose = CameraPose(height_m=args.height_m if args.height_m is not None else (m.height_m if m else 1.0),
                      pitch_deg=args.pitch_deg if args.pitch_deg is not None else (m.pitch_deg if m else 0.0),
                      roll_deg=args.roll_deg if args.roll_deg is not None else (m.roll_deg if m else 0.0),
                      yaw_deg=args.yaw_deg, offset_m=args.offset_m, forward_m=args.forward_m)
    params = OrchardParams(row_spacing_m=args.row_spacing_m,
                           plant_spacing_m=parse_range(args.plant_spacing_m, field="--plant-spacing-m"),
                           radius_m=parse_range(args.radius_m, field="--radius-m"),
                           trunk_height_m=parse_range(args.trunk_height_m, field="--trunk-height-m"),
                           canopy=not args.no_canopy, weeds_per_m=args.weeds_per_m,
                           stones_per_m=args.stones_per_m, n_trees_per_row=args.trees_per_row)
    return orchard_scene(params, seed=args.seed), pose


def _flagged(e):
    """Map library field names to the CLI's option names in messages."""
    from ..errors import ValidationError

    names = {"pose.height_m": "--height-m", "pose.pitch_deg": "--pitch-deg", "pose.roll_deg": "--roll-deg",
             "pose.yaw_deg": "--yaw-deg", "pose.offset_m": "--offset-m", "pose.forward_m": "--forward-m",
             "orchard.row_spacing_m": "--row-spacing-m", "orchard.plant_spacing_m": "--plant-spacing-m",
             "orchard.radius_m": "--radius-m", "orchard.trunk_height_m": "--trunk-height-m",
             "orchard.weeds_per_m": "--weeds-per-m", "orchard.stones_per_m": "--stones-per-m",
             "orchard.n_trees_per_row": "--trees-per-row", "supersample": "--supersample",
             "blur": "--blur-px", "jpeg_quality": "--jpeg-quality", "n_views": "--views",
             "speed_mps": "--speed-mps", "fps": "--fps", "n_frames": "--frames",
             "look.bow_mm": "--bow-mm", "look.jpeg_quality": "--jpeg-quality"}
    if isinstance(e, ValidationError) and e.field in names and e.source is None:
        return ValidationError(e.message, field=names[e.field])
    return e


def run(args) -> int:
    from ..errors import StereolocError

    if not getattr(args, "sim_command", None):
        print("stereoloc sim: say what to simulate: calib, orchard or sequence (see --help)")
        return 2
    try:
        return {"calib": _run_calib, "orchard": _run_orchard, "sequence": _run_sequence}[args.sim_command](args)
    except StereolocError as e:
        raise _flagged(e) from None


def _run_calib(args) -> int:
    import numpy as np

    from ..io.simfiles import write_calib
    from ..sim import calibration_views
    from .boardopts import board_from_args

    rig = _load_rig(args)
    board = board_from_args(args)
    look = _calib_look(args)
    views = calibration_views(rig, board, args.views, seed=args.seed, partial=args.partial,
                              light_variation=not args.no_light_variation, noise=not args.no_noise,
                              supersample=args.supersample, blur=args.blur_px, bayer=args.bayer, look=look)
    write_calib(views, rig, board, args.output, look=look)
    n_in = sum(int(np.isfinite(v.corners_left[:, 0]).sum()) for v in views)
    print(f"wrote {len(views)} calibration views of {board.describe()} to {args.output} "
          f"({rig.image_size}, {n_in} true left corners in frame; corners.csv, board_poses.csv, rig.yaml, board.yaml"
          + (", look.json" if look is not None else "") + ")")
    return 0


def _calib_look(args):
    """The CalibLook of ``sim calib``'s options, or None for the simulator's own look: ``--look
    random`` draws one from ``--seed``; ``--bow-mm`` and ``--jpeg-quality`` replace its fields."""
    from dataclasses import replace

    import numpy as np

    from ..sim.calib import CalibLook, random_look

    look = None
    if args.look == "random":
        look = random_look(np.random.default_rng(np.random.SeedSequence([int(args.seed), 0x100E])))
    changes = {}
    if args.bow_mm is not None:
        changes.update(bow_mm=float(args.bow_mm), bow_axis_deg=float(args.bow_axis_deg))
    if args.jpeg_quality is not None:
        changes["jpeg_quality"] = int(args.jpeg_quality)
    return replace(look or CalibLook(), **changes) if changes else look


def _run_orchard(args) -> int:
    from pathlib import Path

    from ..io.images import write_image
    from ..io.simfiles import write_orchard
    from ..sim import render_pair

    from ..sim import orchard_scene
    from ..sim.look import look_from_name

    rig = _load_rig(args)
    scene, pose = _scene_and_pose(args, rig)
    look = look_from_name(args.look, args.seed)
    if not look.is_default:
        scene = orchard_scene(look.orchard_params(scene.params), seed=args.seed, look=look)
    pair = render_pair(rig, scene, pose, light=args.light, seed=args.seed, look=look, **_render_kw(args))
    write_orchard(pair, args.output)
    if args.overlay:
        from ..sim.overlay import truth_overlay

        write_image(Path(args.output) / "overlay.png", truth_overlay(pair))
    n_lab = len(pair.labelled_truth())
    n_vis = sum(t.box is not None for t in pair.truth)
    print(f"wrote {args.output}: left.png, right.png ({rig.image_size}), truth.csv ({len(pair.truth)} trunks, "
          f"{n_vis} visible, {n_lab} labelled), boxes.xml, boxes.txt, depth_left.npy, rig.yaml"
          + (f", look {look.name}" if not look.is_default else "")
          + (", overlay.png" if args.overlay else ""))
    return 0


def _run_sequence(args) -> int:
    import sys

    from ..io.mapfiles import write_trajectory_truth, write_trees_truth
    from ..io.simfiles import write_sequence
    from ..sim import render_sequence
    from ..sim.sequence import drive_poses, render_drive, true_map, true_trajectory

    rig = _load_rig(args)
    scene, pose = _scene_and_pose(args, rig)

    def progress(i, n):
        if sys.stderr.isatty():
            print(f"\rframe {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    if args.step_m:
        from ..sim.scenes import parse_range

        step = parse_range(args.step_m, field="--step-m")
        sway = (0.0, 0.0) if args.no_sway else (args.sway_offset_m, args.sway_yaw_deg)
        poses = drive_poses(pose, n_pairs=args.frames, step_m=step, sway_offset_m=sway[0], sway_yaw_deg=sway[1],
                            fps=args.fps, seed=args.seed)
        seq = render_drive(rig, scene, poses, seed=args.seed, light=args.light, progress=progress,
                           **_render_kw(args))
    else:
        seq = render_sequence(rig, scene, speed_mps=args.speed_mps, fps=args.fps, n_frames=args.frames,
                              start_pose=pose, seed=args.seed, sway=not args.no_sway, light=args.light,
                              progress=progress, **_render_kw(args))
    write_sequence(seq, args.output)
    names = _write_flat(seq, args.output)
    write_trees_truth(Path(args.output) / "trees_truth.csv", true_map(scene, seq.poses[0].pose))
    write_trajectory_truth(Path(args.output) / "trajectory_truth.csv", true_trajectory(seq.poses), names)
    n_lab = sum(len(p.labelled_truth()) for p in seq)
    print(f"wrote {args.output}: {len(seq)} frames ({rig.image_size}) in frames/ and pairs/ + boxes/, poses.csv, "
          f"rig.yaml, trees_truth.csv ({len(scene.trunks)} trees), trajectory_truth.csv ({n_lab} labelled trunk views)")
    return 0


def _write_flat(seq, outdir) -> list[str]:
    """``pairs/NNNNNN_left.png`` / ``_right.png`` (hard links to the frames' images when the
    file system allows) and ``boxes/NNNNNN_left.xml``: the layout ``stereoloc map`` reads."""
    import os
    import shutil

    from ..io.boxes import write_voc

    out = Path(outdir)
    (out / "pairs").mkdir(parents=True, exist_ok=True)
    width = max(4, len(str(len(seq))))
    names = []
    for fp, pair in zip(seq.poses, seq):
        frame = out / "frames" / f"{fp.frame:0{width}d}"
        stem = f"{fp.frame:06d}"
        for side in ("left", "right"):
            dst = out / "pairs" / f"{stem}_{side}.png"
            if dst.exists():
                dst.unlink()
            try:
                os.link(frame / f"{side}.png", dst)
            except OSError:
                shutil.copyfile(frame / f"{side}.png", dst)
        write_voc(out / "boxes" / f"{stem}_left.xml", pair.labelled_boxes(), image_path=out / "pairs" / f"{stem}_left.png",
                  image_size=pair.rig.image_size)
        names.append(f"{stem}_left.png")
    return names
