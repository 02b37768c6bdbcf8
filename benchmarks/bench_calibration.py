#!/usr/bin/env python3
"""Calibration speed: seconds for 20 and 40 stereo pairs at 1280x720, files to rig.

    .venv/bin/python benchmarks/bench_calibration.py [--quick] [--spread [--seeds 101,102,...]]
    .venv/bin/python benchmarks/bench_calibration.py --bow [--seeds ...] [--bows 0,0.5,1,2,3] [--cache DIR]

Renders 40 views of the seed's board (8x12 squares, 40 mm) with the example rig (simulator,
no supersampling; not timed), writes them as PNG, then times what ``stereoloc calibrate`` does:
reading and detecting corners in parallel (2 threads) and the solve (mono, stereo, joint,
outlier rejection, distortion-model cross-validation, quality figures). Baseline, measured in
the same run on the same corners: plain OpenCV, ``calibrateCamera`` for each camera then
``stereoCalibrate`` with ``CALIB_FIX_INTRINSIC`` (what OpenCV's stereo_calib sample does).
Accuracy against the true rig is given for both. Target (issue 4): <= 60 s for 40 pairs.
``--quick``: 8 and 16 pairs at 640x360 (smoke run).

``--spread``: accuracy and honesty of the standard deviations over random looks
(``stereoloc.sim.calib.random_look``: print, gloss, blur, noise, JPEG, vignetting, gain mismatch,
tone curve; every other seed also a random lens, ``random_lens_rig``) on seeds that are NOT the
tuning seeds (1-4): the example rig with the seed board, the cheap 640x480 rig (6 cm baseline)
with a 9x6 board of 30 mm squares filling 30-75 % of the width, and the same at 0.6-1.5 m.
20 pairs each. Per configuration: median and worst of the errors, of |error| / sigma (the
reported sigma covers the error when <= 3) and of sigma / value, for ``auto`` corners and for
the detector's own corners. The looks are drawn flat (``max_bow_mm=0``), as when the table in
docs/calibration.md was measured.

``--bow``: what a bowed board does (``CalibLook.bow_mm``). Per seed one random flat look (and on
odd seeds a random lens) is rendered with the board bent by each of ``--bows`` mm, about an axis
and with a sign drawn per seed, from the same poses: the cheap rig with the 9x6 board of 30 mm at
0.6-1.5 m and the example rig with the seed board. Per calibration (``auto`` corners): the errors,
the worst |error| / sigma, the bow the check measured (:mod:`stereoloc.calibration.flatness`),
whether it warned, and the errors of the solve on the measured bent board. ``--cache DIR`` keeps
the detected corners of each render, so that a re-run after a change of the solve renders nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

TARGET_S = 60.0


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def errors(rig, truth):
    from stereoloc.frames import rotation_angle_deg

    f = max(abs(a.fx_px / b.fx_px - 1) for a, b in ((rig.left, truth.left), (rig.right, truth.right)))
    c = max(max(abs(a.cx_px - b.cx_px), abs(a.cy_px - b.cy_px)) for a, b in ((rig.left, truth.left), (rig.right, truth.right)))
    return (100 * f, c, 100 * abs(rig.baseline_m / truth.baseline_m - 1),
            rotation_angle_deg(rig.R_right_left @ truth.R_right_left.T))


def opencv_baseline(pairs, board, size):
    import cv2

    from stereoloc.rig import CameraModel, StereoRig

    obj = [board.object_points()[p.ids].astype(np.float32).reshape(-1, 1, 3) for p in pairs]
    il = [p.uv_left_px.astype(np.float32).reshape(-1, 1, 2) for p in pairs]
    ir = [p.uv_right_px.astype(np.float32).reshape(-1, 1, 2) for p in pairs]
    flags = cv2.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-6)
    _, K1, D1, *_ = cv2.calibrateCamera(obj, il, size, None, None, flags=flags, criteria=crit)
    _, K2, D2, *_ = cv2.calibrateCamera(obj, ir, size, None, None, flags=flags, criteria=crit)
    out = cv2.stereoCalibrate(obj, il, ir, K1, D1, K2, D2, size, flags=flags | cv2.CALIB_FIX_INTRINSIC,
                              criteria=crit)
    rms, R, T = out[0], out[5], out[6]
    return rms, StereoRig.from_opencv(CameraModel(K1, D1.ravel()), CameraModel(K2, D2.ravel()), R, T)


SPREAD_CONFIGS = (("example", "seed board 7x11, 40 mm", None),
                  ("cheap", "9x6, 30 mm", None),
                  ("cheap", "9x6, 30 mm at 0.6-1.5 m", (0.6, 1.5)))
SPREAD_KEYS = ("fx_left", "fy_left", "cx_left", "cy_left", "fx_right", "fy_right", "cx_right", "cy_right",
               "baseline_m", "rotation_deg")


def _spread_one(rig_name, dist, seed, n_views, refinement):
    from stereoloc.board import Board
    from stereoloc.calibration import calibrate_stereo
    from stereoloc.corners import detect_corners_many, pair_corners
    from stereoloc.frames import rotation_angle_deg
    from stereoloc.sim.calib import calibration_views, random_lens_rig, random_look
    from stereoloc.sim.rigs import rig_by_name

    rng = np.random.default_rng(seed)
    truth = rig_by_name(rig_name)
    if seed % 2:
        truth = random_lens_rig(truth, rng, strength=1.2)
    board = Board("chessboard", 7, 11, 0.04) if rig_name == "example" else Board("chessboard", 9, 6, 0.03)
    look = random_look(rng, distance_m=dist, max_bow_mm=0.0)
    views = calibration_views(truth, board, n_views, seed=seed, look=look, supersample=1)
    a = detect_corners_many([v.left for v in views], board, workers=2, progress=False)
    b = detect_corners_many([v.right for v in views], board, workers=2, progress=False)
    pairs = [pair_corners(x, y, board, left_name=f"l{k}", right_name=f"r{k}") for k, (x, y) in enumerate(zip(a, b))]
    out = []
    for ref in refinement:
        (cal), t, c = timed(lambda: calibrate_stereo(pairs, board, refinement=ref))
        est = cal.rig
        val, err = {}, {}
        for side in ("left", "right"):
            for k in ("fx", "fy", "cx", "cy"):
                val[f"{k}_{side}"] = getattr(getattr(est, side), k)
                err[f"{k}_{side}"] = val[f"{k}_{side}"] - getattr(getattr(truth, side), k)
        val["baseline_m"], err["baseline_m"] = est.baseline_m, est.baseline_m - truth.baseline_m
        val["rotation_deg"] = est.rotation_angle_deg
        err["rotation_deg"] = rotation_angle_deg(est.R_right_left @ truth.R_right_left.T)
        e = errors(est, truth)
        z = {k: abs(err[k]) / cal.param_std[k] for k in SPREAD_KEYS}
        frac = {k: cal.param_std[k] / abs(val[k]) for k in SPREAD_KEYS}
        out.append(dict(ref=ref, chosen=cal.refinement, used=len(cal.views), focal=e[0], pp=e[1], base=e[2], rot=e[3],
                        zmax=max(z.values()), zkey=max(z, key=z.get), frac=max(v for k, v in frac.items() if k != "rotation_deg"),
                        frac_rot=frac["rotation_deg"], depth=cal.depth_std_pct, verdict=cal.verdict, cpu=c))
    return out


BOW_CONFIGS = (("cheap", (0.6, 1.5)), ("example", None))


def _bow_pairs(rig_name, dist, seed, bow_mm, n_views, cache):
    """True rig and detected CornerPairs of one seed's look with the board bowed by ``bow_mm``."""
    import pickle
    from dataclasses import replace

    from stereoloc.board import Board
    from stereoloc.corners import detect_corners_many, pair_corners
    from stereoloc.sim.calib import calibration_views, random_lens_rig, random_look
    from stereoloc.sim.rigs import rig_by_name

    path = None if cache is None else Path(cache) / f"bow_{rig_name}_{seed}_{bow_mm:g}_{n_views}.pkl"
    rng = np.random.default_rng(seed)
    truth = rig_by_name(rig_name)
    if seed % 2:
        truth = random_lens_rig(truth, rng, strength=1.2)
    board = Board("chessboard", 7, 11, 0.04) if rig_name == "example" else Board("chessboard", 9, 6, 0.03)
    if path is not None and path.exists():
        return truth, board, pickle.loads(path.read_bytes())
    brng = np.random.default_rng([seed, 0xB0B])            # the bow's sign and axis, per seed
    sign, axis = float(brng.choice((-1.0, 1.0))), float(brng.uniform(0.0, 180.0))
    look = replace(random_look(rng, distance_m=dist, max_bow_mm=0.0), bow_mm=sign * bow_mm, bow_axis_deg=axis)
    views = calibration_views(truth, board, n_views, seed=seed, look=look, supersample=1)
    a = detect_corners_many([v.left for v in views], board, workers=2, progress=False)
    b = detect_corners_many([v.right for v in views], board, workers=2, progress=False)
    pairs = [pair_corners(x, y, board, left_name=f"l{k}", right_name=f"r{k}") for k, (x, y) in enumerate(zip(a, b))]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(pairs))
    return truth, board, pairs


def _rig_errors(val: dict, truth) -> dict:
    """Errors of the parameters ``val`` (fx_left .. cy_right px, baseline_m, R) against ``truth``."""
    from stereoloc.frames import rotation_angle_deg

    err = {}
    for side in ("left", "right"):
        for k in ("fx", "fy", "cx", "cy"):
            err[f"{k}_{side}"] = val[f"{k}_{side}"] - getattr(getattr(truth, side), k)
    err["baseline_m"] = val["baseline_m"] - truth.baseline_m
    err["rotation_deg"] = rotation_angle_deg(val["R"] @ truth.R_right_left.T)
    return err


def _summary(err: dict, truth) -> tuple:
    f = max(abs(err[k]) / truth.left.fx_px for k in ("fx_left", "fy_left", "fx_right", "fy_right"))
    pp = max(abs(err[k]) for k in ("cx_left", "cy_left", "cx_right", "cy_right"))
    return 100 * f, pp, 100 * abs(err["baseline_m"]) / truth.baseline_m, err["rotation_deg"]


def bow_sweep(seeds, bows, n_views, cache=None, configs=None) -> int:
    from stereoloc.calibration import calibrate_stereo
    from stereoloc.calibration.uncertainty import combine_std

    print(f"## Calibration with a bowed board ({n_views} pairs, seeds {', '.join(map(str, seeds))})")
    print()
    print("Errors of the calibration (focal [%] and principal point [px]: the worst of both cameras); z = the "
          "worst |error| / reported sigma over fx..cy, baseline and rotation; the bow measured by each camera "
          "(+- its sigma); whether the verdict says the board is not flat; the errors of the solve on the "
          "measured bent board.")
    print()
    print("| rig | seed | bow [mm] | focal [%] | pp [px] | baseline [%] | rotation [deg] | z (worst) | "
          "z without the bend's term | RMS [px] | measured bow L / R [mm] | warns | verdict | "
          "bent solve: focal [%] / pp [px] / baseline [%] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, (rig_name, dist) in enumerate(BOW_CONFIGS):
        if configs is not None and i not in configs:
            continue
        for seed in seeds:
            for bow in bows:
                truth, board, pairs = _bow_pairs(rig_name, dist, seed, bow, n_views, cache)
                cal = calibrate_stereo(pairs, board)
                est = cal.rig
                val = {f"{k}_{side}": getattr(getattr(est, side), k) for side in ("left", "right")
                       for k in ("fx", "fy", "cx", "cy")}
                val.update(baseline_m=est.baseline_m, R=est.R_right_left)
                err = _rig_errors(val, truth)
                z = {k: abs(err[k]) / cal.param_std[k] for k in SPREAD_KEYS}
                zk = max(z, key=z.get)
                # the same without the bent board's term: what the sigmas said before the check
                std0 = combine_std(cal.param_std_solver, cal.param_std_jackknife, cal.param_std_model)
                z0 = max(abs(err[k]) / std0[k] for k in SPREAD_KEYS)
                sh = cal.board_shape
                bent = "-"
                if sh is not None and sh.shift:
                    vb = {k: val[k] + sh.shift[k] for k in sh.shift if k in val}
                    vb["R"] = val["R"]              # (the shift keeps the rotation only as an angle)
                    fb, pb, bb, _ = _summary(_rig_errors(vb, truth), truth)
                    bent = f"{fb:.3f} / {pb:.2f} / {bb:.3f}"
                meas = "-" if sh is None else f"{sh.bow_left_mm:+.2f} / {sh.bow_right_mm:+.2f} +- {sh.bow_std_mm:.2f}"
                f, pp, b, rot = _summary(err, truth)
                print(f"| {rig_name} | {seed} | {bow:g} | {f:.3f} | {pp:.2f} | {b:.3f} | {rot:.4f} | {z[zk]:.2f} ({zk}) | "
                      f"{z0:.2f} | "
                      f"{cal.rms_stereo_px:.3f} | {meas} | {'yes' if sh is not None and sh.bent else 'no'} | "
                      f"{cal.verdict} | {bent} |", flush=True)
    return 0


def spread(seeds, n_views, configs=None) -> int:
    print(f"## Calibration accuracy over random looks ({n_views} pairs, seeds {', '.join(map(str, seeds))})")
    print()
    print("Errors against the true rig: fx/fy [%] and cx/cy [px] the worst of both cameras; z = the worst "
          "|error| / reported sigma over fx..cy, baseline and rotation (<= 3: covered); sigma/value the "
          "largest over fx..cy and baseline (rotation apart: its value is below 1 deg).")
    print()
    print("| rig, board | corners | seeds | chosen | focal [%] median / worst | principal [px] median / worst | "
          "baseline [%] median / worst | rotation [deg] median / worst | z median / worst | covered (z <= 3) | "
          "sigma/value worst [%] | rotation sigma [%] worst | depth sigma at 5 m [%] median | solve CPU [s] median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, (rig_name, label, dist) in enumerate(SPREAD_CONFIGS):
        if configs is not None and i not in configs:
            continue
        res = {"auto": [], "detector": []}
        for seed in seeds:
            for r in _spread_one(rig_name, dist, seed, n_views, ("auto", "detector")):
                res[r["ref"]].append(r)
                print(f"<!-- {rig_name} {label} seed {seed}: {r} -->", file=sys.stderr, flush=True)
        for ref, rows in res.items():
            def mw(k):
                v = np.array([r[k] for r in rows])
                return f"{np.median(v):.3f} / {v.max():.3f}"
            chosen = ", ".join(sorted({r['chosen'] for r in rows}))
            cov = sum(r["zmax"] <= 3 for r in rows)
            print(f"| {rig_name}, {label} | {ref} | {len(rows)} | {chosen} | {mw('focal')} | {mw('pp')} | {mw('base')} | "
                  f"{mw('rot')} | {mw('zmax')} | {cov}/{len(rows)} | {100 * max(r['frac'] for r in rows):.2f} | "
                  f"{100 * max(r['frac_rot'] for r in rows):.1f} | {np.median([r['depth'] for r in rows]):.2f} | "
                  f"{np.median([r['cpu'] for r in rows]):.1f} |", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 and 16 pairs at 640x360")
    ap.add_argument("--spread", action="store_true", help="accuracy and sigma coverage over random looks")
    ap.add_argument("--bow", action="store_true", help="what a bowed board does (see the module docstring)")
    ap.add_argument("--bows", default="0,0.5,1,2,3", help="bow depths for --bow, mm")
    ap.add_argument("--cache", default=None, help="--bow: folder for the detected corners of each render")
    ap.add_argument("--seeds", default="101,102,103,104,105,106", help="look seeds for --spread (not 1-4)")
    ap.add_argument("--views", type=int, default=20, help="pairs per calibration for --spread")
    ap.add_argument("--configs", default=None, help="--spread configurations to run, e.g. 1,2 (default all: "
                    + "; ".join(f"{i} {r} {b}" for i, (r, b, _) in enumerate(SPREAD_CONFIGS)) + ")")
    args = ap.parse_args(argv)
    if args.bow:
        configs = None if args.configs is None else {int(c) for c in args.configs.split(",")}
        return bow_sweep([int(s) for s in args.seeds.split(",")], [float(b) for b in args.bows.split(",")],
                         args.views, args.cache, configs)
    if args.spread:
        configs = None if args.configs is None else {int(c) for c in args.configs.split(",")}
        return spread([int(s) for s in args.seeds.split(",")], args.views, configs)

    from stereoloc.board import Board
    from stereoloc.calibration import calibrate_stereo
    from stereoloc.corners import detect_corners_many, pair_corners
    from stereoloc.io.images import read_image, write_image
    from stereoloc.sim import calibration_views, example_rig

    counts = (8, 16) if args.quick else (20, 40)
    size = (640, 360) if args.quick else (1280, 720)
    truth = example_rig()
    truth = truth.scaled(size) if size != (1280, 720) else truth
    board = Board("chessboard", 7, 11, 0.04)
    t0 = time.perf_counter()
    views = calibration_views(truth, board, max(counts), seed=11, supersample=1)
    t_render = time.perf_counter() - t0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for k, v in enumerate(views):
            write_image(d / f"left{k:02d}.png", v.left)
            write_image(d / f"right{k:02d}.png", v.right)
        load = lambda p: read_image(p, grayscale=True)      # noqa: E731
        for n in counts:
            lefts = [d / f"left{k:02d}.png" for k in range(n)]
            rights = [d / f"right{k:02d}.png" for k in range(n)]

            def detect():
                a = detect_corners_many(lefts, board, load=load, workers=2, progress=False)
                b = detect_corners_many(rights, board, load=load, workers=2, progress=False)
                return [pair_corners(x, y, board, left_name=p.name, right_name=q.name)
                        for x, y, p, q in zip(a, b, lefts, rights)]

            pairs, t_det, c_det = timed(detect)
            cal, t_solve, c_solve = timed(lambda: calibrate_stereo(pairs, board))
            good = [p for p in pairs if p.left.found and p.right.found]
            (rms_cv, rig_cv), t_cv, c_cv = timed(lambda: opencv_baseline(good, board, size))
            rows.append(dict(n=n, found=len(good), t_det=t_det, c_det=c_det, t_solve=t_solve, c_solve=c_solve,
                             total=t_det + t_solve, t_cv=t_cv, rms=cal.rms_stereo_px, rms_cv=rms_cv,
                             used=len(cal.views), err=errors(cal.rig, truth), err_cv=errors(rig_cv, truth),
                             model=cal.distortion))
    load1 = os.getloadavg()[0]
    print(f"## Calibration ({'quick, ' if args.quick else ''}{size[0]}x{size[1]}, seed board 7x11 inner corners)")
    print()
    print(f"Views rendered by the simulator in {t_render:.0f} s (not timed below). Load average at the end: "
          f"{load1:.1f} on {os.cpu_count()} cores (a shared machine inflates wall times).")
    print()
    print("| pairs | boards found | used | detect wall [s] | detect CPU [s] | solve wall [s] | solve CPU [s] | "
          "total wall [s] | OpenCV solve [s] | solve / OpenCV | model | RMS [px] stereoloc / OpenCV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['n']} | {r['found']} | {r['used']} | {r['t_det']:.1f} | {r['c_det']:.1f} | {r['t_solve']:.1f} | "
              f"{r['c_solve']:.1f} | "
              f"{r['total']:.1f} | {r['t_cv']:.2f} | {r['t_solve'] / r['t_cv']:.1f}x | {r['model']} | "
              f"{r['rms']:.3f} / {r['rms_cv']:.3f} |")
    print()
    print("Accuracy against the true rig (max over both cameras):")
    print()
    print("| pairs | method | fx, fy error [%] | cx, cy error [px] | baseline error [%] | rotation error [deg] |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        for name, e in (("stereoloc", r["err"]), ("plain OpenCV", r["err_cv"])):
            print(f"| {r['n']} | {name} | {e[0]:.3f} | {e[1]:.2f} | {e[2]:.3f} | {e[3]:.4f} |")
    print()
    last = rows[-1]
    if not args.quick:
        met = "met" if last["total"] <= TARGET_S else "NOT met"
        print(f"Target <= {TARGET_S:.0f} s for 40 pairs: {met} ({last['total']:.1f} s).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
