"""Figures: metric bars per condition, and the paper's Figure 4 qualitative maps."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from vprbench.report.style import (
    CORRECT,
    INCORRECT,
    NOT_EVALUATED,
    ROOM_COLOURS,
    series_styles,
)
from vprbench.results import save_figure


def plot_condition_bars(
    summary: pd.DataFrame, metrics: Sequence[tuple[str, str]], conditions: Sequence[str], path: Path
) -> Path:
    """Bars of each (column, label) metric per condition, one bar per cell, with the
    bootstrap 95% CI of each row (``<column>_ci_low`` / ``_ci_high``) as error bars.

    Cells get colour-blind-safe colours, with hatches past eight cells; the one legend
    sits right of the panels, so it never covers a bar or an axis label.
    """
    cells = list(dict.fromkeys(summary["cell"]))
    styles = dict(zip(cells, series_styles(len(cells)), strict=True))
    conditions = list(conditions)
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    width = 0.8 / max(len(cells), 1)
    x = np.arange(len(conditions), dtype=float)  # (C,)
    for ax, (column, label) in zip(axes[0], metrics, strict=True):
        for j, cell in enumerate(cells):
            rows = summary[summary["cell"] == cell].set_index("condition").reindex(conditions)
            values = rows[column].to_numpy(float)  # (C,)
            low, high = f"{column}_ci_low", f"{column}_ci_high"
            yerr = None
            if low in rows and high in rows:
                yerr = np.vstack(
                    [values - rows[low].to_numpy(float), rows[high].to_numpy(float) - values]
                )  # (2, C): distances below and above the value
                yerr = np.where(np.isfinite(yerr), np.clip(yerr, 0, None), 0)
            style = styles[cell]
            ax.bar(
                x + (j - (len(cells) - 1) / 2) * width, values, width, yerr=yerr, capsize=2,
                color=style.color, hatch=style.hatch, edgecolor="white" if not style.hatch
                else "0.25", linewidth=0.5, label=str(cell), error_kw={"lw": 0.8},
            )  # fmt: skip
        ax.set_xticks(x, [str(c) for c in conditions])
        ax.set(xlabel="query condition", ylabel=label, ylim=(0, 100))
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout()
    fig.legend(
        handles, labels, title="cell", loc="upper left", bbox_to_anchor=(1.0, 0.95),
        frameon=False, fontsize=8,
    )  # fmt: skip
    save_figure(fig, path)
    plt.close(fig)
    return path


def plot_qualitative_maps(
    records: pd.DataFrame,
    map_table: pd.DataFrame,
    conditions: Sequence[str],
    path: Path,
    title: str,
    draw_plan: Callable[[Any], None] | None = None,
) -> Path:
    """Figure 4 of the paper: map in grey; queries coloured by retrieved room (coarse row)
    and green/red by fine-stage correctness (fine row), one column per condition."""
    hierarchical = records["room_pred"].astype(str).ne("").all()
    stages = ["coarse", "fine"] if hierarchical else ["fine"]
    rooms = sorted(map_table["room"].astype(str).unique())
    # room colours never reuse the outcome colours; past six rooms the marker changes too
    room_style = dict(zip(rooms, series_styles(len(rooms), ROOM_COLOURS), strict=True))
    fig, axes = plt.subplots(
        len(stages),
        len(conditions),
        figsize=(4.2 * len(conditions), 3.8 * len(stages)),
        squeeze=False,
    )
    for col, condition in enumerate(conditions):
        rows = records[records["condition"] == condition]
        for r, stage in enumerate(stages):
            ax = axes[r][col]
            if draw_plan is not None:
                draw_plan(ax)
            ax.scatter(map_table["x"], map_table["y"], s=4, c=NOT_EVALUATED, lw=0)
            if stage == "coarse":
                for room, group in rows.groupby(rows["room_pred"].astype(str), sort=True):
                    style = room_style.get(room)
                    color, marker = (style.color, style.marker) if style else ("0.3", "x")
                    ax.scatter(group["x_true"], group["y_true"], s=7, c=color, marker=marker, lw=0)
                acc = rows["room_correct"].astype(float).mean() * 100
                ax.set_title(f"{condition}: retrieved room ({acc:.1f}% correct)", fontsize=9)
            else:
                ok = rows["correct"].astype(bool).to_numpy()
                ax.scatter(rows["x_true"][ok], rows["y_true"][ok], s=7, c=CORRECT, lw=0)
                ax.scatter(
                    rows["x_true"][~ok], rows["y_true"][~ok], s=9, c=INCORRECT, marker="X", lw=0
                )
                ax.set_title(
                    f"{condition}: fine, R@1 = {rows['correct'].mean() * 100:.1f}%", fontsize=9
                )
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)", fontsize=8)
            ax.set_ylabel("y (m)", fontsize=8)
            ax.tick_params(labelsize=7)
    outcome = [
        plt.Line2D([], [], ls="", marker="o", color=CORRECT, label="correct (within d)"),
        plt.Line2D([], [], ls="", marker="X", color=INCORRECT, label="incorrect"),
        plt.Line2D(
            [], [], ls="", marker="o", color=NOT_EVALUATED, label="map image (not evaluated)"
        ),
    ]
    fig.suptitle(title)
    fig.tight_layout()
    # outcomes below the panels, rooms to their right: two sides, so they never overlap
    fig.legend(
        handles=outcome, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3,
        fontsize=8, frameon=False,
    )  # fmt: skip
    if hierarchical:
        room_handles = [
            plt.Line2D([], [], ls="", marker=style.marker, color=style.color, label=room)
            for room, style in room_style.items()
        ]
        fig.legend(
            handles=room_handles, title="retrieved room", loc="upper left",
            bbox_to_anchor=(1.0, 0.95), fontsize=7, title_fontsize=8, frameon=False,
        )  # fmt: skip
    save_figure(fig, path)
    plt.close(fig)
    return path
