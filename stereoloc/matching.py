"""Matching located trunks to surveyed ground truth: the two input values and the assignment.

:class:`TruthTrunk` (a surveyed reference point: the laser rangefinder's and tape's x, z or
distance) and :class:`MeasuredTrunk` (a row of ``locate``'s output, or of another tool's table)
are paired by :func:`match` into a :class:`Matching`: by position (an optimal assignment within
a gate, per image or shooting group, :func:`assign_gated`) or by trunk id. The error tables
built on a matching are :mod:`stereoloc.evaluation`, which re-exports everything here.

All positions are in the orchard ground frame G of docs/conventions.md: ``x_m`` right,
``z_m`` forward, of the trunk's *front ground-contact point*; ``distance_m`` is the horizontal
distance from the left camera's foot point.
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
    "TruthTrunk",
    "MeasuredTrunk",
    "MatchedPair",
    "Matching",
    "assign_gated",
    "match",
    "match_by_position",
    "match_by_id",
]

MATCH_MODES = ("position", "id")
#: Default gate of the position matching: a measured trunk farther than this from a surveyed
#: one is never matched to it. Half a typical plant spacing (1.4 - 1.8 m) would be too loose
#: for neighbouring trunks; 0.5 m is well above the errors a working rig makes at 8 m.
DEFAULT_GATE_M = 0.5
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
