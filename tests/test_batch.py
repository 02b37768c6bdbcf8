"""Batches of pairs: local workers, a real dask.distributed cluster on 127.0.0.1, Parquet output,
part-file datasets and --resume, a worker killed mid-run, and bad pairs inside a batch.

Every run is compared with a serial (``--workers 1``) run of the same pairs. The pairs are three
640x360 renders written as JPEG several times under different names (the content does not
matter here, only that every pair gives the same rows however it is scheduled)."""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import simcache
from stereoloc.io.boxes import write_voc
from stereoloc.io.images import write_image
from stereoloc.io.rig import save_rig
from stereoloc.localisation import FIELDS

SIZE = (640, 360)
N_SCENES, COPIES = 3, 8          # 24 pairs
FLOAT_TOL = 1e-9                 # cluster vs serial: the same code on the same bytes
ROOT = Path(__file__).resolve().parents[1]


def _write_pairs(d: Path, n_scenes: int, copies: int) -> list[str]:
    d.mkdir(parents=True, exist_ok=True)
    (d / "img").mkdir(exist_ok=True)
    (d / "boxes").mkdir(exist_ok=True)
    names = []
    for s in range(n_scenes):
        pr = simcache.orchard_pair("example", s, SIZE)
        if s == 0:
            save_rig(pr.rig, d / "rig.yaml")
        for c in range(copies):
            k = s * copies + c
            stem = f"left{k:03d}"
            write_image(d / "img" / f"{stem}.jpg", pr.left)
            write_image(d / "img" / f"right{k:03d}.jpg", pr.right)
            write_voc(d / "boxes" / f"{stem}.xml", pr.labelled_boxes(),
                      image_path=d / "img" / f"{stem}.jpg", image_size=SIZE)
            names.append(f"{stem}.jpg")
    return names


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    names = _write_pairs(d, N_SCENES, COPIES)
    return d, names


def _base(d, *extra):
    return ["locate", "--rig", d / "rig.yaml", "--pairs", d / "img", "--boxes", d / "boxes",
            "--no-progress", *extra]


@pytest.fixture(scope="module")
def serial(pairs, tmp_path_factory):
    """The reference: one worker, one file."""
    from stereoloc.cli.main import main

    d, _ = pairs
    out = tmp_path_factory.mktemp("serial") / "trunks.parquet"
    assert main([str(a) for a in _base(d, "--workers", "1", "-o", out)]) == 0
    return out


def _frame(path):
    import pandas as pd

    return pd.read_parquet(path) if Path(path).is_file() else \
        pd.concat([pd.read_parquet(p) for p in sorted(Path(path).glob("part-*.parquet"))],
                  ignore_index=True)


def assert_same_rows(a, b, tol=0.0):
    """Two trunk tables (Parquet files or datasets) equal column by column."""
    fa, fb = _frame(a), _frame(b)
    assert list(fa.columns) == list(FIELDS) == list(fb.columns)
    assert len(fa) == len(fb)
    for c in FIELDS:
        x, y = fa[c].to_numpy(), fb[c].to_numpy()
        if fa[c].dtype.kind == "f":
            assert np.array_equal(np.isnan(x), np.isnan(y)), c
            m = ~np.isnan(x)
            assert np.all(np.abs(x[m] - y[m]) <= tol), c
        else:
            assert list(x) == list(y), c


# -- the engine ----------------------------------------------------------------------------------
def test_chunks_are_deterministic_and_independent_of_workers():
    from stereoloc.batch import make_chunks

    names = [f"p{i}" for i in range(10)]
    a = make_chunks(names, names, 4)
    b = make_chunks(names, names, 4)
    assert [len(c) for c in a] == [4, 4, 2] and [c.index for c in a] == [0, 1, 2]
    assert [c.key for c in a] == [c.key for c in b]
    assert len({c.key for c in a}) == 3
    other = make_chunks(names[:-1] + ["q9"], names[:-1] + ["q9"], 4)
    assert [c.key for c in other][:2] == [c.key for c in a][:2] and other[2].key != a[2].key
    assert all(x.key != y.key for x, y in zip(make_chunks(names, names, 4, salt="method=naive"), a))


@pytest.mark.parametrize("kw, field", [(dict(chunk_size=0), "chunk_size"),
                                       (dict(names=["a"]), "names")])
def test_make_chunks_rejects(kw, field):
    from stereoloc.batch import make_chunks
    from stereoloc.errors import ValidationError

    args = dict(items=["a", "b"], names=["a", "b"], chunk_size=1) | kw
    with pytest.raises(ValidationError) as e:
        make_chunks(**args)
    assert e.value.field == field


def test_a_dead_local_worker_costs_only_a_new_pool(tmp_path):
    """A worker process killed mid-chunk breaks the process pool; the chunks not yet done are
    computed by a new pool, each result delivered once, equal to a one-process run."""
    from batchjobs import DieOn, Square

    from stereoloc.batch import make_chunks, run_chunks

    chunks = make_chunks(list(range(24)), [f"p{i}" for i in range(24)], 3)
    want = {c.index: r for c, r in run_chunks(Square(), chunks, workers=1)}
    got = [(c.index, r) for c, r in run_chunks(DieOn(2, str(tmp_path / "died")), chunks, workers=2)]
    assert (tmp_path / "died").exists(), "the worker was not killed"
    assert sorted(i for i, _ in got) == sorted(want)
    assert dict(got) == want


def test_workers_that_keep_dying_end_in_one_line_error():
    from batchjobs import DieOn

    from stereoloc.batch import make_chunks, run_chunks
    from stereoloc.errors import WorkerError

    chunks = make_chunks(list(range(8)), [f"p{i}" for i in range(8)], 2)
    with pytest.raises(WorkerError) as e:
        list(run_chunks(DieOn(1), chunks, workers=2, retries=1))
    msg = str(e.value)
    assert "died 2 times" in msg and "\n" not in msg and "--workers" in msg


_ALLOC_PROBE = """
import resource, sys
import numpy as np
from stereoloc.batch import keep_freed_memory
changed = keep_freed_memory() if sys.argv[1] == "keep" else None
for _ in range(3):                                 # glibc settles its thresholds on the first frees
    np.ones((720, 1280), np.uint8).sum()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):                                # a 1280x720 grey image, 50 times
    np.ones((720, 1280), np.uint8).sum()
print(changed, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _alloc_faults(mode, env):
    r = subprocess.run([sys.executable, "-c", _ALLOC_PROBE, mode], env=env, capture_output=True, text=True,
                       check=True)
    changed, faults = r.stdout.split()
    return changed, int(faults)


def test_keep_freed_memory_undoes_a_dask_nannys_malloc_threshold():
    """A Dask nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which fixes glibc's mmap
    threshold at 128 KiB: every 1280x720 image is then a fresh mmap whose 225 pages fault in again.
    keep_freed_memory() restores the reuse; without the variable it changes nothing."""
    if not sys.platform.startswith("linux"):
        pytest.skip("glibc's mallopt: Linux only")
    base = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    nanny = dict(base, MALLOC_TRIM_THRESHOLD_="65536")
    changed, faults_fixed = _alloc_faults("plain", nanny)
    assert faults_fixed >= 50 * 200                 # the cost: every image faults in again
    changed, faults_kept = _alloc_faults("keep", nanny)
    assert changed == "True"
    assert faults_kept < faults_fixed / 20
    changed, faults_default = _alloc_faults("keep", base)
    assert changed == "False"                          # glibc's dynamic thresholds left alone
    assert faults_default < faults_fixed / 20


def test_keep_freed_memory_without_mallopt_changes_nothing(monkeypatch):
    """Off glibc (no libc to load, or no mallopt in it) the call is a no-op, once per process."""
    import ctypes

    from stereoloc import batch

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    monkeypatch.setattr(batch, "_ALLOCATOR_SET", False)

    def no_libc(*a, **k):
        raise OSError("no libc here")

    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    assert batch.keep_freed_memory() is False
    assert batch._ALLOCATOR_SET                           # not tried again on every chunk
    assert batch.keep_freed_memory() is False


def test_run_chunks_rejects_bad_workers():
    from stereoloc.batch import make_chunks, run_chunks
    from stereoloc.errors import ValidationError

    with pytest.raises(ValidationError):
        list(run_chunks(len, make_chunks([1], ["a"], 1), workers=0))
    with pytest.raises(ValidationError):
        list(run_chunks(len, make_chunks([1], ["a"], 1), scheduler=" "))
    with pytest.raises(ValidationError, match="unknown address scheme 'bogus'"):
        list(run_chunks(len, make_chunks([1], ["a"], 1), scheduler="bogus://host:8786"))


def test_unreachable_scheduler_is_one_line(cli, pairs, tmp_path):
    """Nothing listens on the port: one line naming the address and what to start, exit 2."""
    import socket

    import dask

    with socket.socket() as s:                     # a free loopback port, closed again
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    d, _ = pairs
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code, out, err = cli(*_base(d, "--scheduler", f"tcp://127.0.0.1:{port}", "-o", tmp_path / "t.csv"))
    assert code == 2 and f"tcp://127.0.0.1:{port}" in err and "dask scheduler" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- local workers ---------------------------------------------------------------------------------
def test_two_workers_equal_one_and_csv_contract(cli, pairs, serial, tmp_path):
    d, names = pairs
    out = tmp_path / "t.parquet"
    code, so, se = cli(*_base(d, "--workers", "2", "--chunk-size", "5", "-o", out))
    assert code == 0, se
    assert f"from {len(names)} of {len(names)} pairs" in so
    assert_same_rows(serial, out)                        # bit for bit, in the same order
    assert list(_frame(out)["image"].unique()) == names  # deterministic (natural) order
    code, _, se = cli(*_base(d, "--workers", "2", "-o", tmp_path / "t.csv"))
    assert code == 0, se
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header == list(_frame(out).columns)           # the Parquet columns are the CSV's


def test_grey_decoding_matches_grey_in_memory(pairs, serial):
    """With boxes, the batch decodes grey; the rows are those of locate_pair on grey images."""
    import cv2

    from stereoloc.io.boxes import read_boxes
    from stereoloc.io.rig import load_rig
    from stereoloc.localisation import locate_pair

    d, names = pairs
    rig = load_rig(d / "rig.yaml")
    left = cv2.imread(str(d / "img" / names[0]), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(d / "img" / names[0].replace("left", "right")), cv2.IMREAD_GRAYSCALE)
    boxes = list(read_boxes(d / "boxes" / names[0].replace(".jpg", ".xml")))
    fixes = locate_pair(rig, left, right, boxes, image_name=names[0], mount=rig.mount)
    df = _frame(serial)
    got = df[df["image"] == names[0]]
    assert len(got) == len(fixes)
    for c in ("distance_m", "x_m", "z_m", "disparity_px"):
        want = np.array([getattr(f, c) for f in fixes])
        assert np.array_equal(np.isnan(want), np.isnan(got[c].to_numpy()))
        m = ~np.isnan(want)
        assert np.all(want[m] == got[c].to_numpy()[m]), c


def test_batch_rows_equal_the_plain_read_decode_locate_path(pairs, serial, tmp_path):
    """Every row of every pair, every column, exactly: the batch's reading (one open per image, the
    box folder looked up once per process) gives the rows of the plain path (``np.fromfile`` +
    ``cv2.imdecode`` grey, ``read_boxes``, ``locate_pair``) written by the same writer."""
    import cv2

    from stereoloc.io.boxes import read_boxes
    from stereoloc.io.rig import load_rig
    from stereoloc.io.trunks import write_trunks
    from stereoloc.localisation import locate_pair

    d, names = pairs
    rig = load_rig(d / "rig.yaml")
    want = []
    for n in names:
        grey = [cv2.imdecode(np.fromfile(str(d / "img" / m), np.uint8), cv2.IMREAD_GRAYSCALE)
                for m in (n, n.replace("left", "right"))]
        boxes = list(read_boxes(d / "boxes" / n.replace(".jpg", ".xml")))
        want += locate_pair(rig, grey[0], grey[1], boxes, image_name=n, mount=rig.mount)
    ref = write_trunks(tmp_path / "ref.parquet", want)
    assert len(want) == len(_frame(serial)) > 0
    assert_same_rows(serial, ref)                        # tol 0: bit for bit


def test_read_image_faults_name_the_file(tmp_path):
    from stereoloc.errors import FileFormatError
    from stereoloc.io.images import read_image

    with pytest.raises(FileFormatError, match="no such file") as e:
        read_image(tmp_path / "missing.jpg")
    assert "missing.jpg" in str(e.value)
    with pytest.raises(FileFormatError, match="no such file"):
        read_image(tmp_path)                             # a folder
    (tmp_path / "empty.jpg").write_bytes(b"")
    with pytest.raises(FileFormatError, match="not a readable image"):
        read_image(tmp_path / "empty.jpg")
    if os.geteuid() != 0:                                # root reads a file of mode 000
        (tmp_path / "locked.jpg").write_bytes(b"x")
        (tmp_path / "locked.jpg").chmod(0)
        with pytest.raises(FileFormatError, match="could not read it"):
            read_image(tmp_path / "locked.jpg")


def test_bad_pair_is_reported_by_name_and_the_rest_processed(cli, pairs, tmp_path):
    d, names = pairs
    bad = tmp_path / "bad"
    shutil.copytree(d / "img", bad / "img")
    (bad / "img" / names[3]).write_bytes(b"this is not a jpeg")
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--pairs", bad / "img", "--boxes",
                       d / "boxes", "--no-progress", "--workers", "2", "--chunk-size", "4",
                       "-o", tmp_path / "t.parquet")
    assert code == 1
    assert f"pair failed: {names[3]}:" in se and "not a readable image" in se
    assert f"from {len(names) - 1} of {len(names)} pairs" in so
    images = set(_frame(tmp_path / "t.parquet")["image"])
    assert images == set(names) - {names[3]}


def test_file_level_faults_exit_2(cli, pairs, tmp_path):
    d, _ = pairs
    out = tmp_path / "ds"
    code, _, se = cli(*_base(d, "-o", tmp_path / "t.csv", "--resume"))
    assert code == 2 and "--resume" in se
    code, _, se = cli(*_base(d, "-o", f"{tmp_path}/", "--format", "csv"))
    assert code == 2 and "--format parquet" in se
    code, _, se = cli(*_base(d, "-o", f"{out}/", "--format", "parquet", "--workers", "1",
                             "--chunk-size", "12"))
    assert code == 0, se
    assert len(list(out.glob("part-*.parquet"))) == 2
    code, _, se = cli(*_base(d, "-o", f"{out}/", "--format", "parquet", "--workers", "1"))
    assert code == 2 and "already holds 2 part files" in se       # no silent mixing of runs
    code, _, se = cli(*_base(d, "-o", f"{out}/", "--format", "parquet", "--workers", "1",
                             "--chunk-size", "5", "--resume"))
    assert code == 2 and "not a part of this run" in se
    code, _, se = cli(*_base(d, "-o", f"{out}/", "--format", "parquet", "--workers", "1",
                             "--chunk-size", "12", "--method", "band", "--resume"))
    assert code == 2 and "not a part of this run" in se            # other options: other keys
    code, _, se = cli(*_base(d, "-o", tmp_path / "x.parquet", "--workers", "0"))
    assert code == 2 and "--workers" in se
    code, _, se = cli(*_base(d, "-o", tmp_path / "x.parquet", "--chunk-size", "0"))
    assert code == 2 and "--chunk-size" in se


# -- Parquet read back -------------------------------------------------------------------------------
def test_parquet_reads_back_in_pandas_duckdb_and_read_trunks(serial, tmp_path):
    duckdb = pytest.importorskip("duckdb")
    from stereoloc.io.trunks import read_trunks, write_trunks

    fixes = read_trunks(serial)
    df = _frame(serial)
    assert str(df["det_id"].dtype) == "int64"
    assert all(df[c].dtype == np.float64 for c in FIELDS if c not in ("image", "det_id", "status", "flags"))
    assert df["distance_m"].isna().any() or (df["status"] == "ok").all()   # NaN, not null/0
    con = duckdb.connect()
    rel = con.execute(f"SELECT * FROM read_parquet('{serial}')")
    cols = [c[0] for c in rel.description]
    rows = rel.fetchall()
    # SQL names are case-insensitive: DuckDB keeps X_m, Z_m (camera frame) and reads the ground
    # frame's x_m, z_m as x_m_1, z_m_1 (docs/scale-out.md says so)
    sql_names = [{"x_m": "x_m_1", "z_m": "z_m_1"}.get(n, n) for n in FIELDS]
    assert cols == sql_names and len(rows) == len(fixes) == len(df)
    for f, r in zip(fixes, rows):
        for n, v in zip(FIELDS, r):
            a = getattr(f, n)
            if isinstance(a, float) and math.isnan(a):
                assert v is None or math.isnan(v)
            else:
                assert a == v, n
    # read_trunks -> write_trunks -> read_trunks is the identity
    write_trunks(tmp_path / "again.parquet", fixes)
    assert_same_rows(serial, tmp_path / "again.parquet")


def test_report_and_navline_read_parquet_like_csv(cli, pairs, tmp_path):
    from stereoloc.io.simfiles import write_truth_csv

    d, names = pairs
    pr = simcache.orchard_pair("example", 0, SIZE)
    write_truth_csv(tmp_path / "truth.csv", pr.truth)
    one = ["locate", "--rig", d / "rig.yaml", "--left", d / "img" / names[0], "--right",
           d / "img" / names[0].replace("left", "right"), "--boxes",
           d / "boxes" / names[0].replace(".jpg", ".xml"), "--no-progress"]
    for suffix in ("csv", "parquet"):
        code, _, se = cli(*one, "-o", tmp_path / f"t.{suffix}")
        assert code == 0, se
    reports, navs = [], []
    for suffix in ("csv", "parquet"):
        code, so, se = cli("report", "--measured", tmp_path / f"t.{suffix}", "--truth",
                           tmp_path / "truth.csv", "--format", "json")
        assert code == 0, se
        reports.append(json.loads(so))
        code, so, se = cli("navline", "--trunks", tmp_path / f"t.{suffix}", "-o", tmp_path / f"nav_{suffix}.json")
        assert code == 0, se
        navs.append(json.loads((tmp_path / f"nav_{suffix}.json").read_text().replace(f"t.{suffix}", "t.X")))
    # the CSV holds 5 decimals of a metre, Parquet full float64: equal to the CSV's rounding
    # (5e-6 m, i.e. < 2e-4 percent points of a distance error at 3 m)
    assert reports[0]["summary"]["matched"] > 0
    assert_close_tree(reports[0], reports[1], abs_tol=5e-4)
    assert_close_tree(navs[0], navs[1], abs_tol=5e-4)


def assert_close_tree(a, b, *, abs_tol, where="$"):
    """``a`` and ``b`` (parsed JSON) equal, numbers within ``abs_tol`` (relative for large ones)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_close_tree(a[k], b[k], abs_tol=abs_tol, where=f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_close_tree(x, y, abs_tol=abs_tol, where=f"{where}[{i}]")
    elif isinstance(a, (int, float)) and not isinstance(a, bool) and a is not None:
        assert b == pytest.approx(a, abs=abs_tol, rel=1e-4), where
    else:
        assert a == b, where


# -- resume after a kill ---------------------------------------------------------------------------------
def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cmd(d, *extra):
    return [sys.executable, "-m", "stereoloc", *(str(a) for a in _base(d, *extra))]


def test_resume_after_sigkill_gives_the_uninterrupted_rows(pairs, serial, tmp_path):
    d, names = pairs
    out = tmp_path / "ds"
    args = ("-o", f"{out}/", "--format", "parquet", "--workers", "1", "--chunk-size", "2")
    proc = subprocess.Popen(_cmd(d, *args), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while len(list(out.glob("part-*.parquet"))) < 3 and proc.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    n_before = len(list(out.glob("part-*.parquet")))
    assert 3 <= n_before < len(names) // 2, "the run was not killed mid-way"
    # what a kill during a part's write leaves: a hidden temporary file (planted, as the kill
    # above may or may not have caught one), and one named as before 0.2.0 (".parquet" suffix)
    (out / ".part-000009-0a1b.k2j3.tmp").write_bytes(b"PAR1 half a part")
    (out / ".part-000010-0c1d.x7y8.parquet").write_bytes(b"PAR1 half a part")
    r = subprocess.run(_cmd(d, *args, "--resume"), env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{n_before} part files kept from before" in r.stdout
    assert_same_rows(serial, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in out.glob("part-*.parquet"))


def test_a_parts_temporary_file_is_no_parquet_to_a_glob(tmp_path, monkeypatch):
    """A part being written is a hidden ``.tmp`` file: a reader's ``*.parquet`` glob (DuckDB's
    matches hidden files) never sees a half-written part of a run killed mid-write."""
    import pyarrow.parquet as pq

    from stereoloc.io.trunks_parquet import write_part

    seen = []
    real = pq.write_table

    def spy(table, where, *a, **k):
        seen.append(Path(where).name)
        return real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", spy)
    write_part(tmp_path, 3, "ab12", [])
    assert len(seen) == 1 and seen[0].startswith(".part-000003-ab12.") and seen[0].endswith(".tmp")
    assert [p.name for p in tmp_path.iterdir()] == ["part-000003-ab12.parquet"]


# -- a real dask.distributed cluster on 127.0.0.1 -----------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    import warnings

    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():
        # the scheduler's HTTP (health) endpoint binds 127.0.0.1:8787 or, when another cluster on
        # this machine has it, a free port with a "Port 8787 is already in use" warning
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None,
                                      worker_dashboard_address=None)
    client = distributed.Client(lc)
    try:
        yield lc, client
    finally:
        client.close()
        lc.close()


def test_cluster_equals_serial(cli, pairs, serial, cluster, tmp_path):
    lc, client = cluster
    assert lc.scheduler_address.startswith("tcp://127.0.0.1:")
    code, so, se = cli(*_base(pairs[0], "--scheduler", lc.scheduler_address, "--chunk-size", "4",
                              "-o", tmp_path / "c.parquet"))
    assert code == 0, se
    assert_same_rows(serial, tmp_path / "c.parquet", FLOAT_TOL)


def test_cluster_reports_a_bad_pair(cli, pairs, cluster, tmp_path):
    lc, _ = cluster
    d, names = pairs
    bad = tmp_path / "img"
    shutil.copytree(d / "img", bad)
    (bad / names[5].replace("left", "right")).write_bytes(b"\xff\xd8 broken")
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--pairs", bad, "--boxes", d / "boxes",
                       "--no-progress", "--scheduler", lc.scheduler_address, "-o", tmp_path / "c.parquet")
    assert code == 1
    assert f"pair failed: {names[5]}:" in se and names[5].replace("left", "right") in se
    assert set(_frame(tmp_path / "c.parquet")["image"]) == set(names) - {names[5]}


def test_worker_killed_mid_run_loses_no_pair(pairs, serial, cluster, tmp_path):
    lc, client = cluster
    d, names = pairs
    out = tmp_path / "ds"
    pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    proc = subprocess.Popen(_cmd(d, "-o", f"{out}/", "--format", "parquet", "--chunk-size", "1",
                                 "--scheduler", lc.scheduler_address),
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not list(out.glob("part-*.parquet")) and proc.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.005)
    os.kill(pids[0], signal.SIGKILL)                     # the worker process, not its nanny
    n_at_kill = len(list(out.glob("part-*.parquet")))
    so, se = proc.communicate(timeout=120)
    assert proc.returncode == 0, se
    assert 1 <= n_at_kill < len(names), "the worker was not killed mid-run"
    assert_same_rows(serial, out, FLOAT_TOL)             # every pair, each once
    client.wait_for_workers(2, timeout=60)               # the nanny restarts it for later tests
