"""Summary tables in the layout of the paper's Tables 4 and 5 (conditions + average)."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd


def condition_table(
    summary: pd.DataFrame, metric: str, conditions: Sequence[str], rows: Sequence[str] = ("cell",)
) -> pd.DataFrame:
    """Pivot ``metric`` to one row per ``rows`` key, conditions as columns, plus 'Avg.'.

    The average is the unweighted mean over conditions, as in the paper's tables.
    """
    table = summary.pivot_table(index=list(rows), columns="condition", values=metric, sort=False)
    table = table[[c for c in conditions if c in table.columns]]
    table["Avg."] = table.mean(axis=1)
    table.columns = [str(c).capitalize() if c != "Avg." else c for c in table.columns]
    return table


def _markdown(table: pd.DataFrame, digits: int = 2) -> str:
    """Markdown with the best value per column in bold (the one Markdown table writer)."""
    from vprbench.report.table_format import table_markdown

    return table_markdown(table, "", digits).rstrip("\n")


#: What an approximate index's recall table shows (vprbench.approximate).
INDEX_RECALL_TITLE = "Approximate search index: queries whose top 1 is the exact search's (%)"


def has_index_recall(summary: pd.DataFrame) -> bool:
    """Whether any cell of ``summary`` searched with an approximate index (and so has
    its recall against exact search)."""
    return "index_recall_at_1" in summary and bool(summary["index_recall_at_1"].notna().any())


def summary_markdown(
    summary: pd.DataFrame, conditions: Sequence[str], d: float, hierarchical: bool, title: str
) -> str:
    """The summary as Markdown: coarse room accuracy (Table 4) and fine Recall@1 (Table 5)."""
    rows = ("cell", "describer_coarse", "describer_fine") if hierarchical else ("cell",)
    parts = [f"# {title}", ""]
    if hierarchical:
        parts += [
            "## Coarse localization: room retrieval accuracy (%)",
            "",
            _markdown(condition_table(summary, "room_accuracy", conditions, rows)),
            "",
        ]
    parts += [
        f"## Fine localization: Recall@1 (%) within d = {d:g} m",
        "",
        _markdown(condition_table(summary, "recall_at_1", conditions, rows)),
        "",
        "## Recall@5 (%)",
        "",
        _markdown(condition_table(summary, "recall_at_5", conditions, rows)),
        "",
        "## Median localization error (m)",
        "",
        _markdown(condition_table(summary, "median_error_m", conditions, rows), digits=3).replace(
            "**", ""
        ),
        "",
    ]
    if has_index_recall(summary):
        table = condition_table(summary, "index_recall_at_1", conditions, rows)
        parts += [f"## {INDEX_RECALL_TITLE}", "", _markdown(table), ""]
    return "\n".join(parts)
