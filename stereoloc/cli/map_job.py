"""The units of work of ``stereoloc map`` on the batch engine (:mod:`stereoloc.batch`).

- :class:`MapLocateJob` is :class:`~stereoloc.cli.locate_job.LocateJob` (one chunk of pairs ->
  fixes, read and decoded in the worker) with the two things a drive adds: a box file may be
  named after the pair (``000000.xml`` for ``000000_left.png``), and an item may carry its
  decoded images (a bag or a video, decoded in order in the main process) instead of paths.
- :class:`DriveJob` maps one whole drive of ``--sequences DIR`` (``DIR/<drive>/pairs`` and
  ``DIR/<drive>/boxes``) into ``OUTDIR/<drive>/``: one task on a pool process or a Dask
  worker, the drive itself located on that one worker's core. A drive's fault is its result
  (:class:`DriveOutcome`), never the batch's.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from .locate_job import LocateJob

__all__ = ["MapLocateJob", "DriveJob", "DriveOutcome", "fixes_by_pair"]


@dataclass(frozen=True)
class MapLocateJob(LocateJob):
    """A :class:`LocateJob` whose items are ``(name, left_path, right_path)`` or
    ``(name, left_image, right_image)`` (arrays, already decoded)."""

    def load(self, item):
        name, left, right = item
        if not isinstance(left, (str, Path)):
            if self.grey:
                left, right = _grey_as_decoded(left), _grey_as_decoded(right)
            return left, right, None
        return super().load(item)

    def locate(self, rect, det, name, left, right, left_path, box_dir=False):
        if self.boxes is not None:
            from .locate import _box_file_for

            folder = self._box_dir() if box_dir is False else box_dir
            stem = Path(name).stem
            if folder is not None and stem.endswith("_left") and _box_file_for(folder, stem) is None:
                alt = _box_file_for(folder, stem[:-5])
                if alt is not None:          # the box file is named after the pair: one file
                    return LocateJob.locate(_with_boxes(self, alt), rect, det, name, left, right,
                                            left_path, None)
            return super().locate(rect, det, name, left, right, left_path, folder)
        return super().locate(rect, det, name, left, right, left_path, box_dir)


def _grey_as_decoded(image):
    """The grey image a folder of PNGs of ``image`` gives when decoded grey (what ``stereoloc
    extract`` + ``read_image(grayscale=True)`` feed locate): the PNG decoder's RGB -> grey rounds
    differently from ``cv2.cvtColor`` in the last bit (half the pixels), enough to move a fix by
    a fraction of a millimetre, so the bag's pixels go through the same decoder (uncompressed)."""
    import cv2

    if image.ndim == 2:
        return image
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 0])
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def _with_boxes(job, path):
    import dataclasses

    return dataclasses.replace(job, boxes=str(path))


def fixes_by_pair(names, outcome) -> tuple[list[list], dict]:
    """Split a chunk's fixes (in pair order) per pair: ``(fixes of each name, {name: message})``
    for the chunk's item ``names``."""
    failed = dict(outcome.failures)
    per = {n: [] for n in names}
    for f in outcome.fixes:
        per[f.image].append(f)
    return [per[n] for n in names], failed


@dataclass(frozen=True)
class DriveOutcome:
    """One drive of ``--sequences``: ``code`` (0, 1 some pairs failed, 2 the drive failed),
    the summary line written, the failed pairs ``(name, message)`` and the drive's ``error``."""

    drive: str
    code: int
    summary: str = ""
    failures: tuple = ()
    error: str = ""


@dataclass(frozen=True)
class DriveJob:
    """Map each drive of a chunk (items: ``(drive, drive_dir, out_dir)``) with ``options``, the
    ``stereoloc map`` arguments shared by every drive (a dict of argparse values)."""

    options: tuple

    def __call__(self, chunk) -> list[DriveOutcome]:
        from ..errors import StereolocError
        from .map import map_drive

        out = []
        for drive, ddir, odir in chunk.items:
            args = argparse.Namespace(**dict(self.options))
            ddir = Path(ddir)
            args.pairs, args.sbs, args.bag, args.output = str(ddir / "pairs"), None, None, str(odir)
            if args.boxes is None and args.detector is None:
                args.boxes = str(ddir / "boxes")
            elif args.boxes is not None:
                args.boxes = str(ddir / args.boxes)
            args.workers, args.scheduler, args.no_progress = 1, None, True
            try:
                code, summary, failures = map_drive(args)
                out.append(DriveOutcome(drive, code, summary, tuple(failures)))
            except StereolocError as e:
                out.append(DriveOutcome(drive, 2, error=str(e)))
            except Exception as e:  # noqa: BLE001 - a bug in one drive must not lose the others
                out.append(DriveOutcome(drive, 2, error=f"internal error: {type(e).__name__}: {e}"))
        return out
