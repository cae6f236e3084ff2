"""A report's blocks written out: a standalone HTML page and the same report as Markdown.

``report.html`` embeds its figures (base64 PNG), so the file alone can be shared;
``report.md`` links them by relative path (``plots/...``). Tables go through the one
writer per format (:mod:`vprbench.report.writers`); :func:`markdown_to_html` shows the
Markdown this project writes (``summary.md``, ``tables/*.md``) inside the page.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path
from urllib.parse import quote

import pandas as pd

from vprbench.report.blocks import Block, alt_text, split_row
from vprbench.report.writers import html_table
from vprbench.report.writers import markdown_table as writers_markdown_table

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
        src, alt = e(_embedded(results_dir, relative)), e(alt_text(relative))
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
        return f"![{alt_text(relative)}]({quote(relative)})\n\n*{caption}*"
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
                rows.append(split_row(lines[i].strip()))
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
