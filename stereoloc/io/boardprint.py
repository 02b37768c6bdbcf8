"""Writing a printable board's page (drawn by :mod:`stereoloc.plots.board`), atomically:
SVG text, a matplotlib figure as PDF, or a raster as PNG whose ``pHYs`` chunk carries the
physical resolution so the print dialog knows the size."""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

from .atomic import atomic_path, write_bytes_atomic, write_text_atomic

__all__ = ["write_svg", "write_figure_pdf", "write_png_dpi", "png_with_dpi"]


def write_svg(path: str | os.PathLike, svg: str) -> Path:
    """Write SVG text."""
    return write_text_atomic(path, svg)


def write_figure_pdf(path: str | os.PathLike, fig) -> Path:
    """Save a matplotlib figure as PDF at its own size, then close it."""
    import matplotlib.pyplot as plt

    p = Path(path)
    try:
        with atomic_path(p) as tmp:
            fig.savefig(str(tmp), format="pdf")
    finally:
        plt.close(fig)
    return p


def png_with_dpi(img: np.ndarray, dpi: float) -> bytes:
    """PNG bytes of a (H, W) uint8 image with a ``pHYs`` chunk of ``dpi`` (pixels per metre)."""
    import cv2

    _, buf = cv2.imencode(".png", img)          # a 2-D uint8 array always encodes
    data = buf.tobytes()
    ppm = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    end_ihdr = 8 + 8 + 13 + 4                         # signature + IHDR header + data + crc
    return data[:end_ihdr] + chunk + data[end_ihdr:]


def write_png_dpi(path: str | os.PathLike, img: np.ndarray, dpi: float) -> Path:
    """Write a (H, W) uint8 image as PNG that says its resolution is ``dpi``."""
    return write_bytes_atomic(path, png_with_dpi(img, dpi))
