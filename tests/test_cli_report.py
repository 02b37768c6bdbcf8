"""``stereoloc report``: the paper's numbers, outputs that agree with each other, one-line errors,
and ``locate -> report`` end to end on a simulator scene."""
import csv
import json
import math
import re

import numpy as np
import pytest

from test_evaluation import TABLE5

#: Markdown and LaTeX print metres to 3 decimals and percent to 2 (stereoloc.io.tables.DECIMALS);
#: a printed value agrees with the full-precision one within half its last digit.
PRINTED_TOL = {"m": 0.5e-3 + 1e-9, "pct": 0.5e-2 + 1e-9, "ratio": 0.5e-3 + 1e-9}
#: locate on the 640x360 simulator pair (seed 0) finds 10 of its 11 labelled trunks within the
#: 0.5 m gate with a mean distance error of 0.71 %; the test allows some slack for changes in
#: the localisation stage.
E2E_MIN_MATCHED = 9
E2E_MAX_MEAN_DISTANCE_ERROR_PCT = 2.0


def write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def table5_files(tmp_path, planted=False):
    m = [(i, xm, zm, dm) for i, dm, _, xm, _, zm, _ in TABLE5]
    t = [(i, xa, za, da) for i, _, da, _, xa, _, za in TABLE5]
    if planted:
        m.append(("7", 0.20, 5.0, ""))
        t.append(("7", 0.40, 5.0, ""))
    hdr = ("id", "x_m", "z_m", "distance_m")
    return write_csv(tmp_path / "measured.csv", hdr, m), write_csv(tmp_path / "truth.csv", hdr, t)


def markdown_tables(text):
    """{section title: (header cells, [row cells])} of a Markdown report."""
    out, title = {}, None
    for block in re.split(r"^## ", text, flags=re.M)[1:]:
        lines = block.splitlines()
        title = lines[0].strip()
        rows = [ln for ln in lines[1:] if ln.startswith("|")]
        if not rows:
            continue
        cells = [[c.strip() for c in re.split(r"(?<!\\)\|", r.strip()[1:-1])] for r in rows]
        out[title] = (cells[0], cells[2:])
    return out


def latex_tables(text):
    """{label: [row cells]} of a LaTeX report (header row dropped, mean row kept)."""
    out = {}
    for m in re.finditer(r"\\label\{tab:trunk-([\w-]+)\}(.*?)\\bottomrule", text, re.S):
        body = m.group(2).split(r"\midrule", 1)[1]
        rows = [r.strip() for r in body.replace(r"\midrule", "").split(r"\\") if r.strip()]
        out[m.group(1).replace("-", "_")] = [[c.strip().replace(r"\_", "_")
                                              for c in re.split(r"(?<!\\)&", r)] for r in rows]
    return out


def number(text):
    return None if text in ("n/a", "--", "") else float(text)


def close(printed, value, kind):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return printed is None
    return printed is not None and abs(printed - value) <= PRINTED_TOL.get(kind, 0.0)


# -- the paper's Table 5 ------------------------------------------------------------------------
def test_table5_prints_the_papers_mean_errors(tmp_path, cli):
    meas, truth = table5_files(tmp_path)
    code, out, err = cli("report", "--measured", meas, "--truth", truth, "--match", "id")
    assert code == 0, err
    header, rows = markdown_tables(out)["Per trunk"]
    mean = dict(zip(header, rows[-1]))
    assert mean["Group"] == "Mean"
    assert mean["Distance error /%"] == "1.48"
    assert mean["x error /%"] == "1.57"
    assert mean["z error /%"] in ("1.48", "1.49")
    assert [r[1] for r in rows[:-1]] == ["1", "2", "3", "4", "5", "6"]
    assert dict(zip(header, rows[5]))["x error /%"] == "2.50"      # 0.41 vs 0.40


def test_planted_row_percent_of_actual(tmp_path, cli):
    meas, truth = table5_files(tmp_path, planted=True)
    code, out, _ = cli("report", "--measured", meas, "--truth", truth, "--match", "id")
    assert code == 0
    header, rows = markdown_tables(out)["Per trunk"]
    planted = dict(zip(header, rows[6]))
    assert planted["Id"] == "7"
    assert planted["x error /%"] == "50.00"
    assert planted["Abs. error x /m"] == "0.200"


# -- the four formats agree ---------------------------------------------------------------------
def rich_case(tmp_path):
    """Two shooting positions with images, sigma columns, a missed trunk, a false positive,
    excluded rows and a measurement from an unsurveyed image."""
    header = ("image", "det_id", "x_m", "z_m", "distance_m", "sigma_x_m", "sigma_z_m",
              "sigma_distance_m", "status", "flags")
    rng = np.random.default_rng(0)
    truth_rows, meas_rows = [], []
    for g in ("1", "2"):
        for k in range(5):
            x, z = (-1.5 if k % 2 else 1.5), 3.0 + 1.6 * k + (0.3 if g == "2" else 0.0)
            truth_rows.append((g, f"T{k}", f"pos{g}.png", x, z))
            if (g, k) == ("2", 3):
                continue                                              # missed
            mx, mz = x + rng.normal(0, 0.02), z + rng.normal(0, 0.02 * z)
            meas_rows.append((f"/run/pos{g}.png", k, mx, mz, "", 0.01, 0.004 * z * z, 0.004 * z * z, "ok", ""))
    meas_rows.append(("/run/pos1.png", 7, 0.1, 4.0, "", 0.01, 0.05, 0.05, "ok", ""))           # false
    meas_rows.append(("/run/pos1.png", 8, "", "", "", "", "", "", "no_depth", ""))
    meas_rows.append(("/run/pos2.png", 9, "", "", "", "", "", "", "bad_box", "clipped"))
    meas_rows.append(("/run/pos9.png", 0, 1.0, 4.0, "", "", "", "", "ok", ""))                # unsurveyed
    meas = write_csv(tmp_path / "trunks.csv", header, meas_rows)
    truth = write_csv(tmp_path / "truth.csv", ("group", "id", "image", "x_m", "z_m"), truth_rows)
    return meas, truth


def all_formats(cli, tmp_path, meas, truth, *extra):
    out = {}
    for fmt, suffix in (("markdown", "md"), ("csv", "csv"), ("latex", "tex"), ("json", "json")):
        path = tmp_path / f"report.{suffix}"
        code, stdout, err = cli("report", "--measured", meas, "--truth", truth, "-o", path, *extra)
        assert code == 0, err
        assert stdout.startswith(f"wrote {path} ({fmt}:")
        out[fmt] = path.read_text()
    code, stdout, _ = cli("report", "--measured", meas, "--truth", truth, *extra)
    assert stdout == out["markdown"]                                   # printed by default
    return out


def check_formats_agree(texts):
    from stereoloc.io.tables import (BIN_COLUMNS, COUNT_COLUMNS, SUMMARY_GRID, SUMMARY_QUANTITIES,
                                     read_report_csv)

    doc = json.loads(texts["json"])
    assert "NaN" not in texts["json"]
    s = doc["summary"]
    for key in ("matched", "missed", "false", "mean_distance_error_pct", "mean_x_error_pct",
                "mean_z_error_pct", "max_distance_error_pct", "rmse_distance_m", "mean_abs_x_m",
                "mean_abs_z_m"):
        assert key in s
    # CSV: full precision, the same numbers as JSON
    back = read_report_csv(texts["csv"])
    assert len(back["rows"]) == len(doc["rows"])
    for r_csv, r_json in zip(back["rows"], doc["rows"]):
        for k, v in r_json.items():
            if isinstance(v, float):
                assert float(r_csv[k]) == pytest.approx(v, rel=1e-12)
            else:
                assert r_csv[k] == ("" if v is None else str(v))
    summary_csv = {d["key"]: d["value"] for d in back["summary"]}
    for k, v in s.items():
        if isinstance(v, float):
            assert float(summary_csv[k]) == pytest.approx(v, rel=1e-12)
        elif isinstance(v, dict):
            assert {kk[len(k) + 1:]: int(vv) for kk, vv in summary_csv.items()
                    if kk.startswith(k + ".")} == v
    assert [float(b["lo_m"]) for b in back["bins"]] == [b["lo_m"] for b in doc["bins"]]
    assert [f["det_id"] for f in back["false_positives"]] == [str(f["det_id"]) for f in doc["false_positives"]]
    assert [m["id"] for m in back["missed"]] == [m["id"] for m in doc["missed"]]

    # Markdown and LaTeX: printed values within half their last digit
    md = markdown_tables(texts["markdown"])
    tex = latex_tables(texts["latex"])
    row_keys = ["group", "id", "distance_measured_m", "distance_actual_m", "distance_error_pct",
                "x_measured_m", "x_actual_m", "x_error_pct", "z_measured_m", "z_actual_m", "z_error_pct",
                "abs_distance_error_m", "abs_x_error_m", "abs_z_error_m", "position_error_m",
                "sigma_distance_m", "sigma_x_m", "sigma_z_m"]
    md_rows = md["Per trunk"][1]
    for printed_rows in (md_rows, tex["rows"]):
        assert len(printed_rows) == len(doc["rows"]) + 1              # + the mean row
        for cells, r in zip(printed_rows, doc["rows"]):
            assert cells[0] == (r["group"] or "") and cells[1] == (r["id"] or "")
            for k, c in zip(row_keys[2:], cells[2:]):
                assert close(number(c), r[k], "pct" if k.endswith("_pct") else "m"), (k, c, r[k])
        mean = dict(zip(row_keys, printed_rows[-1]))
        assert close(number(mean["distance_error_pct"]), s["mean_distance_error_pct"], "pct")
        assert close(number(mean["x_error_pct"]), s["mean_x_error_pct"], "pct")
        assert close(number(mean["z_error_pct"]), s["mean_z_error_pct"], "pct")
        assert close(number(mean["abs_z_error_m"]), s["mean_abs_z_m"], "m")
    for grid in (md["Summary"][1], tex["summary"]):
        for (label, tmpl, kind), cells in zip(SUMMARY_GRID, grid):
            assert cells[0] == label.replace("%", "\\%") or cells[0] == label
            for (q, _, _), c in zip(SUMMARY_QUANTITIES, cells[1:]):
                assert close(number(c), s[tmpl.format(q=q)], kind), (tmpl, q, c)
    for counts in (md["Counts"][1], tex["counts"]):
        for col, c in zip(COUNT_COLUMNS, counts[0]):
            want = s[col.key]
            assert (int(c) == want) if col.kind == "int" else close(number(c), want, col.kind)
    bins_md = next(v[1] for k, v in md.items() if k.startswith("By actual distance"))
    for printed in (bins_md, tex["bins"]):
        assert len(printed) == len(doc["bins"])
        for cells, b in zip(printed, doc["bins"]):
            for col, c in zip(BIN_COLUMNS, cells):
                want = b[col.key]
                assert (int(c) == want) if col.kind == "int" else close(number(c), want, col.kind), (col.key, c)
    if doc["missed"]:
        missed_md = next(v[1] for k, v in md.items() if k.startswith("Missed"))
        assert [r[1] for r in missed_md] == [m["id"] for m in doc["missed"]]
        assert [r[1] for r in tex["missed"]] == [m["id"] for m in doc["missed"]]
    if doc["false_positives"]:
        false_md = next(v[1] for k, v in md.items() if k.startswith("False positives"))
        assert [r[3] for r in false_md] == [str(f["det_id"]) for f in doc["false_positives"]]
    return doc


def test_formats_agree_on_a_rich_case(tmp_path, cli):
    meas, truth = rich_case(tmp_path)
    texts = all_formats(cli, tmp_path, meas, truth, "--focal-px", "855", "--baseline-m", "0.125")
    doc = check_formats_agree(texts)
    s = doc["summary"]
    assert (s["matched"], s["missed"], s["false"], s["unsurveyed"]) == (9, 1, 1, 1)
    assert s["excluded"] == {"bad_box": 1, "no_depth": 1}
    assert [m["id"] for m in doc["missed"]] == ["T3"] and doc["missed"][0]["group"] == "2"
    assert [f["det_id"] for f in doc["false_positives"]] == ["7"]
    assert doc["bins"][0]["sigma_z_theory_m"] == pytest.approx(3.5 ** 2 * 0.25 / (855 * 0.125))
    assert "σ d /m" in texts["markdown"] and r"\sigma_d" in texts["latex"]
    assert r"\toprule" in texts["latex"] and r"\bottomrule" in texts["latex"]


# -- options, plots, rig ----------------------------------------------------------------------------
def test_plots_and_rig(tmp_path, cli):
    from stereoloc.io.rig import save_rig
    from stereoloc.sim.rigs import example_rig

    rig_path = save_rig(example_rig(), tmp_path / "rig.yaml")
    meas, truth = rich_case(tmp_path)
    code, out, err = cli("report", "--measured", meas, "--truth", truth, "--rig", rig_path,
                         "--plots", tmp_path / "plots", "--format", "json", "--bin-m", "2")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["summary"]["baseline_m"] == pytest.approx(example_rig().baseline_m)
    assert all(b["sigma_z_theory_m"] > 0 for b in doc["bins"])
    assert [b["hi_m"] - b["lo_m"] for b in doc["bins"]] == [2.0] * len(doc["bins"])
    names = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert names == ["error_vs_distance.png", "top_view_1.png", "top_view_2.png"]
    assert all((tmp_path / "plots" / n).read_bytes()[:4] == b"\x89PNG" for n in names)
    assert "wrote 3 plots" in err                                    # stdout stays the report


def test_slant_ranges_use_the_rigs_mount(tmp_path, cli):
    from stereoloc.io.rig import save_rig
    from stereoloc.rig import Mount
    from stereoloc.sim.rigs import example_rig

    rig_path = save_rig(example_rig().replace(mount=Mount(1.0)), tmp_path / "rig.yaml")
    meas = write_csv(tmp_path / "m.csv", ("id", "x_m", "z_m", "distance_m"), [("a", 3.0, 4.0, 5.0)])
    truth = tmp_path / "t.csv"
    truth.write_text(f"# distance_kind: slant\nid,distance_m\na,{math.sqrt(26.0)}\n")
    code, out, err = cli("report", "--measured", meas, "--truth", truth, "--match", "id",
                         "--rig", rig_path, "--format", "json")
    assert code == 0, err
    row = json.loads(out)["rows"][0]
    assert row["distance_actual_m"] == pytest.approx(5.0) and row["distance_error_pct"] == pytest.approx(0.0, abs=1e-9)
    code, _, err = cli("report", "--measured", meas, "--truth", truth, "--match", "id")
    assert code == 2 and "no mount height" in err
    code, out, _ = cli("report", "--measured", meas, "--truth", truth, "--match", "id",
                       "--mount-height-m", "1", "--format", "csv")
    from stereoloc.io.tables import read_report_csv

    assert code == 0
    assert float(read_report_csv(out)["rows"][0]["distance_actual_m"]) == pytest.approx(5.0)


BAD_TRUTH = [
    ("id,x_m\na,1\n", "truth.csv: header: missing column z_m"),
    ("id,x_m,z_m\na,1,4\nb,1.7.6,5\n", "truth.csv: line 3, column x_m: not a number: '1.7.6'"),
    ("id,x_m,z_m\na,1,4\na,2,5\n", "truth.csv: line 3, column id: duplicate id 'a' (first at line 2)"),
]


@pytest.mark.parametrize("text,message", BAD_TRUTH)
def test_malformed_truth_is_one_line_exit_2(tmp_path, cli, text, message):
    meas, _ = table5_files(tmp_path)
    truth = tmp_path / "truth.csv"
    truth.write_text(text)
    code, out, err = cli("report", "--measured", meas, "--truth", truth)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("stereoloc: error: ")
    assert message in err
    assert "Traceback" not in err


def test_cli_errors(tmp_path, cli):
    meas, truth = rich_case(tmp_path)
    code, _, err = cli("report", "--measured", meas, "--truth", truth, "--match", "id")
    assert code == 2 and "det_id is a box index" in err and err.count("\n") == 1
    code, _, err = cli("report", "--measured", meas, "--truth", truth, "--focal-px", "800")
    assert code == 2 and "--baseline-m" in err
    code, _, err = cli("report", "--measured", meas, "--truth", truth, "--focal-px", "-1", "--baseline-m", "1")
    assert code == 2 and "must be positive" in err
    code, _, err = cli("report", "--measured", meas, "--truth", truth, "--sigma-disparity-px", "-1")
    assert code == 2 and "--sigma-disparity-px" in err
    code, _, err = cli("report", "--measured", tmp_path / "none.csv", "--truth", truth)
    assert code == 2 and "none.csv: measured file not found" in err
    code, out, _ = cli("report", "--help")
    assert code == 0 and "Example:" in out and "--gate-m" in out


def test_no_valid_measurements(tmp_path, cli):
    _, truth = table5_files(tmp_path)
    meas = write_csv(tmp_path / "m.csv", ("image", "det_id", "x_m", "z_m", "status"),
                     [("a.png", 0, "", "", "no_depth")])
    code, out, err = cli("report", "--measured", meas, "--truth", truth, "--format", "json",
                         "--plots", tmp_path / "plots")
    assert code == 0, err
    doc = json.loads(out)
    assert (doc["summary"]["matched"], doc["summary"]["missed"]) == (0, 6)
    assert doc["summary"]["excluded"] == {"no_depth": 1}
    assert doc["summary"]["mean_distance_error_pct"] is None and doc["rows"] == []
    assert len(list((tmp_path / "plots").iterdir())) == 2


def test_note_on_suspicious_horizontal_range(tmp_path, cli):
    meas = write_csv(tmp_path / "m.csv", ("id", "x_m", "z_m"), [("a", 3.0, 4.0)])
    truth = write_csv(tmp_path / "t.csv", ("id", "x_m", "z_m", "distance_m"), [("a", 3.0, 4.0, 5.4)])
    code, _, err = cli("report", "--measured", meas, "--truth", truth)
    assert code == 0 and "stereoloc: note:" in err and "slant" in err


# -- locate -> report on a simulator scene ---------------------------------------------------------
E2E_SIZE = (640, 360)


def test_locate_then_report_on_a_simulator_scene(tmp_path, cli):
    import simcache
    from stereoloc.io.boxes import write_voc
    from stereoloc.io.images import write_image
    from stereoloc.io.rig import save_rig
    from stereoloc.sim import TRUTH_COLUMNS

    pair = simcache.orchard_pair("example", 0, E2E_SIZE)
    write_image(tmp_path / "left.png", pair.left)
    write_image(tmp_path / "right.png", pair.right)
    save_rig(pair.rig, tmp_path / "rig.yaml")
    write_voc(tmp_path / "boxes.xml", pair.labelled_boxes(), image_path=tmp_path / "left.png",
              image_size=E2E_SIZE)
    rows = [tr.as_row() for tr in pair.truth]
    write_csv(tmp_path / "truth.csv", TRUTH_COLUMNS, [[r[c] for c in TRUTH_COLUMNS] for r in rows])
    n_labelled = sum(r["labelled"] for r in rows)

    code, out, err = cli("locate", "--rig", tmp_path / "rig.yaml", "--left", tmp_path / "left.png",
                         "--right", tmp_path / "right.png", "--boxes", tmp_path / "boxes.xml",
                         "-o", tmp_path / "trunks.csv", "--no-progress")
    assert code == 0, err
    texts = all_formats(cli, tmp_path, tmp_path / "trunks.csv", tmp_path / "truth.csv",
                        "--rig", tmp_path / "rig.yaml")
    doc = check_formats_agree(texts)
    s = doc["summary"]
    # the simulator's unlabelled trunks are not part of the survey
    assert s["matched"] + s["missed"] == n_labelled
    with open(tmp_path / "trunks.csv") as f:
        located = list(csv.DictReader(f))
    ok = [r for r in located if r["status"] == "ok"]
    assert s["matched"] + s["false"] == len(ok)
    assert s["excluded_total"] == len(located) - len(ok)
    assert s["matched"] >= E2E_MIN_MATCHED
    assert s["mean_distance_error_pct"] < E2E_MAX_MEAN_DISTANCE_ERROR_PCT
    # locate's JSON output reads the same
    from stereoloc.io.trunks import read_trunks, write_trunks

    write_trunks(tmp_path / "trunks.json", read_trunks(tmp_path / "trunks.csv"), format="json")
    code, out, err = cli("report", "--measured", tmp_path / "trunks.json", "--truth",
                         tmp_path / "truth.csv", "--rig", tmp_path / "rig.yaml", "--format", "json")
    assert code == 0, err
    assert json.loads(out) == doc
    # each row's numbers recomputed from the two files directly
    truth_by_id = {str(r["id"]): r for r in rows}
    for r in doc["rows"]:
        t = truth_by_id[r["id"]]
        m = min(ok, key=lambda q: math.hypot(float(q["x_m"]) - t["x_m"], float(q["z_m"]) - t["z_m"]))
        assert r["x_measured_m"] == pytest.approx(float(m["x_m"]))
        assert r["distance_actual_m"] == pytest.approx(t["distance_m"])
        assert r["distance_error_pct"] == pytest.approx(
            100 * abs(float(m["distance_m"]) - t["distance_m"]) / t["distance_m"], rel=1e-6)


def test_plot_file_names_drop_the_image_suffix():
    from stereoloc.plots.report import _safe

    assert _safe("pos1/left.png") == "pos1_left"
    assert _safe("scene2_left.JPG") == "scene2_left"
    assert _safe("group 3") == "group_3"
