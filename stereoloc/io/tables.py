"""The report's tables: the reader of measured trunk positions and the writers of the error
report (Markdown, CSV, LaTeX, JSON).

Measured positions are ``locate``'s output (or a looser table with ``x_m, z_m``), read through
:func:`stereoloc.io.trunks.read_trunk_rows` in its lenient mode: the one reader of trunk
tables. The forgiving CSV reader (:class:`CsvTable`, :func:`read_csv_table`, :func:`parse_float`,
:func:`normalize_id`) lives in :mod:`stereoloc.io.csvtable` and is re-exported here.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from ..errors import FileFormatError, ValidationError
from .csvtable import CsvTable, normalize_id, parse_float, read_csv_table

__all__ = [
    "CsvTable",
    "read_csv_table",
    "parse_float",
    "normalize_id",
    "read_measured",
    "REPORT_FORMATS",
    "format_report",
    "write_report",
    "read_report_csv",
    "report_tables",
    "Column",
    "ReportTable",
]


# -- measured trunk positions ------------------------------------------------------------------
def read_measured(path: str | PathLike) -> list:
    """Read measured trunk positions: ``locate``'s CSV (or JSON) output, or any table with
    ``x_m, z_m`` and optionally ``id, image, group, det_id, distance_m, status, sigma_*_m``
    (the lenient mode of :func:`stereoloc.io.trunks.read_trunk_rows`).

    Returns
    -------
    list of :class:`stereoloc.evaluation.MeasuredTrunk`, in file order.

    Raises
    ------
    FileFormatError
        On a missing ``x_m``/``z_m`` column, a non-numeric value, or an ``id`` that repeats
        within one image.
    """
    from ..evaluation import OK, MeasuredTrunk
    from .trunks import read_trunk_rows

    t = read_trunk_rows(path, lenient=True, require=("x_m", "z_m"), what="measured file")
    out = []
    seen: dict[tuple, int] = {}
    for i in range(len(t)):
        status = t.text(i, "status") or OK
        tid = normalize_id(t.text(i, "id"))
        image = t.text(i, "image")
        if tid is not None:
            key = (image, t.text(i, "group"), tid)
            if key in seen:
                raise FileFormatError(f"duplicate id {tid!r} (first at line {seen[key]})", source=t.source,
                                      field=t.where(i, "id"))
            seen[key] = t.lines[i]
        out.append(MeasuredTrunk(
            x_m=t.number(i, "x_m"), z_m=t.number(i, "z_m"), distance_m=t.number(i, "distance_m"),
            id=tid, image=image, group=t.text(i, "group"), status=status,
            det_id=normalize_id(t.text(i, "det_id")),
            sigma_x_m=t.number(i, "sigma_x_m"), sigma_z_m=t.number(i, "sigma_z_m"),
            sigma_distance_m=t.number(i, "sigma_distance_m"), line=t.lines[i]))
    return out


# -- report writers ------------------------------------------------------------------------------
REPORT_FORMATS = ("markdown", "csv", "latex", "json")
_SUFFIX_FORMAT = {".md": "markdown", ".markdown": "markdown", ".csv": "csv", ".tex": "latex",
                  ".json": "json"}

#: Decimals shown in Markdown and LaTeX per kind of value (CSV and JSON keep full precision).
DECIMALS = {"m": 3, "pct": 2, "ratio": 3, "px": 2}


@dataclass(frozen=True)
class Column:
    """A report column: ``key`` in the row records, Markdown and LaTeX headers, and the kind of
    value (``text``, ``int``, ``m``, ``pct``, ``ratio``, ``px``) that sets the decimals."""

    key: str
    header: str
    latex: str
    kind: str = "m"


@dataclass(frozen=True)
class ReportTable:
    """One table of the report: ``rows`` are dicts keyed by the columns' keys; ``footer`` rows
    (the mean row) are set apart by a rule."""

    name: str
    title: str
    columns: tuple[Column, ...]
    rows: tuple[dict, ...]
    footer: tuple[dict, ...] = ()


def _row_columns(has_sigma: bool) -> tuple[Column, ...]:
    cols = [
        Column("group", "Group", "Group", "text"),
        Column("id", "Id", "Id", "text"),
        Column("distance_measured_m", "Distance measured /m", r"$d$ meas. /m"),
        Column("distance_actual_m", "Distance actual /m", r"$d$ actual /m"),
        Column("distance_error_pct", "Distance error /%", r"$d$ err. /\%", "pct"),
        Column("x_measured_m", "x measured /m", r"$x$ meas. /m"),
        Column("x_actual_m", "x actual /m", r"$x$ actual /m"),
        Column("x_error_pct", "x error /%", r"$x$ err. /\%", "pct"),
        Column("z_measured_m", "z measured /m", r"$z$ meas. /m"),
        Column("z_actual_m", "z actual /m", r"$z$ actual /m"),
        Column("z_error_pct", "z error /%", r"$z$ err. /\%", "pct"),
        Column("abs_distance_error_m", "Abs. error d /m", r"$|\Delta d|$ /m"),
        Column("abs_x_error_m", "Abs. error x /m", r"$|\Delta x|$ /m"),
        Column("abs_z_error_m", "Abs. error z /m", r"$|\Delta z|$ /m"),
        Column("position_error_m", "Position error /m", r"$|\Delta p|$ /m"),
    ]
    if has_sigma:
        cols += [Column("sigma_distance_m", "σ d /m", r"$\sigma_d$ /m"),
                 Column("sigma_x_m", "σ x /m", r"$\sigma_x$ /m"),
                 Column("sigma_z_m", "σ z /m", r"$\sigma_z$ /m")]
    return tuple(cols)


#: The summary grid of Markdown and LaTeX: (row label, summary key template, kind); the
#: template's ``{q}`` is ``distance``, ``x`` or ``z``.
SUMMARY_GRID = (
    ("Mean error /%", "mean_{q}_error_pct", "pct"),
    ("Median error /%", "median_{q}_error_pct", "pct"),
    ("Max error /%", "max_{q}_error_pct", "pct"),
    ("RMSE /m", "rmse_{q}_m", "m"),
    ("Mean abs. error /m", "mean_abs_{q}_m", "m"),
    ("Max abs. error /m", "max_abs_{q}_m", "m"),
    ("Bias (measured - actual) /m", "bias_{q}_m", "m"),
)
SUMMARY_QUANTITIES = (("distance", "Distance", "Distance"), ("x", "x", "$x$"), ("z", "z", "$z$"))
COUNT_COLUMNS = (
    Column("matched", "Matched", "Matched", "int"),
    Column("missed", "Missed", "Missed", "int"),
    Column("false", "False positives", "False pos.", "int"),
    Column("unsurveyed", "Unsurveyed", "Unsurveyed", "int"),
    Column("excluded_total", "Excluded by status", "Excluded", "int"),
    Column("recall", "Recall", "Recall", "ratio"),
    Column("precision", "Precision", "Precision", "ratio"),
    Column("mean_position_error_m", "Mean position error /m", r"Mean $|\Delta p|$ /m"),
    Column("rmse_position_m", "RMSE position /m", r"RMSE $|\Delta p|$ /m"),
)
BIN_COLUMNS = (
    Column("lo_m", "From /m", "From /m", "m"),
    Column("hi_m", "To /m", "To /m", "m"),
    Column("matched", "Matched", "Matched", "int"),
    Column("missed", "Missed", "Missed", "int"),
    Column("recall", "Recall", "Recall", "ratio"),
    Column("mean_distance_error_pct", "Mean distance error /%", r"Mean $d$ err. /\%", "pct"),
    Column("max_distance_error_pct", "Max distance error /%", r"Max $d$ err. /\%", "pct"),
    Column("rmse_distance_m", "RMSE distance /m", r"RMSE $d$ /m"),
    Column("mean_abs_distance_m", "Mean abs. error d /m", r"Mean $|\Delta d|$ /m"),
    Column("mean_x_error_pct", "Mean x error /%", r"Mean $x$ err. /\%", "pct"),
    Column("mean_abs_x_m", "Mean abs. error x /m", r"Mean $|\Delta x|$ /m"),
    Column("mean_z_error_pct", "Mean z error /%", r"Mean $z$ err. /\%", "pct"),
    Column("mean_abs_z_m", "Mean abs. error z /m", r"Mean $|\Delta z|$ /m"),
    Column("sigma_z_theory_m", "σ_Z theory /m", r"$\sigma_Z$ theory /m"),
)
MISSED_COLUMNS = (
    Column("group", "Group", "Group", "text"),
    Column("id", "Id", "Id", "text"),
    Column("image", "Image", "Image", "text"),
    Column("x_m", "x actual /m", r"$x$ actual /m"),
    Column("z_m", "z actual /m", r"$z$ actual /m"),
    Column("distance_m", "Distance actual /m", r"$d$ actual /m"),
)
FALSE_COLUMNS = (
    Column("image", "Image", "Image", "text"),
    Column("group", "Group", "Group", "text"),
    Column("id", "Id", "Id", "text"),
    Column("det_id", "Box", "Box", "text"),
    Column("x_m", "x measured /m", r"$x$ meas. /m"),
    Column("z_m", "z measured /m", r"$z$ meas. /m"),
    Column("distance_m", "Distance measured /m", r"$d$ meas. /m"),
)


def report_tables(report) -> list[ReportTable]:
    """The tables of an :class:`~stereoloc.evaluation.ErrorReport`, as Markdown and LaTeX show
    them: per trunk (with the mean row), summary grid, counts, by distance, missed, false."""
    d = report.to_dict()
    s = d["summary"]
    cols = _row_columns(report.has_sigma)
    mean_row = {"group": "Mean", "id": "",
                "distance_error_pct": s["mean_distance_error_pct"],
                "x_error_pct": s["mean_x_error_pct"], "z_error_pct": s["mean_z_error_pct"],
                "abs_distance_error_m": s["mean_abs_distance_m"], "abs_x_error_m": s["mean_abs_x_m"],
                "abs_z_error_m": s["mean_abs_z_m"], "position_error_m": s["mean_position_error_m"]}
    tables = [ReportTable("rows", "Per trunk", cols, tuple(d["rows"]),
                          (mean_row,) if d["rows"] else ())]
    grid_cols = (Column("metric", "", "", "text"),) + tuple(
        Column(q, label, latex, "num") for q, label, latex in SUMMARY_QUANTITIES)
    grid_rows = tuple({"metric": label, "_kind": kind,
                       **{q: s[tmpl.format(q=q)] for q, _, _ in SUMMARY_QUANTITIES}}
                      for label, tmpl, kind in SUMMARY_GRID)
    tables.append(ReportTable("summary", "Summary", grid_cols, grid_rows))
    tables.append(ReportTable("counts", "Counts", COUNT_COLUMNS, ({k.key: s[k.key] for k in COUNT_COLUMNS},)))
    tables.append(ReportTable("bins", f"By actual distance ({s['bin_m']:g} m bins)", BIN_COLUMNS,
                              tuple(d["bins"])))
    tables.append(ReportTable("missed", f"Missed ({len(d['missed'])})", MISSED_COLUMNS, tuple(d["missed"])))
    tables.append(ReportTable("false_positives", f"False positives ({len(d['false_positives'])})",
                              FALSE_COLUMNS, tuple(d["false_positives"])))
    return tables


def _fmt(value, kind: str, *, nan: str) -> str:
    if value is None:
        return "" if kind == "text" else nan
    if kind == "text":
        return str(value)
    if kind == "int":
        return str(int(value))
    v = float(value)
    if not math.isfinite(v):
        return nan
    return f"{v:.{DECIMALS.get(kind, 3)}f}"


def _cells(table: ReportTable, row: dict, *, nan: str) -> list[str]:
    out = []
    for c in table.columns:
        if c.key not in row:            # a cell the row does not fill (the mean row's values)
            out.append("")
            continue
        kind = row.get("_kind", c.kind) if c.kind == "num" else c.kind
        out.append(_fmt(row[c.key], kind, nan=nan))
    return out


def _intro(report) -> str:
    s = report.summary
    how = ("by trunk id" if s["match"] == "id" else
           f"by position (optimal assignment, gate {s['gate_m']:g} m)")
    text = (f"Matched {s['matched']} of {s['matched'] + s['missed']} surveyed trunks {how}; "
            f"{s['missed']} missed, {s['false']} false positives")
    if s["unsurveyed"]:
        text += f", {s['unsurveyed']} measurements in images/groups without truth (not counted)"
    if s["excluded"]:
        text += ("; left out by status: " +
                 ", ".join(f"{k} {v}" for k, v in s["excluded"].items()))
    text += ". Percent errors are relative to the actual value."
    if report.focal_px and report.baseline_m:
        text += (f" Theoretical depth error sigma_Z = Z^2 sigma_d / (f B) with f = {report.focal_px:.1f} px, "
                 f"B = {report.baseline_m:.4f} m, sigma_d = {report.sigma_disparity_px:g} px.")
    return text


def format_markdown(report) -> str:
    """The report as GitHub-flavoured Markdown (what ``stereoloc report`` prints)."""
    out = ["# Trunk positioning errors", "", _intro(report), ""]
    for t in report_tables(report):
        if t.name in ("missed", "false_positives") and not t.rows:
            continue
        out += [f"## {t.title}", ""]
        if not t.rows:
            out += ["(none)", ""]
            continue
        out.append("| " + " | ".join(c.header for c in t.columns) + " |")
        out.append("|" + "|".join(":---" if c.kind == "text" else "---:" for c in t.columns) + "|")
        for r in t.rows + t.footer:
            out.append("| " + " | ".join(x.replace("|", "\\|") for x in _cells(t, r, nan="n/a")) + " |")
        out.append("")
    return "\n".join(out)


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\^{}"}


def _latex_escape(s: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in s)


def format_latex(report) -> str:
    """The report as LaTeX ``booktabs`` tables (``\\usepackage{booktabs}``, ``graphicx``)."""
    out = ["% Trunk positioning errors, written by stereoloc report.",
           "% Needs \\usepackage{booktabs} and \\usepackage{graphicx}.",
           "% " + _intro(report), ""]
    for t in report_tables(report):
        if not t.rows:
            continue
        spec = "".join("l" if c.kind == "text" else "r" for c in t.columns)
        out += [r"\begin{table}[htbp]", r"\centering",
                rf"\caption{{{_latex_escape(t.title)}}}", rf"\label{{tab:trunk-{t.name.replace('_', '-')}}}"]
        wide = len(t.columns) > 8
        if wide:
            out.append(r"\resizebox{\textwidth}{!}{%")
        out += [rf"\begin{{tabular}}{{{spec}}}", r"\toprule",
                " & ".join(c.latex for c in t.columns) + r" \\", r"\midrule"]
        for r in t.rows:
            out.append(" & ".join(_latex_escape(x) for x in _cells(t, r, nan="--")) + r" \\")
        if t.footer:
            out.append(r"\midrule")
            for r in t.footer:
                out.append(" & ".join(_latex_escape(x) for x in _cells(t, r, nan="--")) + r" \\")
        out += [r"\bottomrule", r"\end{tabular}" + ("}" if wide else ""), r"\end{table}", ""]
    return "\n".join(out)


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return str(v)


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _flatten(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def format_csv(report) -> str:
    """The report as one CSV file in sections, each introduced by a ``# name`` line:
    ``rows``, ``summary`` (``key,value``; nested keys as ``excluded.<status>``), ``bins``,
    ``missed``, ``false_positives``. Full precision; empty cell = undefined.
    :func:`read_report_csv` reads it back."""
    d = report.to_dict()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    row_keys = list(d["rows"][0]) if d["rows"] else [
        "group", "id", "image", "measured_id"] + [c.key for c in _row_columns(True)[2:]]
    sections = [("rows", row_keys, d["rows"]),
                ("summary", ["key", "value"], [{"key": k, "value": v} for k, v in _flatten(d["summary"])]),
                ("bins", [c.key for c in BIN_COLUMNS], d["bins"]),
                ("missed", [c.key for c in MISSED_COLUMNS], d["missed"]),
                ("false_positives", [c.key for c in FALSE_COLUMNS], d["false_positives"])]
    for n, (name, keys, records) in enumerate(sections):
        if n:
            buf.write("\n")
        buf.write(f"# {name}\n")
        w.writerow(keys)
        for r in records:
            w.writerow([_csv_value(r.get(k)) for k in keys])
    return buf.getvalue()


def read_report_csv(path_or_text: str | PathLike) -> dict[str, list[dict[str, str]]]:
    """Read a :func:`format_csv` file back: ``{section: [record, ...]}`` with text cells."""
    p = Path(path_or_text) if not str(path_or_text).lstrip().startswith("#") else None
    text = p.read_text(encoding="utf-8") if p is not None else str(path_or_text)
    out: dict[str, list[dict[str, str]]] = {}
    name = None
    header = None
    for cells in csv.reader(io.StringIO(text)):
        if not cells:
            continue
        if len(cells) == 1 and cells[0].startswith("# "):
            name, header = cells[0][2:].strip(), None
            out[name] = []
            continue
        if name is None:
            raise FileFormatError("not a stereoloc report CSV (no '# rows' section)", source=p)
        if header is None:
            header = cells
            continue
        out[name].append(dict(zip(header, cells)))
    return out


def format_json(report) -> str:
    """The JSON contract ``{"summary": {...}, "rows": [...], "bins": [...], "missed": [...],
    "false_positives": [...]}``; undefined values are ``null``, never NaN."""
    from .jsonio import dumps

    return dumps(report.to_dict())


_FORMATTERS = {"markdown": format_markdown, "csv": format_csv, "latex": format_latex, "json": format_json}


def format_report(report, fmt: str = "markdown") -> str:
    """The report as text in one of :data:`REPORT_FORMATS`."""
    if fmt not in _FORMATTERS:
        raise ValidationError(f"unknown format {fmt!r}; choose from {', '.join(REPORT_FORMATS)}",
                              field="format")
    return _FORMATTERS[fmt](report)


def format_from_suffix(path: str | PathLike) -> str | None:
    return _SUFFIX_FORMAT.get(Path(path).suffix.lower())


def write_report(report, path: str | PathLike, fmt: str | None = None) -> Path:
    """Write the report atomically; the format from ``fmt`` or the suffix (.md .csv .tex .json)."""
    from .atomic import write_text_atomic

    fmt = fmt or format_from_suffix(path) or "markdown"
    return write_text_atomic(path, format_report(report, fmt))

