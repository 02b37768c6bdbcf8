"""``locate``'s output as Parquet: one file, or a dataset of part files (one per chunk of pairs).

The columns are the CSV contract's (:data:`stereoloc.fixes.FIELDS`), in the same order:
``image``, ``status`` and ``flags`` are strings, ``det_id`` is int64, every other column is
float64 with NaN where unknown (Parquet has no "empty cell"; pandas and DuckDB read NaN back).

A dataset is a folder of ``part-<index>-<key>.parquet`` files written atomically (temporary
file + rename), so a folder never holds a half-written part: a killed run loses at most the
chunks it was computing, and ``locate --resume`` skips the parts already there. Each part's
key-value metadata records the chunk's key and the pairs of the chunk that failed, so a resumed
run reports them again. :func:`stereoloc.io.trunks.read_trunks` (and the report and navline, through
:func:`~stereoloc.io.trunks.read_trunk_rows`) read a file or a dataset folder (parts in name
order = chunk order); this module gives them the columns.

Only this module and :mod:`stereoloc.io.trunks` (which dispatches here) know the layout.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Sequence

from ..errors import FileFormatError
from ..fixes import FIELDS, TrunkFix
from .atomic import atomic_path

__all__ = ["write_trunks_parquet", "read_parquet_columns", "write_part", "part_name", "list_parts",
           "part_failures", "remove_stale_temps", "is_parquet_path", "PART_GLOB"]

_TEXT = ("image", "status", "flags")
_INT = ("det_id",)
_META_KEY = b"stereoloc.part"
PART_GLOB = "part-*.parquet"
_PART_RE = re.compile(r"^part-(\d{6,})-([0-9a-f]+)\.parquet$")
_TEMP_RE = re.compile(r"^\.part-\d{6,}-[0-9a-f]+\.[^/]*(\.tmp|\.parquet)$")


def _schema():
    import pyarrow as pa

    def typ(n):
        return pa.string() if n in _TEXT else (pa.int64() if n in _INT else pa.float64())

    return pa.schema([pa.field(n, typ(n), nullable=(n in _TEXT)) for n in FIELDS])


def _table(fixes: Sequence[TrunkFix], meta: dict | None = None):
    import pyarrow as pa

    schema = _schema()
    cols = {n: [getattr(f, n) for f in fixes] for n in FIELDS}
    for n in FIELDS:
        if n in _INT:
            cols[n] = [int(v) for v in cols[n]]
        elif n not in _TEXT:
            cols[n] = [float(v) for v in cols[n]]       # NaN stays NaN (not null)
        else:
            cols[n] = [str(v) for v in cols[n]]
    table = pa.Table.from_pydict(cols, schema=schema)
    if meta is not None:
        table = table.replace_schema_metadata({_META_KEY: json.dumps(meta).encode("utf-8")})
    return table


def is_parquet_path(path: str | os.PathLike) -> bool:
    """True for a ``.parquet`` file name or a folder holding part files."""
    p = Path(path)
    if p.suffix.lower() == ".parquet":
        return True
    return p.is_dir() and any(p.glob(PART_GLOB))


def write_trunks_parquet(path: str | os.PathLike, fixes: Sequence[TrunkFix],
                         meta: dict | None = None) -> Path:
    """Write ``fixes`` as one Parquet file, atomically (the temporary file ends in ``.tmp``, so
    what a killed run leaves behind is no ``*.parquet`` to a reader's glob)."""
    import pyarrow.parquet as pq

    p = Path(path)
    table = _table(list(fixes), meta)
    with atomic_path(p, tmp_suffix=".tmp") as tmp:
        pq.write_table(table, str(tmp))
    return p


def part_name(index: int, key: str) -> str:
    """File name of the part of chunk ``index`` with chunk key ``key`` (hex)."""
    return f"part-{index:06d}-{key}.parquet"


def write_part(folder: str | os.PathLike, index: int, key: str, fixes: Sequence[TrunkFix],
               failures: Sequence[tuple[str, str]] = ()) -> Path:
    """Write one chunk's rows as a part file of the dataset in ``folder`` (atomic).

    ``failures``: ``(pair name, message)`` of the chunk's pairs that failed, kept in the part's
    metadata so that a resumed run reports them again.
    """
    meta = {"index": int(index), "key": str(key), "failures": [list(f) for f in failures]}
    return write_trunks_parquet(Path(folder) / part_name(index, key), fixes, meta)


def list_parts(folder: str | os.PathLike) -> dict[str, Path]:
    """``{file name: path}`` of the finished part files in ``folder`` (temporary files excluded)."""
    p = Path(folder)
    if not p.is_dir():
        return {}
    return {f.name: f for f in sorted(p.glob(PART_GLOB)) if _PART_RE.match(f.name)}


def remove_stale_temps(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary part files a killed run left in ``folder`` (``.part-<index>-<key>.*``,
    hidden; only ever renamed into place when complete); returns what was removed."""
    p = Path(folder)
    gone = []
    for f in sorted(p.glob(".part-*")) if p.is_dir() else ():
        if _TEMP_RE.match(f.name) and f.is_file():
            f.unlink()
            gone.append(f)
    return gone


def part_failures(path: str | os.PathLike) -> list[tuple[str, str]]:
    """The failed pairs recorded in a part file's metadata."""
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        md = pq.read_schema(str(p)).metadata or {}
    except Exception as e:     # pyarrow raises ArrowInvalid / OSError on a damaged file
        raise FileFormatError(f"not a readable Parquet file: {e}", source=p) from None
    raw = md.get(_META_KEY)
    if raw is None:
        return []
    try:
        return [(str(a), str(b)) for a, b in json.loads(raw.decode("utf-8")).get("failures", [])]
    except (ValueError, TypeError, AttributeError):
        raise FileFormatError("damaged part metadata", source=p, field="stereoloc.part") from None


def _read_one(path: Path):
    import pyarrow.parquet as pq

    try:
        return pq.read_table(str(path))
    except Exception as e:     # ArrowInvalid, OSError: not Parquet, truncated
        raise FileFormatError(f"not a readable Parquet file: {e}", source=path) from None


def read_parquet_columns(path: str | os.PathLike, *, what: str | None = None) -> tuple[list[str], dict[str, list]]:
    """The column names and the columns (Python lists: str / int / float, None where null) of a
    Parquet trunk table, or of a dataset folder of part files (parts in name order = chunk order).
    :func:`stereoloc.io.trunks.read_trunk_rows` turns them into rows, as for CSV and JSON."""
    p = Path(path)
    if p.is_dir():
        parts = list_parts(p)
        if not parts:
            raise FileFormatError("no part-*.parquet files in the folder", source=p)
        tables = [_read_one(parts[name]) for name in sorted(parts)]
    elif not p.is_file():
        raise FileFormatError(f"{what} not found" if what else "no such file", source=p)
    else:
        tables = [_read_one(p)]
    names = list(tables[0].column_names)
    for t, src in zip(tables[1:], sorted(list_parts(p))[1:] if p.is_dir() else []):
        if list(t.column_names) != names:
            raise FileFormatError(f"columns differ from the first part's ({','.join(names)})",
                                  source=p / src, field="columns")
    cols: dict[str, list] = {n: [] for n in names}
    for t in tables:
        for n in names:
            cols[n].extend(t.column(n).to_pylist())
    return names, cols
