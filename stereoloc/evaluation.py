"""Positioning errors against surveyed ground truth: matching, per-trunk errors, summaries.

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

This module takes values (:class:`TruthTrunk`, :class:`MeasuredTrunk`); reading the files is
:mod:`stereoloc.io.truth` and :mod:`stereoloc.io.tables`.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import PurePosixPath
from typing import Iterable, Sequence

import numpy as np

from .errors import ValidationError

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

MATCH_MODES = ("position", "id")
#: Default gate of the position matching: a measured trunk farther than this from a surveyed
#: one is never matched to it. Half a typical plant spacing (1.4 - 1.8 m) would be too loose
#: for neighbouring trunks; 0.5 m is well above the errors a working rig makes at 8 m.
DEFAULT_GATE_M = 0.5
DEFAULT_BIN_M = 1.0
#: Disparity noise assumed for the theoretical depth error when none is given: about what
#: semi-global matching with sub-pixel refinement achieves on textured bark.
DEFAULT_SIGMA_DISPARITY_PX = 0.25
OK = "ok"

_NAN = float("nan")


# -- values ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TruthTrunk:
    """One surveyed trunk.

    Parameters
    ----------
    x_m, z_m : float
        Front ground-contact point in G, metres (NaN when only a range was surveyed).
    distance_m : float
        Horizontal distance from the left camera's foot point, metres; NaN when not surveyed
        (then ``hypot(x_m, z_m)`` is used). A slant range has already been converted
        (see :func:`horizontal_from_slant`); the range as read is ``distance_slant_m``.
    id : str or None
        Trunk id (needed for ``match="id"``).
    group : str or None
        Shooting position (one camera placement); trunks of different groups are never matched
        to each other.
    image : str or None
        The left image taken at this position (ties the truth to ``locate``'s ``image`` column).
    line : int or None
        Line in the truth file, for messages.
    """

    x_m: float = _NAN
    z_m: float = _NAN
    distance_m: float = _NAN
    id: str | None = None
    group: str | None = None
    image: str | None = None
    distance_slant_m: float = _NAN
    line: int | None = None

    @property
    def has_position(self) -> bool:
        return math.isfinite(self.x_m) and math.isfinite(self.z_m)

    @property
    def actual_distance_m(self) -> float:
        """The surveyed range when there is one, else ``hypot(x, z)``."""
        if math.isfinite(self.distance_m):
            return self.distance_m
        return math.hypot(self.x_m, self.z_m) if self.has_position else _NAN

    @property
    def label(self) -> str:
        """Where this trunk sits, for messages: its group/image and id or file line."""
        where = self.group or self.image or ""
        who = self.id if self.id is not None else (f"line {self.line}" if self.line else "?")
        return f"{where}/{who}" if where else str(who)


@dataclass(frozen=True)
class MeasuredTrunk:
    """One trunk position the system measured (a row of ``locate``'s output or any table).

    ``x_m, z_m, distance_m`` as in :class:`TruthTrunk`; ``status`` other than ``"ok"`` keeps the
    row out of the matching (it is counted by status). ``det_id`` is ``locate``'s box index in
    its image and is never used to match; ``id`` is a trunk id from another source (a tracker,
    a hand-made table). ``sigma_*_m`` are the 1-sigma uncertainties ``locate`` predicts.
    """

    x_m: float
    z_m: float
    distance_m: float = _NAN
    id: str | None = None
    image: str | None = None
    group: str | None = None
    status: str = OK
    det_id: str | None = None
    sigma_x_m: float = _NAN
    sigma_z_m: float = _NAN
    sigma_distance_m: float = _NAN
    line: int | None = None

    @property
    def has_position(self) -> bool:
        return math.isfinite(self.x_m) and math.isfinite(self.z_m)

    @property
    def measured_distance_m(self) -> float:
        if math.isfinite(self.distance_m):
            return self.distance_m
        return math.hypot(self.x_m, self.z_m) if self.has_position else _NAN

    @property
    def label(self) -> str:
        where = self.image or self.group or ""
        who = (self.id if self.id is not None else
               f"det {self.det_id}" if self.det_id is not None else
               f"line {self.line}" if self.line else "?")
        return f"{where}/{who}" if where else str(who)


@dataclass(frozen=True)
class MatchedPair:
    """A surveyed trunk and the measurement assigned to it; ``gap_m`` = their distance in G
    (NaN when either side has no x/z)."""

    truth: TruthTrunk
    measured: MeasuredTrunk
    gap_m: float


@dataclass(frozen=True)
class Matching:
    """The outcome of :func:`match`.

    ``pairs`` in truth order; ``missed`` = truth without a measurement; ``false_positives`` =
    valid measurements without a surveyed trunk; ``excluded`` = counts of measured rows left out
    by status (``{"no_disparity": 2}``); ``unsurveyed`` = valid measurements from images/groups
    the truth does not cover (neither matched nor false: nobody surveyed there).
    """

    pairs: tuple[MatchedPair, ...]
    missed: tuple[TruthTrunk, ...]
    false_positives: tuple[MeasuredTrunk, ...]
    excluded: dict[str, int] = field(default_factory=dict)
    unsurveyed: tuple[MeasuredTrunk, ...] = ()
    mode: str = "position"
    gate_m: float = DEFAULT_GATE_M
    grouping: str | None = None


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


# -- matching --------------------------------------------------------------------------------
def assign_gated(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one assignment under a gate.

    Among all assignments that use only pairs with ``cost <= gate``, return one with the most
    pairs and, among those, the smallest total cost (scipy's Hungarian solver on a matrix
    where pairs beyond the gate cost more than any complete gated assignment could).

    Parameters
    ----------
    cost : (N, M) float
        Pair costs; NaN or inf = impossible.
    gate : float

    Returns
    -------
    rows, cols : (K,) int
        Matched index pairs, sorted by row.
    """
    from scipy.optimize import linear_sum_assignment

    c = np.asarray(cost, dtype=float)
    if c.ndim != 2:
        raise ValidationError(f"expected an (N, M) cost matrix, got shape {c.shape}", field="cost")
    if c.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    ok = np.isfinite(c) & (c <= gate)
    if not ok.any():
        return np.zeros(0, int), np.zeros(0, int)
    # Every allowed pair costs at most `gate`, and at most min(N, M) pairs exist; a forbidden
    # pair costing more than all of them together is never preferred to one more allowed pair.
    big = (abs(float(gate)) + 1.0) * (min(c.shape) + 1) * 4.0
    work = np.where(ok, c, big)
    r, k = linear_sum_assignment(work)
    keep = ok[r, k]
    return r[keep], k[keep]


def _image_parts(name: str) -> tuple[str, ...]:
    """An image path as lower-case components (``\\`` and ``/`` alike, no root, no ``.``)."""
    return tuple(p.lower() for p in PurePosixPath(str(name).replace("\\", "/")).parts
                 if p not in ("/", ".", ""))


def _same_image(truth_parts: tuple[str, ...], measured_parts: tuple[str, ...]) -> bool:
    """Two image paths name the same image when the shorter is the tail of the longer
    (``pos1/left.png`` fits ``/data/field/pos1/left.png``); a truth name without a suffix fits
    any suffix (``IMG_0001`` fits ``IMG_0001.JPG``)."""
    n = min(len(truth_parts), len(measured_parts))
    tp, mp = list(truth_parts[-n:]), list(measured_parts[-n:])
    if "." not in tp[-1] and "." in mp[-1]:
        mp[-1] = mp[-1].rsplit(".", 1)[0]
    return tp == mp


def _grouping(truth: Sequence[TruthTrunk], measured: Sequence[MeasuredTrunk]) -> str | None:
    """How truth and measurements are split into independent groups: by ``image`` when both
    sides name images, else by ``group`` when both sides have one, else one pool."""
    t_img = any(t.image for t in truth)
    m_img = any(m.image for m in measured)
    if t_img and m_img:
        for t in truth:
            if not t.image:
                raise ValidationError(f"truth trunk {t.label} has no image while others do; give "
                                      "every row an image (or none)", field="image")
        return "image"
    if any(t.group for t in truth) and any(m.group for m in measured):
        return "group"
    places = {t.group for t in truth if t.group} | {t.image for t in truth if t.image}
    n_groups = len({t.group for t in truth if t.group}) or len({t.image for t in truth if t.image})
    if n_groups > 1:
        raise ValidationError(f"the truth has {n_groups} shooting groups ({', '.join(sorted(places))}) "
                              "but the measured table has no image or group column to say which "
                              "measurement belongs to which", field="image")
    return None


def _keyed(truth, measured, grouping):
    """Split into ``{key: (truth list, measured list)}`` and the measured rows nobody surveyed."""
    if grouping is None:
        return {None: (list(truth), list(measured))}, []
    if grouping == "group":
        tkey = {id(t): t.group or "" for t in truth}
        groups: dict = {}
        for t in truth:
            groups.setdefault(tkey[id(t)], ([], []))[0].append(t)
        unsurveyed = []
        for m in measured:
            k = m.group or ""
            (groups[k][1] if k in groups else unsurveyed).append(m)
        return groups, unsurveyed
    groups = {}
    parts_of = {}
    for t in truth:
        k = "/".join(_image_parts(t.image))
        groups.setdefault(k, ([], []))[0].append(t)
        parts_of[k] = _image_parts(t.image)
    unsurveyed = []
    for m in measured:
        mp = _image_parts(m.image or "")
        hits = [k for k, tp in parts_of.items() if mp and _same_image(tp, mp)]
        if len(hits) > 1:
            raise ValidationError(f"image {m.image!r} fits several surveyed images "
                                  f"({', '.join(hits)}); name the images by their folders too",
                                  field="image")
        (groups[hits[0]][1] if hits else unsurveyed).append(m)
    return groups, unsurveyed


def _valid_measured(measured: Iterable[MeasuredTrunk]) -> tuple[list[MeasuredTrunk], dict[str, int]]:
    valid, excluded = [], Counter()
    for m in measured:
        status = (m.status or OK).strip()
        if status != OK:
            excluded[status] += 1
        elif not m.has_position:
            excluded["no_position"] += 1
        else:
            valid.append(m)
    return valid, dict(sorted(excluded.items()))


def _gap(t: TruthTrunk, m: MeasuredTrunk) -> float:
    if t.has_position and m.has_position:
        return math.hypot(m.x_m - t.x_m, m.z_m - t.z_m)
    return _NAN


def match_by_position(truth: Sequence[TruthTrunk], measured: Sequence[MeasuredTrunk], *,
                      gate_m: float = DEFAULT_GATE_M) -> Matching:
    """Match per image/group by an optimal gated assignment in G (see :func:`assign_gated`).

    Raises
    ------
    ValidationError
        When ``gate_m`` is not positive, a surveyed trunk has no x/z (only a range: match by id
        instead), or the groups cannot be told apart.
    """
    if not (math.isfinite(gate_m) and gate_m > 0):
        raise ValidationError(f"must be a positive distance, got {gate_m!r}", field="gate_m")
    for t in truth:
        if not t.has_position:
            raise ValidationError(f"truth trunk {t.label} has no x_m/z_m; matching by position needs "
                                  "them (match by id instead)", field="x_m")
    valid, excluded = _valid_measured(measured)
    grouping = _grouping(truth, measured)
    groups, unsurveyed = _keyed(truth, valid, grouping)
    pair_of: dict[int, MatchedPair] = {}
    false: list[MeasuredTrunk] = []
    for ts, ms in groups.values():
        if not ts:
            false.extend(ms)
            continue
        xz_truth_m = np.array([[t.x_m, t.z_m] for t in ts], dtype=float).reshape(-1, 2)
        xz_measured_m = np.array([[m.x_m, m.z_m] for m in ms], dtype=float).reshape(-1, 2)
        cost = np.linalg.norm(xz_truth_m[:, None, :] - xz_measured_m[None, :, :], axis=2)
        r, k = assign_gated(cost, gate_m)
        used = set(k.tolist())
        for i, j in zip(r.tolist(), k.tolist()):
            pair_of[id(ts[i])] = MatchedPair(ts[i], ms[j], float(cost[i, j]))
        false.extend(m for j, m in enumerate(ms) if j not in used)
    pairs = tuple(pair_of[id(t)] for t in truth if id(t) in pair_of)
    missed = tuple(t for t in truth if id(t) not in pair_of)
    return Matching(pairs, missed, tuple(false), excluded, tuple(unsurveyed), "position",
                    float(gate_m), grouping)


def match_by_id(truth: Sequence[TruthTrunk], measured: Sequence[MeasuredTrunk]) -> Matching:
    """Match per image/group by the trunk ``id`` on both sides (never ``det_id``).

    Measurements without an id are false positives (nothing says which trunk they are).

    Raises
    ------
    ValidationError
        When a side has no ids at all, a truth trunk lacks an id, or an id repeats within a group.
    """
    if not any(t.id is not None for t in truth):
        raise ValidationError("the truth has no trunk ids; match by position instead", field="id")
    for t in truth:
        if t.id is None:
            raise ValidationError(f"truth trunk {t.label} has no id (matching by id)", field="id")
    valid, excluded = _valid_measured(measured)
    if valid and not any(m.id is not None for m in valid):
        hint = (" (det_id is a box index within an image, not a trunk id)"
                if any(m.det_id is not None for m in valid) else "")
        raise ValidationError("the measured table has no trunk ids" + hint +
                              "; match by position instead", field="id")
    grouping = _grouping(truth, measured)
    groups, unsurveyed = _keyed(truth, valid, grouping)
    pair_of: dict[int, MatchedPair] = {}
    false: list[MeasuredTrunk] = []
    for key, (ts, ms) in groups.items():
        index: dict[str, TruthTrunk] = {}
        for t in ts:
            if t.id in index:
                raise ValidationError(f"truth id {t.id!r} appears twice in {key or 'the table'}",
                                      field="id")
            index[t.id] = t
        seen: set[str] = set()
        for m in ms:
            if m.id is not None and m.id in seen:
                raise ValidationError(f"measured id {m.id!r} appears twice in {key or 'the table'}",
                                      field="id")
            if m.id is not None:
                seen.add(m.id)
            t = index.get(m.id) if m.id is not None else None
            if t is None:
                false.append(m)
            else:
                pair_of[id(t)] = MatchedPair(t, m, _gap(t, m))
    pairs = tuple(pair_of[id(t)] for t in truth if id(t) in pair_of)
    missed = tuple(t for t in truth if id(t) not in pair_of)
    return Matching(pairs, missed, tuple(false), excluded, tuple(unsurveyed), "id", _NAN, grouping)


def match(truth: Sequence[TruthTrunk], measured: Sequence[MeasuredTrunk], *, mode: str = "position",
          gate_m: float = DEFAULT_GATE_M) -> Matching:
    """Match measurements to surveyed trunks, ``mode`` = ``"position"`` or ``"id"``."""
    if mode == "position":
        return match_by_position(truth, measured, gate_m=gate_m)
    if mode == "id":
        return match_by_id(truth, measured)
    raise ValidationError(f"must be one of {', '.join(MATCH_MODES)}, got {mode!r}", field="match")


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
