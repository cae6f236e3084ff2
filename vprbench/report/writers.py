"""One writer per output format, used by every report (summary.md, the loss and
environment tables, report.md / report.html, gate.md).

Cells arrive as text (numbers already formatted by the caller's rule, e.g.
:func:`vprbench.report.table_format.table_markdown` for bold-best tables); the writers
only lay them out and escape them: ``|`` in a Markdown cell (a sweep or loss name such
as ``"a | b"`` would otherwise add a column), HTML special characters in HTML.
``**text**`` in a cell is bold in both formats.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence

__all__ = ["NAN_MARK", "html_table", "markdown_table", "md_cell"]

#: What a missing number prints as, in every table.
NAN_MARK = "--"
_BOLD_SPAN = re.compile(r"\*\*(.+?)\*\*")


def md_cell(text: object) -> str:
    """Text safe in a Markdown pipe-table cell: ``|`` escaped, newlines as spaces."""
    return str(text).replace("\\|", "|").replace("|", "\\|").replace("\n", " ")


def markdown_table(
    header: Sequence[object], rows: Sequence[Sequence[object]], align: Sequence[str] | None = None
) -> str:
    """A pipe table; ``align`` per column "l" (default) or "r"."""
    align = list(align or ["l"] * len(header))
    if len(align) != len(header):
        raise ValueError(f"{len(align)} alignments for {len(header)} columns")
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"a row of {len(row)} cells under {len(header)} columns: {row}")
    rule = "|" + "|".join("--:" if a == "r" else ":--" for a in align) + "|"
    lines = ["| " + " | ".join(md_cell(h) for h in header) + " |", rule]
    lines += ["| " + " | ".join(md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def html_table(
    header: Sequence[object],
    rows: Sequence[Sequence[object]],
    align: Sequence[str] | None = None,
    css_class: str = "",
) -> str:
    """An escaped HTML table (right-aligned columns get class "r"); ``**x**`` is bold,
    also within a cell (a best value followed by its significance mark, ``**94.37** *``)."""
    align = list(align or ["l"] * len(header))

    def cell(tag: str, text: object, a: str) -> str:
        inner = _BOLD_SPAN.sub(r"<strong>\1</strong>", html.escape(str(text)))
        return f'<{tag} class="r">{inner}</{tag}>' if a == "r" else f"<{tag}>{inner}</{tag}>"

    head = "<tr>" + "".join(cell("th", h, a) for h, a in zip(header, align, strict=True)) + "</tr>"
    body = [
        "<tr>" + "".join(cell("td", c, a) for c, a in zip(row, align, strict=True)) + "</tr>"
        for row in rows
    ]
    attr = f' class="{css_class}"' if css_class else ""
    return f"<table{attr}>" + head + "".join(body) + "</table>"
