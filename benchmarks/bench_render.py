"""Render throughput of the synthetic world on one CPU core.

    python benchmarks/bench_render.py [--n 200] [--envs synth-office-a synth-courtyard]

Prints panoramas per second (wall clock, one thread) at 128x512 and 64x256, after the
one-off setup (painting and lighting the world), which is reported separately. Images
are rendered with sensor noise, exactly as ``World.render`` produces them for the cache.
"""

from __future__ import annotations

import os

# one core: set before numpy / OpenCV start their thread pools
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402

from vprbench.world import ENVIRONMENTS, get_world  # noqa: E402

RESOLUTIONS = [(128, 512), (64, 256)]


def bench(env: str, height: int, width: int, n: int) -> tuple[float, float, int]:
    """(setup seconds, panoramas per second, images timed) for one environment/resolution."""
    start = time.perf_counter()
    world = get_world(env, {"height": height, "width": width})
    table = world.records()
    for sequence in table["sequence"].unique():  # build every sequence's scene once
        world.render(table.loc[table["sequence"] == sequence, "key"].iloc[0])
    setup = time.perf_counter() - start
    step = max(1, len(table) // n)
    keys = list(table["key"].iloc[::step][:n])
    start = time.perf_counter()
    for key in keys:
        world.render(key)
    return setup, len(keys) / (time.perf_counter() - start), len(keys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="images timed per cell")
    parser.add_argument("--envs", nargs="*", default=ENVIRONMENTS.names())
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"{'environment':18s} {'resolution':>10s} {'setup (s)':>10s} {'panoramas/s':>12s}")
    for env in args.envs:
        for height, width in RESOLUTIONS:
            setup, rate, count = bench(env, height, width, args.n)
            print(f"{env:18s} {f'{height}x{width}':>10s} {setup:10.1f} {rate:12.1f}  (n={count})")


if __name__ == "__main__":
    main()
