#!/usr/bin/env python3
"""Navigation lines: accuracy of heading/offset and row lines on simulator scenes, and speed.

    .venv/bin/python benchmarks/bench_navline.py [--quick]

Renders 12 poses of the example rig (1280x720, level, 1.0 m high, rows 3.0 m apart) with the
camera yawed uniformly within +-10 deg and offset within +-0.3 m, once with straight rows
(``row_jitter_m = 0``: the alley's centre line is exact truth) and once with the default
irregular rows (trunks 4 cm sd off the row line), locates the labelled boxes with
``locate_pair`` and fits the rows with ``stereoloc.navline``. Then pools 5-frame sequences,
measures the image bisector's off-centre bias on the rig's geometry, and times the fits.

Baseline, in the same run on the same points: the seed's DL-LS exactly as published (the Fig. 8
reference split on u, ``v = m u + b`` least squares per row, the eq. 14 bisector slope through
the rows' intersection), for the image row deviation, and its bisector put back on the ground
for heading/offset. Targets (issue 8): heading error <= 0.5 deg, offset error <= 3 cm (ground
method, located positions), image row lines within 1.64 deg of the true rows.
``--quick``: 4 poses, 3-frame sequences (smoke run).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

HEADING_TARGET_DEG = 0.5
OFFSET_TARGET_M = 0.03
ROW_TARGET_DEG = 1.64


def located(pair):
    from stereoloc.localisation import locate_pair

    truth = pair.labelled_truth()
    fixes = locate_pair(pair.rig, pair.left, pair.right, [t.box for t in truth])
    keep = [i for i, f in enumerate(fixes) if f.status == "ok"]
    axes = np.array([[fixes[i].axis_x_m, fixes[i].axis_z_m] for i in keep])
    uv = np.array([[fixes[i].u_px, fixes[i].v_px] for i in keep])
    rows = np.array([0 if truth[i].row == "left" else 1 for i in keep])
    true_axes = np.array([[truth[i].axis_x_m, truth[i].axis_z_m] for i in keep])
    contact_cam = np.array([[truth[i].X_m, truth[i].Y_m, truth[i].Z_m] for i in keep])
    return axes, uv, rows, true_axes, contact_cam


def projected_row(pair, x_A, z_range):
    from stereoloc import navline as nl
    from stereoloc.frames import invert_T, transform_points

    zA = np.linspace(*z_range, 80)
    PA = np.stack([np.full_like(zA, x_A), np.zeros_like(zA), zA], 1)
    Pc = transform_points(invert_T(pair.pose.T_alley_cam()), PA)
    return nl.fit_line(pair.rig.left.project(Pc[Pc[:, 2] > 0.3]), frame="image")


def seed_dlls(uv):
    """The seed's published method: Fig. 8 split, eqs. 11-13 per row, eq. 14 bisector."""
    from stereoloc import navline as nl

    u = uv[:, 0]
    ref, thr = u.min(), (u.max() - u.min()) / 2
    l1 = np.abs(ref - u) <= thr
    lines = []
    for m in (l1, ~l1):
        x, y = uv[m, 0], uv[m, 1]
        slope = np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2)   # eq. 12
        b = y.mean() - slope * x.mean()                                                 # eq. 13
        lines.append((slope, b))
    (m1, b1), (m2, b2) = lines
    xi = (b2 - b1) / (m1 - m2)
    yi = m1 * xi + b1
    roots = nl.bisector_slope_seed(m1, m2)
    # the internal bisector points down between the rows: the root whose line passes between
    # the two rows below the intersection
    best = None
    for m in roots:
        d = np.array([1.0, m]) if math.isfinite(m) else np.array([0.0, 1.0])
        line = nl.Line2D((xi, yi), d, "image")
        y_probe = yi + 200.0
        us = [(y_probe - bb) / mm for mm, bb in lines]
        u_c = line.u_at_v([y_probe])[0]
        if min(us) < u_c < max(us):
            best = line
    left_mask = l1 if uv[l1, 0].mean() < uv[~l1, 0].mean() else ~l1
    rows = [nl.Line2D((0.0, b), (1.0, m), "image") for m, b in lines]
    left, right = (rows[0], rows[1]) if left_mask is l1 else (rows[1], rows[0])
    return left, right, best


def accuracy(n_poses: int, jitter_m: float):
    from stereoloc import navline as nl
    from stereoloc.frames import T_alley_G, transform_points
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.rigs import example_rig

    rig = example_rig()
    H = rig.left.image_size.height
    rng = np.random.default_rng(2026)
    rec = {k: [] for k in ("ls", "parallel", "ransac", "spacing", "true axes", "mono",
                           "seed bisector on ground", "image rows", "image rows vs marked",
                           "seed rows")}
    labels_ok = {"ground (side split)": 0, "ground (2-means)": 0, "image (2-means + k-lines)": 0,
                 "image (seed split, no refinement)": 0}
    t_render = 0.0
    for k in range(n_poses):
        yaw = round(float(rng.uniform(-10, 10)), 2)
        off = round(float(rng.uniform(-0.3, 0.3)), 3)
        t0 = time.perf_counter()
        pair = render_pair(rig, orchard_scene(OrchardParams(row_jitter_m=jitter_m), seed=100 + k),
                           CameraPose(yaw_deg=yaw, offset_m=off), seed=100 + k)
        t_render += time.perf_counter() - t0
        axes, uv, rows, true_axes, contact_cam = located(pair)
        for name, kw in (("ls", {}), ("parallel", {"parallel": True}), ("ransac", {"ransac_m": 0.25}),
                         ("spacing", {"row_spacing_m": 3.0})):
            nav = nl.navline_ground(axes, **kw)
            rec[name].append((abs(nav.heading_deg - yaw), abs(nav.offset_m - off)))
        labels_ok["ground (side split)"] += bool(np.all(nl.navline_ground(axes).labels == rows))
        labels_ok["ground (2-means)"] += bool(np.all(nl.navline_ground(axes, classify="kmeans").labels == rows))
        labels_ok["image (2-means + k-lines)"] += bool(np.all(nl.navline_image(uv).labels == rows))
        labels_ok["image (seed split, no refinement)"] += bool(np.all(
            nl.navline_image(uv, classify="reference", refine=False).labels == rows))
        nav = nl.navline_ground(true_axes, parallel=True)
        rec["true axes"].append((abs(nav.heading_deg - yaw), abs(nav.offset_m - off)))
        T_G_cam = pair.rig.mount.T_G_cam()
        nav = nl.navline_ground(nl.ground_from_pixels(uv, pair.rig.left, T_G_cam))
        rec["mono"].append((abs(nav.heading_deg - yaw), abs(nav.offset_m - off)))
        img = nl.navline_image(uv)
        sl, sr, sc = seed_dlls(uv)
        g = nl.ground_line_from_image(sc, pair.rig.left, T_G_cam, v_px=(0.6 * H, H - 1.0))
        h, o = nl.heading_offset(g)
        rec["seed bisector on ground"].append((abs(h - yaw), abs(o - off)))
        T_AG = T_alley_G(yaw, off, 0.0)
        for r, side, x_A, seed_line in ((0, "left", -1.5, sl), (1, "right", 1.5, sr)):
            P = np.zeros((np.sum(rows == r), 3))
            P[:, [0, 2]] = true_axes[rows == r]
            zA = transform_points(T_AG, P)[:, 2]
            truth = projected_row(pair, x_A, (zA.min(), zA.max()))
            marked = nl.fit_line(pair.rig.left.project(contact_cam[rows == r]), frame="image")
            rec["image rows"].append(nl.deviation_deg(getattr(img, side).line, truth))
            rec["image rows vs marked"].append(nl.deviation_deg(getattr(img, side).line, marked))
            rec["seed rows"].append(nl.deviation_deg(seed_line, truth))
    return rec, labels_ok, t_render


def pooled(n_frames: int, seeds):
    from stereoloc import navline as nl
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_sequence
    from stereoloc.sim.rigs import example_rig

    single, newest = [], []
    for seed in seeds:
        seq = render_sequence(example_rig(), orchard_scene(OrchardParams(), seed=seed), speed_mps=1.5,
                              fps=1.0, n_frames=n_frames,
                              start_pose=CameraPose(yaw_deg=4.0, offset_m=0.2), seed=seed)
        pts, T2s = [], []
        for pair, fp in zip(seq, seq.poses):
            axes = located(pair)[0]
            p = fp.pose
            pts.append(axes)
            T2s.append(nl.T2_alley_G(p.yaw_deg, p.offset_m, p.forward_m))
            nav = nl.navline_ground(axes, parallel=True)
            if nav.centre is not None:
                single.append((abs(nav.heading_deg - p.yaw_deg), abs(nav.offset_m - p.offset_m)))
        P, _ = nl.pool_frames(pts, T2s)
        nav = nl.navline_ground(P, parallel=True, ransac_m=0.25)
        last = seq.poses[-1].pose
        newest.append((abs(nav.heading_deg - last.yaw_deg), abs(nav.offset_m - last.offset_m)))
    return np.array(single), np.array(newest)


def bias_table():
    from stereoloc import navline as nl
    from stereoloc.frames import invert_T, transform_points
    from stereoloc.sim import CameraPose
    from stereoloc.sim.rigs import example_rig

    cam = example_rig().left
    W, H = cam.image_size.as_tuple()

    def image_line(pose, x_A):
        zA = np.linspace(3.0, 15.0, 60)
        Pc = transform_points(invert_T(pose.T_alley_cam()),
                              np.stack([np.full_like(zA, x_A), np.zeros_like(zA), zA], 1))
        uv = cam.project(Pc)
        m = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] < H - 0.5)
        return nl.fit_line(uv[m], frame="image")

    out = []
    for yaw in (0.0, 5.0, 10.0):
        for off in (0.0, 0.1, 0.2, 0.3):
            pose = CameraPose(yaw_deg=yaw, offset_m=off)
            B = nl.bisector(image_line(pose, -1.5), image_line(pose, 1.5))
            C = image_line(pose, 0.0)
            g = nl.ground_line_from_image(B, cam, pose.mount().T_G_cam(), v_px=(0.6 * H, H - 1.0))
            h, o = nl.heading_offset(g)
            out.append((yaw, off, B.angle_deg - C.angle_deg, h - yaw, o, o - off))
    return out


def speed(repeats: int):
    from stereoloc import navline as nl
    from stereoloc.frames import T_alley_G, invert_T, transform_points

    rng = np.random.default_rng(0)
    z = np.arange(1.5, 16.0, 1.6)
    pA = np.concatenate([np.stack([np.full_like(z, -1.5), np.zeros_like(z), z], 1),
                         np.stack([np.full_like(z, 1.5), np.zeros_like(z), z + 0.7], 1)])
    p = transform_points(invert_T(T_alley_G(5.0, 0.2)), pA)[:, [0, 2]] + rng.normal(0, 0.03, (2 * len(z), 2))
    uv = np.stack([640 + 800 * p[:, 0] / p[:, 1], 360 + 800 / p[:, 1]], 1)
    out = []
    for name, fn in (("navline_ground", lambda: nl.navline_ground(p)),
                     ("navline_ground --ransac --parallel", lambda: nl.navline_ground(p, ransac_m=0.25, parallel=True)),
                     ("navline_ground --row-spacing-m", lambda: nl.navline_ground(p, row_spacing_m=3.0)),
                     ("navline_image", lambda: nl.navline_image(uv)),
                     ("seed DL-LS (baseline)", lambda: seed_dlls(uv))):
        fn()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        out.append((name, float(np.median(ts)) * 1e3))
    return len(p), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    n_poses = 4 if args.quick else 12
    n_frames, seeds = (3, (11,)) if args.quick else (5, (11, 12, 13))

    print("## Navigation lines (`stereoloc navline`)\n")
    for jit, label in ((0.0, "straight rows (row_jitter_m = 0)"), (0.04, "irregular rows (default, 4 cm sd)")):
        rec, labels_ok, t_render = accuracy(n_poses, jit)
        print(f"### {label}: {n_poses} poses, yaw within +-10 deg, offset within +-0.3 m\n")
        print("| ground-frame fit | heading error mean / max (deg) | offset error mean / max (mm) | target met |")
        print("|---|---|---|---|")
        for name in ("ls", "parallel", "ransac", "spacing", "true axes", "mono", "seed bisector on ground"):
            a = np.array(rec[name])
            met = a[:, 0].max() <= HEADING_TARGET_DEG and a[:, 1].max() <= OFFSET_TARGET_M
            print(f"| {name} | {a[:, 0].mean():.3f} / {a[:, 0].max():.3f} | {1e3 * a[:, 1].mean():.1f} / "
                  f"{1e3 * a[:, 1].max():.1f} | {'yes' if met else 'no'} |")
        print()
        print("| image row lines | deviation mean / max (deg) | within 1.64 deg |")
        print("|---|---|---|")
        for name in ("image rows", "image rows vs marked", "seed rows"):
            a = np.array(rec[name])
            print(f"| {name} | {a.mean():.2f} / {a.max():.2f} | {'yes' if a.max() <= ROW_TARGET_DEG else 'no'} |")
        print()
        print("| row split | images with every trunk in its row |")
        print("|---|---|")
        for name, k in labels_ok.items():
            print(f"| {name} | {k} / {n_poses} |")
        print(f"\n(rendering {t_render:.1f} s, not part of the figures)\n")

    single, newest = pooled(n_frames, seeds)
    print(f"### Pooling {n_frames} frames 1.5 m apart (`--poses`), irregular rows, seeds {list(seeds)}\n")
    print("| | heading error max (deg) | offset error max (mm) |")
    print("|---|---|---|")
    print(f"| single frames | {single[:, 0].max():.3f} | {1e3 * single[:, 1].max():.1f} |")
    print(f"| pooled, newest frame | {newest[:, 0].max():.3f} | {1e3 * newest[:, 1].max():.1f} |\n")

    print("### Image bisector bias (example rig geometry, exact rows 3-15 m ahead)\n")
    print("| yaw_deg | offset_m | image angle bias (deg) | heading error on ground (deg) | implied offset (m) | offset error (m) |")
    print("|---|---|---|---|---|---|")
    for yaw, off, b, dh, o, do in bias_table():
        print(f"| {yaw:.0f} | {off:.1f} | {b:+.2f} | {dh:+.2f} | {o:.3f} | {do:+.3f} |")

    n, times = speed(50 if args.quick else 300)
    print(f"\n### Speed ({n} trunks, median)\n")
    print("| stage | ms |")
    print("|---|---|")
    for name, ms in times:
        print(f"| {name} | {ms:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
