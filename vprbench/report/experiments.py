"""The paper's experiment reports: loss tables (Tables 4 and 5) and environments (Figure 9).

Experiment 1 compares losses: Table 4 the room retrieval accuracy of the coarse stage
per coarse loss, Table 5 the Recall@1 of the fine stage per fine loss. Experiment 3
compares the untrained baseline with the fine-tuned model in every environment and
lighting condition (Figure 9, here also as a table with the gain).

Selection rules shared by the functions below:

- ``where`` keeps the rows whose columns equal the given values (``{"seed": 0}``); an
  unknown column is an error.
- Rows that differ only in ``seed`` are replicates: their values are averaged (the
  seeds used are in ``table.attrs["seeds"]`` and in the written captions). Any other
  duplicate (two cells, protocols or models for one table entry) is an error that names
  the columns in which the rows differ, unless their values agree exactly.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.report.style import series_styles
from vprbench.report.writers import markdown_table
from vprbench.results import save_figure, write_text

#: The label of an untrained model in ``loss_coarse`` / ``loss_fine``.
BASELINE = "none"
#: The row key of the paper's baseline: untrained, single-step (global) localization
#: (Sec. 4.2, Table 5). Rows with loss "none" and mode "global" get it.
SINGLE_STEP = "single-step"
BASELINE_LABEL = "baseline (single-step, no fine-tuning)"
#: The untrained model localized hierarchically: a second, labelled row.
HIERARCHICAL_LABEL = "untrained (hierarchical)"
#: Row order of the paper's Tables 4 and 5; other losses follow in order of appearance.
PAPER_LOSS_ORDER = (
    "TL",
    "LE",
    "LT",
    "SH",
    "BH",
    "CL",
    "AL",
    "CV_TL->LT",
    "CV_TL->BH",
    "CV_LT->BH",
)
#: One value each in a loss table: comparing losses across them would compare apples
#: with pears (an error names them; ``where`` picks one).
SINGLE_VALUED = ("describer_coarse", "describer_fine", "environment")
#: Columns that identify a row; the error for a duplicate names those that differ.
IDENTITY = (
    "protocol",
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
)
AVERAGE = "Average"
GAIN = "gain"
FINE_TUNED = "fine-tuned"
BASELINE_COLUMN = "baseline"
HIERARCHICAL_COLUMN = "untrained (hierarchical)"
CAPTION_COARSE = (
    "Room retrieval accuracy (%) for each loss function in the coarse localization task "
    "across different lighting conditions."
)
CAPTION_FINE = (
    "Recall@1 (%) for each loss function in the fine localization task across different "
    "lighting conditions."
)
CAPTION_ENVIRONMENTS = (
    "Recall@1 (%) per environment and lighting condition of the baseline (single-step, no "
    "fine-tuning) and the fine-tuned model."
)


# --- Experiment 1: Tables 4 and 5 --------------------------------------------------------


def loss_tables(
    summary: pd.DataFrame,
    conditions: Sequence[str],
    *,
    where: dict[str, Any] | None = None,
    coarse_for_fine: str | None = None,
) -> dict[str, pd.DataFrame]:
    """Tables 4 ("coarse": room accuracy) and 5 ("fine": Recall@1) of the paper, per loss.

    Rows are losses in the paper's order (TL, LE, LT, SH, BH, CL, AL, then the curricula,
    then any other loss in order of appearance). The untrained rows come first: the
    paper's baseline (loss "none" localized single-step, "baseline (single-step, no
    fine-tuning)"; Table 5 only, it has no room stage), then the untrained model
    localized hierarchically ("untrained (hierarchical)"; the paper's Table 4 has no
    baseline row, but the comparison is what users want). A row's mode is its ``mode``
    column, or, in summaries without one, "global" where room accuracy is empty. Columns are the
    capitalized conditions plus "Average", their unweighted mean (NaN when a condition
    is missing, so rows are never averaged over different conditions).

    Only clean rows (perturbation "none") trained on the whole set (train_size "all")
    count, and they must share one coarse describer, fine describer and environment
    (narrow with ``where``). Seeds are averaged.

    Table 4: room accuracy depends only on the coarse model, so a coarse loss takes it
    from every cell with that ``loss_coarse``, whatever its fine loss (those cells must
    agree). Single-step rows (NaN room accuracy) are left out; without any, "coarse" is
    an empty table.

    Table 5: Recall@1 depends on both stages, so a fine loss L is measured with the
    coarse model held fixed: on the cells with ``loss_fine`` = L and the one
    ``loss_coarse`` those cells have. In Experiment 1 every cell trains both stages with
    the same loss, so R@1 of L is measured on top of coarse model L (the paper does not
    say which coarse model its Table 5 used). A fine loss that appears with several coarse
    losses needs ``coarse_for_fine`` to name one. ``attrs["coarse_loss"]`` maps each fine
    loss to the coarse loss used.
    """
    rows = _single_step_rows(_loss_rows(summary, conditions, where))
    coarse_rows = rows[rows["room_accuracy"].notna()]
    coarse = _loss_table(coarse_rows, "loss_coarse", "room_accuracy", conditions)

    chosen: dict[str, str] = {}
    for loss in dict.fromkeys(rows["loss_fine"]):
        options = list(dict.fromkeys(rows.loc[rows["loss_fine"] == loss, "loss_coarse"]))
        if len(options) == 1:
            chosen[loss] = options[0]
        elif coarse_for_fine in options:
            chosen[loss] = coarse_for_fine
        else:
            raise VPRBenchError(
                f"fine loss {loss!r} appears with several coarse losses ({', '.join(options)}); "
                "name the one to hold fixed with coarse_for_fine"
            )
    held = set(chosen.items())
    fine_rows = rows[
        [pair in held for pair in zip(rows["loss_fine"], rows["loss_coarse"], strict=True)]
    ]
    fine = _loss_table(fine_rows, "loss_fine", "recall_at_1", conditions)
    fine.attrs["coarse_loss"] = {
        _row_label(loss): chosen[loss] for loss in loss_order(fine_rows["loss_fine"])
    }
    return {"coarse": coarse, "fine": fine}


def loss_order(labels: Iterable[str]) -> list[str]:
    """Distinct losses in the paper's table order: baselines, paper losses, others as seen."""
    seen = list(dict.fromkeys(labels))
    first = [loss for loss in (SINGLE_STEP, BASELINE) if loss in seen]
    known = [loss for loss in PAPER_LOSS_ORDER if loss in seen]
    others = [loss for loss in seen if loss not in (*PAPER_LOSS_ORDER, *first)]
    return first + known + others


def row_modes(rows: pd.DataFrame) -> pd.Series:
    """Each row's localization mode: its ``mode``, else "global" where room accuracy is empty."""
    room = rows["room_accuracy"] if "room_accuracy" in rows else rows["room_correct"]
    derived = pd.Series(np.where(room.isna(), "global", "hierarchical"), index=rows.index)
    if "mode" not in rows:
        return derived
    mode = rows["mode"].astype(str)
    return mode.where(mode.isin(["global", "hierarchical"]), derived)


def _single_step_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Untrained single-step rows renamed to the paper's baseline, SINGLE_STEP."""
    untrained = (rows["loss_fine"].astype(str) == BASELINE) & (row_modes(rows) == "global")
    if not untrained.any():
        return rows
    rows = rows.copy()
    rows.loc[untrained, ["loss_coarse", "loss_fine"]] = SINGLE_STEP
    return rows


def write_loss_tables(
    summary: pd.DataFrame,
    conditions: Sequence[str],
    out_dir: Path,
    *,
    records: pd.DataFrame | None = None,
    coarse_for_fine: str | None = None,
    figure: Path | None = None,
    **filters: Any,
) -> list[Path]:
    """Write table4_coarse.md/.tex and table5_fine.md/.tex into ``out_dir``.

    ``figure``: also draw both tables there (:func:`plot_loss_tables`).

    ``filters`` are column = value pairs (``seed=0, environment="FR-A"``), the ``where``
    of ``loss_tables``. Table 4 is skipped when no row has a room accuracy (single-step
    runs have no coarse stage); the paths actually written are returned. With the
    per-query ``records`` of the run, every entry also shows its standard deviation over
    seeds and marks for significant differences from the baseline and from the best
    single loss (:mod:`vprbench.report.significance`).
    """
    tables = loss_tables(
        summary, conditions, where=filters or None, coarse_for_fine=coarse_for_fine
    )
    out_dir = Path(out_dir)
    written: list[Path] = []
    coarse, fine = tables["coarse"], tables["fine"]
    notes = {"coarse": None, "fine": None}
    if records is not None:
        notes = _loss_notes(tables, records, conditions, filters)
    if not coarse.empty:
        caption = CAPTION_COARSE + _seeds_note(coarse) + _notes_caption(notes["coarse"])
        written += _write_pair(
            coarse, caption, "tab:exp1CL", out_dir / "table4_coarse", notes=notes["coarse"]
        )
    caption = f"{CAPTION_FINE} {_coarse_note(fine.attrs['coarse_loss'])}{_seeds_note(fine)}"
    caption += _notes_caption(notes["fine"])
    written += _write_pair(
        fine, caption, "tab:exp1FL", out_dir / "table5_fine", notes=notes["fine"]
    )
    if figure is not None:
        written.append(plot_loss_tables(summary, conditions, Path(figure), **filters))
    return written


LOSS_FIGURE = "loss_tables.png"


def plot_loss_tables(
    summary: pd.DataFrame, conditions: Sequence[str], path: Path, **filters: Any
) -> Path:
    """Tables 4 and 5 drawn: one group of bars per row (loss), one bar per condition.

    The bar is the table's value (the mean over seeds); the error bar the standard
    deviation over seeds of that entry, where it has two or more seeds (a row with one
    seed has none); the diamond is the row's average over conditions.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # here: the tables of this module need no figures

    where = filters or None
    tables = loss_tables(summary, conditions, where=where)
    seeds = sorted(set(_where(summary, where)["seed"])) if "seed" in summary else []
    per_seed = [loss_tables(summary, conditions, where={**filters, "seed": s}) for s in seeds]
    panels = [
        (stage, label)
        for stage, label in (("coarse", "room retrieval accuracy (%)"), ("fine", "Recall@1 (%)"))
        if not tables[stage].empty
    ]
    n_rows = max(len(tables[stage]) for stage, _ in panels)
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(max(7.0, 0.75 * n_rows + 2), 3.6 * len(panels)), squeeze=False
    )
    names = [str(c).capitalize() for c in conditions]
    styles = series_styles(len(names))
    for ax, (stage, label) in zip(axes[:, 0], panels, strict=True):
        table = tables[stage]
        spread = None
        if len(per_seed) > 1:
            stacked = pd.concat([t[stage] for t in per_seed if not t[stage].empty])
            spread = stacked.groupby(level=0).std(ddof=1).reindex(table.index)
        x = np.arange(len(table), dtype=float)  # (R,)
        width = 0.8 / len(names)
        for j, name in enumerate(names):
            values = table[name].to_numpy(float)  # (R,)
            at = x + (j - (len(names) - 1) / 2) * width
            ax.bar(at, values, width, color=styles[j].color, label=name)
            if spread is not None:  # rows with one seed have no spread: no error bar
                std = spread[name].to_numpy(float)
                shown = np.isfinite(std)
                ax.errorbar(at[shown], values[shown], yerr=std[shown], fmt="none",
                            ecolor="black", capsize=2, lw=0.8)  # fmt: skip
        ax.scatter(x, table[AVERAGE], marker="D", color="black", s=18, zorder=3, label=AVERAGE)
        ax.set_xticks(x, labels=list(table.index), rotation=30, ha="right", fontsize=8)
        ax.set(ylim=(0, 100), ylabel=label)
        ax.grid(axis="y", color="0.9")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    seeds_text = f"seeds {', '.join(map(str, seeds))}" if len(seeds) > 1 else "one seed"
    axes[0, 0].set_title(f"Tables 4 and 5 per loss: mean over {seeds_text}; error bars: std")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def is_curriculum(label: str) -> bool:
    return label.startswith("CV_") or "->" in label


def _loss_notes(
    tables: dict[str, pd.DataFrame],
    records: pd.DataFrame,
    conditions: Sequence[str],
    filters: dict[str, Any],
) -> dict[str, Any]:
    """Spread and significance marks of Tables 4 and 5 from the per-query records."""
    from vprbench.report.significance import table_notes

    rows = _where(records, filters or None) if filters else records
    rows = rows[
        (rows["perturbation"].astype(str) == "none") & (rows["train_size"].astype(str) == "all")
    ]
    rows = _single_step_rows(rows)
    out: dict[str, Any] = {}
    coarse = tables["coarse"]
    if coarse.empty:
        out["coarse"] = None
    else:
        room = rows[rows["room_correct"].notna()]
        room = room.assign(_row=[_row_label(loss) for loss in room["loss_coarse"]])
        labels = list(coarse.index)
        out["coarse"] = table_notes(
            coarse, room, "room_correct", conditions,
            baseline=HIERARCHICAL_LABEL if HIERARCHICAL_LABEL in labels else None,
            not_single=[lab for lab in labels if is_curriculum(lab)] + [HIERARCHICAL_LABEL],
        )  # fmt: skip
    fine = tables["fine"]
    held = {(label, coarse_loss) for label, coarse_loss in fine.attrs["coarse_loss"].items()}
    labels = [_row_label(loss) for loss in rows["loss_fine"]]
    keep = [
        (label, coarse_loss) in held
        for label, coarse_loss in zip(labels, rows["loss_coarse"], strict=True)
    ]
    rows = rows.assign(_row=labels)[keep]
    index = list(fine.index)
    baseline = next((b for b in (BASELINE_LABEL, HIERARCHICAL_LABEL) if b in index), None)
    out["fine"] = table_notes(
        fine, rows, "correct", conditions, baseline=baseline,
        not_single=[lab for lab in index if is_curriculum(lab)]
        + [BASELINE_LABEL, HIERARCHICAL_LABEL],
    )  # fmt: skip
    return out


def _notes_caption(notes: Any) -> str:
    if notes is None:
        return ""
    from vprbench.report.significance import notes_caption

    return notes_caption(notes)


def _loss_rows(
    summary: pd.DataFrame, conditions: Sequence[str], where: dict[str, Any] | None
) -> pd.DataFrame:
    """The clean, whole-training-set rows of one describer pair and environment."""
    _require(summary, ["loss_coarse", "loss_fine", "perturbation", "train_size", "condition"])
    _require(summary, ["room_accuracy", "recall_at_1"])
    if not conditions:
        raise VPRBenchError("conditions is empty: name the conditions to tabulate")
    rows = _where(summary, where)
    rows = rows[
        (rows["perturbation"].astype(str) == "none") & (rows["train_size"].astype(str) == "all")
    ]
    if rows.empty:
        raise VPRBenchError("no clean rows (perturbation 'none') with train_size 'all'")
    for column in SINGLE_VALUED:
        values = list(dict.fromkeys(rows[column].astype(str))) if column in rows else []
        if len(values) > 1:
            raise VPRBenchError(
                f"several {column} values ({', '.join(values)}) in the loss tables; "
                f"narrow them with where={{{column!r}: ...}}"
            )
    missing = [c for c in conditions if c not in set(rows["condition"])]
    if missing:
        raise VPRBenchError(f"no rows for condition(s) {', '.join(missing)}")
    return rows


def _loss_table(
    rows: pd.DataFrame, loss_column: str, metric: str, conditions: Sequence[str]
) -> pd.DataFrame:
    """Losses as rows, conditions + Average as columns."""
    values = _collapse(rows, [loss_column, "condition"], metric)
    order = loss_order(rows[loss_column])
    if values.empty:
        table = pd.DataFrame(
            index=pd.Index([], dtype=object), columns=list(conditions), dtype=float
        )
    else:
        table = values.unstack("condition").reindex(index=order, columns=list(conditions))
    table.columns = [str(c).capitalize() for c in conditions]
    table[AVERAGE] = table.mean(axis=1, skipna=False)
    table.index = pd.Index([_row_label(loss) for loss in table.index], name="Loss")
    table.columns.name = None
    table.attrs["seeds"] = _seeds(rows)
    return table


_ROW_LABELS = {SINGLE_STEP: BASELINE_LABEL, BASELINE: HIERARCHICAL_LABEL}


def _row_label(loss: str) -> str:
    return _ROW_LABELS.get(loss, str(loss))


def _coarse_note(coarse_loss: dict[str, str]) -> str:
    """Which coarse model each Table 5 row ran on, in words (single-step rows have none)."""
    keys = {label: loss for loss, label in _ROW_LABELS.items()}
    coarse_loss = {
        label: coarse for label, coarse in coarse_loss.items() if keys.get(label) != SINGLE_STEP
    }
    same = all(coarse == keys.get(label, label) for label, coarse in coarse_loss.items())
    if same:
        return "Each row runs on top of the coarse model trained with the same loss."
    used = set(coarse_loss.values())
    if len(used) == 1:
        coarse = used.pop()
        name = "the untrained coarse model" if coarse == BASELINE else f"coarse model {coarse}"
        return f"All rows run on top of {name}."
    pairs = ", ".join(f"{label}: {coarse}" for label, coarse in coarse_loss.items())
    return f"Coarse loss per row: {pairs}."


# --- Experiment 3: environments ------------------------------------------------------------


def environment_table(summary: pd.DataFrame, where: dict[str, Any] | None = None) -> pd.DataFrame:
    """Experiment 3 (Figure 9) as a table: Recall@1 per (environment, condition) and model.

    Columns: "baseline" (the paper's: loss_fine "none" localized single-step), then
    "untrained (hierarchical)" (loss "none" localized hierarchically) where the summary
    has both, then "fine-tuned" (the other rows) and "gain" = fine-tuned - baseline.
    Without single-step untrained rows (an older summary) the hierarchical ones are the
    baseline. With several fine-tuned models, there is one column per model label (the
    ``model`` column, else ``loss_fine``) and no gain. Only clean rows count; rows keep
    their order of appearance, so environments with different condition sets
    (cloudy/sunny, day/night) sit side by side. An entry a model lacks is NaN.
    ``attrs["fine_tuned_model"]`` names the single fine-tuned model.
    """
    _require(summary, ["loss_fine", "perturbation", "environment", "condition", "recall_at_1"])
    rows = _where(summary, where)
    rows = rows[rows["perturbation"].astype(str) == "none"]
    if rows.empty:
        raise VPRBenchError("no clean rows (perturbation 'none') for the environment table")
    labels = rows["model"].astype(str) if "model" in rows else rows["loss_fine"].astype(str)
    untrained = rows["loss_fine"].astype(str) == BASELINE
    modes = row_modes(rows) if "room_accuracy" in rows else pd.Series("", index=rows.index)
    single = untrained & (modes == "global")
    if single.any():
        column = pd.Series(HIERARCHICAL_COLUMN, index=rows.index).where(~single, BASELINE_COLUMN)
    else:
        column = pd.Series(BASELINE_COLUMN, index=rows.index)
    rows = rows.assign(_column=labels.where(~untrained, column))
    tuned = list(dict.fromkeys(rows.loc[~untrained, "_column"]))
    if len(tuned) == 1:
        rows.loc[~untrained, "_column"] = FINE_TUNED
    values = _collapse(rows, ["environment", "condition", "_column"], "recall_at_1")
    present = set(rows.loc[untrained, "_column"])
    columns = [c for c in (BASELINE_COLUMN, HIERARCHICAL_COLUMN) if c in present] + (
        [FINE_TUNED] if len(tuned) == 1 else tuned
    )
    pairs = list(dict.fromkeys(zip(rows["environment"], rows["condition"], strict=True)))
    table = values.unstack("_column").reindex(
        index=pd.MultiIndex.from_tuples(pairs), columns=columns
    )
    table.index.names = ["Environment", "Condition"]
    table.columns.name = None
    if len(tuned) == 1 and BASELINE_COLUMN in present:
        table[GAIN] = table[FINE_TUNED] - table[BASELINE_COLUMN]
    table.attrs["seeds"] = _seeds(rows)
    if len(tuned) == 1:
        table.attrs["fine_tuned_model"] = tuned[0]
    return table


def plot_environment_bars(
    summary: pd.DataFrame,
    out_path: Path,
    title: str = "",
    *,
    where: dict[str, Any] | None = None,
) -> Path:
    """Figure 9 of the paper: Recall@1 bars per environment and condition, baseline vs tuned.

    The baseline is the paper's (single-step, untrained); the hierarchical untrained
    column of the table is not drawn.

    One group of side-by-side bars (one per model) per (environment, condition), each
    labelled with its value; the condition names the ticks, the environment is written
    beneath its conditions.
    """
    table = environment_table(summary, where)
    return _plot_environments(table, Path(out_path), title, _environment_ci(summary, where))


def write_environment_report(
    summary: pd.DataFrame,
    out_dir: Path,
    *,
    where: dict[str, Any] | None = None,
    records: pd.DataFrame | None = None,
) -> list[Path]:
    """Write exp3_environments.md/.tex and plots/exp3_recall.png into ``out_dir``.

    With the per-query ``records``, each gain carries a mark when the fine-tuned model
    differs significantly from the baseline in that row (paired exact McNemar, seeds
    pooled, Holm over the table's rows) and the fine-tuned entries their spread over seeds.
    """
    table = environment_table(summary, where)
    out_dir = Path(out_dir)
    caption = CAPTION_ENVIRONMENTS + _seeds_note(table)
    if "fine_tuned_model" in table.attrs:
        caption += f" Fine-tuned model: {table.attrs['fine_tuned_model']}."
    notes = None
    if records is not None and GAIN in table.columns:
        notes, text = _environment_notes(table, records, where)
        caption += text
    # the comparison is baseline vs fine-tuned in each row, so the row's best is bold
    stem = out_dir / "exp3_environments"
    written = _write_pair(table, caption, "tab:exp3environments", stem, best="row", notes=notes)
    plot = _plot_environments(
        table, out_dir / "plots" / "exp3_recall.png", "", _environment_ci(summary, where)
    )
    return [*written, plot]


def _environment_notes(
    table: pd.DataFrame, records: pd.DataFrame, where: dict[str, Any] | None
) -> tuple[pd.DataFrame, str]:
    """(notes per entry, caption text) of the Exp 3 table: spread and gain marks."""
    from vprbench.report.significance import MARK_BASELINE, _outcomes, _paired, _spread
    from vprbench.stats import holm, mcnemar_exact

    rows = _where(records, where) if where else records
    rows = rows[rows["perturbation"].astype(str) == "none"]
    untrained = rows["loss_fine"].astype(str) == BASELINE
    single = untrained & (row_modes(rows) == "global")
    base_rows = rows[single] if single.any() else rows[untrained]
    tuned_rows = rows[~untrained]
    notes = pd.DataFrame("", index=table.index, columns=table.columns, dtype=object)
    tests = []
    for env, condition in table.index:
        tuned = tuned_rows[
            (tuned_rows["environment"] == env) & (tuned_rows["condition"] == condition)
        ]
        base = base_rows[(base_rows["environment"] == env) & (base_rows["condition"] == condition)]
        if tuned.empty or base.empty:
            continue
        outcomes = _outcomes(tuned, "correct")
        spread = _spread(outcomes, [condition]).get(condition)
        if spread is not None and np.isfinite(spread):
            notes.loc[(env, condition), FINE_TUNED] = f" ± {spread:.2f}"
        b, c = _paired(outcomes, _outcomes(base, "correct"), None)
        if len(b):
            tests.append(((env, condition), mcnemar_exact(b, c).p_value))
    if not tests:
        return notes, ""
    adjusted = holm([p for _, p in tests])
    for (key, _), p in zip(tests, adjusted, strict=True):
        if p < 0.05:
            notes.loc[key, GAIN] = f" {MARK_BASELINE}"
    text = (
        f" {MARK_BASELINE}: the fine-tuned model differs from the baseline (paired exact "
        f"McNemar, two-sided, seeds pooled, Holm over {len(tests)} tests, adjusted p < 0.05)."
    )
    if (notes[FINE_TUNED] != "").any():
        text += " ± is the standard deviation over seeds."
    return notes, text


def _environment_ci(
    summary: pd.DataFrame, where: dict[str, Any] | None
) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """The bootstrap 95% CI bounds laid out as ``environment_table`` (None without them)."""
    low, high = "recall_at_1_ci_low", "recall_at_1_ci_high"
    if low not in summary or high not in summary or summary[low].isna().all():
        return None
    return tuple(  # type: ignore[return-value]
        environment_table(summary.assign(recall_at_1=summary[bound]), where).drop(
            columns=[GAIN], errors="ignore"
        )
        for bound in (low, high)
    )


def _plot_environments(
    table: pd.DataFrame,
    path: Path,
    title: str,
    ci: tuple[pd.DataFrame, pd.DataFrame] | None = None,
) -> Path:
    """Grouped bars; ``ci`` (low, high tables) draws the 95% CI of each bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # here: the tables of this module need no figures

    models = [c for c in table.columns if c not in (GAIN, HIERARCHICAL_COLUMN)]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(models) * len(table) + 2), 4.2))
    environments = list(dict.fromkeys(table.index.get_level_values(0)))
    env_of = np.array([environments.index(e) for e in table.index.get_level_values(0)])
    x = np.arange(len(table)) + 0.5 * env_of  # (G,) a gap between environments
    width = 0.8 / len(models)
    styles = series_styles(len(models))
    for j, model in enumerate(models):
        values = table[model].to_numpy(float)  # (G,)
        shown = ~np.isnan(values)
        offset = (j - (len(models) - 1) / 2) * width
        yerr = None
        if ci is not None:
            below = values - ci[0][model].to_numpy(float)
            above = ci[1][model].to_numpy(float) - values
            yerr = np.clip(np.nan_to_num(np.vstack([below, above])[:, shown]), 0, None)
        bars = ax.bar(
            x[shown] + offset, values[shown], width, label=model, color=styles[j].color,
            hatch=styles[j].hatch, yerr=yerr, capsize=2, error_kw={"lw": 0.8},
        )  # fmt: skip
        tops = values[shown] + (yerr[1] if yerr is not None else 0)  # above the error bar
        for bar, value, top in zip(
            bars, values[shown], np.broadcast_to(tops, values[shown].shape), strict=True
        ):
            ax.text(
                bar.get_x() + bar.get_width() / 2,
                top + 1,
                f"{value:.1f}",
                ha="center",
                va="bottom",
                fontsize=7,
            )
    ax.set_xticks(x, labels=list(table.index.get_level_values(1)))
    centers = [x[env_of == i].mean() for i in range(len(environments))]
    below = ax.secondary_xaxis("bottom")
    below.set_xticks(centers, labels=environments)
    below.tick_params(axis="x", length=0, pad=20)
    for i in range(1, len(environments)):  # separators between environments
        ax.axvline((x[env_of == i - 1].max() + x[env_of == i].min()) / 2, color="0.85", lw=0.8)
    ax.set(ylim=(0, 100), ylabel="Recall@1 (%)", title=title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


# --- formatting ------------------------------------------------------------------------


def table_markdown(
    table: pd.DataFrame,
    caption: str,
    digits: int = 2,
    best: str = "column",
    notes: pd.DataFrame | None = None,
) -> str:
    """The caption, a blank line and a Markdown table; best value per column in **bold**.

    "Best" is the highest value after rounding to ``digits``, so entries that print the
    same are bold alike (ties all bold; a baseline row competes too). NaN prints "--".
    ``best="row"`` bolds the best model of each row instead (the gain column never).
    ``notes`` (same index and columns, text) is printed after each value (spread, marks).
    """
    header = [*_index_names(table), *map(str, table.columns)]
    formatted = _formatted(table, digits, lambda text: f"**{text}**", best, notes)
    rows = [[*keys, *cells] for keys, cells in formatted]
    align = ["l"] * table.index.nlevels + ["r"] * table.shape[1]
    text = markdown_table(header, rows, align) + "\n"
    return f"{caption}\n\n{text}" if caption else text


def table_latex(
    table: pd.DataFrame,
    caption: str,
    label: str,
    digits: int = 2,
    best: str = "column",
    notes: pd.DataFrame | None = None,
) -> str:
    """A booktabs ``table`` with \\caption and \\label; best value per column in \\textbf.

    Bold and NaN as in ``table_markdown``; text is escaped for LaTeX, "->" becomes
    $\\rightarrow$ ("CV_TL->BH" -> "CV\\_TL$\\rightarrow$BH").
    """
    header = [*_index_names(table), *map(str, table.columns)]
    lines = [
        r"\begin{table}[!htb]",
        r"\centering",
        r"\begin{tabular}{" + "l" * table.index.nlevels + "r" * table.shape[1] + "}",
        r"\toprule",
        " & ".join(latex_escape(h) for h in header) + r" \\",
        r"\midrule",
    ]
    if notes is not None:
        notes = notes.map(_latex_note)
    for keys, cells in _formatted(table, digits, lambda text: rf"\textbf{{{text}}}", best, notes):
        lines.append(" & ".join([*map(latex_escape, keys), *cells]) + r" \\")
    lines += [
        r"\bottomrule",
        r"\end{tabular}",
        rf"\caption{{{latex_escape(caption)}}}",
        rf"\label{{{label}}}",
        r"\end{table}",
    ]
    return "\n".join(lines) + "\n"


_LATEX = {
    "->": r"$\rightarrow$",
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    ">": r"$>$",
    "<": r"$<$",
}
_LATEX_PATTERN = re.compile("|".join(re.escape(k) for k in _LATEX))


def latex_escape(text: str) -> str:
    """Text safe in a LaTeX table cell or caption, in one pass (nothing escaped twice)."""
    return _LATEX_PATTERN.sub(lambda m: _LATEX[m.group(0)], str(text))


def _index_names(table: pd.DataFrame) -> list[str]:
    return [str(n) if n is not None else "" for n in table.index.names]


def _latex_note(text: str) -> str:
    return str(text).replace("±", r"$\pm$").replace("†", r"$^\dagger$").replace("*", r"$^*$")


def _formatted(
    table: pd.DataFrame,
    digits: int,
    bold: Callable[[str], str],
    best: str = "column",
    notes: pd.DataFrame | None = None,
) -> list[tuple[list[str], list[str]]]:
    """(index texts, cell texts) per row, the best value (per column or row) through ``bold``."""
    if best not in ("column", "row"):
        raise VPRBenchError(f"best must be 'column' or 'row', got {best!r}")
    rounded = table.astype(float).round(digits)
    compared = [c for c in rounded.columns if c != GAIN]
    column_best = rounded.max(axis=0)
    out = []
    for key, row in rounded.iterrows():
        keys = [str(k) for k in (key if isinstance(key, tuple) else (key,))]
        row_best = row[compared].max()
        cells = []
        for column, value in row.items():
            if pd.isna(value):
                cells.append("--")
                continue
            text = f"{value:.{digits}f}"
            if best == "row":
                top = column != GAIN and value == row_best
            else:
                top = value == column_best[column]
            note = "" if notes is None else str(notes.at[key, column])
            cells.append((bold(text) if top else text) + note)
        out.append((keys, cells))
    return out


def _write_pair(
    table: pd.DataFrame,
    caption: str,
    label: str,
    stem: Path,
    best: str = "column",
    notes: Any = None,
) -> list[Path]:
    """``stem``.md and ``stem``.tex of ``table`` (``notes``: TableNotes or a DataFrame)."""
    text = getattr(notes, "text", notes)
    return [
        write_text(stem.with_suffix(".md"), table_markdown(table, caption, best=best, notes=text)),
        write_text(
            stem.with_suffix(".tex"), table_latex(table, caption, label, best=best, notes=text)
        ),
    ]


# --- selection -------------------------------------------------------------------------


def _require(summary: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in summary]
    if missing:
        raise VPRBenchError(f"summary lacks the column(s) {', '.join(missing)}")


def _where(summary: pd.DataFrame, where: dict[str, Any] | None) -> pd.DataFrame:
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


def _collapse(rows: pd.DataFrame, keys: list[str], metric: str) -> pd.Series:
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


def _seeds(rows: pd.DataFrame) -> list[Any]:
    return sorted(rows["seed"].unique().tolist()) if "seed" in rows else []


def _seeds_note(table: pd.DataFrame) -> str:
    seeds = table.attrs.get("seeds", [])
    if len(seeds) < 2:
        return ""
    return f" Mean over seeds {', '.join(map(str, seeds))}."
