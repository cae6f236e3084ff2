"""The results folder of a run: summary with confidence intervals, tables, plots.

Which tables and figures a run writes follows from the axes its protocol sweeps:

- always: ``summary.csv``, ``queries.csv``, ``summary.md``;
- no perturbation sweep: per-condition bars and the Figure 4 maps (when few cells);
- perturbations: ``robustness.csv``, degradation curves (Figures 6-8), example images;
- training-set sizes: the Figure 5 curve;
- losses: Tables 4 and 5 as Markdown and LaTeX under ``tables/``;
- environments: the Experiment 3 table and the Figure 9 bars.
"""

from __future__ import annotations

import hashlib
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.matrix import Matrix, cell_slug
from vprbench.metrics import CELL_KEYS, summarize
from vprbench.output_index import OutputIndex
from vprbench.protocol import Protocol
from vprbench.report.tables import summary_markdown
from vprbench.results import write_table, write_text
from vprbench.runlog import log
from vprbench.stats import bootstrap_ci

__all__ = ["SUMMARY_COLUMNS", "summary_table", "write_outputs"]

SUMMARY_COLUMNS = [
    "protocol",
    *CELL_KEYS,
    "condition",
    "n_queries",
    "room_accuracy",
    "room_accuracy_ci_low",
    "room_accuracy_ci_high",
    "recall_at_1",
    "recall_at_1_ci_low",
    "recall_at_1_ci_high",
    "recall_at_5",
    "mean_error_m",
    "median_error_m",
]
#: Resamples per confidence interval; 1000 keeps the 2.5% quantile stable to ~0.3 points.
N_BOOT = 1000
#: Few enough cells for one bar chart and one map figure each.
MAX_PLOTTED_CELLS = 12


def _ci_seed(*parts: Any) -> int:
    digest = hashlib.sha256("/".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:4], "little")


def _confidence_intervals(records: pd.DataFrame, summary: pd.DataFrame, seed: int) -> pd.DataFrame:
    """Bootstrap 95% CIs over queries, paired: one seed per (environment, condition, seed).

    Every cell of an environment and condition scores the same queries; ordering them by
    id and drawing with the same seed resamples the same queries for every level and
    model, so the bands of one curve move together (the paired bootstrap).
    """
    out = summary.copy()
    groups = {key: g.sort_values("query_id") for key, g in records.groupby(["cell", "condition"])}
    for metric, column in (("room_accuracy", "room_correct"), ("recall_at_1", "correct")):
        bounds = []
        for _, row in summary.iterrows():
            if pd.isna(row[metric]):
                bounds.append((np.nan, np.nan))
                continue
            outcomes = groups[(row["cell"], row["condition"])][column].astype(bool).to_numpy()
            draw = _ci_seed(seed, row["environment"], row["condition"], row["seed"])
            bounds.append(bootstrap_ci(outcomes, N_BOOT, seed=draw))
        out[f"{metric}_ci_low"] = [lo for lo, _ in bounds]
        out[f"{metric}_ci_high"] = [hi for _, hi in bounds]
    return out


def summary_table(protocol: Protocol, records: pd.DataFrame, state: dict[str, Any]) -> pd.DataFrame:
    """One row per (cell, condition): metrics, CIs and timing."""
    summary = summarize(records, [*CELL_KEYS, "condition"], k=protocol.localization.k)
    summary.insert(0, "protocol", protocol.name)
    summary = _confidence_intervals(records, summary, protocol.seed)
    timing = state.get("describers", {})

    def ms(label: str) -> float:
        entry = timing.get(label.split("[")[0])
        return entry["seconds"] / entry["images"] * 1e3 if entry and entry["images"] else np.nan

    # A query is described by the coarse and, when it differs, the fine describer.
    summary["describe_ms_per_query"] = [
        ms(c) + (ms(f) if f != c else 0.0)
        for c, f in zip(summary["describer_coarse"], summary["describer_fine"], strict=True)
    ]
    summary["localization_ms_per_query"] = (
        summary["describe_ms_per_query"] + summary["search_ms_per_query"]
    )
    extra = [c for c in summary.columns if c not in SUMMARY_COLUMNS]
    return summary[SUMMARY_COLUMNS + extra]


def _markdown(protocol: Protocol, matrix: Matrix, summary: pd.DataFrame) -> str:
    parts = []
    for env, setting in matrix.settings.items():
        rows = summary[summary["environment"] == env]
        if rows.empty:
            continue
        title = f"{protocol.name} results" + (f": {env}" if len(matrix.settings) > 1 else "")
        parts.append(
            summary_markdown(
                rows, setting.query_conditions, setting.d, setting.mode == "hierarchical", title
            )
        )
    if matrix.skipped:
        parts.append("## Cells not run\n")
        parts += [f"- {cell}: {why}" for cell, why in matrix.skipped]
    return "\n".join(parts) + "\n"


def _draw(name: str, *args: Any) -> Any:
    """Call a figure of vprbench.report.plots: matplotlib loads only when one is drawn."""
    from vprbench.report import plots

    return getattr(plots, name)(*args)


def _foundation_plots(
    protocol: Protocol, matrix: Matrix, out_dir: Path, summary: pd.DataFrame,
    records: pd.DataFrame, state: dict[str, Any], index: OutputIndex,
) -> list[Path]:  # fmt: skip
    files: list[Path] = []
    for env, setting in matrix.settings.items():
        cells = [c for c in matrix.cells if c.setting.environment == env]
        if not cells or len(cells) > MAX_PLOTTED_CELLS:
            continue
        suffix = f"_{env}" if len(matrix.settings) > 1 else ""
        metrics = [("recall_at_1", f"Recall@1 (%) within {setting.d:g} m")]
        if setting.mode == "hierarchical":
            metrics.insert(0, ("room_accuracy", "room retrieval accuracy (%)"))
        rows = summary[summary["environment"] == env]
        path = out_dir / "plots" / f"bars{suffix}.png"
        conditions = list(setting.query_conditions)
        files += index.produce(
            path.name,
            (rows, metrics, conditions),
            partial(_draw, "plot_condition_bars", rows, metrics, conditions, path),
        )
        plan = state.get("plans", {}).get(env)
        map_rows = state.get("map_rows", {}).get(env)
        if map_rows is None:
            continue
        # the floor plan is drawn from the world, which the dataset fingerprint names
        world = (state.get("datasets", {}).get(env) or {}).get("fingerprint") if plan else None
        for cell in cells:
            cell_records = records[records["cell"] == cell.cell_id]
            path = out_dir / "plots" / f"map_{cell_slug(cell.cell_id)}.png"
            files += index.produce(
                path.name,
                (cell_records, map_rows, conditions, cell.cell_id, world),
                partial(
                    _draw,
                    "plot_qualitative_maps",
                    cell_records,
                    map_rows,
                    conditions,
                    path,
                    cell.cell_id,
                    plan,
                ),
            )
    return files


def _sweep_outputs(
    protocol: Protocol, matrix: Matrix, out_dir: Path, summary: pd.DataFrame,
    state: dict[str, Any], records: pd.DataFrame | None = None,
    index: OutputIndex | None = None,
) -> list[Path]:  # fmt: skip
    index = index or OutputIndex(out_dir)
    files: list[Path] = []
    plots = protocol.outputs.plots
    if protocol.sweep.perturbations:
        from vprbench.report.robustness import robustness_table

        table = robustness_table(summary, reference=protocol.sweep.reference)
        files.append(write_table(out_dir / "robustness.csv", table))
        if protocol.sweep.suite:
            from vprbench.report.vprc import write_suite

            prints = {env: d["fingerprint"] for env, d in state.get("datasets", {}).items()}
            files += write_suite(summary, out_dir, prints, state.setdefault("warnings", []))
        if plots:
            from vprbench.report.degradation import (
                plot_degradation,
                plot_examples,
                sweep_level_texts,
            )

            # a level given at another width: its pixels here too
            ticks = sweep_level_texts(protocol)
            files += index.produce(
                "degradation",
                summary,
                lambda: plot_degradation(summary, out_dir / "plots", tick_text=ticks),
            )
            for env, examples in state.get("examples", {}).items():
                if examples:
                    suffix = f"_{env}" if len(matrix.settings) > 1 else ""
                    path = out_dir / "plots" / f"examples{suffix}.png"
                    files += index.produce(
                        path.name,
                        examples,
                        partial(plot_examples, examples, path),
                    )
    if plots and protocol.sweep.train_size != ["all"]:
        from vprbench.report.degradation import plot_train_size

        sizes = [d.get("n_map") for d in state.get("datasets", {}).values()]
        map_size = max((n for n in sizes if n), default=None)  # where "all" sits
        files += index.produce(
            "train_size.png",
            (summary, map_size),
            lambda: plot_train_size(summary, out_dir / "plots" / "train_size.png", map_size),
        )
    if plots:
        from vprbench.report.learning_curve import FIGURE, plot_learning_curves, training_curves

        curves = training_curves(state.get("training", {}))
        if not curves.empty:
            files += index.produce(
                FIGURE, curves, lambda: plot_learning_curves(curves, out_dir / "plots" / FIGURE)
            )
    losses_vary = len(protocol.losses) > 1
    # Loss tables compare losses on one model; a zoo protocol zips losses with describers.
    one_model = summary["describer_coarse"].nunique() == 1 == summary["describer_fine"].nunique()
    if losses_vary and one_model and not protocol.sweep.perturbations and len(matrix.settings) == 1:
        from vprbench.report.experiments import LOSS_FIGURE, write_loss_tables

        setting = next(iter(matrix.settings.values()))
        clean = summary[summary["train_size"] == "all"]
        if not clean.empty:
            conditions = list(setting.query_conditions)
            files += index.produce(
                "loss tables",
                (clean, conditions, records),
                lambda: write_loss_tables(
                    clean,
                    conditions,
                    out_dir / "tables",
                    records=records,
                    figure=out_dir / "plots" / LOSS_FIGURE if plots else None,
                ),
            )
    if len(matrix.settings) > 1 and protocol.outputs.plots:
        from vprbench.report.experiments import write_environment_report

        files += index.produce(
            "environment report",
            (summary, records),
            lambda: write_environment_report(summary, out_dir, records=records),
        )
    return files


def write_outputs(
    protocol: Protocol, matrix: Matrix, out_dir: Path, records: pd.DataFrame, state: dict[str, Any]
) -> tuple[pd.DataFrame, list[Path]]:
    summary = summary_table(protocol, records, state)
    files = [
        write_table(out_dir / "summary.csv", summary),
        write_table(out_dir / f"queries.{protocol.outputs.per_query}", records),
        write_text(out_dir / "summary.md", _markdown(protocol, matrix, summary)),
    ]
    index = OutputIndex(out_dir)  # a figure is redrawn only when what it shows changed
    if protocol.outputs.plots and not protocol.sweep.perturbations:
        files += _foundation_plots(protocol, matrix, out_dir, summary, records, state, index)
    files += _sweep_outputs(protocol, matrix, out_dir, summary, state, records, index)
    if index.kept or index.made:
        log.info(
            "figures and tables: %d kept (inputs unchanged), %d drawn",
            len(index.kept), len(index.made),
        )  # fmt: skip
    return summary, files
