"""Picklable jobs for the batch engine's tests (spawned workers import them by module name)."""
from __future__ import annotations

import os
import signal
from pathlib import Path


class Square:
    """``[x * x for x in chunk.items]``."""

    def __call__(self, chunk):
        return [x * x for x in chunk.items]


class DieOn(Square):
    """Kills its own worker process (SIGKILL, as the kernel's out-of-memory killer does) when it
    meets chunk ``index``: every time, or only the first time (``marker`` is then created)."""

    def __init__(self, index: int, marker: str | None = None):
        self.index, self.marker = index, marker

    def __call__(self, chunk):
        if chunk.index == self.index:
            if self.marker is None or not Path(self.marker).exists():
                if self.marker is not None:
                    Path(self.marker).touch()
                os.kill(os.getpid(), signal.SIGKILL)
        return super().__call__(chunk)
