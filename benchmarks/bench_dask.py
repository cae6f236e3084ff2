"""A sweep run locally and on a Dask LocalCluster of 1 and 2 worker processes.

    python benchmarks/bench_dask.py [--protocol protocols/exp2_robustness.yaml]
                                    [--set KEY=VALUE ...] [--workers 1,2]

Every run starts from empty results and cache folders (temporary), so each describes
and localizes everything. Prints wall seconds per run and the speed-up over one worker;
the cluster start-up is included (it is part of what a user waits for).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vprbench.distributed import run_distributed
from vprbench.protocol import load_protocol
from vprbench.run import run_protocol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="protocols/exp2_robustness.yaml")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--workers", default="1,2")
    args = parser.parse_args()
    protocol = load_protocol(args.protocol, args.set)
    rows = []
    for mode in ["local", *(f"local:{n}" for n in args.workers.split(","))]:
        root = Path(tempfile.mkdtemp(prefix="vpr-dask-"))
        start = time.perf_counter()
        if mode == "local":
            run_protocol(protocol, results_root=root / "r", cache_dir=root / "c", progress=False)
        else:
            run_distributed(
                protocol, cluster=mode, results_root=root / "r", cache_dir=root / "c",
                progress=False,
            )  # fmt: skip
        rows.append((mode, time.perf_counter() - start))
    print(f"protocol {protocol.name} ({' '.join(args.set) or 'as shipped'})")
    print()
    print("| execution | seconds | speed-up over 1 worker |")
    print("|---|--:|--:|")
    one = dict(rows).get("local:1")
    for mode, seconds in rows:
        label = "one process (no Dask)" if mode == "local" else f"Dask, {mode[6:]} worker(s)"
        ratio = f"{one / seconds:.2f}" if one else ""
        print(f"| {label} | {seconds:.1f} | {ratio} |")


if __name__ == "__main__":
    main()
