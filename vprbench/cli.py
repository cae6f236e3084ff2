"""The ``vprbench`` command line (also ``python -m vprbench``): a thin layer over plain
functions.

Errors the user can fix (bad protocol, unknown names, missing files) print one line
and no traceback. Exit codes (the README has the same table):

====  =====================================================================
code  meaning
====  =====================================================================
0     success
1     ``vprbench gate`` found a regression
2     bad input or usage: protocol, option, file or folder (one line says which)
130   interrupted (Ctrl-C); finished cells are kept and a rerun resumes
====  =====================================================================
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vprbench import __version__
from vprbench.errors import UsageError, VPRBenchError, one_line

EXIT_CODES = """exit codes:
  0    success
  1    'vprbench gate' found a regression
  2    bad input or usage (protocol, option, file or folder; one line says which)
  130  interrupted (Ctrl-C); finished cells are kept and a rerun resumes"""


def _load(args: argparse.Namespace) -> Any:
    from vprbench.protocol import load_protocol

    return load_protocol(args.protocol, args.set, profile=args.profile)


def _cmd_validate(args: argparse.Namespace) -> int:
    from vprbench.matrix import expand

    protocol = _load(args)
    matrix = expand(protocol, str(args.protocol))
    envs = ", ".join(f"{s.environment} ({s.mode}, d={s.d:g} m)" for s in matrix.settings.values())
    print(
        f"ok: {args.protocol}: protocol '{protocol.name}' (hash {protocol.hash()[:12]}), "
        f"{protocol.dataset.adapter}: {envs}; {len(matrix)} cells, {len(matrix.skipped)} skipped"
    )
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    from vprbench.plan import plan_protocol

    plan = plan_protocol(
        _load(args),
        results_root=Path(args.results) if args.results else None,
        cache_dir=Path(args.cache) if args.cache else None,
        source=str(args.protocol),
        measure=not args.no_estimate,
    )
    print(plan.text())
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from vprbench.report import condition_table
    from vprbench.report.tables import INDEX_RECALL_TITLE, has_index_recall
    from vprbench.run import run_protocol
    from vprbench.runlog import show_progress

    protocol = _load(args)
    run: Any = run_protocol
    extra: dict[str, Any] = {}
    if args.cache_overlay:
        extra["cache_overlay"] = Path(args.cache_overlay)
    if args.scheduler or args.cluster:
        from functools import partial

        from vprbench.distributed import run_distributed

        if extra:  # workers would each need the overlay: a cluster shares a writable cache
            raise UsageError("--cache-overlay: not with --scheduler or --cluster")
        run = partial(run_distributed, scheduler=args.scheduler, cluster=args.cluster)
    result = run(
        protocol,
        overrides=args.set,
        results_root=Path(args.results) if args.results else None,
        cache_dir=Path(args.cache) if args.cache else None,
        progress=show_progress(not args.no_progress),
        source=str(args.protocol),
        profile=args.profile,
        overwrite=args.overwrite,
        lock_timeout=args.lock_timeout,
        **extra,
    )
    summary = result.summary
    if summary["cell"].nunique() <= 24:
        for env, rows in summary.groupby("environment", sort=False):
            conditions = list(dict.fromkeys(rows["condition"]))
            print(f"\n{env}")
            if rows["room_accuracy"].notna().any():
                print("Room retrieval accuracy (%)")
                print(condition_table(rows, "room_accuracy", conditions).round(2).to_string())
                print()
            d = result.manifest["dataset"]["environments"][env]["d"]
            print(f"Recall@1 (%) within d = {d:g} m")
            print(condition_table(rows, "recall_at_1", conditions).round(2).to_string())
            if has_index_recall(rows):
                print(f"\n{INDEX_RECALL_TITLE}")
                print(condition_table(rows, "index_recall_at_1", conditions).round(2).to_string())
    cache = result.manifest["cache"]
    print(
        f"\ndescriptors: {cache['described']} images run through a describer, "
        f"{cache['hits']} descriptors reused (from the cache: an earlier run's, or this "
        "run's for another cell)"
        + (f", {cache['recomputed']} damaged entries recomputed" if cache["recomputed"] else "")
    )
    if result.skipped_cells:
        print(f"resumed {len(result.skipped_cells)} finished cells")
    for item in result.manifest.get("recomputed", []):
        print(f"recomputed {item['what']}: {item['why']}")
    for warning in result.manifest.get("warnings", []):
        print(f"warning: {warning}")
    print(f"\nresults in {result.out_dir}/ ({len(result.files)} files; see report.html)")
    return 0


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


def _cmd_zoo(args: argparse.Namespace) -> int:
    from vprbench.describe.zoo import check_checkpoint
    from vprbench.protocol_input import load_yaml

    conf: dict[str, Any] = {}
    for item in args.set:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        conf[key] = load_yaml(text, f"--set {item!r}")
    info = check_checkpoint(args.model, Path(args.file), conf)
    print(f"{info['file']}: a {info['model']} checkpoint in the {info['layout']} layout")
    print(f"  descriptor dimension {info['dim']}; {info['tensors']} tensors")
    print(f"  {info['bytes']:,} bytes, sha256 {info['sha256']}")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from vprbench.data import ADAPTERS
    from vprbench.describe import DESCRIBERS
    from vprbench.losses import LOSSES, describe_losses
    from vprbench.perturb import PERTURBATIONS
    from vprbench.world import ENVIRONMENTS, get_world

    print("datasets (adapters):")
    for name in ADAPTERS.names():
        adapter = ADAPTERS.get(name)
        envs = ", ".join(adapter.environments()) or "named after the dataset's root folder"
        print(f"  {name}: environments {envs}")
    print("environments (synthetic; images per sequence at the default world parameters):")
    for name in ENVIRONMENTS.names():
        spec, world = ENVIRONMENTS.get(name), get_world(name)
        rooms = f"{len(world.rooms)} rooms" if spec.has_rooms else "no rooms (global mode)"
        sizes = world.records().groupby("sequence", sort=False).size()
        images = ", ".join(f"{seq} {n}" for seq, n in sizes.items())
        print(f"  {name}: {spec.description}")
        print(f"      conditions {', '.join(spec.conditions)}; {rooms}; {images}")
    print("describers [where from]:")
    for name in DESCRIBERS.names():
        cls = DESCRIBERS.get(name)
        conf = ", ".join(f"{k}={v}" for k, v in cls.defaults().items())
        print(f"  {name} [{DESCRIBERS.origin(name)}]: {conf}")
        inputs = getattr(cls, "inputs", None)
        if hasattr(inputs, "describe"):  # a zoo model: its input as its release's
            print(f"      input: {inputs.describe()}")
    print("perturbations (severity = level) [where from]:")
    for name in [n for n in PERTURBATIONS.names() if not n.startswith("vprc.")]:
        cls = PERTURBATIONS.get(name)
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        origin = PERTURBATIONS.origin(name)
        print(f"  {name} [{origin}]: applied to {cls.default_apply_to} by default. {doc}")
    from vprbench.suite import print_suite

    print_suite()
    print("losses (for fine-tuning) [where from]:")
    for name, params, doc in describe_losses():
        conf = ", ".join(f"{k}={v}" for k, v in params.items())
        print(f"  {name} [{LOSSES.origin(name)}]: {conf}. {doc}")
    return 0


def _cmd_export_corruptions(args: argparse.Namespace) -> int:
    from vprbench.suite.export import export_corruptions, verify_export

    if args.verify:
        bad = verify_export(Path(args.verify))
        if bad:
            raise UsageError(
                f"{Path(args.verify) / 'manifest.json'}: {len(bad)} file(s) do not match their "
                f"sha256, first {bad[0]}"
            )
        print(f"ok: {args.verify}: every file matches the manifest")
        return 0
    if not args.protocol or not args.out:
        raise UsageError("export-corruptions: give PROTOCOL and --out (or --verify DIR)")
    protocol = _load(args)
    cache = Path(args.cache) if args.cache else Path(protocol.outputs.dir) / "cache"
    manifest = export_corruptions(protocol, Path(args.out), cache, str(args.protocol))
    print(f"wrote {len(manifest['files'])} images and {Path(args.out) / 'manifest.json'}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from vprbench.data.synthetic import world_params
    from vprbench.protocol import apply_overrides
    from vprbench.world import get_world
    from vprbench.world.export import write_cold_layout, write_preview

    params = world_params(apply_overrides({}, args.set, "--set"))
    world = get_world(args.environment, params)
    out = Path(args.out)
    from vprbench.runlog import show_progress

    root = write_cold_layout(world, out, progress=show_progress(not args.no_progress))
    print(f"wrote {len(world.records())} panoramas of {world.name} in the COLD layout under {root}")
    if args.preview:
        for path in write_preview(world, out):
            print(f"preview: {path}")
    return 0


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


class _Help(argparse.RawDescriptionHelpFormatter):
    """A real default shown beside each option that has one and does not name it yet;
    examples in the epilog kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default in (None, False, [], argparse.SUPPRESS):
            return text
        return f"{text} (default: {default})"


def _example(*lines: str) -> str:
    return "example:\n" + "\n".join(f"  {line}" for line in lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vprbench",
        description="Robustness benchmark for omnidirectional visual place recognition.",
        epilog=_example("vprbench run protocols/quickstart.yaml") + "\n\n" + EXIT_CODES,
        formatter_class=_Help,
    )
    parser.add_argument("--version", action="version", version=f"vprbench {__version__}")

    # -q / -v work before or after the sub-command (vprbench -q run ... / run ... -q); the
    # sub-command's copies default to SUPPRESS so they never overwrite the main one's
    def loudness(p: argparse.ArgumentParser, default: Any) -> None:
        loud = p.add_mutually_exclusive_group()
        loud.add_argument(
            "-q", "--quiet", action="store_const", const=-1, dest="verbosity", default=default,
            help="print warnings and errors only (run.log keeps everything)",
        )  # fmt: skip
        loud.add_argument(
            "-v", "--verbose", action="store_const", const=1, dest="verbosity", default=default,
            help="also print debug lines (every stage of every cell)",
        )  # fmt: skip

    loudness(parser, None)
    verbosity = argparse.ArgumentParser(add_help=False)
    loudness(verbosity, argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help: str, example: str, *, extra: str = "") -> argparse.ArgumentParser:
        epilog = _example(example) + (f"\n\n{extra}" if extra else "")
        return sub.add_parser(
            name, help=help, description=help, epilog=epilog, formatter_class=_Help,
            parents=[verbosity],
        )  # fmt: skip

    def overrides(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--profile", help="apply the protocol's profiles.<NAME> (e.g. paper); renames the run"
        )
        p.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY.PATH=VALUE",
            help="override a protocol key (value parsed as YAML); may repeat",
        )

    def folders(p: argparse.ArgumentParser) -> None:
        p.add_argument("--results", help="results root (default: the protocol's outputs.dir)")
        p.add_argument("--cache", help="render/descriptor cache folder (default: RESULTS/cache)")

    p = command(
        "run",
        "run a protocol and write its results folder (tables, figures, report, run.log)",
        "vprbench run protocols/quickstart.yaml --set localization.d=1.0 --set name=quick-d1",
        extra="A results folder belongs to one protocol: a run whose protocol differs from the\n"
        "folder's stops (exit 2); name it with --set name=NEW or replace with --overwrite.",
    )
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    folders(p)
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace another protocol's results in the folder (verified caches are kept)",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bars: one line per stage and cell (the default without a terminal)",
    )
    p.add_argument(
        "--lock-timeout",
        type=float,
        metavar="SECONDS",
        help="when another run holds the results folder or cache, give up (exit 2) after "
        "this long instead of waiting",
    )
    p.add_argument(
        "--cache-overlay",
        metavar="DIR",
        help="read the cache, never write it: reuse what it holds, write what is missing "
        "here (a read-only cache without one: computed for this run only)",
    )
    where = p.add_mutually_exclusive_group()  # vprbench/distributed.py; default: this process
    where.add_argument("--scheduler", metavar="ADDRESS", help="run cells on this Dask scheduler")
    where.add_argument("--cluster", metavar="local:N", help="run cells on N local Dask workers")
    p.set_defaults(func=_cmd_run)

    p = command(
        "validate",
        "check a protocol without running it (rejects everything run would reject)",
        "vprbench validate protocols/exp2_robustness.yaml --profile paper",
    )
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    p.set_defaults(func=_cmd_validate)

    p = command(
        "plan",
        "show a protocol's run matrix, cached work and time estimate",
        "vprbench plan protocols/exp1_losses.yaml --no-estimate",
    )
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    folders(p)
    p.add_argument("--no-estimate", action="store_true", help="skip the timing measurement")
    p.set_defaults(func=_cmd_plan)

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

    p = command(
        "list",
        "list registered datasets, environments, describers, perturbations and losses",
        "vprbench list",
    )
    p.set_defaults(func=_cmd_list)

    p = command(
        "zoo",
        "check a zoo model's checkpoint: loads it strictly, prints its layout, dimension "
        "and sha256, or the first key that does not fit",
        "vprbench zoo check mixvpr resnet50_MixVPR_4096_channels(1024)_rows(4).ckpt",
    )
    p.add_argument("action", choices=["check"], help="what to do")
    p.add_argument("model", help="zoo model name (see 'vprbench list')")
    p.add_argument("file", help="the checkpoint file")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="a conf key of the model (value parsed as YAML), e.g. fc_dim=2048",
    )  # fmt: skip
    p.set_defaults(func=_cmd_zoo)

    p = command(
        "export-corruptions",
        "write a protocol's perturbed query sets as PNG + sha256",
        "vprbench export-corruptions protocols/vprc.yaml --out /tmp/vprc-export",
    )
    p.add_argument("protocol", nargs="?", help="protocol YAML file (e.g. protocols/vprc.yaml)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="render/image cache folder (default: outputs.dir/cache)")
    p.add_argument("--verify", metavar="DIR", help="check an export against its manifest")
    overrides(p)
    p.set_defaults(func=_cmd_export_corruptions)

    p = command(
        "render",
        "write a synthetic environment to disk (COLD layout)",
        "vprbench render synth-office-a --out /tmp/office --preview --set height=64",
    )
    p.add_argument("environment", help="synthetic environment name (see 'vprbench list')")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--preview", action="store_true", help="also write a contact sheet and floor plan"
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="PARAM=VALUE", help="world parameter"
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=_cmd_render)
    return parser


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    for action in parser._subparsers._group_actions if parser._subparsers else []:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def _unknown_command(parser: argparse.ArgumentParser, argv: Sequence[str]) -> str | None:
    """A "did you mean" line when the first word is not a sub-command (None when it is)."""
    words = [a for a in argv if not a.startswith("-")]
    if not words or (
        argv[0].startswith("-") and argv[0] not in ("-q", "-v", "--quiet", "--verbose")
    ):
        return None
    commands = _commands(parser)
    if words[0] in commands:
        return None
    close = difflib.get_close_matches(words[0], commands, n=1)
    hint = f"; did you mean '{close[0]}'?" if close else f" (choose from {', '.join(commands)})"
    return f"vprbench: error: unknown command '{words[0]}'{hint}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:  # what a newcomer types first: the commands, not a usage error
        parser.print_help(sys.stderr)
        return 2
    unknown = _unknown_command(parser, argv)
    if unknown:
        print(unknown, file=sys.stderr)
        return 2
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help / --version (0) or a usage error (2)
        return int(exc.code or 0)
    from vprbench.runlog import configure_console

    configure_console(getattr(args, "verbosity", None) or 0)
    from vprbench.faults import os_error_line, sigterm_as_interrupt

    try:
        with sigterm_as_interrupt():
            return args.func(args)
    except VPRBenchError as exc:  # one line even if a message embeds a line break
        print(f"vprbench: error: {one_line(str(exc))}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # an environment fault outside the writers: still one line
        print(f"vprbench: error: {os_error_line(exc, doing='use')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        why = "terminated (SIGTERM)" if str(exc) == "SIGTERM" else "interrupted"
        print(f"vprbench: {why}; finished cells are kept and a rerun resumes", file=sys.stderr)
        return 143 if str(exc) == "SIGTERM" else 130


if __name__ == "__main__":
    sys.exit(main())
