"""The VPR-C suite's scores: per-type Recall@1 and room accuracy, CE, mCE, relative mCE, mRR.

Built on :mod:`vprbench.report.robustness`: the pinned reference's per-severity results
(:mod:`vprbench.perturb.vprc_reference`) are added to the run's summary as one more model,
``REFERENCE_MODEL``, and ``robustness_table(..., area="severities")`` computes
ImageNet-C's CE and relative CE against it, ``mean_ce`` their means over the types.
The reference is used only where the run's environment is the one it was computed on
(same dataset fingerprint, i.e. the same world, world parameters and image records);
elsewhere CE is NaN and only the resilience rates are reported.

- ``ce = sum_s E(s) / sum_s E_ref(s)`` (E = 100 - metric, s = severities 1-5);
- ``relative_ce = sum_s (E(s) - E(0)) / sum_s (E_ref(s) - E_ref(0))``;
- ``rr`` (resilience rate) = ``mean_s metric(s) / metric(0)``; mRR its mean over types.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.perturb.vprc import PREFIX, SEVERITIES, SUITE
from vprbench.report.robustness import AVG, mean_ce, robustness_table
from vprbench.results import write_table, write_text

REFERENCE_MODEL = f"{SUITE} reference (efficientnet-lite0, untrained)"
METRICS = ("room_accuracy", "recall_at_1")


def reference_rows(
    reference: Mapping[str, Any], environment: str, like: pd.DataFrame
) -> pd.DataFrame:
    """The pinned reference as summary rows of ``environment`` (keys copied from ``like``)."""
    rows = pd.DataFrame(reference["rows"])
    rows = rows.assign(
        environment=environment,
        model=REFERENCE_MODEL,
        apply_to="queries",
    )
    for key in ("train_size", "seed"):
        if key in like:
            rows[key] = like[key].iloc[0]
    return rows


def suite_tables(
    summary: pd.DataFrame,
    fingerprints: Mapping[str, str] | None = None,
    reference: Mapping[str, Any] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per type, overall) tables of the suite cells of ``summary``.

    ``fingerprints``: environment -> dataset fingerprint of the run; ``reference``: the
    pinned reference (default :data:`vprbench.perturb.vprc_reference.REFERENCE`).
    """
    if reference is None:
        from vprbench.perturb.vprc_reference import REFERENCE as reference
    rows = summary[summary["perturbation"].astype(str).str.startswith(PREFIX)].copy()
    if rows.empty:
        return pd.DataFrame(), pd.DataFrame()
    parts = [rows]
    matched = [
        env
        for env, fp in (fingerprints or {}).items()
        if reference and fp == reference.get("fingerprint") and env == reference.get("environment")
    ]
    for env in matched:
        parts.append(reference_rows(reference, env, rows[rows["environment"] == env]))
    joined = pd.concat(parts, ignore_index=True)
    ref_name = REFERENCE_MODEL if matched else None
    table = robustness_table(joined, reference=ref_name, metrics=METRICS, area="severities")
    per_type = _per_type(joined, table)
    overall = mean_ce(table)
    rr = per_type.groupby(
        ["environment", "model", "condition", "metric"], sort=False, dropna=False
    )["rr"].agg(lambda s: s.mean(skipna=False))
    overall = overall.merge(
        rr.rename("mrr").reset_index(), on=["environment", "model", "condition", "metric"]
    )
    clean = per_type.groupby(
        ["environment", "model", "condition", "metric"], sort=False, dropna=False
    )["s0"].first()
    overall = overall.merge(
        clean.rename("clean").reset_index(), on=["environment", "model", "condition", "metric"]
    )
    overall.insert(0, "suite", SUITE)
    per_type.insert(0, "suite", SUITE)
    return per_type, overall


def _per_type(joined: pd.DataFrame, table: pd.DataFrame) -> pd.DataFrame:
    """One row per (environment, model, type, condition incl. avg, metric): s0..s5, CE, rr."""
    long = joined.melt(
        id_vars=["environment", "model", "perturbation", "condition", "level"],
        value_vars=list(METRICS),
        var_name="metric",
        value_name="value",
    ).dropna(subset=["value"])
    keys = ["environment", "model", "perturbation", "metric", "level"]
    avg = long.groupby(keys, sort=False)["value"].mean().reset_index().assign(condition=AVG)
    long = pd.concat([long, avg], ignore_index=True)
    wide = long.pivot_table(
        index=["environment", "model", "perturbation", "condition", "metric"],
        columns="level",
        values="value",
        aggfunc="first",
        sort=False,
    )
    wide.columns = [f"s{int(c)}" for c in wide.columns]
    wide = wide.reset_index()
    sev = [f"s{s}" for s in SEVERITIES]
    clean = wide["s0"].where(wide["s0"] != 0)
    wide["rr"] = wide[sev].mean(axis=1, skipna=False) / clean
    ce = table[["environment", "model", "perturbation", "condition", "metric", "ce", "relative_ce"]]
    out = wide.merge(ce, on=["environment", "model", "perturbation", "condition", "metric"])
    out.insert(2, "type", out.pop("perturbation").str.removeprefix(PREFIX))
    return out


def _fmt(value: float, digits: int = 2) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def suite_markdown(per_type: pd.DataFrame, overall: pd.DataFrame) -> str:
    """The suite's summary: per model mCE / relative mCE / mRR, then per-type Recall@1."""
    lines = [f"# Corruption suite {SUITE}", ""]
    avg = overall[overall["condition"] == AVG]
    lines += [
        "Average over conditions; CE against the pinned reference (NaN where the run's "
        "world is not the reference's).",
        "",
        "| environment | model | metric | clean | mCE | relative mCE | mRR |",
        "|:--|:--|:--|--:|--:|--:|--:|",
    ]
    for _, r in avg.iterrows():
        lines.append(
            f"| {r['environment']} | {r['model']} | {r['metric']} | {_fmt(r['clean'])} | "
            f"{_fmt(r['mce'], 3)} | {_fmt(r['relative_mce'], 3)} | {_fmt(r['mrr'], 3)} |"
        )
    for metric in METRICS:
        sub = per_type[(per_type["condition"] == AVG) & (per_type["metric"] == metric)]
        if sub.empty:
            continue
        lines += [
            "",
            f"## {metric} per type (average over conditions), severities 0 (clean) to 5",
            "",
            "| environment | model | type | s0 | s1 | s2 | s3 | s4 | s5 | CE | rel. CE | RR |",
            "|:--|:--|:--|" + "--:|" * 9,
        ]
        for _, r in sub.iterrows():
            values = " | ".join(_fmt(r[f"s{s}"]) for s in (0, *SEVERITIES))
            lines.append(
                f"| {r['environment']} | {r['model']} | {r['type']} | {values} | "
                f"{_fmt(r['ce'], 3)} | {_fmt(r['relative_ce'], 3)} | {_fmt(r['rr'], 3)} |"
            )
    return "\n".join(lines) + "\n"


def no_ce_note(
    fingerprints: Mapping[str, str] | None, reference: Mapping[str, Any] | None = None
) -> tuple[str | None, bool]:
    """(why the run has no CE, whether that is a stale reference) — (None, False) if it has.

    Stale: an environment of the run is the suite world as it renders now, but the pinned
    reference was made on another rendering of it.
    """
    from vprbench.perturb.vprc_reference import REFERENCE, reference_problem, suite_world

    reference = REFERENCE if reference is None else reference
    prints = set((fingerprints or {}).values())
    if reference and reference.get("fingerprint") in prints:
        return None, False
    if suite_world()["fingerprint"] in prints:
        return f"no CE: {reference_problem(reference)}", True
    return (
        f"no CE: no environment of this run is the pinned reference's world "
        f"({SUITE} reference: vprbench.suite.SUITE_WORLD, protocols/vprc.yaml); mRR only",
        False,
    )


def write_suite(
    summary: pd.DataFrame,
    out_dir: Path,
    fingerprints: Mapping[str, str] | None = None,
    warnings: list[str] | None = None,
) -> list[Path]:
    """``suite_types.csv``, ``suite.csv`` and ``suite.md`` of a run with suite cells.

    Without CE, ``suite.md`` says why first; a stale reference is also appended to
    ``warnings`` (the run's manifest, printed at the end of ``vprbench run``).
    """
    per_type, overall = suite_tables(summary, fingerprints)
    if per_type.empty:
        return []
    note, stale = no_ce_note(fingerprints)
    if stale and warnings is not None:
        warnings.append(note)
    markdown = suite_markdown(per_type, overall)
    if note:
        title, rest = markdown.split("\n", 1)
        markdown = f"{title}\n\n**{note}**\n{rest}"
    return [
        write_table(Path(out_dir) / "suite_types.csv", per_type),
        write_table(Path(out_dir) / "suite.csv", overall),
        write_text(Path(out_dir) / "suite.md", markdown),
    ]
