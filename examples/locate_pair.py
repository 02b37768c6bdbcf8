"""Locate the trunks of one stereo pair with the Python API.

    python examples/locate_pair.py                    # a simulated pair, compared with the truth
    python examples/locate_pair.py --rig rig.yaml --left L.png --right R.png --boxes L.xml \
        --mount-height-m 1.0 -o trunks.csv

With no --left, it renders one orchard pair (example rig at 640x360) into a temporary folder
(or --workdir), locates its labelled boxes and prints each trunk's distance next to the true one.

Stages used: stereoloc.io.rig.load_rig -> stereoloc.rectification.rectify (cached inside
locate_pair) -> stereoloc.localisation.locate_pair -> stereoloc.io.trunks.write_trunks.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from stereoloc import Mount
from stereoloc.errors import StereolocError
from stereoloc.io.boxes import read_boxes, write_voc
from stereoloc.io.images import read_image, write_image
from stereoloc.io.rig import load_rig, save_rig
from stereoloc.io.trunks import write_trunks
from stereoloc.localisation import locate_pair


def render_pair(folder: Path):
    """One simulated orchard pair: left.png, right.png, boxes.xml, rig.yaml, truth.csv; returns
    the labelled trunks' truth (in the order of the boxes)."""
    from stereoloc.io.simfiles import write_truth_csv
    from stereoloc.sim import CameraPose, OrchardParams, example_rig, orchard_scene, render_pair

    rig = example_rig().scaled((640, 360))
    pair = render_pair(rig, orchard_scene(OrchardParams(), seed=3), CameraPose(height_m=1.0), seed=3)
    write_image(folder / "left.png", pair.left)
    write_image(folder / "right.png", pair.right)
    write_voc(folder / "boxes.xml", pair.labelled_boxes(), image_path=folder / "left.png",
              image_size=rig.image_size)
    save_rig(pair.rig, folder / "rig.yaml")            # the true rig, with the mount of the pose
    write_truth_csv(folder / "truth.csv", pair.truth)  # every trunk; labelled = 1 for the boxed ones
    print(f"rendered an orchard pair with {len(pair.labelled_boxes())} labelled trunks into {folder}/")
    return pair.labelled_truth()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rig")
    ap.add_argument("--left")
    ap.add_argument("--right")
    ap.add_argument("--boxes", help="VOC .xml, YOLO .txt, COCO .json or CSV boxes of the left image")
    ap.add_argument("--mount-height-m", type=float, help="left optical centre above the ground "
                    "(default: the rig file's mount)")
    ap.add_argument("--method", default="match", help="match (default), band, band-roi or naive")
    ap.add_argument("--workdir", help="folder for the rendered pair and outputs (default: temporary)")
    ap.add_argument("-o", "--output", help="trunk table (default: WORKDIR/trunks.csv)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="stereoloc-locate-") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        truth = None
        if args.left is None:
            truth = render_pair(work)
            rig_path, left_path, right_path, boxes_path = (work / n for n in
                                                           ("rig.yaml", "left.png", "right.png", "boxes.xml"))
        else:
            rig_path, left_path, right_path, boxes_path = args.rig, args.left, args.right, args.boxes

        rig = load_rig(rig_path)
        left, right = read_image(left_path), read_image(right_path)
        boxes = read_boxes(boxes_path, image_size=(left.shape[1], left.shape[0]))
        mount = Mount(args.mount_height_m, 0.0, 0.0) if args.mount_height_m else None
        fixes = locate_pair(rig, left, right, boxes, method=args.method, mount=mount,
                            image_name=Path(left_path).name)

        print(" box  status     distance_m  +-sigma    x_m     z_m   diameter_m  flags" +
              ("  true distance_m" if truth else ""))
        # the rendered boxes.xml lists the labelled trunks in the order of labelled_truth()
        true_of = dict(enumerate(truth)) if truth else {}
        for f in fixes:
            line = (f"{f.det_id:4d}  {f.status:9s} {f.distance_m:9.3f}  {f.sigma_distance_m:7.3f} "
                    f"{f.x_m:7.3f} {f.z_m:7.3f} {f.diameter_m:9.3f}  {f.flags or '-'}")
            t = true_of.get(f.det_id)
            if t is not None:
                line += f"  {t.distance_m:12.3f}"
            print(line)
        ok = [f for f in fixes if f.ok]
        print(f"{len(ok)} of {len(fixes)} trunks ok; statuses other than ok keep their row with NaN")
        if truth:
            errs = [abs(f.distance_m - true_of[f.det_id].distance_m) for f in fixes if f.ok]
            if errs:
                print(f"mean |distance error| {sum(errs) / len(errs):.3f} m over {len(errs)} trunks, "
                      f"max {max(errs):.3f} m")
        out = Path(args.output) if args.output else work / "trunks.csv"
        write_trunks(out, fixes)
        print(f"wrote {out} ({len(fixes)} trunks)")
    if not args.workdir and not (args.left and args.output):
        print("(the temporary folder is removed on exit; give --workdir DIR to keep the files)")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StereolocError as e:
        print(f"locate_pair.py: error: {e}", file=sys.stderr)
        sys.exit(2)
