"""Reading CSV tables: a forgiving CSV reader with errors that name the line and column, and
the one parser of numbers and ids in text cells (with the one set of NaN tokens).

CSV input is forgiving about what spreadsheets do and strict about what matters: a UTF-8 byte
order mark, ``;`` or tab as separator (then ``4,33`` is read as 4.33, the European way),
blank lines, ``# key: value`` comment lines before the header (kept as metadata), column
names in any case (``ID`` for ``id``, unless both exist: ``X_m`` is not ``x_m``); every value
that should be a number and is not is an error naming the file, the line and the column::

    stereoloc: error: truth.csv: line 4, column x_m: not a number: '1,7.6'

Used by the truth reader (:mod:`.truth`) and the trunk-table reader (:mod:`.trunks`).
"""
from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Sequence

from ..errors import FileFormatError

__all__ = ["NAN_TOKENS", "CsvTable", "read_csv_table", "parse_csv_text", "parse_float", "normalize_id"]

#: Cell texts that mean "no value" (NaN), compared in lower case after stripping.
NAN_TOKENS = frozenset({"", "nan", "null", "none", "na", "n/a", "-", "--"})

@dataclass(frozen=True)
class CsvTable:
    """A CSV file read as text cells.

    ``columns`` are the header's names, stripped (looked up ignoring case, see :meth:`key`); ``rows[i]`` maps them to the
    stripped cell texts of the i-th data row, which is on file line ``lines[i]``; ``meta`` holds
    ``# key: value`` comment lines found before the header; ``decimal_comma`` is True for
    ``;``-separated files."""

    path: str
    columns: tuple[str, ...]
    rows: tuple[dict[str, str], ...]
    lines: tuple[int, ...]
    meta: dict[str, str] = field(default_factory=dict)
    decimal_comma: bool = False

    def key(self, column: str) -> str | None:
        """The header name for ``column``: the exact name, else the one name that equals it
        ignoring case (``ID`` for ``id``; but ``X_m`` never stands in when ``x_m`` exists)."""
        if column in self.columns:
            return column
        folded = [c for c in self.columns if c.lower() == column.lower()]
        return folded[0] if len(folded) == 1 else None

    def has(self, column: str) -> bool:
        return self.key(column) is not None

    def where(self, i: int, column: str | None = None) -> str:
        return f"line {self.lines[i]}" + (f", column {column}" if column else "")

    def get(self, i: int, column: str) -> str | None:
        """The raw cell text ('' when empty), ``None`` when the column is absent."""
        k = self.key(column)
        return None if k is None else self.rows[i].get(k, "")

    def text(self, i: int, column: str) -> str | None:
        """The cell as text, ``None`` when the column is absent or the cell empty."""
        return self.get(i, column) or None

    def float(self, i: int, column: str, *, required: bool = False) -> float:
        """The cell as a finite float; NaN when empty/``nan`` (an error when ``required``)."""
        k = self.key(column)
        if k is None:
            return math.nan
        return parse_float(self.rows[i][k], source=self.path, field=self.where(i, k),
                           required=required, decimal_comma=self.decimal_comma)


def parse_float(text: Any, *, source=None, field: str | None = None, required: bool = False,
                decimal_comma: bool = False) -> float:
    """Parse one number; empty, ``nan``, ``null``, ``NA`` are NaN (an error when ``required``).

    Raises
    ------
    FileFormatError
        When the text is not a finite number.
    """
    if isinstance(text, bool):
        raise FileFormatError(f"not a number: {text!r}", source=source, field=field)
    if isinstance(text, (int, float)):
        v = float(text)
        if math.isnan(v) and not required:
            return v
        s = repr(text)
    else:
        s = "" if text is None else str(text).strip()
        if s.lower() in NAN_TOKENS:
            if required:
                raise FileFormatError("missing value", source=source, field=field)
            return math.nan
        t = s.replace(",", ".") if decimal_comma and s.count(",") == 1 and "." not in s else s
        try:
            v = float(t)
        except ValueError:
            raise FileFormatError(f"not a number: {s!r}", source=source, field=field) from None
    if not math.isfinite(v):
        raise FileFormatError(f"not a finite number: {s!r}", source=source, field=field)
    return v


def normalize_id(value: Any) -> str | None:
    """A trunk id as text; ``None`` when empty. ``3.0`` (what spreadsheets make of ``3``)
    becomes ``3``."""
    if value is None or isinstance(value, float) and math.isnan(value):
        return None
    s = str(value).strip()
    if s.lower() in ("", "nan", "null", "none"):
        return None
    m = re.fullmatch(r"(-?\d+)\.0+", s)
    return m.group(1) if m else s


def read_csv_table(path: str | PathLike, *, required: Sequence[str] = (),
                   what: str = "table") -> CsvTable:
    """Read a CSV file into a :class:`CsvTable`.

    Parameters
    ----------
    path : file name
    required : column names that must be present
    what : what the file is, for messages (``"truth file"``)

    Raises
    ------
    FileFormatError
        When the file cannot be read, is empty, has a row with more cells than the header, a
        header that repeats a name, or lacks a required column.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise FileFormatError(f"{what} not found", source=p) from None
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"cannot read {what}: {e}", source=p) from None
    return parse_csv_text(text, p, required=required, what=what)


def parse_csv_text(text: str, source: str | PathLike, *, required: Sequence[str] = (),
                   what: str = "table") -> CsvTable:
    """:func:`read_csv_table` on text already read from ``source`` (named in messages)."""
    p = source
    meta: dict[str, str] = {}
    all_lines = text.splitlines()
    header_at = None
    for n, line in enumerate(all_lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = re.fullmatch(r"#\s*([A-Za-z_][\w.]*)\s*[:=]\s*(.*?)\s*", s)
            if m:
                meta[m.group(1).lower()] = m.group(2)
            continue
        header_at = n
        break
    if header_at is None:
        raise FileFormatError(f"empty {what}: no header line", source=p)
    head = all_lines[header_at]
    delim = ";" if head.count(";") > head.count(",") else "\t" if head.count("\t") > head.count(",") else ","
    reader = csv.reader(io.StringIO("\n".join(all_lines[header_at:])), delimiter=delim)
    header = [h.strip() for h in next(reader)]
    seen = set()
    for h in header:
        if h in seen and h:
            raise FileFormatError(f"column {h!r} appears twice in the header", source=p,
                                  field=f"line {header_at + 1}")
        seen.add(h)
    rows, lines = [], []
    for k, cells in enumerate(reader):
        line_no = header_at + 2 + k
        if not any(c.strip() for c in cells) or cells[0].strip().startswith("#"):
            continue
        if len(cells) > len(header) and any(c.strip() for c in cells[len(header):]):
            raise FileFormatError(f"{len(cells)} cells but the header has {len(header)} columns",
                                  source=p, field=f"line {line_no}")
        rows.append({h: (cells[j].strip() if j < len(cells) else "") for j, h in enumerate(header) if h})
        lines.append(line_no)
    missing = [c for c in required if not CsvTable("", tuple(header), (), ()).has(c)]
    if missing:
        raise FileFormatError(f"missing column{'s' if len(missing) > 1 else ''} "
                              f"{', '.join(missing)} (the header has: {', '.join(h for h in header if h)})",
                              source=p, field="header")
    return CsvTable(str(p), tuple(h for h in header if h), tuple(rows), tuple(lines), meta, delim == ";")
