"""Finding stereo pairs on disk, and splitting side-by-side frames.

:func:`find_pairs` pairs left and right images by name. It understands the usual layouts:

- ``left01.png`` / ``right01.png`` (OpenCV's samples), ``0_left.png`` / ``0_right.png``,
  ``cam_left_003.jpg`` / ``cam_right_003.jpg``: the word ``left`` / ``right`` anywhere in the name;
- ``img01L.png`` / ``img01R.png``, ``aloeL.jpg`` / ``aloeR.jpg``, ``L_01.png`` / ``R_01.png``:
  an ``L`` / ``R`` at the end or start of the name; Middlebury's ``im0.png`` / ``im1.png``;
- ``left/0001.png`` / ``right/0001.png``: the same name in two folders (given as two
  arguments, or as one folder holding ``left/`` and ``right/`` sub-folders);
- an OpenCV image list (``stereo_calib.xml``, the ``imagelist`` node that OpenCV's stereo_calib
  sample reads: left and right names alternating, relative to the list's folder).

Images that find no partner are listed in :attr:`PairList.unpaired`, never silently dropped.
"""
from __future__ import annotations

import glob as _glob
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import FileFormatError, ValidationError
from .images import IMAGE_SUFFIXES

__all__ = ["PairList", "find_pairs", "split_sbs", "iter_sbs_video", "pair_key"]


@dataclass(frozen=True)
class PairList:
    """Stereo pairs found on disk.

    Attributes
    ----------
    pairs : list of (Path, Path)
        ``(left, right)`` image paths, in natural order of their names (``2`` before ``10``).
    unpaired : list of Path
        Images without a partner (or with two candidate partners), sorted.
    keys : list of str
        The shared name of each pair (e.g. ``"01"`` for ``left01``/``right01``), for reports.
    missing : list of Path
        Files an image list names that do not exist (their partners are in ``unpaired``).
    """

    pairs: list[tuple[Path, Path]] = field(default_factory=list)
    unpaired: list[Path] = field(default_factory=list)
    keys: list[str] = field(default_factory=list)
    missing: list[Path] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self):
        return iter(self.pairs)


def _natural(s: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


_WORD = re.compile(r"(left|right)", re.I)
_SUFFIX = re.compile(r"^(?P<base>.*?[^A-Za-z]|.*?[a-z])(?P<side>[LR])$")     # img01L, aloeL, 01_L
_PREFIX = re.compile(r"^(?P<side>[LR])(?P<base>[^A-Za-z].*)$")               # L01, R_01


def pair_key(stem: str) -> tuple[str, str | None]:
    """``(key, side)`` of an image name: ``"left01"`` -> ``("*01", "L")``; ``"img"`` -> ``("img", None)``."""
    if stem in ("im0", "im1"):                       # Middlebury: im0 = left, im1 = right
        return "im*", "L" if stem == "im0" else "R"
    words = list(_WORD.finditer(stem))
    if len(words) == 1:
        m = words[0]
        side = "L" if m.group(1).lower() == "left" else "R"
        return stem[:m.start()] + "*" + stem[m.end():], side
    m = _SUFFIX.match(stem)
    if m:
        return m.group("base") + "*", m.group("side")
    m = _PREFIX.match(stem)
    if m:
        return "*" + m.group("base"), m.group("side")
    return stem, None


def _images(spec) -> list[Path]:
    s = str(spec)
    if any(ch in s for ch in "*?["):
        files = [Path(f) for f in _glob.glob(s)]
    else:
        p = Path(spec)
        if not p.exists():
            raise FileFormatError("no such folder or file", source=p)
        files = sorted(p.iterdir()) if p.is_dir() else [p]
    return sorted((f for f in files if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES),
                  key=lambda f: _natural(str(f)))


def _side_dirs(folder: Path) -> tuple[Path, Path] | None:
    if not folder.is_dir():
        return None
    subs = {d.name.lower(): d for d in folder.iterdir() if d.is_dir()}
    for a, b in (("left", "right"), ("l", "r"), ("cam0", "cam1"), ("image_left", "image_right")):
        if a in subs and b in subs:
            return subs[a], subs[b]
    return None


def _imagelist(p: Path) -> PairList:
    import cv2

    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
        node = fs.getNode("imagelist")
        names = [node.at(i).string() for i in range(node.size())] if node.isSeq() else None
    except Exception:          # cv2.error, SystemError on a file OpenCV cannot parse
        names = None
    if not names:
        raise FileFormatError("not an OpenCV image list (no 'imagelist' sequence of file names)", source=p,
                              field="imagelist")
    if len(names) % 2:
        raise FileFormatError(f"an image list alternates left and right names; it has {len(names)} (odd)",
                              source=p, field="imagelist")
    pairs, keys, unpaired, missing = [], [], [], []
    for a, b in zip(names[0::2], names[1::2]):
        pa, pb = p.parent / a, p.parent / b
        if pa.is_file() and pb.is_file():
            pairs.append((pa, pb))
            key, _ = pair_key(pa.stem)
            keys.append(key.replace("*", "").strip("_- .") or key)
        else:
            unpaired.extend(x for x in (pa, pb) if x.is_file())
            missing.extend(x for x in (pa, pb) if not x.is_file())
    return PairList(pairs=pairs, unpaired=unpaired, keys=keys, missing=missing)


def find_pairs(left, right=None) -> PairList:
    """Pair left and right images by name.

    Parameters
    ----------
    left : path-like or str
        A folder, a glob (``"calib/*.png"``), an OpenCV image list (``stereo_calib.xml``) or,
        with ``right``, the left images' folder/glob.
    right : path-like or str, optional
        The right images' folder or glob. Without it, ``left`` holds both (or has ``left/`` and
        ``right/`` sub-folders).

    Returns
    -------
    PairList
    """
    lp = Path(str(left))
    if right is None and lp.is_file() and lp.suffix.lower() in (".xml", ".yml", ".yaml"):
        return _imagelist(lp)
    if right is None:
        dirs = _side_dirs(lp)
        if dirs is not None and not _images(left):
            left, right = dirs
    if right is None:
        entries = [(f, *pair_key(f.stem)) for f in _images(left)]
    else:
        entries = []
        for spec, forced in ((left, "L"), (right, "R")):
            for f in _images(spec):
                key, side = pair_key(f.stem)
                if side is not None and side != forced:
                    key, side = f.stem, None          # "left" in a right-folder name: use the name as is
                entries.append((f, key, forced))
    groups: dict[str, dict[str, list[Path]]] = {}
    unpaired: list[Path] = []
    for f, key, side in entries:
        if side is None:
            unpaired.append(f)
            continue
        groups.setdefault(key, {"L": [], "R": []})[side].append(f)
    pairs, keys = [], []
    for key in sorted(groups, key=_natural):
        g = groups[key]
        if len(g["L"]) == 1 and len(g["R"]) == 1:
            pairs.append((g["L"][0], g["R"][0]))
            keys.append(key.replace("*", "").strip("_- .") or key)
        else:
            unpaired.extend(g["L"] + g["R"])
    return PairList(pairs=pairs, unpaired=sorted(unpaired, key=lambda f: _natural(str(f))), keys=keys)


def split_sbs(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a side-by-side stereo frame (left half | right half) into ``(left, right)``.

    Parameters
    ----------
    image : (H, 2W) or (H, 2W, C) array

    Returns
    -------
    left, right : (H, W[, C]) arrays (contiguous copies)
    """
    a = np.asarray(image)
    if a.ndim not in (2, 3) or a.shape[1] < 2:
        raise ValidationError(f"expected an (H, 2W[, C]) image, got shape {a.shape}", field="image")
    if a.shape[1] % 2:
        raise ValidationError(f"a side-by-side frame must have an even width, got {a.shape[1]}", field="image")
    w = a.shape[1] // 2
    return np.ascontiguousarray(a[:, :w]), np.ascontiguousarray(a[:, w:])


def iter_sbs_video(path: str | os.PathLike, *, step: int = 1, max_frames: int | None = None
                   ) -> Iterator[tuple[int, float, np.ndarray, np.ndarray]]:
    """Yield ``(frame_index, time_s, left, right)`` from a side-by-side stereo video
    (ZED, ELP and similar USB stereo cameras record this way).

    ``step`` keeps every step-th frame; ``max_frames`` stops after that many yielded frames.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise FileFormatError("no such file", source=p)
    if step < 1:
        raise ValidationError(f"must be >= 1, got {step}", field="step")
    # FFmpeg writes its own complaints about a broken file to stderr (read when the first capture
    # of the process opens); the one-line error below says it, so it stays quiet unless the user
    # asked for its log level
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise FileFormatError("not a readable video", source=p)
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    try:
        i = n = 0
        while max_frames is None or n < max_frames:
            ok, frame = cap.read()
            if not ok:
                if i == 0:
                    raise FileFormatError("no frames could be decoded", source=p)
                break
            if i % step == 0:
                try:
                    left, right = split_sbs(frame)
                except ValidationError as e:
                    raise FileFormatError(e.message, source=p, field=f"frame {i}") from None
                yield i, (i / fps if fps > 0 else float("nan")), left, right
                n += 1
            i += 1
    finally:
        cap.release()
