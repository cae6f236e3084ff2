"""Approximate nearest-neighbour search (faiss HNSW or IVF) for maps too big to search exactly.

An approximate index proposes up to k map rows per query; they are re-ranked exactly
like :class:`~vprbench.search.FlatIndex`'s shortlist (float64 distances, ties to the
lower map index), so the approximate ranking differs from the exact one only in the
rows the index missed. A run that uses one also searches exactly, untimed, and reports
per query how much of the exact top k the index found (vprbench.localize).

Reproducible: every build runs on one thread. faiss inserts HNSW nodes concurrently
(older releases in an order that depends on thread timing), and IVF's k-means, though
seeded (faiss's fixed default seed), sums through BLAS, whose blocking may follow the
thread count. A search is per query and gives the same rows on any number of threads.
IVF trains on at most ``IVF_TRAIN_PER_LIST`` rows per list (faiss's seeded subsample),
which keeps a one-thread build of a million rows to minutes.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from vprbench.errors import VPRBenchError
from vprbench.index_spec import EXACT, KINDS, PARAMS, IndexSpec
from vprbench.search import Candidates, FlatIndex

__all__ = [
    "EXACT", "KINDS", "PARAMS", "ApproxIndex", "IndexSpec", "build_index", "index_recall",
    "ivf_lists",
]  # fmt: skip

#: faiss's minimum number of training points per IVF list (fewer: it warns)
IVF_POINTS_PER_LIST = 39
#: training points per IVF list at most (faiss's default, 256, trains 4x longer)
IVF_TRAIN_PER_LIST = 64


def ivf_lists(rows: int, nlist: int | None) -> int:
    """The IVF lists of an index over ``rows`` rows: ``nlist`` (default 4 sqrt(rows)), at
    most one list per ``IVF_POINTS_PER_LIST`` rows so that k-means has data for each."""
    want = nlist if nlist is not None else round(4 * math.sqrt(rows))
    return max(1, min(want, rows // IVF_POINTS_PER_LIST))


class ApproxIndex:
    """A faiss HNSW or IVF index over the rows of ``base`` (N, D), inner-product metric
    (the rows are L2-normalised descriptors, so it ranks like the Euclidean distance)."""

    def __init__(self, base: np.ndarray, spec: IndexSpec, batch_size: int = 256) -> None:
        if spec.exact:
            raise VPRBenchError("ApproxIndex needs an approximate kind (hnsw or ivf)")
        if batch_size < 1:
            raise VPRBenchError(f"search batch size must be at least 1, got {batch_size}")
        try:
            import faiss
        except ImportError:
            raise VPRBenchError(
                f"search index {spec.kind!r} needs faiss (pip install faiss-cpu)"
            ) from None
        self.spec = spec
        self.base = np.asarray(base)
        base32 = np.ascontiguousarray(base, dtype=np.float32)
        self.n, self.dim = base32.shape
        self.batch_size = batch_size
        self.nlist = ivf_lists(self.n, spec.nlist) if spec.kind == "ivf" else None
        self._index = _build(faiss, base32, spec, self.nlist) if self.n else None

    def shortlist(self, queries: np.ndarray, k: int, library: str | None = None) -> Candidates:
        """Per query, the (at most k) rows the index returns, ascending (``library`` is
        the exact index's choice, :meth:`FlatIndex.shortlist`: an approximate index is
        faiss's)."""
        q32 = np.ascontiguousarray(queries, dtype=np.float32)
        if self.n <= k:
            return Candidates.from_lists([np.arange(self.n)] * len(q32))
        if self.spec.kind == "hnsw":
            self._index.hnsw.efSearch = max(self.spec.ef_search, k)
        parts: list[tuple[np.ndarray, np.ndarray]] = []
        for start in range(0, len(q32), self.batch_size):
            _, labels = self._index.search(q32[start : start + self.batch_size], k)
            rows = np.sort(np.where(labels >= 0, labels, self.n), axis=1)  # misses last
            query, col = np.nonzero(rows < self.n)
            parts.append((query.astype(np.int64) + start, rows[query, col].astype(np.int64)))
        return Candidates.concat(parts, len(q32))


#: faiss's thread count is process-wide: two builds at once would restore each other's
_BUILD_LOCK = threading.Lock()


def _build(faiss: Any, base32: np.ndarray, spec: IndexSpec, nlist: int | None) -> Any:
    with _BUILD_LOCK:
        return _build_one_thread(faiss, base32, spec, nlist)


def _build_one_thread(faiss: Any, base32: np.ndarray, spec: IndexSpec, nlist: int | None) -> Any:
    threads = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(1)  # a build order that is the same every time
    try:
        dim = base32.shape[1]
        if spec.kind == "hnsw":
            index = faiss.IndexHNSWFlat(dim, spec.m, faiss.METRIC_INNER_PRODUCT)
            index.hnsw.efConstruction = spec.ef_construction
        else:
            quantizer = faiss.IndexFlatIP(dim)
            index = faiss.IndexIVFFlat(quantizer, dim, nlist, faiss.METRIC_INNER_PRODUCT)
            index.nprobe = min(spec.nprobe, nlist)
            # ivf_lists leaves fewer points per list only below one list's worth: quiet
            index.cp.min_points_per_centroid = min(IVF_POINTS_PER_LIST, len(base32) // nlist)
            index.cp.max_points_per_centroid = IVF_TRAIN_PER_LIST
            index.train(base32)
        index.add(base32)
    finally:
        faiss.omp_set_num_threads(threads)
    return index


def build_index(
    base: np.ndarray, spec: IndexSpec = EXACT, backend: str = "auto", batch_size: int = 256
) -> FlatIndex | ApproxIndex:
    """The index ``spec`` names over ``base``: exact (``backend``: vprbench.search) or
    approximate."""
    if spec.exact:
        return FlatIndex(base, backend, batch_size)
    return ApproxIndex(base, spec, batch_size)


def index_recall(found: np.ndarray, exact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per query, from (Q, k) ranked map indices (-1 padded): whether the approximate top 1
    is the exact top 1, and the share of the exact top k that the approximate top k holds."""
    top1 = found[:, 0] == exact[:, 0] if found.shape[1] else np.ones(len(found), bool)
    valid = exact >= 0
    hits = (exact[:, :, None] == found[:, None, :]).any(axis=2) & valid
    share = hits.sum(axis=1) / np.maximum(valid.sum(axis=1), 1)
    return top1, np.where(valid.any(axis=1), share, 1.0)
