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
    from rosbags.typesys import Stores, get_typestore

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
    del Stores, get_typestore
    return path


def typestore(ros1: bool = False):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
