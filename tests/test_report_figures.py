"""Figures people put in papers, and the one table writer per format.

Figures are inspected as matplotlib objects (captured at save time): distinct series
styles, interval error bars equal to the CSV's bounds, legends clear of every panel,
map legends and ticks, axes named by the perturbation's parameter and unit, and a PDF
beside every PNG.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_hex

from vprbench import results
from vprbench.gate import GateResult, GateRules, markdown
from vprbench.report import plots
from vprbench.report.degradation import level_label
from vprbench.report.style import CORRECT, INCORRECT, NOT_EVALUATED, ROOM_COLOURS, series_styles
from vprbench.report.writers import html_table, markdown_table


@pytest.fixture
def saved(monkeypatch):
    """The figures save_figure is given, kept open for inspection."""
    figures = []
    real = results.save_figure

    def keep(fig, path, dpi=120):
        fig.canvas.draw()
        fig.test_renderer = fig.canvas.get_renderer()  # close() detaches the canvas
        figures.append(fig)
        return real(fig, path, dpi)

    monkeypatch.setattr(plots, "save_figure", keep)
    return figures


def _bar_summary(n_cells: int) -> pd.DataFrame:
    rows = []
    for i in range(n_cells):
        for j, condition in enumerate(["cloudy", "night"]):
            value = 40.0 + i + 10 * j
            rows.append(
                {
                    "cell": f"model-{i} | loss=TL",
                    "condition": condition,
                    "recall_at_1": value,
                    "recall_at_1_ci_low": value - 3.0,
                    "recall_at_1_ci_high": value + 2.0,
                }
            )
    return pd.DataFrame(rows)


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_series_styles_stay_distinct_past_the_palette():
    styles = series_styles(20)
    assert len({(s.color, s.marker, s.hatch) for s in styles}) == 20
    assert len({s.color for s in styles[:8]}) == 8  # colours first


def test_bars_have_the_csv_intervals_and_a_clear_legend(tmp_path, saved):
    summary = _bar_summary(11)
    path = tmp_path / "bars.png"
    plots.plot_condition_bars(summary, [("recall_at_1", "Recall@1 (%)")], ["cloudy", "night"], path)
    assert path.is_file() and path.with_suffix(".pdf").read_bytes().startswith(b"%PDF")
    fig = saved[0]
    ax = fig.axes[0]
    # 11 cells: 8 colours, then hatches, so no two cells look the same
    looks = {(to_hex(c.patches[0].get_facecolor()), c.patches[0].get_hatch()) for c in ax.containers
             if hasattr(c, "patches")}  # fmt: skip
    assert len(looks) == 11
    # error bars: from ci_low to ci_high of each row
    segments = [
        seg for child in ax.collections for seg in getattr(child, "get_segments", lambda: [])()
    ]
    spans = sorted((round(s[0][1], 6), round(s[1][1], 6)) for s in segments if len(s) == 2)
    expected = sorted((r.recall_at_1_ci_low, r.recall_at_1_ci_high) for r in summary.itertuples())
    assert spans == expected
    renderer = fig.test_renderer
    legend = fig.legends[0].get_window_extent(renderer)
    for axis in fig.axes:
        assert not _overlaps(legend, axis.get_tightbbox(renderer))


def test_map_has_ticks_an_outcome_legend_and_room_colours_apart(tmp_path, saved):
    rooms = [f"room{i}" for i in range(9)]
    map_table = pd.DataFrame(
        {"x": np.arange(9.0), "y": np.zeros(9), "room": rooms, "id": [f"m{i}" for i in range(9)]}
    )
    records = pd.DataFrame(
        {
            "condition": ["cloudy"] * 9,
            "x_true": np.arange(9.0),
            "y_true": np.ones(9),
            "room_pred": rooms,
            "room_correct": [True] * 8 + [False],
            "correct": [True, False] * 4 + [True],
        }
    )
    plots.plot_qualitative_maps(records, map_table, ["cloudy"], tmp_path / "map.png", "m")
    fig = saved[0]
    texts = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert {"correct (within d)", "incorrect", "map image (not evaluated)"} <= set(texts)
    assert set(rooms) <= set(texts)
    for ax in fig.axes:
        assert len(ax.get_xticks()) > 1 and ax.get_xlabel() == "x (m)"
    assert not {CORRECT, INCORRECT, NOT_EVALUATED} & set(ROOM_COLOURS)
    room_colours = {
        to_hex(h.get_color()) for legend in fig.legends for h in legend.legend_handles
        if h.get_label() in rooms
    }  # fmt: skip
    assert not room_colours & {CORRECT.lower(), INCORRECT.lower()}
    renderer = fig.test_renderer
    boxes = [legend.get_window_extent(renderer) for legend in fig.legends]
    assert not _overlaps(boxes[0], boxes[1])
    for box in boxes:
        for ax in fig.axes:
            assert not _overlaps(box, ax.get_window_extent(renderer))


@pytest.mark.parametrize(
    "name, label",
    [
        ("gaussian_noise", "gaussian_noise: noise σ (grey levels, 0-255)"),
        ("occlusion", "occlusion: occluded width (columns)"),
        ("motion_blur", "motion_blur: blur kernel width (px)"),
        ("rotation", "rotation: yaw (degrees)"),
        ("not-installed", "not-installed level"),
    ],
)
def test_degradation_axis_names_the_parameter_and_unit(name, label):
    assert level_label(name) == label


def test_markdown_writer_escapes_pipes_and_checks_shapes():
    text = markdown_table(["cell", "R@1"], [["a | b", "**9.00**"]], ["l", "r"])
    assert text == "| cell | R@1 |\n|:--|--:|\n| a \\| b | **9.00** |"
    # an already escaped pipe is not escaped twice
    assert markdown_table(["c"], [["a \\| b"]]).endswith("| a \\| b |")
    with pytest.raises(ValueError, match="a row of 3 cells under 2 columns"):
        markdown_table(["a", "b"], [["1", "2", "3"]])


def test_html_writer_escapes_and_bolds():
    out = html_table(["<x>", "v"], [["a & b", "**1.00**"]], ["l", "r"])
    assert out == (
        '<table><tr><th>&lt;x&gt;</th><th class="r">v</th></tr>'
        '<tr><td>a &amp; b</td><td class="r"><strong>1.00</strong></td></tr></table>'
    )
    # best and significant: the bold value and its mark, not the Markdown that makes them
    out = html_table(["v"], [["**94.37** *"], ["**71.0 ± 2.1**"]], ["r"])
    assert "<strong>94.37</strong> *" in out and "<strong>71.0 ± 2.1</strong>" in out
    assert "**" not in out


def test_gate_markdown_keeps_its_columns_with_pipes_in_cell_names():
    table = pd.DataFrame(
        [
            {
                "cell": "raw | loss=TL | gaussian_noise=5 / env / cloudy",
                "metric": "recall_at_1", "baseline": 90.0, "current": 85.0,
                "difference": -5.0, "ci_low": -8.0, "ci_high": -2.0, "p_holm": 0.01,
                "verdict": "FAIL",
            }
        ]
    )  # fmt: skip
    text = markdown(GateResult(table), GateRules())
    rows = [line for line in text.splitlines() if line.startswith("|")]
    split = [re.split(r"(?<!\\)\|", row)[1:-1] for row in rows]
    assert {len(r) for r in split} == {8}
    assert "raw \\| loss=TL \\| gaussian_noise=5" in text
