"""The pixels a run reads: held once for an environment of ordinary size, streamed above it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd

from vprbench.data.places import PlaceSet


class StagedCell(Protocol):
    """What :meth:`ImageStore.for_cells` reads of a cell (a :class:`vprbench.matrix.Cell`):
    its stages and the loss each stage trains with (``"none"``: no training)."""

    @property
    def stages(self) -> tuple[str, ...]: ...

    def stage_loss(self, stage: str) -> Any: ...


class ImageStore:
    """The pixels of an environment's images: up to ``KEEP_MAX`` images are loaded once
    on first use and kept; a larger environment streams, each request loading (from the
    adapter's render or pixel cache) only the rows asked for, so memory does not grow
    with the number of images. Fine-tuning reads through it too, a batch at a time
    (:class:`~vprbench.data.lazy.LazyImages`)."""

    #: Above this many images (about 800 MB at 128x512) nothing is held.
    KEEP_MAX = 4096

    def __init__(self, places: PlaceSet, rows: pd.DataFrame) -> None:
        self.places, self.rows = places, rows.drop_duplicates("id").reset_index(drop=True)
        self.streaming = len(self.rows) > self.KEEP_MAX
        self._images: np.ndarray | None = None
        self._index: dict[str, int] = {}
        self._width: int | None = None

    def ensure(self) -> None:
        """Load (render) every image, the first time any is needed (unless streaming)."""
        if self._images is None and not self.streaming:
            self._images = self.places.load(self.rows)
            self._index = {image_id: i for i, image_id in enumerate(self.rows["id"])}
            self._width = int(self._images.shape[2])

    def __call__(self, rows: pd.DataFrame) -> np.ndarray:
        if self.streaming:
            images = self.places.load(rows)
            self._width = int(images.shape[2])
            return images
        self.ensure()
        assert self._images is not None
        return self._images[[self._index[i] for i in rows["id"]]]

    @property
    def width(self) -> int | None:
        """The images' width in pixels (None without rows). Known before any image is
        needed, from one image, because a level's identity depends on it (a blur given
        at 512 px is none at 128): a run whose descriptors are all cached must key them
        as the run that described them did."""
        if self._width is None and len(self.rows):
            self._width = int(self.places.load(self.rows.iloc[:1]).shape[2])
        return self._width

    @classmethod
    def for_cells(
        cls,
        places: PlaceSet,
        map_all: pd.DataFrame,
        query_rows: pd.DataFrame,
        cells: Sequence[StagedCell],
    ) -> ImageStore:
        """The store ``cells`` read from: map and queries, and the validation images when
        one of them fine-tunes (checkpoint selection), so those are rendered only then."""
        trains = any(c.stage_loss(s) != "none" for c in cells for s in c.stages)
        validation = places.table[places.table["role"] == "validation"]
        return cls(places, pd.concat([map_all, query_rows, *([validation] if trains else [])]))
