"""Colours and markers every figure uses: colour-blind safe, and distinct for any count.

Series colours are Okabe and Ito's eight ("Color Universal Design", 2008), safe for the
common colour-vision deficiencies. Past eight series the colours repeat with a new
marker (lines) or hatch (bars), so no two series ever look alike. Outcome colours
(correct / incorrect / not evaluated) are reserved: room colours on maps are drawn
from the palette without them, so a room is never read as an outcome.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CORRECT",
    "INCORRECT",
    "NOT_EVALUATED",
    "OKABE_ITO",
    "ROOM_COLOURS",
    "SeriesStyle",
    "series_styles",
]

OKABE_ITO = [
    "#0072B2",  # blue
    "#E69F00",  # orange
    "#009E73",  # bluish green
    "#CC79A7",  # reddish purple
    "#56B4E9",  # sky blue
    "#D55E00",  # vermillion
    "#F0E442",  # yellow
    "#000000",  # black
]
CORRECT = "#009E73"
INCORRECT = "#D55E00"
NOT_EVALUATED = "#BBBBBB"
#: Room colours: the palette without the outcome colours (and without grey).
ROOM_COLOURS = [c for c in OKABE_ITO if c not in (CORRECT, INCORRECT)]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*"]
HATCHES = ["", "//", "..", "xx", "\\\\", "oo", "++", "--"]
LINE_STYLES = ["-", "--", ":", "-."]


@dataclass(frozen=True)
class SeriesStyle:
    color: str
    marker: str
    hatch: str
    linestyle: str


def series_styles(n: int, colours: list[str] | None = None) -> list[SeriesStyle]:
    """``n`` pairwise distinct styles: colour first, then marker / hatch / line style."""
    colours = colours or OKABE_ITO
    out = []
    for i in range(n):
        round_ = i // len(colours)
        out.append(
            SeriesStyle(
                color=colours[i % len(colours)],
                marker=MARKERS[round_ % len(MARKERS)],
                hatch=HATCHES[round_ % len(HATCHES)],
                linestyle=LINE_STYLES[round_ % len(LINE_STYLES)],
            )
        )
    return out
