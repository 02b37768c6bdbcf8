"""Writing the simulator's outputs: orchard pairs, calibration views, sequences.

Layouts (every file written atomically)::

    orchard DIR/   left.png right.png truth.csv boxes.xml boxes.txt depth_left.npy rig.yaml
    calib DIR/     left01.png right01.png ... corners.csv board_poses.csv rig.yaml board.yaml
                   [look.json]
    sequence DIR/  poses.csv rig.yaml frames/0000/<orchard layout> frames/0001/...

``truth.csv`` has exactly the columns of :data:`stereoloc.sim.TRUTH_COLUMNS`; NaN (no box,
trunk out of the frame) is an empty cell. ``boxes.xml`` (Pascal VOC, LabelImg style) and
``boxes.txt`` (YOLO) hold the labelled trunks only.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_path, write_text_atomic
from .images import write_image

__all__ = ["truth_csv_text", "write_truth_csv", "write_orchard", "write_calib", "write_sequence",
           "write_poses_csv", "POSES_COLUMNS"]

POSES_COLUMNS = ("frame", "time_s", "height_m", "pitch_deg", "roll_deg", "yaw_deg", "offset_m", "forward_m")


def _cell(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if math.isnan(v):
        return ""
    if v.is_integer() and abs(v) < 1e9:
        return str(int(v))
    return f"{v:.6f}"


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r[c]) for c in columns])
    return buf.getvalue()


def truth_csv_text(truth) -> str:
    """``truth.csv`` content for a sequence of :class:`~stereoloc.sim.RenderedTrunk`."""
    from ..sim.orchard import TRUTH_COLUMNS

    return _csv_text(TRUTH_COLUMNS, [t.as_row() for t in truth])


def write_truth_csv(path: str | os.PathLike, truth) -> Path:
    return write_text_atomic(path, truth_csv_text(truth))


def _save_npy(path: Path, array: np.ndarray) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)
    return path


def write_orchard(pair, outdir: str | os.PathLike) -> list[Path]:
    """Write a :class:`~stereoloc.sim.RenderedPair` into ``outdir``; returns the paths written."""
    from .boxes import write_voc, write_yolo
    from .rig import save_rig

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    size = pair.rig.image_size
    boxes = pair.labelled_boxes()
    paths = [write_image(out / "left.png", pair.left), write_image(out / "right.png", pair.right),
             write_truth_csv(out / "truth.csv", pair.truth),
             write_voc(out / "boxes.xml", boxes, image_path=out / "left.png", image_size=size),
             write_yolo(out / "boxes.txt", boxes, image_size=size),
             _save_npy(out / "depth_left.npy", pair.depth_left.astype(np.float32)),
             save_rig(pair.rig, out / "rig.yaml", note="true rig of a stereoloc simulation")]
    return [Path(p) for p in paths]


def write_calib(views, rig, board, outdir: str | os.PathLike, look=None) -> list[Path]:
    """Write calibration views: ``leftNN.png``/``rightNN.png``, the true corners
    (``corners.csv``: view, side, id, u_px, v_px; empty where out of frame), the board poses
    (``board_poses.csv``: view and the 4x4 ``T_left_board`` row-major), the true rig and the board;
    with a ``look`` (:class:`~stereoloc.sim.calib.CalibLook`) also ``look.json``, its fields (the
    bow of the board among them: the truth a flatness check is judged against)."""
    from .boardfiles import save_board
    from .rig import save_rig

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    width = max(2, len(str(len(views))))
    corner_rows, pose_rows = [], []
    for i, v in enumerate(views, start=1):
        tag = f"{i:0{width}d}"
        if v.left is not None:
            paths.append(write_image(out / f"left{tag}.png", v.left))
            paths.append(write_image(out / f"right{tag}.png", v.right))
        for side, c in (("left", v.corners_left), ("right", v.corners_right)):
            for k, (u, vv) in zip(v.ids, c):
                corner_rows.append({"view": tag, "side": side, "id": int(k), "u_px": u, "v_px": vv})
        row = {"view": tag}
        row.update({f"T{r}{c}": v.T_left_board[r, c] for r in range(4) for c in range(4)})
        pose_rows.append(row)
    paths.append(write_text_atomic(out / "corners.csv", _csv_text(("view", "side", "id", "u_px", "v_px"),
                                                                  corner_rows)))
    paths.append(write_text_atomic(out / "board_poses.csv",
                                   _csv_text(["view"] + [f"T{r}{c}" for r in range(4) for c in range(4)],
                                             pose_rows)))
    paths.append(save_rig(rig, out / "rig.yaml", note="true rig of a stereoloc simulation"))
    paths.append(save_board(board, out / "board.yaml"))
    if look is not None:
        paths.append(write_text_atomic(out / "look.json", json.dumps(dataclasses.asdict(look), indent=2) + "\n"))
    return [Path(p) for p in paths]


def write_poses_csv(path: str | os.PathLike, poses) -> Path:
    rows = [{"frame": p.frame, "time_s": p.time_s, "height_m": p.pose.height_m, "pitch_deg": p.pose.pitch_deg,
             "roll_deg": p.pose.roll_deg, "yaw_deg": p.pose.yaw_deg, "offset_m": p.pose.offset_m,
             "forward_m": p.pose.forward_m} for p in poses]
    return write_text_atomic(path, _csv_text(POSES_COLUMNS, rows))


def write_sequence(seq, outdir: str | os.PathLike) -> list[Path]:
    """Write a :class:`~stereoloc.sim.RenderedSequence`: ``poses.csv``, ``rig.yaml`` (the
    rig with the first frame's mount) and one orchard folder per frame in ``frames/NNNN``."""
    from .rig import save_rig

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_poses_csv(out / "poses.csv", seq.poses)]
    if len(seq):
        paths.append(save_rig(seq[0].rig, out / "rig.yaml", note="true rig of a stereoloc simulation"))
    width = max(4, len(str(len(seq))))
    for fp, pair in zip(seq.poses, seq):
        paths += write_orchard(pair, out / "frames" / f"{fp.frame:0{width}d}")
    return paths
