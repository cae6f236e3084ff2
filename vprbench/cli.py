"""The ``vprbench`` command line: a thin layer over plain functions.

Errors the user can fix (bad protocol, unknown names, missing files) print one line
and exit non-zero (2 for protocol and usage errors) without a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vprbench.errors import UsageError, VPRBenchError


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
    from vprbench.run import run_protocol

    protocol = _load(args)
    run: Any = run_protocol
    if args.scheduler or args.cluster:
        from functools import partial

        from vprbench.distributed import run_distributed

        run = partial(run_distributed, scheduler=args.scheduler, cluster=args.cluster)
    result = run(
        protocol,
        overrides=args.set,
        results_root=Path(args.results) if args.results else None,
        cache_dir=Path(args.cache) if args.cache else None,
        progress=not args.no_progress,
        source=str(args.protocol),
        profile=args.profile,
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
    cache = result.manifest["cache"]
    print(
        f"\ndescriptors: {cache['described']} images described, {cache['hits']} cache hits"
        + (f", {cache['recomputed']} damaged entries recomputed" if cache["recomputed"] else "")
    )
    if result.skipped_cells:
        print(f"resumed {len(result.skipped_cells)} finished cells")
    print(f"\nresults in {result.out_dir}/ ({len(result.files)} files; see summary.md)")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from vprbench.report.html import write_report

    for path in write_report(Path(args.results_dir)):
        print(f"wrote {path}")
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
    root = write_cold_layout(world, out, progress=not args.no_progress)
    print(f"wrote {len(world.records())} panoramas of {world.name} in the COLD layout under {root}")
    if args.preview:
        for path in write_preview(world, out):
            print(f"preview: {path}")
    return 0


def _cmd_gate(args: argparse.Namespace) -> int:
    from vprbench.gate import compare, load_run, markdown, rules_from, write_reports

    current, baseline = load_run(Path(args.results_dir)), load_run(Path(args.baseline))
    overrides = {"max_drop": args.max_drop, "alpha": args.alpha, "require": args.require}
    if args.metrics:
        overrides["metrics"] = args.metrics.split(",")
    try:
        rules = rules_from(current.manifest, overrides)
    except ValueError as exc:
        raise UsageError(f"gate rules: {str(exc).splitlines()[-1].strip()}") from None
    result = compare(baseline, current, rules, allow_mismatch=args.allow_mismatch)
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vprbench",
        description="Robustness benchmark for omnidirectional visual place recognition.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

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

    p = sub.add_parser("run", help="run a protocol and write its results folder")
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    folders(p)
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    where = p.add_mutually_exclusive_group()  # vprbench/distributed.py; default: this process
    where.add_argument("--scheduler", metavar="ADDRESS", help="run cells on this Dask scheduler")
    where.add_argument("--cluster", metavar="local:N", help="run cells on N local Dask workers")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("validate", help="check a protocol without running it")
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("plan", help="show a protocol's run matrix, cached work and time estimate")
    p.add_argument("protocol", help="protocol YAML file")
    overrides(p)
    folders(p)
    p.add_argument("--no-estimate", action="store_true", help="skip the timing measurement")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("report", help="write report.html and report.md for a results folder")
    p.add_argument("results_dir", help="results folder (RESULTS/<protocol name>)")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("gate", help="compare a run with a baseline; exit 1 on a regression")
    p.add_argument("results_dir", help="results folder of the current run")
    p.add_argument("--baseline", required=True, help="baseline folder (see 'vprbench bless')")
    p.add_argument("--max-drop", type=float, help="largest allowed drop in points")
    p.add_argument("--alpha", type=float, help="significance level (McNemar, Holm corrected)")
    p.add_argument("--require", choices=["all", "any"], help="fail when all / any criterion holds")
    p.add_argument("--metrics", help="comma-separated: room_accuracy,recall_at_1,recall_at_5")
    p.add_argument("--allow-mismatch", action="store_true", help="compare shared queries anyway")
    p.add_argument("--report", help="where gate.md and junit.xml go (default RESULTS_DIR/gate)")
    p.set_defaults(func=_cmd_gate)

    p = sub.add_parser("bless", help="store a run as the new baseline")
    p.add_argument("results_dir", help="results folder to bless")
    p.add_argument("--to", required=True, help="baseline folder to (re)write")
    p.set_defaults(func=_cmd_bless)

    p = sub.add_parser("list", help="list registered datasets, environments and describers")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser(
        "export-corruptions", help="write a protocol's perturbed query sets as PNG + sha256"
    )
    p.add_argument("protocol", nargs="?", help="protocol YAML file (e.g. protocols/vprc.yaml)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="render/image cache folder (default: outputs.dir/cache)")
    p.add_argument("--verify", metavar="DIR", help="check an export against its manifest")
    overrides(p)
    p.set_defaults(func=_cmd_export_corruptions)

    p = sub.add_parser("render", help="write a synthetic environment to disk (COLD layout)")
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except VPRBenchError as exc:
        print(f"vprbench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("vprbench: interrupted; finished cells are kept and a rerun resumes", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
