#!/usr/bin/env python3
"""Batch throughput of the whole ``stereoloc locate`` process on JPEG pairs with boxes.

A few simulator scenes at the example rig's 1280x720 are written as JPEG many times under
different names (>= 96 pairs), with VOC boxes. Each configuration runs ``python -m stereoloc
locate --pairs ...`` as a separate process, decoding included:

- ``match`` (the default method) with ``--workers 1`` (one core, no prefetching), with the
  default workers (every core), and through a local Dask cluster (``--scheduler``; two worker
  processes with one thread each, started before timing, as an existing cluster would be);
- ``naive`` (full-frame rectification + SGBM + the bottom-midpoint pixel) with the default
  workers: the baseline, free to use every core too; and with one worker.

Start-up (interpreter, imports, rig, worker pool, rectification maps) is measured separately and
taken out: every configuration also runs on a small folder of ``N_SMALL`` pairs, and the per-pair
cost is ``(T(N) - T(N_SMALL)) / (N - N_SMALL)``; medians of repeats (wall-clock: this measures
throughput on the machine as it is; the CPU time of all the processes involved -- locate, its
worker pool, the Dask workers -- is shown beside it, a cost that other jobs on a shared machine
inflate less); the ratios are also given run by run (a configuration over the default workers of
the same interleaved run), which a slow phase of a shared machine biases less. Every locate process
runs in the environment the benchmark started with (a Dask nanny changes its parent's). The
distance errors of match and naive on the same pairs (trunks 3-9 m) show they are compared at their accuracy, and every match configuration's CSV is
checked byte for byte against the plain in-process path (np.fromfile + cv2.imdecode grey,
read_boxes, locate_pair, the same writer). A table of JPEG decoders (CPU per image, and whether
their pixels are OpenCV grey's) shows what decoding costs and what another decoder would save,
and a table of the steps of one pair in one process (reading, decoding, box file, locate_pair)
shows where the rest of a pair's CPU goes.

Targets (issue 14): per-pair cost >= 10x lower than naive; default workers >= 1.7x the
throughput of one; the Dask cluster within 10 % of the local default-workers run.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

N_SMALL = 32       # four chunks of 8: the small run starts the same worker pool as the big one
RANGE_M = (3.0, 9.0)
TARGET_NAIVE, TARGET_SCALING, TARGET_DASK = 10.0, 1.7, 0.10


def write_pairs(folder: Path, scenes, n_pairs: int):
    """``n_pairs`` pairs cycling over ``scenes`` as JPEG (quality 95) + VOC boxes; returns the truth
    per left-image name."""
    import cv2

    from stereoloc.io.boxes import write_voc

    (folder / "img").mkdir(parents=True)
    (folder / "boxes").mkdir()
    truth = {}
    for k in range(n_pairs):
        pr = scenes[k % len(scenes)]
        stem = f"left{k:04d}"
        for side, img in (("left", pr.left), ("right", pr.right)):
            cv2.imwrite(str(folder / "img" / f"{side}{k:04d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        write_voc(folder / "boxes" / f"{stem}.xml", pr.labelled_boxes(),
                  image_path=folder / "img" / f"{stem}.jpg", image_size=pr.rig.image_size)
        truth[f"{stem}.jpg"] = pr.labelled_truth()
    return truth


def _worker_cpu_s(client) -> float:
    """CPU seconds used so far by the Dask cluster's worker processes."""
    if client is None:
        return 0.0
    return sum(client.run(_self_cpu_s).values())


def _self_cpu_s() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


#: The environment as this benchmark found it. A Dask nanny updates its *parent's* ``os.environ``
#: with ``distributed.nanny.pre-spawn-environ`` (MALLOC_TRIM_THRESHOLD_, OMP_NUM_THREADS, ...)
#: when it starts a worker; every locate process runs in this copy instead, as a user's shell would.
ENV0 = dict(os.environ)


def run_locate(folder: Path, rig: Path, out: Path, extra, client=None) -> tuple[float, float]:
    """(wall-clock s, CPU s) of one locate process: its own, its worker pool's (spawned children,
    joined) and, with ``client``, the Dask workers'."""
    import resource

    cmd = [sys.executable, "-m", "stereoloc", "locate", "--rig", str(rig), "--pairs", str(folder / "img"),
           "--boxes", str(folder / "boxes"), "-o", str(out), "--no-progress", *extra]
    env = dict(ENV0, PYTHONPATH=str(ROOT) + os.pathsep + ENV0.get("PYTHONPATH", ""))
    w0 = _worker_cpu_s(client)
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"locate failed ({' '.join(extra)}): {r.stderr[-1500:]}")
    w1 = _worker_cpu_s(client)
    return dt, (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime) + (w1 - w0)


def errors(out: Path, truth) -> tuple[float, int, int]:
    from stereoloc.io.trunks import read_trunks

    errs, n_all, n_ok = [], 0, 0
    for f in read_trunks(out):
        t = truth[f.image][f.det_id]
        if RANGE_M[0] <= t.distance_m <= RANGE_M[1]:
            n_all += 1
            if f.ok:
                n_ok += 1
                errs.append(100 * abs(f.distance_m - t.distance_m) / t.distance_m)
    return (float(np.mean(errs)) if errs else float("nan")), n_ok, n_all


def decode_ms(paths, repeats: int = 2):
    """Median CPU ms to decode one image (1 thread), per decoder, and whether each gives the
    pixels of ``cv2.imdecode(IMREAD_GRAYSCALE)`` (what the batch uses with boxes) on every file.

    ``REDUCED_GRAYSCALE_8`` (1/8 scale: entropy decoding + DC only) is not a candidate (locate needs
    full resolution); it bounds what decoding only some rows could save: every row's entropy
    data must be decoded anyway. PIL and PyTurboJPEG are measured when importable."""
    import cv2

    cv2.setNumThreads(1)
    decoders = {"OpenCV grey (batch default)": lambda b: cv2.imdecode(b, cv2.IMREAD_GRAYSCALE),
                "OpenCV colour": lambda b: cv2.imdecode(b, cv2.IMREAD_COLOR),
                "OpenCV 1/8 grey (entropy floor)": lambda b: cv2.imdecode(b, cv2.IMREAD_REDUCED_GRAYSCALE_8)}
    try:
        import io

        from PIL import Image

        def pil_grey(b):
            im = Image.open(io.BytesIO(b.tobytes()))
            im.draft("L", im.size)
            return np.asarray(im if im.mode == "L" else im.convert("L"))

        decoders["PIL draft('L')"] = pil_grey
    except ImportError:
        pass
    try:
        from turbojpeg import TJPF_GRAY, TurboJPEG

        tj = TurboJPEG()
        decoders["PyTurboJPEG grey"] = lambda b: tj.decode(b.tobytes(), pixel_format=TJPF_GRAY)[..., 0]
    except (ImportError, RuntimeError, OSError):
        pass
    ts = {k: [] for k in decoders}
    same = {k: True for k in decoders}
    for _ in range(repeats):               # interleaved per file
        for p in paths:
            data = np.fromfile(str(p), np.uint8)
            ref = None
            for name, dec in decoders.items():
                t0 = time.process_time()
                img = dec(data)
                ts[name].append(time.process_time() - t0)
                ref = img if ref is None else ref
                same[name] &= img.shape == ref.shape and bool(np.array_equal(img, ref))
    return {k: (1000 * statistics.median(v), same[k]) for k, v in ts.items()}


def reference_csv(folder: Path, rig_path: Path, out: Path) -> Path:
    """locate's rows on ``folder``'s pairs by the plain path, in this process: np.fromfile +
    cv2.imdecode grey, read_boxes, locate_pair, written by the one writer (the batch's output must
    equal it byte for byte)."""
    import cv2

    from stereoloc.io.boxes import read_boxes
    from stereoloc.io.rig import load_rig
    from stereoloc.io.trunks import write_trunks
    from stereoloc.localisation import locate_pair

    rig = load_rig(rig_path)
    fixes = []
    for lp in sorted((folder / "img").glob("left*.jpg")):
        grey = [cv2.imdecode(np.fromfile(str(p), np.uint8), cv2.IMREAD_GRAYSCALE)
                for p in (lp, lp.with_name(lp.name.replace("left", "right")))]
        boxes = list(read_boxes(folder / "boxes" / (lp.stem + ".xml")))
        fixes += locate_pair(rig, grey[0], grey[1], boxes, image_name=lp.name, mount=rig.mount)
    return write_trunks(out, fixes)


def breakdown_ms(folder: Path, rig_path: Path, repeats: int = 2) -> dict:
    """Median CPU ms a pair of each step of the batch's work on ``folder``, in this process with
    one OpenCV thread (what one worker does): reading the two images' bytes, decoding them grey,
    finding and reading the box file, ``locate_pair``."""
    import cv2

    from stereoloc.cli.locate import _box_file_for, _read_box_file
    from stereoloc.io.rig import load_rig
    from stereoloc.localisation import locate_pair
    from stereoloc.rectification import rectify

    cv2.setNumThreads(1)
    rig = load_rig(rig_path)
    rect = rectify(rig)
    ts = {"read the image bytes": [], "decode grey": [], "find + read the box file": [],
          "locate_pair": []}
    clock = time.process_time
    for _ in range(repeats):
        for lp in sorted((folder / "img").glob("left*.jpg")):
            paths = (lp, lp.with_name(lp.name.replace("left", "right")))
            t0 = clock()
            data = [np.frombuffer(p.read_bytes(), np.uint8) for p in paths]
            t1 = clock()
            grey = [cv2.imdecode(b, cv2.IMREAD_GRAYSCALE) for b in data]
            t2 = clock()
            dets = _read_box_file(_box_file_for(folder / "boxes", lp.stem), grey[0], lp)
            t3 = clock()
            locate_pair(rig, grey[0], grey[1], dets, rect=rect, image_name=lp.name, mount=rig.mount)
            t4 = clock()
            for k, dt in zip(ts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                ts[k].append(dt)
    return {k: 1000 * statistics.median(v) for k, v in ts.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer pairs and repeats (smoke run)")
    ap.add_argument("--pairs", type=int, default=None, help="pairs in the big folder (default 96)")
    ap.add_argument("--repeats", type=int, default=None, help="interleaved runs (default 5; 1 with --quick)")
    args = ap.parse_args(argv)
    n_big = args.pairs or (64 if args.quick else 96)
    repeats = args.repeats or (1 if args.quick else 5)
    n_scenes = 2 if args.quick else 4

    from distributed import LocalCluster

    from stereoloc.io.rig import save_rig
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.rigs import rig_by_name

    rig = rig_by_name("example")
    scenes = [render_pair(rig, orchard_scene(OrchardParams(), seed=7000 + s), CameraPose(), seed=s)
              for s in range(n_scenes)]
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        save_rig(rig, tmp / "rig.yaml")
        truth = write_pairs(tmp / "big", scenes, n_big)
        write_pairs(tmp / "small", scenes, N_SMALL)
        dec = decode_ms([tmp / "big" / "img" / f"{side}{k:04d}.jpg" for k in range(2 * n_scenes)
                         for side in ("left", "right")])
        ref_csv = reference_csv(tmp / "big", tmp / "rig.yaml", tmp / "reference.csv")
        steps = breakdown_ms(tmp / "big", tmp / "rig.yaml", repeats=1 if args.quick else 2)
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, worker_dashboard_address=None)
        from distributed import Client

        client = Client(cluster)
        configs = {
            "match, --workers 1": ["--workers", "1"],
            "match, default workers": [],
            "match, local Dask cluster (2 x 1 thread)": ["--scheduler", cluster.scheduler_address],
            "naive, default workers": ["--method", "naive"],
            "naive, --workers 1": ["--method", "naive", "--workers", "1"],
        }
        times = {k: {"big": [], "small": []} for k in configs}
        cpu = {k: {"big": [], "small": []} for k in configs}
        identical = {}
        try:
            for _ in range(repeats):          # interleaved, so a load change hits every config alike
                for name, extra in configs.items():
                    for size in ("small", "big"):
                        out = tmp / f"out-{size}-{list(configs).index(name)}.csv"
                        wall, cpu_s = run_locate(tmp / size, tmp / "rig.yaml", out, extra,
                                                 client if "--scheduler" in extra else None)
                        times[name][size].append(wall)
                        cpu[name][size].append(cpu_s)
                        print(f"  {name}, {size}: {wall:.2f} s wall, {cpu_s:.2f} s CPU", file=sys.stderr, flush=True)
                    big_csv = tmp / f"out-big-{list(configs).index(name)}.csv"
                    if name.startswith("naive"):
                        acc_naive = errors(big_csv, truth)
                    else:
                        if name == "match, default workers":
                            acc_match = errors(big_csv, truth)
                        identical[name] = identical.get(name, True) and \
                            big_csv.read_bytes() == ref_csv.read_bytes()
        finally:
            client.close()
            cluster.close()
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

    rows, per, per_cpu = [], {}, {}
    for name in configs:
        big, small = statistics.median(times[name]["big"]), statistics.median(times[name]["small"])
        per[name] = 1000 * (big - small) / (n_big - N_SMALL)
        per_cpu[name] = 1000 * (statistics.median(cpu[name]["big"]) - statistics.median(cpu[name]["small"])) \
            / (n_big - N_SMALL)
        rows.append((name, per[name], 1000 / per[name], small, per_cpu[name]))
    naive = per["naive, default workers"]   # the baseline: free to use every core too
    one, two = per["match, --workers 1"], per["match, default workers"]
    dask_name = "match, local Dask cluster (2 x 1 thread)"
    dask = per[dask_name]
    ratio, scaling, dask_rel = naive / two, one / two, dask / two - 1

    def per_round(a, b):
        """a's per-pair cost over b's, run by run (each run's configurations ran minutes apart at
        most, so a slow phase of the machine hits both): median and range."""
        r = [((times[a]["big"][i] - times[a]["small"][i]) / (times[b]["big"][i] - times[b]["small"][i]))
             for i in range(repeats)]
        return statistics.median(r), min(r), max(r)

    dask_round = per_round(dask_name, "match, default workers")
    scaling_round = per_round("match, --workers 1", "match, default workers")

    def ok(b):
        return "met" if b else "NOT met"

    lines = ["## batch (whole `locate` process, JPEG pairs 1280x720, boxes given)", "",
             f"{n_big} pairs ({n_scenes} rendered scenes re-used) and a {N_SMALL}-pair folder for the "
             f"start-up cost; per-pair = (T({n_big}) - T({N_SMALL})) / {n_big - N_SMALL}, medians of "
             f"{repeats} interleaved runs, wall-clock, {os.cpu_count()} cores; load average "
             f"{load0:.1f} before, {load1:.1f} after (other jobs share this machine).", "",
             "| JPEG decoder (one 1280x720 image, 1 thread) | CPU ms | pixels = OpenCV grey's |",
             "|---|---:|---|",
             *(f"| {k} | {ms:.2f} | {'yes' if same else 'no'} |" for k, (ms, same) in dec.items()), "",
             "| step of one pair (in one process, 1 thread) | CPU ms |", "|---|---:|",
             *(f"| {k} | {ms:.2f} |" for k, ms in steps.items()), "",
             f"| configuration | ms per pair | pairs/s | start-up + {N_SMALL} pairs (s) | naive / this "
             "| CPU ms per pair | naive / this (CPU) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    cpu_naive = per_cpu["naive, default workers"]
    for name, ms, pps, small, c in rows:
        c_txt, r_txt = f"{c:.1f}", f"{cpu_naive / c:.1f}x"
        lines.append(f"| {name} | {ms:.1f} | {pps:.0f} | {small:.2f} | {naive / ms:.1f}x | {c_txt} | {r_txt} |")
    lines += ["",
              f"- match (default workers) vs naive: **{ratio:.1f}x** lower per-pair cost (target >= "
              f"{TARGET_NAIVE:g}x: {ok(ratio >= TARGET_NAIVE)}); distance error 3-9 m: match "
              f"{acc_match[0]:.2f} % ({acc_match[1]}/{acc_match[2]} ok), naive {acc_naive[0]:.2f} % "
              f"({acc_naive[1]}/{acc_naive[2]} ok); in CPU time per pair (all processes; other "
              f"jobs inflate it less than wall-clock): {cpu_naive / per_cpu['match, default workers']:.1f}x",
              f"- default workers vs --workers 1: **{scaling:.2f}x** throughput (target >= "
              f"{TARGET_SCALING:g}x: {ok(scaling >= TARGET_SCALING)}); run by run: median "
              f"{scaling_round[0]:.2f}x, {scaling_round[1]:.2f}-{scaling_round[2]:.2f}x",
              f"- local Dask cluster vs default workers: **{100 * dask_rel:+.1f} %** per-pair cost "
              f"(target within {100 * TARGET_DASK:.0f} %: {ok(dask_rel <= TARGET_DASK)}); in CPU time "
              f"per pair {100 * (per_cpu[dask_name] / per_cpu['match, default workers'] - 1):+.1f} %; run by "
              f"run: median {100 * (dask_round[0] - 1):+.1f} %, {100 * (dask_round[1] - 1):+.1f} to "
              f"{100 * (dask_round[2] - 1):+.1f} %",
              "- rows of every match configuration byte-identical to the plain in-process path "
              "(np.fromfile + cv2.imdecode grey, read_boxes, locate_pair, the same CSV writer): "
              + ", ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in identical.items())]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
