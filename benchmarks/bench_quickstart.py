"""Stage timings of the quickstart protocol: cold, warm render cache, and a warm rerun.

    python benchmarks/bench_quickstart.py [--protocol protocols/quickstart.yaml]
                                          [--set KEY=VALUE ...]

Runs the protocol three times into a temporary results root: cold (the first run renders
the world and fills the render cache); again with the results folder and the descriptor
cache removed (the render cache kept: everything but rendering is done again); and a
rerun that changes nothing (every cell finished: nothing is computed, and no output is
rewritten, figures and report included). Prints each run's
stage timings (this invocation's, ``RunResult.invocation``), its wall time in this
process, its share of the cold run, how many output files it rewrote, per-describer
extraction speed, localization time per query (against the paper's 7 ms on a GPU, with the
device `auto` resolved to) and peak memory.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import tempfile
import time
from pathlib import Path

import torch

from vprbench.device import resolve_device
from vprbench.run import run_protocol
from vprbench.validate import load_protocol

#: The paper's localization time per query, capture to pose, on a GeForce 3090 (Sec. 4.2,
#: Experiment 1), milliseconds
PAPER_MS_PER_QUERY = 7.0
#: Rewritten by every invocation by design (the run's own log and the folder lock).
PER_INVOCATION = {"run.log", ".vprbench.lock", ".vprbench.lock.holder"}


def snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    """{file: (mtime_ns, sha256)} of the results folder's outputs."""
    if not folder.is_dir():
        return {}
    return {
        str(f.relative_to(folder)): (
            f.stat().st_mtime_ns,
            hashlib.sha256(f.read_bytes()).hexdigest(),
        )
        for f in folder.rglob("*")
        if f.is_file() and f.name not in PER_INVOCATION
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="protocols/quickstart.yaml")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    protocol = load_protocol(args.protocol, args.set)
    root = Path(tempfile.mkdtemp(prefix="vprbench-bench-"))
    try:
        rows = []
        for label in ("cold", "warm render cache", "warm rerun, nothing changed"):
            if label != "warm rerun, nothing changed":
                shutil.rmtree(root / protocol.name, ignore_errors=True)  # keep the cache
                shutil.rmtree(root / "cache" / "descriptors", ignore_errors=True)
            before = snapshot(root / protocol.name)
            start = time.perf_counter()
            result = run_protocol(protocol, results_root=root, progress=False)
            total = time.perf_counter() - start
            after = snapshot(result.out_dir)
            rewritten = sum(1 for f, v in after.items() if before.get(f) != v)
            rows.append((label, total, result, rewritten, len(after)))
        print(f"protocol {args.protocol} {' '.join(args.set)}\n")
        stages = list(rows[0][2].invocation["stage_seconds"])
        print("| run | " + " | ".join(stages) + " | total s | % of cold | files rewritten |")
        print("|:--|" + "--:|" * (len(stages) + 3))
        cold = rows[0][1]
        for label, total, result, rewritten, n_files in rows:
            times = result.invocation["stage_seconds"]
            cells = " | ".join(f"{times.get(s, 0):.1f}" for s in stages)
            print(f"| {label} | {cells} | {total:.1f} | {100 * total / cold:.1f} "
                  f"| {rewritten} of {n_files} |")  # fmt: skip
        manifest = rows[0][2].manifest
        print(f"\n{'describer':<22}{'images':>8}{'ms/image':>10}{'dim':>7}")
        for name, info in manifest["describers"].items():
            dim = info.get("dim", "")
            print(f"{name:<22}{info['images']:>8}{info['ms_per_image']:>10.2f}{dim:>7}")
        summary = (
            rows[0][2]
            .summary.groupby("cell", sort=False)[
                ["search_ms_per_query", "localization_ms_per_query"]
            ]
            .mean()
        )
        print("\nper query (ms), mean over conditions")
        print(summary.round(3).to_string())
        # issue 30, point 6: on a GPU the CNN cell's time per query is the one the paper
        # quotes (about 7 ms from capture to pose on a GeForce 3090)
        device = resolve_device("auto")
        name = torch.cuda.get_device_name(device) if device.type == "cuda" else "no CUDA"
        backends = {n: info.get("backend", "") for n, info in manifest["describers"].items()}
        print(f"\ndevice (`device: auto`): {device} ({name}); describer backends: {backends}")
        for cell, ms in summary["localization_ms_per_query"].items():
            print(f"{cell}: {ms:.2f} ms per query, {ms / PAPER_MS_PER_QUERY:.2f}x the paper's "
                  f"{PAPER_MS_PER_QUERY:g} ms")  # fmt: skip
        print(f"\npeak memory: {manifest['peak_memory']}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
