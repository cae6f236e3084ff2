"""Localizers: hierarchical (room, then position inside the room(s)) and global.

Descriptors are L2-normalised, so the Euclidean distance is sqrt(2 - 2 cos); both
stages rank by it. All queries of a cell are searched together (vprbench.search:
float32 batches through faiss or numpy, then an exact float64 re-rank), so the recorded
search time is the batch's wall time divided by its queries, an amortised per-query
cost; benchmarks/bench_search.py also times the one-query path. With an approximate
index (vprbench.approximate) the fine stage searches it instead, and the exact search
runs beside it, untimed, for the index's recall (table columns index_recall_1 and
index_recall_k).

Coarse-stage confidence (the paper leaves it undefined; vprbench.confidence): the
distances d_r from the query to each room representative become confidences that sum
to one over rooms, by default scale-free,

    softmax-median: c_r = softmax_r(-d_r / (tau * median_j d_j))   (default, tau = 0.075)
    softmax:        c_r = softmax_r(-d_r / T)                       (T = 0.05)
    inverse:        c_r = (1 / d_r) / sum_j (1 / d_j)

Rule (paper, Sec. 3.1.1): if c_1 < h1 the second-best room is considered, and it goes
to the fine stage with the first when c_2 > h2; otherwise only the first room does.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from vprbench.approximate import EXACT, IndexSpec, build_index, index_recall
from vprbench.confidence import DEFAULT_KIND, confidence_rule, room_confidences
from vprbench.errors import VPRBenchError
from vprbench.search import Candidates, FlatIndex, ranks_within, rerank_many, search_library


def descriptor_distances(query: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Euclidean distances between L2-normalised rows: (Q, D), (M, D) -> (Q, M)."""
    sim = query.astype(np.float64) @ ref.astype(np.float64).T
    return np.sqrt(np.clip(2.0 - 2.0 * sim, 0.0, None))


def choose_rooms(conf: np.ndarray, h1: float, h2: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's two-threshold rule on one query's confidences (R,).

    Returns (room indices sent to the fine stage, confidences of the two best rooms).
    """
    order = np.argsort(-conf, kind="stable")
    top = conf[order[:2]]
    if len(order) > 1 and top[0] < h1 and top[1] > h2:
        return order[:2], top
    return order[:1], top


@dataclass(frozen=True)
class Prediction:
    """Per-query predictions of a localizer (no ground truth involved)."""

    table: pd.DataFrame  # one row per query, see localize_* docstrings
    topk: np.ndarray  # (Q, k) map indices in ranked order, -1 where fewer candidates


def _table(
    room_pred: list[str],
    room_pred2: list[str],
    conf: np.ndarray,
    n_rooms: np.ndarray,
    topk: np.ndarray,
    map_xy: np.ndarray,
    search_ms: float,
    exact_topk: np.ndarray | None = None,
) -> pd.DataFrame:
    best = topk[:, 0] if topk.shape[1] else np.zeros(0, dtype=np.int64)
    table = pd.DataFrame(
        {
            "room_pred": pd.Series(room_pred, dtype=object),
            "room_pred2": pd.Series(room_pred2, dtype=object),
            "confidence1": conf[:, 0],
            "confidence2": conf[:, 1],
            "n_rooms_fine": n_rooms.astype(np.int64),
            "map_index": best.astype(np.int64),
            "x_est": map_xy[best, 0].astype(np.float64),
            "y_est": map_xy[best, 1].astype(np.float64),
            "search_ms": np.full(len(best), search_ms),
        }
    )
    if exact_topk is not None:
        top1, share = index_recall(topk, exact_topk)
        table["index_recall_1"] = top1.astype(np.float64)
        table["index_recall_k"] = share.astype(np.float64)
    return table


class RoomIndex:
    """The fine stage's search: one index per room (exact, a
    :class:`~vprbench.search.FlatIndex`, unless ``spec`` names an approximate one).

    Built once per map (like the map itself, so not search time) and searchable by any
    number of query sets; ``rooms`` gives the order room indices refer to.
    """

    def __init__(
        self,
        map_fine: np.ndarray,
        map_rooms: np.ndarray,
        rooms: np.ndarray,
        backend: str = "auto",
        batch_size: int = 256,
        spec: IndexSpec = EXACT,
    ) -> None:
        map_rooms = np.asarray(map_rooms)
        self.map_fine = map_fine
        self.members = [np.flatnonzero(map_rooms == room) for room in rooms]
        self.indexes = [build_index(map_fine[m], spec, backend, batch_size) for m in self.members]

    def search(self, queries: np.ndarray, sent: list[np.ndarray], k: int) -> np.ndarray:
        """Top-k map indices (Q, k), -1 padded, of each query among the rooms ``sent[q]``.

        Ties go to the room sent first, then to the lower map index.
        """
        n_q = len(queries)
        counts = np.array([len(s) for s in sent], dtype=np.int64)
        query_of = np.repeat(np.arange(n_q, dtype=np.int64), counts)
        slot_of = ranks_within(counts)
        room_of = np.concatenate(sent).astype(np.int64) if n_q else query_of
        query, slot, row = [query_of[:0]], [slot_of[:0]], [query_of[:0]]
        score = [np.zeros(0, np.float32)]
        bound = np.full(n_q, -np.inf)  # a query's bound: the largest of its rooms'
        picks = {r: np.flatnonzero(room_of == r) for r in np.unique(room_of)}
        library = search_library([(len(self.members[r]), len(p)) for r, p in picks.items()])
        for r, pick in picks.items():
            found = self.indexes[r].shortlist(queries[query_of[pick]], k, library)
            query.append(query_of[pick][found.query])
            slot.append(slot_of[pick][found.query])
            row.append(self.members[r][found.row])
            score.append(found.score)
            np.maximum.at(bound, query_of[pick], found.bound)
        query, slot, row, score = (np.concatenate(a) for a in (query, slot, row, score))
        # rooms in the order they were sent on, each in map order: the tie-break
        order = np.lexsort((row, slot, query))
        found = Candidates(query[order], row[order], n_q, score[order], bound)
        return rerank_many(queries, found, self.map_fine, k)


def search_hierarchical(
    index: RoomIndex,
    query_coarse: np.ndarray,
    query_fine: np.ndarray,
    rep_coarse: np.ndarray,
    *,
    h1: float = 0.5,
    h2: float = 0.1,
    confidence: str = DEFAULT_KIND,
    temperature: float | None = None,
    k: int = 5,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """The hierarchical rule on a built index: per query (rooms sent on, their two best
    confidences), and the (Q, k) top map indices. What ``search_ms`` times."""
    conf = room_confidences(descriptor_distances(query_coarse, rep_coarse), confidence, temperature)
    chosen = [choose_rooms(c, h1, h2) for c in conf]
    return chosen, index.search(query_fine, [c for c, _ in chosen], k)


class HierarchicalLocalizer:
    """The hierarchical localizer of one map: its indexes built once (like the map, not
    search time), then any number of query sets located against it.

    Shapes: rep_coarse (R, Dc) with room names rep_rooms (R,), map_fine (M, Df) with
    map_rooms (M,) and positions map_xy (M, 2). ``index``: the fine stage's index per
    room; with an approximate one the exact indexes are built too, for its recall.
    """

    def __init__(
        self,
        rep_coarse: np.ndarray,
        rep_rooms: np.ndarray,
        map_fine: np.ndarray,
        map_rooms: np.ndarray,
        map_xy: np.ndarray,
        *,
        h1: float = 0.5,
        h2: float = 0.1,
        confidence: str = DEFAULT_KIND,
        temperature: float | None = None,
        k: int = 5,
        backend: str = "auto",
        batch_size: int = 256,
        index: IndexSpec = EXACT,
    ) -> None:
        self.rep_rooms = np.asarray(rep_rooms)
        if len(np.unique(self.rep_rooms)) != len(self.rep_rooms):
            raise VPRBenchError("room representatives must be one per room")
        self.rep_coarse, self.map_xy, self.k = rep_coarse, map_xy, k
        # the rule that makes the predictions, its confidence's defaults resolved:
        # {"h1", "h2", "confidence": {"kind", "temperature" (not for inverse)}}
        self.rule = {"h1": h1, "h2": h2, "confidence": confidence_rule(confidence, temperature)}
        self.rooms = RoomIndex(map_fine, map_rooms, self.rep_rooms, backend, batch_size, index)
        self.exact = None
        if not index.exact:
            self.exact = RoomIndex(map_fine, map_rooms, self.rep_rooms, backend, batch_size)

    def locate(self, query_coarse: np.ndarray, query_fine: np.ndarray) -> Prediction:
        """See :func:`localize_hierarchical`."""
        n_q = len(query_coarse)
        start = time.perf_counter()
        conf = self.rule["confidence"]
        chosen, topk = search_hierarchical(
            self.rooms, query_coarse, query_fine, self.rep_coarse, k=self.k,
            h1=self.rule["h1"], h2=self.rule["h2"],
            confidence=conf["kind"], temperature=conf.get("temperature"),
        )  # fmt: skip
        per_query = (time.perf_counter() - start) * 1e3 / max(n_q, 1)
        exact = None
        if self.exact is not None:  # untimed: the reference, not the search
            exact = self.exact.search(query_fine, [c for c, _ in chosen], self.k)
        top_conf = np.zeros((n_q, 2))
        for q, (_, top) in enumerate(chosen):
            top_conf[q, : len(top)] = top
        table = _table(
            [str(self.rep_rooms[c[0]]) for c, _ in chosen],
            [str(self.rep_rooms[c[1]]) if len(c) > 1 else "" for c, _ in chosen],
            top_conf,
            np.array([len(c) for c, _ in chosen], dtype=np.int64),
            topk,
            self.map_xy,
            per_query,
            exact,
        )
        return Prediction(table, topk)


class GlobalLocalizer:
    """The single-step localizer of one map (map_fine (M, D), map_xy (M, 2)): its index
    built once, then any number of query sets located against it."""

    def __init__(
        self,
        map_fine: np.ndarray,
        map_xy: np.ndarray,
        *,
        k: int = 5,
        backend: str = "auto",
        batch_size: int = 256,
        index: IndexSpec = EXACT,
    ) -> None:
        self.map_xy, self.k = map_xy, k
        self.searcher = build_index(map_fine, index, backend, batch_size)
        self.exact = None if index.exact else FlatIndex(map_fine, backend, batch_size)

    def locate(self, query_fine: np.ndarray) -> Prediction:
        """See :func:`localize_global`."""
        n_q = len(query_fine)
        start = time.perf_counter()
        found = self.searcher.shortlist(query_fine, self.k)
        topk = rerank_many(query_fine, found, self.searcher.base, self.k)
        per_query = (time.perf_counter() - start) * 1e3 / max(n_q, 1)
        exact = None
        if self.exact is not None:  # untimed: the reference, not the search
            shortlist = self.exact.shortlist(query_fine, self.k)
            exact = rerank_many(query_fine, shortlist, self.exact.base, self.k)
        table = _table(
            [""] * n_q,
            [""] * n_q,
            np.full((n_q, 2), np.nan),
            np.zeros(n_q, dtype=np.int64),
            topk,
            self.map_xy,
            per_query,
            exact,
        )
        return Prediction(table, topk)


L = TypeVar("L", "HierarchicalLocalizer", "GlobalLocalizer")


class LocalizerCache:
    """The localizer built last, reused while its map and options stay the same.

    The cells of a query-only sweep (VPR-C, ``apply_to: queries``) share the map's
    descriptors, so their indexes (an approximate one takes minutes at a million rows)
    are built once, not once per cell. The key digests every array the localizer is
    built from and its options, so any other map gets a new localizer.
    """

    def __init__(self) -> None:
        self.key: str | None = None
        self.localizer: Any = None
        # the cell tasks of a Dask worker with several threads share one cache: a task
        # gets the localizer it asked for, never one another thread has just put here
        self._lock = threading.Lock()

    def get(self, cls: type[L], *arrays: np.ndarray, **options: Any) -> L:
        """``cls(*arrays, **options)``, or the same localizer built last time."""
        key = content_key(cls.__name__, arrays, options)
        with self._lock:
            if key == self.key:
                return self.localizer
            self.key, self.localizer = None, None  # the old indexes go before new ones come
        localizer = cls(*arrays, **options)
        with self._lock:
            self.key, self.localizer = key, localizer
        return localizer

    def clear(self) -> None:
        """Let the last localizer go (its indexes can hold gigabytes at a million rows)."""
        with self._lock:
            self.key, self.localizer = None, None


def content_key(name: str, arrays: tuple[np.ndarray, ...], options: dict[str, Any]) -> str:
    """A digest of a name, the arrays' shapes, dtypes and values, and the options."""
    text = repr((name, sorted(options.items())))
    digest = hashlib.blake2b(text.encode(), digest_size=20)
    for array in arrays:
        array = np.asarray(array)
        digest.update(f"|{array.shape}{array.dtype.str}|".encode())
        if array.dtype == object:
            digest.update("\0".join(map(str, array.ravel())).encode())
        else:
            digest.update(np.ascontiguousarray(array).data)
    return digest.hexdigest()


def localize_hierarchical(
    query_coarse: np.ndarray,
    query_fine: np.ndarray,
    rep_coarse: np.ndarray,
    rep_rooms: np.ndarray,
    map_fine: np.ndarray,
    map_rooms: np.ndarray,
    map_xy: np.ndarray,
    **options: Any,
) -> Prediction:
    """Coarse room retrieval against one representative per room, then fine NN search.

    Shapes: query_* (Q, D*), the map as for :class:`HierarchicalLocalizer`, whose
    keyword options (h1, h2, confidence, temperature, k, backend, batch_size, index)
    this takes. Table columns: room_pred, room_pred2 ('' when only one room went on),
    confidence1, confidence2, n_rooms_fine, map_index, x_est, y_est, search_ms, and
    with an approximate index index_recall_1 and index_recall_k (against the exact
    search of the same rooms).

    All queries are searched together (vprbench.search: one exact index per room,
    float32 batches of ``batch_size`` queries, float64 re-rank); ties go to the first
    room sent on, then the lower map index. ``search_ms`` is the wall time of the
    whole search divided by the number of queries (amortised, not a one-query latency).
    """
    localizer = HierarchicalLocalizer(rep_coarse, rep_rooms, map_fine, map_rooms, map_xy, **options)
    return localizer.locate(query_coarse, query_fine)


def localize_global(
    query_fine: np.ndarray, map_fine: np.ndarray, map_xy: np.ndarray, **options: Any
) -> Prediction:
    """Single-step retrieval: nearest neighbour over the whole map.

    Keyword options as for :class:`GlobalLocalizer` (k, backend, batch_size, index).
    Table columns: map_index, x_est, y_est, search_ms (room columns are left empty).
    Searched batched like the fine stage of localize_hierarchical (ties to the lower map
    index; ``search_ms`` amortised over the queries; ``index`` likewise).
    """
    return GlobalLocalizer(map_fine, map_xy, **options).locate(query_fine)
