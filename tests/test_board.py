"""vprbench board: one comparison across results folders of the same queries."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from tests.test_rerun import TWO_CELLS
from vprbench.board import build_board
from vprbench.cli import main
from vprbench.stats import holm, mcnemar_exact


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Three runs: single-step raw + fourier; hierarchical hog (same queries); and hog on
    another rendering of the world (other queries)."""
    root = tmp_path_factory.mktemp("board")
    base = {**TWO_CELLS, "outputs": {"plots": False}}
    runs = {
        "single": {**base, "name": "single", "localization": {"mode": "global", "d": 0.5}},
        "hier": {**base, "name": "hier", "describers": ["hog"]},
        "other": {
            **base, "name": "other", "describers": ["hog"],
            "dataset": {**base["dataset"], "params": {**base["dataset"]["params"], "height": 24}},
        },
    }  # fmt: skip
    for name, raw in runs.items():
        path = root / f"{name}.yaml"
        path.write_text(yaml.safe_dump(raw))
        args = ["run", str(path), "--results", str(root / "r"), "--cache", str(root / "c")]
        assert main([*args, "--no-progress", "-q"]) == 0
    return {name: root / "r" / name for name in runs}


def _outcomes(folder, cell, column):
    q = pd.read_csv(folder / "queries.csv")
    q = q[q["cell"] == cell].sort_values(["environment", "condition", "query_id"])
    return q[column].astype(bool).to_numpy()


@pytest.mark.slow
def test_a_board_tests_every_row_against_the_single_step_baseline(folders):
    board = build_board([folders["single"], folders["hier"]])
    assert board.baseline == "raw"  # the paper's: single-step, untrained
    assert list(board.table.index) == ["raw", "fourier", "hog"]
    # Recall@1 per condition as the records give it, and its unweighted average
    q = pd.read_csv(folders["hier"] / "queries.csv")
    night = q[(q["cell"] == "hog") & (q["condition"] == "night")]["correct"].mean() * 100
    assert board.table.loc["hog", "R@1 night"] == pytest.approx(night)
    mean = board.table.loc["hog", ["R@1 cloudy", "R@1 night"]].mean()
    assert board.table.loc["hog", "R@1 avg"] == pytest.approx(mean)
    # the paired test: McNemar two-sided, pooled over conditions, Holm over rows
    base = _outcomes(folders["single"], "raw", "correct")
    p = [
        mcnemar_exact(base, _outcomes(f, c, "correct")).p_value
        for f, c in ((folders["single"], "fourier"), (folders["hier"], "hog"))
    ]
    adjusted = holm(p)
    text = board.table.loc["fourier", "R@1 vs baseline"]
    assert f"p={adjusted[0]:.2g}" in text
    diff = (_outcomes(folders["single"], "fourier", "correct").mean() - base.mean()) * 100
    assert text.startswith(f"{diff:+.2f}")
    assert ("n.s." in text) == (adjusted[0] >= 0.05)
    assert board.table.loc["raw", "R@1 vs baseline"] == "baseline"
    # room accuracy: measured for the hierarchical row only, and nothing to test it on
    assert (
        np.isnan(board.table.loc["raw", "room cloudy"])
        and board.table.loc["hog", "room cloudy"] >= 0
    )
    # what else differs between the protocols is listed
    assert any(d.startswith("localization.mode") for d in board.differences)


@pytest.mark.slow
def test_board_writes_every_format_and_refuses_other_queries(folders, tmp_path, capsys):
    out = tmp_path / "board"
    args = ["board", str(folders["single"]), str(folders["hier"]), "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "| model |" in printed and "baseline" in printed
    for name in ("board.md", "board.tex", "board.csv", "board.html"):
        assert (out / name).is_file()
    assert r"\begin{tabular}" in (out / "board.tex").read_text()
    assert "**" not in (out / "board.html").read_text()
    table = pd.read_csv(out / "board.csv")
    assert list(table["model"]) == ["raw", "fourier", "hog"]
    # a folder on other queries: refused in one line naming it
    assert main(["board", str(folders["single"]), str(folders["other"])]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert str(folders["other"]) in line and "not comparable" in line
    assert main(["board", str(folders["single"]), "--baseline", "nope"]) == 2
    assert "none of the rows" in capsys.readouterr().err


@pytest.mark.slow
def test_an_unsealed_folder_is_refused_without_a_flag_board_does_not_have(folders, tmp_path):
    import json
    import shutil

    from vprbench.board import BoardError

    stripped = tmp_path / "stripped"
    shutil.copytree(folders["single"], stripped)
    manifest = json.loads((stripped / "manifest.json").read_text())
    manifest.pop("sha256")
    (stripped / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BoardError, match="no seal") as info:
        build_board([stripped])
    assert "--allow-unsealed" not in str(info.value)
