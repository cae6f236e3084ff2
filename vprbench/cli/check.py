"""The CLI's 'validate', 'plan' commands. Look before running: validate a protocol, plan
its work."""

from __future__ import annotations

import argparse
from pathlib import Path

from vprbench.cli.common import Builders, load


def add(cli: Builders) -> None:
    command, overrides, folders = cli.command, cli.overrides, cli.folders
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


def _cmd_validate(args: argparse.Namespace) -> int:
    from vprbench.matrix import expand

    protocol = load(args)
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
        load(args),
        results_root=Path(args.results) if args.results else None,
        cache_dir=Path(args.cache) if args.cache else None,
        source=str(args.protocol),
        measure=not args.no_estimate,
    )
    print(plan.text())
    return 0
