"""Board options shared by the CLI (boardopts), board files, and `stereoloc board`."""
import argparse

import numpy as np

import pytest

from stereoloc.board import Board
from stereoloc.cli.boardopts import add_board_arguments, board_from_args
from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.io.boardfiles import load_board, save_board, shipped_boards_dir


def parse(argv, **kw):
    p = argparse.ArgumentParser()
    add_board_arguments(p, **kw)
    return board_from_args(p.parse_args(argv))


def test_board_options():
    b = parse(["--board-size", "7x11", "--square-size-m", "0.04"])
    assert b == Board("chessboard", 7, 11, 0.04)
    b = parse("--board charuco --board-size 12x9 --square-size-m 0.03 --marker-size-m 0.022 "
              "--dictionary 4X4_100 --legacy-pattern".split())
    assert (b.kind, b.cols, b.marker_size_m, b.dictionary, b.legacy_pattern) == \
        ("charuco", 12, 0.022, "4X4_100", True)
    assert parse(["--board-file", "seed_8x12_40mm"]).pattern_size == (7, 11)
    # a command's default board is replaced by explicit geometry
    assert parse(["--board-size", "9x6", "--square-size-m", "0.025"],
                 default_board_file="seed_8x12_40mm").cols == 9
    assert parse([], default_board_file="seed_8x12_40mm").rows == 11


@pytest.mark.parametrize("argv, field", [
    ([], "--board-size"),
    (["--board-size", "7x11"], "--square-size-m"),
    (["--board-size", "7by11", "--square-size-m", "0.04"], "--board-size"),
    (["--board-size", "7x11", "--square-size-m", "40"], "--square-size-m"),
    (["--board-size", "1x11", "--square-size-m", "0.04"], "--board-size"),
    (["--board-size", "7x11", "--square-size-m", "0.04", "--dictionary", "4X4_50"], "--dictionary"),
    (["--board", "charuco", "--board-size", "7x11", "--square-size-m", "0.04", "--marker-size-m", "0.05"],
     "--marker-size-m"),
    (["--board-file", "seed_8x12_40mm", "--board-size", "7x11", "--square-size-m", "0.04"], "--board-file"),
    (["--board-file", "seed_8x12_40mm", "--dictionary", "4X4_50"], "--dictionary"),
])
def test_bad_board_options_name_the_flag(argv, field):
    with pytest.raises(ValidationError) as e:
        parse(argv)
    assert e.value.field == field


def test_shipped_boards(repo_root):
    assert shipped_boards_dir() == repo_root / "calib" / "boards"
    seed = load_board(repo_root / "calib/boards/seed_8x12_40mm.yaml")
    assert seed.squares == (8, 12) and seed.square_size_m == 0.04 and seed.is_symmetric_180
    assert "180" in (repo_root / "calib/boards/seed_8x12_40mm.yaml").read_text()
    nine = load_board("chess_10x7_25mm")
    assert nine.pattern_size == (9, 6) and not nine.is_symmetric_180
    ch = load_board("charuco_12x9_30mm.yaml")
    ch.cv2_charuco_board()
    assert ch.kind == "charuco" and ch.n_corners == 11 * 8


def test_board_file_round_trip_and_errors(tmp_path):
    b = Board("charuco", 5, 7, 0.04, 0.03, "4X4_50")
    p = save_board(b, tmp_path / "b.yaml", note="test")
    assert load_board(p) == b
    with pytest.raises(FileFormatError, match="no such board file"):
        load_board(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("kind: [chessboard\n")
    with pytest.raises(FileFormatError, match="malformed YAML") as e:
        load_board(tmp_path / "bad.yaml")
    assert e.value.source == str(tmp_path / "bad.yaml")
    (tmp_path / "u.yaml").write_text("kind: chessboard\ncols: 7\nrows: 11\nsquare_size_m: 0.04\ncolour: red\n")
    with pytest.raises(ValidationError, match="unknown") as e:
        load_board(tmp_path / "u.yaml")
    assert e.value.field == "colour" and e.value.source == str(tmp_path / "u.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(FileFormatError, match="not a text file"):
        load_board(tmp_path / "bin.yaml")


# ------------------------------------------------------------------------------- stereoloc board
from stereoloc.boardprint import board_layout  # noqa: E402
from stereoloc.cli.board import write_board_print  # noqa: E402
from stereoloc.plots.board import render_png_array  # noqa: E402

#: At 10 px per mm a layout edge lands within half a pixel of OpenCV's own drawing.
RASTER_MISMATCH_MAX = 0.01


def _board_area(layout, img, dpi):
    px = dpi / 25.4
    x, y, w, h = layout.board_mm
    return img[int(round(y * px)):int(round((y + h) * px)), int(round(x * px)):int(round((x + w) * px))]


@pytest.mark.parametrize("board", [Board("charuco", 12, 9, 0.03, 0.022, "5X5_100"),
                                   Board("charuco", 6, 8, 0.04, 0.03, "4X4_50", legacy_pattern=True),
                                   Board("charuco", 5, 7, 0.04, 0.03, "6X6_250")])
def test_charuco_layout_matches_opencv(board):
    dpi = 254.0                                            # 10 px per mm
    layout = board_layout(board, margin_mm=10)
    area = _board_area(layout, render_png_array(layout, dpi), dpi)
    ref = board.cv2_charuco_board().generateImage((area.shape[1], area.shape[0]), marginSize=0, borderBits=1)
    assert np.mean(area != ref) < RASTER_MISMATCH_MAX


def test_printed_boards_are_detected(tmp_path):
    import cv2

    dpi = 100.0
    chess = Board("chessboard", 9, 6, 0.025)
    p, layout = write_board_print(chess, tmp_path / "c.png", dpi=dpi)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    ok, corners = cv2.findChessboardCornersSB(img, (9, 6), cv2.CALIB_CB_EXHAUSTIVE)
    assert ok and len(corners) == 54
    # the corners sit at the layout's square corners: 25 mm apart
    c = corners.reshape(6, 9, 2)
    spacing_mm = np.median(np.linalg.norm(np.diff(c, axis=1), axis=2)) / (dpi / 25.4)
    assert spacing_mm == pytest.approx(25.0, abs=0.2)
    ch = Board("charuco", 12, 9, 0.03, 0.022, "5X5_100")
    p, layout = write_board_print(ch, tmp_path / "ch.png", dpi=dpi)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    det = cv2.aruco.CharucoDetector(ch.cv2_charuco_board())
    cc, cids, mc, mids = det.detectBoard(img)
    assert cids is not None and len(cids) == ch.n_corners and len(mids) == 54


def test_png_has_physical_size(tmp_path):
    import struct

    p, layout = write_board_print(Board("chessboard", 7, 11, 0.04), tmp_path / "b.png", dpi=200)
    data = p.read_bytes()
    i = data.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1 and ppm_x == ppm_y == round(200 / 0.0254)
    w, h = struct.unpack(">II", data[16:24])
    assert w / 200 * 25.4 == pytest.approx(layout.page_mm[0], abs=0.2)
    assert layout.page_mm[0] == pytest.approx(320 + 30)        # 8 squares of 40 mm + 2 x 15 mm margin


def test_svg_and_pdf(tmp_path):
    import xml.etree.ElementTree as ET

    b = Board("chessboard", 7, 11, 0.04)
    p, layout = write_board_print(b, tmp_path / "b.svg", page="A2")
    root = ET.parse(p).getroot()
    assert root.get("width") == "420.000mm" and root.get("height") == "594.000mm"
    rects = root.findall(".//{http://www.w3.org/2000/svg}g/{http://www.w3.org/2000/svg}rect")
    assert len(rects) == 48 and all(float(r.get("width")) == 40.0 for r in rects)   # half of 8x12 squares
    text = " ".join(t.text for t in root.iter("{http://www.w3.org/2000/svg}text"))
    assert "40 mm squares" in text and "320.0 x 480.0 mm" in text and "180 degrees" in text
    p, _ = write_board_print(Board("charuco", 5, 7, 0.04, 0.03, "4X4_50"), tmp_path / "c.pdf", page="A3")
    import re

    data = p.read_bytes()
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]*)\]", data).group(1).split()]
    assert data.startswith(b"%PDF") and box[2:] == pytest.approx([297 / 25.4 * 72, 420 / 25.4 * 72])  # A3


def test_board_cli(cli, tmp_path):
    code, out, err = cli("board", "-o", tmp_path / "seed.svg")
    assert code == 0 and "7x11 inner corners" in out and "wrote" in out
    code, out, err = cli("board", "--board", "charuco", "--board-size", "5x7", "--square-size-m", "0.03",
                         "--marker-size-m", "0.022", "--dictionary", "4X4_50", "--page", "A4", "-o", tmp_path / "c.png",
                         "--dpi", "72")
    assert code == 0 and (tmp_path / "c.png").is_file()
    for argv, needle in [(["-o", tmp_path / "x.jpg"], "-o: unknown output type"),
                         (["--page", "A9", "-o", tmp_path / "x.svg"], "--page: unknown page"),
                         (["--page", "A4", "-o", tmp_path / "x.svg"], "does not fit on A4"),
                         (["--dpi", "5", "-o", tmp_path / "x.png"], "--dpi"),
                         (["--margin-mm", "-1", "-o", tmp_path / "x.png"], "--margin-mm"),
                         (["--board-size", "7x11", "-o", tmp_path / "x.png"], "--square-size-m"),
                         (["--board-file", "nope", "-o", tmp_path / "x.png"], "nope: no such board file")]:
        code, out, err = cli("board", *argv)
        assert code == 2 and err.startswith("stereoloc: error: ") and needle in err, (argv, err)
        assert len(err.strip().splitlines()) == 1
