"""Which summary rows an experiment table shows: the selection rules its tables share.

- ``where`` keeps the rows whose columns equal the given values (``{"seed": 0}``); an
  unknown column is an error (:func:`select_rows`).
- Rows that differ only in ``seed`` are replicates: their values are averaged (the
  seeds used are in ``table.attrs["seeds"]`` and in the written captions). Any other
  duplicate (two cells, protocols or models for one table entry) is an error that names
  the columns in which the rows differ, unless their values agree exactly
  (:func:`collapse_seeds`).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.metrics import CELL_KEYS

#: The label of an untrained model in ``loss_coarse`` / ``loss_fine``.
BASELINE = "none"
#: Columns that identify a row (seeds are averaged over); a duplicate names those that differ.
IDENTITY = ("protocol", *(key for key in CELL_KEYS if key not in ("seed", "mode")))


def row_modes(rows: pd.DataFrame) -> pd.Series:
    """Each row's localization mode: its ``mode``, else "global" where room accuracy is empty."""
    room = rows["room_accuracy"] if "room_accuracy" in rows else rows["room_correct"]
    derived = pd.Series(np.where(room.isna(), "global", "hierarchical"), index=rows.index)
    if "mode" not in rows:
        return derived
    mode = rows["mode"].astype(str)
    return mode.where(mode.isin(["global", "hierarchical"]), derived)


def require_columns(summary: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in summary]
    if missing:
        raise VPRBenchError(f"summary lacks the column(s) {', '.join(missing)}")


def select_rows(summary: pd.DataFrame, where: dict[str, Any] | None) -> pd.DataFrame:
    """Rows whose columns equal ``where``'s values (as given, or as text: "500" == 500)."""
    rows = summary
    for column, value in (where or {}).items():
        if column not in rows:
            close = difflib.get_close_matches(column, list(map(str, summary.columns)), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise VPRBenchError(f"where: unknown column {column!r}{hint}")
        rows = rows[(rows[column] == value) | (rows[column].astype(str) == str(value))]
    if rows.empty:
        raise VPRBenchError(f"no summary rows match where={where}")
    return rows


def collapse_seeds(rows: pd.DataFrame, keys: list[str], metric: str) -> pd.Series:
    """``metric`` per ``keys``, averaged over seeds; other duplicates must agree."""
    by = [*keys, "seed"] if "seed" in rows else list(keys)
    for key, group in rows.groupby(by, sort=False, dropna=False):
        values = group[metric].to_numpy(float)
        if not np.allclose(values, values[0], rtol=0, atol=1e-9, equal_nan=True):
            differ = [c for c in IDENTITY if c in group and group[c].astype(str).nunique() > 1] or [
                "nothing the summary records"
            ]
            where = ", ".join(f"{k}={v}" for k, v in zip(by, key, strict=True))
            raise VPRBenchError(
                f"{len(group)} rows with {where} disagree on {metric} (they differ in "
                f"{', '.join(differ)}); narrow them with where"
            )
    first = rows.groupby(by, sort=False, dropna=False)[metric].first()
    if "seed" not in rows:
        return first
    return first.groupby(level=list(range(len(keys))), sort=False).mean()


def seeds_of(rows: pd.DataFrame) -> list[Any]:
    return sorted(rows["seed"].unique().tolist()) if "seed" in rows else []


def seeds_note(table: pd.DataFrame) -> str:
    seeds = table.attrs.get("seeds", [])
    if len(seeds) < 2:
        return ""
    return f" Mean over seeds {', '.join(map(str, seeds))}."
