"""Spread over seeds and McNemar/Holm marks of the experiment tables, on hand-made records."""

import numpy as np
import pandas as pd

from vprbench.report.experiments import (
    BASELINE_LABEL,
    HIERARCHICAL_LABEL,
    table_markdown,
    write_loss_tables,
)
from vprbench.report.significance import notes_caption, table_notes
from vprbench.stats import holm, mcnemar_exact

N = 20  # queries per condition


def _records(label, seed, correct_cloudy, correct_night, **extra):
    rows = []
    for condition, correct in (("cloudy", correct_cloudy), ("night", correct_night)):
        for i, ok in enumerate(correct):
            rows.append(
                {"_row": label, "seed": seed, "condition": condition, "query_id": f"q{i}",
                 "correct": bool(ok), **extra}
            )  # fmt: skip
    return rows


def _table(values):
    table = pd.DataFrame(values, index=["Cloudy", "Night"]).T
    table["Average"] = table.mean(axis=1)
    return table


def test_marks_and_spread_by_hand():
    right, wrong = np.ones(N, bool), np.zeros(N, bool)
    half = np.arange(N) < N // 2
    records = pd.DataFrame(
        _records("base", 0, half, half)
        # TL: identical to the baseline on cloudy, all right on night, two seeds alike
        + _records("TL", 0, half, right)
        + _records("TL", 1, half, right)
        # CV: all right on cloudy in seed 0, the baseline's in seed 1; all wrong on night
        + _records("CV", 0, right, wrong)
        + _records("CV", 1, half, wrong)
    )
    table = _table({"base": [50.0, 50.0], "TL": [50.0, 100.0], "CV": [75.0, 0.0]})
    notes = table_notes(
        table, records, "correct", ["cloudy", "night"], baseline="base", not_single=["CV"]
    )
    assert notes.best_single == "TL" and notes.seeds == [0, 1]
    # the tests, by hand: rows TL and CV x 3 columns vs base, CV x 3 vs TL
    pairs = {
        ("TL", "Night", "*"): (np.tile(half, 2), np.tile(right, 2)),
        ("TL", "Cloudy", "*"): (np.tile(half, 2), np.tile(half, 2)),
        ("CV", "Cloudy", "*"): (np.tile(half, 2), np.concatenate([right, half])),
        ("CV", "Night", "*"): (np.tile(half, 2), np.tile(wrong, 2)),
        ("CV", "Night", "†"): (np.tile(right, 2), np.tile(wrong, 2)),
    }
    assert notes.n_tests == 9
    p = {k: mcnemar_exact(b, c).p_value for k, (b, c) in pairs.items()}
    assert p[("TL", "Cloudy", "*")] == 1.0 and p[("CV", "Night", "†")] < 1e-10
    assert holm(list(p.values())).max() <= 1.0
    text = notes.text
    assert text.loc["TL", "Night"] == " ± 0.00 *"  # 20 discordant pairs per seed
    assert text.loc["TL", "Cloudy"] == " ± 0.00"  # no difference: no mark
    assert text.loc["CV", "Cloudy"].startswith(" ± 35.36")  # rates 100 and 50
    assert text.loc["CV", "Night"] == " ± 0.00 *†"
    assert text.loc["base", "Cloudy"] == ""  # one seed: no spread, never tested against itself
    caption = notes_caption(notes)
    assert "Holm over 9 tests" in caption and "best single loss (TL)" in caption
    md = table_markdown(table, "", notes=text)
    assert "| TL | 50.00 ± 0.00 | **100.00** ± 0.00 * |" in md


def test_write_loss_tables_marks_the_paper_baseline(tmp_path):
    def summary_row(loss, mode, condition, room, r1):
        return {"protocol": "p", "cell": f"{loss}-{mode}", "model": loss,
                "describer_coarse": "cnn", "describer_fine": "cnn", "loss_coarse": loss,
                "loss_fine": loss, "perturbation": "none", "level": 0, "apply_to": "none",
                "train_size": "all", "environment": "e", "seed": 0, "mode": mode,
                "condition": condition, "n_queries": N, "room_accuracy": room,
                "recall_at_1": r1}  # fmt: skip

    nan = float("nan")
    summary = pd.DataFrame(
        [summary_row("none", "global", c, nan, 100.0) for c in ("cloudy", "night")]
        + [summary_row("none", "hierarchical", c, 50.0, 50.0) for c in ("cloudy", "night")]
        + [summary_row("TL", "hierarchical", c, 100.0, 50.0) for c in ("cloudy", "night")]
    )
    half = np.arange(N) < N // 2
    rec = []
    for loss, mode, room, correct in (
        ("none", "global", None, np.ones(N, bool)),
        ("none", "hierarchical", half, half),
        ("TL", "hierarchical", np.ones(N, bool), half),
    ):
        for condition in ("cloudy", "night"):
            for i in range(N):
                rec.append({"loss_coarse": loss, "loss_fine": loss, "mode": mode,
                            "perturbation": "none", "train_size": "all", "seed": 0,
                            "condition": condition, "query_id": f"q{i}",
                            "room_correct": None if room is None else bool(room[i]),
                            "correct": bool(correct[i])})  # fmt: skip
    written = write_loss_tables(summary, ["cloudy", "night"], tmp_path, records=pd.DataFrame(rec))
    assert {p.name for p in written} >= {"table4_coarse.md", "table5_fine.md"}
    fine = (tmp_path / "table5_fine.md").read_text()
    coarse = (tmp_path / "table4_coarse.md").read_text()
    # TL's R@1 (50) is below the single-step baseline's (100) on 10 of 20 queries: marked
    assert f"| {BASELINE_LABEL} | **100.00** | **100.00** | **100.00** |" in fine
    assert "| TL | 50.00 * | 50.00 * | 50.00 * |" in fine
    # Table 4: TL's rooms against the untrained hierarchical model's
    assert "| TL | **100.00** * | **100.00** * | **100.00** * |" in coarse
    assert f"differs from {HIERARCHICAL_LABEL}" in coarse
    tex = (tmp_path / "table5_fine.tex").read_text()
    assert r"50.00 $^*$" in tex
