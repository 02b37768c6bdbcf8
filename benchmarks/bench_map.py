#!/usr/bin/env python3
"""The orchard map (issue 15): accuracy on full-size simulated drives, whole-process speed of
``stereoloc map`` on a long JPEG drive, and the optimisation's growth with the number of trees.

    .venv/bin/python benchmarks/bench_map.py [--quick] [--only accuracy speed graph]

1. Accuracy: the example rig at 1280x720, 40 pairs 0.30-0.35 m apart with a sway of +-0.12 m
   and +-3 deg, exact boxes, no odometry; a level camera at 1.0 m and a camera at 1.2 m pitched
   4 deg and rolled 1.5 deg in low light (mount given); seeds 63, 64 (not tuned on; 41 became
   a tuning seed). The Done-when figures of :func:`stereoloc.sim.sequence.score_drive`.
2. Speed: a 200-pair level drive at 1280x720 written as JPEG with VOC boxes,
   rendered once and cached in ``benchmarks/.cache/`` (or a JPEG copy of the accuracy drive
   of the same length, ``--speed-pairs N``); ``stereoloc map`` run as a subprocess with the
   default workers (the machine's cores) and with ``--workers 1``; the start-up (the same
   command on the drive's first 16 pairs, so the worker pool starts in it too) measured
   separately and taken out; wall and CPU time. Baseline in the same run: ``stereoloc locate``
   on the same pairs (the per-pair work without the map).
3. Graph: synthetic drives with 100, 500 and 2,000 trees (two rows, 1.6 m planting, a pair
   every 0.32 m, trees seen from 1.5 to 9 m): track + build + iSAM2 + all marginals, median of
   repeats; time per tree shows whether the growth is linear. Batch LM on the same graphs for
   reference.
``--quick``: 20-pair drives, a 60-pair speed drive, 100/500 trees (smoke run).
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402

CACHE = HERE / ".cache"
TARGET_PPS = 15.0


def render_drive_dir(out: Path, name: str, seed: int, n: int, size=None, ext=".png", jpeg_quality=None):
    """Render a drive into ``out`` (pairs/, boxes/, rig.yaml, truth); cached by a done-marker."""
    from stereoloc.io.boxes import write_voc
    from stereoloc.io.images import write_image
    from stereoloc.io.mapfiles import write_trajectory_truth, write_trees_truth
    from stereoloc.io.rigfiles import save_rig
    from stereoloc.rig import ImageSize
    from stereoloc.sim import CameraPose, OrchardParams, example_rig, orchard_scene
    from stereoloc.sim.sequence import DRIVES, drive_poses, render_drive, true_map, true_trajectory

    if (out / "done").exists():
        return out
    d = DRIVES[name]
    rig = example_rig() if size is None else example_rig().scaled(ImageSize(*size))
    n_trees = int(n * 0.33 / 1.6) + 20
    scene = orchard_scene(OrchardParams(n_trees_per_row=max(30, n_trees)), seed=seed)
    poses = drive_poses(CameraPose(height_m=d["height_m"], pitch_deg=d["pitch_deg"], roll_deg=d["roll_deg"]),
                        n_pairs=n, seed=seed)
    names, seen = [], []
    for fp in poses:
        seq = render_drive(rig, scene, [fp], seed=seed, light=d["light"])
        p = seq[0]
        stem = f"{fp.frame:06d}"
        # JPEG in the files: the speed run decodes what a camera logger writes
        write_image(out / "pairs" / f"{stem}_left{ext}", p.left)      # JPEG: OpenCV quality 95
        write_image(out / "pairs" / f"{stem}_right{ext}", p.right)
        write_voc(out / "boxes" / f"{stem}_left.xml", p.labelled_boxes(), image_path=out / "pairs" / f"{stem}_left{ext}",
                  image_size=p.rig.image_size)
        names.append(f"{stem}_left{ext}")
        seen.append(";".join(f"{t.id}:{t.distance_m:.3f}" for t in p.labelled_truth()))
        if fp.frame == 0:
            save_rig(p.rig, out / "rig.yaml", note="true rig of a stereoloc simulation")
    write_trees_truth(out / "trees_truth.csv", true_map(scene, poses[0].pose))
    write_trajectory_truth(out / "trajectory_truth.csv", true_trajectory(poses), names)
    (out / "seen.txt").write_text("\n".join(seen) + "\n")
    (out / "done").write_text("ok\n")
    return out


def map_in_process(drive: Path):
    """Locate with the drive's boxes and map it; returns the TreeMap and the seen list."""
    from stereoloc.io.boxes import read_boxes
    from stereoloc.io.images import read_image
    from stereoloc.io.rigfiles import load_rig
    from stereoloc.localisation import locate_pair
    from stereoloc.mapping import build_map
    from stereoloc.rectification import rectify
    from stereoloc.tracking import observations_from_fixes

    rig = load_rig(drive / "rig.yaml")
    rect = rectify(rig)
    lines = (drive / "seen.txt").read_text().splitlines()
    pairs, seen = [], []
    for i, line in enumerate(lines):
        left_p = sorted((drive / "pairs").glob(f"{i:06d}_left.*"))[0]
        right_p = sorted((drive / "pairs").glob(f"{i:06d}_right.*"))[0]
        left, right = read_image(left_p), read_image(right_p)
        boxes = list(read_boxes(drive / "boxes" / f"{i:06d}_left.xml", image_size=rig.image_size.as_tuple()))
        fixes = locate_pair(rig, left, right, boxes, rect=rect, image_name=left_p.name, mount=rig.mount)
        pairs.append(observations_from_fixes(i, left_p.name, fixes, focal_px=rect.fx_px))
        ids = [(int(a), float(b)) for a, b in (tok.split(":") for tok in line.split(";") if tok)]
        seen.append([(tid, dist, f.ok and "truncated" not in f.flag_set) for (tid, dist), f in zip(ids, fixes)])
    return build_map(pairs), seen


def accuracy(quick: bool):
    from stereoloc.io.mapfiles import read_trajectory_truth, read_trees_truth
    from stereoloc.sim.sequence import score_drive

    n = 20 if quick else 40
    rows = []
    for name, seed in (("level", 63), ("pitched-low-light", 64)):
        drive = render_drive_dir(CACHE / f"acc_{name}_{seed}_{n}", name, seed, n)
        t0 = time.perf_counter()
        m, seen = map_in_process(drive)
        took = time.perf_counter() - t0
        truth = read_trees_truth(drive / "trees_truth.csv")
        traj = [p for _, p in read_trajectory_truth(drive / "trajectory_truth.csv")]
        s = score_drive(m.trees, m.trajectory, truth, traj, seen)
        rows.append((name, seed, n, s, took))
    print("### Accuracy (1280x720, exact boxes, no odometry)\n")
    print("| drive | seed | pairs | trees (≥2 pairs ≤9 m) | ok within 0.25 m | RMS | duplicates | false | "
          "end error / distance | end heading error | RMS err/σ | rows map = truth |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, seed, n, s, took in rows:
        print(f"| {name} | {seed} | {n} | {s.n_target} | {s.recall * 100:.1f} % | {s.rms_m * 100:.2f} cm | "
              f"{s.duplicates} | {s.false_trees} of {s.n_ok} | {s.end_error_rel * 100:.2f} % of {s.distance_m:.1f} m | "
              f"{s.end_heading_err_deg:.2f}° | {s.z_rms:.2f} | {s.rows_map == s.rows_true} "
              f"({s.rows_map} vs {s.rows_true}) |")
    ok = all(s.recall >= 0.95 and s.rms_m <= 0.03 and s.duplicates == 0 and s.false_rate <= 0.02
             and s.end_error_rel <= 0.01 and s.end_heading_err_deg <= 0.5 and 0.7 <= s.z_rms <= 1.4
             and s.rows_map == s.rows_true for *_, s, _ in rows)
    print(f"\nTargets (≥95 %, ≤3 cm, 0 duplicates, ≤2 % false, ≤1 %, ≤0.5°, err/σ in [0.7, 1.4], rows exact): "
          f"{'met' if ok else 'NOT met'}\n")


def _cli(args, env):
    """Run ``stereoloc ARGS`` as a process: ``(wall s, CPU s)``; the CPU time is the process's and
    its waited-for children's (the worker pool), user + system."""
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "stereoloc"] + [str(a) for a in args], capture_output=True, text=True,
                       env=env, cwd=HERE.parent)
    took = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode not in (0, 1):
        raise RuntimeError(r.stderr[-1500:])
    return took, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def jpeg_copy(src: Path, dst: Path, quality: int = 92) -> Path:
    """A JPEG copy of a rendered drive folder (same boxes, rig and truth)."""
    import shutil

    import cv2

    if (dst / "done").exists():
        return dst
    (dst / "pairs").mkdir(parents=True, exist_ok=True)
    for f in sorted((src / "pairs").glob("*.png")):
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(dst / "pairs" / (f.stem + ".jpg")), img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    shutil.copytree(src / "boxes", dst / "boxes", dirs_exist_ok=True)
    for name in ("rig.yaml", "trees_truth.csv", "trajectory_truth.csv", "seen.txt"):
        shutil.copyfile(src / name, dst / name)
    (dst / "done").write_text("ok\n")
    return dst


def _head_drive(drive: Path, dst: Path, k: int) -> Path:
    """The first ``k`` pairs of ``drive`` (hard links): the start-up run."""
    for sub in ("pairs", "boxes"):
        (dst / sub).mkdir(parents=True, exist_ok=True)
    for i in range(k):
        for f in list((drive / "pairs").glob(f"{i:06d}_*")) + list((drive / "boxes").glob(f"{i:06d}_*")):
            t = dst / f.parent.name / f.name
            if not t.exists():
                os.link(f, t)
    return dst


def speed(quick: bool, n: int | None = None):
    """Whole-process speed of ``map`` (default workers and ``--workers 1``) against ``locate``.

    The start-up run is the drive's first 16 pairs (two chunks, so the worker pool starts in it
    too); pairs/s = (n - 16) / (t_n - t_16), the rate once running. CPU time (user + system of
    the process and its workers) shows the work apart from the machine's load."""
    n = n or (60 if quick else 200)
    acc = CACHE / f"acc_level_41_{n}"
    if (acc / "done").exists():          # the accuracy drive of the same length, as JPEG
        drive = jpeg_copy(acc, CACHE / f"speed_level_41_{n}_jpg")
    else:
        drive = render_drive_dir(CACHE / f"speed_level_51_{n}_jpg", "level", 51, n, ext=".jpg", jpeg_quality=92)
    k_head = 16
    head = _head_drive(drive, CACHE / f"speed_head_{drive.name}_{k_head}", k_head)
    env = dict(os.environ, PYTHONPATH=str(HERE.parent), OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "2"))
    out = CACHE / "speed_out"
    reps = 1 if quick else 3
    rig = drive / "rig.yaml"
    runs = {  # label: command without the source
        "stereoloc locate (baseline, default workers)": (["locate", "--rig", rig], "loc.csv"),
        "stereoloc map (default workers)": (["map", "--rig", rig], "map"),
        "stereoloc map --workers 1": (["map", "--rig", rig, "--workers", "1"], "map1"),
    }
    times = {k: {"full": [], "head": [], "cpu_full": [], "cpu_head": []} for k in runs}
    loads = []
    for _ in range(reps):
        for label, (cmd, o) in runs.items():
            for which, d in (("head", head), ("full", drive)):
                wall, cpu = _cli(cmd + ["--pairs", d / "pairs", "--boxes", d / "boxes", "-o", out / f"{which}_{o}",
                                        "--no-progress"], env)
                times[label][which].append(wall)
                times[label]["cpu_" + which].append(cpu)
            loads.append(os.getloadavg()[0])
    med = lambda v: float(np.median(v))  # noqa: E731
    print(f"### Speed (whole process, {n} pairs 1280x720 JPEG, boxes given; medians of {reps})\n")
    print(f"Start-up = a run on the first {k_head} pairs (2 chunks: the worker pool starts in it); "
          f"pairs/s = ({n} - {k_head}) / (whole run - start-up run). CPU = user + system of the process "
          "and its workers.\n")
    print("| command | whole run | start-up run | pairs/s without start-up | CPU per pair (without start-up) |")
    print("|---|---|---|---|---|")
    pps = {}
    for label, t in times.items():
        pps[label] = (n - k_head) / (med(t["full"]) - med(t["head"]))
        cpu_pp = (med(t["cpu_full"]) - med(t["cpu_head"])) / (n - k_head)
        print(f"| {label} | {med(t['full']):.1f} s | {med(t['head']):.2f} s | {pps[label]:.1f} | "
              f"{cpu_pp * 1000:.0f} ms |")
    m, m1, loc = (pps["stereoloc map (default workers)"], pps["stereoloc map --workers 1"],
                  pps["stereoloc locate (baseline, default workers)"])
    print(f"\nmap default / --workers 1: {m / m1:.2f}x; map / locate throughput: {m / loc:.2f}; target ≥ "
          f"{TARGET_PPS:g} pairs/s: {'met' if m >= TARGET_PPS else 'NOT met'} (this 2-core machine is shared: "
          f"load average {min(loads):.1f}-{max(loads):.1f} during the runs)\n")


def synthetic_drive(n_trees: int, rng):
    from stereoloc.tracking import local_from_map
    from stereoloc.tracking.observations import PairObservations

    per_row = n_trees // 2
    z = np.arange(per_row) * 1.6 + 2.0
    trees = np.concatenate([np.column_stack([np.full(per_row, -1.5), z]),
                            np.column_stack([np.full(per_row, 1.5), z + 0.7])])
    n_pairs = int((z[-1] - 2.0) / 0.32) + 1
    pairs = []
    order = np.argsort(trees[:, 1])
    zs = trees[order, 1]
    for i in range(n_pairs):
        p = np.array([0.05 * math.sin(i / 3), 0.32 * i, math.radians(2.0 * math.sin(i / 4))])
        lo, hi = np.searchsorted(zs, p[1] + 0.5), np.searchsorted(zs, p[1] + 10.0)
        cand = order[lo:hi]
        loc = local_from_map(p, trees[cand])
        keep = (loc[:, 1] > 1.5) & (np.hypot(loc[:, 0], loc[:, 1]) < 9.0)
        vis, q = cand[keep], loc[keep]
        b = np.arctan2(q[:, 0], q[:, 1])
        s_r = 0.002 * np.hypot(q[:, 0], q[:, 1])
        s_t = np.full(len(q), 0.004)
        er = np.stack([np.sin(b), np.cos(b)], 1)
        et = np.stack([np.cos(b), -np.sin(b)], 1)
        q = q + er * (s_r * rng.normal(size=len(q)))[:, None] + et * (s_t * rng.normal(size=len(q)))[:, None]
        cov = s_r[:, None, None] ** 2 * er[:, :, None] * er[:, None] + s_t[:, None, None] ** 2 * et[:, :, None] * et[:, None]
        k = len(vis)
        pairs.append(PairObservations(i, f"{i:06d}", vis, q, cov, np.hypot(q[:, 0], q[:, 1]), np.arctan2(q[:, 0], q[:, 1]),
                                      s_r, s_t, np.full(k, 0.2), np.full(k, 0.01)))
    return pairs


def graph(quick: bool):
    from stereoloc.mapping import build_graph, read_estimate, solve
    from stereoloc.tracking import track

    sizes = (100, 500) if quick else (100, 500, 2000)
    reps = 1 if quick else 3
    print("### Optimisation time vs map size (synthetic drives; median of repeats)\n")
    print("| trees | pairs | factors | track | build | iSAM2 (window) + marginals | per tree | "
          "iSAM2 (whole drive) + marginals | per tree | batch LM + marginals |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    per_tree, per_tree_full = [], []
    for n in sizes:
        rng = np.random.default_rng(n)
        pairs = synthetic_drive(n, rng)
        tt, tb, ti, tf, tl = [], [], [], [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            tr = track(pairs)
            t1 = time.perf_counter()
            prob = build_graph(pairs, tr)
            t2 = time.perf_counter()
            read_estimate(prob, solve(prob, method="isam2"))
            t3 = time.perf_counter()
            tt.append(t1 - t0)
            tb.append(t2 - t1)
            ti.append(t3 - t2)
            t5 = time.perf_counter()
            read_estimate(prob, solve(prob, method="isam2", window_pairs=None))
            tf.append(time.perf_counter() - t5)
            if n <= 500 or not quick:
                t4 = time.perf_counter()
                read_estimate(prob, solve(prob, method="lm"))
                tl.append(time.perf_counter() - t4)
        n_f = sum(g.size() for g in prob.factors)
        med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
        total = med(tt) + med(tb) + med(ti)
        per_tree.append(med(ti) / prob.n_trees)
        per_tree_full.append(med(tf) / prob.n_trees)
        print(f"| {prob.n_trees} | {len(pairs)} | {n_f} | {med(tt):.2f} s | {med(tb):.2f} s | {med(ti):.2f} s | "
              f"{med(ti) / prob.n_trees * 1000:.2f} ms | {med(tf):.2f} s | {med(tf) / prob.n_trees * 1000:.2f} ms | "
              f"{med(tl):.2f} s |")
    for name, pt in (("window", per_tree), ("whole drive", per_tree_full)):
        ratio = pt[-1] / pt[0]
        print(f"\nOptimisation time per tree ({name}), largest / smallest map: {ratio:.2f} (1.0 = linear growth; "
              f"{'about linear' if ratio < 1.5 else 'NOT linear'})")
    print()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", nargs="*", default=None, choices=("accuracy", "speed", "graph"))
    ap.add_argument("--speed-pairs", type=int, default=None, help="length of the speed drive (default 200)")
    args = ap.parse_args(argv)
    parts = args.only or ["graph", "accuracy", "speed"]
    print("## Orchard map (bench_map)\n")
    for p in parts:
        if p == "speed":
            speed(args.quick, args.speed_pairs)
        else:
            {"accuracy": accuracy, "graph": graph}[p](args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
