"""``stereoloc board``: a printable chessboard or ChArUco board at physical size."""
from __future__ import annotations

import argparse

from .boardopts import add_board_arguments

HELP = "write a printable chessboard / ChArUco board (SVG, PDF or PNG at physical size)"

DESCRIPTION = """\
Write a calibration board to print, at its physical size, with its dimensions printed in the
margin. The board options are the same as 'stereoloc calibrate' takes, so the printed board and
the calibration agree. Print at 100 % (no 'fit to page'), then measure a square: calibration is
only as accurate as the square size you give it.
"""

EPILOG = """\
Examples:
  stereoloc board -o seed_board.pdf                                  (the seed's 8x12-square, 40 mm board)
  stereoloc board --board-size 9x6 --square-size-m 0.025 --page A4 -o chess.svg
  stereoloc board --board charuco --board-size 12x9 --square-size-m 0.03 --marker-size-m 0.022 -o charuco.png
"""

DEFAULT_BOARD = "seed_8x12_40mm"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("board", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_board_arguments(p, default_board_file=DEFAULT_BOARD)
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="output file: .svg, .pdf or .png (the format follows the suffix)")
    p.add_argument("--page", default="fit", help="paper: fit (board + margins, default), A4, A3, A2, A1, A0, "
                                                 "letter, tabloid")
    p.add_argument("--margin-mm", type=float, default=15.0, help="white border around the board (default 15)")
    p.add_argument("--dpi", type=float, default=300.0, help="PNG resolution (default 300)")
    return p


#: The layout's parameters (a ValidationError's field) -> this command's flags.
FLAG_OF_FIELD = {"margin_mm": "--margin-mm", "page": "--page"}


def write_board_print(board, path, *, margin_mm: float = 15.0, page: str = "fit", dpi: float = 300.0):
    """Write a printable board; the format follows the suffix (``.svg``, ``.pdf``, ``.png``).

    The glue of three layers: the layout (:func:`stereoloc.boardprint.board_layout`), the
    drawing (:mod:`stereoloc.plots.board`) and the writing (:mod:`stereoloc.io.boardprint`).
    Returns ``(path, layout)``.
    """
    from pathlib import Path

    import numpy as np

    from ..boardprint import board_layout
    from ..errors import ValidationError
    from ..io import boardprint as out
    from ..plots import board as draw

    p = Path(path)
    suf = p.suffix.lower()
    if suf not in (".svg", ".pdf", ".png"):
        raise ValidationError(f"unknown output type {suf or '(none)'!r}: use .svg, .pdf or .png", field="-o")
    if not (np.isfinite(dpi) and 50 <= dpi <= 2400):
        raise ValidationError(f"must be in [50, 2400], got {dpi}", field="--dpi")
    try:
        layout = board_layout(board, margin_mm=margin_mm, page=page)
    except ValidationError as e:
        if e.source is None and e.field in FLAG_OF_FIELD:
            e.field = FLAG_OF_FIELD[e.field]
        raise
    if suf == ".svg":
        out.write_svg(p, draw.board_svg(layout))
    elif suf == ".pdf":
        out.write_figure_pdf(p, draw.board_figure(layout))
    else:
        out.write_png_dpi(p, draw.render_png_array(layout, dpi), dpi)
    return p, layout


def run(args) -> int:
    from .boardopts import board_from_args

    board = board_from_args(args)
    path, layout = write_board_print(board, args.output, margin_mm=args.margin_mm, page=args.page, dpi=args.dpi)
    pw, ph = layout.page_mm
    w, h = board.size_m
    print(f"wrote {path} ({board.describe()}; board {w * 1000:.0f} x {h * 1000:.0f} mm on a "
          f"{pw:.0f} x {ph:.0f} mm page; print at 100 %)")
    return 0
