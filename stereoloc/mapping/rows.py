"""The alley's rows from the map: the two rows either side of the drive fitted in M with the
navigation module's ground-frame line fits, every tree assigned to ``left`` / ``right`` (or
``left_2``, ``right_2``, ... further out, by the row spacing), each pair's heading error and
lateral offset to the centre line, and the inventory (tree count and diameters per row)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

try:                                   # the line fits may live in stereoloc.lines after a split
    from ..lines import Line2D
except ImportError:                    # pragma: no cover - depends on the branch
    from ..navline import Line2D
from ..navline import heading_offset, navline_ground
from ..tracking.motion import local_from_map, rotation

__all__ = ["RowsResult", "fit_rows", "row_name", "inventory"]


@dataclass(frozen=True, eq=False)
class RowsResult:
    """The rows of a map.

    status : str, ``ok`` or why not (navline's status)
    centre : Line2D or None, the alley's centre line in M
    lines : dict name -> Line2D, every row with at least one tree (parallel to the centre line
        for the outer rows)
    spacing_m : float, distance between the alley's two rows
    labels : (T,) str, per tree its row ("" when the rows could not be fitted)
    heading_deg, offset_m : (N,) float, per pair the heading error (> 0 turned right of the
        centre line) and lateral offset (> 0 right of it)
    """

    status: str
    centre: Line2D | None
    lines: dict
    spacing_m: float
    labels: np.ndarray
    heading_deg: np.ndarray
    offset_m: np.ndarray
    notes: tuple = field(default=())


def row_name(signed_distance_m: float, spacing_m: float) -> str:
    """``left`` / ``right`` for the alley's rows (at ∓ spacing/2 from the centre line),
    ``left_2`` / ``right_2`` one spacing further out, and so on."""
    k = max(1, int(math.floor(abs(signed_distance_m) / spacing_m + 1.0)))
    side = "right" if signed_distance_m > 0 else "left"
    return side if k == 1 else f"{side}_{k}"


def fit_rows(tree_xz, use, poses, *, ransac_m: float = 0.3) -> RowsResult:
    """Fit the rows.

    Parameters
    ----------
    tree_xz : (T, 2) float, trees in M
    use : (T,) bool, the trees the lines are fitted to (the confirmed ones)
    poses : (N, 3) float, the pairs' poses in M (NaN rows skipped)
    ransac_m : float, RANSAC inlier distance of each row (trees of outer rows are outliers)
    """
    tree_xz = np.asarray(tree_xz, float).reshape(-1, 2)
    poses = np.asarray(poses, float).reshape(-1, 3)
    n_t, n_p = len(tree_xz), len(poses)
    empty = RowsResult("too_few_points", None, {}, math.nan, np.full(n_t, "", dtype=object),
                       np.full(n_p, np.nan), np.full(n_p, np.nan))
    idx = np.nonzero(np.asarray(use, bool) & np.all(np.isfinite(tree_xz), axis=1))[0]
    if len(idx) < 3:
        return empty
    nav = navline_ground(tree_xz[idx], ransac_m=ransac_m, parallel=True)
    if nav.centre is None or not math.isfinite(nav.spacing_m) or nav.spacing_m <= 0:
        return RowsResult(nav.status, None, {}, math.nan, empty.labels, empty.heading_deg, empty.offset_m,
                          tuple(nav.notes))
    centre, spacing = nav.centre, float(nav.spacing_m)
    d = centre.signed_distance(np.nan_to_num(tree_xz))
    labels = np.array([row_name(float(v), spacing) if np.all(np.isfinite(p)) else ""
                       for v, p in zip(d, tree_xz)], dtype=object)
    lines = {}
    for name in sorted(set(labels) - {""}):
        m = labels == name
        off = float(np.median(d[m]))
        lines[name] = Line2D(centre.p + off * centre.normal, centre.d, "ground")
    heading = np.full(n_p, np.nan)
    offset = np.full(n_p, np.nan)
    for i, pose in enumerate(poses):
        if not np.all(np.isfinite(pose)):
            continue
        local = Line2D(local_from_map(pose, centre.p)[0], rotation(pose[2]).T @ centre.d, "ground")
        heading[i], offset[i] = heading_offset(local)
    return RowsResult(nav.status, centre, lines, spacing, labels, heading, offset, tuple(nav.notes))


def inventory(labels, diameter_m, use) -> dict:
    """Tree count per row and trunk diameter statistics (mean, median, std, min, max in m) per
    row and over all, of the trees in ``use``."""
    labels = np.asarray(labels, dtype=object)
    diam = np.asarray(diameter_m, float)
    use = np.asarray(use, bool)

    def stats(m):
        v = diam[m & np.isfinite(diam)]
        if len(v) == 0:
            return {"count": int(m.sum()), "diameter_mean_m": None, "diameter_median_m": None,
                    "diameter_std_m": None, "diameter_min_m": None, "diameter_max_m": None}
        return {"count": int(m.sum()), "diameter_mean_m": float(v.mean()), "diameter_median_m": float(np.median(v)),
                "diameter_std_m": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "diameter_min_m": float(v.min()), "diameter_max_m": float(v.max())}

    rows = {name: stats(use & (labels == name)) for name in sorted(set(labels[use]) - {""})}
    return {"rows": rows, "all": stats(use)}
