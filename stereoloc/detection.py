"""The ``Detection`` value: one box in the ORIGINAL (distorted, unrectified) left image.

Box edges are stored as inclusive pixel-centre coordinates, the VOC/LabelImg way:
``xmin`` is the column of the centre of the box's leftmost pixel, ``xmax`` of its
rightmost one, so a box one pixel wide has ``xmin == xmax`` and the bottom-midpoint is
``((xmin + xmax) / 2, ymax)``. Continuous edge coordinates (YOLO, COCO, detector outputs:
pixel ``i`` spans ``[i, i + 1)``) are converted once, with :func:`Detection.from_edges`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import ValidationError

__all__ = ["Detection"]


@dataclass(frozen=True)
class Detection:
    """A detector's (or a person's) box around one trunk.

    Parameters
    ----------
    xmin, ymin, xmax, ymax : float
        Inclusive pixel-centre coordinates in the original left image (see module doc).
    score : float
        Confidence in [0, 1]; ``nan`` when unknown (hand labels).
    class_id : int
    class_name : str
    """

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    score: float = float("nan")
    class_id: int = 0
    class_name: str = "trunk"

    def __post_init__(self):
        for name in ("xmin", "ymin", "xmax", "ymax", "score"):
            try:
                object.__setattr__(self, name, float(getattr(self, name)))
            except (TypeError, ValueError):
                raise ValidationError(f"must be a number, got {getattr(self, name)!r}", field=name) from None
        for name in ("xmin", "ymin", "xmax", "ymax"):
            if not np.isfinite(getattr(self, name)):
                raise ValidationError("must be finite", field=name)
        object.__setattr__(self, "class_id", int(self.class_id))

    # -- conversions ------------------------------------------------------------------
    @classmethod
    def from_edges(cls, x1: float, y1: float, x2: float, y2: float, **kw) -> "Detection":
        """From continuous edges (pixel ``i`` spans ``[i, i+1)``; YOLO, COCO, detector output).

        A box with edges ``[10, 20)`` covers pixels 10..19: ``xmin = 10``, ``xmax = 19``.
        """
        return cls(x1, y1, x2 - 1.0, y2 - 1.0, **kw)

    def edges(self) -> tuple[float, float, float, float]:
        """Continuous edges ``(x1, y1, x2, y2)``, the inverse of :meth:`from_edges`."""
        return (self.xmin, self.ymin, self.xmax + 1.0, self.ymax + 1.0)

    def replace(self, **changes) -> "Detection":
        return dataclasses.replace(self, **changes)

    # -- derived values -----------------------------------------------------------------
    @property
    def width_px(self) -> float:
        """Width in pixels (a box with ``xmin == xmax`` is one pixel wide)."""
        return self.xmax - self.xmin + 1.0

    @property
    def height_px(self) -> float:
        return self.ymax - self.ymin + 1.0

    @property
    def bottom_mid_px(self) -> tuple[float, float]:
        """The positioning point ``(u, v)`` of both seeds: ((xmin + xmax) / 2, ymax)."""
        return ((self.xmin + self.xmax) / 2.0, self.ymax)

    @property
    def is_degenerate(self) -> bool:
        return self.xmax < self.xmin or self.ymax < self.ymin

    def clipped(self, width: int, height: int) -> tuple["Detection", bool]:
        """The box clipped to a ``width`` x ``height`` image (pixels), and whether it was clipped."""
        x0, y0 = max(self.xmin, 0.0), max(self.ymin, 0.0)
        x1, y1 = min(self.xmax, width - 1.0), min(self.ymax, height - 1.0)
        changed = (x0, y0, x1, y1) != (self.xmin, self.ymin, self.xmax, self.ymax)
        return self.replace(xmin=x0, ymin=y0, xmax=x1, ymax=y1), changed

    def is_outside(self, width: int, height: int) -> bool:
        """True when no pixel of the box lies in a ``width`` x ``height`` image (pixels)."""
        return (self.xmax < -0.5 or self.ymax < -0.5 or self.xmin > width - 0.5
                or self.ymin > height - 0.5)
