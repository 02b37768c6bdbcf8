"""The calibration report (report.md, report.json, PNG figures) and the calibrated rig file.

``report.json`` holds at least ``rms_left_px``, ``rms_right_px``, ``rms_stereo_px``,
``epipolar_rms_px``, ``square_size_measured_m``, ``views_used`` (a count) and
``views_rejected`` (a list of ``{left, right, reason}``, with ``error_px`` for outliers),
plus per-view figures, parameter standard deviations, coverage, the distortion-model
comparison and the verdict with its reasons. Every file is written atomically; JSON never
holds NaN (null instead).

Figures are drawn by :func:`stereoloc.plots.calibration.calibration_figures` and handed in;
this module writes them (io never imports plots).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from .atomic import atomic_path, write_text_atomic
from .jsonio import write_json

__all__ = ["report_dict", "write_calibration_report", "write_figure", "save_calibrated_rig", "REPORT_FILES"]

REPORT_FILES = ("report.md", "report.json", "view_errors.png", "coverage.png", "view_spread.png",
                "rectified_example.png")


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _coverage_dict(cov) -> dict[str, Any]:
    return {"cells_covered": cov.cells_covered, "span_width": cov.span_u, "span_height": cov.span_v,
            "u_min": cov.u_min, "u_max": cov.u_max, "v_min": cov.v_min, "v_max": cov.v_max,
            "spread": cov.spread(), "heatmap": cov.heatmap.tolist()}


def report_dict(cal, *, unpaired: Sequence[str] = (), inputs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The content of ``report.json`` for a :class:`~stereoloc.calibration.StereoCalibration`."""
    rig = cal.rig
    q = rig.quality
    rejected = []
    for r, e in zip(cal.rejected, cal.rejected_error_px):
        d = {"left": r.left, "right": r.right, "reason": r.reason}
        if math.isfinite(e):
            d["error_px"] = float(e)
        rejected.append(d)
    cams = {}
    for name in ("left", "right"):
        c = getattr(rig, name)
        cams[name] = {"fx_px": c.fx_px, "fy_px": c.fy_px, "cx_px": c.cx_px, "cy_px": c.cy_px,
                      "distortion_model": c.distortion_model, "dist": c.dist.tolist()}
    return {
        "rms_left_px": cal.rms_left_px,
        "rms_right_px": cal.rms_right_px,
        "rms_stereo_px": cal.rms_stereo_px,
        "epipolar_rms_px": cal.epipolar_rms_px,
        "square_size_given_m": cal.board.square_size_m,
        "square_size_measured_m": cal.square_size_measured_m,
        "square_size_std_m": _f(cal.square_size_std_m),
        "views_used": len(cal.views),
        "views_rejected": rejected,
        "unpaired_images": [str(u) for u in unpaired],
        "verdict": cal.verdict,
        "reasons": list(cal.reasons),
        "warnings": list(cal.warnings),
        "distortion_model": cal.distortion,
        "model_selection_heldout_rms_px": {k: _f(v) for k, v in cal.model_selection.items()},
        "outlier_threshold_px": _f(cal.outlier_threshold_px),
        "corners_dropped": cal.corners_dropped,
        "image_size_px": [cal.image_size.width, cal.image_size.height],
        "board": q.board,
        "cameras": cams,
        "baseline_m": rig.baseline_m,
        "rotation_deg": rig.rotation_angle_deg,
        "t_right_left_m": rig.t_right_left_m.tolist(),
        "param_std": dict(cal.param_std),
        "param_std_solver": dict(cal.param_std_solver),
        "param_std_jackknife": {k: v for k, v in cal.param_std_jackknife.items() if k != "depth_rel"},
        "param_std_model": dict(cal.param_std_model),
        "param_std_board": dict(cal.param_std_board),
        "board_shape": _board_shape_dict(cal.board_shape),
        "depth_std_pct": _f(cal.depth_std_pct),
        "depth_check_m": cal.depth_check_m,
        "depth_target_pct": _f(cal.depth_target_pct),
        "corner_refinement": cal.refinement,
        "refinement_heldout_rms_px": {k: _f(v) for k, v in cal.refinement_scores.items()},
        "views": [{"left": v.left, "right": v.right, "n_corners": v.n_corners, "rms_left_px": v.rms_left_px,
                   "rms_right_px": v.rms_right_px, "epipolar_rms_px": v.epipolar_rms_px,
                   "square_size_m": v.square_size_m, "distance_m": v.distance_m} for v in cal.views],
        "coverage": {"left": _coverage_dict(cal.coverage_left), "right": _coverage_dict(cal.coverage_right)},
        "inputs": dict(inputs or {}),
        "date": q.date,
        "software": q.software,
    }


def _board_shape_dict(shape) -> dict[str, Any] | None:
    """The board-flatness check (calibration/flatness.py) as plain numbers; None when not made."""
    if shape is None:
        return None
    return {"bow_mm": shape.bow_mm, "bow_left_mm": shape.bow_left_mm, "bow_right_mm": shape.bow_right_mm,
            "bow_std_mm": shape.bow_std_mm, "not_flat": bool(shape.bent), "views": shape.n_views,
            "shift": dict(shape.shift), "rms_flat_px": shape.rms_flat_px, "rms_bent_px": shape.rms_bent_px}


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(str(x) for x in r) + " |")
    return "\n".join(out)


def _std(cal, key: str, fmt: str) -> str:
    v = cal.param_std.get(key)
    return "" if v is None or not math.isfinite(v) else format(v, fmt)


def _markdown(cal, d: dict[str, Any], figures: Sequence[str]) -> str:
    rig = cal.rig
    sq_rel = cal.square_size_measured_m / cal.board.square_size_m - 1.0
    lines = [
        "# Stereo calibration report",
        "",
        f"**Verdict: {cal.verdict}**",
        "",
        *[f"- {r}" for r in cal.reasons],
        "",
    ]
    if cal.warnings:
        lines += ["Warnings:", "", *[f"- {w}" for w in cal.warnings], ""]
    lines += [
        "## Summary",
        "",
        _md_table(("figure", "value", "what it means"), [
            ("RMS reprojection left", f"{cal.rms_left_px:.3f} px", "corner fit of the left camera"),
            ("RMS reprojection right", f"{cal.rms_right_px:.3f} px", "corner fit of the right camera"),
            ("RMS reprojection stereo", f"{cal.rms_stereo_px:.3f} px", "joint fit of both cameras"),
            ("epipolar error (rectified)", f"{cal.epipolar_rms_px:.3f} px",
             "RMS row difference of the same corner in the rectified images; stereo matching needs it small"),
            ("square size measured", f"{cal.square_size_measured_m * 1000:.3f} mm (given "
             f"{cal.board.square_size_m * 1000:.3f} mm, {100 * sq_rel:+.2f} %)",
             "board size triangulated back with the calibrated rig"),
            ("baseline", f"{rig.baseline_m * 1000:.2f} mm (std {_std(cal, 'baseline_m', '.2e')} m)", ""),
            ("rotation between cameras", f"{rig.rotation_angle_deg:.3f} deg (std {_std(cal, 'rotation_deg', '.3f')} deg)",
             ""),
            (f"depth error at {cal.depth_check_m:g} m", f"{cal.depth_std_pct:.2f} % (1 sigma; needed "
             f"{cal.depth_target_pct:g} % at 3 sigma)",
             "what the calibration's own uncertainty does to every measured distance"),
            ("board flatness", "not checked" if cal.board_shape is None else
             f"bow {cal.board_shape.bow_left_mm:+.2f} / {cal.board_shape.bow_right_mm:+.2f} mm (left / right, "
             f"+-{cal.board_shape.bow_std_mm:.2f}): " + ("NOT flat" if cal.board_shape.bent else "flat"),
             "a bent board fitted to the views; a bend is in the standard deviations when found"),
            ("corner refinement", cal.refinement, _refinement_why(cal)),
            ("views used / rejected", f"{len(cal.views)} / {len(cal.rejected)}", ""),
            ("single corners left out", str(cal.corners_dropped),
             "corners the detector misplaced (residual > 6 robust sigmas and > 1 px)"),
            ("distortion model", cal.distortion, ""),
            ("image size", str(cal.image_size), ""),
            ("board", cal.board.describe(), ""),
        ]),
        "",
        "## Intrinsics (± one standard deviation: the larger of the solver's and a jackknife over views, with the lens-model term)",
        "",
    ]
    rows = []
    for name in ("left", "right"):
        c = getattr(rig, name)
        rows.append((name, f"{c.fx_px:.2f} ± {_std(cal, 'fx_' + name, '.2f')}", f"{c.fy_px:.2f} ± {_std(cal, 'fy_' + name, '.2f')}",
                     f"{c.cx_px:.2f} ± {_std(cal, 'cx_' + name, '.2f')}", f"{c.cy_px:.2f} ± {_std(cal, 'cy_' + name, '.2f')}",
                     "[" + ", ".join(f"{x:.5f}" for x in c.dist) + "]"))
    lines += [_md_table(("camera", "fx [px]", "fy [px]", "cx [px]", "cy [px]", "dist (OpenCV order)"), rows), ""]
    if cal.model_selection:
        lines += ["## Distortion model (held-out reprojection RMS, K-fold over views)", "",
                  _md_table(("model", "held-out RMS [px]", "chosen"),
                            [(k, "not used (failed, or folds back beyond the image)" if not math.isfinite(v) else f"{v:.4f}",
                              "yes" if k == cal.distortion else "")
                             for k, v in cal.model_selection.items()]), ""]
    if cal.refinement_scores:
        lines += ["## Corner refinement (held-out reprojection RMS, K-fold over views)", "",
                  _md_table(("method", "held-out RMS [px]", "chosen"),
                            [(k, "failed" if not math.isfinite(v) else f"{v:.4f}", "yes" if k == cal.refinement else "")
                             for k, v in cal.refinement_scores.items()]), ""]
    lines += ["## Per-pair errors", "",
              _md_table(("left", "right", "corners", "RMS left [px]", "RMS right [px]", "epipolar [px]",
                         "square [mm]", "distance [m]"),
                        [(v.left, v.right, v.n_corners, f"{v.rms_left_px:.3f}", f"{v.rms_right_px:.3f}",
                          f"{v.epipolar_rms_px:.3f}", f"{v.square_size_m * 1000:.3f}", f"{v.distance_m:.2f}")
                         for v in cal.views]), ""]
    if cal.rejected:
        lines += ["## Views left out", "",
                  _md_table(("left", "right", "reason"), [(r.left, r.right, r.reason) for r in cal.rejected]), ""]
    if d.get("unpaired_images"):
        lines += ["## Images without a partner", "", *[f"- {u}" for u in d["unpaired_images"]], ""]
    lines += ["## Coverage", ""]
    rows = []
    for cov in (cal.coverage_left, cal.coverage_right):
        sp = cov.spread()
        rows.append((cov.camera, f"{100 * cov.span_u:.0f} %", f"{100 * cov.span_v:.0f} %",
                     f"{100 * cov.cells_covered:.0f} %", f"{sp['x']:.2f}", f"{sp['y']:.2f}",
                     f"{sp['size']:.2f}", f"{sp['skew']:.2f}"))
    lines += [_md_table(("camera", "width spanned", "height spanned", "cells with corners", "X spread",
                         "Y spread", "size spread", "skew spread"), rows), "",
              "Spread targets (ROS camera_calibration): X 0.7, Y 0.7, size 0.4, skew 0.5.", ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures] + [""]
    lines += [f"_{cal.rig.quality.software}, {cal.rig.quality.date}_", ""]
    return "\n".join(lines)


def write_figure(path: str | os.PathLike, figure) -> Path:
    """Write one figure atomically as PNG: a matplotlib Figure, or an image array (BGR uint8)."""
    path = Path(path)
    if hasattr(figure, "savefig"):
        with atomic_path(path) as tmp:
            figure.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
        return path
    from .images import write_image

    return write_image(path, figure)


def write_calibration_report(cal, report_dir: str | os.PathLike, *, unpaired: Sequence[str] = (),
                             inputs: dict[str, Any] | None = None,
                             figures: Mapping[str, Any] | None = None) -> list[Path]:
    """Write report.json, report.md and the given figures into ``report_dir``.

    ``figures`` maps file names to figures (see :func:`write_figure`), as
    :func:`stereoloc.plots.calibration.calibration_figures` draws them; ``None`` or empty
    (or ``False``) writes none. Returns the paths written.
    """
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = report_dict(cal, unpaired=unpaired, inputs=inputs)
    figs = [write_figure(out / name, f) for name, f in dict(figures or {}).items()]
    written = [write_json(out / "report.json", d)]
    written.append(write_text_atomic(out / "report.md", _markdown(cal, d, [str(f) for f in figs])))
    return written + figs


def save_calibrated_rig(cal, path: str | os.PathLike) -> Path:
    """Write the calibrated rig (with its quality block) as stereoloc YAML."""
    from .rig import save_rig

    note = (f"calibrated by stereoloc from {len(cal.views)} pairs ({len(cal.rejected)} left out); "
            f"verdict {cal.verdict}")
    return save_rig(cal.rig, path, note=note)


def _refinement_why(cal) -> str:
    """How the corner refinement was chosen (the report's table)."""
    finite = {k: v for k, v in cal.refinement_scores.items() if v == v}
    if not finite:
        return ""
    best = min(finite, key=finite.get)
    if best == cal.refinement:
        return "chosen by held-out reprojection error on these views"
    return (f"held-out reprojection error preferred {best}, whose corners alone saw the board bent (a bias "
            f"of those corners); the next method that saw it flat")
