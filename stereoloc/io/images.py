"""Reading and writing images, with errors that name the file."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from .atomic import atomic_path

__all__ = ["read_image", "write_image", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


def read_image(path: str | os.PathLike, *, grayscale: bool = False) -> np.ndarray:
    """Read an image as BGR uint8 (H, W, 3), or (H, W) with ``grayscale``.

    Raises :class:`FileFormatError` naming the file when it is missing or unreadable.
    """
    import cv2

    p = Path(path)
    try:               # one open, no separate stat: a batch reads two images a pair
        with open(p, "rb") as fh:
            data = np.frombuffer(fh.read(), dtype=np.uint8)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise FileFormatError("no such file", source=p) from None
    except OSError as e:
        raise FileFormatError(f"could not read it ({e.strerror or e})", source=p) from None
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise FileFormatError("not a readable image", source=p)
    return img


def write_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an image atomically; the format follows the suffix."""
    import cv2

    p = Path(path)
    ok, buf = cv2.imencode(p.suffix or ".png", image)
    if not ok:
        raise FileFormatError("could not encode image", source=p)
    with atomic_path(p) as tmp:
        tmp.write_bytes(buf.tobytes())
    return p
