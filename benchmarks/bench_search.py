"""Search cost against map size: vprbench's batched exact search vs numpy and faiss.

    python benchmarks/bench_search.py [--sizes 1000,10000,100000,1000000] [--dim 512]
                                      [--queries 1000] [--rooms 16] [--threads 2]
                                      [--no-approx] [--hnsw-max 100000]

Random unit descriptors (D = ``--dim``), queries are noisy copies of map rows (so each
has near neighbours, like a real query), k = 5. Per map size it times, for all queries
at once:

- ``vprbench global`` / ``vprbench hierarchical``: vprbench.localize with the faiss and
  the numpy backend and ``auto`` (what a run uses: it picks per batch by the index's
  rows and the batch's queries, ``vprbench.search.faiss_batch``; the ratio table's last
  column; float32 batches, float64 re-rank of the shortlist), index build included;
  ``index prebuilt``: the same search on a built index (``FlatIndex``, or ``RoomIndex``
  through ``search_hierarchical``: what a run's ``search_ms`` times);
- ``faiss flat``: faiss ``IndexFlatIP.search`` of the same queries (no re-rank) and, for
  the hierarchical rule, the same rule written directly on one faiss flat index per
  room; ``numpy``: one float32 matmul per batch + ``argpartition``;
- ``one query``: vprbench's path called with one query at a time (a robot's latency);
- ``per-query float64``: the search before batching (the whole map in float64 for
  each query), on a few queries only;
- ``vprbench hnsw`` / ``vprbench ivf``: the approximate indexes a run can use
  (vprbench.approximate, its default parameters, built on one thread, float64 re-rank
  included), with the share of queries whose top 1 is the exact top 1 (what Recall@1
  rests on) and the share of the exact top 5 they find (build time reported apart).

ms/query is wall time divided by queries (amortised, index build excluded);
"peak MB" is the largest resident-memory growth above the start of that step (sampled
every 2 ms), so the map itself is not counted.

Where faiss and numpy cross, and the thresholds of ``auto``'s rule fitted to it:
``benchmarks/bench_search_rule.py``.
"""

from __future__ import annotations

# first, as in a run: vprbench sets numpy's BLAS idle-thread timeout before numpy loads
import vprbench

# isort: split

import argparse
import os
import threading
import time

import numpy as np

from vprbench.approximate import ApproxIndex, IndexSpec, index_recall
from vprbench.localize import (
    RoomIndex,
    descriptor_distances,
    localize_global,
    localize_hierarchical,
    search_hierarchical,
)
from vprbench.search import FlatIndex, exact_rerank, ranks_within, rerank_many

K = 5


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def measured(fn):
    """(result, seconds, peak resident growth in MB) of fn()."""
    base, peak, stop = rss_bytes(), [0], threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], rss_bytes() - base)
            time.sleep(0.002)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    start = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - start
    stop.set()
    thread.join()
    peak[0] = max(peak[0], rss_bytes() - base)
    return out, seconds, peak[0] / 2**20


def unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def numpy_topk(queries: np.ndarray, base: np.ndarray, batch: int) -> np.ndarray:
    out = []
    for s in range(0, len(queries), batch):
        scores = queries[s : s + batch] @ base.T
        part = np.argpartition(-scores, K, axis=1)[:, :K]
        order = np.argsort(-np.take_along_axis(scores, part, 1), axis=1, kind="stable")
        out.append(np.take_along_axis(part, order, 1))
    return np.concatenate(out)


def one_at_a_time(flat: FlatIndex, queries: np.ndarray):
    """vprbench's exact path called with a single query each time."""

    def run():
        for q in range(len(queries)):
            cand = flat.shortlist(queries[q : q + 1], K).of(0)
            exact_rerank(queries[q], flat.rows(cand), K)

    return run


def faiss_rooms(qc, qf, reps, rooms, base, n_rooms):
    """The hierarchical rule written directly on faiss (no shortlist, no re-rank): one
    flat index per room, each searched once with every query sent to it, the results
    scattered with array indexing (no Python loop over queries)."""
    import faiss

    from vprbench.localize import choose_rooms, room_confidences

    members = [np.flatnonzero(rooms == r) for r in range(n_rooms)]
    indexes = []
    for m in members:
        index = faiss.IndexFlatIP(base.shape[1])
        index.add(base[m])
        indexes.append(index)

    def run():
        conf = room_confidences(descriptor_distances(qc, reps))
        chosen = [choose_rooms(c, 0.5, 0.1)[0] for c in conf]  # the rule, as vprbench's
        # slot[q, r]: where room r's results go for query q (0: its first room), -1: unsent
        slot = np.full((len(qf), n_rooms), -1)
        lengths = np.array([len(c) for c in chosen])
        which = np.repeat(np.arange(len(qf)), lengths)
        slot[which, np.concatenate(chosen)] = ranks_within(lengths)
        width = K * int(lengths.max())
        score = np.full((len(qf), width), -np.inf, np.float32)
        label = np.full((len(qf), width), -1, np.int64)
        cols = np.arange(K)
        for r in range(n_rooms):
            ask = np.flatnonzero(slot[:, r] >= 0)
            if len(ask):
                s, i = indexes[r].search(qf[ask], K)
                at = slot[ask, r][:, None] * K + cols
                score[ask[:, None], at] = s
                label[ask[:, None], at] = members[r][i]
        order = np.argsort(-score, axis=1, kind="stable")[:, :K]
        return np.take_along_axis(label, order, 1)

    return run


def bench_size(size: int, args: argparse.Namespace, rng: np.random.Generator) -> list[tuple]:
    import faiss

    rows: list[tuple] = []
    base = unit(rng.standard_normal((size, args.dim), dtype=np.float32))
    n_q = min(args.queries, size)
    picks = rng.choice(size, n_q, replace=False)
    noise = rng.standard_normal((n_q, args.dim), dtype=np.float32) * 0.03
    qf = unit(base[picks] + noise)
    # rooms: contiguous blocks of the map; coarse descriptors: one random direction per
    # room, queries near their true room's (sometimes two rooms go on)
    rooms = np.minimum(np.arange(size) * args.rooms // size, args.rooms - 1)
    reps = unit(rng.standard_normal((args.rooms, 64)))
    qc = unit(reps[rooms[picks]] + rng.standard_normal((n_q, 64)) * 0.1)
    names = np.array([f"r{r}" for r in range(args.rooms)])
    xy = np.zeros((size, 2))

    # (row, fn, n) timed again in later rounds, in two groups interleaved apart: the
    # methods that allocate the map's size or more per call (an index built per call, a
    # full score matrix), and the searches on built indexes with their baselines, which
    # the ratio tables compare: beside the first group's page faults and frees (GBs per
    # call at 1e6 rows), one code path timed as auto and as faiss read 13% apart
    again: dict[bool, list[tuple[int, object, int]]] = {True: [], False: []}

    def add(mode, method, fn, n=n_q, rounds=True, allocates=False):
        """Time ``fn`` now (its memory too); the later rounds come after every method of
        this size has had its first, interleaved within its group."""
        out, sec, mb = measured(fn)
        rows.append([size, mode, method, [sec * 1e3 / n], mb, ""])
        if rounds:
            again[allocates].append((len(rows) - 1, fn, n))
        return out

    def more_rounds():
        for group in (g for g in again.values() if g):
            for r in range(1, args.rounds):
                for row, fn, n in group[r % len(group) :] + group[: r % len(group)]:
                    start = time.perf_counter()
                    fn()
                    rows[row][3].append((time.perf_counter() - start) * 1e3 / n)
            group.clear()

    exact = None
    for backend in ("faiss", "numpy"):
        pred = add("global", f"vprbench ({backend})",
                   lambda b=backend: localize_global(qf, base, xy, k=K, backend=b,
                                                     batch_size=args.batch),
                   allocates=True)  # fmt: skip
        exact = pred.topk
    for backend in ("auto", "faiss", "numpy"):  # the part a run times as search_ms
        built = FlatIndex(base, backend, args.batch)
        add("global", f"vprbench ({backend}), index prebuilt",
            lambda i=built: rerank_many(qf, i.shortlist(qf, K), i.base, K))  # fmt: skip
        del built
    index = faiss.IndexFlatIP(args.dim)
    index.add(base)
    add("global", "faiss flat", lambda: index.search(qf, K))
    add("global", "numpy matmul", lambda: numpy_topk(qf, base, args.batch), allocates=True)
    n_one = min(n_q, 50)
    add("global", "vprbench one query", one_at_a_time(FlatIndex(base, "faiss"), qf[:n_one]),
        n=n_one)  # fmt: skip
    if size <= 100_000:
        n_old = min(n_q, 10 if size > 10_000 else 50)

        def per_query_float64():
            for q in range(n_old):
                d = descriptor_distances(qf[q : q + 1], base)[0]
                np.argsort(d, kind="stable")[:K]

        add("global", "per-query float64 (before)", per_query_float64, n=n_old, allocates=True)
    # the global modes' rounds end here, so their indexes are freed before the hierarchical
    # ones are built (all of one size at once: about 24 GB at 1e6 rows)
    more_rounds()
    index.reset()  # frees faiss's copy of the map
    for backend in ("faiss", "numpy"):
        add("hierarchical", f"vprbench ({backend})",
            lambda b=backend: localize_hierarchical(
                qc, qf, reps, names, base, names[rooms], xy, k=K, backend=b,
                batch_size=args.batch),
            allocates=True)  # fmt: skip
    for backend in ("auto", "faiss", "numpy"):  # the part a run times as search_ms
        built = RoomIndex(base, names[rooms], names, backend, args.batch)
        add("hierarchical", f"vprbench ({backend}), index prebuilt",
            lambda i=built: search_hierarchical(i, qc, qf, reps, k=K))  # fmt: skip
        del built
    add("hierarchical", "faiss flat per room", faiss_rooms(qc, qf, reps, rooms, base, args.rooms))
    more_rounds()
    if args.no_approx or size < 10_000:
        return rows
    for kind in ("hnsw", "ivf") if size <= args.hnsw_max else ("ivf",):
        spec = IndexSpec(kind)  # what `localization.index: {kind: ...}` runs, its defaults
        start = time.perf_counter()
        approx = ApproxIndex(base, spec, args.batch)
        build = time.perf_counter() - start
        found = add("global", f"vprbench {kind} (build {build:.1f} s)",
                    lambda a=approx: rerank_many(qf, a.shortlist(qf, K), a.base, K),
                    rounds=False)  # fmt: skip
        top1, share = index_recall(found, exact)
        rows[-1][5] = f"{100 * top1.mean():.1f} / {100 * share.mean():.1f}"
        del approx
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000")
    parser.add_argument("--dim", type=int, default=512)
    parser.add_argument("--queries", type=int, default=1000)
    parser.add_argument("--rooms", type=int, default=16)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--no-approx", action="store_true", help="skip hnsw and ivf")
    parser.add_argument("--hnsw-max", type=int, default=100_000, help="largest map for hnsw")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds per mode")
    parser.add_argument(
        "--big", action="store_true",
        help="add 1,000,000 rows to --sizes (about 2 GB for the map, its faiss copy and a "
        "batch's scores)",
    )  # fmt: skip
    parser.add_argument(
        "--quick", action="store_true",
        help="a check that it works (sizes 1e3-1e5, 3 rounds, no approximate indexes)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.quick:
        args.sizes = "1000,10000"
        args.rounds, args.no_approx, args.queries = 3, True, 200
    if args.big:
        args.sizes += ",1000000" if "1000000" not in args.sizes else ""

    import faiss

    faiss.omp_set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load average {load} (1, 5, 15 min, at the start); faiss "
          f"threads {args.threads}; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
          f", OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}"
          f", OPENBLAS_THREAD_TIMEOUT={vprbench.blas_thread_timeout()}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")  # fmt: skip
    rows = []
    for size in (int(s) for s in args.sizes.split(",")):
        rows.extend(bench_size(size, args, rng))

    print(f"D = {args.dim}, k = {K}, queries {args.queries} (fewer where marked in the "
          f"docstring), {args.rooms} rooms, faiss threads {args.threads}, {args.rounds} "
          "interleaved rounds (the approximate rows: one)")  # fmt: skip
    print()
    print("| map images | mode | method | ms/query median | min | peak MB | top 1 / top 5 "
          "as exact % |")  # fmt: skip
    print("|--:|---|---|--:|--:|--:|--:|")
    for size, mode, method, ms, mb, recall in rows:
        print(f"| {size:,} | {mode} | {method} | {np.median(ms):.3f} | {min(ms):.3f} | "
              f"{mb:.0f} | {recall} |")  # fmt: skip
    print()
    print("vprbench's search on a prebuilt index (what a run times) against the faiss")
    print("baseline of the same mode (medians; issue 30: auto within 1.1x of the faster):")
    print()
    print("| map images | mode | auto / faiss | faiss backend / faiss | numpy backend / faiss "
          "| auto / faster backend |")  # fmt: skip
    print("|--:|---|--:|--:|--:|--:|")
    med = {(size, mode, method): float(np.median(v)) for size, mode, method, v, _, _ in rows}
    for size in dict.fromkeys(r[0] for r in rows):
        for mode, baseline in (("global", "faiss flat"), ("hierarchical", "faiss flat per room")):
            ref = med[size, mode, baseline]
            ours = {b: med[size, mode, f"vprbench ({b}), index prebuilt"]
                    for b in ("auto", "faiss", "numpy")}  # fmt: skip
            best = min(ours["faiss"], ours["numpy"])
            print(f"| {size:,} | {mode} | {ours['auto'] / ref:.2f} | {ours['faiss'] / ref:.2f} "
                  f"| {ours['numpy'] / ref:.2f} | {ours['auto'] / best:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
