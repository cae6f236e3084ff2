"""Reports of a results folder: Markdown tables and figures.

The names below are loaded on first use: ``vprbench.report.writers`` and the other
submodules that need no figures (the gate, a rerun with nothing to draw) should not pay
for importing matplotlib.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "condition_table": "vprbench.report.tables",
    "summary_markdown": "vprbench.report.tables",
    "plot_condition_bars": "vprbench.report.plots",
    "plot_qualitative_maps": "vprbench.report.plots",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'vprbench.report' has no attribute {name!r}")
