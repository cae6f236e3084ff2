"""The pieces a report is gathered into, and what the gatherers share.

A :class:`Block` is one piece of the report (a heading, a table, a figure, ...); the
gatherers (:mod:`vprbench.report.sections`, :mod:`vprbench.report.details`) make them
through a :class:`Context`, which numbers figures and tables in order of appearance,
and :mod:`vprbench.report.render` writes them as HTML and Markdown. Cells arrive here
as text: :func:`format_cells` is the one rule that turns a results table into it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vprbench.errors import VPRBenchError

#: Columns shown with more (or fewer) than 2 decimals.
DIGITS = {
    "median_error_m": 3,
    "relative_drop": 3,
    "ce": 3,
    "relative_ce": 3,
    "mce": 3,
    "relative_mce": 3,
    "seconds": 1,
}
INTEGER_COLUMNS = {"seed", "n_queries", "n_levels", "n_perturbations", "train_size"}

#: The loss tables (vprbench.report.experiments.write_loss_tables) a report leads with.
LOSS_TABLES = ("table4_coarse.md", "table5_fine.md")
#: The bootstrap behind every interval (vprbench.outputs.N_BOOT).
CI_NOTE = "95% bootstrap intervals over queries (1000 resamples, paired across cells)"


@dataclass(frozen=True)
class Block:
    """One piece of the report. kind: heading (level, text) | text | lead | pre |
    markdown | table ((header, rows, align, caption) of strings) | pairs (key -> value)
    | figure ((relative path, caption)) | details ((summary, [blocks]))."""

    kind: str
    content: Any
    level: int = 2


class _Numbers:
    """Numbers figures and tables in order of appearance, for their captions."""

    def __init__(self) -> None:
        self.figure = self.table = 0

    def next(self, kind: str) -> int:
        setattr(self, kind, getattr(self, kind) + 1)
        return getattr(self, kind)


class ReportError(VPRBenchError):
    """The folder cannot be reported on (missing, not a results folder, bad JSON)."""

    exit_code = 2


@dataclass
class Context:
    results_dir: Path
    summary: pd.DataFrame
    manifest: dict[str, Any]

    def __post_init__(self) -> None:
        self.numbers = _Numbers()
        self.used: set[str] = set()  # figures already placed

    def figure(self, relative: str, caption: str) -> Block | None:
        if not (self.results_dir / relative).is_file() or relative in self.used:
            return None
        self.used.add(relative)
        n = self.numbers.next("figure")
        return Block("figure", (relative, f"Figure {n}. {caption}"))

    def table(self, header: list[str], rows: list[list[str]], align: list[str], caption: str):
        n = self.numbers.next("table")
        return Block("table", (header, rows, align, f"Table {n}. {caption}"))

    def environments(self) -> dict[str, dict[str, Any]]:
        return (self.manifest.get("dataset") or {}).get("environments") or {}

    def d(self, environment: str) -> float | None:
        value = self.environments().get(environment, {}).get("d")
        return float(value) if value is not None else None

    def queries_note(self, rows: pd.DataFrame | None = None) -> str:
        rows = self.summary if rows is None else rows
        if "n_queries" not in rows:
            return ""
        per = rows.groupby("condition", sort=False)["n_queries"].max()
        return "Queries per condition: " + ", ".join(f"{c} {int(n)}" for c, n in per.items()) + "."

    def seeds_note(self) -> str:
        seeds = sorted(self.summary["seed"].unique().tolist()) if "seed" in self.summary else []
        if len(seeds) > 1:
            return f" Mean over seeds {', '.join(map(str, seeds))}."
        return f" Seed {seeds[0]}." if seeds else ""


def raw_block(table: pd.DataFrame, caption: str = "") -> Block:
    """An unnumbered table of strings (raw rows, provenance)."""
    return Block("table", (list(map(str, table.columns)), table.values.tolist(), None, caption))


def format_cells(table: pd.DataFrame) -> pd.DataFrame:
    """Every cell as text: levels as written (0.005 stays 0.005), counts as integers,
    other floats to the column's digits (``DIGITS``, else 2); NaN as a dash."""

    def cell(column: str, value: Any) -> str:
        if value is None or (isinstance(value, float) and pd.isna(value)):
            return "—"
        if not isinstance(value, float):
            return str(value)
        if column == "level" or (column in INTEGER_COLUMNS and value.is_integer()):
            return f"{value:g}"
        return f"{value:.{DIGITS.get(column, 2)}f}"

    return pd.DataFrame({c: [cell(c, v) for v in table[c].tolist()] for c in table.columns})


def parse_md_table(text: str) -> tuple[str, list[str], list[list[str]], list[str]] | None:
    """(caption, header, rows, align) of a caption + pipe table Markdown file."""
    lines = text.strip().splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip().startswith("|")), None)
    if start is None:
        return None
    caption = " ".join(line.strip() for line in lines[:start] if not line.startswith("#"))
    rows = [split_row(line) for line in lines[start:] if line.strip().startswith("|")]
    if len(rows) < 2 or not all(re.fullmatch(r":?-+:?", c) for c in rows[1] if c):
        return None
    align = ["r" if c.endswith(":") and not c.startswith(":") else "l" for c in rows[1]]
    return caption, rows[0], rows[2:], align


def split_row(line: str) -> list[str]:
    cells = re.split(r"(?<!\\)\|", line.strip().strip("|"))
    return [c.strip().replace("\\|", "|") for c in cells]


def alt_text(path: str) -> str:
    return Path(path).stem.replace("_", " ")
