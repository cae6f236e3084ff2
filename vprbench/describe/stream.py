"""Describing images while the next batch loads: :func:`describe_stream`.

The loading (reading, perturbing: numpy/OpenCV work that releases the GIL) runs on a
background thread through :func:`vprbench.pipeline.prefetch` while the describer (torch)
works on the batch before, so the two overlap instead of taking turns.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np

from vprbench.describe.base import Describer, describe_images
from vprbench.errors import VPRBenchError
from vprbench.pipeline import prefetch

__all__ = ["describe_stream"]


def describe_stream(
    describer: Describer,
    n: int,
    load: Callable[[np.ndarray], np.ndarray],
    progress: bool = False,
    desc: str = "",
) -> np.ndarray:
    """``describe_images(describer, load, n=n)`` with batch ``i + 1`` loaded during batch ``i``.

    ``load`` takes an index array and returns those images (read, perturbed); it runs on
    a background thread, one call at a time and in order, while the describer (torch)
    works on the previous batch. The result is the same array as ``describe_images``
    gives, and an exception from ``load`` is raised as is.
    """
    if not callable(load):
        raise VPRBenchError(
            f"describe_stream: load must be a function of an index array, got {type(load)}"
        )
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise VPRBenchError(f"describe_stream: n must be an integer >= 0, got {n!r}")
    step = describer.batch_size

    def batches() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for start in range(0, n, step):  # the batches describe_images asks for, in order
            idx = np.arange(start, min(start + step, n))
            yield idx, load(idx)

    with contextlib.closing(prefetch(batches())) as stream:

        def next_batch(idx: np.ndarray) -> np.ndarray:
            loaded, batch = next(stream)
            if not np.array_equal(loaded, idx):
                raise VPRBenchError(
                    f"describe_stream: prefetched images {loaded[0]}..{loaded[-1]} but "
                    f"describe_images asked for {idx[0]}..{idx[-1]}"
                )
            return batch

        return describe_images(describer, next_batch, n=int(n), progress=progress, desc=desc)
