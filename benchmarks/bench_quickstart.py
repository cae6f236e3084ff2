"""Stage timings of the quickstart protocol (cold render cache, then warm).

    python benchmarks/bench_quickstart.py [--protocol protocols/quickstart.yaml]

Runs the protocol twice into a temporary results root (the first run renders the world
and fills the render cache; the second reuses it) and prints the manifest's stage
timings, per-describer extraction speed, localization time per query and peak memory.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from vprbench.protocol import load_protocol
from vprbench.run import run_protocol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="protocols/quickstart.yaml")
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)
    root = Path(tempfile.mkdtemp(prefix="vprbench-bench-"))
    try:
        rows = []
        for label in ("cold", "warm render cache"):
            shutil.rmtree(root / protocol.name, ignore_errors=True)  # keep only the cache
            start = time.perf_counter()
            result = run_protocol(protocol, results_root=root, progress=False)
            total = time.perf_counter() - start
            manifest = json.loads((result.out_dir / "manifest.json").read_text())
            rows.append((label, total, manifest))
        print(f"protocol {args.protocol}\n")
        stages = list(rows[0][2]["stage_seconds"])
        print(f"{'run':<20}" + "".join(f"{s:>11}" for s in stages) + f"{'total s':>11}")
        for label, total, manifest in rows:
            times = manifest["stage_seconds"]
            cells = "".join(f"{times.get(s, 0):>11.1f}" for s in stages)
            print(f"{label:<20}{cells}{total:>11.1f}")
        manifest = rows[0][2]
        print(f"\n{'describer':<22}{'images':>8}{'ms/image':>10}{'dim':>7}")
        for name, info in manifest["describers"].items():
            print(f"{name:<22}{info['images']:>8}{info['ms_per_image']:>10.2f}{info['dim']:>7}")
        summary = result.summary.groupby("cell", sort=False)[
            ["search_ms_per_query", "localization_ms_per_query"]
        ].mean()
        print("\nper query (ms), mean over conditions")
        print(summary.round(3).to_string())
        print(f"\npeak memory: {manifest['peak_memory']}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
