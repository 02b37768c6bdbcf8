"""``stereoloc extract``: stereo pairs out of a ROS 1 / ROS 2 bag into a flat folder of PNGs."""
from __future__ import annotations

import argparse
import re
import sys

HELP = "write the stereo pairs of a ROS 1 / ROS 2 bag as PNG pairs with their timestamps"

DESCRIPTION = """\
Read the left and right image topics of a bag (sensor_msgs/Image, raw, or
sensor_msgs/CompressedImage), pair the frames one-to-one by their header stamps within
--max-skew-ms, and write each pair as DIR/000000_left.png, DIR/000000_right.png, ... in time
order (lossless PNG with the source's channels and depth, pixel-identical to the messages'
images; rgb8 is stored in OpenCV's BGR order like every other image stereoloc writes) and
DIR/timestamps.csv (index,left_stamp_ns,right_stamp_ns). A frame without a partner within the
tolerance is left out and counted. 'locate', 'map' and the pair finder read DIR as it is."""

EPILOG = """\
Example:
  stereoloc extract --bag drive.bag --left-topic /stereo/left/image_raw \\
      --right-topic /stereo/right/image_raw -o drive-pairs
  stereoloc extract --bag drive_ros2/ --left-topic /left/compressed --right-topic /right/compressed \\
      --max-skew-ms 5 -o drive-pairs"""

_FRAME = re.compile(r"^\d{6,}_(left|right)\.png$")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("extract", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", required=True, metavar="BAG",
                   help="a ROS 1 .bag file (or a folder of the parts of a split recording), or a ROS 2 "
                        "bag folder (or its .db3/.mcap file)")
    p.add_argument("--left-topic", required=True, metavar="TOPIC", help="the left camera's image topic")
    p.add_argument("--right-topic", required=True, metavar="TOPIC", help="the right camera's image topic")
    p.add_argument("--max-skew-ms", type=float, default=10.0, metavar="MS",
                   help="largest difference of the header stamps of a pair (default: 10)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder to write the pairs into")
    p.add_argument("--overwrite", action="store_true",
                   help="allow a folder that already holds extracted frames (they are replaced)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from pathlib import Path

    from ..errors import FileFormatError, ValidationError
    from ..io.atomic import write_bytes_atomic, write_text_atomic
    from ..io.bags import iter_bag_pairs, scan_bag

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ValidationError("exists and is not a folder", field=f"-o {out}")
    old = sorted(f.name for f in out.iterdir() if _FRAME.match(f.name)) if out.is_dir() else []
    if old and not args.overwrite:
        raise ValidationError(f"already holds {len(old)} extracted frames ({old[0]}, ...); "
                              "give --overwrite or another folder", field=f"-o {out}")
    pairing = scan_bag(args.bag, args.left_topic, args.right_topic, max_skew_ms=args.max_skew_ms)
    import cv2

    progress = None
    if not args.no_progress and sys.stderr.isatty():
        from tqdm import tqdm

        progress = tqdm(total=pairing.n_pairs, unit="pair", desc="extract", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["index,left_stamp_ns,right_stamp_ns"]
    written: set[str] = set()

    def encode(img):
        # Level 1 with run-length matching: measured ~2x faster than the default level 3 on
        # 1280x720 photos, files within 10 % (zlib; lossless either way).
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1,
                                             cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE])
        return buf.tobytes() if ok else None

    from concurrent.futures import ThreadPoolExecutor

    # imencode releases the GIL: the left and right images of a pair are encoded side by side.
    with ThreadPoolExecutor(max_workers=2) as pool:
        for pair in iter_bag_pairs(args.bag, args.left_topic, args.right_topic, pairing=pairing):
            encoded = list(pool.map(encode, (pair.left, pair.right)))
            for side, img, data in zip(("left", "right"), (pair.left, pair.right), encoded):
                name = f"{pair.name}_{side}.png"
                if data is None:
                    raise FileFormatError(f"could not encode a {img.dtype} image of shape {img.shape} "
                                          "as PNG", source=out / name)
                write_bytes_atomic(out / name, data)
                written.add(name)
            rows.append(f"{pair.index},{pair.left_stamp_ns},{pair.right_stamp_ns}")
            if progress is not None:
                progress.update(1)
    if progress is not None:
        progress.close()
    # Frames of an earlier, longer extraction would pose as pairs of this one.
    stale = [n for n in old if n not in written]
    for n in stale:
        (out / n).unlink()
    write_text_atomic(out / "timestamps.csv", "\n".join(rows) + "\n")
    n = pairing.n_pairs
    skew = f"{args.max_skew_ms:g} ms"
    print(f"wrote {n} pairs to {out} ({n * 2} PNG files, timestamps.csv); left out "
          f"{pairing.unmatched_left} of {pairing.n_left} left and {pairing.unmatched_right} of "
          f"{pairing.n_right} right frames without a partner within {skew}"
          + (f"; {pairing.zero_stamps} messages had no header stamp (bag time used)"
             if pairing.zero_stamps else ""))
    if n == 0:
        print(f"stereoloc: warning: no pairs within {skew}: are the topics the two cameras of one "
              "rig, and their clocks in step?", file=sys.stderr)
    return 0
