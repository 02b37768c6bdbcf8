"""The unit of work of ``stereoloc locate`` on many pairs: one chunk of pairs, in any process.

:class:`LocateJob` is a frozen, picklable value (rig, options, where the boxes are) that a
local worker process or a Dask worker calls on a :class:`stereoloc.batch.Chunk` of
``(name, left_path, right_path)`` items (``right_path`` None: a side-by-side image). It reads
and decodes the images (grey when nothing needs colour), reads the boxes, locates, and returns
a :class:`ChunkOutcome`: the fixes in pair order, and each failed pair's name and message (a
pair's fault is its own status, never the batch's). Paths must be visible to the worker (a
shared filesystem on a cluster). The rectification and the detector are built once per process
and kept for the job's later chunks.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["LocateJob", "ChunkOutcome", "DetectorSpec"]


@dataclass(frozen=True)
class DetectorSpec:
    """How to build the detector in a worker (``load_detector`` arguments)."""

    spec: str
    conf: float = 0.25
    iou: float = 0.45
    classes: tuple | None = None
    layout: str | None = None


@dataclass(frozen=True)
class ChunkOutcome:
    """Result of one chunk: ``fixes`` (TrunkFix, in pair order), ``failures`` ((name, message))
    and ``n_pairs``."""

    index: int
    key: str
    fixes: tuple
    failures: tuple
    n_pairs: int


_CACHE: dict = {}      # per process: token -> (rect, detector); (token, "boxes") -> box folder


@dataclass(frozen=True)
class LocateJob:
    """``locate`` on a chunk of pairs; see the module doc.

    ``token`` identifies the job within a run (the per-process cache key); ``threads`` is
    OpenCV's thread count in the worker; ``prefetch`` reads and decodes the next pair on a
    second thread while the current one is located (off for ``--workers 1``: one core).
    """

    token: str
    rig: object
    method: str
    ground: str
    mount: object
    options: object
    boxes: str | None = None
    detector: DetectorSpec | None = None
    grey: bool = False
    annotate: str | None = None
    ply: str | None = None
    batch: bool = True
    threads: int = 1
    prefetch: bool = False

    def fingerprint(self) -> str:
        """What decides the rows (rig, method, ground, mount, options, boxes, detector, decoding),
        as text: the salt of the chunk keys, so ``--resume`` never mixes runs of other options."""
        return repr((self.rig, self.method, self.ground, self.mount, self.options, self.boxes,
                     self.detector, self.grey))

    # -- per process -------------------------------------------------------------------------
    def _state(self):
        st = _CACHE.get(self.token)
        if st is None:
            from ..rectification import rectify

            det = None
            if self.detector is not None:
                from ..detectors import load_detector

                d = self.detector
                det = load_detector(d.spec, rig=self.rig, conf=d.conf, iou=d.iou,
                                    classes=list(d.classes) if d.classes else None, layout=d.layout)
            _CACHE.clear()                     # one job at a time per process
            st = _CACHE[self.token] = (rectify(self.rig), det)
        return st

    def _box_dir(self):
        """The ``--boxes`` folder, or None when it is one file: asked once per process, not once
        per pair (a stat on a shared filesystem is not free)."""
        key = (self.token, "boxes")
        if key not in _CACHE:
            _CACHE[key] = Path(self.boxes) if self.boxes is not None and Path(self.boxes).is_dir() else None
        return _CACHE[key]

    def load(self, item):
        """``(left, right, left_path or None)`` of one item (decoded, grey if ``self.grey``)."""
        from ..io.images import read_image
        from ..io.pairs import split_sbs

        name, lp, rp = item
        if rp is None:
            left, right = split_sbs(read_image(lp, grayscale=self.grey))
            return left, right, None
        return read_image(lp, grayscale=self.grey), read_image(rp, grayscale=self.grey), Path(lp)

    def __call__(self, chunk) -> ChunkOutcome:
        from ..batch import prepare_process
        from ..errors import StereolocError

        prepare_process(self.threads)
        rect, det = self._state()
        box_dir = self._box_dir()
        fixes, failures = [], []
        items = list(chunk.items)
        pool = None
        if self.prefetch and len(items) > 1:
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stereoloc-prefetch")
        try:
            nxt = pool.submit(self.load, items[0]) if pool else None
            for k, item in enumerate(items):
                name = item[0]
                try:
                    if pool is not None:
                        cur = nxt
                        nxt = pool.submit(self.load, items[k + 1]) if k + 1 < len(items) else None
                        left, right, left_path = cur.result()
                    else:
                        left, right, left_path = self.load(item)
                    fixes.extend(self.locate(rect, det, name, left, right, left_path, box_dir))
                except StereolocError as e:
                    _name_the_image(e, item)
                    if not self.batch:
                        raise
                    failures.append((name, str(e)))
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        return ChunkOutcome(chunk.index, chunk.key, tuple(fixes), tuple(failures), len(items))

    # -- one pair ----------------------------------------------------------------------------
    def locate(self, rect, det, name, left, right, left_path, box_dir=False):
        """The fixes of one decoded pair (and its --annotate/--ply outputs); ``box_dir``: the
        ``--boxes`` folder, None when it is one file, False to look (see :meth:`_box_dir`)."""
        from ..errors import StereolocError
        from ..localisation import locate_pair

        if self.boxes is not None:
            from .locate import _box_file_for, _read_box_file

            bfile = Path(self.boxes)
            if box_dir is False:
                box_dir = self._box_dir()
            if box_dir is not None:
                stem = Path(name).stem
                bfile = _box_file_for(box_dir, stem)
                if bfile is None:
                    raise StereolocError(f"no box file named {stem}.xml/.txt/.json/.csv",
                                         source=self.boxes)
            # (an image of the wrong size for the rig is locate_pair's error, said first)
            size_ok = (left.shape[1], left.shape[0]) == self.rig.image_size.as_tuple()
            dets = _read_box_file(bfile, left, left_path, check_size=size_ok)
        else:
            dets = list(det.detect_pair(left, right))
        opts = self.options.for_detector(det)
        fixes = locate_pair(self.rig, left, right, dets, method=self.method, ground=self.ground,
                            rect=rect, image_name=name, mount=self.mount, options=opts)
        if self.annotate:
            from ..io.images import write_image
            from ..plots.annotate import annotate_image

            out = Path(self.annotate)
            write_image((out / (Path(name).stem + ".png")) if self.batch else out,
                        annotate_image(left, dets, fixes))
        if self.ply:
            from ..disparity import point_cloud
            from .locate import write_ply

            pts, cols = point_cloud(rect, left, right)
            out = Path(self.ply)
            write_ply((out / (Path(name).stem + ".ply")) if self.batch else out, pts, cols)
        return fixes


def _name_the_image(e, item) -> None:
    """An error about the ``left`` or ``right`` image array (its size, say) names the file."""
    if e.source is None and e.field in ("left", "right"):
        _name, lp, rp = item
        path = rp if e.field == "right" and rp is not None else lp
        e.source, e.field = str(path), None
