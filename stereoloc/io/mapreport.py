"""The writers of a map's error report (``stereoloc report --map``): Markdown, CSV, LaTeX, JSON.

The same four formats and conventions as the trunk report of :mod:`stereoloc.io.tables`
(its :class:`~stereoloc.io.tables.Column` and :class:`~stereoloc.io.tables.ReportTable`, the
decimals, CSV in ``# section`` blocks at full precision, JSON with ``null`` for undefined).
"""
from __future__ import annotations

import csv
import io
from os import PathLike
from pathlib import Path

from ..errors import ValidationError
from .tables import REPORT_FORMATS, Column, ReportTable, _cells, _csv_value, _flatten, _latex_escape

__all__ = ["map_report_tables", "format_map_report", "write_map_report"]

ROW_COLUMNS = (
    Column("survey_id", "Survey id", "Survey id", "text"),
    Column("tree_id", "Tree id", "Tree id", "text"),
    Column("row", "Row", "Row", "text"),
    Column("x_survey_m", "x survey /m", r"$x$ survey /m"),
    Column("z_survey_m", "z survey /m", r"$z$ survey /m"),
    Column("x_map_m", "x map /m", r"$x$ map /m"),
    Column("z_map_m", "z map /m", r"$z$ map /m"),
    Column("dx_m", "dx /m", r"$\Delta x$ /m"),
    Column("dz_m", "dz /m", r"$\Delta z$ /m"),
    Column("error_m", "Error /m", r"$|\Delta p|$ /m"),
    Column("sigma_x_m", "σ x /m", r"$\sigma_x$ /m"),
    Column("sigma_z_m", "σ z /m", r"$\sigma_z$ /m"),
    Column("err_over_sigma", "Error/σ", r"err/$\sigma$", "ratio"),
    Column("observations", "Pairs seen", "Pairs", "int"),
    Column("diameter_error_m", "Diameter error /m", r"$\Delta D$ /m"),
)
SUMMARY_COLUMNS = (
    Column("surveyed", "Surveyed", "Surveyed", "int"),
    Column("map_ok", "Map ok", "Map ok", "int"),
    Column("matched", "Matched", "Matched", "int"),
    Column("missed", "Missed", "Missed", "int"),
    Column("duplicates", "Duplicates", "Dupl.", "int"),
    Column("mislocated", "Mislocated", "Misloc.", "int"),
    Column("false", "False trees", "False", "int"),
    Column("excluded_total", "Not ok (left out)", "Not ok", "int"),
    Column("recall", "Recall", "Recall", "ratio"),
    Column("precision", "Precision", "Precision", "ratio"),
    Column("rms_error_m", "RMS error /m", r"RMS $|\Delta p|$ /m"),
    Column("max_error_m", "Max error /m", r"Max $|\Delta p|$ /m"),
    Column("rms_err_over_sigma", "RMS error/σ", r"RMS err/$\sigma$", "ratio"),
)
AXIS_COLUMNS = (
    Column("rms_dx_m", "RMS dx /m", r"RMS $\Delta x$ /m"),
    Column("rms_dz_m", "RMS dz /m", r"RMS $\Delta z$ /m"),
    Column("bias_x_m", "Bias x /m", r"Bias $x$ /m"),
    Column("bias_z_m", "Bias z /m", r"Bias $z$ /m"),
    Column("rms_diameter_error_m", "RMS diameter error /m", r"RMS $\Delta D$ /m"),
)
BY_ROW_COLUMNS = (
    Column("row", "Row", "Row", "text"),
    Column("surveyed", "Surveyed", "Surveyed", "int"),
    Column("map_ok", "Map ok", "Map ok", "int"),
    Column("matched", "Matched", "Matched", "int"),
)
MISSED_COLUMNS = (
    Column("survey_id", "Survey id", "Survey id", "text"),
    Column("row", "Row", "Row", "text"),
    Column("x_m", "x /m", r"$x$ /m"),
    Column("z_m", "z /m", r"$z$ /m"),
)
TREE_COLUMNS = (
    Column("tree_id", "Tree id", "Tree id", "text"),
    Column("row", "Row", "Row", "text"),
    Column("x_m", "x /m", r"$x$ /m"),
    Column("z_m", "z /m", r"$z$ /m"),
    Column("sigma_x_m", "σ x /m", r"$\sigma_x$ /m"),
    Column("sigma_z_m", "σ z /m", r"$\sigma_z$ /m"),
    Column("observations", "Pairs seen", "Pairs", "int"),
)
NEAR_COLUMNS = TREE_COLUMNS + (
    Column("near_survey_id", "Nearest survey id", "Near id", "text"),
    Column("distance_m", "Distance /m", "Dist. /m"),
)
ALIGN_COLUMNS = (
    Column("angle_deg", "Angle /deg", r"Angle /$^\circ$", "px"),
    Column("tx_m", "tx /m", r"$t_x$ /m"),
    Column("tz_m", "tz /m", r"$t_z$ /m"),
    Column("inliers", "Trees fitted", "Fitted", "int"),
    Column("rms_residual_m", "RMS residual /m", "RMS res. /m"),
    Column("iterations", "Iterations", "Iter.", "int"),
)


def map_report_tables(report) -> list[ReportTable]:
    """The tables of a :class:`~stereoloc.evaluation_map.MapReport`, in print order."""
    d = report.to_dict()
    s = d["summary"]
    tables = [ReportTable("summary", "Summary", SUMMARY_COLUMNS, ({c.key: s[c.key] for c in SUMMARY_COLUMNS},)),
              ReportTable("axes", "Errors per axis", AXIS_COLUMNS, ({c.key: s[c.key] for c in AXIS_COLUMNS},))]
    if d["alignment"] is not None:
        tables.append(ReportTable("alignment", "Alignment of the survey into the map frame",
                                  ALIGN_COLUMNS, (d["alignment"],)))
    tables += [ReportTable("rows", "Per tree", ROW_COLUMNS, tuple(d["rows"])),
               ReportTable("by_row", "Trees per row", BY_ROW_COLUMNS, tuple(d["rows_by_row"])),
               ReportTable("missed", f"Missed ({len(d['missed'])})", MISSED_COLUMNS, tuple(d["missed"])),
               ReportTable("duplicates", f"Duplicates ({len(d['duplicates'])})", NEAR_COLUMNS,
                           tuple(d["duplicates"])),
               ReportTable("mislocated", f"Mislocated ({len(d['mislocated'])})", NEAR_COLUMNS,
                           tuple(d["mislocated"])),
               ReportTable("false", f"False trees ({len(d['false'])})", TREE_COLUMNS, tuple(d["false"]))]
    return tables


_OPTIONAL = ("missed", "duplicates", "mislocated", "false")


def _intro(report) -> str:
    s = report.summary
    text = (f"Matched {s['matched']} of {s['surveyed']} surveyed trees to the map's {s['map_ok']} ok "
            f"trees by position (optimal assignment, gate {s['gate_m']:g} m); {s['missed']} missed, "
            f"{s['duplicates']} duplicates, {s['mislocated']} mislocated, {s['false']} false trees "
            f"(no surveyed tree within max(gate, 3 σ))")
    if s.get("outside"):
        text += (f"; {s['outside']} surveyed trees farther than {s['survey_margin_m']:g} m from every "
                 "map tree left out")
    if s["excluded"]:
        text += "; left out by map status: " + ", ".join(f"{k} {v}" for k, v in s["excluded"].items())
    if report.alignment is not None:
        a = report.alignment
        text += (f". The survey was aligned into the map frame by a rigid motion: {a.angle_deg:.3f} deg, "
                 f"({a.tx_m:.3f}, {a.tz_m:.3f}) m, fitted to {a.inliers} trees")
        if a.ambiguous:
            text += (f". WARNING: the alignment is ambiguous: another motion fits {a.runner_up_inliers} "
                     f"trees with RMS residual {a.runner_up_rms_m:.3f} m (best {a.rms_residual_m:.3f} m); "
                     "the errors below may be against the wrong trees")
    return text + ". dx, dz = map - survey in the map frame."


def format_markdown(report) -> str:
    out = ["# Tree map errors", "", _intro(report), ""]
    for t in map_report_tables(report):
        if t.name in _OPTIONAL and not t.rows:
            continue
        out += [f"## {t.title}", ""]
        if not t.rows:
            out += ["(none)", ""]
            continue
        out.append("| " + " | ".join(c.header for c in t.columns) + " |")
        out.append("|" + "|".join(":---" if c.kind == "text" else "---:" for c in t.columns) + "|")
        for r in t.rows:
            out.append("| " + " | ".join(x.replace("|", "\\|") for x in _cells(t, r, nan="n/a")) + " |")
        out.append("")
    return "\n".join(out)


def format_latex(report) -> str:
    out = ["% Tree map errors, written by stereoloc report --map.",
           "% Needs \\usepackage{booktabs} and \\usepackage{graphicx}.", "% " + _intro(report), ""]
    for t in map_report_tables(report):
        if not t.rows:
            continue
        spec = "".join("l" if c.kind == "text" else "r" for c in t.columns)
        wide = len(t.columns) > 8
        out += [r"\begin{table}[htbp]", r"\centering", rf"\caption{{{_latex_escape(t.title)}}}",
                rf"\label{{tab:map-{t.name.replace('_', '-')}}}"]
        if wide:
            out.append(r"\resizebox{\textwidth}{!}{%")
        out += [rf"\begin{{tabular}}{{{spec}}}", r"\toprule", " & ".join(c.latex for c in t.columns) + r" \\",
                r"\midrule"]
        out += [" & ".join(_latex_escape(x) for x in _cells(t, r, nan="--")) + r" \\" for r in t.rows]
        out += [r"\bottomrule", r"\end{tabular}" + ("}" if wide else ""), r"\end{table}", ""]
    return "\n".join(out)


def format_csv(report) -> str:
    """One CSV in sections (``# rows``, ``# summary`` as key,value, ``# rows_by_row``, ``# missed``,
    ``# duplicates``, ``# mislocated``, ``# false``, ``# alignment``); full precision, empty =
    undefined; :func:`stereoloc.io.tables.read_report_csv` reads it back."""
    d = report.to_dict()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    sections = [("rows", [c.key for c in ROW_COLUMNS] + ["diameter_survey_m", "diameter_map_m"], d["rows"]),
                ("summary", ["key", "value"], [{"key": k, "value": v} for k, v in _flatten(d["summary"])]),
                ("rows_by_row", [c.key for c in BY_ROW_COLUMNS], d["rows_by_row"]),
                ("missed", [c.key for c in MISSED_COLUMNS] + ["x_survey_m", "z_survey_m"], d["missed"]),
                ("duplicates", [c.key for c in NEAR_COLUMNS], d["duplicates"]),
                ("mislocated", [c.key for c in NEAR_COLUMNS], d["mislocated"]),
                ("false", [c.key for c in TREE_COLUMNS], d["false"])]
    if d["alignment"] is not None:
        a = {k: v for k, v in d["alignment"].items() if k != "T2_map_survey"}
        sections.append(("alignment", list(a), [a]))
    for n, (name, keys, records) in enumerate(sections):
        if n:
            buf.write("\n")
        buf.write(f"# {name}\n")
        w.writerow(keys)
        for r in records:
            w.writerow([_csv_value(r.get(k)) for k in keys])
    return buf.getvalue()


def format_json(report) -> str:
    from .jsonio import dumps

    return dumps(report.to_dict())


_FORMATTERS = {"markdown": format_markdown, "csv": format_csv, "latex": format_latex, "json": format_json}


def format_map_report(report, fmt: str = "markdown") -> str:
    """The map report as text in one of :data:`stereoloc.io.tables.REPORT_FORMATS`."""
    if fmt not in _FORMATTERS:
        raise ValidationError(f"unknown format {fmt!r}; choose from {', '.join(REPORT_FORMATS)}",
                              field="format")
    return _FORMATTERS[fmt](report)


def write_map_report(report, path: str | PathLike, fmt: str = "markdown") -> Path:
    """Write the map report atomically."""
    from .atomic import write_text_atomic

    return write_text_atomic(path, format_map_report(report, fmt))
