"""One exception family for everything stereoloc raises on purpose.

Every error carries an optional ``source`` (a file path or other origin) and ``field``
(the key, column or argument at fault), so the CLI can print one line that names them::

    stereoloc: error: rig.yaml: left.K: expected a (3, 3) matrix, got (3, 2)
"""
from __future__ import annotations

from os import PathLike

__all__ = [
    "StereolocError",
    "ValidationError",
    "FileFormatError",
    "CalibrationError",
    "DetectorError",
    "LocalisationError",
    "OutputError",
    "WorkerError",
    "os_error_text",
]


class StereolocError(Exception):
    """Base of all stereoloc errors.

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    source : str or path-like, optional
        The file (or other origin) at fault.
    field : str, optional
        The field, key, column or option at fault.
    """

    def __init__(self, message: str, *, source: str | PathLike | None = None,
                 field: str | None = None):
        super().__init__(message)
        self.message = str(message)
        self.source = None if source is None else str(source)
        self.field = field

    def with_source(self, source: str | PathLike) -> "StereolocError":
        """Return the same error with ``source`` filled in when it was missing."""
        if self.source is None:
            self.source = str(source)
        return self

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        prefix = ": ".join(parts)
        text = f"{prefix}: {self.message}" if prefix else self.message
        return " ".join(text.split("\n"))


class ValidationError(StereolocError, ValueError):
    """A value is out of range, of the wrong shape, or inconsistent."""


class FileFormatError(StereolocError):
    """A file is missing, unreadable, malformed, or lacks a required field."""


class CalibrationError(StereolocError):
    """Calibration cannot proceed (too few views, solver failure, ...)."""


class DetectorError(StereolocError):
    """A detector model cannot be loaded or its outputs cannot be decoded."""


class LocalisationError(StereolocError):
    """A pair cannot be processed as a whole (images do not fit the rig, ...)."""


class OutputError(StereolocError):
    """An output cannot be written (permission denied, disk full, a file where a folder should be)."""


class WorkerError(StereolocError):
    """A batch's worker processes kept dying (out of memory, a crash in native code)."""


def os_error_text(e: OSError) -> str:
    """One line for an OS error: its reason without errno noise (``Permission denied``)."""
    return e.strerror or type(e).__name__
