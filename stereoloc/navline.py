"""Tree-row lines and the navigation centre line, in the image or on the ground.

Two methods:

* **Image plane** (:func:`navline_image`), as in the navigation-line seed (DL-LS): the trunks'
  positioning points (box bottom-midpoints, ``(u_px, v_px)`` in the original left image) are
  split into the left and right row, each row is fitted with a line, and the centre line is
  the angle bisector of the two (the seed's eq. 14). Lines are fitted by total least squares,
  so rows that are vertical in the image (the normal case) are as well-posed as any other;
  the bisector is built from direction vectors and never divides by a slope.
* **Ground frame** (:func:`navline_ground`): the trunks' axes ``(axis_x_m, axis_z_m)`` in the
  orchard ground frame G (docs/conventions.md) are split and fitted the same way, optionally
  with RANSAC (a metric inlier threshold), with the two rows constrained parallel, and with a
  known row spacing. The centre line then gives what a controller needs: ``heading_deg``
  (angle from the centre line's forward direction to the camera's forward axis, > 0 when the
  camera is turned right, towards +x), ``offset_m`` (the camera's perpendicular distance from
  the centre line, > 0 right of it) and ``spacing_m``. Those are exactly the ``yaw_deg`` and
  ``offset_m`` of :func:`stereoloc.frames.T_alley_G`.

Several frames: :func:`pool_frames` brings several frames' points into the newest frame's G from
their poses, and :func:`navline_pooled` fits them and gives every frame's heading and offset.
:func:`image_rows` gives the image lines of a ground result's rows;
:func:`stereoloc.naveval.compare_with_marked` puts image lines beside hand-marked root points
(the seed's 4-degree criterion).

The pieces live in their own modules and are re-exported here, so ``stereoloc.navline`` keeps
every name it had: :mod:`stereoloc.lines` (``Line2D``, ``fit_line``, ``fit_line_ransac``,
``fit_parallel_lines``, ``bisector``, ``bisector_slope_seed``, ``deviation_deg``),
:mod:`stereoloc.rowsplit` (``classify_reference``, ``classify_kmeans``, ``lateral_direction``),
:mod:`stereoloc.ground` (``ground_from_pixels``, ``ground_line_from_image``) and
:mod:`stereoloc.frames` (``T2_alley_G``).

Values are frozen dataclasses (:class:`~stereoloc.lines.Line2D`, :class:`RowFit`,
:class:`NavLine`, :class:`PooledNavLine`); stages are functions. A failure is a ``status`` on
the result (:data:`STATUSES`), never an exception, an infinite slope or a NaN line.

Coordinates: the image frame is ``(u, v)`` pixels (u right, v down), "forward" along a row is
up the image (-v). The ground frame is ``(x, z)`` metres of G seen from above (x right,
z forward), "forward" is +z.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import ValidationError
from .frames import T2_alley_G, T2_alley_ground  # noqa: F401  (T2_alley_ground: deprecated alias, 0.2.0)
from .ground import ground_from_pixels, ground_line_from_image
from .lines import (FRAMES, Line2D, as_points_2d, bisector, bisector_slope_seed, deviation_deg,
                    fit_line, fit_line_ransac, fit_parallel_lines, right_normal, rms_distance)
from .naveval import SEED_CRITERION_DEG, compare_with_marked
from .rowsplit import (CLASSIFIERS, classify_kmeans, classify_reference, lateral_direction,
                       split_rows)

__all__ = [
    "FRAMES",
    "STATUSES",
    "CLASSIFIERS",
    "SEED_CRITERION_DEG",
    "Line2D",
    "RowFit",
    "NavLine",
    "PooledNavLine",
    "fit_line",
    "fit_line_ransac",
    "fit_parallel_lines",
    "classify_reference",
    "classify_kmeans",
    "lateral_direction",
    "bisector",
    "bisector_slope_seed",
    "deviation_deg",
    "heading_offset",
    "navline_image",
    "navline_ground",
    "pool_frames",
    "navline_pooled",
    "image_rows",
    "compare_with_marked",
    "T2_alley_G",
    "ground_line_from_image",
    "ground_from_pixels",
]

#: Status values of :class:`NavLine` and :class:`RowFit`.
STATUSES = {
    "ok": "both rows fitted, centre line valid",
    "no_points": "no usable points",
    "too_few_points": "a row has fewer points than needed for a line (heading/offset from the "
                      "other row only when the row spacing is known)",
    "one_row": "all points belong to one row (heading/offset only when the row spacing is known)",
    "collinear": "all points lie on one line across the rows: no row can be fitted",
    "degenerate_row": "a row's points coincide, so it has no direction",
}

#: Relative size of the smaller singular value below which a point set counts as one line.
_COLLINEAR_REL = 1e-9


@dataclass(frozen=True, eq=False)
class RowFit:
    """One fitted tree row.

    Parameters
    ----------
    side : {"left", "right"}
    line : Line2D or None
        ``None`` when the row could not be fitted (see ``status``).
    index : (N,) int
        Indices (into the method's input points) of the points assigned to this row.
    inliers : (N,) bool
        Which of those points the line was fitted to (all, without RANSAC).
    rms : float
        RMS perpendicular residual of the inliers, in the frame's unit (px or m); NaN without
        a line.
    status : str
        ``"ok"``, ``"too_few_points"`` or ``"degenerate_row"``.
    """

    side: str
    line: Line2D | None
    index: np.ndarray
    inliers: np.ndarray
    rms: float
    status: str

    def __post_init__(self):
        for name, dtype in (("index", int), ("inliers", bool)):
            a = np.array(getattr(self, name), dtype=dtype).reshape(-1)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_points(self) -> int:
        return int(len(self.index))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def to_dict(self) -> dict:
        return {"side": self.side, "status": self.status,
                "line": None if self.line is None else self.line.to_dict(),
                "n_points": self.n_points, "n_inliers": self.n_inliers,
                "inliers": [int(i) for i in self.index[self.inliers]],
                "outliers": [int(i) for i in self.index[~self.inliers]],
                "rms": self.rms}


@dataclass(frozen=True, eq=False)
class NavLine:
    """The result of :func:`navline_image` or :func:`navline_ground`.

    Parameters
    ----------
    method : {"image", "ground"}
    status : str
        One of :data:`STATUSES`.
    left, right : RowFit
    centre : Line2D or None
        The navigation centre line (angle bisector of the rows), in the method's frame.
    heading_deg : float
        Ground method: angle from the centre line's forward direction to the camera's forward
        axis, > 0 when the camera is turned right. Image method: NaN.
    offset_m : float
        Ground method: the camera's perpendicular distance from the centre line, > 0 right of
        it. Image method: NaN.
    spacing_m : float
        Ground method: distance between the rows where the camera is. Image method: NaN.
    labels : (N,) int
        Per input point: 0 left row, 1 right row, -1 rejected (RANSAC outlier).
    n_points : int
    notes : tuple of str
    """

    method: str
    status: str
    left: RowFit
    right: RowFit
    centre: Line2D | None
    heading_deg: float = math.nan
    offset_m: float = math.nan
    spacing_m: float = math.nan
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    n_points: int = 0
    notes: tuple[str, ...] = ()

    def __post_init__(self):
        labels = np.array(self.labels, dtype=int).reshape(-1)
        labels.setflags(write=False)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "notes", tuple(self.notes))

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        return {"method": self.method, "status": self.status,
                "status_text": STATUSES.get(self.status, ""),
                "frame": "image (u_px, v_px), original left image" if self.method == "image"
                else "ground G (x_m, z_m)",
                "heading_deg": self.heading_deg, "offset_m": self.offset_m,
                "spacing_m": self.spacing_m,
                "centre": None if self.centre is None else self.centre.to_dict(),
                "left": self.left.to_dict(), "right": self.right.to_dict(),
                "n_points": self.n_points,
                "n_rejected": int(np.count_nonzero(self.labels < 0)),
                "notes": list(self.notes)}



def heading_offset(centre: Line2D) -> tuple[float, float]:
    """``(heading_deg, offset_m)`` of the camera (at G's origin, looking along +z) relative to
    a ground centre line.

    ``heading_deg`` is the angle from the line's forward direction to the camera's forward
    axis, > 0 when the camera is turned right; ``offset_m`` is the camera's signed
    perpendicular distance from the line, > 0 when it is right of it. For rows along the alley
    frame's z axis, these are the ``yaw_deg`` and ``offset_m`` of
    :func:`stereoloc.frames.T_alley_G`.
    """
    if centre.frame != "ground":
        raise ValidationError("heading and offset need a ground-frame line", field="frame")
    return -centre.angle_deg, float(centre.signed_distance(np.zeros((1, 2)))[0])



# -- the two methods --------------------------------------------------------------------------
def _fit_row(side: str, idx: np.ndarray, points: np.ndarray, frame: str, *,
             ransac: float | None, min_points: int, rng) -> RowFit:
    idx = np.asarray(idx, dtype=int)
    p = points[idx]
    if len(idx) < min_points:
        return RowFit(side, None, idx, np.zeros(len(idx), bool), math.nan, "too_few_points")
    if ransac is None:
        line, inl = fit_line(p, frame=frame), np.ones(len(idx), bool)
    else:
        line, inl = fit_line_ransac(p, ransac, frame=frame, rng=rng)
        if line is not None and frame == "ground":
            line, inl = _nearest_row(p, line, inl, ransac, min_points=min_points, rng=rng)
        if line is not None and np.count_nonzero(inl) < min_points:
            return RowFit(side, None, idx, inl, math.nan, "too_few_points")
    if line is None:
        return RowFit(side, None, idx, np.zeros(len(idx), bool), math.nan, "degenerate_row")
    return RowFit(side, line, idx, inl, rms_distance(line, p[inl]), "ok")


#: A second line found among a row's RANSAC outliers replaces the first when it lies nearer the
#: camera, runs within this angle of it and has at least this share of its inliers (and at least
#: three): the trunks of the next row over can outnumber the alley's own row in one frame.
_NEAR_ROW_MAX_ANGLE_DEG = 10.0
_NEAR_ROW_MIN_SHARE = 0.5


def _nearest_row(p, line, inl, threshold, *, min_points, rng, max_rounds=2):
    """Sequential RANSAC on a ground row's outliers, keeping the well-supported line that is
    nearest to the camera (G's origin): the alley's row, not the next one."""
    for _ in range(max_rounds):
        rest = np.flatnonzero(~inl)
        need = max(3, min_points, int(math.ceil(_NEAR_ROW_MIN_SHARE * np.count_nonzero(inl))))
        if len(rest) < need:
            break
        cand, cin = fit_line_ransac(p[rest], threshold, frame="ground", rng=rng)
        if cand is None or np.count_nonzero(cin) < need:
            break
        near = abs(cand.signed_distance(np.zeros((1, 2)))[0]) < abs(line.signed_distance(np.zeros((1, 2)))[0])
        if not (near and deviation_deg(cand, line) <= _NEAR_ROW_MAX_ANGLE_DEG):
            break
        new = np.zeros_like(inl)
        new[rest[cin]] = True
        line, inl = cand, new
    return line, inl


def _lateral(points: np.ndarray, frame: str, direction: np.ndarray | None) -> np.ndarray:
    if direction is None:
        return points[:, 0].copy()
    return points @ right_normal(direction, frame)


def _rows_from_labels(points, labels, frame, *, ransac, min_points, rng):
    left = _fit_row("left", np.flatnonzero(labels == 0), points, frame,
                    ransac=ransac, min_points=min_points, rng=rng)
    right = _fit_row("right", np.flatnonzero(labels == 1), points, frame,
                     ransac=ransac, min_points=min_points, rng=rng)
    return left, right


def _refine_labels(points, labels, frame, *, ransac, min_points, rng, max_iter=10):
    """k-lines: give every point to the nearer of the two fitted rows and refit, until the
    split stops changing (fixes points near the vanishing point that a split on the lateral
    coordinate alone puts in the wrong row)."""
    left, right = _rows_from_labels(points, labels, frame, ransac=ransac, min_points=min_points,
                                    rng=rng)
    for _ in range(max_iter):
        if left.line is None or right.line is None:
            break
        dl = np.abs(left.line.signed_distance(points))
        dr = np.abs(right.line.signed_distance(points))
        new = np.where(dl <= dr, 0, 1)
        if np.array_equal(new, labels) or min(np.count_nonzero(new == 0),
                                              np.count_nonzero(new == 1)) < min_points:
            break
        labels = new
        left, right = _rows_from_labels(points, labels, frame, ransac=ransac,
                                        min_points=min_points, rng=rng)
    return labels, left, right


def _all_collinear(points: np.ndarray) -> bool:
    q = points - points.mean(axis=0)
    scale = float(np.max(np.abs(q))) if len(q) else 0.0
    if scale == 0.0:
        return True
    s = np.linalg.svd(q / scale, compute_uv=False)
    return len(s) < 2 or s[1] <= _COLLINEAR_REL * max(s[0], 1e-300) or s[1] < 1e-12


def _rows_coincide(left: RowFit, right: RowFit, points: np.ndarray, min_separation: float) -> bool:
    """True when the two "rows" are one row split in two: each group's points lie on the other
    group's line (median distance within ``min_separation`` or 3 residual RMS)."""
    for a, b in ((left, right), (right, left)):
        pb = points[b.index[b.inliers]]
        tol = max(min_separation, 3.0 * (a.rms if math.isfinite(a.rms) else 0.0))
        if np.median(np.abs(a.line.signed_distance(pb))) > tol:
            return False
    return True


def _shifted_row(line: Line2D, side: str, spacing: float) -> Line2D:
    """The centre line from one row: the row moved half the row spacing into the alley."""
    shift = (spacing / 2.0) * (1.0 if side == "left" else -1.0)
    return Line2D(line.foot(np.zeros((1, 2)))[0] + shift * line.normal, line.d, line.frame)


def _labels_out(n, left: RowFit, right: RowFit) -> np.ndarray:
    labels = np.full(n, -1, int)
    labels[left.index[left.inliers]] = 0
    labels[right.index[right.inliers]] = 1
    return labels


def _empty_row(side):
    return RowFit(side, None, np.zeros(0, int), np.zeros(0, bool), math.nan, "too_few_points")


def _navline(points, frame, *, classify, reference, threshold, ransac, parallel, row_spacing,
             min_points, min_separation, rng, direction_fn, refine, anchor,
             max_row_angle_deg):
    """Shared pipeline of both methods (see :func:`navline_image`, :func:`navline_ground`)."""
    if classify not in CLASSIFIERS:
        raise ValidationError(f"unknown classifier {classify!r}; known: {', '.join(CLASSIFIERS)}",
                              field="classify")
    if min_points < 2:
        raise ValidationError(f"min_points must be >= 2, got {min_points}", field="min_points")
    p = as_points_2d(points)
    finite = np.all(np.isfinite(p), axis=1) if len(p) else np.zeros(0, bool)
    notes = []
    if len(p) and not np.all(finite):
        notes.append(f"{int(np.count_nonzero(~finite))} non-finite points ignored")
    keep = np.flatnonzero(finite)
    q = p[keep]
    n = len(p)
    if len(q) == 0:
        return NavLine(frame, "no_points", _empty_row("left"), _empty_row("right"), None,
                       labels=np.full(n, -1, int), n_points=n, notes=tuple(notes))
    direction = direction_fn(q) if direction_fn is not None and len(q) >= 3 else None
    labels = split_rows(_lateral(q, frame, direction), classify, frame=frame,
                        reference=reference, threshold=threshold, row_spacing=row_spacing)
    fit = {"ransac": ransac, "min_points": min_points, "rng": rng}
    if refine and min(np.count_nonzero(labels == 0), np.count_nonzero(labels == 1)) >= min_points:
        labels, left, right = _refine_labels(q, labels, frame, **fit)
    else:
        left, right = _rows_from_labels(q, labels, frame, **fit)

    if _is_one_row(q, left, right, min_points=min_points, min_separation=min_separation):
        return _one_row_result(q, keep, n, frame, notes, fit=fit, row_spacing=row_spacing,
                               max_row_angle_deg=max_row_angle_deg)
    for row, other in ((left, right), (right, left)):
        if row.status != "ok":
            return _missing_row_result(row, other, left, right, keep, n, frame, notes,
                                       row_spacing=row_spacing)

    L, R = left.line, right.line
    if parallel or row_spacing is not None:
        pl = q[left.index[left.inliers]]
        pr = q[right.index[right.inliers]]
        pair = fit_parallel_lines(pl, pr, frame=frame, spacing=row_spacing)
        if pair is not None:
            L, R = pair
            left = RowFit("left", L, left.index, left.inliers, rms_distance(L, pl), "ok")
            right = RowFit("right", R, right.index, right.inliers, rms_distance(R, pr), "ok")
    used = q[np.concatenate([left.index[left.inliers], right.index[right.inliers]])]
    status = "ok"
    centre = bisector(L, R, anchor=anchor(used))
    heading = offset = spacing = math.nan
    if frame == "ground":
        heading, offset = heading_offset(centre)
        foot = centre.foot(np.zeros((1, 2)))
        spacing = float(abs(L.signed_distance(foot)[0]) + abs(R.signed_distance(foot)[0]))
    left, right = _remap(left, keep), _remap(right, keep)
    return NavLine(frame, status, left, right, centre, heading, offset, spacing,
                   labels=_labels_out(n, left, right), n_points=n, notes=tuple(notes))


def _remap(row: RowFit, keep: np.ndarray) -> RowFit:
    """``row`` with its indices into the finite points turned into indices into the input."""
    return RowFit(row.side, row.line, keep[row.index], row.inliers, row.rms, row.status)


def _on_line(row: RowFit, other: RowFit, points: np.ndarray, min_separation: float) -> bool:
    """True when ``other``'s points lie on ``row``'s line (or ``other`` is empty)."""
    if row.line is None or other.n_points == 0:
        return other.n_points == 0
    tol = max(min_separation, 3.0 * (row.rms if math.isfinite(row.rms) else 0.0))
    return bool(np.median(np.abs(row.line.signed_distance(points[other.index]))) <= tol)


def _is_one_row(q, left: RowFit, right: RowFit, *, min_points, min_separation) -> bool:
    """One row only: all points on one line, every point in one group, a group too small for a
    line that lies on the other group's line, or two groups that are one row split in two."""
    return (_all_collinear(q) or left.n_points == 0 or right.n_points == 0
            or (left.n_points < min_points and _on_line(right, left, q, min_separation))
            or (right.n_points < min_points and _on_line(left, right, q, min_separation))
            or (left.line is not None and right.line is not None
                and _rows_coincide(left, right, q, min_separation)))


def _one_row_result(q, keep, n, frame, notes, *, fit, row_spacing, max_row_angle_deg) -> NavLine:
    """The result when all finite points ``q`` form one row (see :func:`_is_one_row`)."""
    idx = np.arange(len(q))
    whole = _fit_row("left", idx, q, frame, **fit)
    if whole.line is None:
        status = whole.status
    elif abs(whole.line.angle_deg) > max_row_angle_deg:
        status = "collinear"          # one line, but across the rows: not a row
    else:
        status = "one_row"
    notes.append(STATUSES[status])
    side, centre, heading, offset = "left", None, math.nan, math.nan
    if whole.line is not None and frame == "ground":
        # which side of the camera is it on? (in the image we cannot tell)
        s = float(whole.line.signed_distance(np.zeros((1, 2)))[0])
        side = "left" if s > 0 else "right"
        if row_spacing is not None and status == "one_row":
            centre = _shifted_row(whole.line, side, row_spacing)
            heading, offset = heading_offset(centre)
            notes.append(f"centre line = the {side} row shifted by half the known spacing")
    row = RowFit(side, whole.line, keep[whole.index], whole.inliers, whole.rms, whole.status)
    other = _empty_row("right" if side == "left" else "left")
    lft, rgt = (row, other) if side == "left" else (other, row)
    return NavLine(frame, status, lft, rgt, centre, heading, offset,
                   row_spacing if centre is not None else math.nan,
                   labels=_labels_out(n, lft, rgt), n_points=n, notes=tuple(notes))


def _missing_row_result(row, other, left, right, keep, n, frame, notes, *,
                        row_spacing) -> NavLine:
    """The result when ``row`` could not be fitted: from ``other`` alone with a known spacing."""
    notes.append(f"{row.side} row: {STATUSES[row.status]}")
    centre, heading, offset = None, math.nan, math.nan
    if frame == "ground" and row_spacing is not None and other.line is not None:
        centre = _shifted_row(other.line, other.side, row_spacing)
        heading, offset = heading_offset(centre)
        notes.append(f"centre line = the {other.side} row shifted by half the known spacing")
    left, right = _remap(left, keep), _remap(right, keep)
    return NavLine(frame, row.status, left, right, centre, heading, offset,
                   row_spacing if centre is not None else math.nan,
                   labels=_labels_out(n, left, right), n_points=n, notes=tuple(notes))


def navline_image(uv_px, *, classify: str = "kmeans", reference_px: float | None = None,
                  threshold_px: float | None = None, ransac_px: float | None = None,
                  parallel: bool = False, min_points: int = 2, refine: bool = True,
                  rng: np.random.Generator | int | None = 0) -> NavLine:
    """Row lines and the centre line in the image (the seed's DL-LS method, made robust).

    Parameters
    ----------
    uv_px : (N, 2) float
        Positioning points (box bottom-midpoints) in the original left image.
    classify : {"kmeans", "reference"}
        ``"reference"``: the seed's Fig. 8 rule on u with ``reference_px`` (default: the
        leftmost point's u) and ``threshold_px`` (default: half the points' u range).
        ``"kmeans"``: 2-means on u.
    ransac_px : float, optional
        Fit each row with RANSAC, this many pixels of perpendicular residual for an inlier.
    parallel : bool
        Constrain the two image lines parallel (only meaningful for a camera looking straight
        down on the rows; perspective makes rows converge).
    refine : bool
        After the split, reassign points to the nearer fitted row until stable (k-lines).

    Returns
    -------
    NavLine
        Lines in the image frame; ``heading_deg``, ``offset_m``, ``spacing_m`` are NaN (an
        image line has no metric meaning without the ground geometry).
    """
    return _navline(uv_px, "image", classify=classify, reference=reference_px,
                    threshold=threshold_px, ransac=ransac_px, parallel=parallel, row_spacing=None,
                    min_points=min_points, min_separation=3.0, rng=rng, direction_fn=None,
                    refine=refine, anchor=lambda pts: pts[np.argmax(pts[:, 1])],
                    max_row_angle_deg=80.0)


def navline_ground(xz_m, *, classify: str = "side", reference_m: float | None = None,
                   threshold_m: float | None = None, ransac_m: float | None = None,
                   parallel: bool = False, row_spacing_m: float | None = None,
                   min_points: int = 2, min_row_separation_m: float = 0.5,
                   max_heading_deg: float = 45.0, refine: bool = True,
                   rng: np.random.Generator | int | None = 0) -> NavLine:
    """Row lines, centre line, heading and offset on the ground.

    Parameters
    ----------
    xz_m : (N, 2) float
        Trunk positions ``(x_m, z_m)`` in the ground frame G: the trunk axes
        (``axis_x_m, axis_z_m``) when known, otherwise the ground-contact points.
    classify : {"side", "kmeans", "reference"}
        How points are split into the left and right row, on the lateral coordinate across the
        rows' dominant direction (found by :func:`lateral_direction` within
        ``±max_heading_deg``). ``"side"`` (default): left or right of the camera, which drives
        between the two rows; unlike a 2-means split it is not pulled over by trunks of the
        next rows. ``"kmeans"``: 2-means. ``"reference"``: the seed's Fig. 8 rule with ``reference_m``
        (default: the leftmost point) and ``threshold_m`` (default: half the row spacing when
        known, else half the lateral range).
    ransac_m : float, optional
        RANSAC per row with this inlier threshold in metres (perpendicular distance).
    parallel : bool
        Fit the two rows as parallel lines (implied by ``row_spacing_m``).
    row_spacing_m : float, optional
        Known distance between the rows: the lines are held that far apart, and with only one
        row visible the centre line is that row shifted by half of it.
    min_row_separation_m : float
        Two groups closer than this are taken as one row split in two.
    """
    if max_heading_deg <= 0 or max_heading_deg >= 90:
        raise ValidationError(f"max_heading_deg must be in (0, 90), got {max_heading_deg}",
                              field="max_heading_deg")
    return _navline(xz_m, "ground", classify=classify, reference=reference_m,
                    threshold=threshold_m, ransac=ransac_m, parallel=parallel,
                    row_spacing=row_spacing_m, min_points=min_points,
                    min_separation=min_row_separation_m, rng=rng,
                    direction_fn=lambda p: lateral_direction(p, max_angle_deg=max_heading_deg),
                    refine=refine, anchor=lambda pts: np.zeros(2),
                    max_row_angle_deg=max_heading_deg)


# -- several frames ---------------------------------------------------------------------------
def pool_frames(points_per_frame: Sequence[np.ndarray], T2_common_G: Sequence[np.ndarray],
                *, target: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Bring several frames' ground points into one frame's G for accumulation.

    Parameters
    ----------
    points_per_frame : sequence of (Nk, 2) float
        Each frame's trunk positions in its own G.
    T2_common_G : sequence of (3, 3) float
        Each frame's camera pose as a 2D transform from its G to a common frame (the alley,
        or an odometry frame), e.g. :func:`T2_alley_G`.
    target : int
        Which frame's G to express the points in (default: the newest).

    Returns
    -------
    points : (sum Nk, 2) float
        All points in the target frame's G; fitting them gives the target frame's heading and
        offset directly.
    frame_index : (sum Nk,) int
        The frame each point came from.
    """
    if len(points_per_frame) != len(T2_common_G):
        raise ValidationError(f"{len(points_per_frame)} point sets but {len(T2_common_G)} "
                              "poses", field="poses")
    if len(points_per_frame) == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    T2_target_common = np.linalg.inv(np.asarray(T2_common_G[target], dtype=float))
    out, idx = [], []
    for k, (pts, T2_common_frame) in enumerate(zip(points_per_frame, T2_common_G)):
        pts = as_points_2d(pts)
        T2_target_frame = T2_target_common @ np.asarray(T2_common_frame, dtype=float)
        out.append(pts @ T2_target_frame[:2, :2].T + T2_target_frame[:2, 2])
        idx.append(np.full(len(pts), k, int))
    return np.concatenate(out), np.concatenate(idx)


@dataclass(frozen=True, eq=False)
class PooledNavLine:
    """The result of :func:`navline_pooled`: one fit over several frames' trunks.

    Parameters
    ----------
    nav : NavLine
        The ground fit of all frames' points, in the newest frame's G.
    order : (K,) int
        The input frames, oldest first (the last one is the newest, whose G ``nav`` is in).
    points_xz_m : (sum Nk, 2) float
        The pooled points in the newest frame's G, frame by frame in ``order``.
    frame_index : (sum Nk,) int
        Per pooled point, the position in ``order`` of the frame it came from.
    heading_deg, offset_m : (K,) float
        Each frame's camera relative to the pooled centre line (in ``order``), as
        :func:`heading_offset`; NaN when there is no centre line.
    """

    nav: NavLine
    order: np.ndarray
    points_xz_m: np.ndarray
    frame_index: np.ndarray
    heading_deg: np.ndarray
    offset_m: np.ndarray

    def __post_init__(self):
        for name, dtype in (("order", int), ("points_xz_m", float), ("frame_index", int),
                            ("heading_deg", float), ("offset_m", float)):
            a = np.array(getattr(self, name), dtype=dtype)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_points(self) -> np.ndarray:
        """Points per frame (K,) int, in ``order``."""
        return np.bincount(self.frame_index, minlength=len(self.order))


def navline_pooled(xz_per_frame: Sequence[np.ndarray], T2_common_G: Sequence[np.ndarray],
                   *, order_keys: Sequence[float] | None = None, **options) -> PooledNavLine:
    """Rows and centre line from several frames' trunks, with every frame's heading and offset.

    Parameters
    ----------
    xz_per_frame : sequence of (Nk, 2) float
        Each frame's trunk positions in its own G (as for :func:`navline_ground`).
    T2_common_G : sequence of (3, 3) float
        Each frame's pose, a 2D transform from its G to a common frame (:func:`pool_frames`).
    order_keys : sequence of K numbers, optional
        Sort keys of the frames (time, or the row of a poses file); the largest is the newest.
        Equal keys keep the input order; default: the input order.
    **options
        Passed to :func:`navline_ground`.
    """
    if len(xz_per_frame) != len(T2_common_G):
        raise ValidationError(f"{len(xz_per_frame)} point sets but {len(T2_common_G)} "
                              "poses", field="poses")
    k = len(xz_per_frame)
    order = (np.arange(k) if order_keys is None
             else np.argsort(np.asarray(order_keys), kind="stable").astype(int))
    T2s = [np.asarray(T2_common_G[i], dtype=float) for i in order]
    points, frame_index = pool_frames([xz_per_frame[i] for i in order], T2s)
    nav = navline_ground(points, **options)
    heading = np.full(k, math.nan)
    offset = np.full(k, math.nan)
    if nav.centre is not None:
        T2_common_newest = T2s[-1]
        for j, T2_common_frame in enumerate(T2s):
            T2_frame_newest = np.linalg.inv(T2_common_frame) @ T2_common_newest
            c = nav.centre.transformed(T2_frame_newest[:2, :2], T2_frame_newest[:2, 2])
            heading[j], offset[j] = heading_offset(c)
    return PooledNavLine(nav, order, points, frame_index, heading, offset)


# -- image lines of a ground result ----------------------------------------------------------
def image_rows(nav: NavLine, uv_px) -> dict[str, Line2D | None]:
    """Image lines through the ``(u, v)`` of each ground row's inliers.

    ``uv_px`` (N, 2) are the image points of the same N trunks ``nav`` was fitted to (NaN where
    a trunk has no image point, e.g. pooled from an older frame). Returns ``{"left": line,
    "right": line}``, ``None`` for a row with fewer than two image points.
    """
    uv_px = as_points_2d(uv_px, "uv_px")
    rows = {}
    for row in (nav.left, nav.right):
        idx = row.index[row.inliers]
        uv = uv_px[idx] if len(idx) else np.zeros((0, 2))
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        rows[row.side] = fit_line(uv, frame="image") if len(uv) >= 2 else None
    return rows
