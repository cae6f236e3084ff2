"""Robustness summaries of severity sweeps: area under the error curve, drop, CE and mCE.

One row per degradation curve, i.e. per (environment, model, perturbation, apply_to,
train_size, seed, condition, metric); ``condition = "avg"`` is the unweighted mean over
the conditions at each level, as in the paper's tables. With E(s) = 100 - metric(s):

- ``auc_error`` = trapezoid of E over the actual levels / (max level - min level): the
  mean error (%) over the severity range, so sweeps with uneven or different level grids
  stay comparable (one level only: that error);
- ``clean`` = metric at the smallest level (0, or 1 for motion blur), ``worst`` = metric
  at the largest, ``relative_drop`` = (clean - worst) / clean (a fraction);
- ``ce`` = auc_error / auc_error of the reference model and ``relative_ce`` =
  (auc_error - clean_error) / (ref auc_error - ref clean_error), ImageNet-C's corruption
  error and relative CE (Hendrycks & Dietterich 2019) with the sum over severities
  replaced by the normalized area. They only mean something against a pinned reference.

With ``area="severities"`` (the corruption suite, :mod:`vprbench.report.vprc`) the area
is instead the mean error over every level but the smallest (the clean one): then ``ce``
is ImageNet-C's sum_s E(s) / sum_s E_ref(s) over severities 1-5 exactly, and
``relative_ce`` its sum_s (E(s) - E_clean) / sum_s (E_ref(s) - E_ref_clean).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.results import write_table

#: What identifies one model's curve; the reference is matched on all of them but model.
CURVE_KEYS = ["environment", "model", "perturbation", "apply_to", "train_size", "seed"]
#: Keys a reference may leave fixed (an untrained baseline has one train_size, one seed):
#: when the reference has a single value, it serves every value of the compared model.
BROADCAST_KEYS = ["train_size", "seed"]
AVG = "avg"
COLUMNS = [
    *CURVE_KEYS,
    "condition",
    "metric",
    "n_levels",
    "level_min",
    "level_max",
    "clean",
    "worst",
    "clean_error",
    "auc_error",
    "relative_drop",
    "reference",
    "ce",
    "relative_ce",
]


def robustness_table(
    summary: pd.DataFrame,
    reference: str | None = None,
    metrics: Sequence[str] = ("room_accuracy", "recall_at_1"),
    area: Literal["trapezoid", "severities"] = "trapezoid",
) -> pd.DataFrame:
    """One row per degradation curve of ``summary`` (columns ``COLUMNS``).

    Rows whose metric is NaN (room accuracy in global mode) are dropped. ``ce`` and
    ``relative_ce`` are NaN without a reference, where the reference has no matching
    curve, or where its denominator is 0.
    """
    required = ["model", "perturbation", "level", "condition", *metrics]
    missing = [c for c in required if c not in summary]
    if missing:
        raise VPRBenchError(f"summary lacks the column(s) {', '.join(missing)}")
    models = sorted(summary["model"].astype(str).unique())
    if reference is not None and reference not in models:
        raise VPRBenchError(f"unknown reference model {reference!r}; models: {', '.join(models)}")

    long = _long(summary, metrics)
    if long.empty:
        return pd.DataFrame(columns=COLUMNS)
    per_level = long.groupby([*CURVE_KEYS, "metric", "level"], sort=False, dropna=False)
    avg = per_level["value"].mean().reset_index().assign(condition=AVG)
    long = pd.concat([long, avg], ignore_index=True)

    curve = [*CURVE_KEYS, "condition", "metric"]
    rows = [
        {**dict(zip(curve, key, strict=True)), **_curve(group, area)}
        for key, group in long.groupby(curve, sort=False, dropna=False)
    ]
    table = pd.DataFrame(rows)
    table = _with_ce(table, reference)
    # grouped as the summary lists them: metric, then conditions with the average last
    order = [*CURVE_KEYS, "metric", "condition"]
    ranks = {k: table[k].map({v: i for i, v in enumerate(dict.fromkeys(table[k]))}) for k in order}
    table = table.loc[pd.DataFrame(ranks).sort_values(order, kind="stable").index]
    return table[COLUMNS].reset_index(drop=True)


def mean_ce(table: pd.DataFrame) -> pd.DataFrame:
    """ImageNet-C's mCE: the mean of ``ce`` (and ``relative_ce``) over the perturbations.

    One row per (environment, model, apply_to, train_size, seed, condition, metric).
    The unperturbed curve ("none") is not a corruption and is left out. A missing CE
    for any perturbation makes the mean NaN, so models are never ranked on different
    perturbation sets.
    """
    keys = [k for k in CURVE_KEYS if k != "perturbation"] + ["condition", "metric"]
    rows = table[table["perturbation"] != "none"]
    if rows.empty:
        return pd.DataFrame(columns=[*keys, "n_perturbations", "mce", "relative_mce"])
    grouped = rows.groupby(keys, sort=False, dropna=False)
    out = grouped.agg(
        n_perturbations=("perturbation", "nunique"),
        mce=("ce", lambda s: s.mean(skipna=False)),
        relative_mce=("relative_ce", lambda s: s.mean(skipna=False)),
    )
    return out.reset_index()


def write_robustness(summary: pd.DataFrame, path: Path, reference: str | None = None) -> Path:
    """Write ``robustness_table(summary, reference)`` to ``path`` (robustness.csv)."""
    return write_table(path, robustness_table(summary, reference))


def _long(summary: pd.DataFrame, metrics: Sequence[str]) -> pd.DataFrame:
    """(curve keys, condition, level, metric, value), NaN values dropped."""
    frame = summary.copy()
    for key in CURVE_KEYS:  # older summaries lack some keys: one value for all rows
        if key not in frame:
            frame[key] = "" if key != "seed" else 0
    frame = attach_clean_rows(frame)
    long = frame.melt(
        id_vars=[*CURVE_KEYS, "condition", "level"],
        value_vars=list(metrics),
        var_name="metric",
        value_name="value",
    ).dropna(subset=["value"])
    dup = long.duplicated([*CURVE_KEYS, "condition", "metric", "level"])
    if dup.any():
        first = long[dup].iloc[0]
        raise VPRBenchError(
            f"several summary rows for {first['model']} / {first['perturbation']} at level "
            f"{first['level']:g} ({first['condition']}): {', '.join(CURVE_KEYS)} do not "
            "identify a curve"
        )
    long["level"] = long["level"].astype(float)
    return long


def attach_clean_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Copy a sweep's clean row written with apply_to = "none" to every apply_to curve of
    that sweep, so each curve starts at its clean point (kept as is where none exists)."""
    if "apply_to" not in frame:
        return frame
    sweep = [k for k in CURVE_KEYS if k != "apply_to" and k in frame]
    loose = (frame["apply_to"] == "none") & (frame["perturbation"] != "none")
    if not loose.any():
        return frame
    curves = frame.loc[~loose & (frame["perturbation"] != "none"), [*sweep, "apply_to"]]
    curves = curves.drop_duplicates()
    clean = frame[loose].merge(curves, on=sweep, how="left", suffixes=("_row", ""), indicator=True)
    clean["apply_to"] = clean["apply_to"].where(clean["_merge"] == "both", "none")
    clean = clean.drop(columns=["apply_to_row", "_merge"])
    return pd.concat([frame[~loose], clean], ignore_index=True)


def _curve(group: pd.DataFrame, area: str = "trapezoid") -> dict[str, float]:
    """The numbers of one curve (rows: level, value)."""
    group = group.sort_values("level")
    levels = group["level"].to_numpy(dtype=np.float64)
    values = group["value"].to_numpy(dtype=np.float64)
    errors = 100.0 - values
    span = levels[-1] - levels[0]
    if area == "severities":
        auc = float(errors[1:].mean()) if len(errors) > 1 else float(errors[0])
    else:
        auc = float(np.trapezoid(errors, levels) / span) if span > 0 else float(errors[0])
    clean, worst = float(values[0]), float(values[-1])
    return {
        "n_levels": len(levels),
        "level_min": float(levels[0]),
        "level_max": float(levels[-1]),
        "clean": clean,
        "worst": worst,
        "clean_error": 100.0 - clean,
        "auc_error": auc,
        "relative_drop": (clean - worst) / clean if clean != 0 else np.nan,
    }


def _with_ce(table: pd.DataFrame, reference: str | None) -> pd.DataFrame:
    table = table.assign(reference=reference or "", ce=np.nan, relative_ce=np.nan)
    if reference is None:
        return table
    ref = table[table["model"] == reference]
    match = [k for k in CURVE_KEYS if k != "model"] + ["condition", "metric"]
    for key in BROADCAST_KEYS:
        if ref[key].nunique() == 1:
            match.remove(key)
    ref = ref[[*match, "auc_error", "clean_error"]].drop_duplicates(match)
    ref = ref.rename(columns={"auc_error": "ref_auc", "clean_error": "ref_clean"})
    merged = table.merge(ref, on=match, how="left")
    ref_gap = merged["ref_auc"] - merged["ref_clean"]
    # means of percentages carry ~1e-14 of rounding: a gap that small is a zero gap
    eps = 1e-9
    merged["ce"] = merged["auc_error"] / merged["ref_auc"].where(merged["ref_auc"].abs() > eps)
    merged["relative_ce"] = (merged["auc_error"] - merged["clean_error"]) / ref_gap.where(
        ref_gap.abs() > eps
    )
    return merged.drop(columns=["ref_auc", "ref_clean"])
