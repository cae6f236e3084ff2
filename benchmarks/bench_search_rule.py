"""Where faiss and numpy cross, and the ``auto`` rule fitted to it (issue 30, point 1).

    python benchmarks/bench_search_rule.py sweep --out quiet.csv [--label quiet]
        [--sizes 1000,...] [--queries 1,2,...] [--rounds 7] [--threads 2]
    python benchmarks/bench_search_rule.py fit quiet.csv busy.csv ...
    python benchmarks/bench_search_rule.py compare base.csv other.csv ...
    python benchmarks/bench_search_rule.py cells quiet.csv,quiet-1e6.csv busy.csv ...

``sweep`` builds one exact index (vprbench.search.FlatIndex: the whole map, or one room of
a hierarchical map, which is the same index with the queries sent to that room as its
batch) per size and times, per query count, the shortlist and float64 re-rank with each
path forced (``faiss``, ``numpy``), ``auto``, and the bare baselines (faiss
``IndexFlatIP.search``, a numpy matmul + argpartition). The modes are interleaved over
``--rounds`` rounds, each round starting one mode later; each sample repeats its call
for about 50 ms. It prints ms per query (median, min) and writes one CSV row per cell.

``fit`` reads one or more sweeps (say one quiet, one with the other core busy) and scores
every rule of :func:`vprbench.search.faiss_batch`'s shape over a grid of its four
thresholds: a cell counts against a rule when the path it picks has a median above
1.1x the faster path's; ties go to the smaller excess (the sum of log(picked / faster)).
It prints the best rules and the one vprbench.search holds now; ``--stat min`` compares
the minima over the rounds instead of the medians.

``compare`` sets sweeps made under different settings (say OpenBLAS idle-thread timeouts)
side by side on the cells they share: per sweep, the geometric mean over the cells of
each path's median and of the faster path's, relative to the first sweep, and in how
many cells ``auto`` and the forced path it runs (the same code, in the same rounds)
differ by more than the bar, which is how finely the sweep resolves 1.1x.

``cells`` prints, per cell, the path the rule now picks and, per column (one sweep, or
several joined by commas, the first that has a cell giving it), both paths' medians and
the picked path's over the faster path's, above the bar in bold.
"""

from __future__ import annotations

# first, as in a run: vprbench sets numpy's BLAS idle-thread timeout before numpy loads
import vprbench

# isort: split

import argparse
import csv
import itertools
import os
import time
from pathlib import Path

import numpy as np

# run as a script, so its folder is on the path: the shared helpers of bench_search.py
from bench_search import K, numpy_topk, unit

from vprbench.search import FlatIndex, rerank_many

BAR = 1.1
FIELDS = ("label", "rows", "queries", "faiss_ms", "numpy_ms", "auto_ms", "faiss_min",
          "numpy_min", "bare_faiss_ms", "bare_numpy_ms", "load1", "auto_path")  # fmt: skip


def per_call(fn, budget: float = 0.05):
    """``fn`` repeated enough to take about ``budget`` seconds per sample (a 1-query call
    is too short to time alone); returns (callable, repeats)."""
    start = time.perf_counter()
    fn()
    reps = max(1, min(1000, int(budget / max(time.perf_counter() - start, 1e-6))))

    def run():
        for _ in range(reps):
            fn()

    return run, reps


def interleaved(fns: dict, rounds: int) -> dict:
    """Seconds of each ``fns[name]()`` over ``rounds`` rounds, the names interleaved in
    each round (so a change of load hits every mode alike)."""
    times: dict = {name: [] for name in fns}
    names = list(fns)
    for r in range(rounds):
        # each round starts one mode later: no mode always runs on the caches another warmed
        for name in names[r % len(names) :] + names[: r % len(names)]:
            start = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - start)
    return times


def sweep(args: argparse.Namespace) -> None:
    import faiss

    from vprbench.search import faiss_batch

    faiss.omp_set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    sizes = [int(v) for v in args.sizes.split(",")]
    counts = [int(v) for v in args.queries.split(",")]
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the start; faiss "
          f"threads {args.threads}; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
          f", OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}"
          f", OPENBLAS_THREAD_TIMEOUT={vprbench.blas_thread_timeout()}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; D = {args.dim}, k = {K}, "
          f"{args.rounds} interleaved rounds, ms per query (median, min)")  # fmt: skip
    print()
    print("| rows | queries | faiss path | numpy path | auto | auto picks | picked / faster "
          "| bare faiss search | bare numpy matmul |")  # fmt: skip
    print("|--:|--:|--:|--:|--:|---|--:|--:|--:|")
    out = []
    for size in sizes:
        base = unit(rng.standard_normal((size, args.dim), dtype=np.float32))
        with_faiss, with_numpy = FlatIndex(base, "faiss"), FlatIndex(base, "numpy")
        auto = FlatIndex(base, "auto")
        bare = faiss.IndexFlatIP(args.dim)
        bare.add(base)
        for n_q in counts:
            picks = rng.choice(size, n_q, replace=n_q > size)
            q = unit(base[picks] + rng.standard_normal((n_q, args.dim), dtype=np.float32) * 0.03)

            def ours(index, q=q):
                return lambda: rerank_many(q, index.shortlist(q, K), index.base, K)

            fns = {
                "faiss": ours(with_faiss),
                "numpy": ours(with_numpy),
                "auto": ours(auto),
                "bare_faiss": lambda q=q, index=bare: index.search(q, K),
                "bare_numpy": lambda q=q, b=base: numpy_topk(q, b, 256),
            }
            reps = {}
            for name in list(fns):
                fns[name], reps[name] = per_call(fns[name])
            times = interleaved(fns, args.rounds)
            ms = {n: [t * 1e3 / (reps[n] * n_q) for t in v] for n, v in times.items()}
            med = {n: float(np.median(v)) for n, v in ms.items()}
            pick = "faiss" if auto.backend == "auto" and faiss_batch(size, n_q) else "numpy"
            cell = {n: f"{med[n]:.4f} ({min(ms[n]):.4f})" for n in ms}
            ratio = med[pick] / min(med["faiss"], med["numpy"])
            print(f"| {size:,} | {n_q} | {cell['faiss']} | {cell['numpy']} | {cell['auto']} | "
                  f"{pick} | {ratio:.2f} | {cell['bare_faiss']} | {cell['bare_numpy']} |",
                  flush=True)  # fmt: skip
            out.append({
                "label": args.label, "rows": size, "queries": n_q,
                **{f"{n}_ms": f"{med[n]:.6g}" for n in med},
                "faiss_min": f"{min(ms['faiss']):.6g}", "numpy_min": f"{min(ms['numpy']):.6g}",
                "load1": f"{os.getloadavg()[0]:.2f}", "auto_path": pick,
            })  # fmt: skip
        bare.reset()  # frees its copy of the map before the next size
    if args.out:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, FIELDS)
            writer.writeheader()
            writer.writerows(out)
        print(f"\nwrote {len(out)} cells to {args.out}")


def rule(rows: int, queries: int, single: int, tiny: int, small: int, many: int) -> bool:
    """faiss_batch's shape: numpy under ``single`` queries and under ``tiny`` rows, and for
    ``many`` queries or more under ``small`` rows; faiss otherwise."""
    if queries < single or rows < tiny:
        return False
    return rows >= small or queries < many


def score(cells: list[dict], thresholds: tuple) -> tuple[int, float]:
    """(cells above the bar, excess) of one rule over the swept cells."""
    above, excess = 0, 0.0
    for c in cells:
        picked = c["faiss_ms"] if rule(c["rows"], c["queries"], *thresholds) else c["numpy_ms"]
        ratio = picked / min(c["faiss_ms"], c["numpy_ms"])
        above += ratio > BAR
        excess += float(np.log(ratio))
    return above, excess


def fit(args: argparse.Namespace) -> None:
    from vprbench import search

    cells = []
    for path in args.files:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                cells.append({
                    "label": row["label"] or Path(path).stem, "rows": int(row["rows"]),
                    "queries": int(row["queries"]),
                    "faiss_ms": float(row[f"faiss_{args.stat}"]),
                    "numpy_ms": float(row[f"numpy_{args.stat}"]),
                })  # fmt: skip
    sizes = sorted({c["rows"] for c in cells})
    counts = sorted({c["queries"] for c in cells})
    row_cuts = [*sizes, sizes[-1] + 1]  # a threshold above every size: that branch never fires
    query_cuts = [*counts, counts[-1] + 1]
    grid = [
        (q, t, sm, m)
        for q, t, sm, m in itertools.product(query_cuts, row_cuts, row_cuts, query_cuts)
        if t <= sm and q <= m
    ]
    ranked = sorted(grid, key=lambda t: score(cells, t))
    now = (search.FAISS_MIN_QUERIES, search.FAISS_MIN_ROWS, search.SMALL_INDEX_ROWS,
           search.SMALL_INDEX_NUMPY_QUERIES)  # fmt: skip
    labels = sorted({c["label"] for c in cells})
    stat = "median" if args.stat == "ms" else "min"
    print(
        f"{len(cells)} cells from {', '.join(labels)}; {len(grid)} rules scored; a cell "
        f"counts when the picked path's {stat} is above {BAR}x the faster path's"
    )
    print()
    print(
        "| rule | min queries | min rows | small rows | numpy from queries | cells above "
        f"{BAR}x | " + " | ".join(labels) + " | excess |"
    )
    print("|---|--:|--:|--:|--:|--:|" + "--:|" * len(labels) + "--:|")
    for name, t in [*((f"#{i + 1}", t) for i, t in enumerate(ranked[: args.top])),
                    ("vprbench.search now", now)]:  # fmt: skip
        above, excess = score(cells, t)
        per = [score([c for c in cells if c["label"] == lab], t)[0] for lab in labels]
        print(
            f"| {name} | {t[0]} | {t[1]:,} | {t[2]:,} | {t[3]} | {above} of {len(cells)} | "
            + " | ".join(str(p) for p in per)
            + f" | {excess:.2f} |"
        )
    print()
    print("the cells above the bar under the best rule (picked / faster):")
    for c in cells:
        picked = c["faiss_ms"] if rule(c["rows"], c["queries"], *ranked[0]) else c["numpy_ms"]
        ratio = picked / min(c["faiss_ms"], c["numpy_ms"])
        if ratio > BAR:
            print(
                f"  {c['label']}: {c['rows']:,} rows, {c['queries']} queries: {ratio:.2f} "
                f"(faiss {c['faiss_ms']:.4g}, numpy {c['numpy_ms']:.4g} ms)"
            )


def _cells(path: str) -> dict:
    with open(path, newline="") as f:
        return {(int(r["rows"]), int(r["queries"])): r for r in csv.DictReader(f)}


def compare(args: argparse.Namespace) -> None:
    from vprbench.search import faiss_batch

    sweeps = {path: _cells(path) for path in args.files}
    shared = sorted(set.intersection(*(set(c) for c in sweeps.values())))
    base = sweeps[args.files[0]]

    def geomean(cells: dict, of) -> float:
        return float(np.exp(np.mean([np.log(of(cells[k]) / of(base[k])) for k in shared])))

    def faster(c: dict) -> float:
        return min(float(c["faiss_ms"]), float(c["numpy_ms"]))

    print(f"{len(shared)} cells in every sweep; geometric means relative to {args.files[0]}")
    print()
    print("| sweep | faiss path | numpy path | faster path | auto vs its own path above "
          f"{BAR}x |")  # fmt: skip
    print("|---|--:|--:|--:|--:|")
    for path, cells in sweeps.items():
        apart = 0
        for k in shared:
            # the path auto ran when the sweep was made (sweeps without it: the rule now)
            path = cells[k].get("auto_path") or ("faiss" if faiss_batch(*k) else "numpy")
            own = float(cells[k][f"{path}_ms"])
            ratio = float(cells[k]["auto_ms"]) / own
            apart += max(ratio, 1 / ratio) > BAR
        print(
            f"| {Path(path).stem} | {geomean(cells, lambda c: float(c['faiss_ms'])):.2f} | "
            f"{geomean(cells, lambda c: float(c['numpy_ms'])):.2f} | "
            f"{geomean(cells, faster):.2f} | {apart} of {len(shared)} |"
        )


def cells(args: argparse.Namespace) -> None:
    from vprbench.search import faiss_batch

    columns = []
    for spec in args.columns:
        joined: dict = {}
        for path in reversed(spec.split(",")):  # the first file named wins a cell
            joined.update(_cells(path))
        columns.append(joined)
    for key in sorted(set().union(*columns)):
        pick = "faiss" if faiss_batch(*key) else "numpy"
        parts = []
        for column in columns:
            if key not in column:
                parts += ["", ""]
                continue
            faiss_ms, numpy_ms = float(column[key]["faiss_ms"]), float(column[key]["numpy_ms"])
            ratio = (faiss_ms if pick == "faiss" else numpy_ms) / min(faiss_ms, numpy_ms)
            parts += [f"{faiss_ms:.3g} / {numpy_ms:.3g}",
                      f"**{ratio:.2f}**" if ratio > BAR else f"{ratio:.2f}"]  # fmt: skip
        print(f"| {key[0]:,} | {key[1]} | {pick} | " + " | ".join(parts) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sweep", help="time both paths over sizes x query counts")
    s.add_argument("--sizes", default="1000,3000,10000,20000,30000,50000,100000,300000")
    s.add_argument("--queries", default="1,2,3,5,8,12,20,50,200,1000")
    s.add_argument("--dim", type=int, default=512)
    s.add_argument("--rounds", type=int, default=7)
    s.add_argument("--threads", type=int, default=2, help="faiss OpenMP threads")
    s.add_argument("--label", default="", help="names this sweep in the fit (quiet, busy...)")
    s.add_argument("--out", help="CSV of the cells, for fit")
    f = sub.add_parser("fit", help="score auto's rule over the grid on one or more sweeps")
    f.add_argument("files", nargs="+")
    f.add_argument("--top", type=int, default=8)
    f.add_argument(
        "--stat", choices=("ms", "min"), default="ms",
        help="compare the paths' medians (ms, the bar) or their minima over the rounds",
    )  # fmt: skip
    c = sub.add_parser("compare", help="sweeps under different settings, side by side")
    c.add_argument("files", nargs="+")
    t = sub.add_parser("cells", help="per cell, the rule's pick against the faster path")
    t.add_argument("columns", nargs="+", help="one sweep per column, or several joined by ,")
    args = parser.parse_args()
    {"sweep": sweep, "fit": fit, "compare": compare, "cells": cells}[args.command](args)


if __name__ == "__main__":
    main()
