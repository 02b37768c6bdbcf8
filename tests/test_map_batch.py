"""``stereoloc map`` on the batch engine: --workers / --scheduler equal to one worker, --sequences
(many drives, a failed one reported by name), and a ROS 2 bag giving the folder's map."""
import os
import shutil

import pytest

from stereoloc.io import mapfiles as mf

N_PAIRS = 10            # 2 chunks of the batch engine (8 + 2)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from stereoloc.cli.main import main

    out = tmp_path_factory.mktemp("mapbatch") / "d"
    assert main(["sim", "sequence", "--size", "640x360", "--frames", str(N_PAIRS), "--step-m", "0.30:0.35",
                 "--seed", "23", "-o", str(out)]) == 0
    return out


def _map(cli, drive, out, *extra, source=None):
    src = source if source is not None else ["--pairs", drive / "pairs", "--boxes", drive / "boxes"]
    return cli("map", "--rig", drive / "rig.yaml", *src, "-o", out, "--no-progress", *extra)


@pytest.fixture(scope="module")
def one_worker(drive, tmp_path_factory):
    from stereoloc.cli.main import main

    out = tmp_path_factory.mktemp("one") / "m"
    assert main(["map", "--rig", str(drive / "rig.yaml"), "--pairs", str(drive / "pairs"), "--boxes",
                 str(drive / "boxes"), "-o", str(out), "--no-progress", "--workers", "1"]) == 0
    return out


MAP_FILES = ("trees.csv", "trajectory.csv", "observations.csv", "rows.json", "trees.geojson")


def _same_files(a, b, names=MAP_FILES):
    for n in names:
        assert (a / n).read_text() == (b / n).read_text(), n


@pytest.mark.slow
def test_one_worker_map_is_a_real_map(one_worker):
    trees = mf.read_trees(one_worker / "trees.csv")
    traj = mf.read_trajectory(one_worker / "trajectory.csv")
    assert len(traj) == N_PAIRS and all(p.status != "failed" for p in traj)
    assert sum(t.status == "ok" for t in trees) >= 6


def test_two_workers_equal_one(cli, drive, one_worker, tmp_path):
    code, out, err = _map(cli, drive, tmp_path / "m", "--workers", "2")
    assert code == 0, err
    _same_files(one_worker, tmp_path / "m")


def test_bad_pair_in_a_chunk_is_reported_and_the_rest_mapped(cli, drive, tmp_path):
    broken = tmp_path / "pairs"
    shutil.copytree(drive / "pairs", broken)
    (broken / "000009_left.png").write_bytes(b"not a png")
    code, out, err = _map(cli, drive, tmp_path / "m", "--workers", "2",
                          source=["--pairs", broken, "--boxes", drive / "boxes"])
    assert code == 1 and "000009_left.png" in err and "Traceback" not in err
    traj = mf.read_trajectory(tmp_path / "m" / "trajectory.csv")
    assert [p.status == "failed" for p in traj] == [False] * (N_PAIRS - 1) + [True]


def test_bad_workers_is_a_usage_fault(cli, drive, tmp_path):
    code, out, err = _map(cli, drive, tmp_path / "m", "--workers", "0")
    assert code == 2 and "--workers" in err


@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "compressed"])
def test_ros2_bag_gives_the_folders_map(cli, drive, one_worker, tmp_path, compressed):
    pytest.importorskip("rosbags")
    from bagsynth import bag_from_pairs

    from stereoloc.io.pairs import find_pairs

    bag = bag_from_pairs(find_pairs(drive / "pairs").pairs, tmp_path / "bag", compressed=compressed)
    code, out, err = _map(cli, drive, tmp_path / "m", source=[
        "--bag", bag, "--left-topic", "/stereo/left/image_raw", "--right-topic", "/stereo/right/image_raw",
        "--boxes", drive / "boxes"])
    assert code == 0, err
    _same_files(one_worker, tmp_path / "m", ("trees.csv", "trajectory.csv", "observations.csv"))


def _sequences(drive, root):
    for name in ("row_10", "row_2"):
        (root / name).mkdir(parents=True)
        for sub in ("pairs", "boxes"):
            os.symlink(drive / sub, root / name / sub)
    (root / "row_5").mkdir()                 # no pairs/: that drive fails, by name
    return root


@pytest.mark.slow
def test_sequences_map_every_drive_and_report_the_failed_one(cli, drive, one_worker, tmp_path):
    root = _sequences(drive, tmp_path / "drives")
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--sequences", root, "-o", tmp_path / "maps",
                         "--workers", "2", "--no-progress")
    assert code == 1
    assert "drive failed: row_5" in err and "Traceback" not in err
    assert out.index("row_2:") < out.index("row_10:")         # natural order
    assert "mapped 2 of 3 drives" in out
    for name in ("row_2", "row_10"):
        _same_files(one_worker, tmp_path / "maps" / name)
    assert not (tmp_path / "maps" / "row_5" / "trees.csv").exists()


def test_sequences_usage_faults(cli, drive, tmp_path):
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--sequences", tmp_path / "nowhere", "-o",
                         tmp_path / "maps", "--no-progress")
    assert code == 2 and "nowhere" in err
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--sequences", tmp_path, "--pairs", drive / "pairs",
                         "-o", tmp_path / "maps", "--no-progress")
    assert code == 2 and "--sequences" in err


# -- a real dask.distributed cluster on 127.0.0.1 ---------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    import warnings

    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                      dashboard_address=None, worker_dashboard_address=None)
    try:
        yield lc
    finally:
        lc.close()


@pytest.mark.slow
def test_cluster_map_and_sequences_equal_one_worker(cli, drive, one_worker, cluster, tmp_path):
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    code, out, err = _map(cli, drive, tmp_path / "m", "--scheduler", cluster.scheduler_address)
    assert code == 0, err
    _same_files(one_worker, tmp_path / "m")
    root = _sequences(drive, tmp_path / "drives")
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--sequences", root, "-o", tmp_path / "maps",
                         "--scheduler", cluster.scheduler_address, "--no-progress")
    assert code == 1 and "drive failed: row_5" in err
    _same_files(one_worker, tmp_path / "maps" / "row_10")
