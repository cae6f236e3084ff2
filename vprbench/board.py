"""One comparison across results folders: a row per model, the paper's metrics, and each
model tested against one baseline row (``vprbench board``).

Folders are comparable when they scored the same queries: the same dataset fingerprint
and, per (environment, condition), the same query ids. Their protocols may differ
otherwise (another describer, loss or sweep); every other protocol key that differs is
listed under the table, since a different success radius, say, changes what a number
means. A folder that is not comparable is refused in one line.

The test is the gate's: per metric, the per-query outcomes of a row and of the baseline
row are paired by (environment, condition, query id), pooled over conditions, and
compared by McNemar's exact two-sided test; the p-values of every (row, metric) are
Holm-corrected together. A row is ``better`` or ``worse`` than the baseline only when
its corrected p is below ``alpha``; otherwise ``n.s.``. The default baseline is the
paper's: the single-step (global) untrained row, when a folder has one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError, excerpt
from vprbench.stats import holm, mcnemar_exact

__all__ = ["Board", "BoardError", "board_markdown", "build_board", "write_board"]

#: Protocol keys that may differ between compared folders without being listed: what
#: is compared (models, losses) and what only names or presents the run.
_SAME_QUESTION = ("name", "describers", "losses", "outputs", "gate", "profiles", "describe")
#: (outcome column of the records, short name): room accuracy, then Recall@1 (Tables 4, 5)
METRICS = (("room_correct", "room"), ("correct", "R@1"))


class BoardError(VPRBenchError):
    """Folders that cannot be compared (one line, exit 2)."""


@dataclass
class Board:
    table: pd.DataFrame  # one row per model: metrics per condition, avg, test vs baseline
    baseline: str
    folders: list[str]
    differences: list[str] = field(default_factory=list)
    alpha: float = 0.05


def _load(folder: Path) -> tuple[dict[str, Any], pd.DataFrame]:
    from vprbench.gate import GateMismatch, load_run

    try:
        run = load_run(folder, flag="")
    except GateMismatch as exc:
        raise BoardError(str(exc)) from None
    return run.manifest, run.queries


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(data, dict):
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _differences(manifests: list[dict[str, Any]], names: list[str]) -> list[str]:
    """``key: value in each folder`` for every protocol key the folders do not share."""
    flats = [
        {
            k: v
            for k, v in _flat(m.get("protocol") or {}).items()
            if k.split(".")[0] not in _SAME_QUESTION
        }
        for m in manifests
    ]
    keys = sorted(set().union(*flats))
    out = []
    for key in keys:
        values = [json.dumps(f.get(key), default=str) for f in flats]
        if len(set(values)) > 1:
            shown = ", ".join(f"{n}: {excerpt(v, 40)}" for n, v in zip(names, values, strict=True))
            out.append(f"{key} ({shown})")
    return out


def _check_comparable(folders: list[Path], manifests: list[dict[str, Any]],
                      records: list[pd.DataFrame]) -> None:  # fmt: skip
    first, ref = folders[0], manifests[0]
    queries = _query_sets(records[0])
    for folder, manifest, rows in zip(folders[1:], manifests[1:], records[1:], strict=True):
        ours = (manifest.get("dataset") or {}).get("fingerprint")
        theirs = (ref.get("dataset") or {}).get("fingerprint")
        if ours != theirs:
            raise BoardError(
                f"{folder}: not comparable with {first}: another dataset (fingerprint "
                f"{str(ours)[:12]} vs {str(theirs)[:12]}); a board compares runs on the same "
                "queries"
            )
        if _query_sets(rows) != queries:
            raise BoardError(
                f"{folder}: not comparable with {first}: other queries per environment and "
                "condition; a board compares runs on the same queries"
            )


def _query_sets(records: pd.DataFrame) -> dict[tuple[str, str], frozenset[str]]:
    groups = records.groupby(["environment", "condition"], sort=True)["query_id"]
    return {key: frozenset(ids.astype(str)) for key, ids in groups}


def _rows(folders: list[Path], records: list[pd.DataFrame]) -> dict[str, pd.DataFrame]:
    """{row name: its records}, one row per cell; a name two folders share gets its folder."""
    names = [set(r["cell"].astype(str)) for r in records]
    out: dict[str, pd.DataFrame] = {}
    for folder, rows, own in zip(folders, records, names, strict=True):
        clash = set().union(*(n for n in names if n is not own)) if len(names) > 1 else set()
        for cell, group in rows.groupby("cell", sort=False):
            name = f"{cell} ({folder.name})" if str(cell) in clash else str(cell)
            out[name] = group
    return out


def _default_baseline(rows: dict[str, pd.DataFrame]) -> str:
    """The paper's baseline: the first single-step row of an untrained model."""
    for name, group in rows.items():
        first = group.iloc[0]
        untrained = str(first.get("loss_fine", "none")) == "none"
        if str(first.get("mode", "")) == "global" and untrained:
            return name
    return next(iter(rows))


def _outcomes(group: pd.DataFrame, column: str) -> pd.Series:
    keys = group["environment"].astype(str) + "|" + group["condition"].astype(str) + "|"
    values = group[column].map({True: True, False: False, "True": True, "False": False})
    return pd.Series(values.to_numpy(), index=keys + group["query_id"].astype(str)).dropna()


def build_board(folders: list[Path], baseline: str | None = None, alpha: float = 0.05) -> Board:
    """The board of ``folders`` (see the module docstring)."""
    folders = [Path(f) for f in folders]
    if not folders:
        raise BoardError("board: name at least one results folder")
    loaded = [_load(f) for f in folders]
    manifests, records = [m for m, _ in loaded], [r for _, r in loaded]
    _check_comparable(folders, manifests, records)
    rows = _rows(folders, records)
    if baseline is None:
        baseline = _default_baseline(rows)
    elif baseline not in rows:
        raise BoardError(
            f"board: --baseline '{excerpt(baseline)}' is none of the rows ({', '.join(rows)})"
        )
    conditions = list(dict.fromkeys(c for r in records for c in r["condition"].astype(str)))
    table = pd.DataFrame(index=pd.Index(list(rows), name="model"))
    tests: list[tuple[str, str, float, float]] = []  # (row, metric, difference, p)
    for column, short in METRICS:
        for name, group in rows.items():
            condition_of = group["condition"].astype(str)
            for condition in conditions:
                measured = _outcomes(group[condition_of == condition], column).astype(bool)
                mean = measured.mean() * 100 if len(measured) else np.nan
                table.loc[name, f"{short} {condition}"] = mean
            cols = [f"{short} {c}" for c in conditions]
            table.loc[name, f"{short} avg"] = table.loc[name, cols].astype(float).mean()
        base = _outcomes(rows[baseline], column)
        for name, group in rows.items():
            if name == baseline:
                continue
            mine = _outcomes(group, column)
            shared = base.index.intersection(mine.index)
            if len(shared) == 0:
                continue  # e.g. room accuracy of a single-step row
            b = base.loc[shared].astype(bool).to_numpy()
            m = mine.loc[shared].astype(bool).to_numpy()
            test = mcnemar_exact(b, m, alternative="two-sided")
            tests.append((name, short, (m.mean() - b.mean()) * 100, test.p_value))
    adjusted = holm([p for *_, p in tests]) if tests else []
    for (name, short, diff, _), p in zip(tests, adjusted, strict=True):
        verdict = "n.s." if p >= alpha else ("better" if diff > 0 else "worse")
        table.loc[name, f"{short} vs baseline"] = f"{diff:+.2f} ({verdict}, p={p:.2g})"
    for _, short in METRICS:
        if f"{short} vs baseline" in table:
            table.loc[baseline, f"{short} vs baseline"] = "baseline"
    table = table.dropna(axis=1, how="all")
    names = [f.name for f in folders]
    return Board(table, baseline, [str(f) for f in folders], _differences(manifests, names), alpha)


def _text_table(board: Board) -> tuple[list[str], list[list[str]], list[str]]:
    header = ["model", *map(str, board.table.columns)]
    rows = []
    for name, row in board.table.iterrows():
        cells = [str(name)]
        for value in row.tolist():
            if isinstance(value, float):
                cells.append("--" if np.isnan(value) else f"{value:.2f}")
            else:
                cells.append("" if value is None else str(value))
        rows.append(cells)
    align = ["l", *["l" if "vs baseline" in c else "r" for c in board.table.columns]]
    return header, rows, align


def _caption(board: Board) -> str:
    return (
        f"Room accuracy and Recall@1 (%) per condition; avg: the unweighted mean. Each row is "
        f"tested against {board.baseline} on the same queries (McNemar's exact two-sided "
        f"test, pooled over conditions, Holm-corrected over every row and metric; better or "
        f"worse when p < {board.alpha:g}). Folders: {', '.join(board.folders)}."
    )


def _blocks(board: Board) -> list[Any]:
    from vprbench.report.blocks import Block

    header, rows, align = _text_table(board)
    blocks = [
        Block("heading", "vprbench board", 1),
        Block("table", (header, rows, align, _caption(board))),
    ]
    if board.differences:
        listed = "; ".join(board.differences)
        blocks.append(Block("text", f"The protocols also differ in: {listed}."))
    return blocks


def board_markdown(board: Board) -> str:
    """The board as Markdown (what ``vprbench board`` prints)."""
    from vprbench.report.render import render_markdown

    return render_markdown(_blocks(board))


def write_board(board: Board, out_dir: Path) -> list[Path]:
    """board.md, board.tex, board.csv and a self-contained board.html in ``out_dir``."""
    from vprbench.report.render import render_html
    from vprbench.report.table_format import latex_escape
    from vprbench.results import write_table, write_text

    header, rows, align = _text_table(board)
    blocks = _blocks(board)
    out_dir = Path(out_dir)
    latex = [
        r"\begin{table}[!htb]", r"\centering",
        r"\begin{tabular}{" + "".join("l" if a == "l" else "r" for a in align) + "}",
        r"\toprule", " & ".join(latex_escape(h) for h in header) + r" \\", r"\midrule",
        *[" & ".join(latex_escape(c) for c in row) + r" \\" for row in rows],
        r"\bottomrule", r"\end{tabular}", rf"\caption{{{latex_escape(_caption(board))}}}",
        r"\end{table}",
    ]  # fmt: skip
    return [
        write_text(out_dir / "board.md", board_markdown(board)),
        write_text(out_dir / "board.tex", "\n".join(latex) + "\n"),
        write_table(out_dir / "board.csv", board.table.reset_index()),
        write_text(out_dir / "board.html", render_html(blocks)),
    ]
