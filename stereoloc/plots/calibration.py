"""Calibration figures: per-pair errors, corner coverage, view spread, a rectified pair.

Each function takes a :class:`~stereoloc.calibration.StereoCalibration` and returns a
``matplotlib.figure.Figure`` (built without pyplot, so nothing needs closing) or, for the
rectified pair, an image array. Nothing is written here: :mod:`stereoloc.io.calibreport`
writes what :func:`calibration_figures` draws.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["calibration_figures", "figure_view_errors", "figure_coverage", "figure_view_spread",
           "rectified_pair_image"]


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def calibration_figures(cal, example_pair=None) -> dict:
    """The report's figures by file name: ``view_errors.png``, ``coverage.png``,
    ``view_spread.png`` (Figures) and, given ``example_pair`` ``(left, right)`` original images,
    ``rectified_example.png`` (a BGR uint8 image)."""
    out = {"view_errors.png": figure_view_errors(cal), "coverage.png": figure_coverage(cal),
           "view_spread.png": figure_view_spread(cal)}
    if example_pair is not None:
        out["rectified_example.png"] = rectified_pair_image(cal.rig, *example_pair)
    return out


def figure_view_errors(cal):
    """Bar chart of every pair's left / right RMS reprojection error (px), used and rejected."""
    used = list(cal.views)
    rej = [(r, e) for r, e in zip(cal.rejected, cal.rejected_error_px) if np.isfinite(e)]
    labels = [Path(v.left).stem for v in used] + [Path(r.left).stem for r, _ in rej]
    n = len(labels)
    fig = _figure((max(6.0, 0.32 * n + 2), 3.6))
    ax = fig.subplots()
    x = np.arange(len(used))
    ax.bar(x - 0.2, [v.rms_left_px for v in used], 0.4, label="left", color="#4C72B0")
    ax.bar(x + 0.2, [v.rms_right_px for v in used], 0.4, label="right", color="#DD8452")
    used_max = max([max(v.rms_left_px, v.rms_right_px) for v in used] + [cal.rms_stereo_px])
    thr = cal.outlier_threshold_px if np.isfinite(cal.outlier_threshold_px) else used_max
    top = max(1.4 * used_max, 2.0 * thr)       # a 100 px outlier must not flatten the good views
    if rej:
        xr = np.arange(len(used), n)
        vals = np.array([e for _, e in rej])
        ax.bar(xr, np.minimum(vals, top), 0.6, color="#C44E52", hatch="//", label="left out (max of L/R)")
        for x, v in zip(xr, vals):
            if v > top:
                ax.text(x, top * 0.97, f"{v:.0f} px" if v >= 10 else f"{v:.1f} px", rotation=90,
                        ha="center", va="top", fontsize=7, color="w")
    ax.set_ylim(0, top)
    if np.isfinite(cal.outlier_threshold_px):
        ax.axhline(cal.outlier_threshold_px, color="k", ls="--", lw=1,
                   label=f"outlier threshold {cal.outlier_threshold_px:.2f} px")
    ax.axhline(cal.rms_stereo_px, color="0.5", ls=":", lw=1, label=f"stereo RMS {cal.rms_stereo_px:.2f} px")
    ax.set_xticks(np.arange(n))
    ax.set_xticklabels(labels, rotation=90, fontsize=7)
    ax.set_ylabel("RMS reprojection error [px]")
    ax.set_title("Per-pair reprojection error")
    ax.legend(fontsize=7, loc="upper left")
    return fig


def figure_coverage(cal):
    """Heatmaps of corner counts per image cell for both cameras, with every corner drawn."""
    W, H = cal.image_size.width, cal.image_size.height
    fig = _figure((11, 11 * H / W / 2 + 1.0))
    axes = fig.subplots(1, 2)
    fig.subplots_adjust(wspace=0.35)
    for ax, cov in zip(axes, (cal.coverage_left, cal.coverage_right)):
        im = ax.imshow(cov.heatmap, extent=(-0.5, W - 0.5, H - 0.5, -0.5), cmap="viridis",
                       interpolation="nearest", vmin=0)
        ax.scatter(cov.uv_px[:, 0], cov.uv_px[:, 1], s=1.5, c="w", alpha=0.5, lw=0)
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_title(f"{cov.camera}: {100 * cov.cells_covered:.0f} % of cells, "
                     f"{100 * cov.span_u:.0f} % width x {100 * cov.span_v:.0f} % height", fontsize=9)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
        fig.colorbar(im, ax=ax, fraction=0.03, label="corners per cell")
    return fig


def figure_view_spread(cal):
    """ROS-style spread of the left views in X, Y, size and skew (each in [0, 1])."""
    from ..calibration import SPREAD_TARGETS

    cov = cal.coverage_left
    fig = _figure((6, 3))
    ax = fig.subplots()
    keys = ("x", "y", "size", "skew")
    for k, key in enumerate(keys):
        vals = np.asarray(getattr(cov, key))
        ax.scatter(vals, np.full(vals.shape, k), s=12, alpha=0.7)
        sp = cov.spread()[key]
        ax.text(1.03, k, f"spread {sp:.2f} (target {SPREAD_TARGETS[key]:.1f})", va="center", fontsize=8)
    ax.set_yticks(range(len(keys)))
    ax.set_yticklabels(["X", "Y", "size", "skew"])
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("per-view value (ROS camera_calibration definitions)")
    ax.set_title("Spread of the left views")
    return fig


def rectified_pair_image(rig, left, right, *, n_lines: int = 16) -> np.ndarray:
    """One pair rectified with ``rig``, side by side, with horizontal lines across both (BGR uint8).

    A good calibration puts the same scene point on the same row in both halves; that is
    what the lines let one check by eye.
    """
    import cv2

    from ..rectification import rectify

    rl, rr = rectify(rig).rectify_images(left, right)
    img = np.hstack([rl, rr])
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    h = img.shape[0]
    colours = ((0, 200, 0), (0, 0, 230), (230, 120, 0))
    for k, y in enumerate(np.linspace(h / (n_lines + 1), h - h / (n_lines + 1), n_lines)):
        cv2.line(img, (0, int(round(y))), (img.shape[1] - 1, int(round(y))), colours[k % 3], 1, cv2.LINE_AA)
    cv2.line(img, (rl.shape[1], 0), (rl.shape[1], h - 1), (255, 255, 255), 2)
    return img
