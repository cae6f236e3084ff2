"""Validation time against protocol size: it must grow linearly with the describers.

Prints a table of ``parse_protocol`` seconds (schema, plug-in imports, conf checks, the
run matrix) for protocols of n distinct ``raw`` describers, and the time per describer.

    python benchmarks/bench_validate.py [n ...]
"""

from __future__ import annotations

import sys
import time

from vprbench.validate import parse_protocol


def protocol(n: int) -> dict:
    describers = [{"name": "raw", "conf": {"size": [4, 4 + i]}} for i in range(n)]
    return {"name": "bench", "describers": describers, "outputs": {"plots": False}}


def main(sizes: list[int]) -> None:
    parse_protocol(protocol(1))  # imports and registries warm
    print(f"{'describers':>10}  {'seconds':>8}  {'ms / describer':>14}")
    for n in sizes:
        raw = protocol(n)
        start = time.perf_counter()
        parse_protocol(raw)
        seconds = time.perf_counter() - start
        print(f"{n:>10}  {seconds:>8.3f}  {seconds / n * 1e3:>14.3f}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [100, 200, 400, 800, 1600])
