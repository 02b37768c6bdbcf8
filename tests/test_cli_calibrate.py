"""``stereoloc calibrate`` end to end on OpenCV's real stereo chessboard set, and its bad inputs."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from stereoloc.io.images import read_image, write_image

REAL = "opencv_stereo_chessboard"
BOARD = ["--board-size", "9x6", "--square-size-m", "0.025"]
IDS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)
#: the issue's targets on this set: a plain OpenCV run gets 0.45 px; square size within 1 %
REAL_RMS_MAX_PX = 0.45
SQUARE_TOL = 0.01


def _copy(src, dst, ids):
    dst.mkdir(parents=True, exist_ok=True)
    for i in ids:
        for side in ("left", "right"):
            shutil.copy(src / f"{side}{i:02d}.jpg", dst / f"{side}{i:02d}.jpg")
    return dst


def one_line_error(code, err):
    assert code == 2
    lines = [l for l in err.strip().splitlines() if l]
    assert len(lines) == 1 and lines[0].startswith("stereoloc: error: "), err
    return lines[0]


@pytest.mark.slow
@pytest.mark.shared
def test_calibrate_real_set_writes_rig_and_report(cli, shared_data, tmp_path):
    from stereoloc.io.rig import load_rig

    code, out, err = cli("calibrate", "--left", shared_data / REAL, *BOARD, "-o", tmp_path / "rig.yaml",
                         "--report-dir", tmp_path / "report", "--no-progress")
    assert code == 0, err
    assert "found 13 pairs" in out and "calibrated from 13 pairs (0 outliers left out)" in out
    assert f"wrote {tmp_path / 'rig.yaml'}" in out and "4 figures" in out
    rig = load_rig(tmp_path / "rig.yaml")
    q = rig.quality
    assert q is not None and q.views_used == 13 and q.rms_stereo_px <= REAL_RMS_MAX_PX
    assert rig.image_size.as_tuple() == (640, 480)
    rep = json.loads((tmp_path / "report" / "report.json").read_text())
    for k in ("rms_left_px", "rms_right_px", "rms_stereo_px", "epipolar_rms_px", "square_size_measured_m",
              "views_used", "views_rejected", "verdict", "reasons", "param_std", "coverage", "views"):
        assert k in rep
    assert rep["views_used"] == 13 and rep["views_rejected"] == []
    assert rep["rms_stereo_px"] == pytest.approx(q.rms_stereo_px)
    assert abs(rep["square_size_measured_m"] / 0.025 - 1) <= SQUARE_TOL
    # loose agreement with OpenCV's own reference (left_intrinsics.yml: fx = 535.9, cx = 342.3)
    # and the README's plain OpenCV run (baseline about 3.34 squares)
    assert rig.left.fx_px == pytest.approx(535.9, rel=0.01) and rig.left.cx_px == pytest.approx(342.3, abs=3)
    assert rig.baseline_m / 0.025 == pytest.approx(3.34, rel=0.02)
    assert rep["epipolar_rms_px"] < 0.3
    # the corner refinement was chosen on these views, and said so
    assert set(rep["refinement_heldout_rms_px"]) == {"detector", "subpix", "saddle"}
    scores = rep["refinement_heldout_rms_px"]
    assert rep["corner_refinement"] == min(scores, key=scores.get)
    assert f"corner refinement {rep['corner_refinement']}" in out
    assert rep["depth_std_pct"] > 0 and rep["param_std"]["fx_left"] >= rep["param_std_solver"]["fx_left"]
    md = (tmp_path / "report" / "report.md").read_text()
    assert "**Verdict:" in md and "left01.jpg" in md and "![view_errors](view_errors.png)" in md
    for png in ("view_errors.png", "coverage.png", "view_spread.png", "rectified_example.png"):
        assert (tmp_path / "report" / png).read_bytes()[:4] == b"\x89PNG"


@pytest.fixture
def small_set(shared_data, tmp_path):
    return _copy(shared_data / REAL, tmp_path / "imgs", IDS[:4])


@pytest.mark.shared
def test_bad_items_are_named_and_skipped(cli, small_set, tmp_path):
    (small_set / "left20.jpg").write_bytes(b"not a jpeg")          # unreadable
    (small_set / "right20.jpg").write_bytes(b"not a jpeg")
    blank = np.full((480, 640), 128, np.uint8)                     # no board
    write_image(small_set / "left21.png", blank)
    write_image(small_set / "right21.png", blank)
    shutil.copy(small_set / "left01.jpg", small_set / "left30.jpg")   # no partner
    code, out, err = cli("calibrate", "--left", small_set, *BOARD, "-o", tmp_path / "rig.yaml", "--no-progress",
                         "--no-figures")
    assert code == 0, err
    assert "unpaired" in out and "left30.jpg" in out
    assert "left20.jpg" in err and "unreadable" in err
    assert "skipped left21.png / right21.png" in out and "no 9x6 chessboard" in out
    assert "warning: only 4 usable pairs" in err
    rep = json.loads((tmp_path / "rig_report" / "report.json").read_text())
    assert rep["views_used"] == 4
    assert [v["left"].endswith("left21.png") for v in rep["views_rejected"]] == [True]
    assert rep["unpaired_images"][0].endswith("left30.jpg")
    assert any("left20.jpg" in u for u in rep["inputs"]["unreadable"])
    assert not (tmp_path / "rig_report" / "coverage.png").exists()


@pytest.mark.shared
def test_too_few_pairs_is_one_line_error(cli, small_set, tmp_path):
    (small_set / "left04.jpg").unlink()
    code, out, err = cli("calibrate", "--left", small_set, *BOARD, "-o", tmp_path / "rig.yaml", "--no-progress")
    line = one_line_error(code, err)
    assert "only 3 usable pairs" in line and "at least 4" in line
    assert line.startswith(f"stereoloc: error: {small_set}: ")
    assert not (tmp_path / "rig.yaml").exists()


@pytest.mark.shared
def test_size_mismatch_names_both_files(cli, small_set, tmp_path):
    import cv2

    img = read_image(small_set / "right02.jpg")
    write_image(small_set / "right02.jpg", cv2.resize(img, (800, 600)))
    code, out, err = cli("calibrate", "--left", small_set, *BOARD, "-o", tmp_path / "rig.yaml", "--no-progress")
    line = one_line_error(code, err)
    assert "left02.jpg" in line and "right02.jpg" in line and "800x600" in line


@pytest.mark.shared
def test_side_by_side_frames(cli, shared_data, tmp_path):
    d = tmp_path / "sbs"
    d.mkdir()
    for i in IDS[:5]:
        a = read_image(shared_data / REAL / f"left{i:02d}.jpg")
        b = read_image(shared_data / REAL / f"right{i:02d}.jpg")
        write_image(d / f"frame{i:02d}.png", np.hstack([a, b]))
    code, out, err = cli("calibrate", "--sbs", "--left", d, *BOARD, "--distortion", "k1k2", "-o",
                         tmp_path / "rig.yaml", "--no-progress", "--no-figures")
    assert code == 0, err
    assert "calibrated from 5 pairs" in out and "distortion model k1k2" in out
    rep = json.loads((tmp_path / "rig_report" / "report.json").read_text())
    assert rep["views"][0]["left"].endswith("frame01.png#left")
    assert rep["baseline_m"] == pytest.approx(0.083, rel=0.03)


def test_option_errors(cli, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(*cli("calibrate", "--left", empty, *BOARD, "-o", tmp_path / "r.yaml")[::2])
    line = one_line_error(*cli("calibrate", "--left", empty, *BOARD, "--min-pairs", "3")[::2])
    assert "--min-pairs" in line
    line = one_line_error(*cli("calibrate", "--left", empty, *BOARD, "--workers", "0")[::2])
    assert "--workers" in line
    line = one_line_error(*cli("calibrate", "--left", empty, *BOARD, "--depth-target-pct", "0")[::2])
    assert "--depth-target-pct" in line
    line = one_line_error(*cli("calibrate", "--sbs", "--left", empty, "--right", empty, *BOARD)[::2])
    assert "--right" in line
    line = one_line_error(*cli("calibrate", "--sbs", "--left", empty, *BOARD)[::2])
    assert "no images found" in line
    line = one_line_error(*cli("calibrate", "--left", empty, "--board-size", "9x6")[::2])
    assert "--square-size-m" in line


def test_no_pairs_and_no_readable_pairs(cli, tmp_path):
    d = tmp_path / "unpaired"
    d.mkdir()
    write_image(d / "a.png", np.zeros((20, 20), np.uint8))
    write_image(d / "b.png", np.zeros((20, 20), np.uint8))
    line = one_line_error(*cli("calibrate", "--left", d, *BOARD)[::2])
    assert "no left/right image pairs found" in line and str(d) in line
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("left01.jpg", "right01.jpg"):
        (bad / name).write_bytes(b"garbage")
    code, out, err = cli("calibrate", "--left", bad, *BOARD, "-o", tmp_path / "r.yaml", "--no-progress")
    assert code == 2 and "unreadable" in err and "left01.jpg" in err
    assert err.strip().splitlines()[-1].startswith("stereoloc: error: ") and "no readable image pairs" in err


def test_help_shows_an_example(cli):
    code, out, _ = cli("calibrate", "--help")
    assert code == 0 and "Example:" in out and "--distortion" in out and "--report-dir" in out
