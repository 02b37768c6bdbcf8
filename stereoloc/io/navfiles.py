"""Files of the navigation stage: trunk positions in, hand-marked root points, camera poses.

* :func:`read_trunk_points`: ``trunks.csv`` / ``trunks.json`` from ``stereoloc locate``
  (the columns of ``TrunkFix``), read by :func:`stereoloc.io.trunks.read_trunk_rows` in its
  lenient mode; only ``image``, ``det_id``, ``u_px``, ``v_px``, ``axis_x_m``, ``axis_z_m``,
  ``x_m``, ``z_m`` and ``status`` are used, rows whose status is not ``ok`` are skipped and
  counted.
* :func:`read_marked_points`: ``marked.csv`` with ``row,u_px,v_px`` (``row`` = left/right).
* :func:`read_poses`: ``poses.csv`` with ``frame, yaw_deg, offset_m`` and optionally
  ``forward_m``, ``time_s``, ``image``: the camera's pose in the alley (or an odometry frame),
  signs as :func:`stereoloc.frames.T_alley_G`.

Every fault names the file, and the line and column where there is one.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from .csvtable import NAN_TOKENS

__all__ = ["TrunkGroup", "TrunkTable", "Poses", "read_trunk_points", "read_marked_points",
           "read_poses"]


@dataclass(frozen=True, eq=False)
class TrunkGroup:
    """The usable trunks of one image.

    Parameters
    ----------
    image : str
    uv_px : (N, 2) float
        Positioning points in the original left image (NaN where the file has none).
    xz_m : (N, 2) float
        Ground positions in G: the axis where known, else the contact point (NaN where neither).
    det_id : (N,) int
    kind : {"axis", "contact", "mixed", "mono", "pooled"}
        Which ground positions were used.
    """

    image: str
    uv_px: np.ndarray
    xz_m: np.ndarray
    det_id: np.ndarray
    kind: str = "axis"

    def __len__(self) -> int:
        return len(self.det_id)


@dataclass(frozen=True, eq=False)
class TrunkTable:
    """All rows of a trunks file whose status is ok, and a count of the others."""

    source: str
    images: tuple[str, ...]
    image_of_row: np.ndarray
    uv_px: np.ndarray
    xz_m: np.ndarray
    axis_known: np.ndarray
    det_id: np.ndarray
    n_rows: int
    skipped: dict = field(default_factory=dict)
    kind: str | None = None

    @property
    def n_skipped(self) -> int:
        return int(sum(self.skipped.values()))

    def with_ground(self, xz_m: np.ndarray, kind: str) -> "TrunkTable":
        """The same table with other ground positions (N, 2), e.g. pixels put on the ground."""
        import dataclasses

        return dataclasses.replace(self, xz_m=np.asarray(xz_m, dtype=float).reshape(-1, 2),
                                   axis_known=np.zeros(len(self.det_id), bool), kind=kind)

    def by_image(self) -> list[TrunkGroup]:
        """One group per image, in the order the images first appear in the file."""
        out = []
        for k, name in enumerate(self.images):
            m = self.image_of_row == k
            ax = self.axis_known[m]
            kind = self.kind or ("axis" if np.all(ax) else ("contact" if not np.any(ax) else "mixed"))
            out.append(TrunkGroup(name, self.uv_px[m], self.xz_m[m], self.det_id[m], kind))
        return out


def _missing(path: Path) -> FileFormatError:
    return FileFormatError("no such file", source=path)


def _records(path: Path) -> list[dict]:
    """Rows of a marked-points or poses file (CSV, or JSON: a list of records) as dicts.
    Trunk tables are read by :mod:`.trunks`, not here."""
    if not path.is_file():
        raise _missing(path)
    text = path.read_text(encoding="utf-8-sig")
    if not text.strip():
        return []
    if path.suffix.lower() == ".json" or text.lstrip()[:1] in "[{":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise FileFormatError(f"not valid JSON ({e.msg}, line {e.lineno})", source=path) from None
        if isinstance(data, dict):
            data = data.get("trunks", data.get("fixes"))
        if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
            raise FileFormatError("expected a list of trunk records (or {\"trunks\": [...]})",
                                  source=path, field="trunks")
        return data
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.DictReader(io.StringIO("\n".join(lines)))
    if reader.fieldnames is None:
        return []
    reader.fieldnames = [f.strip() for f in reader.fieldnames]
    return [dict(r, _line=i + 2) for i, r in enumerate(reader)]


def _num(rec: dict, key: str, path: Path, *, required: bool = True) -> float:
    v = rec.get(key)
    if v is None or (isinstance(v, str) and v.strip().lower() in NAN_TOKENS):
        if required and key not in rec:
            raise FileFormatError("missing column", source=path, field=key)
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        where = f"line {rec['_line']}: " if "_line" in rec else ""
        raise FileFormatError(f"not a number: {v!r}", source=path, field=f"{where}{key}") from None


def read_trunk_points(path: str | os.PathLike) -> TrunkTable:
    """Read ``trunks.csv`` / ``.json`` (see the module doc). An empty file gives an empty table."""
    from .trunks import read_trunk_rows

    t = read_trunk_rows(path, lenient=True)
    if len(t) and not (t.has("u_px") and t.has("v_px") or t.has("x_m") and t.has("z_m")
                       or t.has("axis_x_m") and t.has("axis_z_m")):
        raise FileFormatError("no trunk positions: need u_px,v_px and/or axis_x_m,axis_z_m "
                              "or x_m,z_m columns", source=t.source, field="columns")
    skipped: Counter = Counter()
    images: dict[str, int] = {}
    img, uv, xz, axis, ids = [], [], [], [], []
    for k in range(len(t)):
        status = t.text(k, "status") or "ok"
        if status != "ok":
            skipped[status] += 1
            continue
        name = t.text(k, "image") or ""
        images.setdefault(name, len(images))
        img.append(images[name])
        uv.append((t.number(k, "u_px"), t.number(k, "v_px")))
        ax = (t.number(k, "axis_x_m"), t.number(k, "axis_z_m"))
        known = all(math.isfinite(a) for a in ax)
        if not known:
            ax = (t.number(k, "x_m"), t.number(k, "z_m"))
        xz.append(ax)
        axis.append(known)
        d = t.number(k, "det_id")
        ids.append(int(d) if math.isfinite(d) else k)
    return TrunkTable(t.source, tuple(images), np.array(img, int),
                      np.array(uv, float).reshape(-1, 2), np.array(xz, float).reshape(-1, 2),
                      np.array(axis, bool), np.array(ids, int), len(t), dict(skipped))


def read_marked_points(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Hand-marked root points ``row,u_px,v_px`` -> ``{"left": (N, 2), "right": (M, 2)}``."""
    path = Path(path)
    recs = _records(path)
    if not recs:
        raise FileFormatError("no marked points", source=path)
    out: dict[str, list] = {"left": [], "right": []}
    for r in recs:
        for key in ("row", "u_px", "v_px"):
            if key not in r:
                raise FileFormatError("missing column", source=path, field=key)
        side = str(r["row"]).strip().lower()
        if side not in out:
            where = f"line {r['_line']}: " if "_line" in r else ""
            raise FileFormatError(f"row must be left or right, got {r['row']!r}", source=path,
                                  field=f"{where}row")
        u, v = _num(r, "u_px", path), _num(r, "v_px", path)
        if math.isfinite(u) and math.isfinite(v):
            out[side].append((u, v))
    return {k: np.array(v, float).reshape(-1, 2) for k, v in out.items()}


@dataclass(frozen=True, eq=False)
class Poses:
    """Per-frame camera poses: ``frame`` names (or numbers), ``yaw_deg``, ``offset_m``,
    ``forward_m`` (N,), and optional image names."""

    source: str
    frame: tuple[str, ...]
    image: tuple[str, ...]
    yaw_deg: np.ndarray
    offset_m: np.ndarray
    forward_m: np.ndarray

    def _find(self, image: str) -> int | None:
        name = Path(image).name
        stem = Path(image).stem
        for k in range(len(self.frame)):
            if self.image[k] and (self.image[k] == image or Path(self.image[k]).name == name):
                return k
        for k, f in enumerate(self.frame):
            if f in (image, name, stem):
                return k
        nums = re.findall(r"\d+", str(Path(image).with_suffix("")))
        if nums:
            for k, f in enumerate(self.frame):
                if f.isdigit() and int(f) == int(nums[-1]):
                    return k
        return None

    def T2_for(self, image: str) -> np.ndarray | None:
        """The 2D transform (3, 3) from ``image``'s ground frame to the poses' frame."""
        from ..frames import T2_alley_G

        k = self._find(image)
        if k is None:
            return None
        return T2_alley_G(float(self.yaw_deg[k]), float(self.offset_m[k]),
                               float(self.forward_m[k]))

    def order_of(self, image: str) -> int:
        k = self._find(image)
        return -1 if k is None else k


def read_poses(path: str | os.PathLike) -> Poses:
    """Read ``poses.csv`` (see the module doc); frames are matched to the trunks' images by the
    ``image`` column, else by ``frame`` = the image name / stem / the last number in its path
    (``frames/0002/left.png`` and ``left_0002.png`` are frame 2)."""
    path = Path(path)
    recs = _records(path)
    if not recs:
        raise FileFormatError("no poses", source=path)
    for key in ("frame", "yaw_deg", "offset_m"):
        if key not in recs[0]:
            raise FileFormatError("missing column", source=path, field=key)
    yaw = [_num(r, "yaw_deg", path) for r in recs]
    off = [_num(r, "offset_m", path) for r in recs]
    fwd = [_num(r, "forward_m", path, required=False) for r in recs]
    fwd = [0.0 if not math.isfinite(f) else f for f in fwd]
    for r, y, o in zip(recs, yaw, off):
        if not (math.isfinite(y) and math.isfinite(o)):
            where = f"line {r['_line']}" if "_line" in r else "yaw_deg/offset_m"
            raise FileFormatError("pose has no yaw_deg/offset_m", source=path, field=where)
    return Poses(str(path), tuple(str(r["frame"]).strip() for r in recs),
                 tuple(str(r.get("image", "") or "").strip() for r in recs),
                 np.array(yaw), np.array(off), np.array(fwd))
