"""Drawing a printable board's layout (:class:`stereoloc.boardprint.BoardLayout`): as SVG text,
as a matplotlib figure (for PDF) or as a raster (for PNG). Nothing here writes a file:
:mod:`stereoloc.io.boardprint` does."""
from __future__ import annotations

import numpy as np

from ..boardprint import TEXT_LINE_MM, TEXT_MM, BoardLayout

__all__ = ["board_svg", "board_figure", "render_png_array"]


def board_svg(layout: BoardLayout) -> str:
    """The page as SVG text, ``width``/``height`` in mm (one user unit = 1 mm)."""
    pw, ph = layout.page_mm
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<svg xmlns="http://www.w3.org/2000/svg" width="{pw:.3f}mm" height="{ph:.3f}mm" '
           f'viewBox="0 0 {pw:.4f} {ph:.4f}" shape-rendering="crispEdges">',
           f'<rect x="0" y="0" width="{pw:.4f}" height="{ph:.4f}" fill="#ffffff"/>',
           '<g fill="#000000">']
    for x, y, w, h in layout.rects:
        out.append(f'<rect x="{x:.4f}" y="{y:.4f}" width="{w:.4f}" height="{h:.4f}"/>')
    out.append("</g>")
    tx, ty = layout.text_xy_mm
    for k, line in enumerate(layout.lines):
        esc = line.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        out.append(f'<text x="{tx:.3f}" y="{ty + k * TEXT_LINE_MM:.3f}" font-family="Helvetica, Arial, sans-serif" '
                   f'font-size="{TEXT_MM:.2f}" fill="#404040">{esc}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def board_figure(layout: BoardLayout):
    """The page as a matplotlib figure of the page's physical size (inches = mm / 25.4); the
    caller saves it (:func:`stereoloc.io.boardprint.write_figure_pdf`) and closes it."""
    from matplotlib.patches import Rectangle

    from . import pyplot

    plt = pyplot()
    pw, ph = layout.page_mm
    fig = plt.figure(figsize=(pw / 25.4, ph / 25.4))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, pw)
    ax.set_ylim(ph, 0)
    ax.set_axis_off()
    for x, y, w, h in layout.rects:
        ax.add_patch(Rectangle((x, y), w, h, facecolor="black", edgecolor="none", linewidth=0,
                               antialiased=False))
    tx, ty = layout.text_xy_mm
    pt = TEXT_MM / 25.4 * 72.0 * 1.35            # cap height ~ TEXT_MM
    for k, line in enumerate(layout.lines):
        ax.text(tx, ty + k * TEXT_LINE_MM, line, fontsize=pt, color="#404040", va="baseline", ha="left")
    return fig


def render_png_array(layout: BoardLayout, dpi: float) -> np.ndarray:
    """The page as a (H, W) uint8 image at ``dpi`` (black 0, white 255), with the text."""
    import cv2

    px = dpi / 25.4
    pw, ph = layout.page_mm
    W, H = int(round(pw * px)), int(round(ph * px))
    img = np.full((H, W), 255, np.uint8)
    for x, y, w, h in layout.rects:
        c0, r0 = int(round(x * px)), int(round(y * px))
        c1, r1 = int(round((x + w) * px)), int(round((y + h) * px))
        img[r0:r1, c0:c1] = 0
    tx, ty = layout.text_xy_mm
    scale = TEXT_MM * px / 22.0                      # Hershey simplex cap height ~ 22 px at scale 1
    for k, line in enumerate(layout.lines):
        cv2.putText(img, line, (int(round(tx * px)), int(round((ty + k * TEXT_LINE_MM) * px))),
                    cv2.FONT_HERSHEY_SIMPLEX, scale, 64, max(1, int(round(scale * 1.5))), cv2.LINE_AA)
    return img
