"""``locate``'s output: THE reader and writer of trunk tables (the output contract of
docs/locating.md). The report (:func:`stereoloc.io.tables.read_measured`) and ``navline``
(:func:`stereoloc.io.navfiles.read_trunk_points`) read through here too.

Columns, in order (``stereoloc.fixes.FIELDS``)::

    image,det_id,u_px,v_px,score,disparity_px,X_m,Y_m,Z_m,x_m,z_m,distance_m,
    sigma_x_m,sigma_z_m,sigma_distance_m,diameter_m,axis_x_m,axis_z_m,status,flags

Formats (:data:`TRUNK_FORMATS`), chosen by ``format=``, else by the suffix, else (reading) by
the content; each format is one reader of rows and one writer, registered in ``_READERS`` /
``_WRITERS``:

* CSV: unknown values (NaN) are EMPTY cells. Read with :func:`stereoloc.io.csvtable.parse_csv_text`
  (BOM, ``;`` separators with decimal commas, ``#`` comment lines).
* JSON: ``{"schema_version": 1, "columns": [...], "trunks": [{...}, ...]}``; NaN is ``null``.
* Parquet: ``.parquet``, or a folder of part files written by ``locate -o DIR/ --format parquet``;
  the same columns in the same order, float64 with NaN, int64 ``det_id``, strings
  (:mod:`stereoloc.io.trunks_parquet` knows the layout; this module dispatches to it).

Writes are atomic. Reading has two modes, one parser:

* :func:`read_trunks` (strict): every column of the contract, a known ``status``, an integer
  ``det_id``; returns :class:`~stereoloc.fixes.TrunkFix` values.
* :func:`read_trunk_rows` with ``lenient=True``: what the report and ``navline`` accept besides
  ``locate``'s output: any subset of the columns plus others (``id``, ``group``), e.g. just
  ``x_m,z_m``; JSON as a bare list of records or under ``"trunks"``, ``"fixes"`` or ``"rows"``;
  an empty file is an empty table. Returns :class:`TrunkRows` (cells, parsed on access).

One set of NaN tokens (:data:`~stereoloc.io.csvtable.NAN_TOKENS`: empty, ``nan``, ``null``,
``none``, ``na``, ...) for every format and mode; a bad cell is a one-line error naming the file,
``line N: column`` (CSV) or ``record N: column`` (JSON).
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import FileFormatError
from ..fixes import FIELDS, STATUSES, TrunkFix
from .atomic import write_text_atomic
from .csvtable import NAN_TOKENS, parse_csv_text, parse_float
from .jsonio import dumps

__all__ = ["write_trunks", "read_trunks", "read_trunk_rows", "trunk_format", "TrunkRows", "trunks_to_csv",
           "TRUNK_FORMATS", "SCHEMA_VERSION"]

TRUNK_FORMATS = ("csv", "json", "parquet")
SCHEMA_VERSION = 1
#: Suffix -> format, for writing (default csv) and reading (else sniffed from the content).
_SUFFIX_FORMAT = {".csv": "csv", ".json": "json", ".parquet": "parquet"}
_TEXT = {"image", "status", "flags"}
_INT = {"det_id"}
#: Lower-cased names of columns that differ only in case (X_m camera frame, x_m ground frame G).
_CASE_SENSITIVE = frozenset({"x_m", "z_m"})


def trunk_format(path: str | os.PathLike, format: str | None = None, *, sniff: bool = False) -> str:
    """The trunk-table format of ``path``: ``format`` when given (checked), else from the suffix,
    else (``sniff``, for reading) ``json`` when the content starts with ``{`` or ``[``, else ``csv``."""
    p = Path(path)
    if format is not None:
        fmt = format.lower()
        if fmt not in TRUNK_FORMATS:
            raise FileFormatError(f"unknown trunk table format {fmt!r}; use {', '.join(TRUNK_FORMATS[:-1])} "
                                  f"or {TRUNK_FORMATS[-1]}", source=p, field="format")
        return fmt
    fmt = _SUFFIX_FORMAT.get(p.suffix.lower())
    if fmt is None and p.is_dir():
        from .trunks_parquet import is_parquet_path

        if is_parquet_path(p):
            return "parquet"            # a dataset of part files
    if fmt in ("json", "parquet") or not sniff:
        return fmt or "csv"
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return fmt or "csv"
    return "json" if head.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] in (b"{", b"[") else "csv"


# -- writing -------------------------------------------------------------------------------------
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


def _write_csv(p: Path, fixes: list[TrunkFix]) -> Path:
    return write_text_atomic(p, trunks_to_csv(fixes))


def _write_json(p: Path, fixes: list[TrunkFix]) -> Path:
    doc = {"schema_version": SCHEMA_VERSION, "columns": list(FIELDS),
           "trunks": [{n: getattr(f, n) for n in FIELDS} for f in fixes]}
    return write_text_atomic(p, dumps(doc))


def _write_parquet(p: Path, fixes: list[TrunkFix]) -> Path:
    from .trunks_parquet import write_trunks_parquet

    return write_trunks_parquet(p, fixes)


_WRITERS = {"csv": _write_csv, "json": _write_json, "parquet": _write_parquet}


def write_trunks(path: str | os.PathLike, fixes: Sequence[TrunkFix], format: str | None = None) -> Path:
    """Write ``fixes`` to ``path`` as ``format`` (:data:`TRUNK_FORMATS`; default from the suffix,
    else csv), atomically."""
    p = Path(path)
    return _WRITERS[trunk_format(p, format)](p, list(fixes))


# -- reading -------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TrunkRows:
    """A trunk table as read: its columns and each row's cells, parsed on access.

    ``cells[i]`` maps column names to the cell (text from CSV; a JSON value); ``lines[i]`` is
    the row's line in a CSV file or its record number (from 1) in JSON. Columns are looked up
    as :meth:`key` says.
    """

    source: str
    format: str
    columns: tuple[str, ...]
    cells: tuple[dict[str, Any], ...]
    lines: tuple[int, ...]
    decimal_comma: bool = False

    def __len__(self) -> int:
        return len(self.cells)

    def key(self, column: str) -> str | None:
        """The header name for ``column``: the exact name, else the one name equal to it ignoring
        case (``IMAGE`` for ``image``), except for the contract's names that differ only in case:
        ``X_m``/``x_m`` and ``Z_m``/``z_m`` (camera frame vs ground frame G) must be spelled exactly."""
        if column in self.columns:
            return column
        if column.lower() in _CASE_SENSITIVE:
            return None
        folded = [c for c in self.columns if c.lower() == column.lower()]
        return folded[0] if len(folded) == 1 else None

    def has(self, column: str) -> bool:
        return self.key(column) is not None

    def where(self, i: int, column: str | None = None) -> str:
        """``line 3: x_m`` (CSV) or ``record 3: x_m`` (JSON): the ``field`` of an error."""
        at = f"{'line' if self.format == 'csv' else ('row' if self.format == 'parquet' else 'record')} {self.lines[i]}"
        return f"{at}: {column}" if column else at

    def _raw(self, i: int, column: str):
        k = self.key(column)
        return None if k is None else self.cells[i].get(k)

    def text(self, i: int, column: str) -> str | None:
        """The cell as text; ``None`` when the column is absent or the cell empty / null."""
        v = self._raw(i, column)
        if v is None:
            return None
        s = v if isinstance(v, str) else (json.dumps(v) if isinstance(v, (list, dict)) else str(v))
        return s.strip() or None

    def number(self, i: int, column: str) -> float:
        """The cell as a float; NaN when the column is absent or the cell one of the NaN tokens."""
        return parse_float(self._raw(i, column), source=self.source, field=self.where(i, self.key(column)),
                           decimal_comma=self.decimal_comma)

    def integer(self, i: int, column: str) -> int:
        """The cell as an int (required: an empty cell is an error)."""
        v = self._raw(i, column)
        if (v is None or isinstance(v, str) and v.strip().lower() in NAN_TOKENS
                or isinstance(v, float) and math.isnan(v)):
            raise FileFormatError(f"{column} is empty", source=self.source, field=self.where(i, column))
        try:
            if isinstance(v, bool) or isinstance(v, float) and not v.is_integer():
                raise ValueError
            return int(v)
        except (TypeError, ValueError):
            raise FileFormatError(f"not an integer: {v!r}", source=self.source,
                                  field=self.where(i, column)) from None


def _read_text(p: Path, what: str | None) -> str:
    if not p.is_file():
        raise FileFormatError(f"{what} not found" if what else "no such file", source=p)
    try:
        return p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"cannot read{' ' + what if what else ''}: {e}", source=p) from None


def _csv_rows(p: Path, *, lenient: bool, what: str | None) -> TrunkRows:
    text = _read_text(p, what)
    if not any(ln.strip() and not ln.lstrip().startswith("#") for ln in text.splitlines()):
        if not lenient:                 # no header: nothing but blank and comment lines
            raise FileFormatError("empty file (no header)", source=p)
        return TrunkRows(str(p), "csv", (), (), ())
    t = parse_csv_text(text, p, what=what or "trunk table")
    return TrunkRows(str(p), "csv", t.columns, t.rows, t.lines, t.decimal_comma)


def _json_rows(p: Path, *, lenient: bool, what: str | None) -> TrunkRows:
    text = _read_text(p, what)
    if lenient and not text.strip():
        return TrunkRows(str(p), "json", (), (), ())
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise FileFormatError(f"not valid JSON ({e.msg}, line {e.lineno})", source=p) from None
    if not lenient:
        records = doc.get("trunks") if isinstance(doc, dict) else None
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise FileFormatError("expected an object with a 'trunks' list", source=p, field="trunks")
    else:
        records = doc
        if isinstance(doc, dict):
            records = next((doc[k] for k in ("trunks", "fixes", "rows") if isinstance(doc.get(k), list)), None)
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise FileFormatError("expected a list of trunk records (or {\"trunks\": [...]})", source=p,
                                  field="trunks")
    columns: dict[str, None] = {}
    cells = []
    for r in records:
        row = {str(k).strip(): v for k, v in r.items()}
        columns.update(dict.fromkeys(row))
        cells.append(row)
    return TrunkRows(str(p), "json", tuple(columns), tuple(cells), tuple(range(1, len(cells) + 1)))


#: One reader of rows per format: ``(path, *, lenient, what) -> TrunkRows``. A new format (Parquet)
#: adds its reader here, its writer to ``_WRITERS``, its name to TRUNK_FORMATS and its suffix to
#: ``_SUFFIX_FORMAT``; read_trunks, the report and navline then read it with no other change.
def _parquet_rows(p: Path, *, lenient: bool, what: str | None) -> TrunkRows:
    from .trunks_parquet import read_parquet_columns

    columns, data = read_parquet_columns(p, what=what)
    n = len(data[columns[0]]) if columns else 0
    cells = tuple({c: data[c][i] for c in columns} for i in range(n))
    return TrunkRows(str(p), "parquet", tuple(columns), cells, tuple(range(1, n + 1)))


_READERS = {"csv": _csv_rows, "json": _json_rows, "parquet": _parquet_rows}


def _check_required(rows: TrunkRows, required: Sequence[str], what: str | None) -> None:
    if rows.format != "json":                  # a table with a header (CSV; Parquet)
        missing = [c for c in required if not rows.has(c)]
        if missing and not rows.columns:
            raise FileFormatError(f"empty {what}: no header line" if what else "empty file (no header)",
                                  source=rows.source)
        if missing:
            raise FileFormatError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                  f"(the header has: {', '.join(rows.columns)})", source=rows.source,
                                  field="header")
        return
    for i, rec in enumerate(rows.cells):       # JSON: every record carries the required keys
        missing = [c for c in required if rows.key(c) not in rec]
        if missing:
            raise FileFormatError(f"missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                  "in the trunk records", source=rows.source, field=rows.where(i, missing[0]))


def read_trunk_rows(path: str | os.PathLike, *, lenient: bool = False, require: Sequence[str] = (),
                    what: str | None = None, format: str | None = None) -> TrunkRows:
    """Read a trunk table's rows (see the module doc for the formats and the two modes).

    Parameters
    ----------
    path : path-like
    lenient : bool
        Accept other tables of trunk positions besides ``locate``'s output (module doc).
    require : column names every row must have (``("x_m", "z_m")`` for the report)
    what : what the file is, for messages (``"measured file"``: "measured file not found")
    format : one of :data:`TRUNK_FORMATS`; default from the suffix, else the content

    Raises
    ------
    FileFormatError
        When the file is missing, unreadable, malformed, or lacks a required column.
    """
    p = Path(path)
    rows = _READERS[trunk_format(p, format, sniff=True)](p, lenient=lenient, what=what)
    _check_required(rows, require, what)
    return rows


def _fix(rows: TrunkRows, i: int) -> TrunkFix:
    vals: dict[str, Any] = {}
    for n in FIELDS:
        if n in _TEXT:
            vals[n] = rows.text(i, n) or ""
        elif n in _INT:
            vals[n] = rows.integer(i, n)
        else:
            vals[n] = rows.number(i, n)
    if vals["status"] not in STATUSES:
        raise FileFormatError(f"unknown status {vals['status']!r} (expected {', '.join(STATUSES)})",
                              source=rows.source, field=rows.where(i, "status"))
    return TrunkFix(**vals)


def read_trunks(path: str | os.PathLike, *, format: str | None = None) -> list[TrunkFix]:
    """Read a trunk table written by :func:`write_trunks` (strict: every column of the contract)."""
    rows = read_trunk_rows(path, require=FIELDS, format=format)
    return [_fix(rows, i) for i in range(len(rows))]
