"""One self-contained report of a results folder, as ``report.html`` and ``report.md``.

It reads like a paper's results section: a one-line header, then the headline tables
and figures of each experiment kind the folder holds (loss tables 4-5, environments,
degradation curves with their robustness table, the training-size curve; a plain run's
condition tables and bars), each numbered with a caption that says what it shows and
how it was measured; qualitative maps after them; the full summary rows, robustness
rows, protocol and provenance folded in ``<details>`` at the end.

The report is gathered once into blocks and rendered twice, so both files say the same.
``report.html`` embeds its figures (base64 PNG), so the file alone can be shared;
``report.md`` links them by relative path (``plots/...``). Tables go through the one
writer per format (:mod:`vprbench.report.writers`).
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import pandas as pd
import yaml

from vprbench.errors import VPRBenchError
from vprbench.metrics import restore_strings
from vprbench.report.robustness import mean_ce
from vprbench.report.writers import html_table
from vprbench.report.writers import markdown_table as writers_markdown_table
from vprbench.results import read_table, write_text

SUMMARY_COLUMNS = [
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
    "seed",
    "condition",
    "n_queries",
    "room_accuracy",
    "recall_at_1",
    "recall_at_5",
    "median_error_m",
]
ROBUSTNESS_COLUMNS = [
    "environment",
    "model",
    "perturbation",
    "apply_to",
    "train_size",
    "seed",
    "condition",
    "metric",
    "clean",
    "worst",
    "auc_error",
    "relative_drop",
    "ce",
    "relative_ce",
]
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
STYLE = """
body { font-family: sans-serif; max-width: 72em; margin: 1.5em auto; padding: 0 1em;
       line-height: 1.4; color: #222; }
h1 { font-size: 1.6em; margin: 0 0 0.2em; } h2 { margin-top: 1.6em; }
p.lead { color: #555; margin: 0 0 1em; }
.scroll { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: 0.3em 0 1.2em; font-size: 0.85em; }
table.raw { font-size: 0.75em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; }
th { background: #f2f2f2; } .r { text-align: right; }
p.caption { text-align: left; font-size: 0.9em; color: #333; margin: 0.8em 0 0.1em;
            max-width: 60em; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
figure { margin: 0.8em 0 1.5em; } img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #333; max-width: 60em; }
details { margin: 0.5em 0; border-top: 1px solid #ddd; padding-top: 0.4em; }
summary { cursor: pointer; font-weight: bold; }
"""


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


def write_report(results_dir: Path) -> list[Path]:
    """Write ``report.html`` and ``report.md`` into ``results_dir``; return both paths."""
    results_dir = Path(results_dir)
    blocks = collect(results_dir)
    return [
        write_text(results_dir / "report.html", render_html(blocks, results_dir)),
        write_text(results_dir / "report.md", render_markdown(blocks)),
    ]


def collect(results_dir: Path) -> list[Block]:
    """The report's blocks: headline results first, then maps, then the folded details."""
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise ReportError(f"{results_dir}: no such results folder")
    if not (results_dir / "summary.csv").is_file():
        raise ReportError(f"{results_dir}: not a vprbench results folder (no summary.csv)")
    summary = restore_strings(read_table(results_dir / "summary.csv"))
    manifest = _manifest(results_dir / "manifest.json")
    name = _protocol_name(results_dir, summary, manifest)
    ctx = _Context(results_dir, summary, manifest)
    blocks = [Block("heading", f"Results: {name}", 1), Block("lead", _lead(ctx))]
    # the swept axis leads (a training-size sweep also writes loss tables of its "all" rows)
    headline = (
        _suite_headline(ctx)
        + _train_size_blocks(ctx)
        + _environment_blocks(ctx)
        + _robustness_headline(ctx)
        + _loss_blocks(ctx)
    )
    if not headline:  # a plain run: its condition tables and bars are the result
        headline = _condition_blocks(ctx)
    blocks += headline
    blocks += _checkpoint_blocks(manifest)  # a random and a real checkpoint read apart
    blocks += _map_blocks(ctx)
    blocks += _other_figure_blocks(ctx)
    blocks += [Block("heading", "Details")]
    blocks += _summary_blocks(results_dir, summary)
    blocks += _robustness_blocks(results_dir)
    blocks += _protocol_blocks(results_dir, manifest)
    blocks += _run_blocks(manifest)
    return blocks


def render_html(blocks: list[Block], results_dir: Path | None = None) -> str:
    """A standalone HTML page: figures embedded from ``results_dir``, all text escaped."""
    title = next((b.content for b in blocks if b.kind == "heading"), "vprbench report")
    body = [_html_block(b, results_dir) for b in blocks]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def render_markdown(blocks: list[Block]) -> str:
    """The same report as Markdown (figures linked by relative path)."""
    return "\n\n".join(_markdown_block(b) for b in blocks) + "\n"


class ReportError(VPRBenchError):
    """The folder cannot be reported on (missing, not a results folder, bad JSON)."""

    exit_code = 2


# --- gathering --------------------------------------------------------------------------


@dataclass
class _Context:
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


#: The loss tables (vprbench.report.experiments.write_loss_tables) a report leads with.
LOSS_TABLES = ("table4_coarse.md", "table5_fine.md")
#: The bootstrap behind every interval (vprbench.outputs.N_BOOT).
CI_NOTE = "95% bootstrap intervals over queries (1000 resamples, paired across cells)"


def _suite_headline(ctx: _Context) -> list[Block]:
    """A corruption-suite run leads with its scores: mCE, relative mCE and mRR per model
    (averaged over conditions), before the per-type figures."""
    from vprbench.report.robustness import AVG

    path = ctx.results_dir / "suite.csv"
    if not path.is_file():
        return []
    overall = read_table(path)
    rows = overall[overall["condition"].astype(str) == AVG]
    if rows.empty:
        return []

    def number(value: Any, digits: int) -> str:
        return "--" if pd.isna(value) else f"{float(value):.{digits}f}"

    body = [
        [str(r["environment"]), str(r["model"]), str(r["metric"]), number(r["clean"], 2),
         number(r["mce"], 3), number(r["relative_mce"], 3), number(r["mrr"], 3)]
        for _, r in rows.iterrows()
    ]  # fmt: skip
    header = ["environment", "model", "metric", "clean", "mCE", "relative mCE", "mRR"]
    caption = (
        "The corruption suite's scores per model, averaged over conditions: mean corruption "
        "error (mCE) and relative mCE against the pinned reference (-- where the run's world "
        "is not the reference's), and the mean resilience rate (mRR). Per type: suite.md."
    )
    return [
        Block("heading", "Corruption suite", 2),
        ctx.table(header, body, ["l", "l", "l", "r", "r", "r", "r"], caption),
    ]


def _lead(ctx: _Context) -> str:
    m, summary = ctx.manifest, ctx.summary
    protocol = m.get("protocol") or {}
    parts = []
    if protocol.get("description"):
        parts.append(str(protocol["description"]).strip().rstrip(".") + ".")
    dataset = m.get("dataset") or {}
    envs = list(dict.fromkeys(summary["environment"])) if "environment" in summary else []
    if envs:
        where = f"{dataset.get('adapter', 'dataset')}: {', '.join(map(str, envs))}"
        parts.append(f"{where}; {summary['cell'].nunique()} cells, {len(summary)} summary rows.")
    if m.get("protocol_hash"):
        git = (m.get("git") or {}).get("commit", "")
        parts.append(
            f"Protocol hash {str(m['protocol_hash'])[:12]}"
            + (f", vprbench commit {git[:10]}" if git else "")
            + (
                f", finished {m['finished'][:19].replace('T', ' ')} UTC"
                if m.get("finished")
                else ""
            )
            + "; provenance and raw rows are under Details."
        )
    return " ".join(parts)


def _md_table(text: str) -> tuple[str, list[str], list[list[str]], list[str]] | None:
    """(caption, header, rows, align) of a caption + pipe table Markdown file."""
    lines = text.strip().splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip().startswith("|")), None)
    if start is None:
        return None
    caption = " ".join(line.strip() for line in lines[:start] if not line.startswith("#"))
    rows = [_split_row(line) for line in lines[start:] if line.strip().startswith("|")]
    if len(rows) < 2 or not all(re.fullmatch(r":?-+:?", c) for c in rows[1] if c):
        return None
    align = ["r" if c.endswith(":") and not c.startswith(":") else "l" for c in rows[1]]
    return caption, rows[0], rows[2:], align


def _loss_blocks(ctx: _Context) -> list[Block]:
    folder = ctx.results_dir / "tables"
    paths = [folder / name for name in LOSS_TABLES]
    if not any(p.is_file() for p in paths):
        return []
    blocks = [Block("heading", "Loss functions (the paper's Tables 4 and 5)")]
    drawn = ctx.figure(
        "plots/loss_tables.png",
        "Tables 4 (room retrieval accuracy) and 5 (Recall@1) drawn: one bar per condition, "
        "the table's value; a row with two or more seeds has their mean and, as error bars, "
        "their standard deviation. The diamond is the row's average "
        "(plots/loss_tables.png).",
    )
    bars = ctx.figure("plots/bars.png", _bars_caption(ctx, ctx.summary, ""))
    blocks += [b for b in (drawn, bars) if b]
    for path in paths:
        parsed = _md_table(path.read_text()) if path.is_file() else None
        if parsed:
            caption, header, rows, align = parsed
            measured = f" Clean queries, whole training set.{ctx.seeds_note()} {ctx.queries_note()}"
            tex = path.with_suffix(".tex").relative_to(ctx.results_dir).as_posix()
            blocks.append(
                ctx.table(
                    header,
                    rows,
                    align,
                    f"{caption}{measured} Best per column in bold; LaTeX: {tex}.",
                )
            )
    return blocks


def _environment_blocks(ctx: _Context) -> list[Block]:
    path = ctx.results_dir / "exp3_environments.md"
    if not path.is_file():
        return []
    blocks = [Block("heading", "Environments (the paper's Figure 9)")]
    figure = ctx.figure(
        "plots/exp3_recall.png",
        "Recall@1 (%) per environment and lighting condition, baseline (no fine-tuning) "
        f"beside the fine-tuned model; error bars: {CI_NOTE}. Clean queries.{ctx.seeds_note()}",
    )
    if figure:
        blocks.append(figure)
    parsed = _md_table(path.read_text())
    if parsed:
        caption, header, rows, align = parsed
        blocks.append(
            ctx.table(
                header,
                rows,
                align,
                f"{caption} gain = fine-tuned - baseline (points); "
                "best model per row in bold. LaTeX: exp3_environments.tex.",
            )
        )
    return blocks


def _robustness_headline(ctx: _Context) -> list[Block]:
    figures = sorted((ctx.results_dir / "plots").glob("degradation_*.png"))
    path = ctx.results_dir / "robustness.csv"
    if not figures and not path.is_file():
        return []
    blocks = [Block("heading", "Robustness to perturbations (the paper's Figures 6-8)")]
    swept = ctx.summary[ctx.summary["perturbation"].astype(str) != "none"]
    for figure in figures:
        relative = figure.relative_to(ctx.results_dir).as_posix()
        rows = _figure_rows(swept, figure.stem)
        perturbation = str(rows["perturbation"].iloc[0]) if len(rows) else figure.stem
        environment = str(rows["environment"].iloc[0]) if len(rows) else ""
        apply_to = ", ".join(dict.fromkeys(rows["apply_to"].astype(str))) if len(rows) else "?"
        d = ctx.d(environment)
        within = f" within d = {d:g} m" if d is not None else ""
        block = ctx.figure(
            relative,
            f"{perturbation} in {environment}: coarse room accuracy (where the run has rooms) "
            f"and fine Recall@1{within} against the perturbation's level, applied to "
            f"{apply_to}; a row of panels per query condition, a line per model (the mean "
            f"over seeds); each curve starts at the clean level; bands: {CI_NOTE}.",
        )
        if block:
            blocks.append(block)
    if path.is_file():
        blocks += _robustness_summary(ctx, read_table(path))
    examples = sorted((ctx.results_dir / "plots").glob("examples*.png"))
    for example in examples:
        block = ctx.figure(
            example.relative_to(ctx.results_dir).as_posix(),
            "The first query panorama under every swept level of each perturbation "
            "(the paper's Figure 6 images).",
        )
        if block:
            blocks.append(block)
    return blocks


def _figure_rows(swept: pd.DataFrame, stem: str) -> pd.DataFrame:
    """The summary rows a degradation figure plots (its name is degradation_<env>_<p>)."""
    from vprbench.report.degradation import _slug

    for (env, pert), rows in swept.groupby(["environment", "perturbation"], sort=False):
        if stem == f"degradation_{_slug(env)}_{_slug(pert)}":
            return rows
    return swept.iloc[:0]


def _robustness_summary(ctx: _Context, table: pd.DataFrame) -> list[Block]:
    if table.empty:
        return []
    for col in ("environment", "model", "perturbation", "apply_to", "train_size", "reference"):
        if col in table:
            table[col] = table[col].astype(object).fillna("").astype(str)
    table = (
        table[table["condition"].astype(str) == "avg"]
        if "avg" in set(table["condition"].astype(str))
        else table
    )
    keys = ["environment", "model", "perturbation", "apply_to", "train_size", "seed", "metric"]
    varying = [k for k in keys if k in table and table[k].astype(str).nunique() > 1]
    fixed = [k for k in keys if k in table and k not in varying and k != "metric"]
    metrics = ["clean", "worst", "auc_error", "relative_drop"]
    if "ce" in table and table["ce"].notna().any() and (table["ce"] != 1).any():
        metrics += ["ce", "relative_ce"]
    same = ", ".join(f"{k} {table[k].iloc[0]}" for k in fixed)
    caption = (
        "Robustness per perturbation, averaged over the query conditions: clean and worst "
        "value (%), auc_error = mean error 100 - metric over the level range (trapezoid), "
        "relative_drop = (clean - worst) / clean."
        + (f" All rows: {same}." if same else "")
        + " Per condition and the corruption errors: robustness.csv (under Details)."
    )
    shown = table[[*(varying or ["metric"]), *metrics]]
    if "seed" not in varying:
        formatted = _format(shown)
        header = list(formatted.columns)
        align = ["l"] * (len(header) - len(metrics)) + ["r"] * len(metrics)
        return [ctx.table(header, formatted.values.tolist(), align, caption)]
    # several seeds: lead with mean ± sd over them, the per-seed rows folded below
    keys = [k for k in varying if k != "seed"] or ["metric"]
    seeds = ", ".join(map(str, sorted(table["seed"].astype(str).unique())))
    grouped = shown.groupby(keys, sort=False)[metrics]
    mean, sd = grouped.mean(), grouped.std(ddof=1)
    rows = [
        [*((key,) if len(keys) == 1 else key),
         *(f"{mean.loc[key, m]:.2f} ± {sd.loc[key, m]:.2f}" for m in metrics)]
        for key in mean.index
    ]  # fmt: skip
    header = [*keys, *metrics]
    align = ["l"] * len(keys) + ["r"] * len(metrics)
    per_seed = _format(shown)
    folded = Block(
        "details",
        (f"Per seed ({len(per_seed)} rows)", [_raw(per_seed)]),
    )
    note = f" Mean ± standard deviation over seeds {seeds}."
    return [ctx.table(header, rows, align, caption + note), folded]


def _train_size_blocks(ctx: _Context) -> list[Block]:
    figure = ctx.figure(
        "plots/train_size.png",
        "Room accuracy and Recall@1 on clean queries against the number of training (map) "
        f"images the model was fine-tuned and localized with; bands: {CI_NOTE}." + ctx.seeds_note(),
    )
    return [Block("heading", "Training-set size (the paper's Figure 5)"), figure] if figure else []


def _bars_caption(ctx: _Context, rows: pd.DataFrame, environment: str) -> str:
    d = ctx.d(environment) if environment else None
    if d is None and len(ctx.environments()) == 1:
        d = ctx.d(next(iter(ctx.environments())))
    within = f" within d = {d:g} m" if d is not None else ""
    return (
        "Room retrieval accuracy (coarse stage, where the run has rooms) and Recall@1"
        f"{within} (fine stage) per query condition, one bar per cell; error bars: "
        f"{CI_NOTE}. {ctx.queries_note(rows)}"
    )


def _condition_blocks(ctx: _Context) -> list[Block]:
    """A plain run's headline: per environment, its bars and the two paper tables."""
    from vprbench.report.tables import INDEX_RECALL_TITLE, condition_table, has_index_recall

    blocks = [Block("heading", "Results")]
    summary = ctx.summary
    environments = list(dict.fromkeys(summary["environment"]))
    for env in environments:
        rows = summary[summary["environment"] == env]
        if len(environments) > 1:
            blocks.append(Block("heading", str(env), 3))
        suffix = f"_{env}" if len(environments) > 1 else ""
        figure = ctx.figure(f"plots/bars{suffix}.png", _bars_caption(ctx, rows, str(env)))
        if figure:
            blocks.append(figure)
        conditions = list(dict.fromkeys(rows["condition"]))
        d = ctx.d(str(env))
        metrics = [("recall_at_1", f"Recall@1 (%) within d = {d:g} m" if d else "Recall@1 (%)")]
        if rows["room_accuracy"].notna().any():
            metrics.insert(0, ("room_accuracy", "Room retrieval accuracy (%) of the coarse stage"))
        if has_index_recall(rows):
            metrics.append(("index_recall_at_1", INDEX_RECALL_TITLE))
        for metric, label in metrics:
            table = condition_table(rows, metric, conditions)
            blocks.append(
                _pivot_block(
                    ctx,
                    table,
                    f"{label} per cell and query condition; Avg. "
                    f"is the unweighted mean over conditions. Best per "
                    f"column in bold. {ctx.queries_note(rows)}",
                )
            )
    return blocks


def _pivot_block(ctx: _Context, table: pd.DataFrame, caption: str) -> Block:
    from vprbench.report.table_format import table_markdown

    parsed = _md_table(table_markdown(table, ""))
    assert parsed is not None
    _, header, rows, align = parsed
    return ctx.table(header, rows, align, caption)


def _map_blocks(ctx: _Context) -> list[Block]:
    maps = sorted((ctx.results_dir / "plots").glob("map_*.png"))
    if not maps:
        return []
    caption = (
        "{cell}: where each query was taken (ground truth) on the floor plan, map images in "
        "grey; top row: the room the coarse stage retrieved (one colour per room), bottom "
        "row: correct (within d) or incorrect after the fine stage (the paper's Figure 4)."
    )
    figures = []
    for path in maps:
        cell = path.stem[len("map_") :]
        block = ctx.figure(path.relative_to(ctx.results_dir).as_posix(), caption.format(cell=cell))
        if block:
            figures.append(block)
    heading = Block("heading", "Qualitative maps (the paper's Figure 4)")
    if len(figures) <= 4:
        return [heading, *figures]
    return [heading, Block("details", (f"{len(figures)} map figures, one per cell", figures))]


def _other_figure_blocks(ctx: _Context) -> list[Block]:
    folder = ctx.results_dir / "plots"
    pngs = sorted(folder.rglob("*.png")) if folder.is_dir() else []
    rest = [p for p in pngs if p.relative_to(ctx.results_dir).as_posix() not in ctx.used]
    blocks = []
    for path in rest:
        relative = path.relative_to(ctx.results_dir).as_posix()
        block = ctx.figure(relative, f"{_alt(relative)} ({relative}).")
        if block:
            blocks.append(block)
    return [Block("heading", "Other figures"), *blocks] if blocks else []


def _manifest(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ReportError(f"{path}: invalid JSON ({err})") from None


def _protocol_name(results_dir: Path, summary: pd.DataFrame, manifest: dict[str, Any]) -> str:
    name = (manifest.get("protocol") or {}).get("name")
    if not name and "protocol" in summary and len(summary):
        name = str(summary["protocol"].iloc[0])
    return str(name or results_dir.name)


def _checkpoint_blocks(manifest: dict[str, Any]) -> list[Block]:
    """Which weights file made each model's numbers, by path, size and sha256."""
    weights = manifest.get("weights") or {}
    if not weights:
        return []
    rows = [
        [label, w.get("path", ""), f"{w.get('bytes', 0):,}", w.get("sha256", "")]
        for label, w in weights.items()
    ]
    table = pd.DataFrame(rows, columns=["model", "weights file", "bytes", "sha256"])
    return [
        Block("heading", "Checkpoints", 3),
        _raw(table, "The weights each model was built from."),
    ]


def _run_blocks(manifest: dict[str, Any]) -> list[Block]:
    if not manifest:
        return [Block("details", ("Run provenance", [Block("text", "No manifest.json here.")]))]
    git = manifest.get("git") or {}
    dataset = manifest.get("dataset") or {}
    pairs = {
        "protocol hash": manifest.get("protocol_hash"),
        "protocol file": manifest.get("protocol_source"),
        "overrides": ", ".join(map(str, manifest.get("overrides") or [])) or None,
        "git commit": (git.get("commit", "") + (" (dirty)" if git.get("dirty") else "")) or None,
        "started": manifest.get("started"),
        "finished": manifest.get("finished"),
        "dataset": ", ".join(
            f"{k}={dataset[k]}" for k in ("adapter", "environment", "n_map") if k in dataset
        )
        or None,
        "dataset fingerprint": dataset.get("fingerprint"),
        "queries": _inline(dataset.get("n_queries")),
        "seeds": _inline(manifest.get("seeds")),
        "peak memory": _inline(manifest.get("peak_memory")),
    }
    # cache counters: whatever the run recorded about reuse (cells resumed, cache hits)
    for key in sorted(manifest):
        if "cache" in key or key == "cells_resumed":
            value = manifest[key]
            pairs[key.replace("_", " ")] = len(value) if isinstance(value, list) else _inline(value)
    pairs = {k: v for k, v in pairs.items() if v is not None and v != ""}
    inner = [Block("pairs", pairs)]
    stages = manifest.get("stage_seconds") or {}
    if stages:
        table = _format(pd.DataFrame({"stage": list(stages), "seconds": list(stages.values())}))
        inner += [Block("heading", "Stage durations (s)", 4), _raw(table)]
    versions = manifest.get("versions") or {}
    if versions:
        table = pd.DataFrame({"package": list(versions), "version": list(versions.values())})
        inner += [Block("heading", "Versions", 4), _raw(_format(table))]
    return [Block("details", ("Run provenance: commit, dataset, seeds, times, versions", inner))]


def _raw(table: pd.DataFrame, caption: str = "") -> Block:
    """An unnumbered table of strings (raw rows, provenance)."""
    return Block("table", (list(map(str, table.columns)), table.values.tolist(), None, caption))


def _protocol_blocks(results_dir: Path, manifest: dict[str, Any]) -> list[Block]:
    path = results_dir / "protocol.yaml"
    if path.is_file():
        return [
            Block("details", ("Protocol (protocol.yaml, as run)", [Block("pre", path.read_text())]))
        ]
    if manifest.get("protocol"):
        text = yaml.safe_dump(manifest["protocol"], sort_keys=False)
        inner = [
            Block("text", "No protocol.yaml; the resolved protocol from manifest.json:"),
            Block("pre", text),
        ]
        return [Block("details", ("Protocol (from manifest.json)", inner))]
    return []


def _summary_blocks(results_dir: Path, summary: pd.DataFrame) -> list[Block]:
    blocks = []
    md = results_dir / "summary.md"
    if md.is_file():
        blocks.append(
            Block(
                "details",
                ("All condition tables (summary.md)", [Block("markdown", md.read_text())]),
            )
        )
    columns = [c for c in SUMMARY_COLUMNS if c in summary and summary[c].notna().any()]
    blocks.append(
        Block(
            "details",
            (f"All summary rows ({len(summary)}, summary.csv)", [_raw(_format(summary[columns]))]),
        )
    )
    table_dir = results_dir / "tables"
    mds = sorted(table_dir.glob("*.md")) if table_dir.is_dir() else []
    others = [p for p in mds if p.name not in LOSS_TABLES]  # those lead the report
    inner = []
    for path in others:
        inner += [Block("heading", path.name, 4), Block("markdown", path.read_text())]
    tex = sorted(table_dir.glob("*.tex")) if table_dir.is_dir() else []
    if tex:
        names = ", ".join(p.relative_to(results_dir).as_posix() for p in tex)
        inner.append(Block("text", f"LaTeX versions: {names}"))
    if inner:
        blocks.append(Block("details", ("Tables as files (tables/)", inner)))
    return blocks


def _robustness_blocks(results_dir: Path) -> list[Block]:
    path = results_dir / "robustness.csv"
    if not path.is_file():
        return []
    table = read_table(path)
    for col in ("environment", "model", "perturbation", "apply_to", "train_size", "reference"):
        if col in table:
            table[col] = table[col].astype(object).fillna("").astype(str)
    if table.empty:
        return [
            Block("details", ("Robustness rows", [Block("text", "robustness.csv has no rows.")]))
        ]
    reference = next((r for r in table.get("reference", []) if r), "")
    note = (
        "Error E = 100 - metric (%); auc_error: mean error over the severity range "
        "(trapezoid over the levels); relative_drop = (clean - worst) / clean."
    )
    if reference:
        note += f" CE and relative CE against the reference model {reference}."
    columns = [c for c in ROBUSTNESS_COLUMNS if c in table and table[c].notna().any()]
    inner = [Block("text", note), _raw(_format(table[columns]))]
    if "ce" in table and table["ce"].notna().any():
        mce = mean_ce(table)
        keep = [c for c in mce.columns if mce[c].notna().any()]
        inner += [Block("heading", "Mean corruption error", 4), _raw(_format(mce[keep]))]
    return [Block("details", (f"Robustness rows ({len(table)}, robustness.csv)", inner))]


def _inline(value: Any) -> str | None:
    if isinstance(value, dict):
        return ", ".join(f"{k}={_number(v)}" for k, v in value.items()) or None
    return None if value is None else str(value)


def _number(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _format(table: pd.DataFrame) -> pd.DataFrame:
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


# --- rendering --------------------------------------------------------------------------


def _embedded(results_dir: Path | None, relative: str) -> str:
    """The figure as a data: URI (the page needs nothing beside it); a missing file keeps
    its relative link, so the loss shows instead of vanishing."""
    if results_dir is not None:
        path = Path(results_dir) / relative
        if path.is_file():
            return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()
    return quote(relative)


def _html_block(block: Block, results_dir: Path | None = None) -> str:
    e = html.escape
    if block.kind == "heading":
        return f"<h{block.level}>{e(block.content)}</h{block.level}>"
    if block.kind == "text":
        return f"<p>{e(block.content)}</p>"
    if block.kind == "lead":
        return f'<p class="lead">{e(block.content)}</p>'
    if block.kind == "pre":
        return f"<pre>{e(block.content)}</pre>"
    if block.kind == "markdown":
        return markdown_to_html(block.content, shift=2)
    if block.kind == "table":
        header, rows, align, caption = block.content
        table = html_table(header, rows, align, css_class="" if caption else "raw")
        above = f'<p class="caption">{_inline_html(caption)}</p>' if caption else ""
        return f'{above}<div class="scroll">{table}</div>'
    if block.kind == "pairs":
        rows = [[k, v] for k, v in block.content.items()]
        return f'<div class="scroll">{html_table(["item", "value"], rows)}</div>'
    if block.kind == "figure":
        relative, caption = block.content
        src, alt = e(_embedded(results_dir, relative)), e(_alt(relative))
        pdf = Path(relative).with_suffix(".pdf").as_posix()
        vector = ""
        if results_dir is not None and (Path(results_dir) / pdf).is_file():
            vector = f" Vector version: {pdf}."
        return (
            f'<figure><img src="{src}" alt="{alt}">'
            f"<figcaption>{_inline_html(caption + vector)}</figcaption></figure>"
        )
    if block.kind == "details":
        summary, inner = block.content
        body = "\n".join(_html_block(b, results_dir) for b in inner)
        return f"<details><summary>{e(summary)}</summary>\n{body}\n</details>"
    raise ValueError(f"unknown block kind {block.kind!r}")


def _markdown_block(block: Block) -> str:
    if block.kind == "heading":
        return "#" * block.level + " " + block.content
    if block.kind in ("text", "lead"):
        return block.content
    if block.kind == "pre":
        fence = "````" if "```" in block.content else "```"
        return f"{fence}\n{block.content.rstrip()}\n{fence}"
    if block.kind == "markdown":
        return _shift_headings(block.content.strip(), 2)
    if block.kind == "table":
        header, rows, align, caption = block.content
        table = writers_markdown_table(header, rows, align)
        return f"{caption}\n\n{table}" if caption else table
    if block.kind == "pairs":
        return writers_markdown_table(["item", "value"], [[k, v] for k, v in block.content.items()])
    if block.kind == "figure":
        relative, caption = block.content
        return f"![{_alt(relative)}]({quote(relative)})\n\n*{caption}*"
    if block.kind == "details":
        summary, inner = block.content
        body = "\n\n".join(_markdown_block(b) for b in inner)
        return f"<details><summary>{html.escape(summary)}</summary>\n\n{body}\n\n</details>"
    raise ValueError(f"unknown block kind {block.kind!r}")


def markdown_table(table: pd.DataFrame) -> str:
    """A pipe table of a DataFrame of strings (``|`` in cells escaped)."""
    return writers_markdown_table(list(table.columns), [list(r) for r in table.itertuples(False)])


def markdown_to_html(text: str, shift: int = 0) -> str:
    """The Markdown this project writes (headings, pipe tables, paragraphs, **bold**,
    `code`) as escaped HTML; anything else shows as a paragraph of its text."""
    out, para, lines = [], [], text.splitlines()

    def flush() -> None:
        if para:
            out.append(f"<p>{_inline_html(' '.join(para))}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i].strip()
        heading = re.match(r"^(#{1,6})\s+(.*)$", line)
        if heading:
            flush()
            level = min(len(heading.group(1)) + shift, 6)
            out.append(f"<h{level}>{_inline_html(heading.group(2))}</h{level}>")
        elif line.startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(_split_row(lines[i].strip()))
                i += 1
            out.append(_html_pipe_table(rows))
            continue
        elif line:
            para.append(line)
        else:
            flush()
        i += 1
    flush()
    return "\n".join(out)


def _split_row(line: str) -> list[str]:
    cells = re.split(r"(?<!\\)\|", line.strip().strip("|"))
    return [c.strip().replace("\\|", "|") for c in cells]


def _html_pipe_table(rows: list[list[str]]) -> str:
    """A parsed pipe table through the one HTML table writer (alignment kept)."""
    is_align = len(rows) > 1 and all(re.fullmatch(r":?-+:?", c) for c in rows[1] if c)
    if not is_align:  # not a table this project writes: show its text
        return "".join(f"<p>{_inline_html(' | '.join(row))}</p>" for row in rows)
    align = ["r" if c.endswith(":") and not c.startswith(":") else "l" for c in rows[1]]
    return f'<div class="scroll">{html_table(rows[0], rows[2:], align)}</div>'


def _inline_html(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", text)


def _shift_headings(text: str, shift: int) -> str:
    return re.sub(
        r"^(#{1,6})(?=\s)", lambda m: "#" * min(len(m.group(1)) + shift, 6), text, flags=re.M
    )


def _alt(path: str) -> str:
    return Path(path).stem.replace("_", " ")
