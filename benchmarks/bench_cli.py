"""What the command line costs before it does anything: ``vprbench --version``, ``--help``.

    python benchmarks/bench_cli.py [--rounds 7]

Each round runs every command once in a fresh interpreter (``python -m vprbench``, as a
shell would), the commands interleaved; the baseline is a bare ``python -c pass``, the
floor no command can go under. Prints the median and min seconds of each, the load
average and whether pandas was imported (the CLI reads the gate's defaults without it).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

COMMANDS = {
    "python -c pass (floor)": [sys.executable, "-c", "pass"],
    "vprbench --version": [sys.executable, "-m", "vprbench", "--version"],
    "vprbench --help": [sys.executable, "-m", "vprbench", "--help"],
}
PANDAS = "import sys, vprbench.cli as c; c.build_parser(); print('pandas' in sys.modules)"


def timed(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.rounds):
        for name, command in COMMANDS.items():
            times[name].append(timed(command))
    pandas = subprocess.run(
        [sys.executable, "-c", PANDAS], capture_output=True, text=True, check=True
    ).stdout.strip()
    print(f"load average {os.getloadavg()[0]:.2f}; {args.rounds} interleaved rounds")
    print("| command | median s | min s |")
    print("|:--|--:|--:|")
    for name, values in times.items():
        print(f"| `{name}` | {statistics.median(values):.3f} | {min(values):.3f} |")
    print(f"\nbuilding the parser imports pandas: {pandas}")


if __name__ == "__main__":
    main()
