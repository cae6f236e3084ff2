"""Images read on demand: the rows of a table, loaded a batch at a time (for training).

Fine-tuning used to take the pixels of every training image as one array, so an
environment of 8,000 panoramas was in memory at once (6-7 GB). :class:`LazyImages`
stands where that array stood: indexing it with the batch's indices loads just those
rows through ``load(rows)``, the same image path describing reads through (the run's
:class:`~vprbench.data.store.ImageStore`: the adapter's render or pixel cache, decoded at
reduced size when the file is much larger than the working size). A step then holds
its ``3 * batch_size`` images, not the environment's; the pixels are the same, so
training gives the same weights bit for bit.

    >>> images = LazyImages(store, train_rows)              # doctest: +SKIP
    >>> images[np.array([4, 0, 4])].shape                    # doctest: +SKIP
    (3, 128, 512, 3)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["LazyImages"]


class LazyImages:
    """The uint8 ``(N, H, W, 3)`` images of ``rows``, loaded on indexing by ``load(rows)``.

    It answers ``len``, ``shape``, ``dtype``, ``ndim`` and ``[index array or slice]``
    like the array it replaces; ``shape`` reads one image to learn ``H x W``.
    """

    ndim = 4

    def __init__(self, load: Callable[[pd.DataFrame], np.ndarray], rows: pd.DataFrame) -> None:
        self.load = load
        self.rows = rows.reset_index(drop=True)
        self._first: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.rows)

    def _probe(self) -> np.ndarray:
        if self._first is None:
            if self.rows.empty:
                self._first = np.zeros((0, 0, 0, 3), np.uint8)
            else:
                self._first = np.asarray(self.load(self.rows.iloc[:1]))
        return self._first

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.rows), *self._probe().shape[1:])

    @property
    def dtype(self) -> np.dtype:
        return self._probe().dtype

    def __getitem__(self, index: Any) -> np.ndarray:
        positions = np.arange(len(self.rows))[index]  # slices and index arrays alike
        return np.asarray(self.load(self.rows.iloc[np.atleast_1d(positions)]))

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        """All of them at once (only for callers that need an array; training does not)."""
        images = self[:]
        return images if dtype is None else images.astype(dtype)

    def concat(self, other: LazyImages) -> LazyImages:
        """These images followed by ``other``'s (read through this ``load``)."""
        return LazyImages(self.load, pd.concat([self.rows, other.rows], ignore_index=True))
