"""Stereo pairs from ROS 1 and ROS 2 bags, through ``rosbags`` (pure Python, no ROS install).

A bag holds the left and right images as two topics of ``sensor_msgs/Image`` (raw) or
``sensor_msgs/CompressedImage`` messages. They are paired one-to-one by their **header stamps**
(when the camera took them, not when the recorder received them) within a tolerance; a frame
without a partner is left out and counted, never silently paired with the wrong one.

Reading is two passes over the bag, so memory stays bounded by a few frames whatever the bag's
length: the first reads only the stamps (:func:`scan_bag`), the second decodes the paired
frames and yields them in time order (:func:`iter_bag_pairs`)::

    pairing = scan_bag("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw")
    for pair in iter_bag_pairs("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw",
                               pairing=pairing):
        ...   # pair.left, pair.right: (H, W[, C]) arrays, OpenCV channel order (BGR)

Images keep the source's channels and depth (``mono8`` -> (H, W) uint8, ``mono16`` -> uint16,
``bgr8`` as is, ``rgb8``/``rgba8`` reordered to OpenCV's BGR/BGRA); Bayer mosaics
(``bayer_rggb8`` ...) are demosaiced to BGR with OpenCV, the ``yuv422`` formats converted to BGR.
Compressed images are decoded with ``cv2.imdecode(..., IMREAD_UNCHANGED)``.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from ..errors import FileFormatError, ValidationError

__all__ = [
    "DEFAULT_MAX_SKEW_MS",
    "RAW_ENCODINGS",
    "BagPair",
    "BagPairing",
    "pair_stamps",
    "scan_bag",
    "iter_bag_pairs",
    "image_from_msg",
    "to_bgr8",
]

#: Largest difference of the left and right header stamps of one pair. Hardware-triggered
#: stereo cameras stamp both frames alike (< 1 ms); free-running ones drift by up to half a
#: frame period, 16 ms at 30 Hz. 10 ms stays below half the period up to 50 Hz.
DEFAULT_MAX_SKEW_MS = 10.0

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"

#: Raw encodings read (sensor_msgs/image_encodings.h names): (dtype, channels, conversion).
RAW_ENCODINGS = {
    "mono8": ("u1", 1, None), "8uc1": ("u1", 1, None),
    "mono16": ("u2", 1, None), "16uc1": ("u2", 1, None),
    "bgr8": ("u1", 3, None), "8uc3": ("u1", 3, None),
    "rgb8": ("u1", 3, "COLOR_RGB2BGR"),
    "bgra8": ("u1", 4, None), "8uc4": ("u1", 4, None),
    "rgba8": ("u1", 4, "COLOR_RGBA2BGRA"),
    "bgr16": ("u2", 3, None), "16uc3": ("u2", 3, None),
    "rgb16": ("u2", 3, "COLOR_RGB2BGR"),
    # OpenCV names a Bayer pattern by the second row's first two pixels: ROS's RGGB is
    # OpenCV's BG (what cv_bridge uses too).
    "bayer_rggb8": ("u1", 1, "COLOR_BayerBG2BGR"), "bayer_bggr8": ("u1", 1, "COLOR_BayerRG2BGR"),
    "bayer_gbrg8": ("u1", 1, "COLOR_BayerGR2BGR"), "bayer_grbg8": ("u1", 1, "COLOR_BayerGB2BGR"),
    "bayer_rggb16": ("u2", 1, "COLOR_BayerBG2BGR"), "bayer_bggr16": ("u2", 1, "COLOR_BayerRG2BGR"),
    "bayer_gbrg16": ("u2", 1, "COLOR_BayerGR2BGR"), "bayer_grbg16": ("u2", 1, "COLOR_BayerGB2BGR"),
    "yuv422": ("u1", 2, "COLOR_YUV2BGR_UYVY"), "uyvy": ("u1", 2, "COLOR_YUV2BGR_UYVY"),
    "yuv422_yuy2": ("u1", 2, "COLOR_YUV2BGR_YUY2"), "yuyv": ("u1", 2, "COLOR_YUV2BGR_YUY2"),
}


@dataclass(frozen=True)
class BagPair:
    """One stereo pair read from a bag.

    ``index`` counts the pairs from 0 in time order and ``name`` is it zero-padded to six digits
    (``"000000"``), the stem ``stereoloc extract`` writes; ``left``, ``right`` are (H, W[, C])
    arrays in OpenCV's channel order; the stamps are the messages' header stamps, ns."""

    index: int
    name: str
    left: np.ndarray
    right: np.ndarray
    left_stamp_ns: int
    right_stamp_ns: int


@dataclass(frozen=True)
class BagPairing:
    """The outcome of :func:`scan_bag`: which left and right messages form pairs.

    ``pairs`` holds ``(left_ordinal, right_ordinal)`` in time order, an ordinal being the
    position of a message among its topic's messages in the bag; ``left_stamps_ns`` and
    ``right_stamps_ns`` are the header stamps per ordinal. ``unmatched_left`` /
    ``unmatched_right`` count frames left out for want of a partner within ``max_skew_ns``;
    ``zero_stamps`` counts messages with an unset (zero) header stamp, for which the bag's
    receive time stood in."""

    path: str
    left_topic: str
    right_topic: str
    max_skew_ns: int
    pairs: tuple[tuple[int, int], ...]
    left_stamps_ns: tuple[int, ...]
    right_stamps_ns: tuple[int, ...]
    unmatched_left: int
    unmatched_right: int
    zero_stamps: int = 0

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    @property
    def n_left(self) -> int:
        return len(self.left_stamps_ns)

    @property
    def n_right(self) -> int:
        return len(self.right_stamps_ns)


# -- pairing -------------------------------------------------------------------------------------
#: A cluster of frames whose stamps chain within the tolerance is paired optimally in one
#: assignment; longer chains (a tolerance near the frame period) are cut into pieces of at most
#: this many stamps.
_MAX_CLUSTER = 400


def pair_stamps(left_stamps: Sequence[int], right_stamps: Sequence[int], max_skew_ns: int
                ) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """Pair two lists of stamps one-to-one within a tolerance.

    Among all one-to-one pairings that use only pairs with ``|left - right| <= max_skew_ns``,
    take one with the most pairs and, among those, the smallest total skew (an optimal
    assignment per cluster of stamps that chain within the tolerance; equal skews go to the
    earlier frame). A cluster longer than 400 stamps (a tolerance near the frame period chains
    the whole bag) is cut at its widest gaps and is optimal within each piece only.

    Parameters
    ----------
    left_stamps, right_stamps : sequences of int
        Stamps in ns, in any order (duplicates allowed).
    max_skew_ns : int
        Largest accepted difference, ns (>= 0).

    Returns
    -------
    pairs : list of (int, int)
        ``(left_index, right_index)`` into the input lists, sorted by the left stamp.
    unmatched_left, unmatched_right : list of int
        Indices of the frames without a partner, sorted.
    """
    if not max_skew_ns >= 0:
        raise ValidationError(f"must be >= 0, got {max_skew_ns!r}", field="max_skew")
    L = np.asarray(left_stamps, dtype=np.int64).reshape(-1)
    R = np.asarray(right_stamps, dtype=np.int64).reshape(-1)
    gate = int(max_skew_ns)
    # Merge both sides in time order; a gap wider than the gate splits independent clusters.
    stamps = np.concatenate([L, R])
    side = np.concatenate([np.zeros(L.size, np.int8), np.ones(R.size, np.int8)])
    idx = np.concatenate([np.arange(L.size), np.arange(R.size)])
    order = np.lexsort((idx, side, stamps))
    stamps, side, idx = stamps[order], side[order], idx[order]
    cuts = np.flatnonzero(np.diff(stamps) > gate) + 1 if stamps.size else np.zeros(0, int)
    bounds = np.concatenate([[0], cuts, [stamps.size]]).astype(int)
    pairs: list[tuple[int, int]] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        s = a
        while s < b:
            e = b
            if e - s > _MAX_CLUSTER:
                # Cut an over-long chain at its widest gap in the window's last quarter.
                lo = s + 3 * _MAX_CLUSTER // 4
                e = lo + 1 + int(np.argmax(np.diff(stamps[lo:s + _MAX_CLUSTER + 1])))
            pairs += _assign_window(L, R, idx[s:e], side[s:e], gate)
            s = e
    pairs.sort(key=lambda p: (int(L[p[0]]), int(R[p[1]]), p[0]))
    used_l = {p[0] for p in pairs}
    used_r = {p[1] for p in pairs}
    return (pairs, [i for i in range(L.size) if i not in used_l],
            [j for j in range(R.size) if j not in used_r])


def _assign_window(L, R, idx, side, gate: int) -> list[tuple[int, int]]:
    """The optimal gated one-to-one assignment of one window of merged stamps."""
    from scipy.optimize import linear_sum_assignment

    li, ri = idx[side == 0], idx[side == 1]
    if li.size == 0 or ri.size == 0:
        return []
    dt = np.abs(L[li][:, None] - R[ri][None, :]).astype(float)
    ok = dt <= gate
    if not ok.any():
        return []
    # Tie-break towards earlier frames by a fraction of a nanosecond.
    tie = (np.arange(li.size)[:, None] + np.arange(ri.size)[None, :]) / (4.0 * (li.size + ri.size))
    big = (gate + 1.0) * (min(dt.shape) + 1) * 4.0
    r, k = linear_sum_assignment(np.where(ok, dt + tie, big))
    keep = ok[r, k]
    return [(int(li[i]), int(ri[j])) for i, j in zip(r[keep], k[keep])]


# -- opening a bag -------------------------------------------------------------------------------
def _bag_paths(path: Path) -> list[Path]:
    if not path.exists():
        raise FileFormatError("no such bag", source=path)
    # A ROS 2 bag is a folder with metadata.yaml; accept its .db3/.mcap file too.
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return [path.parent]
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        # A split ROS 1 recording (rosbag record --split): its parts, read as one bag.
        parts = sorted((f for f in path.glob("*.bag") if f.is_file()), key=lambda f: _natural(f.name))
        if not parts:
            raise FileFormatError("neither a ROS 2 bag (no metadata.yaml) nor a folder of ROS 1 .bag files",
                                  source=path)
        return parts
    return [path]


def _natural(s: str):
    import re

    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


@contextlib.contextmanager
def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    paths = _bag_paths(path)
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:      # rosbags raises its own ReaderError/AnyReaderError, or OSError/KeyError
        raise FileFormatError(f"not a readable ROS 1 or ROS 2 bag ({type(e).__name__}: {e})",
                              source=path) from None
    try:
        yield reader
    finally:
        reader.close()


def _connections(reader, path: Path, topic: str, which: str):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        images = sorted({c.topic for c in reader.connections if c.msgtype in (IMAGE_TYPE, COMPRESSED_TYPE)})
        raise FileFormatError(f"no topic {topic!r} in the bag (image topics: "
                              f"{', '.join(images) if images else 'none'})", source=path,
                              field=f"--{which}-topic")
    bad = [c.msgtype for c in conns if c.msgtype not in (IMAGE_TYPE, COMPRESSED_TYPE)]
    if bad:
        raise FileFormatError(f"topic {topic!r} carries {bad[0]}, not sensor_msgs/Image or "
                              "sensor_msgs/CompressedImage", source=path, field=f"--{which}-topic")
    return conns


def _stamp_ns(msg, log_ns: int) -> tuple[int, bool]:
    st = msg.header.stamp
    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return (ns, False) if ns != 0 else (int(log_ns), True)


def _iter_messages(reader, path: Path, conns_l, conns_r):
    """Yield ``(side, ordinal, log_ns, connection, rawdata)`` in the bag's order."""
    ids_l = {id(c) for c in conns_l}
    counts = [0, 0]
    try:
        for conn, log_ns, raw in reader.messages(connections=list(conns_l) + list(conns_r)):
            s = 0 if id(conn) in ids_l else 1
            yield s, counts[s], log_ns, conn, raw
            counts[s] += 1
    except FileFormatError:
        raise
    except Exception as e:      # a truncated or corrupt bag fails while reading
        raise FileFormatError(f"cannot read the bag's messages ({type(e).__name__}: {e})",
                              source=path) from None


def _deserialize(reader, path: Path, conn, raw):
    try:
        return reader.deserialize(raw, conn.msgtype)
    except Exception as e:
        raise FileFormatError(f"topic {conn.topic}: cannot deserialize a {conn.msgtype} message "
                              f"({type(e).__name__}: {e})", source=path) from None


def scan_bag(path: str | os.PathLike, left_topic: str, right_topic: str, *,
             max_skew_ms: float = DEFAULT_MAX_SKEW_MS) -> BagPairing:
    """First pass: read the header stamps of both topics and pair them (:func:`pair_stamps`).

    Raises
    ------
    FileFormatError
        When the bag cannot be read, a topic is missing or is not an image topic.
    ValidationError
        When ``max_skew_ms`` is negative or the two topics are the same.
    """
    p = Path(path)
    if not (max_skew_ms >= 0):
        raise ValidationError(f"must be >= 0, got {max_skew_ms!r}", field="--max-skew-ms")
    if left_topic == right_topic:
        raise ValidationError(f"left and right are the same topic {left_topic!r}", field="--right-topic")
    stamps: tuple[list[int], list[int]] = ([], [])
    zero = 0
    with _open_reader(p) as reader:
        cl = _connections(reader, p, left_topic, "left")
        cr = _connections(reader, p, right_topic, "right")
        for s, _, log_ns, conn, raw in _iter_messages(reader, p, cl, cr):
            ns, was_zero = _stamp_ns(_deserialize(reader, p, conn, raw), log_ns)
            zero += was_zero
            stamps[s].append(ns)
    skew_ns = int(round(max_skew_ms * 1e6))
    pairs, ul, ur = pair_stamps(stamps[0], stamps[1], skew_ns)
    return BagPairing(str(p), left_topic, right_topic, skew_ns, tuple(pairs), tuple(stamps[0]),
                      tuple(stamps[1]), len(ul), len(ur), zero)


def iter_bag_pairs(path: str | os.PathLike, left_topic: str, right_topic: str, *,
                   max_skew_ms: float = DEFAULT_MAX_SKEW_MS,
                   pairing: BagPairing | None = None, bgr8: bool = False) -> Iterator[BagPair]:
    """Yield the stereo pairs of a bag in time order (see the module's docstring).

    Parameters
    ----------
    path : a ROS 1 ``.bag`` file, a folder of them (the parts of a split recording, read as
        one), or a ROS 2 bag folder (or its ``.db3``/``.mcap`` file)
    left_topic, right_topic : str
        Topics of ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` messages.
    max_skew_ms : float
        Largest difference of the header stamps of a pair, ms.
    pairing : BagPairing, optional
        The result of :func:`scan_bag` for the same arguments (saves the first pass; its
        counts are what a summary reports).
    bgr8 : bool
        Give every image as (H, W, 3) uint8 BGR (:func:`to_bgr8`): exactly what
        :func:`stereoloc.io.images.read_image` reads from the PNGs ``stereoloc extract`` writes,
        so a bag and its extracted folder feed a stage the same pixels.

    Raises
    ------
    FileFormatError
        Naming the bag (and topic) when it cannot be read, a topic is missing, or a message has
        an unknown encoding or cannot be decoded.
    """
    p = Path(path)
    if pairing is None:
        pairing = scan_bag(p, left_topic, right_topic, max_skew_ms=max_skew_ms)
    slot = ({l_: k for k, (l_, _) in enumerate(pairing.pairs)},
            {r_: k for k, (_, r_) in enumerate(pairing.pairs)})
    width = max(6, len(str(max(len(pairing.pairs) - 1, 0))))
    pending: dict[int, list] = {}
    nxt = 0
    with _open_reader(p) as reader:
        cl = _connections(reader, p, left_topic, "left")
        cr = _connections(reader, p, right_topic, "right")
        for s, ordinal, _, conn, raw in _iter_messages(reader, p, cl, cr):
            k = slot[s].get(ordinal)
            if k is None:
                continue            # a frame without a partner: never decoded
            msg = _deserialize(reader, p, conn, raw)
            img = image_from_msg(msg, conn.msgtype, source=p, topic=conn.topic)
            pending.setdefault(k, [None, None])[s] = to_bgr8(img) if bgr8 else img
            # Header order and bag order differ a little: hold pairs until all before are out.
            while nxt in pending and pending[nxt][0] is not None and pending[nxt][1] is not None:
                left, right = pending.pop(nxt)
                li, ri = pairing.pairs[nxt]
                yield BagPair(nxt, f"{nxt:0{width}d}", left, right, pairing.left_stamps_ns[li],
                              pairing.right_stamps_ns[ri])
                nxt += 1
    if nxt != len(pairing.pairs):
        raise FileFormatError(f"the bag changed between the two passes ({nxt} of "
                              f"{len(pairing.pairs)} pairs read)", source=p)


# -- decoding ------------------------------------------------------------------------------------
def image_from_msg(msg, msgtype: str, *, source=None, topic: str | None = None) -> np.ndarray:
    """The image of a deserialised ``sensor_msgs/Image`` or ``CompressedImage`` message.

    Returns
    -------
    (H, W) or (H, W, C) array, uint8 or uint16, OpenCV channel order.

    Raises
    ------
    FileFormatError
        On an unknown encoding, a size that does not fit the data, or undecodable bytes.
    """
    import cv2

    where = f"topic {topic}: " if topic else ""
    stamp = f" (stamp {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d})"
    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype == COMPRESSED_TYPE:
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower().replace(" ", ""):
            raise FileFormatError(f"{where}compressedDepth images are not supported (format {fmt!r})",
                                  source=source)
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise FileFormatError(f"{where}cannot decode a compressed image (format {fmt!r}){stamp}",
                                  source=source)
        return img
    if msgtype != IMAGE_TYPE:
        raise FileFormatError(f"{where}{msgtype} is not an image message", source=source)
    enc = str(msg.encoding).strip().lower()
    if enc not in RAW_ENCODINGS:
        raise FileFormatError(f"{where}unknown image encoding {msg.encoding!r} (read: "
                              f"{', '.join(sorted({k for k in RAW_ENCODINGS if not k[0].isdigit()}))})",
                              source=source)
    kind, ch, conv = RAW_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(kind).itemsize
    row_bytes = w * ch * itemsize
    if h <= 0 or w <= 0 or step < row_bytes or data.size < step * (h - 1) + row_bytes:
        raise FileFormatError(f"{where}{h}x{w} {enc} image does not fit its {data.size} bytes "
                              f"(step {step}){stamp}", source=source)
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row_bytes), strides=(step, 1))
    order = ">" if int(msg.is_bigendian) else "<"
    img = np.ascontiguousarray(rows).view(np.dtype(kind).newbyteorder(order)).reshape(h, w, ch)
    img = img.astype(np.dtype(kind).newbyteorder("="), copy=False)
    if ch == 1:
        img = img[:, :, 0]
    if conv is not None:
        img = cv2.cvtColor(img, getattr(cv2, conv))
    return np.ascontiguousarray(img)


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """An image as (H, W, 3) uint8 BGR, converted as OpenCV's ``IMREAD_COLOR`` converts a PNG:
    grey replicated, alpha dropped, 16 bits shifted down by 8 (``read_image`` of an extracted PNG
    gives exactly this).

    Parameters
    ----------
    image : (H, W), (H, W, 3) or (H, W, 4) array, uint8 or uint16
    """
    import cv2

    a = np.asarray(image)
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    elif a.dtype != np.uint8:
        raise ValidationError(f"expected a uint8 or uint16 image, got {a.dtype}", field="image")
    if a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 1):
        return cv2.cvtColor(a.reshape(a.shape[0], a.shape[1]), cv2.COLOR_GRAY2BGR)
    if a.ndim == 3 and a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2BGR)
    if a.ndim == 3 and a.shape[2] == 3:
        return np.ascontiguousarray(a)
    raise ValidationError(f"expected an (H, W[, 1|3|4]) image, got shape {a.shape}", field="image")
