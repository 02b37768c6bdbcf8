"""stereoloc report --map: a tree map against a survey, on planted maps with exact answers."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.evaluation_map import MapTree, SurveyTree, align_survey, evaluate_map, se2_fit
from stereoloc.io.survey import TREES_COLUMNS, read_survey_csv, read_trees_csv
from stereoloc.io.tables import read_report_csv

SIGMA_X, SIGMA_Z = 0.02, 0.04


def _survey(n_per_row=12, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    for row, x0 in (("left", -1.8), ("right", 1.8)):
        for k in range(n_per_row):
            out.append(SurveyTree(x0 + rng.uniform(-0.1, 0.1), 2.0 + 1.6 * k + rng.uniform(-0.2, 0.2),
                                  id=f"{row[0].upper()}{k:02d}", row=row))
    return out


def _offsets(n):
    k = np.arange(n)
    return 0.01 * ((k % 3) - 1), 0.015 * ((k % 5) - 2)          # planted, up to 1 cm / 3 cm


def _planted_map(survey):
    """Map with planted offsets, 2 trees missing, 1 mislocated, 1 duplicate, 2 false, 1 tentative."""
    dx, dz = _offsets(len(survey))
    trees = []
    for i, s in enumerate(survey):
        if i in (4, 17):                                          # not in the map: missed
            continue
        if i == 9:                                                # 0.40 m off, but its σ says 0.2 m
            trees.append(MapTree(s.x_m + 0.40, s.z_m, f"m{i}", s.row, 0.2, 0.2, observations=3))
            continue
        trees.append(MapTree(s.x_m + dx[i], s.z_m + dz[i], f"m{i}", s.row, SIGMA_X, SIGMA_Z,
                             observations=5))
    s6 = survey[6]
    trees.append(MapTree(s6.x_m + 0.05, s6.z_m + 0.12, "dup6", s6.row, SIGMA_X, SIGMA_Z, observations=2))
    trees.append(MapTree(0.0, 5.0, "false_alley", None, SIGMA_X, SIGMA_Z, observations=2))
    trees.append(MapTree(6.0, 30.0, "false_far", None, 0.5, 0.5, observations=2))
    trees.append(MapTree(-1.8, 12.0, "tent", "left", SIGMA_X, SIGMA_Z, observations=1, status="tentative"))
    return trees


def _expected_errors(survey):
    dx, dz = _offsets(len(survey))
    keep = [i for i in range(len(survey)) if i not in (4, 17, 9)]
    return keep, dx[keep], dz[keep]


def test_planted_map_exact_counts_and_errors():
    survey = _survey()
    rep = evaluate_map(survey, _planted_map(survey), gate_m=0.25)
    s = rep.summary
    assert (s["surveyed"], s["matched"], s["missed"], s["duplicates"], s["duplicated_trees"],
            s["mislocated"], s["false"]) == (24, 21, 3, 1, 1, 1, 2)
    assert s["excluded"] == {"tentative": 1} and s["map_ok"] == 25
    assert {m["survey_id"] for m in rep.missed} == {"L04", "R05", "L09"}
    assert [d["tree_id"] for d in rep.duplicates] == ["dup6"] and rep.duplicates[0]["near_survey_id"] == "L06"
    assert [d["tree_id"] for d in rep.mislocated] == ["m9"]
    assert sorted(f["tree_id"] for f in rep.false) == ["false_alley", "false_far"]
    keep, dx, dz = _expected_errors(survey)
    assert [r.survey_id for r in rep.rows] == [survey[i].id for i in keep]
    np.testing.assert_allclose([r.dx_m for r in rep.rows], dx, atol=1e-12)
    np.testing.assert_allclose([r.dz_m for r in rep.rows], dz, atol=1e-12)
    assert s["rms_error_m"] == pytest.approx(math.sqrt(np.mean(dx ** 2 + dz ** 2)), abs=1e-12)
    want_ratio = math.sqrt(np.mean(((dx / SIGMA_X) ** 2 + (dz / SIGMA_Z) ** 2) / 2))
    assert s["rms_err_over_sigma"] == pytest.approx(want_ratio, abs=1e-12)
    assert s["recall"] == pytest.approx(21 / 24) and s["precision"] == pytest.approx(21 / 25)
    by_row = {r["row"]: r for r in rep.by_row}
    # left: 12 surveyed; the map lacks L04, has the mislocated L09 and the duplicate of L06
    assert by_row["left"] == {"row": "left", "surveyed": 12, "map_ok": 12, "matched": 10}
    assert by_row["right"]["surveyed"] == 12 and by_row["right"]["matched"] == 11


def test_false_tree_inside_3_sigma_is_not_false():
    # 0.6 m from a surveyed tree: false with σ 0.1 m (6 σ), mislocated with σ 0.25 m (2.4 σ).
    survey = [SurveyTree(0.0, 3.0, id="a"), SurveyTree(0.0, 9.0, id="b")]
    tight = [MapTree(0.0, 3.0, "1", sigma_x_m=0.01, sigma_z_m=0.01), MapTree(0.6, 9.0, "2", sigma_x_m=0.1, sigma_z_m=0.1)]
    loose = [tight[0], MapTree(0.6, 9.0, "2", sigma_x_m=0.25, sigma_z_m=0.25)]
    assert evaluate_map(survey, tight).summary["false"] == 1
    s = evaluate_map(survey, loose).summary
    assert (s["false"], s["mislocated"], s["missed"]) == (0, 1, 1)


def _motion(angle_deg, tx, tz):
    a = math.radians(angle_deg)
    T = np.eye(3)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[:2, 2] = [tx, tz]
    return T


def _to_frame(survey, T):
    xz = np.array([[s.x_m, s.z_m] for s in survey]) @ T[:2, :2].T + T[:2, 2]
    return [SurveyTree(float(x), float(z), s.id, s.row) for s, (x, z) in zip(survey, xz)]


def test_se2_fit_recovers_a_motion():
    rng = np.random.default_rng(1)
    a = rng.uniform(-10, 10, (8, 2))
    T = _motion(37.0, 5.0, -2.0)
    np.testing.assert_allclose(se2_fit(a, a @ T[:2, :2].T + T[:2, 2]), T, atol=1e-12)
    with pytest.raises(ValidationError, match="need >= 2"):
        se2_fit(a[:1], a[:1])


def test_align_recovers_rotated_shifted_survey_exactly():
    survey = _survey()
    exact = [MapTree(s.x_m, s.z_m, f"m{i}", s.row, SIGMA_X, SIGMA_Z, observations=4)
             for i, s in enumerate(survey) if i not in (4, 17)]
    exact += [MapTree(0.0, 5.0, "false_alley", None, SIGMA_X, SIGMA_Z)]
    T_survey_map = _motion(30.0, 512_340.0, 5_321_000.0)              # an RTK grid, metres
    far = _to_frame(survey, T_survey_map)
    rep = evaluate_map(far, exact, gate_m=0.25, align=True)
    np.testing.assert_allclose(rep.alignment.T2_map_survey, np.linalg.inv(T_survey_map), atol=1e-6)
    assert rep.alignment.angle_deg == pytest.approx(-30.0, abs=1e-7)
    s = rep.summary
    assert (s["matched"], s["missed"], s["false"], s["duplicates"]) == (22, 2, 1, 0)
    assert s["rms_error_m"] < 1e-6
    # Without --align nothing matches.
    assert evaluate_map(far, exact).summary["matched"] == 0


def test_align_with_planted_errors_keeps_counts_and_is_robust():
    survey = _survey()
    trees = _planted_map(survey)
    T_survey_map = _motion(-75.0, -40.0, 12.5)
    rep = evaluate_map(_to_frame(survey, T_survey_map), trees, gate_m=0.25, align=True)
    s = rep.summary
    assert (s["matched"], s["missed"], s["duplicates"], s["mislocated"], s["false"]) == (21, 3, 1, 1, 2)
    # The planted offsets are zero-mean, so the fit lands within millimetres of the true motion
    # and the errors are the planted ones to that precision.
    T = rep.alignment.T2_map_survey @ T_survey_map
    assert math.degrees(math.atan2(T[1, 0], T[0, 0])) == pytest.approx(0.0, abs=0.05)
    assert np.hypot(*T[:2, 2]) < 0.005
    keep, dx, dz = _expected_errors(survey)
    np.testing.assert_allclose([r.dx_m for r in rep.rows], dx, atol=0.006)
    np.testing.assert_allclose([r.dz_m for r in rep.rows], dz, atol=0.006)


def test_align_fails_cleanly_when_nothing_fits():
    survey = [SurveyTree(0.0, 0.0), SurveyTree(0.0, 10.0)]
    trees = [MapTree(0.0, 0.0, "1"), MapTree(0.0, 3.0, "2")]
    with pytest.raises(ValidationError, match="no rigid motion"):
        align_survey(survey, trees)
    with pytest.raises(ValidationError, match="needs >= 2"):
        align_survey(survey[:1], trees)


def test_bad_gate_and_empty_survey():
    with pytest.raises(ValidationError, match="positive"):
        evaluate_map([SurveyTree(0, 0)], [], gate_m=0)
    with pytest.raises(ValidationError, match="no trees"):
        evaluate_map([], [])


# -- files and CLI -------------------------------------------------------------------------------
def _write_trees(path, trees):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TREES_COLUMNS)
        for t in trees:
            w.writerow([t.tree_id, t.row or "", float(t.x_m), float(t.z_m), t.sigma_x_m, t.sigma_z_m, 0.12, 0.01,
                        t.observations, "000000", "000004", t.status])
    return path


def _write_survey(path, survey, *, columns=("tree_id", "row", "x_m", "z_m", "diameter_m")):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for s in survey:
            w.writerow([s.id, s.row, float(s.x_m), float(s.z_m), 0.12][:len(columns)])
    return path


def test_readers_round_trip(tmp_path):
    survey = _survey()
    trees = _planted_map(survey)
    got = read_trees_csv(_write_trees(tmp_path / "trees.csv", trees))
    assert [(t.tree_id, t.x_m, t.z_m, t.status) for t in got] == [(t.tree_id, t.x_m, t.z_m, t.status) for t in trees]
    sv = read_survey_csv(_write_survey(tmp_path / "s.csv", survey))
    assert [(s.id, s.x_m, s.row) for s in sv] == [(s.id, s.x_m, s.row) for s in survey]


def test_reader_errors_name_file_and_line(tmp_path):
    p = tmp_path / "trees.csv"
    p.write_text("tree_id,x_m,z_m,sigma_x_m\n1,0,1,0.1\n1,0,2,0.1\n")
    with pytest.raises(FileFormatError, match=r"trees.csv: line 3, column tree_id: duplicate id '1'"):
        read_trees_csv(p)
    p.write_text("tree_id,x_m,z_m,sigma_x_m\n1,0,1,-0.1\n")
    with pytest.raises(FileFormatError, match="cannot be negative"):
        read_trees_csv(p)
    s = tmp_path / "survey.csv"
    s.write_text("id,easting_m\n1,5\n")
    with pytest.raises(FileFormatError, match="missing column northing_m"):
        read_survey_csv(s)
    s.write_text("id,lat,lon\n1,5,6\n")
    with pytest.raises(FileFormatError, match=r"survey.csv: header: missing columns x_m, z_m"):
        read_survey_csv(s)
    s.write_text("id,x_m,z_m\n1,5,\n")
    with pytest.raises(FileFormatError, match="line 2, column z_m: missing value"):
        read_survey_csv(s)


@pytest.fixture
def files(tmp_path):
    survey = _survey()
    return (_write_trees(tmp_path / "trees.csv", _planted_map(survey)),
            _write_survey(tmp_path / "trees_truth.csv", survey), survey)


def test_cli_map_report_formats(tmp_path, cli, files):
    trees, truth, _ = files
    code, out, err = cli("report", "--map", trees, "--truth", truth)
    assert code == 0, err
    assert out.startswith("# Tree map errors") and "## Per tree" in out and "## False trees (2)" in out
    assert "Matched 21 of 24 surveyed trees" in out
    code, out, _ = cli("report", "--map", trees, "--truth", truth, "-o", tmp_path / "e.json")
    assert code == 0 and "21 of 24 surveyed trees matched, 3 missed, 1 duplicates, 2 false trees" in out
    d = json.loads((tmp_path / "e.json").read_text())
    assert d["summary"]["matched"] == 21 and d["alignment"] is None and "NaN" not in (tmp_path / "e.json").read_text()
    assert cli("report", "--map", trees, "--truth", truth, "-o", tmp_path / "e.csv")[0] == 0
    back = read_report_csv(tmp_path / "e.csv")
    assert len(back["rows"]) == 21 and len(back["false"]) == 2 and len(back["duplicates"]) == 1
    assert cli("report", "--map", trees, "--truth", truth, "-o", tmp_path / "e.tex")[0] == 0
    tex = (tmp_path / "e.tex").read_text()
    assert r"\toprule" in tex and r"tab:map-rows" in tex


def test_cli_map_align_and_easting_northing(tmp_path, cli, files):
    trees, _, survey = files
    far = _to_frame(survey, _motion(120.0, 600_000.0, 4_500_000.0))
    truth = _write_survey(tmp_path / "rtk.csv", far, columns=("id", "row", "easting_m", "northing_m"))
    code, out, _ = cli("report", "--map", trees, "--truth", truth)
    assert code == 0 and "Matched 0 of 24" in out
    code, out, err = cli("report", "--map", trees, "--truth", truth, "--align", "-o", tmp_path / "a.md")
    assert code == 0, err
    assert "21 of 24 surveyed trees matched" in out and "survey aligned: -120.0" in out


def test_cli_map_errors_exit_2(tmp_path, cli, files):
    trees, truth, _ = files
    for argv, msg in [
        (("--map", trees, "--truth", truth, "--plots", tmp_path / "p"), "--plots: is for trunk reports"),
        (("--map", trees, "--truth", truth, "--match", "id"), "--match: is for trunk reports"),
        (("--measured", trees, "--truth", truth, "--align"), "--align: is for a tree map (give --map)"),
        (("--map", tmp_path / "none.csv", "--truth", truth), "none.csv: tree map not found"),
        (("--map", trees, "--truth", truth, "--gate-m", "-1"), "gate_m: must be a positive distance"),
    ]:
        code, _, err = cli("report", *argv)
        assert code == 2 and msg in err and len(err.strip().splitlines()) == 1, (argv, err)
    code, _, err = cli("report", "--map", trees, "--measured", trees, "--truth", truth)
    assert code == 2 and "not allowed with" in err


def test_align_on_a_perfect_grid_is_flagged_ambiguous(tmp_path, cli):
    # One straight row of equally spaced trees maps onto itself shifted by a spacing or turned
    # by 180 deg: no shape can tell; the report must say so rather than pick one silently.
    survey = [SurveyTree(-1.8, 2.0 + 1.6 * k, id=f"s{k}") for k in range(30)]
    trees = [MapTree(s.x_m, s.z_m, f"m{k}", "left", 0.01, 0.01) for k, s in enumerate(survey[5:20])]
    far = _to_frame(survey, _motion(20.0, 100.0, 50.0))
    rep = evaluate_map(far, trees, align=True)
    assert rep.alignment.ambiguous and rep.summary["alignment_ambiguous"]
    code, out, err = cli("report", "--map", _write_trees(tmp_path / "t.csv", trees), "--truth",
                         _write_survey(tmp_path / "s.csv", far), "--align")
    assert code == 0 and "alignment is ambiguous" in err and "WARNING: the alignment is ambiguous" in out
    # A survey with planting jitter (5 cm) is not ambiguous.
    rng = np.random.default_rng(2)
    survey = [SurveyTree(-1.8 + rng.normal(0, 0.05), 2.0 + 1.6 * k + rng.normal(0, 0.05)) for k in range(30)]
    trees = [MapTree(s.x_m, s.z_m, f"m{k}", "left", 0.01, 0.01) for k, s in enumerate(survey[5:20])]
    rep = evaluate_map(_to_frame(survey, _motion(20.0, 100.0, 50.0)), trees, align=True)
    assert not rep.alignment.ambiguous and rep.summary["matched"] == 15 and rep.summary["rms_error_m"] < 1e-6


def test_survey_margin_leaves_out_trees_far_from_the_map():
    survey = _survey()
    trees = [MapTree(s.x_m, s.z_m, str(i), s.row, SIGMA_X, SIGMA_Z) for i, s in enumerate(survey) if s.z_m < 10]
    n_near = len(trees)
    s_all = evaluate_map(survey, trees).summary
    s_cut = evaluate_map(survey, trees, survey_margin_m=2.0).summary
    assert s_all["missed"] == 24 - n_near and s_all["outside"] == 0
    # Trees up to 2 m beyond the last mapped one stay in (a row spacing of 1.6 m: one per row).
    assert s_cut["matched"] == n_near and s_cut["outside"] + s_cut["missed"] == 24 - n_near
    assert s_cut["missed"] == 2 and s_cut["recall"] == pytest.approx(n_near / (n_near + 2))
    with pytest.raises(ValidationError, match="positive"):
        evaluate_map(survey, trees, survey_margin_m=0)


def test_align_a_drive_into_a_surveyed_block():
    # The survey is the whole block (10 rows x 60 trees, 5 cm planting jitter), the map two rows
    # of one drive with 1.5 cm errors; the alignment finds the drive in the block and the margin
    # leaves the rest of the block out of the recall.
    rng = np.random.default_rng(7)
    block = [SurveyTree(x0 + rng.normal(0, 0.05), 1.6 * k + rng.normal(0, 0.05), id=f"{r}-{k}")
             for r, x0 in enumerate(np.arange(10) * 3.6) for k in range(60)]
    inside = [i for i, s in enumerate(block) if 14 < s.x_m < 22 and 30 < s.z_m < 62]
    err = rng.normal(0, 0.015, (len(inside), 2))
    trees = [MapTree(block[i].x_m + e[0], block[i].z_m + e[1], str(i), sigma_x_m=0.015, sigma_z_m=0.015)
             for i, e in zip(inside, err)]
    T_survey_map = _motion(-63.0, 400_000.0, 5_000_000.0)
    rep = evaluate_map(_to_frame(block, T_survey_map), trees, align=True, survey_margin_m=1.0)
    s = rep.summary
    assert (s["matched"], s["missed"], s["false"], s["duplicates"]) == (len(inside), 0, 0, 0)
    assert s["outside"] == len(block) - len(inside) and not rep.alignment.ambiguous
    assert {r.survey_id for r in rep.rows} == {block[i].id for i in inside}
    assert rep.alignment.angle_deg == pytest.approx(63.0, abs=0.1)
    # The fit absorbs 3 of the 2N degrees of freedom of the random errors (N ~ 40 trees): the RMS
    # error is a little below theirs (about 2.1 cm), never far from it.
    rms_planted = math.sqrt(np.mean(np.sum(err ** 2, axis=1)))
    assert 0.8 * rms_planted <= s["rms_error_m"] <= 1.05 * rms_planted
