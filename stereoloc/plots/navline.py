"""Pictures of the navigation lines, in the seed's colours: blue row lines, red centre line,
green positioning points (grey crosses where RANSAC rejected them), hand-marked points as red
rings.

* :func:`annotate` / :func:`write_annotated`: lines drawn on the original left image (OpenCV
  drawing, full resolution).
* :func:`write_top_view`: a matplotlib top view of the ground frame G (ground method).
"""
from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["BLUE", "RED", "GREEN", "GREY", "annotate", "write_annotated", "write_top_view"]

# BGR, as OpenCV draws
BLUE = (255, 0, 0)
RED = (0, 0, 255)
GREEN = (0, 200, 0)
GREY = (160, 160, 160)


def _segment(line, v_top: float, width: int, height: int):
    """The part of an image line below row ``v_top`` inside the image, as two int points, or
    None when it misses the image."""
    import cv2

    uv = line.u_of_v()
    if uv is None:     # horizontal: across the image at its row
        v = line.point[1]
        p, q = (-10.0 * width, v), (11.0 * width, v)
    else:
        a, b = uv
        v0, v1 = max(v_top, -0.5), height - 0.5
        p, q = (a * v0 + b, v0), (a * v1 + b, v1)
    big = 1 << 20
    pts = [tuple(int(round(min(max(c, -big), big))) for c in xy) for xy in (p, q)]
    ok, p1, p2 = cv2.clipLine((0, 0, width, height), pts[0], pts[1])
    return (p1, p2) if ok else None


def annotate(image: np.ndarray, nav, *, uv_px=None, image_rows=None, marked=None) -> np.ndarray:
    """A copy of ``image`` (H, W[, 3]) with the rows and the centre line of ``nav`` drawn.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8
        The original left image (BGR).
    nav : NavLine
    uv_px : (N, 2) float, optional
        The positioning points ``nav`` was computed from (or, for the ground method, the
        trunks' image points in the same order), drawn as dots.
    image_rows : dict, optional
        ``{"left": Line2D, "right": Line2D}`` image lines to draw instead of ``nav``'s own
        (the ground method's rows fitted in the image).
    marked : dict, optional
        Hand-marked points ``{"left": (N, 2), "right": (M, 2)}``.
    """
    import cv2

    from ..lines import bisector

    img = image.copy()
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    thick = max(2, int(round(min(h, w) / 240)))
    radius = max(3, int(round(min(h, w) / 160)))

    if image_rows is not None:
        rows = [image_rows.get("left"), image_rows.get("right")]
    elif nav.method == "image":
        rows = [nav.left.line, nav.right.line]
    else:
        rows = [None, None]
    centre = None
    if nav.method == "image":
        centre = nav.centre
    elif rows[0] is not None and rows[1] is not None:
        centre = bisector(rows[0], rows[1])

    pts = np.zeros((0, 2)) if uv_px is None else np.asarray(uv_px, dtype=float).reshape(-1, 2)
    finite = pts[np.all(np.isfinite(pts), axis=1)]
    v_top = float(finite[:, 1].min()) - 0.08 * h if len(finite) else 0.0
    lines = [(r, BLUE) for r in rows if r is not None] + ([(centre, RED)] if centre is not None else [])
    for line, colour in lines:
        seg = _segment(line, v_top, w, h)
        if seg is not None:
            cv2.line(img, seg[0], seg[1], colour, thick, cv2.LINE_AA)

    labels = nav.labels if len(nav.labels) == len(pts) else np.zeros(len(pts), int)
    for (u, v), lab in zip(pts, labels):
        if not (math.isfinite(u) and math.isfinite(v)):
            continue
        c = (int(round(u)), int(round(v)))
        if lab >= 0:
            cv2.circle(img, c, radius, GREEN, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(img, c, GREY, cv2.MARKER_TILTED_CROSS, 3 * radius, thick, cv2.LINE_AA)
    if marked:
        for side in ("left", "right"):
            for u, v in np.asarray(marked.get(side, np.zeros((0, 2)))).reshape(-1, 2):
                cv2.circle(img, (int(round(u)), int(round(v))), radius + 2, RED, max(1, thick // 2),
                           cv2.LINE_AA)

    if nav.method == "ground" and nav.centre is not None:
        text = (f"{nav.status}  heading {nav.heading_deg:+.1f} deg  offset {nav.offset_m:+.2f} m"
                f"  spacing {nav.spacing_m:.2f} m")
    else:
        text = f"{nav.status}  {nav.left.n_inliers} + {nav.right.n_inliers} points"
    scale = max(0.5, min(h, w) / 720)
    tw = max(1, int(round(1.5 * scale)))
    (tx, ty), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, tw)
    org = (int(10 * scale), int(10 * scale) + ty)
    x0, y0, x1, y1 = org[0] - 6, org[1] - ty - 6, org[0] + tx + 6, org[1] + base + 6
    roi = img[max(y0, 0):y1, max(x0, 0):x1]
    roi[:] = (roi * 0.35).astype(img.dtype)        # darken behind the text (any background)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale, (255, 255, 255), tw,
                cv2.LINE_AA)
    return img


def write_annotated(path: str | os.PathLike, image: np.ndarray, nav, **kw):
    """:func:`annotate` and write the result atomically (format from the suffix)."""
    from ..io.images import write_image

    return write_image(path, annotate(image, nav, **kw))


def write_top_view(path: str | os.PathLike, nav, xz_m, *, extent_m: float | None = None):
    """A top view of G: trunks (x_m, z_m), the rows (blue), the centre line (red), the camera.

    Parameters
    ----------
    nav : NavLine
        A ground-method result.
    xz_m : (N, 2) float
        The points ``nav`` was computed from.
    """
    from ..io.atomic import atomic_path
    from . import pyplot

    plt = pyplot()
    p = np.asarray(xz_m, dtype=float).reshape(-1, 2)
    fin = np.all(np.isfinite(p), axis=1)
    labels = nav.labels if len(nav.labels) == len(p) else np.zeros(len(p), int)
    fig, ax = plt.subplots(figsize=(5, 7), dpi=100)
    zmax = float(np.nanmax(p[fin, 1])) + 1.0 if np.any(fin) else 10.0
    zmin = min(0.0, float(np.nanmin(p[fin, 1])) - 1.0) if np.any(fin) else 0.0
    t = np.array([zmin - 1.0, zmax + 1.0])
    if nav.method == "ground":
        for row in (nav.left, nav.right):
            if row.line is not None:
                d = row.line.d
                s = (t - row.line.point[1]) / d[1] if abs(d[1]) > 1e-9 else t
                xy = row.line.at(s)
                ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=2, label=f"{row.side} row")
        if nav.centre is not None:
            d = nav.centre.d
            s = (t - nav.centre.point[1]) / d[1] if abs(d[1]) > 1e-9 else t
            xy = nav.centre.at(s)
            ax.plot(xy[:, 0], xy[:, 1], color="red", lw=2, label="centre line")
    m = fin & (labels >= 0)
    ax.scatter(p[m, 0], p[m, 1], s=25, color="tab:green", label="trunks", zorder=3)
    m = fin & (labels < 0)
    if np.any(m):
        ax.scatter(p[m, 0], p[m, 1], s=40, marker="x", color="0.5", label="rejected", zorder=3)
    ax.annotate("", xy=(0, 1.0), xytext=(0, 0), arrowprops=dict(arrowstyle="->", lw=2))
    ax.plot([0], [0], "ks", ms=6, label="camera")
    ax.set_xlabel("x_m (right)")
    ax.set_ylabel("z_m (forward)")
    ax.set_aspect("equal", adjustable="datalim")
    if extent_m:
        ax.set_xlim(-extent_m, extent_m)
    ttl = nav.status
    if nav.centre is not None and math.isfinite(nav.heading_deg):
        ttl += f": heading {nav.heading_deg:+.2f} deg, offset {nav.offset_m:+.3f} m"
    ax.set_title(ttl, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return path
