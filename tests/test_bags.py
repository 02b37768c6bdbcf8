"""stereoloc.io.bags: stamp pairing (planted drops, ties, drift) and reading ROS 1 / ROS 2 bags."""
from __future__ import annotations

import numpy as np
import pytest

from bagsynth import compressed_msg, frame, image_msg, typestore, write_bag
from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.io.bags import iter_bag_pairs, pair_stamps, scan_bag

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000


# -- pair_stamps ---------------------------------------------------------------------------------
def test_pair_stamps_identical_and_dropped():
    left = [T0 + k * 33 * MS for k in range(10)]
    right = [t for k, t in enumerate(left) if k not in (3, 7)]          # two right frames dropped
    pairs, ul, ur = pair_stamps(left, right, 10 * MS)
    assert len(pairs) == 8 and ul == [3, 7] and ur == []
    assert all(left[i] == right[j] for i, j in pairs)


def test_pair_stamps_drift_within_and_beyond_the_gate():
    # The right clock drifts 1 ms per frame: frames 0..10 pair (skew <= 10 ms), 11.. do not.
    left = [T0 + k * 50 * MS for k in range(15)]
    right = [T0 + k * 50 * MS + k * MS for k in range(15)]
    pairs, ul, ur = pair_stamps(left, right, 10 * MS)
    assert pairs == [(k, k) for k in range(11)]
    assert ul == list(range(11, 15)) and ur == list(range(11, 15))


def test_pair_stamps_unordered_input_and_one_to_one():
    left = [T0 + 66 * MS, T0, T0 + 33 * MS]
    right = [T0 + 34 * MS, T0 + 1 * MS, T0 + 2 * MS, T0 + 65 * MS]     # two rights near left T0
    pairs, ul, ur = pair_stamps(left, right, 10 * MS)
    assert pairs == [(1, 1), (2, 0), (0, 3)]                          # sorted by left stamp
    assert ul == [] and ur == [2]


def test_pair_stamps_tie_goes_to_the_earlier_frame():
    left = [T0]
    right = [T0 - 5 * MS, T0 + 5 * MS]
    pairs, ul, ur = pair_stamps(left, right, 10 * MS)
    assert pairs == [(0, 0)] and ur == [1]


def test_pair_stamps_most_pairs_beats_greedy_nearest():
    # The nearest partner of l0 is r1, but taking it would strand l1 and r0: the optimal
    # one-to-one pairing takes (l0, r0) and (l1, r1).
    left = [T0, T0 + 8 * MS]
    right = [T0 - 6 * MS, T0 + 3 * MS]
    pairs, ul, ur = pair_stamps(left, right, 6 * MS)
    assert pairs == [(0, 0), (1, 1)] and ul == [] and ur == []


def test_pair_stamps_long_chain_is_cut_but_pairs_all():
    # A tolerance wider than the frame spacing chains all frames into one cluster.
    left = [T0 + k * 5 * MS for k in range(1000)]
    right = [t + 2 * MS for t in left]
    pairs, ul, ur = pair_stamps(left, right, 10 * MS)
    assert len(pairs) >= 998 and all(abs(left[i] - right[j]) <= 10 * MS for i, j in pairs)
    # Cut at the widest gaps (3 ms between a right frame and the next left one), no pair is lost.
    assert pairs == [(k, k) for k in range(1000)]


def test_pair_stamps_rejects_negative_gate():
    with pytest.raises(ValidationError, match="max_skew"):
        pair_stamps([0], [0], -1)


# -- reading bags --------------------------------------------------------------------------------
def _raw_stereo(ts, n, encoding, shape, *, ros1=False, skew_ms=0.0, drop_right=(), dtype=np.uint8,
                log_jitter=False, pad=0):
    msgs = []
    for k in range(n):
        t = T0 + k * 100 * MS
        msgs.append(("/left", t + (5 * MS if log_jitter and k % 2 else 0),
                     image_msg(ts, frame(k, shape, 0, dtype), encoding, t, ros1=ros1, pad=pad)))
        if k not in drop_right:
            tr = t + int(skew_ms * MS)
            msgs.append(("/right", tr, image_msg(ts, frame(k, shape, 1, dtype), encoding, tr, ros1=ros1,
                                                 pad=pad)))
    msgs.sort(key=lambda m: m[1])
    return msgs


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2", "ros1"])
@pytest.mark.parametrize("encoding,shape", [("mono8", (20, 30)), ("bgr8", (20, 30, 3))])
def test_raw_bag_pairs_pixel_identical(tmp_path, ros1, encoding, shape):
    ts = typestore(ros1)
    bag = write_bag(tmp_path / ("b.bag" if ros1 else "b"),
                    _raw_stereo(ts, 6, encoding, shape, ros1=ros1, skew_ms=3, drop_right=(2,), pad=3),
                    ros1=ros1)
    pairing = scan_bag(bag, "/left", "/right")
    assert (pairing.n_pairs, pairing.unmatched_left, pairing.unmatched_right) == (5, 1, 0)
    got = list(iter_bag_pairs(bag, "/left", "/right", pairing=pairing))
    assert [p.index for p in got] == list(range(5)) and got[0].name == "000000"
    for p, k in zip(got, (0, 1, 3, 4, 5)):
        assert np.array_equal(p.left, frame(k, shape, 0)) and np.array_equal(p.right, frame(k, shape, 1))
        assert p.left_stamp_ns == T0 + k * 100 * MS and p.right_stamp_ns == p.left_stamp_ns + 3 * MS


def test_rgb8_becomes_bgr_and_mono16_keeps_depth(tmp_path):
    ts = typestore()
    rgb = frame(0, (10, 12, 3))
    m16 = frame(1, (10, 12), 0, np.uint16)
    msgs = [("/left", T0, image_msg(ts, rgb, "rgb8", T0)), ("/right", T0, image_msg(ts, m16, "mono16", T0))]
    bag = write_bag(tmp_path / "b", msgs)
    (p,) = iter_bag_pairs(bag, "/left", "/right")
    assert np.array_equal(p.left, rgb[:, :, ::-1])
    assert p.right.dtype == np.uint16 and np.array_equal(p.right, m16)


def test_bayer_is_demosaiced_like_opencv(tmp_path):
    import cv2

    ts = typestore()
    mosaic = frame(0, (16, 16))
    msgs = [("/l", T0, image_msg(ts, mosaic, "bayer_rggb8", T0)), ("/r", T0, image_msg(ts, mosaic, "mono8", T0))]
    (p,) = iter_bag_pairs(write_bag(tmp_path / "b", msgs), "/l", "/r")
    assert p.left.shape == (16, 16, 3)
    assert np.array_equal(p.left, cv2.cvtColor(mosaic, cv2.COLOR_BayerBG2BGR))


@pytest.mark.parametrize("ros1", [False, True], ids=["ros2", "ros1"])
def test_compressed_png_exact_and_jpeg_decoded(tmp_path, ros1):
    import cv2

    ts = typestore(ros1)
    msgs = []
    for k in range(4):
        t = T0 + k * 100 * MS
        ok, png = cv2.imencode(".png", frame(k, (20, 24, 3)))
        ok2, jpg = cv2.imencode(".jpg", frame(k, (20, 24, 3), 1), [cv2.IMWRITE_JPEG_QUALITY, 90])
        msgs += [("/l", t, compressed_msg(ts, png.tobytes(), "png", t, ros1=ros1)),
                 ("/r", t + MS, compressed_msg(ts, jpg.tobytes(), "bgr8; jpeg compressed bgr8", t + MS, ros1=ros1))]
    bag = write_bag(tmp_path / ("b.bag" if ros1 else "b"), msgs, ros1=ros1)
    got = list(iter_bag_pairs(bag, "/l", "/r", max_skew_ms=2))
    assert len(got) == 4
    for k, p in enumerate(got):
        assert np.array_equal(p.left, frame(k, (20, 24, 3)))
        _, jpg = cv2.imencode(".jpg", frame(k, (20, 24, 3), 1), [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert np.array_equal(p.right, cv2.imdecode(jpg, cv2.IMREAD_UNCHANGED))


def test_header_order_not_bag_order(tmp_path):
    # Left messages arrive late in the bag (log time jitter): pairs still come out in stamp order.
    ts = typestore()
    bag = write_bag(tmp_path / "b", _raw_stereo(ts, 6, "mono8", (8, 8), log_jitter=True))
    got = list(iter_bag_pairs(bag, "/left", "/right"))
    assert [p.left_stamp_ns for p in got] == sorted(p.left_stamp_ns for p in got)
    assert all(np.array_equal(p.left, frame(k, (8, 8), 0)) for k, p in enumerate(got))


def test_missing_topic_names_bag_and_topics(tmp_path):
    ts = typestore()
    bag = write_bag(tmp_path / "b", _raw_stereo(ts, 2, "mono8", (8, 8)))
    with pytest.raises(FileFormatError) as e:
        scan_bag(bag, "/left", "/cam/right")
    msg = str(e.value)
    assert str(bag) in msg and "/cam/right" in msg and "/left, /right" in msg and "\n" not in msg


def test_unknown_encoding_names_topic(tmp_path):
    ts = typestore()
    img = np.zeros((4, 4), np.float32)
    msgs = [("/l", T0, image_msg(ts, img, "32FC1", T0)), ("/r", T0, image_msg(ts, img, "32FC1", T0))]
    bag = write_bag(tmp_path / "b", msgs)
    with pytest.raises(FileFormatError, match=r"topic /l: unknown image encoding '32FC1'"):
        list(iter_bag_pairs(bag, "/l", "/r"))


def test_not_a_bag_and_wrong_type(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(FileFormatError, match="not a readable ROS 1 or ROS 2 bag"):
        scan_bag(junk, "/l", "/r")
    with pytest.raises(FileFormatError, match="no such bag"):
        scan_bag(tmp_path / "nothing.bag", "/l", "/r")
    (tmp_path / "empty").mkdir()                       # a folder without metadata.yaml
    with pytest.raises(FileFormatError, match=r"empty: neither a ROS 2 bag \(no metadata.yaml\) nor a folder"):
        scan_bag(tmp_path / "empty", "/l", "/r")
    ts = typestore()
    s = ts.types["std_msgs/msg/String"](data="x")
    bag = write_bag(tmp_path / "b", [("/l", T0, s), ("/r", T0, s)])
    with pytest.raises(FileFormatError, match="carries std_msgs/msg/String"):
        scan_bag(bag, "/l", "/r")


def test_same_topic_and_bad_skew_rejected(tmp_path):
    with pytest.raises(ValidationError, match="same topic"):
        scan_bag(tmp_path, "/l", "/l")
    with pytest.raises(ValidationError, match="max-skew-ms"):
        scan_bag(tmp_path, "/l", "/r", max_skew_ms=-1)


def test_zero_header_stamp_falls_back_to_bag_time(tmp_path):
    ts = typestore()
    img = frame(0, (6, 8))
    msgs = [("/l", T0 + 5 * MS, image_msg(ts, img, "mono8", 0)), ("/r", T0 + 7 * MS, image_msg(ts, img, "mono8", 0))]
    pairing = scan_bag(write_bag(tmp_path / "b", msgs), "/l", "/r")
    assert pairing.zero_stamps == 2 and pairing.n_pairs == 1
    assert pairing.left_stamps_ns == (T0 + 5 * MS,) and pairing.right_stamps_ns == (T0 + 7 * MS,)


def test_big_endian_16_bit_and_ros2_db3_path(tmp_path):
    ts = typestore()
    img = frame(3, (5, 7), 0, np.uint16)
    be = img.astype(">u2")
    msg = ts.types["sensor_msgs/msg/Image"](header=image_msg(ts, img, "mono16", T0).header, height=5, width=7,
                                            encoding="16UC1", is_bigendian=1, step=14,
                                            data=np.frombuffer(be.tobytes(), np.uint8).copy())
    bag = write_bag(tmp_path / "b", [("/l", T0, msg), ("/r", T0, msg)])
    db3 = next(bag.glob("*.db3"))
    (p,) = iter_bag_pairs(db3, "/l", "/r")
    assert p.left.dtype == np.uint16 and np.array_equal(p.left, img)


def test_bad_messages_are_file_errors(tmp_path):
    from stereoloc.io.bags import image_from_msg

    ts = typestore()
    short = image_msg(ts, frame(0, (6, 8)), "mono8", T0)
    short = type(short)(header=short.header, height=7, width=8, encoding="mono8", is_bigendian=0, step=8,
                        data=short.data)
    with pytest.raises(FileFormatError, match=r"topic /l: 7x8 mono8 image does not fit its 48 bytes"):
        image_from_msg(short, "sensor_msgs/msg/Image", source="b", topic="/l")
    depth = compressed_msg(ts, b"\x00" * 20, "16UC1; compressedDepth png", T0)
    with pytest.raises(FileFormatError, match="compressedDepth images are not supported"):
        image_from_msg(depth, "sensor_msgs/msg/CompressedImage", source="b", topic="/d")
    junk = compressed_msg(ts, b"definitely not a jpeg", "jpeg", T0)
    with pytest.raises(FileFormatError, match=r"b: topic /c: cannot decode a compressed image \(format 'jpeg'\)"):
        image_from_msg(junk, "sensor_msgs/msg/CompressedImage", source="b", topic="/c")


def test_split_ros1_recording_read_as_one(tmp_path):
    # rosbag record --split: run_0.bag, run_1.bag, ... in a folder; a pair may straddle two parts.
    ts = typestore(True)
    parts = tmp_path / "run"
    parts.mkdir()
    msgs = _raw_stereo(ts, 9, "mono8", (6, 8), ros1=True, skew_ms=2)
    for n, chunk in enumerate((msgs[:5], msgs[5:11], msgs[11:])):
        write_bag(parts / f"run_{n}.bag", chunk, ros1=True)
    got = list(iter_bag_pairs(parts, "/left", "/right"))
    assert len(got) == 9
    assert all(np.array_equal(p.left, frame(k, (6, 8), 0)) and np.array_equal(p.right, frame(k, (6, 8), 1))
               for k, p in enumerate(got))
