"""The one process pool of the dataset tools (``match-raw``, ``import-dc``, ``depth``).

Every tool that spreads frames over processes goes through :func:`process_map`, so they share one start method
and one OpenCV thread policy:

* ``spawn``, never ``fork``: a fork taken while OpenCV's (or PyTorch's) thread pool is busy can deadlock the
  child, and the children start from a clean interpreter on every platform alike;
* each worker runs OpenCV single-threaded (one process a core; OpenCV's own threads would oversubscribe).

``workers == 1`` runs in this process, without a pool, and leaves OpenCV's threads as they are.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from depthseg.errors import DepthsegError

START_METHOD = "spawn"


def check_workers(workers: int, flag: str = "--workers") -> int:
    """``workers`` if it is at least 1, else :class:`DepthsegError` naming the flag."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DepthsegError(f"{flag} {workers}: must be at least 1")
    return workers


def init_worker() -> None:
    """Run in every worker process before its first task."""
    import cv2

    cv2.setNumThreads(1)


def process_map(fn: Callable[..., Any], *iterables: Sequence[Any], workers: int = 1,
                chunksize: int = 1) -> Iterator[Any]:
    """``map(fn, *iterables)`` over ``workers`` processes, results in input order, lazily.

    ``fn`` and its arguments must be picklable (module-level functions, plain data). Closing the generator early
    (an error, ``--strict``, Ctrl-C) cancels the tasks not yet started and waits for the running ones, so no
    worker still writes once the caller cleans up.

    Raises:
        DepthsegError: ``workers`` below 1.
    """
    check_workers(workers)
    if workers == 1:
        yield from map(fn, *iterables)
        return
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(START_METHOD),
                               initializer=init_worker)
    try:
        yield from pool.map(fn, *iterables, chunksize=chunksize)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

