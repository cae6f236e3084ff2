"""The paper's claims, each tested on the per-query records of the run that measures it.

``vprbench claims FOLDER...`` reads results folders (verified as the gate reads them) and
finds in each the experiment it holds by its records, whatever the run was named:

- a perturbation sweep: Experiment 2 (robustness);
- several environments: Experiment 3;
- several training-set sizes: the training-size study;
- several losses on one environment, clean: Experiment 1 (Tables 4 and 5).

Each claim gets one verdict from its tests:

- **reproduced**: every test goes the paper's way and is significant;
- **not reproduced**: at least one significant difference goes against the claim;
- **not significant**: neither (the records cannot tell, at this size);
- **not tested**: no folder holds the experiment.

Tests are paired on the same queries and seeds pooled, as the tables' marks
(:func:`vprbench.report.significance.paired_outcomes`): exact McNemar for binary outcomes
(Recall@1, room hits); for "degrades less", whose per-query drops are not binary, a
bootstrap over queries (:func:`vprbench.stats.bootstrap_mean_p`). Holm's correction runs
over the tests of one claim; a difference is significant when its adjusted p < alpha.
Scores are means over seeds of the mean over conditions (the tables' "Average").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.report.loss_tables import is_curriculum
from vprbench.report.significance import paired_outcomes
from vprbench.report.writers import markdown_table
from vprbench.stats import bootstrap_mean_p, holm, mcnemar_exact

__all__ = ["CLAIMS", "ClaimsError", "claims_markdown", "evaluate_claims", "find_experiments"]

REPRODUCED, NOT_REPRODUCED, NOT_SIGNIFICANT, NOT_TESTED = (
    "reproduced",
    "not reproduced",
    "not significant",
    "not tested",
)
UNTRAINED = "none"
#: The paper's proposed fine-stage loss (Table 5's best).
PROPOSED_FINE = "CV_TL->LT"
#: claim text, the experiment whose records test it
CLAIMS = (
    ("the curricula are best on the coarse stage (Table 4)", "losses"),
    (f"{PROPOSED_FINE} is best on the fine stage (Table 5)", "losses"),
    ("fine-tuned hierarchical beats the single-step baseline under every condition", "losses"),
    ("fine-tuned models degrade less under noise, occlusion and blur", "robustness"),
    ("Experiment 3: fine-tuning gains in every environment", "environments"),
    ("more training images help", "train_size"),
)


class ClaimsError(VPRBenchError):
    """The folders cannot be read or hold no experiment (exit code 2)."""

    exit_code = 2


@dataclass(frozen=True)
class Comparison:
    """One paired test: ``diff`` in points, positive in the direction the paper claims."""

    what: str
    diff: float
    p: float


def find_experiments(folders: Sequence[Path]) -> dict[str, tuple[Path, pd.DataFrame]]:
    """experiment kind -> (folder, per-query records), one folder per kind."""
    from vprbench.gate import GateMismatch, load_run

    found: dict[str, tuple[Path, pd.DataFrame]] = {}
    for folder in folders:
        try:
            records = load_run(Path(folder), flag="").queries
        except GateMismatch as exc:
            raise ClaimsError(str(exc)) from None
        describers = list(dict.fromkeys(records["describer_fine"].astype(str)))
        if len(describers) > 1:
            raise ClaimsError(
                f"{folder}: several describers ({', '.join(describers)}); the paper's claims "
                "are about one model"
            )
        kind = _kind(records)
        if kind is None:
            raise ClaimsError(
                f"{folder}: holds none of the experiments the claims test (several losses, "
                "a perturbation sweep, several environments or several training-set sizes)"
            )
        if kind in found:
            raise ClaimsError(f"{folder}: a second folder with the {kind} experiment (first: "
                              f"{found[kind][0]}); give one")  # fmt: skip
        found[kind] = (Path(folder), records)
    return found


def _kind(records: pd.DataFrame) -> str | None:
    if (records["perturbation"].astype(str) != "none").any():
        return "robustness"
    if records["environment"].nunique() > 1:
        return "environments"
    if records["train_size"].astype(str).nunique() > 1:
        return "train_size"
    if (records["loss_fine"].astype(str) != UNTRAINED).any():
        return "losses"
    return None


def evaluate_claims(folders: Sequence[Path], alpha: float = 0.05) -> pd.DataFrame:
    """One row per claim of the paper: claim, verdict, evidence, folder."""
    found = find_experiments(folders)
    tests = {
        "losses": (_curricula_coarse, _proposed_fine, _beats_baseline),
        "robustness": (_degrades_less,),
        "environments": (_every_environment,),
        "train_size": (_more_images,),
    }
    done: dict[str, list[tuple[str, str]]] = {}
    for kind, functions in tests.items():
        if kind in found:
            done[kind] = [_verdict(*f(found[kind][1]), alpha) for f in functions]
    rows, used = [], dict.fromkeys(done, 0)
    for claim, kind in CLAIMS:
        if kind in done:
            verdict, evidence = done[kind][used[kind]]
            used[kind] += 1
            rows.append((claim, verdict, evidence, str(found[kind][0])))
        else:
            rows.append((claim, NOT_TESTED, f"no folder holds the {kind} experiment", ""))
    return pd.DataFrame(rows, columns=["claim", "verdict", "evidence", "folder"])


def claims_markdown(table: pd.DataFrame, alpha: float = 0.05) -> str:
    body = markdown_table(list(table.columns), table.astype(str).values.tolist())
    return (
        f"{body}\n\nVerdicts: paired tests on the same queries, seeds pooled, Holm over each "
        f"claim's tests, adjusted p < {alpha:g}; differences in points of the average over "
        "conditions unless a condition is named.\n"
    )


def _verdict(comparisons: list[Comparison], summary: str, alpha: float) -> tuple[str, str]:
    if not comparisons:
        return NOT_TESTED, summary
    adjusted = holm([c.p for c in comparisons])
    against = [c for c, p in zip(comparisons, adjusted, strict=True) if p < alpha and c.diff < 0]
    agree = [c for c, p in zip(comparisons, adjusted, strict=True) if p < alpha and c.diff > 0]
    verdict = (
        NOT_REPRODUCED if against else REPRODUCED if len(agree) == len(comparisons)
        else NOT_SIGNIFICANT
    )  # fmt: skip
    shown = "; ".join(
        f"{c.what}: {c.diff:+.2f} (p = {_p(p)})" for c, p in zip(comparisons, adjusted, strict=True)
    )
    return verdict, f"{summary}. {shown}" if summary else shown


def _p(p: float) -> str:
    return f"{p:.2g}"


# --- scores and paired tests ---------------------------------------------------------------


def _score(rows: pd.DataFrame, outcome: str) -> float:
    """Mean over seeds of the mean over conditions of the hit rate, in percent."""
    per_seed = rows.groupby(["seed", "condition"])[outcome].mean().groupby(level=0).mean()
    return float(per_seed.mean() * 100)


def _mcnemar(rows: pd.DataFrame, reference: pd.DataFrame, outcome: str, what: str) -> Comparison:
    """rows vs reference; diff = score(rows) - score(reference) (tables' averages)."""
    base, cur = paired_outcomes(rows, reference, outcome)
    if not len(base):
        raise ClaimsError(f"{what}: no query is scored by both (seeds do not match)")
    diff = _score(rows, outcome) - _score(reference, outcome)
    return Comparison(what, diff, mcnemar_exact(base, cur).p_value)


def _hits(records: pd.DataFrame, outcome: str) -> pd.DataFrame:
    rows = records[records[outcome].notna()]
    return rows.assign(**{outcome: rows[outcome].astype(bool)})


def _clean(records: pd.DataFrame) -> pd.DataFrame:
    return records[
        (records["perturbation"].astype(str) == "none")
        & (records["train_size"].astype(str) == "all")
    ]


def _baseline(records: pd.DataFrame) -> pd.DataFrame:
    """The paper's baseline (Sec. 4.2): untrained, single-step."""
    return records[(records["loss_fine"] == UNTRAINED) & (records["mode"] == "global")]


def _fine_tuned(records: pd.DataFrame) -> pd.DataFrame:
    return records[records["loss_fine"] != UNTRAINED]


# --- the claims --------------------------------------------------------------------------


def _curricula_coarse(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(_clean(records), "room_correct")
    rows = rows[rows["loss_coarse"] != UNTRAINED]
    scores = {loss: _score(g, "room_correct") for loss, g in rows.groupby("loss_coarse")}
    singles = {k: v for k, v in scores.items() if not is_curriculum(k)}
    curricula = {k: v for k, v in scores.items() if is_curriculum(k)}
    if not singles or not curricula:
        return [], "needs a curriculum and a single loss, with room outcomes"
    best_single, best_cv = max(singles, key=singles.get), max(curricula, key=curricula.get)
    summary = (
        f"room accuracy, best curriculum {best_cv} {curricula[best_cv]:.2f}, best single loss "
        f"{best_single} {singles[best_single]:.2f}"
    )
    pick = rows["loss_coarse"]
    test = _mcnemar(
        rows[pick == best_cv], rows[pick == best_single], "room_correct",
        f"{best_cv} vs {best_single}",
    )  # fmt: skip
    return [test], summary


def _proposed_fine(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(_fine_tuned(_clean(records)), "correct")
    rows = rows[rows["mode"] == "hierarchical"]
    losses = list(dict.fromkeys(rows["loss_fine"]))
    if PROPOSED_FINE not in losses or len(losses) < 2:
        return [], f"needs {PROPOSED_FINE} and another fine-tuned loss"
    mine = rows[rows["loss_fine"] == PROPOSED_FINE]
    scores = {loss: _score(g, "correct") for loss, g in rows.groupby("loss_fine")}
    others = sorted((k for k in scores if k != PROPOSED_FINE), key=scores.get, reverse=True)
    tests = [
        _mcnemar(mine, rows[rows["loss_fine"] == other], "correct", f"vs {other}")
        for other in others
    ]
    rank = 1 + sum(v > scores[PROPOSED_FINE] for v in scores.values())
    summary = (
        f"Recall@1 {PROPOSED_FINE} {scores[PROPOSED_FINE]:.2f} (rank {rank} of {len(scores)}), "
        f"best other {others[0]} {scores[others[0]]:.2f}"
    )
    return tests, summary


def _beats_baseline(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(_clean(records), "correct")
    base = _baseline(rows)
    tuned = _fine_tuned(rows)
    tuned = tuned[tuned["mode"] == "hierarchical"]
    curricula = [loss for loss in dict.fromkeys(tuned["loss_fine"]) if is_curriculum(loss)]
    if base.empty or not curricula:
        return [], "needs the single-step untrained baseline and a fine-tuned curriculum"
    tests = []
    for loss in curricula:
        mine = tuned[tuned["loss_fine"] == loss]
        for condition in dict.fromkeys(mine["condition"]):
            pick = mine[mine["condition"] == condition]
            ref = base[base["condition"] == condition]
            tests.append(_mcnemar(pick, ref, "correct", f"{loss} {condition}"))
    summary = f"Recall@1, curricula vs the baseline {_score(base, 'correct'):.2f}"
    return tests, summary


def _degrades_less(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(records[records["perturbation"].astype(str) != "none"], "correct")
    tuned = _fine_tuned(rows)
    untrained = rows[rows["loss_fine"] == UNTRAINED]
    if tuned.empty or untrained.empty:
        return [], "needs a fine-tuned and an untrained model under the same perturbations"
    if set(untrained["mode"]) & set(tuned["mode"]):  # compare like with like
        untrained = untrained[untrained["mode"].isin(set(tuned["mode"]))]
    models = list(dict.fromkeys(zip(tuned["loss_coarse"], tuned["loss_fine"], strict=True)))
    tests, parts = [], []
    for coarse, fine in models:
        model = tuned[(tuned["loss_coarse"] == coarse) & (tuned["loss_fine"] == fine)]
        name = "" if len(models) == 1 else f"{coarse}/{fine} "
        for family in dict.fromkeys(rows["perturbation"].astype(str)):
            drop_tuned = _drops(model[model["perturbation"].astype(str) == family])
            drop_base = _drops(untrained[untrained["perturbation"].astype(str) == family])
            paired = pd.concat([drop_base.rename("base"), drop_tuned.rename("tuned")], axis=1)
            paired = paired.dropna()
            if paired.empty:
                continue
            diff = (paired["base"] - paired["tuned"]).to_numpy()  # > 0: fine-tuned drops less
            what = f"{name}{family}"
            tests.append(Comparison(what, float(diff.mean() * 100), bootstrap_mean_p(diff)))
            parts.append(
                f"{what} {paired['tuned'].mean() * 100:.2f} vs {paired['base'].mean() * 100:.2f}"
            )
    summary = (
        "mean drop in Recall@1 from the clean level to the perturbed levels, fine-tuned vs "
        "untrained: " + ", ".join(parts)
    )
    return tests, summary


def _drops(rows: pd.DataFrame) -> pd.Series:
    """Per query (seed, condition, query_id): clean hit minus the mean over perturbed levels.

    The clean level is the family's lowest (noise sigma 0, occlusion 0, blur kernel 1).
    """
    levels = pd.to_numeric(rows["level"])
    hits = rows.assign(level=levels, correct=rows["correct"].astype(float))
    table = hits.pivot_table(
        index=["seed", "condition", "query_id"], columns="level", values="correct", aggfunc="mean"
    )
    clean = table.columns.min()
    perturbed = [c for c in table.columns if c != clean]
    if not perturbed:
        return pd.Series(dtype=float)
    return table[clean] - table[perturbed].mean(axis=1)


def _every_environment(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(_clean(records), "correct")
    base, tuned = _baseline(rows), _fine_tuned(rows)
    if base.empty or tuned.empty:
        return [], "needs the single-step untrained baseline and a fine-tuned model"
    tests = [
        _mcnemar(tuned[tuned["environment"] == env], base[base["environment"] == env],
                 "correct", str(env))
        for env in dict.fromkeys(tuned["environment"])
        if (base["environment"] == env).any()
    ]  # fmt: skip
    return tests, "Recall@1 gain of the fine-tuned model over the single-step baseline"


def _more_images(records: pd.DataFrame) -> tuple[list[Comparison], str]:
    rows = _hits(_fine_tuned(records[records["perturbation"].astype(str) == "none"]), "correct")
    sizes = sorted(set(rows["train_size"].astype(str)), key=_size_key)
    if len(sizes) < 2:
        return [], "needs fine-tuned models at two or more training-set sizes"
    by_size = {s: rows[rows["train_size"].astype(str) == s] for s in sizes}
    summary = "Recall@1 by training images: " + ", ".join(
        f"{s} {_score(by_size[s], 'correct'):.2f}" for s in sizes
    )
    test = _mcnemar(by_size[sizes[-1]], by_size[sizes[0]], "correct",
                    f"{sizes[-1]} vs {sizes[0]}")  # fmt: skip
    return [test], summary


def _size_key(size: str) -> float:
    return np.inf if size == "all" else float(size)
