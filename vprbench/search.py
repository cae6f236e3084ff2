"""Exact k-nearest-neighbour search over L2-normalised descriptors, many queries at once.

Two stages keep it fast and exact:

1. Shortlist, in float32 batches: faiss ``IndexFlatIP`` or a numpy matmul scores every
   row against a batch of queries (``auto`` picks one per search, by the index's rows and
   the batch's queries: :func:`faiss_batch`, and :func:`search_library` for a search
   over several indexes). Each query keeps every row whose float32
   score is within ``margin`` of its k-th best float32 score.
   ``margin`` is twice a worst-case bound on the float32 inner-product error (Higham's
   gamma_D for a D-term dot product, scaled by the norms), so the shortlist provably
   contains the exact top k whatever order BLAS or faiss summed in.
2. Re-rank the shortlist in float64: elementwise products (exact for float32 inputs)
   summed row by row, distance sqrt(2 - 2 s), stable sort on the candidate's position.
   A query whose top k float32 scores are each more than ``margin`` apart (and from the
   next, and below 1 - margin, where no distance clips to 0) is already in that order:
   each float32 score is within ``margin / 2`` of its float64 value, so their order is
   the float64 one and its re-rank is skipped (:func:`float32_ranked`).

Stage 2 computes the same value for equal rows wherever they sit, so ties break by
position (the lowest map index, or the first room sent to the fine stage) on both
backends: the two give identical rankings, and rankings do not depend on batch size.
Memory is bounded by the batch: at most ``batch_size`` x rows float32 scores at a time
(fewer when that would exceed ``SCORE_BUDGET_BYTES``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vprbench.errors import VPRBenchError

BACKENDS = ("auto", "faiss", "numpy")
SCORE_BUDGET_BYTES = 64 * 2**20  # numpy backend: score matrix of one batch at most
#: ``auto``'s rule (:func:`faiss_batch`): the thresholds that ``bench_search_rule.py fit``
#: (benchmarks/) scores best over five sweeps on the 2-core development VM, quiet and
#: with the other core busy (docs/benchmarks.md, "Exact search"): numpy for batches
#: under FAISS_MIN_QUERIES queries and for indexes under FAISS_MIN_ROWS rows, and for
#: batches of SMALL_INDEX_NUMPY_QUERIES queries or more on an index under
#: SMALL_INDEX_ROWS rows; faiss for every other batch.
FAISS_MIN_QUERIES = 2
FAISS_MIN_ROWS = 300
SMALL_INDEX_ROWS = 10_000
SMALL_INDEX_NUMPY_QUERIES = 50
#: rows past the k-th that faiss's first pass returns (more pass again, 4x as deep)
FAISS_EXTRA_DEPTH = 16
_UNIT = 2.0**-24  # float32 unit roundoff


def faiss_available() -> bool:
    try:
        import faiss  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_backend(backend: str, rows: int | None = None) -> str:
    """The backend an index of ``rows`` rows is built for: ``auto`` builds a faiss index
    when faiss imports and the index is large enough for :func:`faiss_batch` to pick it
    (then picks faiss or numpy per search, :meth:`FlatIndex.shortlist`), numpy otherwise;
    ``faiss`` and ``numpy`` score every batch with that one. All rank alike."""
    if backend not in BACKENDS:
        raise VPRBenchError(f"unknown search backend {backend!r} (expected one of {BACKENDS})")
    if backend == "auto":
        if rows is not None and rows < FAISS_MIN_ROWS:
            return "numpy"  # no batch would go to faiss: its copy of the map is waste
        return "auto" if faiss_available() else "numpy"
    if backend == "faiss" and not faiss_available():
        raise VPRBenchError("search backend faiss requested but faiss is not installed")
    return backend


def faiss_batch(rows: int, queries: int) -> bool:
    """Whether ``auto`` scores a batch of ``queries`` against an index of ``rows`` rows
    with faiss (else numpy; the same shortlist either way). Faiss scans a single query
    without BLAS on one core, while numpy's matrix-vector product uses both (numpy 1.8x
    faster at 1e6 rows); from two queries faiss's pass is faster, except on a small
    index with a large batch, where numpy's matrix product wins (up to 1.6x at 3,000
    rows and 200 queries), and on a tiny one, where the two are within noise."""
    if queries < FAISS_MIN_QUERIES or rows < FAISS_MIN_ROWS:
        return False
    return rows >= SMALL_INDEX_ROWS or queries < SMALL_INDEX_NUMPY_QUERIES


def search_library(work: list[tuple[int, int]]) -> str:
    """The one library ``auto`` scores a search over several indexes with (the rooms of a
    hierarchical map), from each index's (rows, queries sent to it): :func:`faiss_batch`
    on the rows the average query meets and the queries the average index gets. One for
    the whole search, because numpy's OpenBLAS and faiss's OpenMP threads each spin for
    a while after a call, so alternating them per room makes each wait on the other
    (1e6 rows in 16 rooms, 200 queries: 2.28 ms per query with a choice per room,
    against 1.97 all numpy and 1.47 all faiss; docs/benchmarks.md)."""
    work = [(rows, queries) for rows, queries in work if queries]
    if not work:
        return "numpy"
    queries = sum(q for _, q in work)
    rows = sum(r * q for r, q in work) / queries
    return "faiss" if faiss_batch(round(rows), max(1, round(queries / len(work)))) else "numpy"


def float32_margin(dim: int, query_norm: float, row_norm: float) -> float:
    """Twice the worst-case error of a float32 dot product of two D-vectors (and the
    float32 cast of float64 inputs), plus the float64 re-rank's own error."""
    n = dim + 2  # two more roundings: the cast of each operand to float32
    gamma32 = n * _UNIT / (1.0 - n * _UNIT)
    gamma64 = n * 2.0**-53 / (1.0 - n * 2.0**-53)
    return 2.0 * (gamma32 + gamma64) * query_norm * row_norm * (1.0 + 1e-6)


class FlatIndex:
    """Exact search over the rows of ``base`` (N, D) with the chosen backend."""

    def __init__(self, base: np.ndarray, backend: str = "auto", batch_size: int = 256):
        if batch_size < 1:
            raise VPRBenchError(f"search batch size must be at least 1, got {batch_size}")
        self.backend = resolve_backend(backend, len(base))
        self.base = np.asarray(base)  # re-ranked from these values (no float64 copy)
        self.base32 = np.ascontiguousarray(base, dtype=np.float32)
        self.n, self.dim = self.base32.shape
        self.row_norm = _max_norm(self.base)
        self.batch_size = batch_size
        self._faiss = None
        if self.backend in ("auto", "faiss") and self.n:
            import faiss

            self._faiss = faiss.IndexFlatIP(self.dim)
            self._faiss.add(self.base32)

    def rows(self, positions: np.ndarray) -> np.ndarray:
        """The given rows in float64, for the exact re-rank."""
        return self.base[positions].astype(np.float64)

    def _batch_rows(self) -> int:
        if self.backend == "numpy" and self.n:
            return max(1, min(self.batch_size, SCORE_BUDGET_BYTES // (4 * self.n)))
        return self.batch_size

    def shortlist(self, queries: np.ndarray, k: int, library: str | None = None) -> Candidates:
        """Per query, the row positions (ascending) that may be among its exact top k.
        An ``auto`` index scores every batch of the call with one library: ``library``
        (``faiss`` or ``numpy``; a search over several indexes picks one for all of them,
        :func:`search_library`) or, when None, the one :func:`faiss_batch` picks for the
        call's batch size."""
        q32 = np.ascontiguousarray(queries, dtype=np.float32)
        if self.n <= k:
            return Candidates.from_lists([np.arange(self.n)] * len(q32))
        margin = float32_margin(self.dim, _max_norm(queries), self.row_norm)
        parts: list[tuple[np.ndarray, ...]] = []
        step = self._batch_rows()
        if library is None:  # one library for the call, chosen on its (first) batch's size
            library = "faiss" if faiss_batch(self.n, min(len(q32), step)) else "numpy"
        use_faiss = self._faiss is not None and (self.backend == "faiss" or library == "faiss")
        for start in range(0, len(q32), step):
            batch = q32[start : start + step]
            if use_faiss:
                query, row, score = self._shortlist_faiss(batch, k, margin)
            else:
                query, row, score = self._shortlist_numpy(batch, k, margin)
            parts.append((query + start, row, score))
        return Candidates.concat(parts, len(q32), np.full(len(q32), margin))

    def _shortlist_numpy(
        self, batch: np.ndarray, k: int, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        scores = batch @ self.base32.T
        kth = np.partition(scores, self.n - k, axis=1)[:, self.n - k]
        query, row = np.nonzero(scores >= (kth - margin)[:, None])  # row-major: sorted
        return query.astype(np.int64), row.astype(np.int64), scores[query, row]

    def _shortlist_faiss(
        self, batch: np.ndarray, k: int, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        todo = np.arange(len(batch))
        depth = min(self.n, k + FAISS_EXTRA_DEPTH)
        while len(todo):
            scores, labels = self._faiss.search(batch[todo], depth)
            floor = scores[:, k - 1] - margin
            # complete when the deepest score returned is already below the floor
            # (nothing unreturned can reach it) or every row was returned
            done = (scores[:, -1] < floor) | (depth >= self.n)
            keep = scores[done] >= floor[done, None]
            labels = np.where(keep, labels[done], self.n)
            by_row = np.argsort(labels, axis=1, kind="stable")  # misses last
            rows = np.take_along_axis(labels, by_row, axis=1)
            query, col = np.nonzero(rows < self.n)
            score = np.take_along_axis(scores[done], by_row, axis=1)[query, col]
            parts.append((todo[done][query], rows[query, col], score))
            todo = todo[~done]
            depth = min(self.n, depth * 4)
        query = np.concatenate([q for q, _, _ in parts])
        order = np.argsort(query, kind="stable")
        row = np.concatenate([r for _, r, _ in parts])
        score = np.concatenate([s for _, _, s in parts])
        return query[order].astype(np.int64), row[order].astype(np.int64), score[order]


class Candidates:
    """Per query, the map rows to re-rank, in tie-break order: ``row[query == q]``.

    Stored flat (``query`` non-decreasing, ``row`` the positions), so shortlists of any
    lengths stay whole arrays, never one Python object per query. ``score``: each row's
    float32 score as the shortlist computed it (NaN: not known), ``bound``: per query,
    the shortlist's margin on those scores (inf: not known); :func:`float32_ranked`.
    """

    def __init__(
        self,
        query: np.ndarray,
        row: np.ndarray,
        n_queries: int,
        score: np.ndarray | None = None,
        bound: np.ndarray | None = None,
    ) -> None:
        self.query, self.row, self.n_queries = query, row, n_queries
        self.lengths = np.bincount(query.astype(np.int64), minlength=n_queries)
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        self.score = np.full(len(row), np.nan, np.float32) if score is None else score
        self.bound = np.full(n_queries, np.inf) if bound is None else bound

    @classmethod
    def concat(
        cls, parts: list[tuple[np.ndarray, ...]], n_queries: int, bound: np.ndarray | None = None
    ) -> Candidates:
        """Join parts (query, row[, score]) whose queries come in increasing blocks (one
        part per batch)."""
        if not parts:
            return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), n_queries)
        scored = all(len(p) == 3 for p in parts)
        return cls(
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            n_queries,
            np.concatenate([p[2] for p in parts]) if scored else None,
            bound if scored else None,
        )

    @classmethod
    def from_lists(cls, lists: list[np.ndarray]) -> Candidates:
        """From one array of row positions per query (each in tie-break order)."""
        lengths = [len(c) for c in lists]
        query = np.repeat(np.arange(len(lists), dtype=np.int64), lengths)
        row = np.concatenate([np.asarray(c, np.int64) for c in lists]) if lists else query
        return cls(query, row, len(lists))

    def of(self, q: int) -> np.ndarray:
        """Query ``q``'s rows."""
        return self.row[self.starts[q] : self.starts[q] + self.lengths[q]]

    # a sequence of per-query arrays, as shortlists were before they were stored flat
    def __len__(self) -> int:
        return self.n_queries

    def __getitem__(self, q: int) -> np.ndarray:
        if not -self.n_queries <= q < self.n_queries:
            raise IndexError(q)
        return self.of(q % self.n_queries)

    def __iter__(self) -> Any:
        return (self.of(q) for q in range(self.n_queries))

    def padded(self, queries: np.ndarray) -> np.ndarray:
        """The rows of ``queries`` as (len(queries), L) with -1 after each query's own."""
        lengths = self.lengths[queries]
        width = int(lengths.max()) if len(queries) else 0
        out = np.full((len(queries), width), -1, dtype=np.int64)
        which = np.repeat(np.arange(len(queries)), lengths)
        col = ranks_within(lengths)
        out[which, col] = self.row[np.repeat(self.starts[queries], lengths) + col]
        return out


def ranks_within(counts: np.ndarray) -> np.ndarray:
    """For runs of ``counts[i]`` items laid end to end, each item's place in its run.

    >>> ranks_within(np.array([2, 0, 3])).tolist()
    [0, 1, 0, 1, 2]
    """
    counts = np.asarray(counts, dtype=np.int64)
    return np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)


def _max_norm(x: np.ndarray, chunk: int = 65536) -> float:
    """Largest row norm, in float64 a chunk at a time (no full float64 copy)."""
    best = 0.0
    for start in range(0, len(x), chunk):
        part = np.asarray(x[start : start + chunk], dtype=np.float64)
        best = max(best, float(np.sqrt(np.einsum("ij,ij->i", part, part).max())))
    return best


def exact_rerank(query: np.ndarray, rows: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Rank ``rows`` (C, D), given in tie-break order, by float64 distance to ``query``.

    Returns (positions into ``rows`` of the k nearest, their distances). The sum runs
    over each row alone (numpy's pairwise sum of exact float64 products), so equal rows
    get equal distances wherever they are.
    """
    sim = np.sum(np.asarray(rows, np.float64) * np.asarray(query, np.float64), axis=1)
    dist = np.sqrt(np.clip(2.0 - 2.0 * sim, 0.0, None))
    order = np.argsort(dist, kind="stable")[:k]
    return order, dist[order]


def float32_ranked(candidates: Candidates, k: int, topk: np.ndarray) -> np.ndarray:
    """Which queries' float32 scores already give their exact top k; writes those top k
    into ``topk``.

    A query qualifies when every score it has is known and finite, its best is below
    1 - bound (no float64 distance clips to 0 and ties there), and each of its k best
    is more than ``bound`` above the next: every float32 score is within bound / 2 of
    its float64 value (float32_margin), so the two orders agree and no two are tied.
    """
    c = candidates
    n_q = c.n_queries
    has = c.lengths > 0
    ok = has & (np.bincount(c.query, ~np.isfinite(c.score), minlength=n_q) == 0)
    if not ok.any():
        return ok
    order = np.lexsort((-c.score, c.query))  # best first within each query, stably
    score = c.score[order].astype(np.float64)
    query = c.query[order]
    rank = ranks_within(c.lengths)
    ok[has] &= score[c.starts[has]] < 1.0 - c.bound[has]
    gapped = np.flatnonzero((rank >= 1) & (rank <= k))
    close = score[gapped - 1] - score[gapped] <= c.bound[query[gapped]]
    ok &= np.bincount(query[gapped[close]], minlength=n_q) == 0
    take = (rank < k) & ok[query]
    topk[query[take], rank[take]] = c.row[order][take]
    return ok


def rerank_many(
    queries: np.ndarray, candidates: Candidates | list[np.ndarray], base: np.ndarray, k: int
) -> np.ndarray:
    """``exact_rerank`` of every query's candidate rows of ``base``, as (Q, k) row
    indices padded with -1.

    Queries whose float32 scores already settle their top k take it from them
    (:func:`float32_ranked`); the others are ranked together, those with shortlists of
    about the same length (within a factor of two) in one padded block, a bounded chunk
    at a time; every row is still summed alone, so the result equals the one-query path.
    """
    if not isinstance(candidates, Candidates):
        candidates = Candidates.from_lists(list(candidates))
    topk = np.full((candidates.n_queries, k), -1, dtype=np.int64)
    ranked = float32_ranked(candidates, k, topk)
    lengths = candidates.lengths
    dim = base.shape[1] if base.ndim == 2 else 0
    todo = (lengths > 0) & ~ranked
    bucket = np.ceil(np.log2(np.maximum(lengths, 1))).astype(np.int64)
    for b in np.unique(bucket[todo]):
        group = np.flatnonzero((bucket == b) & todo)
        width = int(lengths[group].max())
        chunk = max(1, SCORE_BUDGET_BYTES // (8 * width * max(dim, 1)))
        for start in range(0, len(group), chunk):
            qs = group[start : start + chunk]
            cand = candidates.padded(qs)  # (G, L), -1 after each query's rows
            valid = cand >= 0
            rows = base[np.where(valid, cand, 0)].astype(np.float64)  # (G, L, D)
            sim = np.sum(rows * np.asarray(queries[qs], np.float64)[:, None, :], axis=2)
            dist = np.where(valid, np.sqrt(np.clip(2.0 - 2.0 * sim, 0.0, None)), np.inf)
            order = np.argsort(dist, axis=1, kind="stable")[:, :k]
            top = np.take_along_axis(cand, order, axis=1)  # padding sorts last: stays -1
            topk[qs, : top.shape[1]] = top
    return topk


def search(
    queries: np.ndarray, base: np.ndarray, k: int, *, backend: str = "auto", batch_size: int = 256
) -> np.ndarray:
    """Exact top-k row indices of ``base`` for every query (Q, k), -1 where N < k.

    Equal to ranking each query by float64 Euclidean distance with ties to the lower
    row index (tests/test_search.py checks it against that brute force).
    """
    index = FlatIndex(base, backend, batch_size)
    return rerank_many(queries, index.shortlist(queries, k), index.base, k)
