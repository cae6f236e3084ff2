"""Scoring: per-query correctness against ground truth, and the summary metrics.

Defined once here and used by every report, so a number means the same everywhere:
- room accuracy (%): share of queries whose top-1 coarse room is the true room;
- Recall@1 (%): share of queries whose estimate lies within ``d`` metres of the truth,
  strictly (error < d), as the paper counts a query "at a distance lower than" d (0.5 m
  on COLD); an estimate exactly d away is a miss;
- Recall@k (%): share of queries with a map image closer than ``d`` among the first k ranked
  candidates of the fine stage (in hierarchical mode, candidates of the retrieved rooms);
- mean / median localization error (m) of the top-1 estimate.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from vprbench.localize import Prediction

#: Bumped whenever scoring or the record columns change, so stored cells are rescored:
#: 2 = success strictly within d (error < d), and the ``mode`` column.
SCORING_VERSION = 2

#: What identifies a cell of the run matrix; per-query records and summary rows carry them.
CELL_KEYS = [
    "cell",
    "model",
    "describer_coarse",
    "describer_fine",
    "loss_coarse",
    "loss_fine",
    "perturbation",
    "level",
    "apply_to",
    "train_size",
    "environment",
    "seed",
    "mode",  # hierarchical | global: the paper's baseline is the untrained global one
]

#: Text columns of per-query records; empty strings must survive a CSV round trip.
STRING_COLUMNS = [
    *(key for key in CELL_KEYS if key not in ("level", "seed")),
    "query_id",
    "sequence",
    "condition",
    "room_true",
    "room_pred",
    "room_pred2",
    "map_id",
]


def restore_strings(records: pd.DataFrame) -> pd.DataFrame:
    """Undo what CSV does to text columns (empty -> NaN, "all" vs numbers)."""
    for col in STRING_COLUMNS:
        if col in records:
            values = records[col]  # filled as objects: a float column takes no "" (pandas 4)
            records[col] = values.astype(object).where(values.notna(), "").astype(str)
    return records


def score_queries(
    queries: pd.DataFrame, map_table: pd.DataFrame, prediction: Prediction, d: float
) -> pd.DataFrame:
    """Join predictions with ground truth: one record per query.

    Adds room_true, room_correct (NA without rooms), room_in_fine, error_m, correct
    (error < d, strictly), first_correct_rank (1-based within the top k, 0 if none) and map_id.
    """
    pred = prediction.table.reset_index(drop=True)
    map_xy = map_table[["x", "y"]].to_numpy(dtype=np.float64)
    query_xy = queries[["x", "y"]].to_numpy(dtype=np.float64)
    topk = prediction.topk
    valid = topk >= 0
    cand_xy = map_xy[np.where(valid, topk, 0)]  # (Q, k, 2)
    cand_ok = valid & (np.linalg.norm(cand_xy - query_xy[:, None, :], axis=2) < d)
    first = np.where(cand_ok.any(axis=1), cand_ok.argmax(axis=1) + 1, 0)

    has_rooms = (pred["room_pred"] != "").all()
    room_true = queries["room"].to_numpy()
    records = pd.DataFrame(
        {
            "query_id": queries["id"].to_numpy(),
            "sequence": queries["sequence"].to_numpy(),
            "condition": queries["condition"].to_numpy(),
            "room_true": room_true,
            "x_true": query_xy[:, 0],
            "y_true": query_xy[:, 1],
        }
    )
    records = pd.concat([records, pred], axis=1)
    if has_rooms:
        records["room_correct"] = records["room_pred"] == room_true
        records["room_in_fine"] = records["room_correct"] | (records["room_pred2"] == room_true)
    else:
        records["room_correct"] = pd.NA
        records["room_in_fine"] = pd.NA
    records["map_id"] = map_table["id"].to_numpy()[pred["map_index"].to_numpy()]
    records["error_m"] = np.hypot(
        records["x_est"] - query_xy[:, 0], records["y_est"] - query_xy[:, 1]
    )
    records["correct"] = records["error_m"] < d
    records["first_correct_rank"] = first
    return records


#: Per-query columns of a cell searched with an approximate index: whether its top 1 is
#: the exact top 1, and the share of the exact top k it found (vprbench.approximate).
INDEX_RECALL_COLUMNS = ("index_recall_1", "index_recall_k")


def recall_columns(k: int) -> list[int]:
    """The recall@k cut-offs reported: always 1 and 5, and k when it differs."""
    return sorted({1, 5, k})


def summarize(records: pd.DataFrame, by: Sequence[str], k: int = 5) -> pd.DataFrame:
    """Summary metrics per group of per-query records (percentages 0-100)."""

    def one(group: pd.DataFrame) -> pd.Series:
        rank = group["first_correct_rank"].to_numpy()
        row = {"n_queries": len(group)}
        room = group["room_correct"]
        row["room_accuracy"] = (
            float(room.astype(float).mean() * 100) if room.notna().all() else np.nan
        )
        for cut in recall_columns(k):
            row[f"recall_at_{cut}"] = float(((rank >= 1) & (rank <= cut)).mean() * 100)
        row["mean_error_m"] = float(group["error_m"].mean())
        row["median_error_m"] = float(group["error_m"].median())
        row["mean_rooms_fine"] = float(group["n_rooms_fine"].mean())
        row["search_ms_per_query"] = float(group["search_ms"].mean())
        for column in INDEX_RECALL_COLUMNS:  # an approximate index's, against exact
            if column in group:
                row[column.replace("recall_", "recall_at_")] = float(group[column].mean() * 100)
        return pd.Series(row)

    out = records.groupby(list(by), sort=False).apply(one, include_groups=False).reset_index()
    out["n_queries"] = out["n_queries"].astype(int)
    return out
