"""`vprbench claims`: verdicts of the paper's claims on hand-made results folders.

Every claim's treatment is training, so its tests take the seed (the training run) as
the unit: the expected numbers are per-seed differences tested by hand with scipy's t test.
"""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from vprbench.claims import (
    NOT_REPRODUCED,
    NOT_RESOLVABLE,
    NOT_TESTED,
    ONE_TRAINING_RUN,
    REPRODUCED,
    ClaimsError,
    claims_markdown,
    evaluate_claims,
)
from vprbench.claims.scores import EXCLUDES, FOR, UNRESOLVED, compare, status
from vprbench.cli import main
from vprbench.results import write_table
from vprbench.stats import mcnemar_exact

N = 200  # queries per condition: a score resolves to 0.5 point
CONDITIONS = ("cloudy", "night")


def _hits(percent):
    return np.arange(N) < round(percent * N / 100)


def _rows(loss, recall, *, coarse=None, room=None, mode="hierarchical", seed=0, **cell):
    """Records of one cell: Recall@1 and room accuracy (%) per condition (dict) or for all."""
    rows = []
    for condition in CONDITIONS:
        hits = _hits(recall[condition] if isinstance(recall, dict) else recall)
        rooms = room[condition] if isinstance(room, dict) else room
        room_hits = None if rooms is None else _hits(rooms)
        for i, ok in enumerate(hits):
            row = {
                "cell": f"{loss}|{seed}", "model": "m", "describer_coarse": "cnn",
                "describer_fine": "cnn", "loss_coarse": coarse or loss, "loss_fine": loss,
                "perturbation": "none", "level": 0, "apply_to": "none", "train_size": "all",
                "environment": "env-a", "seed": seed, "mode": mode, "condition": condition,
                "query_id": f"{cell.get('environment', 'env-a')}/q{i}",
                "room_correct": None if mode == "global" or room_hits is None
                else bool(room_hits[i]),
                "correct": bool(ok), "first_correct_rank": 1 if ok else 7,
            }  # fmt: skip
            row.update(cell)
            rows.append(row)
    return rows


def _folder(path, rows, commit="c" * 40):
    """A results folder as a run seals it: the manifest vouches for queries.csv."""
    from vprbench.seals import file_sha256, seal

    path.mkdir(parents=True)
    write_table(path / "queries.csv", pd.DataFrame(rows))
    files = {"queries.csv": file_sha256(path / "queries.csv")}
    protocol = {"name": path.name, "describers": ["cnn"],
                "dataset": {"adapter": "synthetic", "params": {"height": 64, "width": 256}},
                "training": {"coarse": {"triplets": 5000, "freeze": 16}}}  # fmt: skip
    manifest = seal({"protocol": protocol, "files_sha256": files,
                     "git": {"commit": commit, "dirty": False}})  # fmt: skip
    (path / "manifest.json").write_text(json.dumps(manifest))
    return path


def _summary_folder(path, rows):
    """The shipped report folders' shape: a sealed summary.csv, no per-query records."""
    from vprbench.seals import file_sha256, seal

    frame = pd.DataFrame(rows)
    keys = [c for c in frame.columns if c not in ("query_id", "room_correct", "correct",
                                                  "first_correct_rank")]  # fmt: skip
    summary = (
        frame.groupby(keys, sort=False, dropna=False)
        .agg(
            room_accuracy=("room_correct", lambda s: s.astype(float).mean() * 100),
            recall_at_1=("correct", lambda s: s.mean() * 100),
        )
        .reset_index()
    )
    path.mkdir(parents=True)
    write_table(path / "summary.csv", summary)
    files = {"summary.csv": file_sha256(path / "summary.csv")}
    (path / "manifest.json").write_text(json.dumps(seal({"files_sha256": files})))
    return path


def _ttest(diffs):
    return st.ttest_1samp(diffs, 0.0)


# --- the decision rule ---------------------------------------------------------------------


def test_status_of_one_comparison():
    def cmp(mine, ref, effect=0.5):
        return compare("x", pd.Series(mine), pd.Series(ref), effect, constant=False)

    wide = cmp([85.0, 75.0, 81.0], [80.0, 80.0, 80.0])  # +1 with sd 5: both 0 and +0.5 inside
    assert status(wide, wide.test.p_value, 0.05, wide.test.ci) == UNRESOLVED
    tight = cmp([80.0, 80.0, 80.0, 80.0, 79.5], [80.0] * 5)  # -0.1, interval below +0.5
    assert tight.test.p_value > 0.05 and tight.test.ci[1] < 0.5
    assert status(tight, tight.test.p_value, 0.05, tight.test.ci) == EXCLUDES
    clear = cmp([82.0, 83.0, 82.5], [80.0, 80.0, 80.0])
    assert status(clear, clear.test.p_value, 0.05, clear.test.ci) == FOR
    # the reference untrained on clean images: one value, each of mine's seeds against it
    constant = compare("x", pd.Series([82.0, 84.0], index=[1, 2]), pd.Series([80.0]), None,
                       constant=True)  # fmt: skip
    assert constant.differences == (2.0, 4.0) and constant.seeds == (1, 2)


# --- the claims on folders -----------------------------------------------------------------

SEEDS = (0, 1, 2)
# Recall@1 per seed of the proposed loss and of CV_TL->BH: differences +12, -4, +4
PROPOSED = (92.0, 76.0, 84.0)
OTHER = (80.0, 80.0, 80.0)


def _losses(tmp_path, proposed=PROPOSED, seeds=SEEDS, name="exp1"):
    rows = _rows("none", 80.0, mode="global") + _rows("none", 70.0, room=70.0)
    rows += _rows("TL", 60.0, room=60.0)  # one training run
    for i, seed in enumerate(seeds):
        rows += _rows("LT", 80.0 + i, room=75.0, seed=seed)
        rows += _rows("CV_TL->LT", proposed[i], room=80.0 + i, seed=seed)
        rows += _rows("CV_TL->BH", OTHER[i], room=85.0 + i, seed=seed)
    return _folder(tmp_path / name, rows)


def test_seeds_pooled_noise_is_no_longer_reproduced(tmp_path):
    """Run-to-run noise that a query-level test pooled over seeds calls significant."""
    folder = _losses(tmp_path)
    # what the old claims did: McNemar on the pooled queries of the three seeds
    pooled_mine = np.concatenate([_hits(p) for p in PROPOSED for _ in CONDITIONS])
    pooled_other = np.concatenate([_hits(p) for p in OTHER for _ in CONDITIONS])
    assert mcnemar_exact(pooled_other, pooled_mine).p_value < 0.001
    fine = evaluate_claims([folder]).iloc[1]
    diffs = np.subtract(PROPOSED, OTHER)
    ref = _ttest(diffs)
    assert ref.pvalue > 0.4  # +4 with sd 8 over 3 runs: noise
    assert fine.verdict == NOT_RESOLVABLE
    assert "vs CV_TL->BH: +4.00 [" in fine.evidence
    assert f"(t(2) = {ref.statistic:.2f}" in fine.evidence
    # TL has seed 0 only: 92 - 60
    assert "vs TL: +32.00 (one training run; paper +1.53)" in fine.evidence


def test_loss_claims_by_hand(tmp_path):
    table = evaluate_claims([_losses(tmp_path, proposed=(90.0, 91.0, 90.5))])
    coarse, fine, beats = table.iloc[0], table.iloc[1], table.iloc[2]
    # coarse: best curriculum CV_TL->BH (85, 86, 87) vs LT (75 x 3): +10, +11, +12;
    # vs TL: one run, seed 0 alone: 85 - 60
    assert "CV_TL->BH vs LT: +11.00" in coarse.evidence
    assert "CV_TL->BH vs TL: +25.00 (one training run; paper +0.26)" in coarse.evidence
    assert coarse.verdict == ONE_TRAINING_RUN  # the one significant test cannot carry TL
    # fine: CV_TL->LT beats CV_TL->BH (+10, +11, +10.5) and LT (+10, +10, +8.5) over
    # seeds, but TL was trained once
    assert fine.verdict == ONE_TRAINING_RUN and "vs LT: +9.50 [" in fine.evidence
    # beats the single-step baseline (80): CV_TL->LT per condition +10, +11, +10.5
    assert "CV_TL->LT cloudy: +10.50" in beats.evidence
    # CV_TL->BH +0, +0, +0 exactly: sd 0 and mean 0 -> p = 1, and its interval [0, 0]
    # lies below the paper's +1.07 (cloudy): the run excludes the paper's effect
    assert "CV_TL->BH cloudy: +0.00 [+0.00, +0.00]" in beats.evidence
    assert beats.verdict == NOT_REPRODUCED
    for row in table.iloc[3:].itertuples():
        assert row.verdict == NOT_TESTED and row.folder == ""


def test_one_seed_is_not_resolvable(tmp_path):
    fine = evaluate_claims([_losses(tmp_path, seeds=(0,))]).iloc[1]
    assert fine.verdict == ONE_TRAINING_RUN
    assert "p =" not in fine.evidence  # no query-level p-value stands in for the runs


def test_a_summary_folder_gives_the_same_verdicts(tmp_path):
    rows_folder = _losses(tmp_path)
    rows = pd.read_csv(rows_folder / "queries.csv", keep_default_na=False, na_values=[""])
    rows["room_correct"] = rows["room_correct"].map({True: True, False: False})
    summary = _summary_folder(tmp_path / "shipped", rows.to_dict("records"))
    a, b = evaluate_claims([rows_folder]), evaluate_claims([summary])
    pd.testing.assert_frame_equal(a.drop(columns="folder"), b.drop(columns="folder"))


def _perturbed(loss, recall_by_level, seed=0):
    rows = []
    for level, recall in recall_by_level.items():
        rows += _rows(loss, recall, seed=seed, perturbation="gaussian_noise", level=level,
                      apply_to="both", room=recall)  # fmt: skip
    return rows


def test_degrades_less_over_seeds(tmp_path):
    rows = []
    # untrained: 90 clean, then 50 and 30: drop 50; fine-tuned: 90, 80, 70 (+ seed offsets)
    for seed, offset in zip(SEEDS, (0.0, 2.0, 4.0), strict=True):
        rows += _perturbed("none", {0: 90.0, 10: 50.0, 30: 30.0}, seed=seed)
        rows += _perturbed("CV_TL->LT", {0: 90.0, 10: 80.0 - offset, 30: 70.0}, seed=seed)
    row = evaluate_claims([_folder(tmp_path / "exp2", rows)]).iloc[3]
    # drops: untrained 50 each seed; fine-tuned 15, 16, 17 -> differences 35, 34, 33
    assert row.verdict == REPRODUCED
    assert "gaussian_noise 16.00 vs 50.00" in row.evidence
    assert "gaussian_noise: +34.00 [" in row.evidence
    assert f"t(2) = {_ttest([35.0, 34.0, 33.0]).statistic:.2f}" in row.evidence


def test_environments(tmp_path):
    rows = []
    for env, gains in (("env-a", (10.0, 11.0, 12.0)), ("env-b", (5.0, -5.0, 1.0))):
        rows += _rows("none", 70.0, mode="global", environment=env)
        for seed, gain in zip(SEEDS, gains, strict=True):
            rows += _rows("CV_TL->LT", 70.0 + gain, coarse="CV_TL->BH", environment=env,
                          seed=seed)  # fmt: skip
    env = evaluate_claims([_folder(tmp_path / "exp3", rows)]).iloc[4]
    # env-b's gains (5, -5, 1) cannot tell; the paper gives no number: not resolvable
    assert env.verdict == NOT_RESOLVABLE
    assert "env-a: +11.00 [" in env.evidence and "env-b: +0.33 [" in env.evidence


@pytest.mark.parametrize(
    ("at_200", "verdict"),
    [((80.5, 80.0, 80.0), REPRODUCED), ((77.0, 77.5, 76.5), NOT_REPRODUCED),
     ((82.0, 78.0, 80.5), NOT_RESOLVABLE)],
)  # fmt: skip
def test_training_size_is_an_equivalence(tmp_path, at_200, verdict):
    """Near-invariance from 200 images on: TOST within ±1 point of the largest size."""
    rows = []
    for seed, r200 in zip(SEEDS, at_200, strict=True):
        rows += _rows("CV_TL->LT", 40.0, room=60.0, train_size="25", seed=seed)
        rows += _rows("CV_TL->LT", r200, room=80.0, train_size="200", seed=seed)
        rows += _rows("CV_TL->LT", 80.0, room=80.0, train_size="all", seed=seed)
    size = evaluate_claims([_folder(tmp_path / "size", rows)]).iloc[5]
    assert size.verdict == verdict
    diffs = np.subtract(at_200, 80.0)
    assert f"Recall@1 200 vs all: {diffs.mean():+.2f}" in size.evidence
    assert "TOST ±1" in size.evidence
    # 25 images score far lower, but the claim is about sizes from 200 on
    assert "25 40.00" in size.evidence


def test_markdown_names_the_test_the_settings_and_the_code(tmp_path, monkeypatch):
    from vprbench.report import provenance

    # the installed code's commit, whether or not the tests run in a git checkout
    monkeypatch.setattr(provenance, "git_commit", lambda: {"commit": "d" * 40, "dirty": False})
    folder = _losses(tmp_path)
    text = claims_markdown(evaluate_claims([folder]))
    assert "paired t test over seeds" in text and "df = seeds - 1" in text
    assert "TOST" in text and "not the paper's setup" in text
    assert "images 64x256" in text and "5,000 triplets per network (paper: 50,000)" in text
    assert "backbone cnn (paper: EigenPlaces VGG16)" in text
    assert f"Made by another commit ({'c' * 10}) than the installed code ({'d' * 10})" in text


def test_bad_folders_are_one_line_errors(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["claims", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a results folder" in err
    untrained = _folder(tmp_path / "untrained", _rows("none", 50.0))
    with pytest.raises(ClaimsError, match="holds none of the experiments"):
        evaluate_claims([untrained])
    first = _losses(tmp_path / "a")
    second = _losses(tmp_path / "b")
    with pytest.raises(ClaimsError, match="a second folder with the losses experiment"):
        evaluate_claims([first, second])
    assert main(["claims", str(first), "--alpha", "2"]) == 2
    unsealed = tmp_path / "unsealed"
    unsealed.mkdir()
    write_table(unsealed / "summary.csv", pd.DataFrame({"a": [1]}))
    (unsealed / "manifest.json").write_text("{}")
    with pytest.raises(ClaimsError, match="no checksum"):
        evaluate_claims([unsealed])


def test_cli_prints_and_writes_the_table(tmp_path, capsys):
    folder = _losses(tmp_path)
    out = tmp_path / "claims.md"
    assert main(["claims", str(folder), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("| claim | verdict | evidence | folder |")
    assert out.read_text() in printed and "Holm" in out.read_text()


def test_settings_note_names_each_stage_where_they_differ():
    from vprbench.claims.paper import settings_note

    stages = {"coarse": {"triplets": 10000, "lr": 0.001, "freeze": 16},
              "fine": {"triplets": 5000, "lr": 0.0003, "freeze": 16}}  # fmt: skip
    note = settings_note({"protocol": {"training": stages}, "profile": None})
    assert "coarse 10,000 / fine 5,000 triplets per network (paper: 50,000)" in note
    assert "learning rate coarse 0.001 / fine 0.0003 (paper: 0.001)" in note
    assert "the first 16 backbone units frozen (paper: all trained)" in note
    paper = {s: {"triplets": 50000, "lr": 0.001, "freeze": 0} for s in ("coarse", "fine")}
    assert settings_note({"protocol": {"training": paper}, "profile": "paper"}) == (
        "profile paper: the paper's settings."
    )
