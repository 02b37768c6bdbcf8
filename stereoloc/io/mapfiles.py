"""The map's files (``stereoloc map``) and the simulator's true map: one writer and one reader
per format, every write atomic. Unknown values (NaN) are empty cells in CSV and ``null`` in
JSON.

- ``trees.csv``: :data:`TREES_COLUMNS` (the trunk axis in the map frame M)
- ``trajectory.csv``: :data:`TRAJECTORY_COLUMNS` (the camera foot point in M)
- ``observations.csv``: locate's columns plus ``tree_id`` (empty when not in the map)
- ``rows.json``: row lines, spacing, per-pair heading error and offset, inventory
- ``trees.geojson``: a point per tree, local metric frame or WGS84 with an origin
- ``map.png``: a matplotlib figure drawn by :mod:`stereoloc.plots.map`
- ``trees_truth.csv`` / ``trajectory_truth.csv``: the simulator's true map and poses in M
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from ..localisation import FIELDS, TrunkFix
from ..mapping.trees import MapPose, MapTree
from ..sim.sequence import PoseTruth, TreeTruth
from .atomic import atomic_path, write_text_atomic
from .jsonio import dumps

__all__ = ["TREES_COLUMNS", "TRAJECTORY_COLUMNS", "TRUTH_TREES_COLUMNS", "TRUTH_TRAJECTORY_COLUMNS",
           "write_trees", "read_trees", "write_trajectory", "read_trajectory", "write_observations",
           "read_observations", "write_rows_json", "read_rows_json", "write_trees_geojson",
           "read_trees_geojson", "write_map_png", "write_trees_truth", "read_trees_truth",
           "write_trajectory_truth", "read_trajectory_truth", "geo_from_map", "parse_origin", "read_odometry"]

TREES_COLUMNS = ("tree_id", "row", "x_m", "z_m", "sigma_x_m", "sigma_z_m", "diameter_m", "sigma_diameter_m",
                 "observations", "first_image", "last_image", "status")
TRAJECTORY_COLUMNS = ("image", "x_m", "z_m", "heading_deg", "sigma_x_m", "sigma_z_m", "sigma_heading_deg",
                      "status")
TRUTH_TREES_COLUMNS = ("tree_id", "row", "x_m", "z_m", "diameter_m")
TRUTH_TRAJECTORY_COLUMNS = ("image", "x_m", "z_m", "heading_deg")
_TEXT = {"row", "first_image", "last_image", "status", "image", "flags"}
_INT = {"tree_id", "observations", "det_id"}


def _cell(name, value) -> str:
    if name in _TEXT:
        return str(value)
    if name in _INT:
        return "" if value is None or (isinstance(value, float) and math.isnan(value)) else str(int(value))
    v = float(value)
    return repr(round(v, 6)) if math.isfinite(v) else ""


def _csv(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(c, r[c]) for c in columns])
    return buf.getvalue()


def _read_csv(path, required) -> list[dict]:
    p = Path(path)
    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"cannot read: {e}", source=p) from None
    rdr = csv.DictReader(io.StringIO(text))
    missing = [c for c in required if c not in (rdr.fieldnames or [])]
    if missing:
        raise FileFormatError(f"missing column(s) {', '.join(missing)}", source=p, field=missing[0])
    return list(rdr)


def _val(rec, name, path, line):
    raw = (rec.get(name) or "").strip()
    if name in _TEXT:
        return raw
    if raw == "":
        return math.nan if name not in _INT else -1
    try:
        return int(raw) if name in _INT else float(raw)
    except ValueError:
        raise FileFormatError(f"line {line}: {name} is not a number: {raw!r}", source=path, field=name) from None


def _records(path, columns, cls, required=None):
    rows = _read_csv(path, required or columns)
    return [cls(**{c: _val(r, c, path, k + 2) for c in columns}) for k, r in enumerate(rows)]


# -- trees.csv ------------------------------------------------------------------------------
def write_trees(path, trees) -> Path:
    return write_text_atomic(path, _csv(TREES_COLUMNS, [t.__dict__ for t in trees]))


def read_trees(path) -> list[MapTree]:
    """trees.csv -> MapTree values (``cov_xz_m2`` is not in the file: NaN)."""
    rows = _read_csv(path, TREES_COLUMNS)
    return [MapTree(**{c: _val(r, c, path, k + 2) for c in TREES_COLUMNS}, cov_xz_m2=math.nan)
            for k, r in enumerate(rows)]


# -- trajectory.csv -------------------------------------------------------------------------
def write_trajectory(path, poses) -> Path:
    return write_text_atomic(path, _csv(TRAJECTORY_COLUMNS, [p.__dict__ for p in poses]))


def read_trajectory(path) -> list[MapPose]:
    return _records(path, TRAJECTORY_COLUMNS, MapPose)


# -- observations.csv -----------------------------------------------------------------------
def write_observations(path, fixes, tree_ids) -> Path:
    """locate's columns of every fix plus its ``tree_id`` (-1 or None: not in the map)."""
    rows = []
    for f, t in zip(fixes, tree_ids):
        r = {n: getattr(f, n) for n in FIELDS}
        r["tree_id"] = None if t is None or t < 0 else int(t)
        rows.append(r)
    return write_text_atomic(path, _csv(FIELDS + ("tree_id",), rows))


def read_observations(path) -> list[tuple[TrunkFix, int]]:
    """observations.csv -> ``(TrunkFix, tree_id)`` pairs (tree_id -1 when empty)."""
    rows = _read_csv(path, FIELDS + ("tree_id",))
    out = []
    for k, r in enumerate(rows):
        vals = {c: _val(r, c, path, k + 2) for c in FIELDS}
        out.append((TrunkFix(**vals), int(_val(r, "tree_id", path, k + 2))))
    return out


# -- rows.json ------------------------------------------------------------------------------
def write_rows_json(path, doc: dict) -> Path:
    """``doc`` is built by the CLI from the map (schema_version, frame, rows, centre, spacing_m,
    pairs, inventory); NaN becomes null."""
    return write_text_atomic(path, dumps(doc) + "\n")


def _read_json(p: Path):
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileFormatError("no such file", source=p) from None
    except (OSError, ValueError) as e:
        raise FileFormatError(f"not JSON: {e}", source=p) from None


def read_rows_json(path) -> dict:
    p = Path(path)
    doc = _read_json(p)
    if not isinstance(doc, dict) or "rows" not in doc or "pairs" not in doc:
        raise FileFormatError("not a rows.json of stereoloc map (no 'rows' and 'pairs')", source=p)
    return doc


# -- trees.geojson --------------------------------------------------------------------------
def parse_origin(text: str):
    """``LAT,LON,HEADING`` (degrees; HEADING the compass bearing of M's +z axis) -> floats."""
    from ..errors import ValidationError

    try:
        lat, lon, hd = (float(v) for v in str(text).split(","))
    except ValueError:
        raise ValidationError(f"expected LAT,LON,HEADING in degrees, got {text!r}", field="--origin") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(hd)):
        raise ValidationError(f"latitude/longitude out of range: {text!r}", field="--origin")
    return lat, lon, hd


def geo_from_map(x_m, z_m, origin):
    """WGS84 ``(lon_deg, lat_deg)`` of points of M, ``origin = (lat, lon, heading_deg)`` at M's
    origin with +z at compass bearing ``heading_deg`` (local tangent plane, ellipsoid radii of
    curvature at the origin: millimetres over an orchard block)."""
    lat0, lon0, hd = origin
    a, e2 = 6378137.0, 6.69437999014e-3
    s = math.sin(math.radians(lat0))
    r_n = a * (1 - e2) / (1 - e2 * s * s) ** 1.5          # meridian
    r_e = a / math.sqrt(1 - e2 * s * s)                    # prime vertical
    h = math.radians(hd)
    x, z = np.asarray(x_m, float), np.asarray(z_m, float)
    east = x * math.cos(h) + z * math.sin(h)
    north = -x * math.sin(h) + z * math.cos(h)
    lat = lat0 + np.degrees(north / r_n)
    lon = lon0 + np.degrees(east / (r_e * math.cos(math.radians(lat0))))
    return lon, lat


def write_trees_geojson(path, trees, *, origin=None) -> Path:
    """A FeatureCollection with a Point per tree and its attributes; coordinates ``[x_m, z_m]``
    of M without ``origin``, WGS84 ``[lon, lat]`` with it."""
    feats = []
    for t in trees:
        if origin is not None:
            lon, lat = geo_from_map([t.x_m], [t.z_m], origin)
            coords = [float(lon[0]), float(lat[0])]
        else:
            coords = [t.x_m, t.z_m]
        props = {c: getattr(t, c) for c in TREES_COLUMNS}
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": coords}, "properties": props})
    doc = {"type": "FeatureCollection", "features": feats}
    if origin is None:
        doc["stereoloc_frame"] = "map frame M (x_m right, z_m forward of the first pair), metres"
    else:
        doc["stereoloc_frame"] = {"origin_lat_deg": origin[0], "origin_lon_deg": origin[1],
                                  "heading_deg": origin[2], "crs": "WGS84 lon/lat"}
    return write_text_atomic(path, dumps(doc) + "\n")


def read_trees_geojson(path) -> dict:
    p = Path(path)
    doc = _read_json(p)
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise FileFormatError("not a GeoJSON FeatureCollection", source=p, field="type")
    return doc


# -- map.png --------------------------------------------------------------------------------
def write_map_png(path, fig) -> Path:
    """Save a matplotlib figure (drawn by :func:`stereoloc.plots.map.map_figure`) as PNG."""
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return p


# -- the simulator's truth ------------------------------------------------------------------
def write_trees_truth(path, trees) -> Path:
    return write_text_atomic(path, _csv(TRUTH_TREES_COLUMNS, [t.__dict__ for t in trees]))


def read_trees_truth(path) -> list[TreeTruth]:
    return _records(path, TRUTH_TREES_COLUMNS, TreeTruth)


def write_trajectory_truth(path, poses, images) -> Path:
    rows = [{"image": im, "x_m": p.x_m, "z_m": p.z_m, "heading_deg": p.heading_deg} for p, im in zip(poses, images)]
    return write_text_atomic(path, _csv(TRUTH_TRAJECTORY_COLUMNS, rows))


def read_trajectory_truth(path) -> list[tuple[str, PoseTruth]]:
    rows = _read_csv(path, TRUTH_TRAJECTORY_COLUMNS)
    return [(r["image"], PoseTruth(k, *(float(_val(r, c, path, k + 2)) for c in ("x_m", "z_m", "heading_deg"))))
            for k, r in enumerate(rows)]


# -- --odometry -----------------------------------------------------------------------------
ODOMETRY_COLUMNS = ("image", "x_m", "z_m", "heading_deg")


def read_odometry(path) -> dict[str, tuple[float, float, float]]:
    """An odometry CSV ``image,x_m,z_m,heading_deg`` (the rig's pose per image in any fixed
    ground frame, heading > 0 to the right) -> ``{image: (x_m, z_m, heading_deg)}``."""
    rows = _read_csv(path, ODOMETRY_COLUMNS)
    out = {}
    for k, r in enumerate(rows):
        vals = tuple(float(_val(r, c, path, k + 2)) for c in ODOMETRY_COLUMNS[1:])
        if not all(math.isfinite(v) for v in vals):
            raise FileFormatError(f"line {k + 2}: x_m, z_m and heading_deg must be numbers", source=path,
                                  field="x_m")
        out[r["image"].strip()] = vals
    if not out:
        raise FileFormatError("no rows", source=path)
    return out
