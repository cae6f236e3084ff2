"""Descriptor cache and resume on a sweep: cold run, warm rerun, rerun with cells lost.

    python benchmarks/bench_sweep_cache.py [--protocol protocols/exp2_robustness.yaml]
                                           [--results DIR] [--set KEY=VALUE ...]

1. ``plan``: the minimum number of forward passes the matrix needs;
2. cold: a run on an empty results folder and cache (training included);
3. warm: the same run again: every cell is finished, nothing is described or trained;
4. cells lost: ``cells/`` deleted, descriptors and checkpoints kept: every cell is
   localized and scored again from cached descriptors (the case of a changed
   localization or metric code path, or a crash that lost results).

Prints seconds, images described and cache hits per run, and the warm/cold ratios.
``--results`` keeps the folder (default: a temporary one), so the cold run can double
as the experiment's run.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from vprbench.plan import plan_protocol
from vprbench.run import run_protocol
from vprbench.validate import load_protocol


def timed_run(protocol, root: Path) -> tuple[float, dict]:
    start = time.perf_counter()
    result = run_protocol(protocol, results_root=root, progress=False)
    # this run's own counters (a rerun that changed nothing keeps the older manifest)
    return time.perf_counter() - start, {**result.manifest, **result.invocation}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="protocols/exp2_robustness.yaml")
    parser.add_argument("--results", help="results root to use and keep (must be empty)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    protocol = load_protocol(args.protocol, args.set)
    root = Path(args.results) if args.results else Path(tempfile.mkdtemp(prefix="vpr-cache-"))
    if (root / protocol.name).exists() or (root / "cache").exists():
        raise SystemExit(f"{root} already holds results or a cache; give an empty folder")
    plan = plan_protocol(protocol, results_root=root, measure=False)
    rows = []
    cold_s, cold = timed_run(protocol, root)
    rows.append(("cold", cold_s, cold))
    warm_s, warm = timed_run(protocol, root)
    rows.append(("warm rerun", warm_s, warm))
    shutil.rmtree(root / protocol.name / "cells")
    lost_s, lost = timed_run(protocol, root)
    rows.append(("cells lost, cache kept", lost_s, lost))

    print(f"protocol {protocol.name}: {len(plan.cells)} cells, minimum forward passes "
          f"{plan.forward_passes} (+ validation passes during fine-tuning)")  # fmt: skip
    print()
    print("| run | seconds | % of cold | images described | cache hits | train s |")
    print("|:--|--:|--:|--:|--:|--:|")
    for name, seconds, manifest in rows:
        cache = manifest["cache"]
        train = manifest["stage_seconds"].get("train", 0.0)
        print(
            f"| {name} | {seconds:.1f} | {100 * seconds / cold_s:.1f} | {cache['described']} "
            f"| {cache['hits']} | {train:.1f} |"
        )
    print()
    print(
        f"cold run described == plan minimum: {cold['cache']['described'] == plan.forward_passes}"
    )
    if not args.results:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
