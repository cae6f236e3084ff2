"""A sweep run locally and on a Dask LocalCluster of 1 and 2 worker processes.

    python benchmarks/bench_dask.py [--protocol small | protocols/exp2_robustness.yaml]
                                    [--set KEY=VALUE ...] [--workers 1,2]

``small`` (the default) is a sweep sized for a loaded 2-core machine: EfficientNet-Lite0
untrained and fine-tuned (TL, 8 triplets per stage), 2 Gaussian-noise levels on map
and queries, cloudy queries, 32x128 synthetic panoramas 2 m apart: 2 train, 12 describe
and 6 cell tasks. Every run starts from empty results and cache folders (temporary), so
each trains, describes and localizes everything. Prints wall seconds per run and the
speed-up over one worker; the cluster start-up is included (it is part of what a user
waits for).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vprbench.distributed import run_distributed
from vprbench.protocol import apply_overrides
from vprbench.run import run_protocol
from vprbench.validate import load_protocol, parse_protocol

STAGE = {"triplets": 8, "batch_size": 4, "freeze": 17, "checkpoints": 2, "lr": 0.01}
SMALL = {
    "name": "bench-dask-small",
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 2.0, "query_spacing": 2.0},
    },
    "queries": {"conditions": ["cloudy"]},
    "describers": ["efficientnet-lite0"],
    "losses": ["none", {"coarse": "TL", "fine": "TL"}],
    "training": {"coarse": STAGE, "fine": STAGE},
    "sweep": {"perturbations": [{"name": "gaussian_noise", "levels": [0, 20]}]},
    "describe": {"threads": 1},  # one thread per worker process: 2 workers = 2 cores
    "outputs": {"plots": False},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="small")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--workers", default="1,2")
    args = parser.parse_args()
    if args.protocol == "small":
        protocol = parse_protocol(apply_overrides(SMALL, args.set, "small"))
    else:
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
