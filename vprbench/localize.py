"""Localizers: hierarchical (room, then position inside the room(s)) and global.

Descriptors are L2-normalised, so the Euclidean distance is sqrt(2 - 2 cos); both
stages rank by it. Queries are localized one at a time, as a robot would, so the
recorded search time is a real per-query latency and not a share of a batch.

Coarse-stage confidence (the paper leaves it undefined): the distances d_r from the
query to each room representative become confidences that sum to one over rooms,

    softmax:  c_r = exp(-d_r / T) / sum_j exp(-d_j / T)      (default, T = 0.05)
    inverse:  c_r = (1 / d_r) / sum_j (1 / d_j)

Rule (paper, Sec. 3.1.1): if c_1 < h1 the second-best room is considered, and it goes
to the fine stage with the first when c_2 > h2; otherwise only the first room does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError


def descriptor_distances(query: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Euclidean distances between L2-normalised rows: (Q, D), (M, D) -> (Q, M)."""
    sim = query.astype(np.float64) @ ref.astype(np.float64).T
    return np.sqrt(np.clip(2.0 - 2.0 * sim, 0.0, None))


def room_confidences(
    dist: np.ndarray, kind: str = "softmax", temperature: float = 0.05
) -> np.ndarray:
    """Turn distances to room representatives (Q, R) into confidences (Q, R) summing to 1."""
    if kind == "softmax":
        logits = -dist / temperature
        logits -= logits.max(axis=1, keepdims=True)
        weights = np.exp(logits)
    elif kind == "inverse":
        weights = 1.0 / np.maximum(dist, 1e-12)
    else:
        raise VPRBenchError(f"unknown confidence kind {kind!r} (expected softmax or inverse)")
    return weights / weights.sum(axis=1, keepdims=True)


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


def _nearest(dist: np.ndarray, candidates: np.ndarray, k: int) -> np.ndarray:
    """The k nearest ``candidates`` given their distances ``dist``, padded with -1."""
    order = candidates[np.argsort(dist, kind="stable")[:k]]
    return np.pad(order, (0, k - len(order)), constant_values=-1)


def localize_hierarchical(
    query_coarse: np.ndarray,
    query_fine: np.ndarray,
    rep_coarse: np.ndarray,
    rep_rooms: np.ndarray,
    map_fine: np.ndarray,
    map_rooms: np.ndarray,
    map_xy: np.ndarray,
    *,
    h1: float = 0.5,
    h2: float = 0.1,
    confidence: str = "softmax",
    temperature: float = 0.05,
    k: int = 5,
) -> Prediction:
    """Coarse room retrieval against one representative per room, then fine NN search.

    Shapes: query_* (Q, D*), rep_coarse (R, Dc) with room names rep_rooms (R,),
    map_fine (M, Df) with map_rooms (M,) and positions map_xy (M, 2).
    Table columns: room_pred, room_pred2 ('' when only one room went on), confidence1,
    confidence2, n_rooms_fine, map_index, x_est, y_est, search_ms.
    """
    rep_rooms = np.asarray(rep_rooms)
    map_rooms = np.asarray(map_rooms)
    if len(np.unique(rep_rooms)) != len(rep_rooms):
        raise VPRBenchError("room representatives must be one per room")
    candidates_of = {room: np.flatnonzero(map_rooms == room) for room in rep_rooms}
    rows, topk = [], np.full((len(query_coarse), k), -1, dtype=np.int64)
    for q in range(len(query_coarse)):
        start = time.perf_counter()
        rep_dist = descriptor_distances(query_coarse[q : q + 1], rep_coarse)  # (1, R)
        conf = room_confidences(rep_dist, confidence, temperature)[0]
        chosen, top_conf = choose_rooms(conf, h1, h2)
        candidates = np.concatenate([candidates_of[rep_rooms[r]] for r in chosen])
        fine_dist = descriptor_distances(query_fine[q : q + 1], map_fine[candidates])[0]
        ranked = _nearest(fine_dist, candidates, k)
        elapsed = (time.perf_counter() - start) * 1e3
        topk[q] = ranked
        best = ranked[0]
        rows.append(
            {
                "room_pred": rep_rooms[chosen[0]],
                "room_pred2": rep_rooms[chosen[1]] if len(chosen) > 1 else "",
                "confidence1": float(top_conf[0]),
                "confidence2": float(top_conf[1]) if len(top_conf) > 1 else 0.0,
                "n_rooms_fine": len(chosen),
                "map_index": int(best),
                "x_est": float(map_xy[best, 0]),
                "y_est": float(map_xy[best, 1]),
                "search_ms": elapsed,
            }
        )
    return Prediction(pd.DataFrame(rows), topk)


def localize_global(
    query_fine: np.ndarray, map_fine: np.ndarray, map_xy: np.ndarray, *, k: int = 5
) -> Prediction:
    """Single-step retrieval: nearest neighbour over the whole map.

    Table columns: map_index, x_est, y_est, search_ms (room columns are left empty).
    """
    everything = np.arange(len(map_fine))
    rows, topk = [], np.full((len(query_fine), k), -1, dtype=np.int64)
    for q in range(len(query_fine)):
        start = time.perf_counter()
        dist = descriptor_distances(query_fine[q : q + 1], map_fine)[0]
        ranked = _nearest(dist, everything, k)
        elapsed = (time.perf_counter() - start) * 1e3
        topk[q] = ranked
        best = ranked[0]
        rows.append(
            {
                "room_pred": "",
                "room_pred2": "",
                "confidence1": np.nan,
                "confidence2": np.nan,
                "n_rooms_fine": 0,
                "map_index": int(best),
                "x_est": float(map_xy[best, 0]),
                "y_est": float(map_xy[best, 1]),
                "search_ms": elapsed,
            }
        )
    return Prediction(pd.DataFrame(rows), topk)
