"""`vprbench claims`: verdicts of the paper's claims on hand-made results folders."""

import json

import numpy as np
import pandas as pd
import pytest

from vprbench.claims import (
    NOT_REPRODUCED,
    NOT_SIGNIFICANT,
    NOT_TESTED,
    REPRODUCED,
    ClaimsError,
    evaluate_claims,
)
from vprbench.cli import main
from vprbench.results import write_table
from vprbench.stats import bootstrap_mean_p, holm, mcnemar_exact

N = 40  # queries per condition
CONDITIONS = ("cloudy", "night")
RIGHT, WRONG, HALF = np.ones(N, bool), np.zeros(N, bool), np.arange(N) < N // 2
QUARTER = np.arange(N) < N // 4


def _rows(loss, correct, *, coarse=None, room=None, mode="hierarchical", seed=0, **cell):
    """Records of one cell; ``correct`` / ``room`` per condition (a dict) or for all."""
    rows = []
    for condition in CONDITIONS:
        hits = correct[condition] if isinstance(correct, dict) else correct
        rooms = room[condition] if isinstance(room, dict) else room
        for i, ok in enumerate(hits):
            row = {
                "cell": loss, "model": "m", "describer_coarse": "cnn", "describer_fine": "cnn",
                "loss_coarse": coarse or loss, "loss_fine": loss, "perturbation": "none",
                "level": 0, "apply_to": "none", "train_size": "all", "environment": "env-a",
                "seed": seed, "mode": mode, "condition": condition,
                "query_id": f"{cell.get('environment', 'env-a')}/q{i}",
                "room_correct": None if mode == "global" or rooms is None else bool(rooms[i]),
                "correct": bool(ok), "first_correct_rank": 1 if ok else 7,
            }  # fmt: skip
            row.update(cell)
            rows.append(row)
    return rows


def _folder(path, rows):
    """A results folder as a run seals it: the manifest vouches for queries.csv."""
    from vprbench.seals import file_sha256, seal

    path.mkdir(parents=True)
    write_table(path / "queries.csv", pd.DataFrame(rows))
    files = {"queries.csv": file_sha256(path / "queries.csv")}
    manifest = seal({"protocol": path.name, "files_sha256": files})
    (path / "manifest.json").write_text(json.dumps(manifest))
    return path


def _losses(tmp_path, cv_room=RIGHT, cv_fine=RIGHT):
    rows = (
        _rows("none", HALF, mode="global")
        + _rows("none", HALF, room=HALF)
        + _rows("LT", HALF, room=HALF)
        + _rows("TL", WRONG, room=WRONG)
    )
    for seed in (0, 1):
        rows += _rows("CV_TL->LT", cv_fine, room=QUARTER, seed=seed)
        rows += _rows("CV_TL->BH", HALF, room=cv_room, seed=seed)
    return _folder(tmp_path / "exp1", rows)


def test_loss_claims_by_hand(tmp_path):
    table = evaluate_claims([_losses(tmp_path)])
    coarse, fine, beats = table.iloc[0], table.iloc[1], table.iloc[2]
    # coarse: best curriculum CV_TL->BH (100) vs best single LT (50): seeds 0 and 1 each
    # pair with LT's one seed, 20 discordant per condition, all for the curriculum
    p = mcnemar_exact(np.tile(HALF, 4), np.tile(RIGHT, 4)).p_value
    assert coarse.verdict == REPRODUCED
    assert "CV_TL->BH vs LT: +50.00" in coarse.evidence and f"p = {p:.2g}" in coarse.evidence
    # fine: CV_TL->LT (100) vs CV_TL->BH (50), LT (50), TL (0): three tests, Holm
    assert fine.verdict == REPRODUCED and "rank 1 of 4" in fine.evidence
    assert "vs TL: +100.00" in fine.evidence and "vs LT: +50.00" in fine.evidence
    # beats the single-step baseline (50): CV_TL->LT +50 on both conditions, CV_TL->BH +0
    assert beats.verdict == NOT_SIGNIFICANT
    assert "CV_TL->LT night: +50.00" in beats.evidence
    assert "CV_TL->BH cloudy: +0.00 (p = 1)" in beats.evidence
    for row in table.iloc[3:].itertuples():
        assert row.verdict == NOT_TESTED and row.folder == ""


def test_a_significant_difference_against_the_claim_is_not_reproduced(tmp_path):
    table = evaluate_claims([_losses(tmp_path, cv_room=WRONG, cv_fine=WRONG)])
    assert table.iloc[0].verdict == NOT_REPRODUCED  # best curriculum 25 vs LT 50
    assert table.iloc[1].verdict == NOT_REPRODUCED
    assert table.iloc[2].verdict == NOT_REPRODUCED  # CV_TL->LT 0 vs the baseline's 50


def _perturbed(loss, hits_by_level, seed=0):
    rows = []
    for level, hits in hits_by_level.items():
        rows += _rows(loss, hits, seed=seed, perturbation="gaussian_noise", level=level,
                      apply_to="both", room=hits)  # fmt: skip
    return rows


def test_degrades_less_uses_per_query_drops(tmp_path):
    # untrained: clean all right, then half and none right; fine-tuned: never drops
    rows = _perturbed("none", {0: RIGHT, 10: HALF, 30: WRONG})
    rows += _perturbed("CV_TL->LT", {0: RIGHT, 10: RIGHT, 30: RIGHT})
    table = evaluate_claims([_folder(tmp_path / "exp2", rows)])
    row = table.iloc[3]
    # per query: untrained drop 1 - mean(HALF_i, 0), fine-tuned drop 0
    diff = np.tile(1 - (HALF + 0.0) / 2, len(CONDITIONS))
    assert row.verdict == REPRODUCED
    assert f"gaussian_noise: +{diff.mean() * 100:.2f} (p = {bootstrap_mean_p(diff):.2g})" in (
        row.evidence
    )
    assert "gaussian_noise 0.00 vs 75.00" in row.evidence


def test_environments_and_train_size(tmp_path):
    env_rows = []
    for env, tuned in (("env-a", RIGHT), ("env-b", HALF)):
        env_rows += _rows("none", HALF, mode="global", environment=env)
        env_rows += _rows("CV_TL->LT", tuned, coarse="CV_TL->BH", environment=env)
    size_rows = []
    for size, hits in (("25", HALF), ("100", HALF), ("all", RIGHT)):
        size_rows += _rows("CV_TL->LT", hits, train_size=size)
    table = evaluate_claims(
        [_folder(tmp_path / "exp3", env_rows), _folder(tmp_path / "size", size_rows)]
    )
    env, size = table.iloc[4], table.iloc[5]
    # env-a: +50 (40 discordant); env-b: +0 (none): Holm over two
    p_a = mcnemar_exact(np.tile(HALF, 2), np.tile(RIGHT, 2)).p_value
    assert env.verdict == NOT_SIGNIFICANT
    assert f"env-a: +50.00 (p = {holm([p_a, 1.0])[0]:.2g})" in env.evidence
    assert size.verdict == REPRODUCED
    assert "25 50.00, 100 50.00, all 100.00" in size.evidence and "all vs 25: +50.00" in (
        size.evidence
    )


def test_bad_folders_are_one_line_errors(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["claims", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a results folder" in err
    untrained = _folder(tmp_path / "untrained", _rows("none", HALF))
    with pytest.raises(ClaimsError, match="holds none of the experiments"):
        evaluate_claims([untrained])
    first = _losses(tmp_path / "a")
    second = _losses(tmp_path / "b")
    with pytest.raises(ClaimsError, match="a second folder with the losses experiment"):
        evaluate_claims([first, second])
    assert main(["claims", str(first), "--alpha", "2"]) == 2


def test_cli_prints_and_writes_the_table(tmp_path, capsys):
    folder = _losses(tmp_path)
    out = tmp_path / "claims.md"
    assert main(["claims", str(folder), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("| claim | verdict | evidence | folder |")
    assert out.read_text() in printed and "Holm" in out.read_text()
