"""stereoloc.io.trunks as THE reader of locate's output: the strict reader, the report's and
navline's readers all parse through read_trunk_rows and agree on every value."""
from __future__ import annotations

import json
import math

import pytest

from stereoloc.errors import FileFormatError
from stereoloc.io.navfiles import read_trunk_points
from stereoloc.io.tables import read_measured
from stereoloc.io.trunks import TRUNK_FORMATS, read_trunk_rows, read_trunks, trunk_format, write_trunks
from stereoloc.localisation import FIELDS, TrunkFix

NAN = float("nan")


def fix(det_id, x_m, z_m, status="ok", axis=(NAN, NAN), image="a.png"):
    return TrunkFix(image=image, det_id=det_id, u_px=100.5 + det_id, v_px=400.0, score=0.9,
                    disparity_px=30.25, X_m=x_m, Y_m=1.0, Z_m=z_m, x_m=x_m, z_m=z_m,
                    distance_m=math.hypot(x_m, z_m), sigma_x_m=0.01, sigma_z_m=0.05, sigma_distance_m=0.05,
                    diameter_m=0.2, axis_x_m=axis[0], axis_z_m=axis[1], status=status,
                    flags="truncated" if status != "ok" else "")


FIXES = [fix(0, -1.5, 4.25, axis=(-1.6, 4.4)), fix(1, 1.25, 6.5), fix(2, NAN, NAN, status="no_depth"),
         fix(0, 0.5, 3.0, image="b.png")]


@pytest.mark.parametrize("fmt", TRUNK_FORMATS)
def test_three_consumers_agree_on_locate_output(tmp_path, fmt):
    p = write_trunks(tmp_path / f"t.{fmt}", FIXES)
    strict = read_trunks(p)
    measured = read_measured(p)
    table = read_trunk_points(p)
    assert [f.det_id for f in strict] == [0, 1, 2, 0]
    assert [m.status for m in measured] == [f.status for f in FIXES]
    for f, m in zip(strict, measured):
        assert (m.image, m.det_id, m.x_m == f.x_m or math.isnan(f.x_m)) == (f.image, str(f.det_id), True)
        assert m.sigma_z_m == f.sigma_z_m and m.line is not None
    # navline: ok rows only (the no_depth one is counted), axis where known, else the contact
    assert table.n_rows == 4 and table.skipped == {"no_depth": 1}
    assert table.images == ("a.png", "b.png") and list(table.det_id) == [0, 1, 0]
    assert table.xz_m.tolist() == [[-1.6, 4.4], [1.25, 6.5], [0.5, 3.0]]
    assert table.axis_known.tolist() == [True, False, False]


@pytest.mark.parametrize("token", ["", "nan", "NaN", "null", "NA", "n/a", "none", "-"])
def test_one_set_of_nan_tokens(tmp_path, token):
    p = write_trunks(tmp_path / "t.csv", FIXES[:1])
    lines = p.read_text().splitlines()
    cells = lines[1].split(",")
    cells[FIELDS.index("disparity_px")] = token
    cells[FIELDS.index("x_m")] = token
    p.write_text("\n".join([lines[0], ",".join(cells)]) + "\n")
    assert math.isnan(read_trunks(p)[0].disparity_px)
    assert math.isnan(read_measured(p)[0].x_m)
    assert read_trunk_points(p).xz_m.tolist() == [[-1.6, 4.4]]      # the axis is still known


def test_lenient_mode_is_the_only_tolerance(tmp_path):
    p = tmp_path / "xz.csv"
    p.write_text("x_m,z_m\n0.5,4\n")
    with pytest.raises(FileFormatError, match="missing columns image, det_id"):
        read_trunks(p)
    rows = read_trunk_rows(p, lenient=True, require=("x_m", "z_m"))
    assert len(rows) == 1 and rows.number(0, "x_m") == 0.5 and math.isnan(rows.number(0, "u_px"))
    assert read_measured(p)[0].z_m == 4.0
    assert read_trunk_points(p).xz_m.tolist() == [[0.5, 4.0]]
    j = tmp_path / "list.json"                     # a bare list: lenient only
    j.write_text(json.dumps([{"x_m": 0.5, "z_m": 4.0}]))
    with pytest.raises(FileFormatError, match="'trunks' list"):
        read_trunks(j)
    assert len(read_trunk_rows(j, lenient=True)) == 1
    e = tmp_path / "empty.csv"                     # empty: an empty table for navline only
    e.write_text("")
    assert len(read_trunk_rows(e, lenient=True)) == 0 and read_trunk_points(e).n_rows == 0
    with pytest.raises(FileFormatError, match="empty"):
        read_trunks(e)


def test_errors_name_line_or_record(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("# a comment\nx_m,z_m\n1,2\n1,abc\n")
    with pytest.raises(FileFormatError) as ei:
        read_measured(p)
    assert ei.value.field == "line 4: z_m" and "not a number: 'abc'" in ei.value.message
    j = tmp_path / "bad.json"
    j.write_text(json.dumps({"trunks": [{"x_m": 1, "z_m": 2}, {"x_m": "x", "z_m": 2}]}))
    with pytest.raises(FileFormatError) as ei:
        read_trunk_points(j)
    assert ei.value.field == "record 2: x_m"
    with pytest.raises(FileFormatError) as ei:
        read_trunk_rows(j, lenient=True, require=("x_m", "u_px"))
    assert ei.value.field == "record 1: u_px" and "missing field u_px" in ei.value.message
    k = tmp_path / "id.json"
    k.write_text(json.dumps({"trunks": [dict(zip(FIELDS, [None] * len(FIELDS)), det_id=1.5, status="ok")]}))
    with pytest.raises(FileFormatError, match="not an integer"):
        read_trunks(k)


def test_format_dispatch_in_one_place(tmp_path):
    p = write_trunks(tmp_path / "t.txt", FIXES, format="json")
    assert trunk_format(p) == "csv" and trunk_format(p, sniff=True) == "json"
    from_json, from_csv = read_trunks(p), read_trunks(write_trunks(tmp_path / "t.csv", FIXES))
    for a, b in zip(from_json, FIXES, strict=True):        # JSON keeps every float exactly
        for n in FIELDS:
            va, vb = getattr(a, n), getattr(b, n)
            assert va == vb or (isinstance(vb, float) and math.isnan(va) and math.isnan(vb)), n
    for a, b in zip(from_json, from_csv, strict=True):
        for n in FIELDS:
            va, vb = getattr(a, n), getattr(b, n)
            if isinstance(va, float):           # CSV rounds to 5 decimals (metres) / 6 (pixels)
                assert va == pytest.approx(vb, abs=5e-6, nan_ok=True), n
            else:
                assert va == vb, n
    assert [f.det_id for f in read_trunks(p, format="json")] == [0, 1, 2, 0]
    with pytest.raises(FileFormatError, match="unknown trunk table format 'xlsx'"):
        read_trunks(p, format="xlsx")
    with pytest.raises(FileFormatError, match="no such file"):
        read_trunk_rows(tmp_path / "none.csv")
    with pytest.raises(FileFormatError, match="measured file not found"):
        read_trunk_rows(tmp_path / "none.json", what="measured file")


def test_camera_X_m_never_stands_in_for_ground_x_m(tmp_path):
    """Names match ignoring case (IMAGE is image), except X_m/x_m and Z_m/z_m: the camera frame
    and the ground frame G differ only in the case of the letter."""
    p = tmp_path / "cam.csv"
    p.write_text("X_m,Z_m,IMAGE\n1,4,a\n")
    rows = read_trunk_rows(p, lenient=True)
    assert rows.text(0, "image") == "a" and rows.number(0, "X_m") == 1.0
    assert not rows.has("x_m") and not rows.has("z_m") and math.isnan(rows.number(0, "x_m"))
    with pytest.raises(FileFormatError, match="missing columns x_m, z_m"):
        read_measured(p)
    with pytest.raises(FileFormatError, match="no trunk positions"):
        read_trunk_points(p)
