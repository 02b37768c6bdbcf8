"""Atomic output: write to a temporary file in the target's folder, then rename.

A crash or a Ctrl-C never leaves a half-written output behind, and an existing file is
replaced in one step. An OS error while writing (permission denied, disk full, a file where a
folder should be) is an :class:`~stereoloc.errors.OutputError` naming the output path.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from ..errors import OutputError, os_error_text

__all__ = ["atomic_path", "make_dirs", "write_text_atomic", "write_bytes_atomic"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, tmp_suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` when the block
    succeeds, remove it when it raises. Use it for writers that want a file name
    (``cv2.imwrite``, ``np.save``, ``savefig``)::

        with atomic_path("out.png") as tmp:
            cv2.imwrite(str(tmp), image)

    The temporary file is hidden (``.<stem>.<random><suffix>``) and keeps ``path``'s suffix,
    which writers that choose the format by it need; ``tmp_suffix`` replaces it where that is
    not needed and a file a killed process leaves behind must not match the outputs' glob
    (``*.parquet`` in DuckDB matches hidden files too).
    """
    path = Path(path)
    suffix = tmp_suffix if tmp_suffix is not None else (path.suffix or ".tmp")
    try:
        make_dirs(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
        os.close(fd)
    except OSError as e:
        raise OutputError(f"cannot write here ({os_error_text(e)})", source=path) from None
    tmp = Path(tmp)
    try:
        try:
            yield tmp
            # mkstemp makes the file private (0600); give it the permissions a plain open() would
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, path)
        except OSError as e:
            raise OutputError(f"cannot write ({os_error_text(e)})", source=path) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def make_dirs(folder: str | os.PathLike) -> Path:
    """``mkdir -p folder``; an OS error (a file in the way, no permission) is an
    :class:`~stereoloc.errors.OutputError` naming the folder."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        if isinstance(e, FileExistsError) or folder.exists() and not folder.is_dir():
            raise OutputError("cannot create this folder: a file of that name is in the way",
                              source=folder) from None
        raise OutputError(f"cannot create this folder ({os_error_text(e)})", source=folder) from None
    if not folder.is_dir():
        raise OutputError("not a folder", source=folder)
    return folder


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()   # read once at import: os.umask is process-wide, not thread-safe


def _umask() -> int:
    return _UMASK


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))
