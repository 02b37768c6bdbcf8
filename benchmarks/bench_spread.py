#!/usr/bin/env python3
"""Spread over seeds and looks: the stereo trunk finder and locate with exact boxes.

    .venv/bin/python benchmarks/bench_spread.py [--seeds 6] [--first-seed 200] [--rigs example,cheap] [--quick]

For both test rigs (the example 1280x720 rig and the cheap 640x480 6 cm rig of sim/rigs.py),
renders orchard pairs with random camera poses (height 0.6-1.3 m, pitch -2..8 deg, roll +-3,
yaw +-6, offset +-0.4 m) from seeds 200, 201, ... (held out: the finder was tuned on seeds
100-111 and looked at on 300-305; ``--first-seed`` picks others), each once with the default
look and once with ``look_from_name("random", seed)``.
Per scene it reports, over the labelled trunks within 9 m:

- finder: recall (an ``ok`` row of locate_pair on the finder's boxes, with the options the CLI
  uses for them (:func:`finder_locate_options`), whose ground position is
  within 0.3 m of the trunk's front contact point), precision of the ``ok`` rows (within 0.3 m
  of some trunk: the issue's figure, only ``ok`` rows have a ground position) and, stricter, of
  all rows (a row that is not ``ok`` placed at the finder's own estimate), mean distance error
  of the found ones;
- the finder's own estimate (before locate) within 0.3 m of the labelled trunk's contact: what
  the finder detects, whatever locate's status for its box;
- locate with the exact boxes of the truth: share ``ok``, mean and max distance error.

The table gives the median and the worst scene per rig and look, and the pooled figures;
targets (issue 13) for the finder on unseen randomised scenes: recall >= 90 %, precision
>= 90 %, mean distance error <= 1 %. The runner (benchmarks/run.py) picks this file up by its
``bench_`` name.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

RANGE_M, TOL_M = 9.0, 0.3
FIRST_SEED = 200


def pose_for(seed):
    from stereoloc.sim import CameraPose

    rng = np.random.default_rng(seed + 999)
    return CameraPose(height_m=float(rng.uniform(0.6, 1.3)), pitch_deg=float(rng.uniform(-2, 8)),
                      roll_deg=float(rng.uniform(-3, 3)), yaw_deg=float(rng.uniform(-6, 6)),
                      offset_m=float(rng.uniform(-0.4, 0.4)))


def render(rig_name, seed, look_name):
    from stereoloc.sim import OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.look import look_from_name
    from stereoloc.sim.rigs import rig_by_name

    look = look_from_name(look_name, seed)
    scene = orchard_scene(look.orchard_params(OrchardParams()), seed=seed, look=look)
    return render_pair(rig_by_name(rig_name), scene, pose_for(seed), seed=seed, look=look)


def finder_locate_options():
    """locate's options for the finder's boxes as ``stereoloc locate/map --detector stereo`` run
    them (cli/locate_job.py): no ground-ray fallback for boxes whose bottom is the finder's own
    depth estimate."""
    from stereoloc.detectors.stereo_finder import StereoTrunkFinder
    from stereoloc.localisation import LocateOptions

    return LocateOptions().for_detector(StereoTrunkFinder)


def score_scene(pair):
    from stereoloc.detectors.stereo_finder import find_trunks
    from stereoloc.localisation import locate_pair

    truth = pair.truth
    tx = np.array([t.x_m for t in truth])
    tz = np.array([t.z_m for t in truth])
    want = [j for j, t in enumerate(truth) if t.labelled and t.distance_m <= RANGE_M]
    res = find_trunks(pair.rig, pair.left, pair.right)
    fixes = locate_pair(pair.rig, pair.left, pair.right, [t.box for t in res.trunks], options=finder_locate_options())
    hit, real, errs, n_ok, real_ok, own_hit = set(), 0, [], 0, 0, set()
    for t, f in zip(res.trunks, fixes):
        x, z = (f.x_m, f.z_m) if f.status == "ok" else (t.x_m, t.z_m)
        gap = np.hypot(tx - x, tz - z)
        j = int(np.argmin(gap))
        n_ok += f.status == "ok"
        own = np.hypot(tx - t.x_m, tz - t.z_m)
        if own.min() <= TOL_M and int(np.argmin(own)) in want:
            own_hit.add(int(np.argmin(own)))
        if gap[j] <= TOL_M:
            real += 1
            real_ok += f.status == "ok"
            if f.status == "ok" and j in want and j not in hit:
                hit.add(j)
                errs.append(abs(f.distance_m - truth[j].distance_m) / truth[j].distance_m)
    exact = locate_pair(pair.rig, pair.left, pair.right, [truth[j].box for j in want])
    ex_err = [abs(f.distance_m - truth[j].distance_m) / truth[j].distance_m
              for j, f in zip(want, exact) if f.status == "ok"]
    return dict(want=len(want), found=len(hit), own=len(own_hit), rows=len(res.trunks), real=real, errs=errs, n_ok=n_ok, real_ok=real_ok,
                ex_ok=sum(f.status == "ok" for f in exact), ex_errs=ex_err)


def pct(v):
    return f"{100 * v:.1f} %" if np.isfinite(v) else "n/a"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="scenes per rig and look (default 6)")
    ap.add_argument("--first-seed", type=int, default=FIRST_SEED, help=f"first seed (default {FIRST_SEED})")
    ap.add_argument("--rigs", default="example,cheap", help="comma-separated rig names (default example,cheap)")
    ap.add_argument("--quick", action="store_true", help="2 scenes per rig and look")
    args = ap.parse_args(argv)
    n = 2 if args.quick else args.seeds
    first = args.first_seed
    t0 = time.perf_counter()
    print("## Spread over seeds and looks (stereo finder; locate with exact boxes)\n")
    print(f"Held-out seeds {first}..{first + n - 1} per rig and look, labelled trunks within "
          f"{RANGE_M:g} m; per-scene median / worst, then pooled.\n")
    print("| rig | look | scenes | trunks | finder recall med / worst / pooled | precision of ok rows med / worst / "
          "pooled | precision of all rows pooled | finder mean dist. err. pooled (worst scene) "
          "| finder's own estimate within 0.3 m, pooled | exact boxes ok med / worst | exact mean / max err. |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    verdict = []
    for rig_name in args.rigs.split(","):
        for look_name in ("default", "random"):
            rows = [score_scene(render(rig_name, first + i, look_name)) for i in range(n)]
            rec = [r["found"] / r["want"] for r in rows if r["want"]]
            prec = [r["real_ok"] / r["n_ok"] for r in rows if r["n_ok"]]
            errs = [e for r in rows for e in r["errs"]]
            worst_err = max((np.mean(r["errs"]) for r in rows if r["errs"]), default=np.nan)
            ex_ok = [r["ex_ok"] / r["want"] for r in rows if r["want"]]
            ex_err = [e for r in rows for e in r["ex_errs"]]
            W = sum(r["want"] for r in rows)
            F = sum(r["found"] for r in rows)
            N = sum(r["rows"] for r in rows)
            R = sum(r["real"] for r in rows)
            NO = sum(r["n_ok"] for r in rows)
            RO = sum(r["real_ok"] for r in rows)
            rec_p, prec_p, prec_all = F / max(W, 1), RO / max(NO, 1), R / max(N, 1)
            mean_e = float(np.mean(errs)) if errs else np.nan
            print(f"| {rig_name} | {look_name} | {n} | {W} | {pct(np.median(rec))} / {pct(min(rec))} / {pct(rec_p)} "
                  f"| {pct(np.median(prec))} / {pct(min(prec))} / {pct(prec_p)} | {pct(prec_all)} "
                  f"| {pct(mean_e)} ({pct(worst_err)}) | {pct(sum(r['own'] for r in rows) / max(W, 1))} "
                  f"| {pct(np.median(ex_ok))} / {pct(min(ex_ok))} "
                  f"| {pct(np.mean(ex_err) if ex_err else np.nan)} / {pct(max(ex_err) if ex_err else np.nan)} |",
                  flush=True)
            if look_name == "random":
                ok = rec_p >= 0.9 and prec_p >= 0.9 and mean_e <= 0.01
                verdict.append(f"- {rig_name}, random looks: finder target (recall, precision of the ok rows "
                               f">= 90 %, mean error <= 1 %) {'MET' if ok else 'NOT met'}")
    print("\n" + "\n".join(verdict))
    print(f"\n(rendering and measuring took {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
