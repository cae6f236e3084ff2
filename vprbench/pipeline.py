"""Overlapping CPU-bound image work with the work that uses it: worker counts, ordered
maps, prefetching.

Perturbing and decoding images is numpy/OpenCV work that releases the GIL, so it runs on
threads (joblib) next to torch instead of in front of it. Everything here keeps results
independent of the number of workers: work is split by position, results and errors come
back in input order, and each image's randomness depends only on its id (see
:func:`vprbench.perturb.image_rng`). Nothing here knows what a describer is, so the data
and perturbation stages use it as well as the describers
(:func:`vprbench.describe.stream.describe_stream` prefetches the batches one reads).

    >>> for batch in prefetch(load(idx) for idx in chunks):  # doctest: +SKIP
    ...     describe(batch)  # the next batch loads meanwhile
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

import numpy as np

from vprbench.errors import VPRBenchError

T = TypeVar("T")
R = TypeVar("R")


def effective_jobs(n_jobs: int, n_tasks: int) -> int:
    """Workers that ``n_jobs`` means for ``n_tasks`` tasks, joblib's convention.

    ``n_jobs > 0`` is that many workers, ``-1`` all cores, ``-2`` all but one, and so on;
    never more workers than tasks, never fewer than one.
    """
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int | np.integer) or n_jobs == 0:
        raise VPRBenchError(f"n_jobs must be a non-zero integer (-1 = all cores), got {n_jobs!r}")
    if n_jobs < 0:
        from joblib import cpu_count  # imported here: joblib takes ~0.3 s to import

        n_jobs = cpu_count() + 1 + int(n_jobs)
    return max(1, min(int(n_jobs), n_tasks))


class _Failure:
    """An exception raised by one item, carried back to the consumer as a value."""

    def __init__(self, exc: Exception) -> None:
        self.exc = exc


def _capture(fn: Callable[[T], R]) -> Callable[[T], R | _Failure]:
    def run(item: T) -> R | _Failure:
        try:
            return fn(item)
        except Exception as exc:
            return _Failure(exc)

    return run


def ordered_map(fn: Callable[[T], R], items: Sequence[T], n_jobs: int = 1) -> Iterator[R]:
    """``fn(item)`` for every item on ``n_jobs`` joblib threads, yielded in input order.

    The threads share memory (``require="sharedmem"``), so ``fn`` may write into arrays
    the caller owns. If ``fn`` raises for item ``i``, results ``0..i-1`` are yielded and
    then that exception is raised, whatever order the threads finished in, so errors do
    not depend on ``n_jobs`` either; the items already handed to threads still run first
    (as with ``ThreadPoolExecutor.map``). With one worker nothing leaves this thread.
    """
    workers = effective_jobs(n_jobs, len(items))
    if workers == 1:
        return (fn(item) for item in items)
    return _threaded_map(fn, items, workers)


def _threaded_map(fn: Callable[[T], R], items: Sequence[T], workers: int) -> Iterator[R]:
    from joblib import Parallel, delayed

    run = _capture(fn)
    # Created on the first next(), so joblib dispatches from the consuming thread.
    results = Parallel(n_jobs=workers, require="sharedmem", return_as="generator")(
        delayed(run)(item) for item in items
    )
    failure: _Failure | None = None
    for result in results:  # drained even after a failure: no half-read joblib generator
        if failure is not None:
            continue
        if isinstance(result, _Failure):
            failure = result
            continue
        yield result
    if failure is not None:
        raise failure.exc


# ----------------------------------------------------------------------------- prefetching

_ITEM, _END, _ERROR = "item", "end", "error"


def prefetch(batches: Iterable[T], depth: int = 1) -> Iterator[T]:
    """Iterate ``batches`` with a background thread producing up to ``depth`` items ahead.

    While the consumer works on item ``i``, the thread produces item ``i + 1`` (up to
    ``i + depth``), so the producer's CPU work overlaps the consumer's. Items come in the
    source's order. An exception raised by the source is raised here, after the items
    before it. Closing the returned generator early (``break``, ``close()``, garbage
    collection) stops the thread: it finishes the item it is producing, closes the
    source and exits, and ``close()`` returns only then. The thread starts on the first
    ``next()``, so a generator that is never iterated leaves no thread behind.
    """
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
        raise VPRBenchError(f"prefetch: depth must be an integer >= 1, got {depth!r}")
    return _prefetch(iter(batches), depth)


def _prefetch(source: Iterator[T], depth: int) -> Iterator[T]:
    slots = threading.Semaphore(depth)  # items produced or in production, not yet taken
    stop = threading.Event()
    out: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()

    def produce() -> None:
        try:
            while True:
                slots.acquire()
                if stop.is_set():
                    return
                try:
                    item = next(source)
                except StopIteration:
                    out.put((_END, None))
                    return
                except BaseException as exc:  # forwarded to the consumer, which re-raises it
                    out.put((_ERROR, exc))
                    return
                out.put((_ITEM, item))
        finally:
            with contextlib.suppress(Exception):
                close = getattr(source, "close", None)
                if close is not None:
                    close()  # run the source's own cleanup, in the thread that ran it

    thread = threading.Thread(target=produce, name="vprbench-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            kind, value = out.get()
            if kind == _END:
                return
            if kind == _ERROR:
                raise value
            slots.release()  # the consumer holds this one now: produce the next
            yield value
    finally:
        stop.set()
        slots.release()  # wake a producer waiting for a slot
        thread.join()
