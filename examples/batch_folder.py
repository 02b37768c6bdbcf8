"""Locate the trunks of every pair in a folder with the Python API (what `locate --pairs` does).

    python examples/batch_folder.py                   # renders 3 simulated positions first
    python examples/batch_folder.py FIELD --rig rig.yaml --mount-height-m 1.0

FIELD holds pairs/ (pos1_left.png, pos1_right.png, ... paired by name as `stereoloc calibrate`
pairs them) and boxes/ (one box file per left image, named after its stem: pos1_left.xml).
With no FIELD, it renders three orchard positions (example rig at 640x360) into a temporary
folder (or --workdir) in that layout. A pair that fails (unreadable image, no box file) is
reported and the others are still processed; a trunk without depth keeps its row with a status.

Stages used: stereoloc.io.pairs.find_pairs, stereoloc.io.boxes.read_boxes,
stereoloc.rectification.rectify (once), stereoloc.localisation.locate_pair,
stereoloc.io.trunks.write_trunks.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

from stereoloc import Mount
from stereoloc.errors import StereolocError
from stereoloc.io.boxes import read_boxes, write_voc
from stereoloc.io.images import read_image, write_image
from stereoloc.io.pairs import find_pairs
from stereoloc.io.rig import load_rig, save_rig
from stereoloc.io.trunks import write_trunks
from stereoloc.localisation import locate_pair
from stereoloc.rectification import rectify

BOX_SUFFIXES = (".xml", ".txt", ".json", ".csv")


def render_field(field: Path, n_positions: int = 3) -> Path:
    """pairs/posN_left.png, pairs/posN_right.png, boxes/posN_left.xml and the true rig.yaml."""
    from stereoloc.sim import CameraPose, OrchardParams, example_rig, orchard_scene, render_pair

    rig = example_rig().scaled((640, 360))
    for k in range(1, n_positions + 1):
        pose = CameraPose(height_m=1.0, yaw_deg=2.0 * (k - 2), offset_m=0.1 * (k - 2))
        pair = render_pair(rig, orchard_scene(OrchardParams(), seed=10 + k), pose, seed=k)
        left = field / "pairs" / f"pos{k}_left.png"
        write_image(left, pair.left)
        write_image(field / "pairs" / f"pos{k}_right.png", pair.right)
        write_voc(field / "boxes" / f"pos{k}_left.xml", pair.labelled_boxes(), image_path=left,
                  image_size=rig.image_size)
    save_rig(rig.replace(mount=Mount(1.0, 0.0, 0.0)), field / "rig.yaml")
    print(f"rendered {n_positions} positions into {field}/pairs and {field}/boxes")
    return field / "rig.yaml"


def box_file_for(boxes_dir: Path, stem: str) -> Path:
    for suffix in BOX_SUFFIXES:
        p = boxes_dir / f"{stem}{suffix}"
        if p.is_file():
            return p
    raise StereolocError(f"no box file named {stem}.xml/.txt/.json/.csv", source=boxes_dir)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("field", nargs="?", help="folder with pairs/ and boxes/ (default: render one)")
    ap.add_argument("--rig", help="rig file (default: FIELD/rig.yaml)")
    ap.add_argument("--mount-height-m", type=float, help="left optical centre above the ground")
    ap.add_argument("--workdir", help="folder for the rendered field (default: temporary)")
    ap.add_argument("-o", "--output", help="trunk table (default: FIELD/trunks.csv)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="stereoloc-batch-") as tmp:
        if args.field:
            field = Path(args.field)
            rig_path = Path(args.rig) if args.rig else field / "rig.yaml"
        else:
            field = Path(args.workdir or tmp) / "field"
            rig_path = render_field(field)
        rig = load_rig(rig_path)
        mount = Mount(args.mount_height_m, 0.0, 0.0) if args.mount_height_m else None
        rect = rectify(rig)                      # maps computed once for all pairs

        found = find_pairs(field / "pairs")
        for lonely in found.unpaired:
            print(f"note: {lonely.name}: no partner image; skipped")
        fixes, failed = [], []
        for left_path, right_path in found.pairs:
            try:
                left, right = read_image(left_path), read_image(right_path)
                boxes = read_boxes(box_file_for(field / "boxes", left_path.stem),
                                   image_size=(left.shape[1], left.shape[0]))
                these = locate_pair(rig, left, right, boxes, rect=rect, mount=mount,
                                    image_name=left_path.name)
            except StereolocError as e:          # one bad pair: report it, go on
                failed.append(left_path.name)
                print(f"pair failed: {left_path.name}: {e}")
                continue
            counts = Counter(f.status for f in these)
            print(f"{left_path.name}: {len(these)} boxes, " +
                  ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
            fixes += these

        out = Path(args.output) if args.output else field / "trunks.csv"
        write_trunks(out, fixes)
        n_ok = sum(f.ok for f in fixes)
        print(f"wrote {out} ({len(fixes)} trunks, {n_ok} ok, from "
              f"{len(found.pairs) - len(failed)} of {len(found.pairs)} pairs)")
    if not args.workdir and not args.field:
        print("(the temporary folder is removed on exit; give --workdir DIR to keep the files)")
    return 1 if failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StereolocError as e:
        print(f"batch_folder.py: error: {e}", file=sys.stderr)
        sys.exit(2)
