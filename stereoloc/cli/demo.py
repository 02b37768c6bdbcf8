"""``stereoloc demo``: the whole job on embedded (simulated) data, in a few minutes.

1. render calibration views of the seed's 8x12-square board from the shipped example rig;
2. calibrate from them (``stereoloc calibrate``) and print recovered vs true parameters;
3. render orchard pairs (different seeds, yaw, offset, pitch, roll, light);
4. locate the trunks with the CALIBRATED rig, from the exact boxes and with the stereo trunk
   finder (``stereoloc locate``);
5. write the error tables against the simulator's truth (``stereoloc report``) and print one;
6. fit the rows and the navigation line (``stereoloc navline``), compared with the true pose;
7. map a short simulated drive (``stereoloc map``: tracking, trunk odometry, the fused tree map)
   with the calibrated rig and print the map's error table against the true trees
   (``stereoloc report --map``).

Every step is the same command a user would run on their own data; the demo prints them.
"""
from __future__ import annotations

import argparse

HELP = "run the whole pipeline on simulated data (what `make demo` runs)"

EPILOG = """\
Example:
  stereoloc demo -o demo-out
  stereoloc demo -o demo-out --views 16 --pairs 4
"""

#: The orchard pairs the demo renders: (name, seed, pose and light). A mix of the situations a
#: robot meets: straight in the alley, yawed and off-centre, pitched and rolled in strong sun.
SCENES = (
    ("scene1", 11, dict(yaw_deg=0.0, offset_m=0.0, pitch_deg=0.0, roll_deg=0.0), "moderate"),
    ("scene2", 12, dict(yaw_deg=4.0, offset_m=0.20, pitch_deg=0.0, roll_deg=0.0), "moderate"),
    ("scene3", 13, dict(yaw_deg=-3.0, offset_m=-0.15, pitch_deg=5.0, roll_deg=2.0), "strong"),
    ("scene4", 14, dict(yaw_deg=7.0, offset_m=0.30, pitch_deg=2.0, roll_deg=-1.0), "low"),
)

#: The short drive the demo maps: scene seed, pairs, drive kind (stereoloc.sim.sequence.DRIVES).
DRIVE_SEED, DRIVE_PAIRS, DRIVE_KIND = 21, 14, "level"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("demo", help=HELP, description=__doc__.split("\n\n", 1)[1],
                              epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="demo-out", metavar="DIR",
                   help="folder for everything the demo writes (default demo-out)")
    p.add_argument("--views", type=int, default=14, metavar="N",
                   help="calibration views to render (default 14)")
    p.add_argument("--pairs", type=int, default=3, metavar="N",
                   help=f"orchard pairs to render, 1..{len(SCENES)} (default 3)")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="render and calibrate at this size instead of the rig's 1280x720 (faster)")
    p.add_argument("--map-pairs", type=int, default=DRIVE_PAIRS, metavar="N",
                   help=f"pairs of the short drive to map (default {DRIVE_PAIRS}; 0: no map step)")
    p.add_argument("--workers", type=int, default=2, metavar="N", help="rendering processes (default 2)")
    return p


# -- rendering workers (top level so they pickle) ----------------------------------------------
def _render_views(rig, board, n, seed):
    from ..sim import calibration_views

    return calibration_views(rig, board, n, seed=seed, supersample=1)


def _render_scene(rig, seed, pose_kw, light):
    from ..sim import CameraPose, OrchardParams, orchard_scene, render_pair

    scene = orchard_scene(OrchardParams(), seed=seed)
    return render_pair(rig, scene, CameraPose(height_m=1.0, **pose_kw), light=light, seed=seed)


def _drive_poses(n):
    from ..sim import CameraPose
    from ..sim.sequence import DRIVES, drive_poses

    d = DRIVES[DRIVE_KIND]
    return drive_poses(CameraPose(height_m=d["height_m"], pitch_deg=d["pitch_deg"], roll_deg=d["roll_deg"]),
                       n_pairs=n, seed=DRIVE_SEED)


def _render_drive_pair(rig, fp):
    """One pair of the demo's drive (a worker renders a share of the poses)."""
    from ..sim import OrchardParams, orchard_scene
    from ..sim.sequence import DRIVES, render_drive

    scene = orchard_scene(OrchardParams(), seed=DRIVE_SEED)
    return render_drive(rig, scene, [fp], seed=DRIVE_SEED, light=DRIVES[DRIVE_KIND]["light"])[0]


def _write_drive(out, rig, poses, rendered) -> int:
    """``out/pairs``, ``out/boxes`` (the layout ``stereoloc map`` reads), the true map and
    trajectory, and ``trees_seen_truth.csv``: the true trees boxed in 2 or more pairs (what a
    map of this drive can hold as ``ok``). Returns the number of those trees."""
    from ..io.boxes import write_voc
    from ..io.images import write_image
    from ..io.mapfiles import write_trajectory_truth, write_trees_truth
    from ..sim import OrchardParams, orchard_scene
    from ..sim.sequence import true_map, true_trajectory

    names, boxed = [], {}
    for fp, pair in zip(poses, rendered):
        stem = f"{fp.frame:06d}"
        write_image(out / "pairs" / f"{stem}_left.png", pair.left)
        write_image(out / "pairs" / f"{stem}_right.png", pair.right)
        write_voc(out / "boxes" / f"{stem}_left.xml", pair.labelled_boxes(),
                  image_path=out / "pairs" / f"{stem}_left.png", image_size=rig.image_size)
        names.append(f"{stem}_left.png")
        for t in pair.labelled_truth():
            boxed[t.id] = boxed.get(t.id, 0) + 1
    trees = true_map(orchard_scene(OrchardParams(), seed=DRIVE_SEED), poses[0].pose)
    write_trees_truth(out / "trees_truth.csv", trees)
    seen = [t for t in trees if boxed.get(t.tree_id, 0) >= 2]
    write_trees_truth(out / "trees_seen_truth.csv", seen)
    write_trajectory_truth(out / "trajectory_truth.csv", true_trajectory(poses), names)
    return len(seen)


def _map_drive(out, drive, n_pairs, n_seen) -> None:
    """Step 7: map the drive (``drive`` None: no drive, ``--map-pairs 0``)."""
    import time

    if drive is None:
        _step(7, N_STEPS, "no drive mapped (--map-pairs 0)")
        return
    _step(7, N_STEPS, f"mapping a short drive ({n_pairs} pairs, no odometry) with the calibrated rig")
    t_map = time.perf_counter()
    _map_step(out, drive, n_seen)
    print(f"  (map step {time.perf_counter() - t_map:.0f} s)")


def _map_step(out, drive, n_seen):
    """Map the drive with the calibrated rig, print its error table against the true trees and
    the end of the trajectory against the true one."""
    import json
    import math

    from ..io.mapfiles import read_trajectory, read_trajectory_truth
    from ..sim.sequence import DRIVES

    d = DRIVES[DRIVE_KIND]
    _cmd(["map", "--rig", out / "calibrated-rig.yaml", "--pairs", drive / "pairs", "--boxes", drive / "boxes",
          "--mount-height-m", d["height_m"], "--mount-pitch-deg", d["pitch_deg"], "--mount-roll-deg", d["roll_deg"],
          "-o", out / "map", "--no-progress"])
    for suffix in ("md", "json"):
        _cmd(["report", "--map", out / "map" / "trees.csv", "--truth", drive / "trees_seen_truth.csv",
              "-o", out / "map" / f"map_report.{suffix}"])
    print(f"\n  the map against the {n_seen} true trees boxed in 2 or more pairs:\n")
    print((out / "map" / "map_report.md").read_text())
    s = json.loads((out / "map" / "map_report.json").read_text())["summary"]
    truth = [p for _, p in read_trajectory_truth(drive / "trajectory_truth.csv")]
    est, true = read_trajectory(out / "map" / "trajectory.csv")[-1], truth[-1]
    dist = sum(math.hypot(b.x_m - a.x_m, b.z_m - a.z_m) for a, b in zip(truth[:-1], truth[1:]))
    end = math.hypot(est.x_m - true.x_m, est.z_m - true.z_m)
    print(f"  map: {s['matched']} of {s['surveyed']} trees matched, RMS {s['rms_error_m'] * 100:.1f} cm; "
          f"end of the {dist:.1f} m drive {end * 100:.1f} cm from the truth "
          f"({100 * end / dist:.2f} %), heading {est.heading_deg - true.heading_deg:+.2f} deg", flush=True)


def _step(i, n, text):
    print(f"\n[{i}/{n}] {text}", flush=True)


def _cmd(argv):
    """Run one stereoloc command in-process, echoing it as a user would type it."""
    from .main import main

    print("  $ stereoloc " + " ".join(str(a) for a in argv), flush=True)
    code = main([str(a) for a in argv])
    if code not in (0, None):
        from ..errors import StereolocError

        raise StereolocError(f"step failed with exit code {code}: stereoloc {' '.join(map(str, argv))}")


def _compare_rigs(true, est) -> list[str]:
    rows = [("", "true", "calibrated", "error")]
    for side in ("left", "right"):
        a, b = getattr(true, side), getattr(est, side)
        for name in ("fx", "fy", "cx", "cy"):
            x, y = getattr(a, name), getattr(b, name)
            err = f"{100 * (y - x) / x:+.3f} %" if name in ("fx", "fy") else f"{y - x:+.2f} px"
            rows.append((f"{side} {name} [px]", f"{x:.2f}", f"{y:.2f}", err))
    bt, be = true.baseline_m * 1000, est.baseline_m * 1000
    rows.append(("baseline [mm]", f"{bt:.2f}", f"{be:.2f}", f"{100 * (be - bt) / bt:+.3f} %"))
    import numpy as np

    from ..frames import rotation_angle_deg

    dR = rotation_angle_deg(est.R_right_left @ true.R_right_left.T)
    rows.append(("camera rotation [deg]", f"{true.rotation_angle_deg:.3f}", f"{est.rotation_angle_deg:.3f}",
                 f"{dR:.3f} deg apart"))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    out = ["  " + "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)) for r in rows]
    out.insert(1, "  " + "  ".join("-" * x for x in w))
    del np
    return out


#: The demo's steps (calibration views, calibrate, orchard pairs, locate, report, navline, map).
N_STEPS = 7


def _check_args(args) -> None:
    from ..errors import ValidationError

    if not 1 <= args.pairs <= len(SCENES):
        raise ValidationError(f"must be 1..{len(SCENES)}, got {args.pairs}", field="--pairs")
    if not 0 <= args.map_pairs <= 200:
        raise ValidationError(f"must be 0..200, got {args.map_pairs}", field="--map-pairs")
    if args.views < 6:
        raise ValidationError(f"at least 6 views make a meaningful calibration, got {args.views}", field="--views")


def run(args) -> int:
    import csv
    import shutil
    import time
    from concurrent.futures import ProcessPoolExecutor
    from pathlib import Path

    from ..io.atomic import write_text_atomic
    from ..io.boxes import write_voc
    from ..io.images import write_image
    from ..io.rig import load_rig, save_rig
    from ..io.simfiles import truth_csv_text, write_calib, write_orchard
    from ..io.boardfiles import load_board
    from ..rig import parse_image_size
    from ..sim import example_rig

    _check_args(args)
    t0 = time.perf_counter()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    true_rig = example_rig()
    if args.size:
        true_rig = true_rig.scaled(parse_image_size(args.size, field="--size"))
    board_file = Path(__file__).resolve().parents[2] / "calib" / "boards" / "seed_8x12_40mm.yaml"
    board = load_board(board_file) if board_file.is_file() else load_board("seed_8x12_40mm")
    workers = max(1, int(args.workers))

    # 1. calibration views ------------------------------------------------------------------
    _step(1, N_STEPS, f"rendering {args.views} calibration views of the {board.describe()} "
                      f"with the true rig ({true_rig.image_size})")
    views_dir = out / "calib-views"
    if views_dir.exists():
        shutil.rmtree(views_dir)
    halves = [args.views // workers + (1 if i < args.views % workers else 0) for i in range(workers)]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futs = [ex.submit(_render_views, true_rig, board, n, 100 + i) for i, n in enumerate(halves) if n]
        views = [v for f in futs for v in f.result()]
        # the orchard pairs render while calibration runs
        scene_futs = [(name, pose_kw, ex.submit(_render_scene, true_rig, seed, pose_kw, light))
                      for name, seed, pose_kw, light in SCENES[:args.pairs]]
        # and the drive's pairs after them
        drive_poses = _drive_poses(args.map_pairs) if args.map_pairs else []
        drive_futs = [ex.submit(_render_drive_pair, true_rig, fp) for fp in drive_poses]
        write_calib(views, true_rig, board, views_dir)
        save_rig(true_rig, out / "true-rig.yaml", note="the simulator's true rig")
        print(f"  wrote {len(views)} pairs to {views_dir}/ (true corners in corners.csv)", flush=True)

        # 2. calibrate ----------------------------------------------------------------------
        _step(2, N_STEPS, "calibrating from the rendered views")
        _cmd(["calibrate", "--left", views_dir, "--board-file", board_file, "-o", out / "calibrated-rig.yaml",
              "--report-dir", out / "calibration-report", "--no-progress"])
        est = load_rig(out / "calibrated-rig.yaml")
        print("\n  recovered vs true parameters:")
        print("\n".join(_compare_rigs(true_rig, est)), flush=True)

        # 3. orchard pairs -----------------------------------------------------------------
        _step(3, N_STEPS, f"rendering {args.pairs} orchard pairs (trunks, canopies, weeds, stones, shadows)")
        pairs_dir, boxes_dir = out / "pairs", out / "boxes"
        truth_rows, poses = [], {}
        for name, pose_kw, fut in scene_futs:
            pair = fut.result()
            write_orchard(pair, out / "scenes" / name)
            write_image(pairs_dir / f"{name}_left.png", pair.left)
            write_image(pairs_dir / f"{name}_right.png", pair.right)
            write_voc(boxes_dir / f"{name}_left.xml", pair.labelled_boxes(),
                      image_path=pairs_dir / f"{name}_left.png", image_size=true_rig.image_size)
            text = truth_csv_text(pair.truth).splitlines()
            rows = list(csv.DictReader(text))
            for r in rows:
                r["image"] = f"{name}_left.png"
            truth_rows += rows
            poses[name] = pose_kw
            n_lab = sum(1 for t in pair.truth if t.labelled)
            print(f"  {name}: yaw {pose_kw['yaw_deg']:+.1f} deg, offset {pose_kw['offset_m']:+.2f} m, "
                  f"pitch {pose_kw['pitch_deg']:.1f} deg, roll {pose_kw['roll_deg']:+.1f} deg: "
                  f"{n_lab} labelled trunks", flush=True)
        if drive_poses:
            drive = out / "drive"
            if drive.exists():
                shutil.rmtree(drive)
            n_seen = _write_drive(drive, true_rig, drive_poses, [f.result() for f in drive_futs])
    cols = list(truth_rows[0].keys())
    lines = [",".join(cols)] + [",".join(r[c] for c in cols) for r in truth_rows]
    write_text_atomic(out / "truth.csv", "\n".join(lines) + "\n")

    _locate_pairs(out, pairs_dir, boxes_dir, poses)
    _report(out)
    _navlines(out, pairs_dir, poses)
    _map_drive(out, drive if drive_poses else None, len(drive_poses), n_seen if drive_poses else 0)

    took = time.perf_counter() - t0
    print(f"\ndemo finished in {took:.0f} s; everything is in {out}/: calibrated-rig.yaml, "
          "calibration-report/, pairs/, boxes/, truth.csv, trunks_boxes.csv, trunks_stereo.csv, "
          "report_*.md|csv|tex|json, report-plots-*/, annotated/, navline/"
          + (", drive/ (the mapped drive and its truth), map/ (trees.csv, trajectory.csv, rows.json, "
             "map.png, map_report.md|json)" if drive_poses else ""))
    return 0


def _locate_pairs(out, pairs_dir, boxes_dir, poses) -> None:
    """Step 4: ``locate`` on every pair, from the exact boxes and with the stereo finder; merged tables."""
    from ..io.atomic import write_text_atomic

    # 4. locate -------------------------------------------------------------------------------
    _step(4, N_STEPS, "locating the trunks with the calibrated rig (mount: 1.0 m high, as measured)")
    # the calibrated rig knows nothing of the mount; a user measures it (or uses --ground auto)
    for name, pose_kw in poses.items():
        mount = ["--mount-height-m", "1.0", "--mount-pitch-deg", pose_kw["pitch_deg"],
                 "--mount-roll-deg", pose_kw["roll_deg"]]
        common = ["locate", "--rig", out / "calibrated-rig.yaml", "--left", pairs_dir / f"{name}_left.png",
                  "--right", pairs_dir / f"{name}_right.png", *mount, "--no-progress"]
        _cmd(common + ["--boxes", boxes_dir / f"{name}_left.xml", "-o", out / "located" / f"{name}_boxes.csv",
                       "--annotate", out / "annotated" / f"{name}_boxes.png"])
        _cmd(common + ["--detector", "stereo", "-o", out / "located" / f"{name}_stereo.csv",
                       "--annotate", out / "annotated" / f"{name}_stereo.png"])
    for kind in ("boxes", "stereo"):
        parts = [(out / "located" / f"{name}_{kind}.csv").read_text().splitlines() for name in poses]
        merged = parts[0][:1] + [l for p in parts for l in p[1:]]
        write_text_atomic(out / f"trunks_{kind}.csv", "\n".join(merged) + "\n")


def _report(out) -> None:
    """Step 5: ``report`` of both tables against the simulator's truth, in every format."""
    import json

    # 5. report -------------------------------------------------------------------------------
    _step(5, N_STEPS, "positioning errors against the simulator's truth")
    for kind in ("boxes", "stereo"):
        for fmt, suffix in (("markdown", "md"), ("csv", "csv"), ("latex", "tex"), ("json", "json")):
            extra = ["--plots", out / f"report-plots-{kind}"] if fmt == "json" else []
            _cmd(["report", "--measured", out / f"trunks_{kind}.csv", "--truth", out / "truth.csv",
                  "--rig", out / "calibrated-rig.yaml", "--format", fmt, "-o", out / f"report_{kind}.{suffix}",
                  *extra])
    print("\n  trunks located from the exact boxes:\n")
    print((out / "report_boxes.md").read_text())
    s = json.loads((out / "report_stereo.json").read_text())["summary"]
    print(f"  stereo trunk finder (no boxes given): {s['matched']} matched, {s['missed']} missed, "
          f"{s['false']} false; mean distance error {s['mean_distance_error_pct']:.2f} %", flush=True)


def _navlines(out, pairs_dir, poses) -> None:
    """Step 6: ``navline`` (ground method) of every pair beside its true pose."""
    import json

    # 6. navigation line ----------------------------------------------------------------------
    _step(6, N_STEPS, "rows and navigation line (ground-frame method) vs the true pose")
    for name, pose_kw in poses.items():
        _cmd(["navline", "--trunks", out / "located" / f"{name}_boxes.csv", "--ransac",
              "-o", out / "navline" / f"{name}.json", "--image", pairs_dir / f"{name}_left.png",
              "--annotate", out / "navline" / f"{name}.png"])
        nav = json.loads((out / "navline" / f"{name}.json").read_text())
        res = nav.get("result", nav)
        h, o = res.get("heading_deg"), res.get("offset_m")
        if h is None or o is None:
            print(f"  {name}: status {res.get('status')}")
        else:
            print(f"  {name}: heading {h:+.2f} deg (true {pose_kw['yaw_deg']:+.2f}), "
                  f"offset {o:+.3f} m (true {pose_kw['offset_m']:+.3f})", flush=True)
