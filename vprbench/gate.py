"""Regression gating: compare a run with a blessed baseline, cell by cell, on the same queries.

For every cell (describer pair, loss, perturbation, level, train size, environment,
condition) and metric, the per-query outcomes of both runs are paired by query id:

- difference = current - baseline, in percentage points, with a paired bootstrap CI;
- McNemar's exact one-sided test for a drop (``vprbench.stats.mcnemar_exact``), Holm
  corrected over all (cell, metric) comparisons of the gate;
- a comparison FAILS only when the rule says so: by default ``require: all`` of the
  configured criteria (drop larger than ``max_drop`` points AND Holm-adjusted p below
  ``alpha``), which absorbs the handful of flipped queries another CPU can produce.
  Improvements are never failures, and "improved" only when the gain meets the same
  rule (McNemar's one-sided test for a gain, Holm corrected); any other change is "pass".

Runs whose protocol hash, dataset fingerprint or query sets differ are refused
(``GateMismatch``, exit 2) unless ``allow_mismatch`` is set, in which case only the
shared queries are compared. A folder whose manifest carries no seal (its ``sha256``,
and the ``files_sha256`` digest of its ``queries.csv``) cannot vouch for its records, so
it is refused too, unless ``allow_unsealed``: then the report and the JUnit file say
which folders were judged unsealed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.gate_rules import GateRules
from vprbench.gate_runs import (
    BASELINE_COLUMNS,
    CELL_COLUMNS,
    OUTCOMES,
    GateMismatch,
    Run,
    bless,
    load_run,
    with_mode,
)
from vprbench.report.writers import markdown_table
from vprbench.results import write_table, write_text
from vprbench.stats import holm, mcnemar_exact, paired_bootstrap_diff_ci

__all__ = [  # with the runs' names of vprbench.gate_runs, re-exported
    "BASELINE_COLUMNS",
    "CELL_COLUMNS",
    "OUTCOMES",
    "GateMismatch",
    "GateResult",
    "GateRules",
    "Run",
    "bless",
    "compare",
    "gate_exit_code",
    "junit_xml",
    "load_run",
    "markdown",
    "rules_from",
    "rules_text",
    "write_reports",
]


@dataclass
class GateResult:
    table: pd.DataFrame
    missing: list[str] = field(default_factory=list)
    mismatches: list[str] = field(default_factory=list)
    #: folders judged without a seal (``--allow-unsealed``)
    unsealed: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return bool((self.table["verdict"] == "FAIL").any())


def _cell_name(key: tuple[Any, ...]) -> str:
    parts = dict(zip(CELL_COLUMNS, key, strict=True))
    name = f"{parts['cell']} / {parts['environment']} / {parts['condition']}"
    extras = [
        f"{k}={parts[k]}"
        for k, default in (("loss_coarse", "none"), ("loss_fine", "none"), ("perturbation", "none"))
        if str(parts[k]) != default
    ]
    if str(parts["perturbation"]) != "none":
        extras.append(f"level={parts['level']}")
    if str(parts["train_size"]) != "all":
        extras.append(f"train_size={parts['train_size']}")
    return name + (f" ({', '.join(extras)})" if extras else "")


def _check_comparable(baseline: Run, current: Run) -> list[str]:
    problems = []
    for what, get in (
        ("protocol hash", lambda m: m.get("protocol_hash")),
        ("dataset fingerprint", lambda m: m.get("dataset", {}).get("fingerprint")),
    ):
        b, c = get(baseline.manifest), get(current.manifest)
        if b != c:
            problems.append(f"{what} differs (baseline {str(b)[:12]}, current {str(c)[:12]})")
    return problems


def _outcome_problem(outcomes: pd.Series) -> str | None:
    """Why a cell's outcome column cannot be judged (None: all True/False, or all empty)."""
    if outcomes.isna().all():
        return None  # not measured (room accuracy in global mode)
    if outcomes.isna().any():
        return f"{int(outcomes.isna().sum())} empty outcomes"
    valid = outcomes.map(lambda v: isinstance(v, bool | np.bool_))
    if not valid.all():
        return f"invalid outcome {outcomes[~valid].iloc[0]!r}"
    return None


def compare(
    baseline: Run,
    current: Run,
    rules: GateRules,
    allow_mismatch: bool = False,
    allow_missing: bool = False,
) -> GateResult:
    """Compare two runs cell by cell; raise GateMismatch when they are not comparable.

    The gate judges only complete evidence: a cell (or condition) present on one side
    only, a duplicated query or an empty or invalid outcome is refused (GateMismatch,
    exit 2) unless ``allow_missing``, which lists them in ``missing`` and judges the rest.
    """
    mismatches = _check_comparable(baseline, current)
    base_q, cur_q = with_mode(baseline.queries), with_mode(current.queries)
    base_cells = dict(tuple(base_q.groupby(CELL_COLUMNS, sort=True)))
    cur_cells = dict(tuple(cur_q.groupby(CELL_COLUMNS, sort=True)))
    missing = [f"only in baseline: {_cell_name(k)}" for k in base_cells if k not in cur_cells]
    missing += [f"only in current: {_cell_name(k)}" for k in cur_cells if k not in base_cells]
    rows = []
    for key in sorted(set(base_cells) & set(cur_cells)):
        b = base_cells[key].set_index("query_id")
        c = cur_cells[key].set_index("query_id")
        duplicated = [
            side for side, t in (("baseline", b), ("current", c)) if t.index.duplicated().any()
        ]
        if duplicated:
            missing.append(f"{_cell_name(key)}: duplicated queries in {', '.join(duplicated)}")
            continue
        if set(b.index) != set(c.index):
            mismatches.append(f"{_cell_name(key)}: query sets differ")
        shared = b.index.intersection(c.index).sort_values()
        for metric in rules.metrics:
            column = OUTCOMES[metric]
            base_out, cur_out = b.loc[shared, column], c.loc[shared, column]
            problems = [
                f"{side} has {why}"
                for side, out in (("baseline", b[column]), ("current", c[column]))
                if (why := _outcome_problem(out)) is not None
            ]
            if base_out.isna().all() != cur_out.isna().all():
                problems.append("measured on one side only")
            if problems:
                missing.append(f"{_cell_name(key)}: {metric}: {'; '.join(problems)}")
                continue
            if base_out.isna().any() or cur_out.isna().any() or len(shared) == 0:
                continue  # e.g. room accuracy in global mode
            base_arr = base_out.astype(bool).to_numpy()
            cur_arr = cur_out.astype(bool).to_numpy()
            test = mcnemar_exact(base_arr, cur_arr, alternative="worse")
            gain = mcnemar_exact(cur_arr, base_arr, alternative="worse")  # current better
            low, high = paired_bootstrap_diff_ci(base_arr, cur_arr, rules.n_boot, seed=rules.seed)
            rows.append(
                {
                    "cell": _cell_name(key),
                    "metric": metric,
                    "n_queries": len(shared),
                    "baseline": base_arr.mean() * 100,
                    "current": cur_arr.mean() * 100,
                    "difference": (cur_arr.mean() - base_arr.mean()) * 100,
                    "ci_low": low,
                    "ci_high": high,
                    "worse": test.b,
                    "better": test.c,
                    "p_value": test.p_value,
                    "p_value_better": gain.p_value,
                }
            )
    if mismatches and not allow_mismatch:
        raise GateMismatch(
            f"runs are not comparable: {mismatches[0]}"
            + (f" (and {len(mismatches) - 1} more)" if len(mismatches) > 1 else "")
            + "; use --allow-mismatch to compare the shared queries anyway"
        )
    if missing and not allow_missing:
        raise GateMismatch(
            f"the gate cannot judge incomplete evidence: {missing[0]}"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
            + "; use --allow-missing to list them and judge the rest"
        )
    table = pd.DataFrame(rows)
    if table.empty:
        raise GateMismatch("the runs share no cell to compare")
    table["p_holm"] = holm(table["p_value"].tolist())
    table["p_holm_better"] = holm(table["p_value_better"].tolist())
    table["verdict"] = [_verdict(row, rules) for row in table.itertuples()]
    unsealed = [
        f"{side} {run.path}" for side, run in (("baseline", baseline), ("current", current))
        if run.unsealed
    ]  # fmt: skip
    return GateResult(table, missing, mismatches, unsealed)


def _unsealed_note(result: GateResult) -> str:
    folders = "; ".join(result.unsealed)
    return f"judged without a seal (--allow-unsealed), records not verified: {folders}"


def _meets(change: float, p_holm: float, rules: GateRules) -> bool:
    """Whether a change of ``change`` points (in one direction) with Holm-adjusted p
    ``p_holm`` for that direction meets the rule (a drop: FAIL; a gain: improved)."""
    criteria = []
    if rules.max_drop is not None:
        criteria.append(change > rules.max_drop)
    if rules.alpha is not None:
        criteria.append(p_holm < rules.alpha)
    if not criteria:
        return False
    return all(criteria) if rules.require == "all" else any(criteria)


def _verdict(row: Any, rules: GateRules) -> str:
    """FAIL on a drop the rule calls significant; "improved" only on a gain that meets
    the same rule (the same test, in the other direction, and correction); else "pass"."""
    if row.difference < 0 and _meets(-row.difference, row.p_holm, rules):
        return "FAIL"
    if row.difference > 0 and _meets(row.difference, row.p_holm_better, rules):
        return "improved"
    return "pass"


def rules_text(rules: GateRules) -> str:
    parts = []
    if rules.max_drop is not None:
        parts.append(f"drop > {rules.max_drop:g} points")
    if rules.alpha is not None:
        parts.append(f"McNemar one-sided p (Holm) < {rules.alpha:g}")
    joiner = " and " if rules.require == "all" else " or "
    return joiner.join(parts) or "never (no criterion set)"


def markdown(result: GateResult, rules: GateRules) -> str:
    """The gate report: one row per (cell, metric), then missing cells and mismatches."""
    lines = [
        "# vprbench gate",
        "",
        f"A comparison fails when: {rules_text(rules)}. It is 'improved' only when a gain "
        "meets the same rule (the one-sided test for a gain, Holm corrected); else 'pass'.",
        "",
    ]
    if result.unsealed:
        lines += [f"**Warning:** {_unsealed_note(result)}.", ""]
    rows = [
        [
            row.cell, row.metric, f"{row.baseline:.2f}", f"{row.current:.2f}",
            f"{row.difference:+.2f}", f"[{row.ci_low:+.2f}, {row.ci_high:+.2f}]",
            f"{row.p_holm:.3g}", f"**{row.verdict}**" if row.verdict == "FAIL" else row.verdict,
        ]
        for row in result.table.itertuples()
    ]  # fmt: skip
    header = ["cell", "metric", "baseline", "current", "difference", "95% CI", "p (Holm)"]
    # cell names hold " | " (sweeps, losses): the writer escapes them
    lines.append(markdown_table([*header, "verdict"], rows, list("llrrrlrl")))
    failed = int((result.table["verdict"] == "FAIL").sum())
    lines += ["", f"{failed} of {len(result.table)} comparisons failed."]
    for title, items in (("Missing cells", result.missing), ("Mismatches", result.mismatches)):
        if items:
            lines += ["", f"## {title}", "", *[f"- {item}" for item in items]]
    return "\n".join(lines) + "\n"


def junit_xml(result: GateResult, rules: GateRules) -> str:
    """One JUnit test case per (cell, metric), for CI systems that display them."""
    failures = int((result.table["verdict"] == "FAIL").sum())
    suite = ET.Element(
        "testsuite", name="vprbench-gate", tests=str(len(result.table)), failures=str(failures)
    )
    if result.unsealed:
        properties = ET.SubElement(suite, "properties")
        for item in result.unsealed:
            ET.SubElement(properties, "property", name="allow-unsealed", value=item)
    for row in result.table.itertuples():
        case = ET.SubElement(suite, "testcase", classname=row.cell, name=row.metric)
        if row.verdict == "FAIL":
            failure = ET.SubElement(
                case, "failure", message=f"{row.metric} dropped {-row.difference:.2f} points"
            )
            failure.text = (
                f"baseline {row.baseline:.2f}, current {row.current:.2f}, 95% CI of the "
                f"difference [{row.ci_low:+.2f}, {row.ci_high:+.2f}], p (Holm) {row.p_holm:.3g}; "
                f"rule: {rules_text(rules)}"
            )
    if result.unsealed:
        ET.SubElement(suite, "system-out").text = _unsealed_note(result)
    return ET.tostring(suite, encoding="unicode", xml_declaration=True) + "\n"


def write_reports(result: GateResult, rules: GateRules, out_dir: Path) -> list[Path]:
    return [
        write_text(out_dir / "gate.md", markdown(result, rules)),
        write_text(out_dir / "junit.xml", junit_xml(result, rules)),
        write_table(out_dir / "gate.csv", result.table),
    ]


def gate_exit_code(result: GateResult) -> int:
    return 1 if result.failed else 0


def rules_from(manifest: dict[str, Any], overrides: dict[str, Any]) -> GateRules:
    """The protocol's ``gate:`` block (from the run's manifest), then command-line flags."""
    block = dict(manifest.get("protocol", {}).get("gate") or {})
    block.update({k: v for k, v in overrides.items() if v is not None})
    return GateRules.model_validate(block)
