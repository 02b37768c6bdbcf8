"""Running one job over many items (pairs, drives) on every local core or on a Dask cluster.

The work is cut into :class:`Chunk` values of consecutive items: a chunk is one task, so the
scheduler's per-task cost (about a millisecond in ``dask.distributed``) is paid once per
``chunk_size`` items, not per item. Chunking depends only on the item names and the chunk size,
never on the number of workers, so every run of the same input cuts the same chunks with the same
keys (what ``--resume`` relies on).

A *job* is a picklable callable ``job(chunk) -> result`` (a module-level class instance, so a
Dask worker imports it by name). :func:`run_chunks` calls it:

- ``workers == 1`` and no scheduler: in this process, one chunk after another (one core);
- ``workers > 1``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes
  (a worker that dies breaks the pool: a new one computes the chunks not yet done);
- ``scheduler="tcp://host:8786"``: :meth:`distributed.Client.map` on an existing cluster, with
  ``retries`` (a task whose worker dies is recomputed elsewhere by the scheduler; one that raises
  is retried ``retries`` times).

All three yield ``(chunk, result)`` as chunks complete (the caller restores the order with
``chunk.index``). Nothing here schedules work by hand: the pool or the Dask scheduler does.

:func:`compute_threads` and :func:`set_compute_threads` size OpenCV's own thread pool so that
``workers`` processes do not oversubscribe the cores; :func:`prepare_process` (called by the jobs
in every worker) also undoes what a Dask nanny's environment does to the memory allocator
(:func:`keep_freed_memory`).
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

from .errors import ValidationError, WorkerError, os_error_text

__all__ = ["Chunk", "make_chunks", "default_workers", "compute_threads", "set_compute_threads",
           "keep_freed_memory", "prepare_process", "run_chunks", "DEFAULT_CHUNK_SIZE"]

#: Items per chunk. At ~15 ms a pair a chunk is ~0.12 s of work: Dask's ~1 ms per task is about
#: 1 %, and 96 pairs make 12 tasks, so a slow worker holds up the end of a run by one small chunk.
DEFAULT_CHUNK_SIZE = 8


@dataclass(frozen=True)
class Chunk:
    """Consecutive items of a batch: one task.

    Attributes
    ----------
    index : int
        Position of the chunk in the batch (0, 1, ...): results are put back in this order.
    key : str
        16 hex digits of a hash of the items' names (and a salt): the same chunk of the same input
        has the same key in every run.
    items : tuple
        The items (picklable; e.g. ``(name, left_path, right_path)``).
    """

    index: int
    key: str
    items: tuple

    def __len__(self) -> int:
        return len(self.items)


def make_chunks(items: Sequence, names: Sequence[str], chunk_size: int = DEFAULT_CHUNK_SIZE,
                salt: str = "") -> list[Chunk]:
    """Cut ``items`` (with their ``names``, same length) into chunks of ``chunk_size``.

    ``salt`` (e.g. a fingerprint of the job's options) enters every key, so that the chunks of a
    run with other options never pass for this run's."""
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValidationError(f"must be an integer >= 1, got {chunk_size!r}", field="chunk_size")
    if len(items) != len(names):
        raise ValidationError(f"{len(items)} items but {len(names)} names", field="names")
    out = []
    for k, i0 in enumerate(range(0, len(items), chunk_size)):
        h = hashlib.sha1("\0".join([salt, *(str(n) for n in names[i0:i0 + chunk_size])]).encode("utf-8"))
        out.append(Chunk(k, h.hexdigest()[:16], tuple(items[i0:i0 + chunk_size])))
    return out


def default_workers() -> int:
    """The cores this process may run on (``os.sched_getaffinity``, else ``os.cpu_count``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def compute_threads(workers: int) -> int:
    """OpenCV threads per worker process: the cores shared out, at least 1."""
    return max(1, default_workers() // max(1, int(workers)))


def set_compute_threads(n: int) -> None:
    """Set OpenCV's thread count in this process (a no-op when it is already ``n``)."""
    import cv2

    if cv2.getNumThreads() != n:
        cv2.setNumThreads(int(n))


#: glibc's own ceiling of its dynamic mmap threshold on 64-bit systems (32 MiB), and twice that for
#: the trim threshold: what glibc settles at by itself when no threshold is set.
_MMAP_THRESHOLD, _TRIM_THRESHOLD = 32 << 20, 64 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3          # mallopt parameters (malloc.h)
_ALLOCATOR_SET = False


def keep_freed_memory() -> bool:
    """Let glibc's allocator reuse freed memory for the next pair, in a process started with a
    malloc threshold in its environment; True when it changed something.

    A Dask nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536``
    (``distributed.nanny.pre-spawn-environ``, to give memory back to the system sooner). Setting any
    threshold switches off glibc's dynamic mmap threshold, so every array above 128 KiB (an image, a
    disparity block) is a new ``mmap`` whose pages fault in again, pair after pair: measured on a
    1280x720 batch, ~1,070 page faults a pair in a Dask worker against ~400 in a pool worker, ~5
    after this call. Here the thresholds are set to the values glibc settles at by itself. A
    no-op without the environment variable, or off glibc (``mallopt`` missing)."""
    global _ALLOCATOR_SET
    if _ALLOCATOR_SET or not any(k in os.environ for k in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")):
        return False
    _ALLOCATOR_SET = True
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = [mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD), mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)]
    return all(ok)


def prepare_process(threads: int) -> None:
    """What a worker does before its first chunk (and cheaply before every later one): OpenCV's
    thread count, and :func:`keep_freed_memory`."""
    set_compute_threads(threads)
    keep_freed_memory()


def _init_worker(threads: int) -> None:
    prepare_process(threads)


def _check(workers, scheduler):
    if not (isinstance(workers, int) and workers >= 1):
        raise ValidationError(f"must be an integer >= 1, got {workers!r}", field="workers")
    if scheduler is not None and not str(scheduler).strip():
        raise ValidationError("empty scheduler address", field="scheduler")
    if scheduler is not None:
        from distributed.comm.addressing import parse_address
        from distributed.comm.registry import backends

        scheme = parse_address(str(scheduler))[0]
        if scheme not in backends:
            raise ValidationError(f"unknown address scheme {scheme!r} in {str(scheduler)!r} (known: "
                                  f"{', '.join(sorted(backends))}; e.g. tcp://10.0.0.5:8786)", field="scheduler")


def run_chunks(job: Callable, chunks: Sequence[Chunk], *, workers: int | None = None,
               scheduler: str | None = None, retries: int = 2,
               on_done: Callable[[Chunk], None] | None = None) -> Iterator[tuple[Chunk, object]]:
    """Run ``job`` on every chunk; yield ``(chunk, job(chunk))`` as chunks complete.

    Parameters
    ----------
    job : picklable callable
        ``job(chunk) -> result``; it sets its own OpenCV threads (see :func:`compute_threads`).
    workers : int, optional
        Local processes (default: :func:`default_workers`); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler (``tcp://10.0.0.5:8786``).
    retries : int
        Dask retries of a task that raised (a dead worker's tasks are recomputed anyway); on the
        local pool, how many times a pool broken by a dead worker is replaced (then
        :class:`~stereoloc.errors.WorkerError`).
    on_done : callable, optional
        Called with each chunk as it completes (a progress bar).

    An exception raised by ``job`` propagates (after the retries): a job reports per-item
    failures in its result instead.
    """
    workers = default_workers() if workers is None else workers
    _check(workers, scheduler)
    chunks = list(chunks)
    if not chunks:
        return
    if scheduler is not None:
        yield from _run_dask(job, chunks, scheduler, retries, on_done)
    elif workers == 1 or len(chunks) == 1:
        for c in chunks:
            r = job(c)
            if on_done is not None:
                on_done(c)
            yield c, r
    else:
        yield from _run_pool(job, chunks, workers, on_done, retries)


def _run_pool(job, chunks, workers, on_done, retries):
    """The chunks on a local process pool. A worker process that dies (killed for memory, a
    crash in native code) breaks the whole pool: a new pool then computes the chunks not yet
    done, at most ``retries`` times; results already yielded are never recomputed."""
    from concurrent.futures.process import BrokenProcessPool

    todo = list(chunks)
    for _ in range(max(0, retries) + 1):
        done = set()
        try:
            for c, r in _pool_pass(job, todo, workers):
                done.add(c.index)
                if on_done is not None:
                    on_done(c)
                yield c, r
            return
        except BrokenProcessPool:
            todo = [c for c in todo if c.index not in done]
    raise WorkerError(f"a worker process died {max(0, retries) + 1} times, the last time with {len(todo)} "
                      f"chunks of {len(chunks)} left (first: items {_first_item(todo[0])}); "
                      "out of memory? try fewer --workers", field="workers")


def _first_item(chunk) -> str:
    item = chunk.items[0] if chunk.items else "?"
    return str(item[0] if isinstance(item, tuple) and item else item)


def _pool_pass(job, chunks, workers):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: this process may hold threads (tqdm, OpenCV's pool); spawned workers are
    # our own children, joined at the end (so their CPU time is accounted to this process)
    ctx = mp.get_context("spawn")
    n = min(workers, len(chunks))
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                             initargs=(compute_threads(n),)) as pool:
        futures = {pool.submit(job, c): c for c in chunks}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _run_dask(job, chunks, address, retries, on_done):
    from distributed import Client, as_completed

    import uuid

    run_id = uuid.uuid4().hex[:12]       # two runs (other options, same pairs) never share a key
    try:
        client = Client(address, set_as_default=False)
    except OSError as e:                     # refused, timed out (TimeoutError), unknown host
        why = os_error_text(e) if e.strerror else " ".join(str(e).split()) or type(e).__name__
        raise WorkerError(f"cannot reach a Dask scheduler there ({why}); start one with 'dask scheduler' "
                          f"and its workers with 'dask worker {address}'", source=address, field="scheduler") from None
    with client:
        futures = client.map(job, chunks, key=[f"stereoloc-{run_id}-{c.index}-{c.key}" for c in chunks],
                             retries=retries, pure=False)
        by_key = {f.key: c for f, c in zip(futures, chunks)}
        try:
            for fut in as_completed(futures, loop=client.loop):
                c = by_key[fut.key]
                r = fut.result()
                if on_done is not None:
                    on_done(c)
                yield c, r
                fut.release()
        finally:
            client.cancel(futures)
