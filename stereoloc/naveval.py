"""Navigation lines against hand-marked root points: the seed's accuracy check.

The seed counts a row line as extracted correctly when it deviates by less than
:data:`SEED_CRITERION_DEG` from the line through root points marked by hand in the image.
:func:`compare_with_marked` makes that check for the two rows and their centre line; the
image lines come from :func:`stereoloc.navline.navline_image`, or from a ground result through
:func:`stereoloc.navline.image_rows`.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from .lines import Line2D, bisector, deviation_deg, fit_line

__all__ = ["SEED_CRITERION_DEG", "compare_with_marked"]

#: The seed's criterion: a row line is extracted correctly when it deviates by less than 4
#: degrees from the line through hand-marked points.
SEED_CRITERION_DEG = 4.0


def compare_with_marked(rows: Mapping[str, Line2D | None],
                        marked: Mapping[str, np.ndarray]) -> dict:
    """Image row lines against lines through hand-marked root points (the seed's check).

    Parameters
    ----------
    rows : {"left": Line2D or None, "right": Line2D or None}
        Image row lines (a :class:`NavLine`'s rows, or :func:`image_rows`).
    marked : {"left": (N, 2) float, "right": (M, 2) float}
        Hand-marked root points ``(u_px, v_px)`` per row.

    Returns
    -------
    dict
        JSON-ready: per side ``status``, ``deviation_deg`` and ``correct`` (below
        :data:`SEED_CRITERION_DEG`), the centre lines' deviation when both sides have lines,
        and ``all_correct``.
    """
    out = {"criterion_deg": SEED_CRITERION_DEG}
    truth_lines = {}
    for side in ("left", "right"):
        pts = marked.get(side)
        tl = fit_line(pts, frame="image") if pts is not None and len(pts) >= 2 else None
        truth_lines[side] = tl
        line = rows.get(side)
        if tl is None:
            out[side] = {"status": "too_few_marked_points", "deviation_deg": None, "correct": None}
        elif line is None:
            out[side] = {"status": "no_row_line", "deviation_deg": None, "correct": False}
        else:
            dev = deviation_deg(line, tl)
            out[side] = {"status": "ok", "deviation_deg": dev,
                         "correct": bool(dev < SEED_CRITERION_DEG),
                         "marked_line": tl.to_dict()}
    if all(truth_lines[s] is not None and rows.get(s) is not None for s in ("left", "right")):
        c_alg = bisector(rows["left"], rows["right"])
        c_true = bisector(truth_lines["left"], truth_lines["right"])
        out["centre"] = {"deviation_deg": deviation_deg(c_alg, c_true),
                         "marked_line": c_true.to_dict()}
    vals = [out[s]["correct"] for s in ("left", "right") if out[s]["correct"] is not None]
    out["all_correct"] = bool(vals) and all(vals)
    return out
