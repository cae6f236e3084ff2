"""The CLI's 'run' command. Run a protocol and print its headline tables."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from vprbench.cli.common import Builders, load
from vprbench.errors import UsageError


def add(cli: Builders) -> None:
    command, overrides, folders = cli.command, cli.overrides, cli.folders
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
    where.add_argument(
        "--cluster",
        metavar="local:N|slurm:N",
        help="run cells on N local Dask workers (local:N), or on N SLURM jobs through "
        "dask-jobqueue (slurm:N[,partition=P,cores=C,memory=4GB,walltime=T,gpus=G,"
        "account=A,logs=DIR]; docs/scaling.md)",
    )
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    if args.cluster and args.cluster.startswith("local:"):
        # the workers' forkserver imports torch on the other core while this process
        # does; no worker starts before the protocol is validated and its graph built
        from vprbench.distributed import start_forkserver

        start_forkserver()
    from vprbench.report import condition_table
    from vprbench.report.tables import INDEX_RECALL_TITLE, has_index_recall
    from vprbench.run import run_protocol
    from vprbench.runlog import show_progress

    protocol = load(args)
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
