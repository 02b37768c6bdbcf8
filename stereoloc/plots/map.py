"""The map's top view: trees with their σ ellipses (3σ, exaggerated when tiny) and ids, the
trajectory, the row lines. Drawn here; written by :func:`stereoloc.io.mapfiles.write_map_png`."""
from __future__ import annotations

import numpy as np

__all__ = ["map_figure"]


def map_figure(trees, trajectory, rows=None, *, title: str = "stereoloc map (frame M)", truth=None):
    """A matplotlib Figure: x_m across, z_m up (forward). ``trees``: MapTree values (with
    ``cov_xz_m2``), ``trajectory``: MapPose values, ``rows``: RowsResult or None, ``truth``:
    optional TreeTruth values drawn as crosses."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    fig = Figure(figsize=(6.5, 8.0))
    ax = fig.add_subplot(1, 1, 1)
    for t in trees:
        ok = t.status == "ok"
        ax.plot(t.x_m, t.z_m, "o", ms=4, color="tab:green" if ok else "tab:orange")
        c = np.array([[t.sigma_x_m ** 2, t.cov_xz_m2], [t.cov_xz_m2, t.sigma_z_m ** 2]])
        if np.all(np.isfinite(c)):
            w, v = np.linalg.eigh(c)
            ang = np.degrees(np.arctan2(v[1, 1], v[0, 1]))
            ax.add_patch(Ellipse((t.x_m, t.z_m), 6 * np.sqrt(max(w[1], 0)), 6 * np.sqrt(max(w[0], 0)),
                                 angle=ang, fill=False, lw=0.8, color="tab:green" if ok else "tab:orange"))
        ax.annotate(str(t.tree_id), (t.x_m, t.z_m), xytext=(3, 3), textcoords="offset points", fontsize=6)
    if truth:
        ax.plot([t.x_m for t in truth], [t.z_m for t in truth], "x", ms=4, color="k", label="truth")
    xs = [p.x_m for p in trajectory]
    zs = [p.z_m for p in trajectory]
    ax.plot(xs, zs, "-", color="tab:blue", lw=1.2, label="trajectory")
    if rows is not None and rows.centre is not None and len(zs):
        zz = np.array([np.nanmin([t.z_m for t in trees] + zs) - 1, np.nanmax([t.z_m for t in trees] + zs) + 1])
        for name, line in list(rows.lines.items()) + [("centre", rows.centre)]:
            p, d = line.p, line.d
            tt = (zz - p[1]) / d[1] if abs(d[1]) > 1e-9 else np.array([-10, 10])
            seg = p[None] + tt[:, None] * d[None]
            ax.plot(seg[:, 0], seg[:, 1], "--" if name == "centre" else "-", lw=0.8,
                    color="tab:red" if name == "centre" else "0.5")
    ax.set_xlabel("x_m (right)")
    ax.set_ylabel("z_m (forward)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title + "  (ellipses: 3σ)", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    return fig
