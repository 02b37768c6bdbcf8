"""stereoloc extract: bag -> flat PNG pairs + timestamps.csv, found again by find_pairs."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from bagsynth import compressed_msg, frame, image_msg, typestore, write_bag
from stereoloc.io.pairs import find_pairs

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
SHAPES = {"mono8": (18, 26), "bgr8": (18, 26, 3), "rgb8": (18, 26, 3)}


def _bag(tmp_path, encoding, *, n=7, drop_left=(), drop_right=(4,), skew_ms=(0, 2, 4, 6, 8, 15, 3), ros1=False):
    ts = typestore(ros1)
    shape = SHAPES[encoding]
    msgs = []
    for k in range(n):
        t = T0 + k * 100 * MS
        tr = t + skew_ms[k] * MS
        if k not in drop_left:
            msgs.append(("/cam/left", t, image_msg(ts, frame(k, shape, 0), encoding, t, ros1=ros1)))
        if k not in drop_right:
            msgs.append(("/cam/right", tr, image_msg(ts, frame(k, shape, 1), encoding, tr, ros1=ros1)))
    msgs.sort(key=lambda m: m[1])
    return write_bag(tmp_path / ("drive.bag" if ros1 else "drive"), msgs, ros1=ros1)


def _read(path):
    import cv2

    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize("encoding", ["mono8", "bgr8", "rgb8"])
def test_extract_raw_pixel_identical_with_planted_skew_and_drops(tmp_path, cli, encoding):
    bag = _bag(tmp_path, encoding, drop_left=(1,))
    out = tmp_path / "pairs"
    code, so, se = cli("extract", "--bag", bag, "--left-topic", "/cam/left", "--right-topic",
                       "/cam/right", "-o", out)
    assert code == 0, se
    # k=1: no left (its right is left out); k=4: no right (its left is left out);
    # k=5: 15 ms skew > 10 ms (both left out).
    kept = (0, 2, 3, 6)
    assert "wrote 4 pairs" in so and "left out 2 of 6 left and 2 of 6 right frames" in so
    for i, k in enumerate(kept):
        left, right = _read(out / f"{i:06d}_left.png"), _read(out / f"{i:06d}_right.png")
        want_l, want_r = frame(k, SHAPES[encoding], 0), frame(k, SHAPES[encoding], 1)
        if encoding == "rgb8":                      # stored in OpenCV's BGR order
            want_l, want_r = want_l[:, :, ::-1], want_r[:, :, ::-1]
        assert np.array_equal(left, want_l) and np.array_equal(right, want_r)
    with open(out / "timestamps.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    skews = (0, 2, 4, 6, 8, 15, 3)
    assert [int(r["left_stamp_ns"]) for r in rows] == [T0 + k * 100 * MS for k in kept]
    assert [int(r["right_stamp_ns"]) - int(r["left_stamp_ns"]) for r in rows] == [skews[k] * MS for k in kept]
    assert not (out / "000004_left.png").exists()
    pl = find_pairs(out)
    assert len(pl) == 4 and pl.keys == ["000000", "000001", "000002", "000003"] and not pl.unpaired


def test_extract_ros1_and_wider_skew(tmp_path, cli):
    bag = _bag(tmp_path, "mono8", ros1=True)
    code, so, _ = cli("extract", "--bag", bag, "--left-topic", "/cam/left", "--right-topic", "/cam/right",
                      "--max-skew-ms", "20", "-o", tmp_path / "o")
    assert code == 0 and "wrote 6 pairs" in so and "left out 1 of 7 left and 0 of 6 right" in so


def test_extract_compressed_png_and_jpeg(tmp_path, cli):
    import cv2

    ts = typestore()
    msgs = []
    for k in range(3):
        t = T0 + k * 50 * MS
        _, png = cv2.imencode(".png", frame(k, (16, 20)))
        _, jpg = cv2.imencode(".jpg", frame(k, (16, 20, 3), 1), [cv2.IMWRITE_JPEG_QUALITY, 85])
        msgs += [("/l/compressed", t, compressed_msg(ts, png.tobytes(), "mono8; png compressed", t)),
                 ("/r/compressed", t, compressed_msg(ts, jpg.tobytes(), "jpeg", t))]
    bag = write_bag(tmp_path / "c", msgs)
    out = tmp_path / "o"
    code, so, se = cli("extract", "--bag", bag, "--left-topic", "/l/compressed", "--right-topic",
                       "/r/compressed", "-o", out)
    assert code == 0, se
    for k in range(3):
        assert np.array_equal(_read(out / f"{k:06d}_left.png"), frame(k, (16, 20)))
        _, jpg = cv2.imencode(".jpg", frame(k, (16, 20, 3), 1), [cv2.IMWRITE_JPEG_QUALITY, 85])
        assert np.array_equal(_read(out / f"{k:06d}_right.png"), cv2.imdecode(jpg, cv2.IMREAD_UNCHANGED))


def test_extract_refuses_old_frames_unless_overwrite(tmp_path, cli):
    bag = _bag(tmp_path, "mono8")
    out = tmp_path / "o"
    out.mkdir()
    (out / "000009_left.png").write_bytes(b"old")
    args = ("extract", "--bag", bag, "--left-topic", "/cam/left", "--right-topic", "/cam/right", "-o", out)
    code, _, se = cli(*args)
    assert code == 2 and "already holds 1 extracted frames" in se and len(se.strip().splitlines()) == 1
    code, so, _ = cli(*args, "--overwrite")
    assert code == 0 and not (out / "000009_left.png").exists() and (out / "000004_left.png").exists()


def test_extract_errors_are_one_line_exit_2(tmp_path, cli):
    bag = _bag(tmp_path, "mono8")
    code, _, se = cli("extract", "--bag", bag, "--left-topic", "/cam/left", "--right-topic", "/nope",
                      "-o", tmp_path / "o")
    assert code == 2 and se.startswith(f"stereoloc: error: {bag}: --right-topic: no topic '/nope'")
    assert len(se.strip().splitlines()) == 1
    junk = tmp_path / "x.bag"
    junk.write_text("junk")
    code, _, se = cli("extract", "--bag", junk, "--left-topic", "/a", "--right-topic", "/b", "-o", tmp_path / "o")
    assert code == 2 and "not a readable ROS 1 or ROS 2 bag" in se and len(se.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "png"])
def test_folder_to_bag_to_folder_is_identical(tmp_path, cli, compressed):
    # What makes 'map --bag' equal to 'map --pairs': the pairs a bag gives back are the images
    # it was recorded from, in the same order.
    import cv2

    from bagsynth import bag_from_pairs

    src = tmp_path / "src"
    src.mkdir()
    for k in range(5):
        for side in (0, 1):
            img = frame(k, (30, 40, 3) if k % 2 else (30, 40), side)
            cv2.imwrite(str(src / f"view{k + 1}_{'left' if side == 0 else 'right'}.png"), img)
    pairs = find_pairs(src)
    bag = bag_from_pairs(pairs.pairs, tmp_path / "rec", compressed=compressed)
    out = tmp_path / "out"
    code, so, se = cli("extract", "--bag", bag, "--left-topic", "/stereo/left/image_raw", "--right-topic",
                       "/stereo/right/image_raw", "-o", out)
    assert code == 0, se
    back = find_pairs(out)
    assert len(back) == len(pairs) == 5
    for (a_l, a_r), (b_l, b_r) in zip(pairs.pairs, back.pairs):
        for a, b in ((a_l, b_l), (a_r, b_r)):
            assert np.array_equal(_read(a), _read(b))


def test_bgr8_pairs_equal_read_image_of_the_extracted_pngs(tmp_path, cli):
    # iter_bag_pairs(..., bgr8=True) feeds a stage the pixels read_image reads from the folder.
    from stereoloc.io.bags import iter_bag_pairs, to_bgr8
    from stereoloc.io.images import read_image

    ts = typestore()
    imgs = {"mono8": frame(0, (10, 12)), "mono16": frame(1, (10, 12), 0, np.uint16),
            "bgra8": frame(2, (10, 12, 4)), "rgb8": frame(3, (10, 12, 3)), "bgr16": frame(4, (10, 12, 3), 0, np.uint16)}
    msgs = []
    for k, (enc, img) in enumerate(imgs.items()):
        t = T0 + k * 100 * MS
        msgs += [("/l", t, image_msg(ts, img, enc, t)), ("/r", t, image_msg(ts, img, enc, t))]
    bag = write_bag(tmp_path / "b", msgs)
    assert cli("extract", "--bag", bag, "--left-topic", "/l", "--right-topic", "/r", "-o", tmp_path / "o")[0] == 0
    for p in iter_bag_pairs(bag, "/l", "/r", bgr8=True):
        png = tmp_path / "o" / f"{p.name}_left.png"
        assert p.left.shape[2] == 3 and p.left.dtype == np.uint8
        assert np.array_equal(p.left, read_image(png)), png
        assert np.array_equal(to_bgr8(_read(png)), read_image(png))
    from stereoloc.errors import ValidationError

    with pytest.raises(ValidationError, match="uint8 or uint16"):
        to_bgr8(np.zeros((2, 2), np.float32))


def test_no_pairs_within_the_tolerance_warns(tmp_path, cli):
    bag = _bag(tmp_path, "mono8", skew_ms=(50,) * 7, drop_right=())
    code, so, se = cli("extract", "--bag", bag, "--left-topic", "/cam/left", "--right-topic", "/cam/right",
                       "-o", tmp_path / "o")
    assert code == 0 and "wrote 0 pairs" in so and "left out 7 of 7 left and 7 of 7 right" in so
    assert "warning: no pairs within 10 ms" in se
    assert (tmp_path / "o" / "timestamps.csv").read_text() == "index,left_stamp_ns,right_stamp_ns\n"
