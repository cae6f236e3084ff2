"""Why the courtyard's night is hard for the untrained CNN: each night factor alone.

    python benchmarks/bench_courtyard_night.py [--size 64x256] [--env synth-courtyard]

Localizes the courtyard's night queries (single-step, error < 0.5 m, untrained
efficientnet-lite0, as ``bench_world_profile.py`` does) rendered under variants of the
lighting. Each variant renders the same positions, headings and movable objects; only
the condition changes.

1. Against the day map: the night as rendered, the day's lighting (the night sequence's
   own difficulty), then the day's lighting with one of the night's factors at a time:
   no sun, the dark sky, the lit windows (the night flag with the lamps off: lit facade
   windows and the night sky's colours at the day's brightness), the lamp posts and the
   night's ambient light in place of the sun, the night's white balance, its sensor noise.
2. Against a map rendered without sun (an overcast day, ambient 1.2): the day queries,
   the night queries with that overcast light, then with only what every outdoor night
   changes (a dark sky, and facade glass that no longer mirrors a bright one; then the
   lit windows too, lamp posts off), and the night as rendered: whether the night is
   hard only because the map's shadows are missing from it, and how close any night
   with a dark sky can come to the day.

Each variant's difference from the first variant of its block (the day's lighting, the
overcast light) comes with a paired bootstrap 95% interval: the same queries, resampled
together. Also prints how far the day queries' estimates miss (near misses or aliasing).
"""

from __future__ import annotations

import argparse
import dataclasses
from contextlib import contextmanager

import numpy as np

import vprbench.world.world as world_module
from vprbench.describe import build_describer, describe_images
from vprbench.localize import localize_global
from vprbench.stats import paired_bootstrap_diff_ci
from vprbench.world import get_world
from vprbench.world.conditions import CONDITIONS, OUTDOOR_NIGHT, Condition, condition_for

DAY = CONDITIONS["day"]
NIGHT = OUTDOOR_NIGHT
AS_DAY = dataclasses.replace(DAY, name="night")
#: the day without its sun; ambient 1.2 keeps the frame about as bright before exposure
OVERCAST = dataclasses.replace(DAY, sun=0.0, ambient=1.2)
FACTORS: dict[str, Condition] = {
    "night (as rendered)": NIGHT,
    "day's lighting": AS_DAY,
    "  + no sun": dataclasses.replace(AS_DAY, sun=0.0, ambient=1.2),
    "  + dark sky": dataclasses.replace(AS_DAY, sky=NIGHT.sky),
    "  + lit windows": dataclasses.replace(AS_DAY, night=True),
    "  + lamp posts, night ambient": dataclasses.replace(
        AS_DAY,
        night=True,
        sun=0.0,
        ambient=NIGHT.ambient,
        sky_color=NIGHT.sky_color,
        lamp_power=NIGHT.lamp_power,
        lamp_color=NIGHT.lamp_color,
    ),
    "  + night white balance": dataclasses.replace(AS_DAY, white_balance=NIGHT.white_balance),
    "  + night sensor noise": dataclasses.replace(AS_DAY, noise=NIGHT.noise),
}

AS_OVERCAST = dataclasses.replace(OVERCAST, name="night")
#: against the overcast map: the two changes no outdoor night can leave out. The facade
#: glass mirrors the sky (its radiance is ``sky * view``), so the sky and the glass darken
#: one at a time, then together, then with the night's lit windows and its sky's colours
#: (lamp posts off, the day's ambient light, white balance and noise)
OVERCAST_FACTORS: dict[str, Condition] = {
    "overcast": AS_OVERCAST,
    "  + dark sky, glass as by day": dataclasses.replace(
        AS_OVERCAST, sky=NIGHT.sky, view=DAY.sky / NIGHT.sky
    ),
    "  + dark glass, sky as by day": dataclasses.replace(AS_OVERCAST, view=NIGHT.sky / DAY.sky),
    "  + dark sky and glass": dataclasses.replace(AS_OVERCAST, sky=NIGHT.sky),
    "  + lit windows, night sky": dataclasses.replace(AS_OVERCAST, sky=NIGHT.sky, night=True),
    "night (as rendered)": NIGHT,
}


@contextmanager
def lit_as(day: Condition, night: Condition):
    """Render every outdoor image under ``day`` or ``night`` (the world looks them up here)."""
    original = world_module.condition_for

    def lookup(name: str, outdoor: bool) -> Condition:
        if outdoor and name in ("day", "night"):
            return day if name == "day" else night
        return condition_for(name, outdoor)

    world_module.condition_for = lookup
    try:
        yield
    finally:
        world_module.condition_for = original


#: success radius (m), as bench_world_profile.py and the paper's Sec. 4.2 use
SUCCESS_M = 0.5


def hits(desc, ref, map_xy, truth_xy, d=SUCCESS_M) -> tuple[float, np.ndarray]:
    est = localize_global(desc, ref, map_xy, k=1).table[["x_est", "y_est"]].to_numpy(float)
    err = np.hypot(*(est - truth_xy).T)
    return float(100.0 * np.mean(err < d)), err


class Bench:
    def __init__(self, env: str, size: tuple[int, int]) -> None:
        self.env, self.params = env, {"height": size[0], "width": size[1]}
        self.table = get_world(env, self.params).records()
        self.cnn = build_describer("efficientnet-lite0")
        self._maps: dict[Condition, np.ndarray] = {}

    def rows(self, role: str, cond: str | None = None):
        t = self.table
        return t[(t["role"] == role) & ((t["condition"] == cond) if cond else True)]

    def describe(self, day: Condition, night: Condition, keys: list[str]) -> np.ndarray:
        with lit_as(day, night):  # a fresh world: a world bakes each condition once
            world = get_world(self.env, self.params)
            return describe_images(self.cnn, world.render_many(keys))

    def map_descriptors(self, map_day: Condition) -> np.ndarray:
        """The map described once per map lighting (the map is all day images)."""
        if map_day not in self._maps:
            keys = list(self.rows("map")["key"])
            self._maps[map_day] = self.describe(map_day, map_day, keys)
        return self._maps[map_day]

    def recall(self, map_day: Condition, day: Condition, night: Condition, cond: str):
        maps, queries = self.rows("map"), self.rows("query", cond)
        ref = self.map_descriptors(map_day)
        desc = self.describe(day, night, list(queries["key"]))
        truth = queries[["x", "y"]].to_numpy(float)
        recall, err = hits(desc, ref, maps[["x", "y"]].to_numpy(float), truth)
        return recall, err, len(queries)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="synth-courtyard")
    parser.add_argument("--size", default="64x256")
    args = parser.parse_args()
    bench = Bench(args.env, tuple(map(int, args.size.split("x"))))
    print(f"{args.env} at {args.size}: Recall@1 (%) of the queries, untrained CNN")
    print("against the day map:")
    recall, err, n = bench.recall(DAY, DAY, NIGHT, "day")
    print(f"  day queries, {'day (as rendered)':<32} {recall:6.1f}  (n={n})")
    edges = [SUCCESS_M, 1.0, 2.0, 5.0, np.inf]
    counts = np.histogram(err[err >= SUCCESS_M], edges)[0]
    bins = ", ".join(
        f"{a:g}-{b:g} m: {c}" for a, b, c in zip(edges, edges[1:], counts, strict=False)
    )
    print(f"    day misses by error: {bins}")
    print_factors(bench, DAY, FACTORS, "day's lighting")
    print("against a map without sun (overcast, ambient 1.2):")
    recall, _, n = bench.recall(OVERCAST, OVERCAST, NIGHT, "day")
    print(f"  day queries, {'overcast':<32} {recall:6.1f}  (n={n})")
    print_factors(bench, OVERCAST, OVERCAST_FACTORS, "overcast")


def print_factors(bench: Bench, map_day: Condition, factors: dict, reference: str) -> None:
    """Each night variant's Recall@1, and its paired difference from ``reference``'s."""
    results = {label: bench.recall(map_day, map_day, factors[label], "night") for label in factors}
    base = results[reference][1] < SUCCESS_M
    for label, (recall, err, n) in results.items():
        line = f"  night queries, {label:<30} {recall:6.1f}  (n={n})"
        if label != reference:
            lo, hi = paired_bootstrap_diff_ci(base, err < SUCCESS_M, n_boot=10000)
            delta = 100.0 * ((err < SUCCESS_M).mean() - base.mean())
            line += f"  {delta:+6.1f} vs {reference} (95%: {lo:+.1f} to {hi:+.1f})"
        print(line)


if __name__ == "__main__":
    main()
