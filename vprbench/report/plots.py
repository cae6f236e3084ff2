"""Figures: metric bars per condition, and the paper's Figure 4 qualitative maps."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns

from vprbench.results import save_figure


def plot_condition_bars(
    summary: pd.DataFrame, metrics: Sequence[tuple[str, str]], conditions: Sequence[str], path: Path
) -> Path:
    """Bars of each (column, label) metric per condition, one hue per cell."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    for ax, (column, label) in zip(axes[0], metrics, strict=True):
        sns.barplot(
            data=summary, x="condition", y=column, hue="cell", order=list(conditions), ax=ax
        )
        ax.set(xlabel="condition", ylabel=label, ylim=(0, 100))
        handles, labels = ax.get_legend_handles_labels()
        ax.get_legend().remove()
    # one legend for all panels, outside the bars it would otherwise hide
    ncol = min(len(labels), 4)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False)
    rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0, 0.04 + 0.06 * rows, 1, 1))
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
    rooms = sorted(map_table["room"].unique())
    palette = dict(zip(rooms, sns.color_palette("tab20", len(rooms)), strict=True))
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
            ax.scatter(map_table["x"], map_table["y"], s=4, c="0.7", label="map")
            if stage == "coarse":
                colors = [palette.get(room, "k") for room in rows["room_pred"]]
                ax.scatter(rows["x_true"], rows["y_true"], s=6, c=colors)
                acc = rows["room_correct"].astype(float).mean() * 100
                ax.set_title(f"{condition}: retrieved room ({acc:.1f}% correct)", fontsize=9)
            else:
                colors = ["tab:green" if ok else "tab:red" for ok in rows["correct"]]
                ax.scatter(rows["x_true"], rows["y_true"], s=6, c=colors)
                ax.set_title(
                    f"{condition}: fine, R@1 = {rows['correct'].mean() * 100:.1f}%", fontsize=9
                )
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
    if hierarchical:
        handles = [
            plt.Line2D([], [], ls="", marker="o", color=color, label=room)
            for room, color in palette.items()
        ]
        fig.legend(handles=handles, title="retrieved room", loc="center right", fontsize=7)
        fig.suptitle(title)
        fig.tight_layout(rect=(0, 0, 0.9, 1))
    else:
        fig.suptitle(title)
        fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path
