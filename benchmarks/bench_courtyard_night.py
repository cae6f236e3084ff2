"""Why the courtyard's night is hard for the untrained CNN: night queries under other light.

    python benchmarks/bench_courtyard_night.py [--size 64x256] [--env synth-courtyard]

Localizes the courtyard's night queries (single-step, error < 0.5 m, untrained
efficientnet-lite0 against the day map, as ``bench_world_profile.py`` does) with the
night sequence rendered under variants of the lighting: the real night, the day's
lighting, the day's sun under a dark sky, the day's sky without its sun, and the night
with sensor noise as low as the day's. Each variant renders the same positions, headings
and movable objects; only the condition changes. Also prints how far the day queries'
estimates miss (near misses or aliasing).
"""

from __future__ import annotations

import argparse
import dataclasses
from contextlib import contextmanager

import numpy as np

import vprbench.world.world as world_module
from vprbench.describe import build_describer, describe_images
from vprbench.localize import localize_global
from vprbench.world import get_world
from vprbench.world.conditions import CONDITIONS, OUTDOOR_NIGHT, Condition, condition_for

DAY = CONDITIONS["day"]
VARIANTS: dict[str, Condition] = {
    "night (as rendered)": OUTDOOR_NIGHT,
    "day's lighting": dataclasses.replace(DAY, name="night"),
    "day's sun, dark sky": dataclasses.replace(DAY, name="night", sky=OUTDOOR_NIGHT.sky),
    "day's sky, no sun": dataclasses.replace(DAY, name="night", sun=0.0, ambient=1.2),
    "night, day's sensor noise": dataclasses.replace(OUTDOOR_NIGHT, noise=DAY.noise),
}


@contextmanager
def night_as(cond: Condition):
    """Render every outdoor night image under ``cond`` (the world looks conditions up here)."""
    original = world_module.condition_for

    def lookup(name: str, outdoor: bool) -> Condition:
        return cond if (outdoor and name == "night") else condition_for(name, outdoor)

    world_module.condition_for = lookup
    try:
        yield
    finally:
        world_module.condition_for = original


def hits(desc, ref, map_xy, truth_xy, d=0.5) -> tuple[float, np.ndarray]:
    est = localize_global(desc, ref, map_xy, k=1).table[["x_est", "y_est"]].to_numpy(float)
    err = np.hypot(*(est - truth_xy).T)
    return float(100.0 * np.mean(err < d)), err


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="synth-courtyard")
    parser.add_argument("--size", default="64x256")
    args = parser.parse_args()
    h, w = map(int, args.size.split("x"))
    world = get_world(args.env, {"height": h, "width": w})
    table = world.records()
    maps = table[table["role"] == "map"]
    cnn = build_describer("efficientnet-lite0")
    ref = describe_images(cnn, world.render_many(list(maps["key"])))
    map_xy = maps[["x", "y"]].to_numpy(float)
    print(f"{args.env} at {args.size}: Recall@1 (%) of the queries against the day map")
    for cond in ("day", "night"):
        queries = table[(table["role"] == "query") & (table["condition"] == cond)]
        truth = queries[["x", "y"]].to_numpy(float)
        variants = VARIANTS if cond == "night" else {"day (as rendered)": DAY}
        for label, variant in variants.items():
            with night_as(variant):  # a fresh world: a world bakes each condition once
                fresh = get_world(args.env, {"height": h, "width": w})
                desc = describe_images(cnn, fresh.render_many(list(queries["key"])))
            recall, err = hits(desc, ref, map_xy, truth)
            print(f"  {cond} queries, {label:<28} {recall:6.1f}  (n={len(queries)})")
            if cond == "day":
                edges = [0.5, 1.0, 2.0, 5.0, np.inf]
                counts = np.histogram(err[err >= 0.5], edges)[0]
                bins = ", ".join(
                    f"{a:g}-{b:g} m: {n}" for a, b, n in zip(edges, edges[1:], counts, strict=False)
                )
                print(f"    day misses by error: {bins}")


if __name__ == "__main__":
    main()
