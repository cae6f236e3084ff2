"""Reports of a results folder: Markdown tables and figures."""

from vprbench.report.plots import plot_condition_bars, plot_qualitative_maps
from vprbench.report.tables import condition_table, summary_markdown

__all__ = ["condition_table", "plot_condition_bars", "plot_qualitative_maps", "summary_markdown"]
