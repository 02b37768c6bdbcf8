"""Writing small ROS 1 / ROS 2 bags of stereo images with rosbags, for the bag tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def frame(k: int, shape=(24, 32, 3), side: int = 0, dtype=np.uint8) -> np.ndarray:
    """A deterministic image that differs per frame and side (so a wrong pairing shows)."""
    rng = np.random.default_rng(1000 * k + side)
    hi = 256 if dtype == np.uint8 else 65536
    return rng.integers(0, hi, size=shape, dtype=np.int64).astype(dtype)


def image_msg(ts, img: np.ndarray, encoding: str, stamp_ns: int, *, ros1: bool = False, pad: int = 0):
    """A sensor_msgs/Image holding ``img`` as given (no channel reordering), ``pad`` bytes per row."""
    h, w = img.shape[:2]
    row = img.reshape(h, -1).view(np.uint8).reshape(h, -1)
    if pad:
        row = np.concatenate([row, np.zeros((h, pad), np.uint8)], axis=1)
    header = _header(ts, stamp_ns, ros1)
    return ts.types[IMAGE](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                           step=row.shape[1], data=np.ascontiguousarray(row).ravel())


def compressed_msg(ts, data: bytes, fmt: str, stamp_ns: int, *, ros1: bool = False):
    return ts.types[COMPRESSED](header=_header(ts, stamp_ns, ros1), format=fmt,
                                data=np.frombuffer(data, np.uint8).copy())


def _header(ts, stamp_ns: int, ros1: bool):
    t = ts.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                                nanosec=stamp_ns % 1_000_000_000)
    kw = {"seq": 0} if ros1 else {}
    return ts.types["std_msgs/msg/Header"](stamp=t, frame_id="cam", **kw)


def write_bag(path: Path, messages, *, ros1: bool = False) -> Path:
    """``messages``: iterable of ``(topic, log_ns, msg)``; each topic's type from its first message."""
    ts = typestore(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=9)
        ser = ts.serialize_cdr
    conns = {}
    with writer:
        for topic, log_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=ts)
            writer.write(conns[topic], int(log_ns), ser(msg, msg.__msgtype__))
    return path


def typestore(ros1: bool = False):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def bag_from_pairs(pairs, path: Path, *, compressed: bool = False, period_ns: int = 100_000_000,
                   t0_ns: int = 1_700_000_000 * 1_000_000_000, ros1: bool = False,
                   left_topic: str = "/stereo/left/image_raw",
                   right_topic: str = "/stereo/right/image_raw") -> Path:
    """Record ``(left_path, right_path)`` image pairs (e.g. ``find_pairs(folder)``) as a bag:
    raw ``bgr8`` / ``mono8`` messages, or PNG-compressed ones with ``compressed``. For tests that
    check a bag gives the same result as the folder it was made from."""
    import cv2

    ts = typestore(ros1)

    def msg(p, t):
        if compressed:
            return compressed_msg(ts, Path(p).read_bytes(), "png", t, ros1=ros1)
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        return image_msg(ts, img, "mono8" if img.ndim == 2 else "bgr8", t, ros1=ros1)

    def messages():
        for k, (lp, rp) in enumerate(pairs):
            t = t0_ns + k * period_ns
            yield left_topic, t, msg(lp, t)
            yield right_topic, t, msg(rp, t)

    return write_bag(path, messages(), ros1=ros1)
