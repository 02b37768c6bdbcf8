"""Surveyed tree positions (total station, RTK) and a minimal reader of a map's ``trees.csv``.

A survey CSV has one tree per row: ``x_m, z_m`` (trunk axis on the ground; in the map frame M,
or in any frame with ``report --map ... --align``) or ``easting_m, northing_m`` (an RTK survey
in a projected grid: easting is read as x, northing as z, which keeps the handedness of M seen
from above; give ``--align``). Optional: ``id`` (or ``tree_id``), ``row``, ``diameter_m``; other
columns are ignored. ``stereoloc sim sequence``'s ``trees_truth.csv``
(``tree_id,row,x_m,z_m,diameter_m``) is a survey as it is::

    tree_id,row,x_m,z_m,diameter_m
    1,left,-1.52,2.10,0.11

:func:`read_trees_csv` reads ``stereoloc map``'s ``trees.csv``
(``tree_id,row,x_m,z_m,sigma_x_m,sigma_z_m,diameter_m,sigma_diameter_m,observations,
first_image,last_image,status``); only ``x_m, z_m`` are required.
"""
from __future__ import annotations

import math
from os import PathLike
from pathlib import Path

from ..errors import FileFormatError
from .tables import normalize_id, read_csv_table

__all__ = ["read_survey_csv", "read_trees_csv", "TREES_COLUMNS"]

TREES_COLUMNS = ("tree_id", "row", "x_m", "z_m", "sigma_x_m", "sigma_z_m", "diameter_m",
                 "sigma_diameter_m", "observations", "first_image", "last_image", "status")


def _id_column(t) -> str | None:
    for c in ("id", "tree_id"):
        if t.has(c):
            return c
    return None


def _check_unique(t, col: str | None, p: Path) -> None:
    if col is None:
        return
    seen: dict[str, int] = {}
    for i in range(len(t.rows)):
        v = normalize_id(t.text(i, col))
        if v is None:
            continue
        if v in seen:
            raise FileFormatError(f"duplicate id {v!r} (first at line {seen[v]})", source=p,
                                  field=t.where(i, col))
        seen[v] = t.lines[i]


def read_survey_csv(path: str | PathLike) -> list:
    """Read surveyed trees.

    Returns
    -------
    list of :class:`stereoloc.evaluation_map.SurveyTree`, in file order.

    Raises
    ------
    FileFormatError
        When neither ``x_m, z_m`` nor ``easting_m, northing_m`` are there, a value is not a
        number or missing, an id repeats, or the file has no trees.
    """
    from ..evaluation_map import SurveyTree

    p = Path(path)
    t = read_csv_table(p, what="survey file")
    if t.has("x_m") or t.has("z_m"):
        cx, cz = "x_m", "z_m"
    elif t.has("easting_m") or t.has("northing_m"):
        cx, cz = "easting_m", "northing_m"
    else:
        raise FileFormatError("missing columns x_m, z_m (or easting_m, northing_m) (the header has: "
                              f"{', '.join(t.columns)})", source=p, field="header")
    for c in (cx, cz):
        if not t.has(c):
            raise FileFormatError(f"missing column {c} ({cx} and {cz} come together)", source=p,
                                  field="header")
    idc = _id_column(t)
    _check_unique(t, idc, p)
    out = [SurveyTree(x_m=t.float(i, cx, required=True), z_m=t.float(i, cz, required=True),
                      id=normalize_id(t.text(i, idc)) if idc else None, row=t.text(i, "row"),
                      diameter_m=t.float(i, "diameter_m"), line=t.lines[i])
           for i in range(len(t.rows))]
    if not out:
        raise FileFormatError("no trees in the survey file", source=p)
    return out


def read_trees_csv(path: str | PathLike) -> list:
    """Read a tree map (``stereoloc map``'s ``trees.csv``).

    Returns
    -------
    list of :class:`stereoloc.evaluation_map.MapTree`, in file order; a missing ``status`` is
    ``ok``, missing σ are NaN.

    Raises
    ------
    FileFormatError
        On a missing ``x_m``/``z_m`` column, a non-numeric value, a negative σ, or a repeated
        ``tree_id``.
    """
    from ..evaluation_map import OK, MapTree

    p = Path(path)
    t = read_csv_table(p, required=("x_m", "z_m"), what="tree map")
    idc = _id_column(t)
    _check_unique(t, idc, p)
    out = []
    for i in range(len(t.rows)):
        sig = {}
        for c in ("sigma_x_m", "sigma_z_m", "sigma_diameter_m"):
            v = t.float(i, c)
            if v < 0:
                raise FileFormatError(f"a standard deviation cannot be negative, got {v:g}", source=p,
                                      field=t.where(i, c))
            sig[c] = v
        obs = t.float(i, "observations")
        if math.isfinite(obs) and (obs < 0 or obs != int(obs)):
            raise FileFormatError(f"not a count: {t.text(i, 'observations')!r}", source=p,
                                  field=t.where(i, "observations"))
        out.append(MapTree(
            x_m=t.float(i, "x_m"), z_m=t.float(i, "z_m"),
            tree_id=normalize_id(t.text(i, idc)) if idc else None, row=t.text(i, "row"),
            diameter_m=t.float(i, "diameter_m"), observations=int(obs) if math.isfinite(obs) else 0,
            status=t.text(i, "status") or OK, line=t.lines[i], **sig))
    return out
