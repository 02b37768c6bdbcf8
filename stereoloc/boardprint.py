"""Printable calibration boards at physical size: the layout (pure geometry, no drawing, no files).

The layout is computed once, in millimetres on the page (x right, y down), from the
:class:`~stereoloc.board.Board`: black squares and, for ChArUco, the ArUco markers' black
cells, taken from OpenCV's own ``CharucoBoard`` (marker positions and ids) and dictionary
(marker bits), so the printed board is the one OpenCV detects. The dimensions are printed in
the margin, with a reminder to print at 100 %.

The same layout is drawn by :mod:`stereoloc.plots.board` (SVG text, a matplotlib figure for
PDF, a raster for PNG) and written by :mod:`stereoloc.io.boardprint` (atomically; PNG with a
``pHYs`` chunk so the print dialog knows the physical size); ``stereoloc board``
(:func:`stereoloc.cli.board.write_board_print`) glues the three.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .board import Board
from .errors import ValidationError

__all__ = ["BoardLayout", "board_layout", "PAGE_SIZES_MM", "TEXT_MM", "TEXT_LINE_MM"]

#: Paper sizes (portrait width, height) in millimetres.
PAGE_SIZES_MM = {"A4": (210.0, 297.0), "A3": (297.0, 420.0), "A2": (420.0, 594.0), "A1": (594.0, 841.0),
                 "A0": (841.0, 1189.0), "letter": (215.9, 279.4), "tabloid": (279.4, 431.8)}

#: Text height of the dimension line, mm.
TEXT_MM = 3.5
#: Distance between two text lines, mm.
TEXT_LINE_MM = TEXT_MM * 1.6


@dataclass(frozen=True)
class BoardLayout:
    """Everything to draw, in mm on the page (x right, y down from the page's top-left corner).

    ``rects`` : (N, 4) float, black rectangles ``x, y, w, h`` (squares and marker cells);
    ``page_mm`` : (width, height); ``board_mm`` : (x, y, width, height) of the squared area;
    ``lines`` : text lines printed below the board, the first with its baseline at
    ``text_xy_mm``, the next ones :data:`TEXT_LINE_MM` lower.
    """

    rects: np.ndarray
    page_mm: tuple[float, float]
    board_mm: tuple[float, float, float, float]
    lines: tuple[str, ...]
    text_xy_mm: tuple[float, float]


def _describe_lines(board: Board) -> tuple[str, ...]:
    sc, sr = board.squares
    w, h = board.size_m
    first = f"stereoloc {board.describe()}"
    second = (f"board {w * 1000:.1f} x {h * 1000:.1f} mm ({sc} x {sr} squares). Print at 100 % (no 'fit to page'); "
              f"check that {min(sc, 5)} squares measure {min(sc, 5) * board.square_size_m * 1000:.1f} mm.")
    lines = [first, second]
    if board.kind == "charuco":
        lines.append(f"calibrate with: --board charuco --board-size {board.cols}x{board.rows} --square-size-m "
                     f"{board.square_size_m:g} --marker-size-m {board.marker_size_m:g} --dictionary {board.dictionary}"
                     + (" --legacy-pattern" if board.legacy_pattern else ""))
    else:
        lines.append(f"calibrate with: --board-size {board.cols}x{board.rows} --square-size-m {board.square_size_m:g}"
                     + ("   (looks the same turned by 180 degrees)" if board.is_symmetric_180 else ""))
    return tuple(lines)


def _merge_cells(bits: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Black runs ``(col, row, ncols, 1)`` per row of a 0/1 marker cell grid (1 = white)."""
    out = []
    for r in range(bits.shape[0]):
        c = 0
        while c < bits.shape[1]:
            if bits[r, c] == 0:
                c0 = c
                while c < bits.shape[1] and bits[r, c] == 0:
                    c += 1
                out.append((c0, r, c - c0, 1))
            else:
                c += 1
    return out


def board_layout(board: Board, *, margin_mm: float = 15.0, page: str = "fit") -> BoardLayout:
    """Lay ``board`` out on a page.

    Parameters
    ----------
    margin_mm : float
        White border around the squared area (chessboard detectors need a quiet zone; at least
        one square is best). The dimension text goes in the bottom margin.
    page : str
        ``fit`` (page = board + margins) or a paper size of :data:`PAGE_SIZES_MM` (portrait or
        landscape, whichever fits); the board is centred.
    """
    if not (np.isfinite(margin_mm) and margin_mm >= 0):
        raise ValidationError(f"must be >= 0, got {margin_mm}", field="margin_mm")
    s = board.square_size_m * 1000.0
    sc, sr = board.squares
    bw, bh = sc * s, sr * s
    text_h = TEXT_LINE_MM * len(_describe_lines(board)) + 4.0
    need_w, need_h = bw + 2 * margin_mm, bh + 2 * margin_mm + text_h
    if page == "fit":
        pw, ph = need_w, need_h
    else:
        if page not in PAGE_SIZES_MM:
            raise ValidationError(f"unknown page {page!r} (fit, {', '.join(PAGE_SIZES_MM)})", field="page")
        w0, h0 = PAGE_SIZES_MM[page]
        if need_w <= w0 and need_h <= h0:
            pw, ph = w0, h0
        elif need_w <= h0 and need_h <= w0:
            pw, ph = h0, w0
        else:
            raise ValidationError(f"a {need_w:.0f} x {need_h:.0f} mm board (with margins) does not fit on {page} "
                                  f"({w0:g} x {h0:g} mm); use a larger page, the page size 'fit', or smaller squares",
                                  field="page")
    x0 = (pw - bw) / 2
    y0 = (ph - text_h - bh) / 2
    rects = []
    if board.kind == "chessboard":
        for j in range(sr):
            for i in range(sc):
                if (i + j) % 2 == 0:                  # top-left square black, as OpenCV draws it
                    rects.append((x0 + i * s, y0 + j * s, s, s))
    else:
        cb = board.cv2_charuco_board()
        d = board.cv2_dictionary()
        nbits = d.markerSize + 2                      # one black border cell each side
        occupied = set()
        for mid, corners in zip(np.asarray(cb.getIds()).ravel(), cb.getObjPoints()):
            c = np.asarray(corners, float).reshape(4, 3) * 1000.0
            mx, my = c[:, 0].min(), c[:, 1].min()
            msize = c[:, 0].max() - mx
            occupied.add((int((mx + msize / 2) // s), int((my + msize / 2) // s)))
            bits = (d.generateImageMarker(int(mid), nbits) > 127).astype(np.uint8)
            cell = msize / nbits
            for cc, rr, n, _ in _merge_cells(bits):
                rects.append((x0 + mx + cc * cell, y0 + my + rr * cell, n * cell, cell))
        for j in range(sr):
            for i in range(sc):
                if (i, j) not in occupied:            # ChArUco: markers sit in every white square
                    rects.append((x0 + i * s, y0 + j * s, s, s))
    return BoardLayout(np.array(rects, float).reshape(-1, 4), (pw, ph), (x0, y0, bw, bh), _describe_lines(board),
                       (x0, y0 + bh + margin_mm * 0.5 + TEXT_MM))
