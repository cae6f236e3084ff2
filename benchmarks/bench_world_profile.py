"""Difficulty profile of the synthetic worlds: single-step Recall@1 per condition.

    python benchmarks/bench_world_profile.py [--envs synth-office-a ...] [--describers raw ...]
        [--stride 1] [--d 0.5] [--size 128 512] [--cache DIR]

For every environment, renders its map (the first condition) and one query sequence per
condition at the quickstart's size, describes them with each describer (untrained) and
localizes every query by its nearest map image over the whole map (single-step, the
paper's baseline setting). A query counts when its error is strictly below ``d``, the
paper's rule ("at a distance lower than 0.5 m"). The paper's untrained FR-A baseline is
printed beside synth-office-a, which mirrors FR-A; the paper gives the other COLD
environments' baselines only as a figure. ``--stride k`` scores every k-th query (quick
iterations); the map is always complete.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vprbench.describe import build_describer, describe_images
from vprbench.localize import localize_global
from vprbench.world import ENVIRONMENTS, get_world

#: the paper's Table 5 baseline (single-step, no fine-tuning) on COLD FR-A, Recall@1 (%)
PAPER_FR_A = {"cloudy": 92.22, "night": 93.02, "sunny": 81.41}
#: which paper environment each synthetic one mirrors (only FR-A has numbers in the paper)
PAPER_ROWS = {"synth-office-a": ("paper FR-A baseline", PAPER_FR_A)}
DESCRIBERS = ["raw", "fourier", "hog", "efficientnet-lite0"]


def recall_at_1(query_xy: np.ndarray, est_xy: np.ndarray, d: float) -> float:
    """Share (%) of queries whose estimate lies strictly closer than ``d`` to the truth."""
    err = np.hypot(*(est_xy - query_xy).T)
    return float(100.0 * np.mean(err < d)) if len(err) else float("nan")


def profile(
    env: str,
    describers: list[str],
    d: float,
    size: tuple[int, int],
    stride: int,
    cache: Path | None,
) -> tuple[list[str], dict[str, dict[str, float]], dict[str, int], float]:
    """(conditions, {describer: {condition: R@1}}, queries per condition, seconds)."""
    start = time.perf_counter()
    world = get_world(env, {"height": size[0], "width": size[1]})
    table = world.records()
    conditions = list(world.spec.conditions)
    maps = table[table["role"] == "map"]
    queries = {
        c: table[(table["role"] == "query") & (table["condition"] == c)].iloc[::stride]
        for c in conditions
    }
    map_images = world.render_many(list(maps["key"]), cache_dir=cache)
    query_images = {
        c: world.render_many(list(q["key"]), cache_dir=cache) for c, q in queries.items()
    }
    map_xy = maps[["x", "y"]].to_numpy(np.float64)
    out: dict[str, dict[str, float]] = {}
    for name in describers:
        describer = build_describer(name)
        ref = describe_images(describer, map_images)
        out[name] = {}
        for c in conditions:
            pred = localize_global(describe_images(describer, query_images[c]), ref, map_xy, k=1)
            est = pred.table[["x_est", "y_est"]].to_numpy(np.float64)
            out[name][c] = recall_at_1(queries[c][["x", "y"]].to_numpy(np.float64), est, d)
    counts = {c: len(q) for c, q in queries.items()}
    return conditions, out, counts, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="*", default=ENVIRONMENTS.names())
    parser.add_argument("--describers", nargs="*", default=DESCRIBERS)
    parser.add_argument("--d", type=float, default=0.5, help="success radius (m), error < d")
    parser.add_argument("--size", type=int, nargs=2, default=(128, 512), metavar=("H", "W"))
    parser.add_argument("--stride", type=int, default=1, help="score every k-th query")
    parser.add_argument("--cache", type=Path, default=None, help="render cache directory")
    args = parser.parse_args()
    print(
        f"single-step Recall@1 (%), error < {args.d} m, {args.size[0]}x{args.size[1]}, "
        "untrained describers; map = first condition\n"
    )
    for env in args.envs:
        conds, scores, counts, secs = profile(
            env, args.describers, args.d, tuple(args.size), args.stride, args.cache
        )
        sizes = " / ".join(f"{counts[c]}" for c in conds)
        print(f"{env} (queries {sizes}; {secs:.0f} s)")
        head = f"| {'describer':<22} | " + " | ".join(f"{c:>7}" for c in conds) + " |    avg |"
        print(head)
        print("|:" + "-" * 23 + "|" + "".join("-" * 8 + ":|" for _ in conds) + "-------:|")
        rows = list(scores.items())
        if env in PAPER_ROWS:
            label, paper = PAPER_ROWS[env]
            rows.append((label, {c: paper.get(c, float("nan")) for c in conds}))
        for name, row in rows:
            vals = [row[c] for c in conds]
            cells = " | ".join(f"{v:7.2f}" for v in vals)
            print(f"| {name:<22} | {cells} | {np.nanmean(vals):6.2f} |")
        print()


if __name__ == "__main__":
    main()
