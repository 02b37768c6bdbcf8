"""Parquet trunk tables (stereoloc.io.trunks_parquet through io.trunks): types, NaN, datasets of
part files, and every malformed file as a one-line FileFormatError naming it."""
from __future__ import annotations

import math

import pytest

from stereoloc.errors import FileFormatError
from stereoloc.io.trunks import read_trunks, write_trunks
from stereoloc.io.trunks_parquet import list_parts, part_failures, write_part
from stereoloc.localisation import FIELDS, TrunkFix

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

NAN = float("nan")


def fix(image="a.png", det_id=0, status="ok", x=1.25, flags=""):
    vals = {n: 0.5 for n in FIELDS}
    vals.update(image=image, det_id=det_id, status=status, flags=flags, x_m=x, X_m=-x)
    return TrunkFix(**vals)


def same(a, b):
    assert len(a) == len(b)
    for f, g in zip(a, b):
        for n in FIELDS:
            u, v = getattr(f, n), getattr(g, n)
            assert (isinstance(u, float) and math.isnan(u) and math.isnan(v)) or u == v, n


def test_round_trip_types_nan_and_order(tmp_path):
    fixes = [fix(), fix("b.png", 3, "no_depth", NAN, "weak;truncated")]
    p = write_trunks(tmp_path / "t.parquet", fixes)
    t = pq.read_table(p)
    assert t.column_names == list(FIELDS)
    assert str(t.schema.field("det_id").type) == "int64"
    assert str(t.schema.field("x_m").type) == "double" and str(t.schema.field("image").type) == "string"
    assert t.column("x_m").null_count == 0                  # NaN, not null
    same(read_trunks(p), fixes)
    p2 = write_trunks(tmp_path / "t.bin", fixes, format="parquet")   # format over the suffix
    assert pq.read_table(p2).num_rows == 2


def test_dataset_parts_in_chunk_order_with_failures(tmp_path):
    write_part(tmp_path, 1, "bb", [fix("c.png")], failures=[("d.png", "not a readable image")])
    write_part(tmp_path, 0, "aa", [fix("a.png"), fix("b.png", 1)])
    (tmp_path / ".part-000002-cc.x.parquet").write_bytes(b"half written")    # a killed write
    assert list(list_parts(tmp_path)) == ["part-000000-aa.parquet", "part-000001-bb.parquet"]
    assert [f.image for f in read_trunks(tmp_path)] == ["a.png", "b.png", "c.png"]
    assert part_failures(tmp_path / "part-000001-bb.parquet") == [("d.png", "not a readable image")]
    assert part_failures(tmp_path / "part-000000-aa.parquet") == []


def _table(**changes):
    cols = {n: [fix().__getattribute__(n)] for n in FIELDS}
    cols.update(changes)
    return pa.table(cols)


@pytest.mark.parametrize("make, words", [
    (lambda p: p.write_bytes(b"PAR1 not really"), "not a readable Parquet file"),
    (lambda p: pq.write_table(_table().drop(["status"]), p), "missing column status"),
    (lambda p: pq.write_table(_table(status=["great"]), p), "unknown status 'great'"),
    (lambda p: pq.write_table(_table(det_id=pa.array([None], pa.int64())), p), "det_id is empty"),
])
def test_malformed_files(tmp_path, make, words):
    p = tmp_path / "bad.parquet"
    make(p)
    with pytest.raises(FileFormatError) as e:
        read_trunks(p)
    assert words in str(e.value) and "bad.parquet" in str(e.value)


def test_missing_file_empty_folder_and_damaged_metadata(tmp_path):
    with pytest.raises(FileFormatError, match="no such file"):
        read_trunks(tmp_path / "none.parquet")
    with pytest.raises(FileFormatError, match="no part-"):
        from stereoloc.io.trunks_parquet import read_parquet_columns

        read_parquet_columns(tmp_path)
    t = _table().replace_schema_metadata({b"stereoloc.part": b"{not json"})
    pq.write_table(t, tmp_path / "part-000000-aa.parquet")
    with pytest.raises(FileFormatError, match="damaged part metadata"):
        part_failures(tmp_path / "part-000000-aa.parquet")
    (tmp_path / "x.parquet").write_bytes(b"junk")
    with pytest.raises(FileFormatError, match="not a readable Parquet file"):
        part_failures(tmp_path / "x.parquet")


def test_unknown_format_is_refused(tmp_path):
    with pytest.raises(FileFormatError, match="csv, json or parquet"):
        write_trunks(tmp_path / "t.csv", [fix()], format="xlsx")
