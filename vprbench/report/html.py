"""One self-contained report of a results folder, as ``report.html`` and ``report.md``.

The report is gathered once into a list of blocks (headings, key/value tables, data
tables, Markdown, preformatted text, figures) and rendered twice, so both files say the
same. Figures are linked by relative path, so the folder can be moved or served as is.
"""

from __future__ import annotations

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
body { font-family: sans-serif; max-width: 80em; margin: 2em auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
th { background: #f2f2f2; } td:first-child, th:first-child { text-align: left; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; }
figure { margin: 1em 0; } img { max-width: 100%; }
"""


@dataclass(frozen=True)
class Block:
    """One piece of the report. kind: heading (level, text) | text | pre | markdown |
    table (a DataFrame of strings) | pairs (key -> value) | figure (relative path)."""

    kind: str
    content: Any
    level: int = 2


def write_report(results_dir: Path) -> list[Path]:
    """Write ``report.html`` and ``report.md`` into ``results_dir``; return both paths."""
    results_dir = Path(results_dir)
    blocks = collect(results_dir)
    return [
        write_text(results_dir / "report.html", render_html(blocks)),
        write_text(results_dir / "report.md", render_markdown(blocks)),
    ]


def collect(results_dir: Path) -> list[Block]:
    """The report's blocks: run provenance, protocol, tables and figures of the folder."""
    results_dir = Path(results_dir)
    if not (results_dir / "summary.csv").is_file():
        raise VPRBenchError(f"{results_dir}: not a vprbench results folder (no summary.csv)")
    summary = restore_strings(read_table(results_dir / "summary.csv"))
    manifest = _manifest(results_dir / "manifest.json")
    name = _protocol_name(results_dir, summary, manifest)
    blocks = [Block("heading", f"vprbench report: {name}", 1)]
    blocks += _run_blocks(manifest)
    blocks += _protocol_blocks(results_dir, manifest)
    blocks += _summary_blocks(results_dir, summary)
    blocks += _robustness_blocks(results_dir)
    blocks += _table_blocks(results_dir)
    blocks += _figure_blocks(results_dir)
    return blocks


def render_html(blocks: list[Block]) -> str:
    """A standalone HTML page; every text of the folder is escaped."""
    title = next((b.content for b in blocks if b.kind == "heading"), "vprbench report")
    body = [_html_block(b) for b in blocks]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def render_markdown(blocks: list[Block]) -> str:
    """The same report as Markdown."""
    return "\n\n".join(_markdown_block(b) for b in blocks) + "\n"


# --- gathering --------------------------------------------------------------------------


def _manifest(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise VPRBenchError(f"{path}: invalid JSON ({err})") from None


def _protocol_name(results_dir: Path, summary: pd.DataFrame, manifest: dict[str, Any]) -> str:
    name = (manifest.get("protocol") or {}).get("name")
    if not name and "protocol" in summary and len(summary):
        name = str(summary["protocol"].iloc[0])
    return str(name or results_dir.name)


def _run_blocks(manifest: dict[str, Any]) -> list[Block]:
    if not manifest:
        return [Block("heading", "Run"), Block("text", "No manifest.json in this folder.")]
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
    blocks = [Block("heading", "Run"), Block("pairs", pairs)]
    stages = manifest.get("stage_seconds") or {}
    if stages:
        table = pd.DataFrame({"stage": list(stages), "seconds": list(stages.values())})
        blocks += [Block("heading", "Stage durations (s)", 3), Block("table", _format(table))]
    versions = manifest.get("versions") or {}
    if versions:
        table = pd.DataFrame({"package": list(versions), "version": list(versions.values())})
        blocks += [Block("heading", "Versions", 3), Block("table", _format(table))]
    return blocks


def _protocol_blocks(results_dir: Path, manifest: dict[str, Any]) -> list[Block]:
    path = results_dir / "protocol.yaml"
    if path.is_file():
        return [Block("heading", "Protocol"), Block("pre", path.read_text())]
    if manifest.get("protocol"):
        text = yaml.safe_dump(manifest["protocol"], sort_keys=False)
        return [
            Block("heading", "Protocol"),
            Block("text", "No protocol.yaml; the resolved protocol from manifest.json:"),
            Block("pre", text),
        ]
    return []


def _summary_blocks(results_dir: Path, summary: pd.DataFrame) -> list[Block]:
    blocks = [Block("heading", "Summary")]
    md = results_dir / "summary.md"
    if md.is_file():
        blocks.append(Block("markdown", md.read_text()))
    columns = [c for c in SUMMARY_COLUMNS if c in summary and summary[c].notna().any()]
    blocks += [
        Block("heading", f"All summary rows ({len(summary)})", 3),
        Block("table", _format(summary[columns])),
    ]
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
        return [Block("heading", "Robustness"), Block("text", "robustness.csv has no rows.")]
    reference = next((r for r in table.get("reference", []) if r), "")
    note = (
        "Error E = 100 - metric (%); auc_error: mean error over the severity range "
        "(trapezoid over the levels); relative_drop = (clean - worst) / clean."
    )
    if reference:
        note += f" CE and relative CE against the reference model {reference}."
    columns = [c for c in ROBUSTNESS_COLUMNS if c in table and table[c].notna().any()]
    blocks = [Block("heading", "Robustness"), Block("text", note)]
    blocks.append(Block("table", _format(table[columns])))
    if "ce" in table and table["ce"].notna().any():
        mce = mean_ce(table)
        keep = [c for c in mce.columns if mce[c].notna().any()]
        blocks += [Block("heading", "Mean corruption error", 3), Block("table", _format(mce[keep]))]
    return blocks


def _table_blocks(results_dir: Path) -> list[Block]:
    folder = results_dir / "tables"
    if not folder.is_dir():
        return []
    blocks = [Block("heading", "Tables")]
    for path in sorted(folder.glob("*.md")):
        blocks += [Block("heading", path.name, 3), Block("markdown", path.read_text())]
    tex = sorted(folder.glob("*.tex"))
    if tex:
        names = ", ".join(p.relative_to(results_dir).as_posix() for p in tex)
        blocks.append(Block("text", f"LaTeX versions: {names}"))
    return blocks if len(blocks) > 1 else []


def _figure_blocks(results_dir: Path) -> list[Block]:
    folder = results_dir / "plots"
    figures = sorted(folder.rglob("*.png")) if folder.is_dir() else []
    if not figures:
        return []
    return [Block("heading", "Figures")] + [
        Block("figure", p.relative_to(results_dir).as_posix()) for p in figures
    ]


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


def _html_block(block: Block) -> str:
    e = html.escape
    if block.kind == "heading":
        return f"<h{block.level}>{e(block.content)}</h{block.level}>"
    if block.kind == "text":
        return f"<p>{e(block.content)}</p>"
    if block.kind == "pre":
        return f"<pre>{e(block.content)}</pre>"
    if block.kind == "markdown":
        return markdown_to_html(block.content, shift=2)
    if block.kind == "table":
        return block.content.to_html(index=False, escape=True, border=0)
    if block.kind == "pairs":
        rows = "".join(
            f"<tr><th>{e(str(k))}</th><td>{e(str(v))}</td></tr>" for k, v in block.content.items()
        )
        return f"<table>{rows}</table>"
    if block.kind == "figure":
        src, alt = e(quote(block.content)), e(_alt(block.content))
        return (
            f'<figure><img src="{src}" alt="{alt}">'
            f"<figcaption>{e(block.content)}</figcaption></figure>"
        )
    raise ValueError(f"unknown block kind {block.kind!r}")


def _markdown_block(block: Block) -> str:
    if block.kind == "heading":
        return "#" * block.level + " " + block.content
    if block.kind == "text":
        return block.content
    if block.kind == "pre":
        fence = "````" if "```" in block.content else "```"
        return f"{fence}\n{block.content.rstrip()}\n{fence}"
    if block.kind == "markdown":
        return _shift_headings(block.content.strip(), 2)
    if block.kind == "table":
        return markdown_table(block.content)
    if block.kind == "pairs":
        return markdown_table(
            pd.DataFrame({"item": list(block.content), "value": list(block.content.values())})
        )
    if block.kind == "figure":
        return f"![{_alt(block.content)}]({quote(block.content)})"
    raise ValueError(f"unknown block kind {block.kind!r}")


def markdown_table(table: pd.DataFrame) -> str:
    """A pipe table of a DataFrame of strings (``|`` in cells escaped)."""

    def cell(value: Any) -> str:
        return str(value).replace("|", "\\|").replace("\n", " ")

    header = "| " + " | ".join(cell(c) for c in table.columns) + " |"
    align = "|" + "|".join(":--" for _ in table.columns) + "|"
    rows = ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(False)]
    return "\n".join([header, align, *rows])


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
    is_align = len(rows) > 1 and all(re.fullmatch(r":?-+:?", c) for c in rows[1] if c)
    header, body = (rows[0], rows[2:]) if is_align else ([], rows)
    parts = ["<table>"]
    if header:
        parts.append("<tr>" + "".join(f"<th>{_inline_html(c)}</th>" for c in header) + "</tr>")
    for row in body:
        parts.append("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in row) + "</tr>")
    parts.append("</table>")
    return "".join(parts)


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
