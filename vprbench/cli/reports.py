"""The CLI's 'report', 'claims', 'board' commands. Reports of results folders: the report,
the paper's claims, a board across folders."""

from __future__ import annotations

import argparse
from pathlib import Path

from vprbench.cli.common import Builders
from vprbench.errors import UsageError


def add(cli: Builders) -> None:
    command = cli.command
    p = command(
        "report",
        "(re)write the self-contained report.html and report.md of a results folder",
        "vprbench report results/quickstart",
    )
    p.add_argument("results_dir", help="results folder (RESULTS/<protocol name>)")
    p.add_argument(
        "--redraw",
        action="store_true",
        help="first redraw the figures and summary.md that follow from summary.csv "
        "(brings an older folder to the current figures; numbers unchanged)",
    )
    p.set_defaults(func=_cmd_report)

    p = command(
        "claims",
        "test the paper's claims on the experiments' results folders (one verdict each)",
        "vprbench claims results/exp1_losses results/exp2_robustness "
        "results/exp3_environments results/exp1_train_size",
        extra="Each folder's experiment is recognised from its records (losses, perturbations,\n"
        "environments or training-set sizes); a claim without its folder is 'not tested'.",
    )
    p.add_argument("results_dirs", nargs="+", metavar="results_dir", help="results folders")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level (Holm)")
    p.add_argument("--out", help="also write the Markdown table to this file")
    p.set_defaults(func=_cmd_claims)

    p = command(
        "board",
        "one comparison across results folders of the same queries: a row per model, "
        "each tested against a baseline row",
        "vprbench board results/quickstart results/zoo --out board",
        extra="Writes board.md, board.tex, board.csv and board.html with --out; the default "
        "baseline is the single-step untrained row.",
    )
    p.add_argument("results_dirs", nargs="+", metavar="results_dir", help="results folders")
    p.add_argument("--baseline", help="the row every other is tested against (a cell name)")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level (Holm)")
    p.add_argument("--out", help="folder for board.md, .tex, .csv and .html")
    p.set_defaults(func=_cmd_board)


def _cmd_report(args: argparse.Namespace) -> int:
    from vprbench.report.html import write_report

    if args.redraw:
        from vprbench.report.redraw import redraw

        for path in redraw(Path(args.results_dir)):
            print(f"redrew {path}")
    for path in write_report(Path(args.results_dir)):
        print(f"wrote {path}")
    return 0


def _cmd_claims(args: argparse.Namespace) -> int:
    from vprbench.claims import claims_markdown, evaluate_claims
    from vprbench.results import write_text

    if not 0 < args.alpha < 1:
        raise UsageError(f"--alpha: expected a level between 0 and 1, got {args.alpha:g}")
    text = claims_markdown(evaluate_claims([Path(f) for f in args.results_dirs], args.alpha),
                           args.alpha)  # fmt: skip
    print(text, end="")
    if args.out:
        print(f"wrote {write_text(Path(args.out), text)}")
    return 0


def _cmd_board(args: argparse.Namespace) -> int:
    from vprbench.board import board_markdown, build_board, write_board

    if not 0 < args.alpha < 1:
        raise UsageError(f"--alpha must be in (0, 1), got {args.alpha:g}")
    board = build_board([Path(p) for p in args.results_dirs], args.baseline, args.alpha)
    print(board_markdown(board), end="")
    if args.out:
        for path in write_board(board, Path(args.out)):
            print(f"wrote {path}")
    return 0
