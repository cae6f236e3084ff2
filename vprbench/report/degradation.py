"""Figures of robustness sweeps: metric vs severity (the paper's Figures 6-8), metric vs
training-set size (Figure 5), and example perturbed panoramas (Figure 6's images).

Lines: one colour per condition, one line style per model (and per apply_to or
train_size where those vary); a degradation figure of several conditions has one row of
panels per condition instead (as the paper's Figures 6-8), one colour per model. Bands:
the bootstrap 95% interval of each summary row (``<metric>_ci_low`` /
``<metric>_ci_high``). With several seeds a line is the mean over
seeds and its band spans the lowest lower and the highest upper bound of the seeds.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from vprbench.errors import VPRBenchError
from vprbench.report.robustness import attach_clean_rows
from vprbench.report.style import OKABE_ITO
from vprbench.results import save_figure

#: (column, axis label) of the coarse and the fine panel.
PANELS = [
    ("room_accuracy", "coarse: room accuracy (%)"),
    ("recall_at_1", "fine: Recall@1 (%)"),
]
LINE_STYLES = ["-", "--", ":", "-."]
MARKERS = ["o", "s", "^", "D", "v", "P", "X"]


def degradation_panels(rows: pd.DataFrame) -> list[tuple[str, str]]:
    """The panels to draw: the coarse one only where some row has a room accuracy
    (it is NaN throughout in global mode), the fine one always."""
    return [
        (column, label)
        for column, label in PANELS
        if column == "recall_at_1" or (column in rows and rows[column].notna().any())
    ]


def degradation_figure(
    rows: pd.DataFrame,
    title: str,
    xlabel: str,
    tick_text: Mapping[float, str] | None = None,
) -> Figure:
    """Metric vs level for the rows of one (environment, perturbation): one row of
    panels per query condition, as the paper's Figures 6-8, a colour per model.
    ``tick_text``: level -> its label (default ``f"{level:g}"``)."""
    rows = attach_clean_rows(rows)
    rows = rows.assign(x=rows["level"].astype(float))
    levels = sorted(rows["x"].unique())
    conditions = list(dict.fromkeys(rows["condition"].astype(str)))
    panels = [(title, rows)]
    if len(conditions) > 1:
        panels = [(f"{title}, {c}", rows[rows["condition"].astype(str) == c]) for c in conditions]
    return _figure(
        panels,
        line_keys=["model", "apply_to", "train_size"],
        xlabel=xlabel,
        ticks=(levels, [(tick_text or {}).get(v, f"{v:g}") for v in levels]),
        color_by="line" if len(conditions) > 1 else "condition",
    )


def plot_degradation(
    summary: pd.DataFrame,
    out_dir: Path,
    perturbations: list[str] | None = None,
    tick_text: Mapping[str, Mapping[float, str]] | None = None,
) -> list[Path]:
    """One figure per (environment, perturbation) swept, ``degradation_<env>_<p>.png``.

    Panel (a) coarse room accuracy (skipped in global mode), (b) fine Recall@1, both
    against the actual level values; each curve starts at the sweep's clean row.
    ``tick_text``: perturbation -> level -> label (:func:`level_texts`).
    """
    swept = summary[summary["perturbation"] != "none"]
    present = list(dict.fromkeys(swept["perturbation"]))
    if perturbations is not None:
        unknown = [p for p in perturbations if p not in present]
        if unknown:
            raise VPRBenchError(
                f"no sweep of {', '.join(unknown)} in the summary; swept: "
                f"{', '.join(present) or 'none'}"
            )
        present = list(perturbations)
    paths = []
    for (environment, perturbation), rows in swept.groupby(
        ["environment", "perturbation"], sort=False
    ):
        if perturbation not in present:
            continue
        fig = degradation_figure(
            rows,
            title=f"{environment}: {perturbation}",
            xlabel=level_label(perturbation),
            tick_text=(tick_text or {}).get(perturbation),
        )
        path = Path(out_dir) / f"degradation_{_slug(environment)}_{_slug(perturbation)}.png"
        paths.append(_save(fig, path))
    return paths


def level_label(perturbation: str) -> str:
    """The x axis of a sweep: the parameter the perturbation declares, with its unit."""
    from vprbench.perturb import PERTURBATIONS

    try:
        cls = PERTURBATIONS.get(perturbation)
    except VPRBenchError:  # a plug-in that is not installed here: its name will do
        return f"{perturbation} level"
    label = cls.axis_label()
    return f"{perturbation}: {label}" if label != "level" else f"{perturbation} level"


def sweep_level_texts(protocol: Any) -> dict[str, dict[float, str]]:
    """:func:`level_texts` of a protocol's sweep at the width its dataset renders (the run
    and ``vprbench report --redraw`` label a folder's levels alike)."""
    params = protocol.dataset.params
    width = params.get("width") or (params.get("size") or [None, None])[1]
    return level_texts(protocol.sweep.perturbations, width)


def level_texts(axes: Any, width: int | None) -> dict[str, dict[float, str]]:
    """perturbation -> level -> its label, for the axes whose perturbation labels its own
    levels (``level_text``: "128 px @ 512 (64 px here)" for a level given at another
    width); ``width``: the run's image width (None: unknown)."""
    from vprbench.perturb import build_perturbation

    out: dict[str, dict[float, str]] = {}
    for axis in axes:
        try:
            built = [build_perturbation(axis.name, level, **axis.params) for level in axis.levels]
        except VPRBenchError:  # a plug-in that is not installed here: plain numbers
            continue
        labelled = built and all(hasattr(p, "level_text") for p in built)
        if labelled and any(p.params.get("relative_to") for p in built):
            out[axis.name] = {float(p.level): p.level_text(width) for p in built}
    return out


def _level_title(perturbation: str, level: float) -> str:
    """ "motion_blur: blur kernel width 7 px" (the level with its declared unit)."""
    from vprbench.perturb import PERTURBATIONS

    try:
        cls = PERTURBATIONS.get(perturbation)
    except VPRBenchError:
        return f"{perturbation} {level:g}"
    unit = cls.unit.split(",")[0]
    return f"{perturbation}: {cls.parameter} {level:g}" + (f" {unit}" if unit else "")


def plot_train_size(
    summary: pd.DataFrame, out_path: Path, map_size: int | None = None
) -> Path | None:
    """Figure 5: metric vs training-set size on clean queries; None with a single size.

    "all" is drawn at ``map_size`` when given (the map is the whole training set), else
    one size step right of the largest numeric size, labelled "all".
    """
    rows = _clean_rows(summary)
    sizes = list(dict.fromkeys(rows["train_size"].astype(str)))
    if len(sizes) < 2:
        return None
    positions, ticks = train_size_positions(sizes, map_size)
    rows = rows.assign(x=rows["train_size"].astype(str).map(positions))
    panels = [
        (f"{environment}: clean queries", group)
        for environment, group in rows.groupby("environment", sort=False)
    ]
    fig = _figure(panels, line_keys=["model"], xlabel="training-set size (images)", ticks=ticks)
    return _save(fig, Path(out_path))


def train_size_positions(
    sizes: Sequence[str], map_size: int | None
) -> tuple[dict[str, float], tuple[list[float], list[str]]]:
    """x of every train_size value, and the (positions, labels) of the ticks.

    Numeric sizes sit at their value; "all" at ``map_size`` when that is larger than
    every numeric size, else one mean size step right of the largest.
    """
    try:
        numeric = sorted(int(s) for s in sizes if s != "all")
    except ValueError as err:
        raise VPRBenchError(f"train_size must be 'all' or an integer: {err}") from None
    positions = {str(n): float(n) for n in numeric}
    labels = {str(n): str(n) for n in numeric}
    if "all" in sizes:
        if map_size is not None and (not numeric or map_size > numeric[-1]):
            positions["all"], labels["all"] = float(map_size), f"all ({map_size})"
        else:
            largest = numeric[-1] if numeric else 0
            step = (largest - numeric[0]) / (len(numeric) - 1) if len(numeric) > 1 else 0
            positions["all"], labels["all"] = float(largest + (step or largest or 1)), "all"
    order = sorted(positions, key=positions.get)
    return positions, ([positions[s] for s in order], [labels[s] for s in order])


def plot_examples(examples: dict[str, list[tuple[float, np.ndarray]]], out_path: Path) -> Path:
    """A grid of perturbed panoramas: one row per perturbation, one column per level.

    ``examples`` maps a perturbation to its (level, uint8 (H, W) or (H, W, 3) RGB image)
    pairs, in the order to show them.
    """
    if not examples or not any(examples.values()):
        raise VPRBenchError("plot_examples needs at least one (level, image) pair")
    for name, pairs in examples.items():
        for level, image in pairs:
            image = np.asarray(image)
            if image.dtype != np.uint8 or image.ndim not in (2, 3):
                raise VPRBenchError(
                    f"example {name} at level {level:g}: expected a uint8 (H, W[, 3]) image, "
                    f"got {image.dtype} {image.shape}"
                )
    n_cols = max(len(pairs) for pairs in examples.values())
    height, width = np.asarray(next(p for p in examples.values() if p)[0][1]).shape[:2]
    cell_w = 3.2
    cell_h = cell_w * height / width + 0.45  # room for the title
    fig, axes = plt.subplots(
        len(examples), n_cols, figsize=(cell_w * n_cols, cell_h * len(examples)), squeeze=False
    )
    for r, (name, pairs) in enumerate(examples.items()):
        for c in range(n_cols):
            ax = axes[r][c]
            ax.set_axis_off()
            if c >= len(pairs):
                continue
            level, image = pairs[c]
            ax.imshow(np.asarray(image), cmap="gray" if np.ndim(image) == 2 else None)
            ax.set_title(_level_title(name, level), fontsize=8)
    fig.tight_layout()
    return _save(fig, Path(out_path))


def _figure(
    panels: Sequence[tuple[str, pd.DataFrame]],
    line_keys: Sequence[str],
    xlabel: str,
    ticks: tuple[Sequence[float], Sequence[str]],
    color_by: str = "condition",
) -> Figure:
    """One row of metric panels per (title, rows); rows carry an ``x`` column. Colours
    tell conditions apart (``color_by="condition"``) or, where each panel holds one
    condition, the lines (models)."""
    all_rows = pd.concat([rows for _, rows in panels])
    metrics = degradation_panels(all_rows)
    conditions = list(dict.fromkeys(all_rows["condition"]))
    keys = [k for k in line_keys if k in all_rows and all_rows[k].nunique() > 1]
    if not keys and "model" in all_rows:
        keys = ["model"]  # one model: still named in the legend
    lines = list(dict.fromkeys(_line_label(all_rows, keys)))
    styles = {
        label: (LINE_STYLES[i % len(LINE_STYLES)], MARKERS[i % len(MARKERS)])
        for i, label in enumerate(lines)
    }
    named = lines if color_by == "line" else conditions
    palette = {k: OKABE_ITO[i % len(OKABE_ITO)] for i, k in enumerate(named)}
    tick_labels = [_two_lines(text) for text in ticks[1]]
    tick_font = {"fontsize": 8} if any("\n" in text for text in tick_labels) else {}
    fig, axes = plt.subplots(
        len(panels), len(metrics), figsize=(5.5 * len(metrics), 4 * len(panels)), squeeze=False
    )
    for r, (title, rows) in enumerate(panels):
        rows = rows.assign(_line=_line_label(rows, keys))
        for c, (metric, label) in enumerate(metrics):
            ax = axes[r][c]
            letter = chr(ord("a") + r * len(metrics) + c)
            for (condition, line), group in rows.groupby(["condition", "_line"], sort=False):
                style, marker = styles[line]
                color = palette[line if color_by == "line" else condition]
                _draw_line(ax, group, metric, color, style, marker)
            ax.set(xlabel=xlabel, ylabel=label, ylim=(0, 100))
            ax.set_xticks(list(ticks[0]), tick_labels, **tick_font)
            ax.set_title(f"({letter}) {title}, {label.split(':')[0]}", fontsize=10)
            ax.grid(alpha=0.3)
    if color_by == "line":
        handles = [
            plt.Line2D([], [], color=palette[k], ls=styles[k][0], marker=styles[k][1], label=k)
            for k in lines
        ]
    else:
        handles = [plt.Line2D([], [], color=palette[c], label=c) for c in conditions]
        if len(lines) > 1:
            handles += [
                plt.Line2D([], [], color="0.3", ls=styles[k][0], marker=styles[k][1], label=k)
                for k in lines
            ]
    fig.tight_layout()
    # outside the panels, on the right: the saved figure's tight box grows to hold it
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 0.97), frameon=False)
    return fig


def _two_lines(text: str) -> str:
    """ "128 px @ 512 (64 px here)" as "128 px @ 512" over "(64 px here)": on one line,
    the labels of levels as close as blur kernels 1 and 3 run into each other."""
    head, sep, tail = text.partition(" (")
    return f"{head}\n({tail}" if sep else text


def _draw_line(ax, group: pd.DataFrame, metric: str, color, style: str, marker: str) -> None:
    """The mean over seeds at each x, and the CI band (envelope over seeds) when known."""
    low, high = f"{metric}_ci_low", f"{metric}_ci_high"
    aggs = {"value": (metric, "mean")}
    if low in group and high in group:
        aggs |= {"low": (low, "min"), "high": (high, "max")}
    points = group.groupby("x").agg(**aggs).dropna(subset=["value"]).sort_index()
    if points.empty:
        return
    x = points.index.to_numpy(dtype=float)
    ax.plot(x, points["value"], color=color, ls=style, marker=marker, ms=4)
    if "low" in points and points[["low", "high"]].notna().all().all():
        ax.fill_between(x, points["low"], points["high"], color=color, alpha=0.15, lw=0)


def _line_label(rows: pd.DataFrame, keys: Sequence[str]) -> pd.Series:
    if not keys:
        return pd.Series("", index=rows.index)
    parts = [rows[k].astype(str) if k == "model" else f"{k}=" + rows[k].astype(str) for k in keys]
    label = parts[0]
    for part in parts[1:]:
        label = label + ", " + part
    return label


def _clean_rows(summary: pd.DataFrame) -> pd.DataFrame:
    """Unperturbed rows; without a "none" cell, the clean rows of the first sweep."""
    clean = summary[summary["perturbation"] == "none"]
    if not clean.empty or summary.empty:
        return clean
    first = summary[summary["perturbation"] == summary["perturbation"].iloc[0]]
    return first[first["level"] == first["level"].min()]


def _slug(name: object) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("_") or "x"


def _save(fig: Figure, path: Path) -> Path:
    save_figure(fig, path)
    plt.close(fig)
    return path
