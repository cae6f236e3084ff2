"""Cost of the VPR-C reference run (``python -m vprbench.suite.reference``) on a world size.

The reference run is ``protocols/vprc.yaml`` with ``describers: [efficientnet-lite0]``:
18 types x 5 severities x the query conditions, plus the clean queries and the map. Its
cost is estimated from two small runs instead of running it:

- run A: one type (severities 0-5) on a cold cache: the fixed cost (render the world,
  describe the map and the clean queries, export the ONNX model) plus one type;
- run B: a second type on the same, now warm cache: the cost of one more type;
- the perturbation alone, for every type on a sample of query images, scaled to the
  run's query count, because types differ in what their transform costs.

Estimate = A + sum over the 17 other types of (B - perturb(B's type) + perturb(type)).
CPU seconds are this process's (all threads); wall seconds depend on the load.

    python benchmarks/bench_suite.py [--height H --width W --query-spacing Q --threads T]

(defaults: the suite world, vprbench.suite.SUITE_WORLD, and the reference run's one
ONNX Runtime thread).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from vprbench.suite import CORRUPTIONS, PREFIX, SEVERITIES, SUITE_WORLD
from vprbench.suite.reference import BACKEND
from vprbench.validate import parse_protocol

ROOT = Path(__file__).resolve().parents[1]


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _protocol(params: dict, kind: str, threads: int) -> dict:
    raw = yaml.safe_load((ROOT / "protocols" / "vprc.yaml").read_text())
    raw["dataset"]["params"] = params
    raw["describers"] = ["efficientnet-lite0"]
    raw["sweep"] = {
        "perturbations": [{"name": PREFIX + kind, "levels": [0, *SEVERITIES]}],
        "workers": raw["sweep"].get("workers", 1),
    }
    raw["outputs"] = {"plots": False}
    raw["describe"] = {"backend": BACKEND["backend"], "threads": threads}  # as the reference
    raw["name"] = f"bench-suite-{kind}"
    return raw


def _timed_run(raw: dict, results: Path, cache: Path) -> tuple[float, float]:
    from vprbench.run import run_protocol

    protocol = parse_protocol(raw)
    wall, cpu = time.perf_counter(), _cpu()
    run_protocol(protocol, results_root=results, cache_dir=cache, progress=False)
    return time.perf_counter() - wall, _cpu() - cpu


def _perturb_cost(params: dict, cache: Path, n_sample: int) -> tuple[dict[str, float], int]:
    """CPU seconds per query image and severity, per type (on ``n_sample`` query images)."""
    from vprbench.data.synthetic import SYNTHETIC
    from vprbench.perturb import build_perturbation

    places = SYNTHETIC.load("synth-office-a", params, cache)
    queries = places.table[places.table["role"] == "query"]
    n_queries = len(queries)
    sample = queries.iloc[np.linspace(0, n_queries - 1, n_sample).astype(int)]
    images = places.load(sample)
    ids = sample["id"].tolist()
    cost = {}
    for kind in CORRUPTIONS:
        start = _cpu()
        for severity in SEVERITIES:
            build_perturbation(PREFIX + kind, severity).bind(places.meta).apply_batch(
                images, ids, 0
            )
        cost[kind] = (_cpu() - start) / (len(SEVERITIES) * n_sample)
    return cost, n_queries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    world = SUITE_WORLD["params"]  # defaults: the suite world
    parser.add_argument("--height", type=int, default=world["height"])
    parser.add_argument("--width", type=int, default=world["width"])
    parser.add_argument("--map-spacing", type=float, default=world["map_spacing"])
    parser.add_argument("--query-spacing", type=float, default=world["query_spacing"])
    parser.add_argument("--first", default="gaussian_noise")
    parser.add_argument("--second", default="fog")
    parser.add_argument("--sample", type=int, default=24, help="query images per type")
    parser.add_argument(
        "--threads",
        type=int,
        default=BACKEND["threads"],
        help="describe.threads (default: the reference run's)",
    )
    parser.add_argument("--work", help="scratch folder (default: a temporary one)")
    args = parser.parse_args()
    params = {
        "height": args.height,
        "width": args.width,
        "map_spacing": args.map_spacing,
        "query_spacing": args.query_spacing,
    }
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-suite-"))
    cache, results = work / "cache", work / "results"
    wall_a, cpu_a = _timed_run(_protocol(params, args.first, args.threads), results, cache)
    wall_b, cpu_b = _timed_run(_protocol(params, args.second, args.threads), results, cache)
    cost, n_queries = _perturb_cost(params, cache, args.sample)
    per_sev = n_queries * len(SEVERITIES)  # perturbed images of one type
    others = [k for k in CORRUPTIONS if k != args.first]
    extra = [cpu_b - cost[args.second] * per_sev + cost[k] * per_sev for k in others]
    estimate_cpu = cpu_a + sum(extra)
    ratio = wall_b / cpu_b if cpu_b else 1.0
    print(
        f"world {args.height}x{args.width}, map every {args.map_spacing} m, queries every "
        f"{args.query_spacing} m: {n_queries} queries ({per_sev} perturbed images a type); "
        f"load {os.getloadavg()[0]:.2f}; describe.threads {args.threads}"
    )
    print(f"{'step':<44} {'wall s':>8} {'CPU s':>8}")
    print(f"{'A: fixed + ' + args.first + ' (cold cache)':<44} {wall_a:>8.1f} {cpu_a:>8.1f}")
    print(f"{'B: + ' + args.second + ' (warm cache)':<44} {wall_b:>8.1f} {cpu_b:>8.1f}")
    print(
        f"{'perturbation CPU ms / image, min-max of types':<44} "
        f"{min(cost.values()) * 1e3:>8.2f} {max(cost.values()) * 1e3:>8.2f}"
    )
    slow = sorted(cost, key=cost.get, reverse=True)[:3]
    print("slowest types (ms / image): " + ", ".join(f"{k} {cost[k] * 1e3:.2f}" for k in slow))
    print(
        f"{'estimate: all 18 types (reference run)':<44} {estimate_cpu * ratio:>8.0f} "
        f"{estimate_cpu:>8.0f}   (= {estimate_cpu / 60:.1f} CPU-min)"
    )


if __name__ == "__main__":
    main()
