"""Difficulty profile of the synthetic worlds: single-step Recall@1 and room accuracy.

    python benchmarks/bench_world_profile.py [--envs synth-office-a ...] [--describers raw ...]
        [--stride 1] [--d 0.5] [--sizes 64x256 128x512] [--cache DIR]

For every environment and size, renders its map (the first condition) and one query
sequence per condition, describes them with each describer (untrained) and localizes every
query by its nearest map image over the whole map (single-step, the paper's baseline
setting). A query counts when its error is strictly below ``d``, the paper's rule ("at a
distance lower than 0.5 m"). Room accuracy is the coarse stage's: the room of the nearest
room representative (one map image per room, the one nearest the room's centre, as the
hierarchical localizer picks it), overall and per room, for the CNN describer. The paper's
untrained FR-A baseline is printed beside synth-office-a, which mirrors FR-A. Each
environment ends with its calibration bands (issues 11 and 24) and whether they hold,
each of the CNN's with a 95% interval (Wilson's for a rate, Newcombe's for the difference
of two conditions' rates): a miss whose interval reaches the band is inside the sampling
error of that many queries.
``--stride k`` scores every k-th query (quick iterations); the map is always complete.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from vprbench.data import representatives
from vprbench.describe import build_describer, describe_images
from vprbench.localize import descriptor_distances, localize_global
from vprbench.world import ENVIRONMENTS, get_world

#: the paper's Table 5 baseline (single-step, no fine-tuning) on COLD FR-A, Recall@1 (%)
PAPER_FR_A = {"cloudy": 92.22, "night": 93.02, "sunny": 81.41}
#: which paper environment each synthetic one mirrors (only FR-A has numbers in the paper)
PAPER_ROWS = {"synth-office-a": ("paper FR-A baseline", PAPER_FR_A)}
DESCRIBERS = ["raw", "fourier", "hog", "efficientnet-lite0"]
CNN = "efficientnet-lite0"
HANDCRAFTED = ("raw", "fourier", "hog")
SIZES = ("64x256", "128x512")
#: bands of the untrained CNN (issue 24): the map condition's Recall@1, night's and
#: sunny's distance below it, the weakest room's accuracy; the handcrafted describers
#: lose, on average over them and the other conditions, MARGIN points more than the CNN,
#: and none of them loses less than the CNN
MAP_BAND = (85.0, 96.0)
NIGHT_GAP = 4.0
SUNNY_DROP = (6.0, 15.0)
ROOM_FLOOR = 50.0
MARGIN = 5.0


@dataclass
class Profile:
    """One environment at one size: Recall@1 and room accuracy per describer and condition."""

    env: str
    size: tuple[int, int]
    conditions: list[str]
    recall: dict[str, dict[str, float]]
    counts: dict[str, int]
    room: dict[str, dict[str, float]] = field(default_factory=dict)  # describer -> cond -> %
    per_room: dict[str, dict[str, float]] = field(default_factory=dict)  # CNN: cond -> room -> %
    room_counts: dict[str, dict[str, int]] = field(default_factory=dict)  # cond -> room -> n
    seconds: float = 0.0


def recall_at_1(query_xy: np.ndarray, est_xy: np.ndarray, d: float) -> float:
    """Share (%) of queries whose estimate lies strictly closer than ``d`` to the truth."""
    err = np.hypot(*(est_xy - query_xy).T)
    return float(100.0 * np.mean(err < d)) if len(err) else float("nan")


def room_hits(query: np.ndarray, rep: np.ndarray, rep_rooms: np.ndarray, truth: np.ndarray):
    """Per query, whether its nearest representative (descriptor distance) is its room's."""
    nearest = np.argmin(descriptor_distances(query, rep), axis=1)
    return rep_rooms[nearest] == truth


def profile(
    env: str,
    describers: list[str],
    d: float,
    size: tuple[int, int],
    stride: int,
    cache: Path | None,
    params: dict | None = None,
) -> Profile:
    """Render, describe and score one environment at one size (see the module doc)."""
    start = time.perf_counter()
    world = get_world(env, {**(params or {}), "height": size[0], "width": size[1]})
    table = world.records()
    conditions = list(world.spec.conditions)
    maps = table[table["role"] == "map"].reset_index(drop=True)
    queries = {
        c: table[(table["role"] == "query") & (table["condition"] == c)].iloc[::stride]
        for c in conditions
    }
    map_images = world.render_many(list(maps["key"]), cache_dir=cache)
    query_images = {
        c: world.render_many(list(q["key"]), cache_dir=cache) for c, q in queries.items()
    }
    map_xy = maps[["x", "y"]].to_numpy(np.float64)
    reps = None
    if world.rooms:
        reps = representatives(maps, {r.name: tuple(r.center) for r in world.rooms})
    out = Profile(env, size, conditions, {}, {c: len(q) for c, q in queries.items()})
    for name in describers:
        describer = build_describer(name)
        ref = describe_images(describer, map_images)
        out.recall[name], out.room[name] = {}, {}
        for c in conditions:
            desc = describe_images(describer, query_images[c])
            pred = localize_global(desc, ref, map_xy, k=1)
            est = pred.table[["x_est", "y_est"]].to_numpy(np.float64)
            out.recall[name][c] = recall_at_1(queries[c][["x", "y"]].to_numpy(np.float64), est, d)
            if reps is None:
                continue
            truth = queries[c]["room"].to_numpy()
            hits = room_hits(desc, ref[reps.index.to_numpy()], reps["room"].to_numpy(), truth)
            out.room[name][c] = float(100.0 * hits.mean())
            if name == CNN:
                out.per_room[c] = {
                    r: float(100.0 * hits[truth == r].mean()) for r in sorted(set(truth))
                }
                out.room_counts[c] = {r: int((truth == r).sum()) for r in sorted(set(truth))}
    out.seconds = time.perf_counter() - start
    return out


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval (%) of a rate of ``k`` in ``n``."""
    ci = binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    return 100.0 * float(ci.low), 100.0 * float(ci.high)


def newcombe(k1: int, n1: int, k2: int, n2: int, level: float = 0.95) -> tuple[float, float]:
    """Newcombe's hybrid score interval (%) of ``k1/n1 - k2/n2``, independent samples
    (his method 10: the two rates' Wilson intervals combined)."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = (v / 100.0 for v in wilson(k1, n1, level))
    l2, u2 = (v / 100.0 for v in wilson(k2, n2, level))
    d = p1 - p2
    lo = d - np.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    hi = d + np.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return 100.0 * float(lo), 100.0 * float(hi)


def _hits(rate: float, n: int) -> int:
    return round(rate * n / 100.0)


def _interval(ci: tuple[float, float] | None, band: tuple[float, float], met: bool) -> str:
    """The interval, and for a miss whether it reaches the band (inside sampling error)."""
    if ci is None:  # query counts unknown
        return ""
    text = f" (95%: {ci[0]:.1f} to {ci[1]:.1f})"
    if not met and ci[1] >= band[0] and ci[0] <= band[1]:
        text += ", inside the sampling error"
    return text


def check_bands(p: Profile) -> list[tuple[str, bool]]:
    """(band, met) of one profile; the CNN's bands need the CNN among the describers."""
    if CNN not in p.recall:
        return []
    cnn = p.recall[CNN]
    base = p.conditions[0]
    n0 = p.counts.get(base, 0)
    k0 = _hits(cnn[base], n0)
    met = MAP_BAND[0] <= cnn[base] <= MAP_BAND[1]
    ci = _interval(wilson(k0, n0) if n0 else None, MAP_BAND, met)
    out = [(f"{base} {cnn[base]:.1f} in {MAP_BAND[0]:g}-{MAP_BAND[1]:g}{ci}", met)]
    for c in p.conditions[1:]:
        drop = cnn[base] - cnn[c]
        n = p.counts.get(c, 0)
        diff = newcombe(k0, n0, _hits(cnn[c], n), n) if n0 and n else None
        if c == "sunny":
            met = SUNNY_DROP[0] <= drop <= SUNNY_DROP[1]
            ci = _interval(diff, SUNNY_DROP, met)
            text = f"sunny {drop:.1f} below, {SUNNY_DROP[0]:g}-{SUNNY_DROP[1]:g}{ci}"
        else:
            met = abs(drop) <= NIGHT_GAP
            ci = _interval(diff, (-NIGHT_GAP, NIGHT_GAP), met)
            text = f"{c} within {NIGHT_GAP:g} ({drop:+.1f} below){ci}"
        out.append((text, met))
    others = p.conditions[1:]
    cnn_loss = float(np.mean([cnn[base] - cnn[c] for c in others])) if others else 0.0
    losses = {
        name: float(np.mean([p.recall[name][base] - p.recall[name][c] for c in others]))
        for name in HANDCRAFTED
        if name in p.recall and others
    }
    if losses:
        mean = float(np.mean(list(losses.values())))
        out.append(
            (
                f"handcrafted lose {mean:.1f} on average vs CNN {cnn_loss:.1f} (+{MARGIN:g})",
                mean >= cnn_loss + MARGIN,
            )
        )
        worst = min(losses, key=losses.get)
        out.append(
            (
                f"each loses at least the CNN's: least {worst} {losses[worst]:.1f}",
                losses[worst] >= cnn_loss,
            )
        )
    if p.per_room:
        worst = min((v, r, c) for c, rooms in p.per_room.items() for r, v in rooms.items())
        met = worst[0] >= ROOM_FLOOR
        n = p.room_counts.get(worst[2], {}).get(worst[1])
        rate = wilson(_hits(worst[0], n), n) if n else None
        ci = _interval(rate, (ROOM_FLOOR, 100.0), met)
        out.append(
            (f"weakest room {worst[1]} ({worst[2]}) {worst[0]:.1f} >= {ROOM_FLOOR:g}{ci}", met)
        )
    return out


def print_profile(p: Profile) -> None:
    conds = p.conditions
    sizes = " / ".join(f"{p.counts[c]}" for c in conds)
    print(f"{p.env} at {p.size[0]}x{p.size[1]} (queries {sizes}; {p.seconds:.0f} s)")
    head = f"| {'Recall@1':<22} | " + " | ".join(f"{c:>7}" for c in conds) + " |    avg |"
    rule = "|:" + "-" * 23 + "|" + "".join("-" * 8 + ":|" for _ in conds) + "-------:|"
    print(head)
    print(rule)
    rows = list(p.recall.items())
    if p.env in PAPER_ROWS:
        label, paper = PAPER_ROWS[p.env]
        rows.append((label, {c: paper.get(c, float("nan")) for c in conds}))
    for name, row in rows:
        vals = [row[c] for c in conds]
        cells = " | ".join(f"{v:7.2f}" for v in vals)
        print(f"| {name:<22} | {cells} | {np.nanmean(vals):6.2f} |")
    if p.per_room:
        print()
        print(head.replace("Recall@1     ", "room accuracy").replace("   avg", "   min"))
        print(rule)
        for name, row in p.room.items():
            vals = [row[c] for c in conds]
            print(f"| {name:<22} | " + " | ".join(f"{v:7.2f}" for v in vals) + " |        |")
        for room in p.per_room[conds[0]]:
            vals = [p.per_room[c].get(room, float("nan")) for c in conds]
            cells = " | ".join(f"{v:7.2f}" for v in vals)
            print(f"| {'  ' + room:<22} | {cells} | {np.nanmin(vals):6.2f} |")  # the CNN's
    print()
    for band, met in check_bands(p):
        print(f"  [{'ok' if met else 'MISSED'}] {band}")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="*", default=ENVIRONMENTS.names())
    parser.add_argument("--describers", nargs="*", default=DESCRIBERS)
    parser.add_argument("--d", type=float, default=0.5, help="success radius (m), error < d")
    parser.add_argument("--sizes", nargs="*", default=list(SIZES), help="HxW, e.g. 64x256")
    parser.add_argument("--stride", type=int, default=1, help="score every k-th query")
    parser.add_argument("--cache", type=Path, default=None, help="render cache directory")
    args = parser.parse_args()
    print(
        f"single-step Recall@1 (%), error < {args.d} m, and room accuracy (%) through one "
        "representative per room; untrained describers; map = first condition\n"
    )
    missed = 0
    for size in args.sizes:
        h, w = (int(v) for v in size.lower().split("x"))
        for env in args.envs:
            p = profile(env, args.describers, args.d, (h, w), args.stride, args.cache)
            print_profile(p)
            missed += sum(not met for _, met in check_bands(p))
    print(f"bands missed: {missed}")


if __name__ == "__main__":
    main()
