"""Positioning errors against surveyed ground truth: per-trunk errors, summaries, distance bins.

The report answers "how far off are the trunk positions?" the way field papers publish it
(matched distance, actual distance, error %, x and z, a mean "inaccuracy" row) and in forms
that do not mislead: a percent error on x = 0.40 m says little, so absolute errors in metres,
RMSE and a per-distance breakdown come with it, and, given the rig, the depth error the
stereo geometry predicts, ``sigma_Z(Z) = Z**2 * sigma_d / (f * B)``.

All positions are in the orchard ground frame G of docs/conventions.md: ``x_m`` right,
``z_m`` forward, of the trunk's *front ground-contact point*; ``distance_m`` is the horizontal
distance from the left camera's foot point (what a laser rangefinder held there reads).

Stages, in the order the data flows::

    match(truth, measured, mode="position"|"id", gate_m=0.5) -> Matching
    evaluate(truth, measured, ...) -> ErrorReport     (matching + rows + summary + bins)

This module takes values (:class:`TruthTrunk`, :class:`MeasuredTrunk`); the matching is
:mod:`stereoloc.matching` (re-exported here); reading the files is :mod:`stereoloc.io.truth`
and :mod:`stereoloc.io.tables`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import ValidationError
# The matching and its values live in stereoloc.matching; re-exported here, where the report's
# users (io.truth, io.tables, cli.report, examples) have always found them.
from .matching import (DEFAULT_GATE_M, MATCH_MODES, MatchedPair, Matching, MeasuredTrunk, TruthTrunk,
                       assign_gated, match, match_by_id, match_by_position)

__all__ = [
    "MATCH_MODES",
    "DEFAULT_GATE_M",
    "DEFAULT_BIN_M",
    "DEFAULT_SIGMA_DISPARITY_PX",
    "TruthTrunk",
    "MeasuredTrunk",
    "MatchedPair",
    "Matching",
    "TrunkError",
    "DistanceBin",
    "ErrorReport",
    "assign_gated",
    "match",
    "match_by_position",
    "match_by_id",
    "trunk_errors",
    "summarize",
    "distance_bins",
    "evaluate",
    "sigma_z_theory_m",
    "focal_baseline_from_rig",
    "horizontal_from_slant",
    "percent_error",
]

DEFAULT_BIN_M = 1.0
#: Disparity noise assumed for the theoretical depth error when none is given: about what
#: semi-global matching with sub-pixel refinement achieves on textured bark.
DEFAULT_SIGMA_DISPARITY_PX = 0.25
OK = "ok"

_NAN = float("nan")


# -- values ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrunkError:
    """One row of the per-trunk table. Percent errors are ``100 |measured - actual| / |actual|``
    (NaN when the actual value is 0); ``abs_*_m`` are absolute errors in metres;
    ``position_error_m`` is the distance between the two points in G."""

    group: str | None
    id: str | None
    image: str | None
    measured_id: str | None
    distance_measured_m: float
    distance_actual_m: float
    distance_error_pct: float
    x_measured_m: float
    x_actual_m: float
    x_error_pct: float
    z_measured_m: float
    z_actual_m: float
    z_error_pct: float
    abs_distance_error_m: float
    abs_x_error_m: float
    abs_z_error_m: float
    position_error_m: float
    sigma_distance_m: float = _NAN
    sigma_x_m: float = _NAN
    sigma_z_m: float = _NAN


@dataclass(frozen=True)
class DistanceBin:
    """Errors of the trunks whose actual distance is in ``[lo_m, hi_m)``.

    ``recall`` = matched / (matched + missed); ``sigma_z_theory_m`` = the depth error the rig's
    geometry predicts at the bin's centre (NaN without a rig)."""

    lo_m: float
    hi_m: float
    matched: int
    missed: int
    recall: float
    mean_distance_error_pct: float
    max_distance_error_pct: float
    rmse_distance_m: float
    mean_abs_distance_m: float
    mean_x_error_pct: float
    mean_abs_x_m: float
    mean_z_error_pct: float
    mean_abs_z_m: float
    sigma_z_theory_m: float = _NAN


@dataclass(frozen=True)
class ErrorReport:
    """Everything ``stereoloc report`` prints: per-trunk rows, the summary, distance bins and the
    matching they come from. :meth:`to_dict` is the JSON contract
    ``{"summary": {...}, "rows": [...], "bins": [...], "missed": [...], "false_positives": [...]}``."""

    rows: tuple[TrunkError, ...]
    summary: dict
    bins: tuple[DistanceBin, ...]
    matching: Matching
    has_sigma: bool = False
    focal_px: float | None = None
    baseline_m: float | None = None
    sigma_disparity_px: float = DEFAULT_SIGMA_DISPARITY_PX

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {
            "summary": dict(self.summary),
            "rows": [asdict(r) for r in self.rows],
            "bins": [asdict(b) for b in self.bins],
            "missed": [_truth_record(t) for t in self.matching.missed],
            "false_positives": [_measured_record(m) for m in self.matching.false_positives],
        }


def _truth_record(t: TruthTrunk) -> dict:
    return {"group": t.group, "id": t.id, "image": t.image, "x_m": t.x_m, "z_m": t.z_m,
            "distance_m": t.actual_distance_m}


def _measured_record(m: MeasuredTrunk) -> dict:
    return {"image": m.image, "group": m.group, "id": m.id, "det_id": m.det_id, "x_m": m.x_m,
            "z_m": m.z_m, "distance_m": m.measured_distance_m}


# -- geometry helpers ------------------------------------------------------------------------
def percent_error(measured, actual):
    """``100 |measured - actual| / |actual|``, elementwise; NaN where ``actual`` is 0 or NaN."""
    m = np.asarray(measured, dtype=float)
    a = np.asarray(actual, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = 100.0 * np.abs(m - a) / np.abs(a)
    p = np.where(np.abs(a) > 0, p, np.nan)
    return float(p) if p.ndim == 0 else p


def horizontal_from_slant(slant_m, height_m):
    """Horizontal distance from the camera's foot point of a ground point whose straight-line
    range from the optical centre, ``height_m`` above the ground, is ``slant_m``:
    ``sqrt(slant^2 - h^2)``. (G's origin lies straight below the optical centre, so camera
    pitch and roll do not enter.)

    Raises
    ------
    ValidationError
        When a range is shorter than the height (it cannot reach the ground).
    """
    s = np.asarray(slant_m, dtype=float)
    h = float(height_m)
    if not (math.isfinite(h) and h > 0):
        raise ValidationError(f"must be a positive height, got {height_m!r}", field="mount_height_m")
    bad = np.isfinite(s) & (s < h)
    if np.any(bad):
        raise ValidationError(f"slant range {float(s[bad].flat[0]):g} m is shorter than the mount "
                              f"height {h:g} m", field="distance_m")
    d = np.sqrt(np.maximum(s * s - h * h, 0.0))
    return float(d) if d.ndim == 0 else d


def sigma_z_theory_m(z_m, focal_px: float, baseline_m: float,
                     sigma_disparity_px: float = DEFAULT_SIGMA_DISPARITY_PX):
    """Depth error stereo geometry predicts: ``sigma_Z = Z**2 * sigma_d / (f * B)``.

    Parameters
    ----------
    z_m : float or (N,) float
        Depth (distance along the optical axis), metres.
    focal_px : float
        Focal length of the rectified images, pixels.
    baseline_m : float
        Distance between the optical centres, metres.
    sigma_disparity_px : float
        1-sigma disparity error, pixels.
    """
    if not (focal_px > 0 and baseline_m > 0 and sigma_disparity_px >= 0):
        raise ValidationError(f"need focal_px > 0, baseline_m > 0, sigma_disparity_px >= 0; got "
                              f"{focal_px}, {baseline_m}, {sigma_disparity_px}", field="sigma_z")
    z = np.asarray(z_m, dtype=float)
    s = z * z * float(sigma_disparity_px) / (float(focal_px) * float(baseline_m))
    return float(s) if s.ndim == 0 else s


def focal_baseline_from_rig(rig) -> tuple[float, float]:
    """``(focal_px, baseline_m)`` for :func:`sigma_z_theory_m` from a :class:`~stereoloc.rig.StereoRig`.

    Uses the rectified focal length when :mod:`stereoloc.rectification` is available (that is
    the focal length disparities are measured with), else the mean of the left camera's fx, fy.
    """
    focal = None
    try:
        from .rectification import rectify  # noqa: PLC0415 (a later stage, optional here)

        if rig.image_size is not None:
            focal = float(rectify(rig).focal_px)
    except ImportError:
        focal = None
    if focal is None or not math.isfinite(focal):
        focal = 0.5 * (rig.left.fx_px + rig.left.fy_px)
    return focal, float(rig.baseline_m)


# -- errors, summary, bins -------------------------------------------------------------------
def trunk_errors(matching: Matching) -> list[TrunkError]:
    """Per-trunk error rows of the matched pairs, in truth order."""
    rows = []
    for p in matching.pairs:
        t, m = p.truth, p.measured
        d_act = t.actual_distance_m
        d_meas = m.measured_distance_m
        mx, mz = m.x_m, m.z_m
        rows.append(TrunkError(
            group=t.group if t.group is not None else (t.image if t.image else None),
            id=t.id if t.id is not None else m.id,
            image=t.image or m.image,
            measured_id=m.id,
            distance_measured_m=d_meas,
            distance_actual_m=d_act,
            distance_error_pct=percent_error(d_meas, d_act),
            x_measured_m=mx,
            x_actual_m=t.x_m,
            x_error_pct=percent_error(mx, t.x_m),
            z_measured_m=mz,
            z_actual_m=t.z_m,
            z_error_pct=percent_error(mz, t.z_m),
            abs_distance_error_m=abs(d_meas - d_act),
            abs_x_error_m=abs(mx - t.x_m),
            abs_z_error_m=abs(mz - t.z_m),
            position_error_m=p.gap_m,
            sigma_distance_m=m.sigma_distance_m,
            sigma_x_m=m.sigma_x_m,
            sigma_z_m=m.sigma_z_m,
        ))
    return rows


def _finite(values) -> np.ndarray:
    a = np.asarray(list(values), dtype=float)
    return a[np.isfinite(a)]


def _mean(values) -> float:
    a = _finite(values)
    return float(a.mean()) if a.size else _NAN


def _median(values) -> float:
    a = _finite(values)
    return float(np.median(a)) if a.size else _NAN


def _max(values) -> float:
    a = _finite(values)
    return float(a.max()) if a.size else _NAN


def _rms(values) -> float:
    a = _finite(values)
    return float(np.sqrt(np.mean(a * a))) if a.size else _NAN


_QUANTITIES = (("distance", "distance_measured_m", "distance_actual_m"),
               ("x", "x_measured_m", "x_actual_m"),
               ("z", "z_measured_m", "z_actual_m"))


def summarize(rows: Sequence[TrunkError], matching: Matching) -> dict:
    """The summary of the JSON contract.

    Per quantity ``q`` in ``distance, x, z``: ``mean_q_error_pct`` (the papers' "inaccuracy"
    row), ``median_q_error_pct``, ``max_q_error_pct``, ``rmse_q_m``, ``mean_abs_q_m``,
    ``max_abs_q_m``, ``bias_q_m`` (mean of measured - actual); ``mean_position_error_m``,
    ``rmse_position_m``; counts ``matched, missed, false, unsurveyed, excluded`` (by status);
    ``recall`` and ``precision``. Statistics over rows where the value is defined (an actual
    x of 0 has no percent error); NaN (JSON null) when none is.
    """
    s: dict = {
        "matched": len(matching.pairs),
        "missed": len(matching.missed),
        "false": len(matching.false_positives),
        "unsurveyed": len(matching.unsurveyed),
        "excluded": dict(matching.excluded),
        "excluded_total": int(sum(matching.excluded.values())),
        "match": matching.mode,
        "gate_m": matching.gate_m,
        "grouping": matching.grouping,
    }
    n_truth = s["matched"] + s["missed"]
    n_meas = s["matched"] + s["false"]
    s["recall"] = s["matched"] / n_truth if n_truth else _NAN
    s["precision"] = s["matched"] / n_meas if n_meas else _NAN
    for q, mk, ak in _QUANTITIES:
        pct = [getattr(r, f"{q}_error_pct") for r in rows]
        signed = [getattr(r, mk) - getattr(r, ak) for r in rows]
        s[f"mean_{q}_error_pct"] = _mean(pct)
        s[f"median_{q}_error_pct"] = _median(pct)
        s[f"max_{q}_error_pct"] = _max(pct)
        s[f"rmse_{q}_m"] = _rms(signed)
        s[f"mean_abs_{q}_m"] = _mean(np.abs(signed))
        s[f"max_abs_{q}_m"] = _max(np.abs(signed))
        s[f"bias_{q}_m"] = _mean(signed)
    s["mean_position_error_m"] = _mean(r.position_error_m for r in rows)
    s["rmse_position_m"] = _rms(r.position_error_m for r in rows)
    return s


def distance_bins(rows: Sequence[TrunkError], missed: Sequence[TruthTrunk] = (), *,
                  bin_m: float = DEFAULT_BIN_M, focal_px: float | None = None,
                  baseline_m: float | None = None,
                  sigma_disparity_px: float = DEFAULT_SIGMA_DISPARITY_PX) -> list[DistanceBin]:
    """Errors by actual distance in bins ``[k bin_m, (k + 1) bin_m)``, from the nearest to the
    farthest occupied bin (empty bins between them are kept, with NaN statistics).

    With ``focal_px`` and ``baseline_m``, each bin carries the theoretical depth error at its
    centre (the ground distance stands in for the depth Z: they agree for trunks near the
    optical axis of a level camera)."""
    if not (math.isfinite(bin_m) and bin_m > 0):
        raise ValidationError(f"must be a positive width, got {bin_m!r}", field="bin_m")
    d_rows = np.array([r.distance_actual_m for r in rows], dtype=float)
    d_missed = np.array([t.actual_distance_m for t in missed], dtype=float)
    alld = np.concatenate([d_rows, d_missed])
    alld = alld[np.isfinite(alld)]
    if alld.size == 0:
        return []
    k_rows = np.floor(d_rows / bin_m)
    k_missed = np.floor(d_missed / bin_m)
    bins = []
    for k in range(int(np.floor(alld.min() / bin_m)), int(np.floor(alld.max() / bin_m)) + 1):
        sel = [r for r, kk in zip(rows, k_rows) if kk == k]
        n_missed = int(np.sum(k_missed == k))
        lo, hi = k * bin_m, (k + 1) * bin_m
        n = len(sel)
        sig = (sigma_z_theory_m(0.5 * (lo + hi), focal_px, baseline_m, sigma_disparity_px)
               if focal_px and baseline_m else _NAN)
        bins.append(DistanceBin(
            lo_m=float(lo), hi_m=float(hi), matched=n, missed=n_missed,
            recall=n / (n + n_missed) if n + n_missed else _NAN,
            mean_distance_error_pct=_mean(r.distance_error_pct for r in sel),
            max_distance_error_pct=_max(r.distance_error_pct for r in sel),
            rmse_distance_m=_rms(r.distance_measured_m - r.distance_actual_m for r in sel),
            mean_abs_distance_m=_mean(r.abs_distance_error_m for r in sel),
            mean_x_error_pct=_mean(r.x_error_pct for r in sel),
            mean_abs_x_m=_mean(r.abs_x_error_m for r in sel),
            mean_z_error_pct=_mean(r.z_error_pct for r in sel),
            mean_abs_z_m=_mean(r.abs_z_error_m for r in sel),
            sigma_z_theory_m=sig,
        ))
    return bins


def evaluate(truth: Sequence[TruthTrunk], measured: Sequence[MeasuredTrunk], *,
             match_mode: str = "position", gate_m: float = DEFAULT_GATE_M,
             bin_m: float = DEFAULT_BIN_M, focal_px: float | None = None,
             baseline_m: float | None = None,
             sigma_disparity_px: float = DEFAULT_SIGMA_DISPARITY_PX) -> ErrorReport:
    """Match, compute the per-trunk errors, the summary and the distance bins.

    Parameters
    ----------
    truth : sequence of TruthTrunk
    measured : sequence of MeasuredTrunk
    match_mode : ``"position"`` (gated optimal assignment in G per image/group) or ``"id"``
    gate_m : float
        Largest distance in G between a matched measurement and its trunk (position matching).
    bin_m : float
        Width of the distance bins.
    focal_px, baseline_m : float, optional
        Rig geometry for the theoretical depth error (see :func:`focal_baseline_from_rig`).
    sigma_disparity_px : float
        Disparity noise for the theoretical depth error.
    """
    if not truth:
        raise ValidationError("the truth has no trunks", field="truth")
    m = match(truth, measured, mode=match_mode, gate_m=gate_m)
    rows = trunk_errors(m)
    summary = summarize(rows, m)
    bins = distance_bins(rows, m.missed, bin_m=bin_m, focal_px=focal_px, baseline_m=baseline_m,
                         sigma_disparity_px=sigma_disparity_px)
    summary["bin_m"] = float(bin_m)
    if focal_px and baseline_m:
        summary.update(focal_px=float(focal_px), baseline_m=float(baseline_m),
                       sigma_disparity_px=float(sigma_disparity_px))
    has_sigma = any(math.isfinite(v) for r in rows
                    for v in (r.sigma_distance_m, r.sigma_x_m, r.sigma_z_m))
    return ErrorReport(tuple(rows), summary, tuple(bins), m, has_sigma, focal_px, baseline_m,
                       sigma_disparity_px)
