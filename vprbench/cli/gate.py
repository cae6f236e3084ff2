"""The CLI's 'gate', 'bless' commands. The regression gate: compare a run with a baseline;
bless a run as the baseline."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vprbench.cli.common import Builders
from vprbench.errors import UsageError


def add(cli: Builders) -> None:
    command = cli.command
    p = command(
        "gate",
        "compare a run with a baseline; exit 1 on a regression",
        "vprbench gate results/gate --baseline results/baselines/gate --max-drop 2",
        extra="Unset rules come from the protocol's gate block (as run), else the built-in "
        "defaults.",
    )
    p.add_argument("results_dir", help="results folder of the current run")
    p.add_argument("--baseline", required=True, help="baseline folder (see 'vprbench bless')")
    from vprbench.gate_rules import GateRules

    builtin = GateRules()
    p.add_argument(
        "--max-drop", type=float,
        help=f"largest allowed drop in points (default: protocol's, else {builtin.max_drop:g})",
    )  # fmt: skip
    p.add_argument(
        "--alpha", type=float,
        help="significance level, McNemar one-sided, Holm corrected (default: protocol's, "
        f"else {builtin.alpha:g})",
    )  # fmt: skip
    p.add_argument(
        "--require", choices=["all", "any"],
        help=f"fail when all / any criterion holds (default: protocol's, else {builtin.require})",
    )  # fmt: skip
    p.add_argument(
        "--metrics",
        help="comma-separated: room_accuracy,recall_at_1,recall_at_5 (default: protocol's, "
        f"else {','.join(builtin.metrics)})",
    )
    p.add_argument("--allow-mismatch", action="store_true", help="compare shared queries anyway")
    p.add_argument(
        "--allow-missing",
        action="store_true",
        help="list cells missing on one side or with empty/invalid outcomes; judge the rest",
    )
    p.add_argument(
        "--allow-unsealed",
        action="store_true",
        help="judge a folder whose manifest has no seal (its records cannot be verified); "
        "the report and junit.xml say so",
    )
    p.add_argument("--report", help="where gate.md and junit.xml go (default: RESULTS_DIR/gate)")
    p.set_defaults(func=_cmd_gate)

    p = command(
        "bless",
        "store a run as the new baseline",
        "vprbench bless results/gate --to results/baselines/gate",
    )
    p.add_argument("results_dir", help="results folder to bless")
    p.add_argument("--to", required=True, help="baseline folder to (re)write")
    p.set_defaults(func=_cmd_bless)


def _cmd_gate(args: argparse.Namespace) -> int:
    from vprbench.gate import compare, load_run, markdown, rules_from, write_reports

    unsealed = args.allow_unsealed
    current = load_run(Path(args.results_dir), allow_unsealed=unsealed)
    baseline = load_run(Path(args.baseline), allow_unsealed=unsealed)
    overrides = {"max_drop": args.max_drop, "alpha": args.alpha, "require": args.require}
    if args.metrics:
        overrides["metrics"] = args.metrics.split(",")
    try:
        rules = rules_from(current.manifest, overrides)
    except ValueError as exc:
        raise UsageError(f"gate rules: {str(exc).splitlines()[-1].strip()}") from None
    result = compare(
        baseline,
        current,
        rules,
        allow_mismatch=args.allow_mismatch,
        allow_missing=args.allow_missing,
    )
    report_dir = Path(args.report) if args.report else Path(args.results_dir) / "gate"
    print(markdown(result, rules))
    for path in write_reports(result, rules, report_dir):
        print(f"wrote {path}")
    if result.failed:
        failed = result.table[result.table["verdict"] == "FAIL"]
        print(f"regression in {len(failed)} comparisons:", file=sys.stderr)
        for row in failed.itertuples():
            print(f"  {row.cell}: {row.metric} {row.difference:+.2f} points", file=sys.stderr)
        return 1
    return 0


def _cmd_bless(args: argparse.Namespace) -> int:
    from vprbench.gate import bless

    path = bless(Path(args.results_dir), Path(args.to))
    print(f"blessed {args.results_dir} as the baseline in {path}")
    return 0
