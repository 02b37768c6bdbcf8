"""Simulator sequences, output files and the ``stereoloc sim`` CLI."""
from __future__ import annotations

import csv

import numpy as np
import pytest

import simcache
from stereoloc.errors import ValidationError
from stereoloc.sim import TRUTH_COLUMNS, CameraPose, sequence_poses


def test_sequence_moves_along_the_alley():
    seq = simcache.sequence(sway=False)
    assert len(seq) == len(seq.poses) == 3
    z = [p.pose.forward_m for p in seq.poses]
    assert np.allclose(np.diff(z), 1.5 / 5.0)
    assert [p.time_s for p in seq.poses] == pytest.approx([0.0, 0.2, 0.4])
    # the same trunk gets 0.3 m closer per frame (no sway: heading along the rows)
    a = {t.id: t for t in seq[0].truth}
    b = {t.id: t for t in seq[1].truth}
    for i in a:
        assert b[i].axis_z_m == pytest.approx(a[i].axis_z_m - 0.3, abs=1e-9)
    assert seq[0].left.tobytes() != seq[1].left.tobytes()


def test_sequence_sway_is_seeded():
    p1 = sequence_poses(CameraPose(), speed_mps=1.0, fps=10, n_frames=20, seed=1)
    p2 = sequence_poses(CameraPose(), speed_mps=1.0, fps=10, n_frames=20, seed=1)
    p3 = sequence_poses(CameraPose(), speed_mps=1.0, fps=10, n_frames=20, seed=2)
    assert p1 == p2 and p1 != p3
    yaw = np.array([p.pose.yaw_deg for p in p1])
    assert 0 < np.abs(yaw).max() < 2.0
    with pytest.raises(ValidationError) as e:
        sequence_poses(CameraPose(), speed_mps=1.0, fps=0, n_frames=2)
    assert e.value.field == "fps"
    with pytest.raises(ValidationError) as e:
        sequence_poses(CameraPose(), speed_mps=1.0, fps=5, n_frames=0)
    assert e.value.field == "n_frames"


def test_write_orchard_files(tmp_path):
    from stereoloc.io.boxes import read_boxes
    from stereoloc.io.images import read_image
    from stereoloc.io.rig import load_rig
    from stereoloc.io.simfiles import write_orchard

    pair = simcache.orchard_pair()
    write_orchard(pair, tmp_path)
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"left.png", "right.png", "truth.csv", "boxes.xml", "boxes.txt", "depth_left.npy", "rig.yaml"}
    assert np.array_equal(read_image(tmp_path / "left.png"), pair.left)
    with open(tmp_path / "truth.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    assert len(rows) - 1 == len(pair.truth)
    lab = [r for r in rows[1:] if r[-1] == "1"]
    assert len(lab) == len(pair.labelled_truth())
    for fmt in ("boxes.xml", "boxes.txt"):
        boxes = list(read_boxes(tmp_path / fmt, image_size=pair.rig.image_size))
        assert len(boxes) == len(lab)
        for b, t in zip(boxes, pair.labelled_truth()):
            assert (b.xmin, b.ymin, b.xmax, b.ymax) == pytest.approx(
                (t.box.xmin, t.box.ymin, t.box.xmax, t.box.ymax), abs=1e-3)
    d = np.load(tmp_path / "depth_left.npy")
    assert d.dtype == np.float32 and np.array_equal(d, pair.depth_left)
    assert load_rig(tmp_path / "rig.yaml") == pair.rig


def test_truth_csv_readable_by_report_truth_reader(tmp_path):
    from stereoloc.io.simfiles import write_truth_csv
    from stereoloc.io.truth import read_truth

    pair = simcache.orchard_pair()
    write_truth_csv(tmp_path / "truth.csv", pair.truth)
    tf = read_truth(tmp_path / "truth.csv")
    assert len(tf.trunks) == len(pair.labelled_truth())


def test_shipped_rig_files_are_the_example_rigs(repo_root):
    from stereoloc.io.rig import load_rig
    from stereoloc.sim import cheap_rig, example_rig

    assert load_rig(repo_root / "calib/rigs/example_1280x720.yaml") == example_rig()
    assert load_rig(repo_root / "calib/rigs/cheap_640x480.yaml") == cheap_rig()


def test_cli_orchard(cli, tmp_path):
    code, out, err = cli("sim", "orchard", "--size", "320x180", "--seed", "2", "--pitch-deg", "2",
                         "--plant-spacing-m", "1.5:1.7", "--radius-m", "0.06:0.1", "--light", "low",
                         "--overlay", "-o", tmp_path / "o")
    assert code == 0, err
    assert "truth.csv" in out and "labelled" in out
    assert (tmp_path / "o" / "overlay.png").is_file() and (tmp_path / "o" / "boxes.xml").is_file()
    from stereoloc.io.rig import load_rig

    assert load_rig(tmp_path / "o" / "rig.yaml").mount.pitch_deg == 2.0


def test_cli_calib_and_sequence(cli, tmp_path):
    code, out, err = cli("sim", "calib", "--size", "320x180", "--views", "2", "--supersample", "1",
                         "--board-size", "7x5", "--square-size-m", "0.05", "-o", tmp_path / "c")
    assert code == 0, err
    assert {"left01.png", "right02.png", "corners.csv", "rig.yaml", "board.yaml", "board_poses.csv"} <= \
        {p.name for p in (tmp_path / "c").iterdir()}
    code, out, err = cli("sim", "sequence", "--size", "320x180", "--frames", "2", "--fps", "2",
                         "-o", tmp_path / "s")
    assert code == 0, err
    with open(tmp_path / "s" / "poses.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["frame"] for r in rows] == ["0", "1"] and float(rows[1]["time_s"]) == 0.5
    assert (tmp_path / "s" / "frames" / "0001" / "truth.csv").is_file()


def _corners(folder):
    with open(folder / "corners.csv") as f:
        return np.array([[float(r["u_px"] or "nan"), float(r["v_px"] or "nan")] for r in csv.DictReader(f)])


def test_cli_calib_bowed_board_and_looks(cli, tmp_path):
    """``--bow-mm`` bends the board on the same poses (its true corners move, the poses stay) and
    records the look; ``--look random`` is seeded; ``--jpeg-quality`` reaches the images."""
    import json

    import cv2

    base = ("sim", "calib", "--rig", "cheap", "--size", "320x240", "--views", "2", "--supersample", "1")
    runs = {"flat": [], "bow": ["--bow-mm", "0.8", "--bow-axis-deg", "30"], "jpeg": ["--jpeg-quality", "60"],
            "random": ["--look", "random", "--seed", "5"], "random2": ["--look", "random", "--seed", "5"]}
    for name, extra in runs.items():
        code, out, err = cli(*base, *extra, "-o", tmp_path / name)
        assert code == 0, err
        assert ("look.json" in out) == (name != "flat"), out
    flat, bow = tmp_path / "flat", tmp_path / "bow"
    assert (flat / "board_poses.csv").read_bytes() == (bow / "board_poses.csv").read_bytes()
    moved = np.nanmax(np.abs(_corners(bow) - _corners(flat)))
    assert 0.01 < moved < 5.0                       # a 0.8 mm bow at ~1 m: a fraction of a pixel
    assert not (flat / "look.json").exists()
    look = json.loads((bow / "look.json").read_text())
    assert look["bow_mm"] == 0.8 and look["bow_axis_deg"] == 30.0
    assert json.loads((tmp_path / "jpeg" / "look.json").read_text())["jpeg_quality"] == 60
    a = cv2.imread(str(flat / "left01.png"))
    b = cv2.imread(str(tmp_path / "jpeg" / "left01.png"))
    assert a.shape == b.shape and np.any(a != b)
    r1, r2 = tmp_path / "random", tmp_path / "random2"
    assert (r1 / "left02.png").read_bytes() == (r2 / "left02.png").read_bytes()
    assert (r1 / "look.json").read_text() == (r2 / "look.json").read_text()
    assert (r1 / "left02.png").read_bytes() != (flat / "left02.png").read_bytes()


@pytest.mark.parametrize("argv, msg", [
    (["orchard", "--radius-m", "0.1:0.05"], "--radius-m"),
    (["orchard", "--plant-spacing-m", "abc"], "--plant-spacing-m"),
    (["orchard", "--pitch-deg", "85"], "--pitch-deg"),
    (["orchard", "--supersample", "0"], "--supersample"),
    (["orchard", "--size", "100"], "--size"),
    (["orchard", "--rig", "no_such_rig.yaml"], "no_such_rig.yaml"),
    (["calib", "--views", "0"], "--views"),
    (["calib", "--bow-mm", "500"], "--bow-mm"),
    (["calib", "--jpeg-quality", "0"], "--jpeg-quality"),
    (["calib", "--blur-px", "-1"], "--blur-px"),
    (["sequence", "--frames", "0"], "--frames"),
])
def test_cli_errors_are_one_line(cli, tmp_path, argv, msg):
    code, out, err = cli("sim", *argv, "-o", tmp_path / "x")
    assert code == 2
    assert err.startswith("stereoloc: error:") and msg in err and err.count("\n") == 1


def test_cli_rig_without_image_size(cli, tmp_path):
    from stereoloc.io.rig import save_rig
    from stereoloc.sim import example_rig

    r = example_rig()
    save_rig(r.replace(left=r.left.replace(image_size=None), right=r.right.replace(image_size=None)),
             tmp_path / "r.yaml")
    code, out, err = cli("sim", "orchard", "--rig", tmp_path / "r.yaml", "-o", tmp_path / "x")
    assert code == 2 and "image_size" in err


def test_cli_sim_needs_a_subcommand(cli):
    code, out, err = cli("sim")
    assert code == 2


def test_overlay_marks_labelled_trunks():
    from stereoloc.sim.overlay import truth_overlay

    pair = simcache.orchard_pair()
    img = truth_overlay(pair)
    assert img.shape == pair.left.shape and not np.array_equal(img, pair.left)
