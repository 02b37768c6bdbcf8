"""``locate``'s output: trunk tables as CSV or JSON (the output contract of docs/locating.md).

Columns, in order::

    image,det_id,u_px,v_px,score,disparity_px,X_m,Y_m,Z_m,x_m,z_m,distance_m,
    sigma_x_m,sigma_z_m,sigma_distance_m,diameter_m,axis_x_m,axis_z_m,status,flags

Unknown values (NaN) are EMPTY cells in CSV and ``null`` in JSON (never ``NaN``); both read back
as NaN. JSON is
``{"schema_version": 1, "columns": [...], "trunks": [{...}, ...]}``. Writes are atomic.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Iterable, Sequence

from ..errors import FileFormatError
from ..fixes import FIELDS, STATUSES, TrunkFix
from .atomic import write_text_atomic
from .jsonio import dumps

__all__ = ["write_trunks", "read_trunks", "trunks_to_csv", "TRUNK_FORMATS", "SCHEMA_VERSION"]

TRUNK_FORMATS = ("csv", "json")
SCHEMA_VERSION = 1
_TEXT = {"image", "status", "flags"}
_INT = {"det_id"}


def _cell(name: str, value) -> str:
    if name in _TEXT:
        return str(value)
    if name in _INT:
        return str(int(value))
    v = float(value)
    if not math.isfinite(v):
        return ""
    return repr(round(v, 6)) if name.endswith("_px") or name == "score" else repr(round(v, 5))


def trunks_to_csv(fixes: Iterable[TrunkFix]) -> str:
    """The CSV text of ``fixes`` (header + one row each)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FIELDS)
    for f in fixes:
        w.writerow([_cell(n, getattr(f, n)) for n in FIELDS])
    return buf.getvalue()


def write_trunks(path: str | os.PathLike, fixes: Sequence[TrunkFix], format: str | None = None) -> Path:
    """Write ``fixes`` to ``path`` as ``format`` ("csv" or "json"; default from the suffix)."""
    p = Path(path)
    fmt = (format or ("json" if p.suffix.lower() == ".json" else "csv")).lower()
    if fmt not in TRUNK_FORMATS:
        raise FileFormatError(f"unknown trunk table format {fmt!r}; use csv or json", source=p,
                              field="format")
    fixes = list(fixes)
    if fmt == "csv":
        return write_text_atomic(p, trunks_to_csv(fixes))
    doc = {"schema_version": SCHEMA_VERSION, "columns": list(FIELDS),
           "trunks": [{n: getattr(f, n) for n in FIELDS} for f in fixes]}
    return write_text_atomic(p, dumps(doc))


def _parse(name: str, raw, source, line) -> object:
    if name in _TEXT:
        return "" if raw is None else str(raw)
    if raw is None or (isinstance(raw, str) and raw.strip().lower() in ("", "nan", "null")):
        if name in _INT:
            raise FileFormatError(f"line {line}: det_id is empty", source=source, field=name)
        return float("nan")
    try:
        return int(raw) if name in _INT else float(raw)
    except (TypeError, ValueError):
        raise FileFormatError(f"line {line}: not a number: {raw!r}", source=source, field=name) from None


def _fix(rec: dict, source, line) -> TrunkFix:
    missing = [n for n in FIELDS if n not in rec]
    if missing:
        raise FileFormatError(f"missing column(s) {', '.join(missing)}", source=source, field=missing[0])
    vals = {n: _parse(n, rec[n], source, line) for n in FIELDS}
    if vals["status"] not in STATUSES:
        raise FileFormatError(f"line {line}: unknown status {vals['status']!r}", source=source,
                              field="status")
    return TrunkFix(**vals)


def read_trunks(path: str | os.PathLike) -> list[TrunkFix]:
    """Read a trunk table written by :func:`write_trunks` (CSV or JSON, by content)."""
    p = Path(path)
    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"cannot read: {e}", source=p) from None
    if text.lstrip().startswith("{"):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise FileFormatError(f"not valid JSON: {e}", source=p) from None
        rows = doc.get("trunks") if isinstance(doc, dict) else None
        if not isinstance(rows, list):
            raise FileFormatError("expected an object with a 'trunks' list", source=p, field="trunks")
        return [_fix(r, p, i + 1) for i, r in enumerate(rows)]
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise FileFormatError("empty file (no header)", source=p)
    return [_fix(r, p, i + 2) for i, r in enumerate(reader)]
