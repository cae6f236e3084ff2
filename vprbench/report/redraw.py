"""Redraw a results folder's summary figures and summary.md from what it already holds.

``vprbench report --redraw`` uses it to bring a folder written by an older version (the
shipped reports under ``report/``) to the current figures without rerunning anything:
every figure that follows from ``summary.csv`` (condition bars with their intervals,
degradation curves, the training-size curve, the environment bars), ``summary.md`` and
``results.json`` are rewritten from ``summary.csv`` and ``manifest.json``; the numbers
are the folder's own. Figures that need per-query records or images (the maps, the
example panoramas) are left as they are: a rerun of the protocol redraws them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from vprbench.metrics import restore_strings
from vprbench.results import read_table, write_results_json, write_text

__all__ = ["redraw"]


def redraw(results_dir: Path) -> list[Path]:
    """Rewrite the summary-derived figures and summary.md of ``results_dir``."""
    from vprbench.report.blocks import ReportError

    results_dir = Path(results_dir)
    if not (results_dir / "summary.csv").is_file():
        raise ReportError(f"{results_dir}: not a vprbench results folder (no summary.csv)")
    summary = restore_strings(read_table(results_dir / "summary.csv"))
    manifest_path = results_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    settings = (manifest.get("dataset") or {}).get("environments") or {}
    plots = results_dir / "plots"
    written: list[Path] = []
    environments = list(dict.fromkeys(summary["environment"]))
    for env in environments:
        suffix = f"_{env}" if len(environments) > 1 else ""
        if (plots / f"bars{suffix}.png").is_file():
            written.append(_bars(summary, settings.get(env, {}), env, plots / f"bars{suffix}.png"))
    if list(plots.glob("degradation_*.png")):
        from vprbench.report.degradation import plot_degradation

        written += plot_degradation(summary, plots, tick_text=_level_texts(manifest))
    if (plots / "train_size.png").is_file():
        from vprbench.report.degradation import plot_train_size

        sizes = [s.get("n_map") for s in settings.values()]
        path = plot_train_size(
            summary, plots / "train_size.png", max((n for n in sizes if n), default=None)
        )
        written += [path] if path else []
    if (results_dir / "tables" / "table5_fine.md").is_file():
        from vprbench.report.experiments import LOSS_FIGURE, plot_loss_tables

        conditions = _conditions(summary, next(iter(settings.values()), {}))
        written.append(plot_loss_tables(summary, conditions, plots / LOSS_FIGURE))
    if (plots / "exp3_recall.png").is_file():
        from vprbench.report.experiments import plot_environment_bars

        written.append(plot_environment_bars(summary, plots / "exp3_recall.png"))
    if (results_dir / "summary.md").is_file():
        written.append(write_text(results_dir / "summary.md", _summary_md(summary, manifest)))
    if manifest.get("protocol_hash"):  # results.json, as a run of this version writes it
        written.append(write_results_json(results_dir / "results.json", summary, manifest))
    return written


def _level_texts(manifest: dict[str, Any]) -> dict[str, dict[float, str]] | None:
    """The run's level labels ("128 px @ 512 (64 px here)"), from the protocol it ran; None
    (plain numbers) for a manifest without one or with one this version cannot read."""
    from vprbench.errors import VPRBenchError
    from vprbench.protocol import parse_schema
    from vprbench.report.degradation import sweep_level_texts

    if not isinstance(manifest.get("protocol"), dict):
        return None
    try:
        return sweep_level_texts(parse_schema(manifest["protocol"], "manifest.json"))
    except VPRBenchError:
        return None


def _conditions(rows: pd.DataFrame, setting: dict[str, Any]) -> list[str]:
    seen = list(dict.fromkeys(rows["condition"]))
    declared = [c for c in setting.get("query_conditions", []) if c in seen]
    return declared or seen


def _bars(summary: pd.DataFrame, setting: dict[str, Any], env: str, path: Path) -> Path:
    from vprbench.report.plots import plot_condition_bars

    rows = summary[summary["environment"] == env]
    d = setting.get("d")
    metrics = [("recall_at_1", f"Recall@1 (%) within {d:g} m" if d else "Recall@1 (%)")]
    if rows["room_accuracy"].notna().any():
        metrics.insert(0, ("room_accuracy", "room retrieval accuracy (%)"))
    return plot_condition_bars(rows, metrics, _conditions(rows, setting), path)


def _summary_md(summary: pd.DataFrame, manifest: dict[str, Any]) -> str:
    """summary.md as a run writes it (vprbench.outputs), from the summary and manifest."""
    from vprbench.report.tables import summary_markdown

    settings = (manifest.get("dataset") or {}).get("environments") or {}
    name = (manifest.get("protocol") or {}).get("name") or str(summary["protocol"].iloc[0])
    environments = list(dict.fromkeys(summary["environment"]))
    parts = []
    for env in environments:
        rows = summary[summary["environment"] == env]
        setting = settings.get(env, {})
        hierarchical = setting.get("mode", "hierarchical") == "hierarchical" and bool(
            rows["room_accuracy"].notna().any()
        )
        title = f"{name} results" + (f": {env}" if len(environments) > 1 else "")
        parts.append(
            summary_markdown(
                rows, _conditions(rows, setting), float(setting.get("d", 0)), hierarchical, title
            )
        )
    skipped = (manifest.get("matrix") or {}).get("skipped") or []
    if skipped:
        parts.append("## Cells not run\n")
        parts += [f"- {item['cell']}: {item['why']}" for item in skipped]
    return "\n".join(parts) + "\n"
