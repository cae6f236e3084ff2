"""Batched exact search against a brute-force float64 reference, with forced ties."""

import math

import numpy as np
import pytest

from vprbench.errors import VPRBenchError
from vprbench.localize import localize_global, localize_hierarchical, room_confidences
from vprbench.search import (
    Candidates,
    FlatIndex,
    float32_margin,
    float32_ranked,
    rerank_many,
    search,
)

BACKENDS = ["faiss", "numpy"]


def brute_topk(query, rows, k):
    """k nearest rows by float64 Euclidean distance (exactly rounded dot product),
    ties to the earlier row; one loop per row, no BLAS."""
    dist = []
    for pos, row in enumerate(rows):
        s = math.fsum(float(a) * float(b) for a, b in zip(query, row, strict=True))
        dist.append((math.sqrt(max(2.0 - 2.0 * s, 0.0)), pos))
    ranked = [p for _, p in sorted(dist)[:k]]
    return ranked + [-1] * (k - len(ranked))


def tied_map(rng, n_unique=40, dim=16, copies=4, dtype=np.float32):
    """Unit rows where every vector appears ``copies`` times, shuffled: forced exact ties."""
    base = rng.normal(size=(n_unique, dim))
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    rows = np.repeat(base, copies, axis=0)[rng.permutation(n_unique * copies)]
    return rows.astype(dtype)


def unit_rows(rng, n, dim, dtype=np.float32):
    x = rng.normal(size=(n, dim))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(dtype)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("batch_size", [1, 7, 256])
def test_search_matches_brute_force_with_ties(backend, batch_size):
    rng = np.random.default_rng(0)
    base = tied_map(rng)
    # queries: some are exactly map rows (a tie at distance 0 among the copies), some are
    # random, some are halfway between two rows (equal distance to both)
    queries = np.concatenate(
        [base[:5], unit_rows(rng, 25, 16), (base[10:13] + base[20:23]).astype(np.float32)]
    )
    queries[-3:] /= np.linalg.norm(queries[-3:], axis=1, keepdims=True)
    got = search(queries, base, 9, backend=backend, batch_size=batch_size)
    expected = [brute_topk(q, base, 9) for q in queries]
    assert got.tolist() == expected
    # the copies of a query's own row come first, in map order
    own = np.flatnonzero((base == base[0]).all(axis=1))
    assert got[0, :4].tolist() == own.tolist()


def test_backends_and_batch_sizes_give_identical_rankings():
    rng = np.random.default_rng(1)
    base = tied_map(rng, n_unique=300, dim=32, copies=3)
    queries = unit_rows(rng, 50, 32)
    results = [
        search(queries, base, 10, backend=b, batch_size=s) for b in BACKENDS for s in (1, 16, 64)
    ]
    for r in results[1:]:
        np.testing.assert_array_equal(r, results[0])


def test_near_ties_below_float32_resolution_follow_float64():
    # two rows whose scores differ by less than float32 can tell apart: the float64
    # re-rank orders them, whatever the float32 stage did
    base = np.array([[1.0, 0.0, 0.0], [1.0, 1e-5, 0.0], [0.0, 1.0, 0.0]])
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    query = np.array([[1.0, 2e-5, 0.0]]) / np.linalg.norm([1.0, 2e-5, 0.0])
    for backend in BACKENDS:
        assert search(query, base, 1, backend=backend).tolist() == [[1]]
        assert search(query, base, 3, backend=backend).tolist() == [brute_topk(query[0], base, 3)]


def _without_scores(found: Candidates) -> Candidates:
    return Candidates(found.query, found.row, found.n_queries)


@pytest.mark.parametrize("backend", BACKENDS)
def test_queries_ranked_by_their_float32_scores_rank_as_the_float64_rerank(backend):
    # separated scores (random rows) take the float32 order; copies (exact ties), rows
    # within the margin and queries not of unit norm (distances clip to 0) are re-ranked
    rng = np.random.default_rng(7)
    base = np.concatenate([unit_rows(rng, 300, 32), tied_map(rng, 20, 32, 3)])
    near = base[:5].astype(np.float64) + 1e-7 * rng.normal(size=(5, 32))
    base = np.concatenate([base, near.astype(np.float32)])
    queries = np.concatenate([unit_rows(rng, 40, 32), base[300:310], base[:5], 3 * base[5:8]])
    index = FlatIndex(base, backend)
    found = index.shortlist(queries, 5)
    topk = np.full((len(queries), 5), -1, dtype=np.int64)
    ranked = float32_ranked(found, 5, topk)
    assert ranked[:40].sum() >= 20  # random queries, unless a copy is in their top 6
    assert not ranked[40:].any()  # exact ties, near copies, scores above 1
    expected = rerank_many(queries, _without_scores(found), index.base, 5)
    np.testing.assert_array_equal(topk[ranked], expected[ranked])
    np.testing.assert_array_equal(rerank_many(queries, found, index.base, 5), expected)
    # (the search is exact for unit queries, as descriptors are: not the last three)
    assert expected[:-3].tolist() == [brute_topk(q, base, 5) for q in queries[:-3]]


def test_a_score_not_known_or_not_finite_leaves_its_query_to_the_rerank():
    found = Candidates(
        np.array([0, 0, 1, 1, 2, 2]),
        np.array([0, 1, 0, 1, 0, 1]),
        3,
        np.array([0.9, 0.1, 0.9, np.nan, 0.9, -np.inf], np.float32),
        np.array([1e-6, 1e-6, 1e-6]),
    )
    topk = np.full((3, 1), -1, dtype=np.int64)
    assert float32_ranked(found, 1, topk).tolist() == [True, False, False]
    assert topk.tolist() == [[0], [-1], [-1]]
    assert not float32_ranked(_without_scores(found), 1, topk).any()


def test_fewer_rows_than_k_pads_with_minus_one():
    base = np.eye(3, dtype=np.float32)
    for backend in BACKENDS:
        got = search(np.eye(3)[[2]], base, 5, backend=backend)
        assert got.tolist() == [[2, 0, 1, -1, -1]]


def test_margin_covers_the_float32_error():
    rng = np.random.default_rng(2)
    a, b = unit_rows(rng, 200, 512), unit_rows(rng, 200, 512)
    err = np.abs((a @ b.T).astype(np.float64) - a.astype(np.float64) @ b.astype(np.float64).T)
    assert err.max() < float32_margin(512, 1.0, 1.0) / 2


def test_faiss_shortlist_deepens_until_complete():
    # 200 identical rows: every one ties with the k-th, far beyond the first depth (k + 16)
    base = np.tile(np.array([[1.0, 0.0]], np.float32), (200, 1))
    queries = np.tile(np.array([[1.0, 0.0]]), (30, 1))
    found = FlatIndex(base, "faiss").shortlist(queries, 3)
    for q in range(len(queries)):
        assert found.of(q).tolist() == list(range(200))


def test_bad_backend_and_batch_size_are_refused():
    with pytest.raises(VPRBenchError, match="search backend"):
        FlatIndex(np.eye(2), "annoy")
    with pytest.raises(VPRBenchError, match="batch size"):
        FlatIndex(np.eye(2), "numpy", batch_size=0)


def brute_hierarchical(qc, qf, reps, rep_rooms, fine, rooms, k, temperature, h1=0.5, h2=0.1):
    """The paper's rule one query at a time, distances by exactly rounded loops."""
    out = []
    for a, b in zip(qc, qf, strict=True):
        sims = [math.fsum(x * y for x, y in zip(a, r, strict=True)) for r in reps]
        d = [math.sqrt(max(2 - 2 * s, 0)) for s in sims]
        conf = room_confidences(np.array([d]), "softmax", temperature)[0]
        order = sorted(range(len(d)), key=lambda i: (-conf[i], i))
        chosen = order[:2] if conf[order[0]] < h1 and conf[order[1]] > h2 else order[:1]
        cand = [j for r in chosen for j in np.flatnonzero(rooms == rep_rooms[r])]
        # ties go to the earlier place in the fine stage's list: first room sent on first
        ranked = brute_topk(b, fine[cand], k)
        out.append([int(cand[p]) if p >= 0 else -1 for p in ranked])
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_hierarchical_matches_brute_force_with_ties(backend):
    rng = np.random.default_rng(3)
    n_rooms, per_room, dim = 4, 30, 8
    rep_rooms = np.array([f"r{i}" for i in range(n_rooms)])
    rooms = np.repeat(rep_rooms, per_room)[rng.permutation(n_rooms * per_room)]
    # fine rows repeat across rooms too, so two-room queries see cross-room ties
    fine = tied_map(rng, n_unique=n_rooms * per_room // 3, dim=dim, copies=3)
    reps = unit_rows(rng, n_rooms, 4, np.float64)
    # coarse queries nearer one representative than another, but not by much, send two
    # rooms on (with clearly different confidences: no tie in the coarse stage)
    qc = np.concatenate(
        [0.6 * reps[[0, 1, 2]] + 0.4 * reps[[1, 2, 3]], unit_rows(rng, 97, 4, np.float64)]
    )
    qc /= np.linalg.norm(qc, axis=1, keepdims=True)
    qf = np.concatenate([fine[:6], unit_rows(rng, 94, dim)])
    # batches of 1 and 5 go through numpy, 64 through faiss (at 20 queries and more)
    for batch_size in (1, 5, 64):
        pred = localize_hierarchical(
            qc, qf, reps, rep_rooms, fine, rooms, np.zeros((len(fine), 2)),
            k=6, backend=backend, batch_size=batch_size, confidence="softmax", temperature=0.3,
        )  # fmt: skip
        expected = brute_hierarchical(qc, qf, reps, rep_rooms, fine, rooms, 6, 0.3)
        assert pred.topk.tolist() == expected
    assert (pred.table["n_rooms_fine"] == 2).any() and (pred.table["n_rooms_fine"] == 1).any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_global_matches_brute_force(backend):
    rng = np.random.default_rng(4)
    fine = tied_map(rng, n_unique=50, dim=12, copies=2)
    queries = np.concatenate([fine[:4], unit_rows(rng, 30, 12)])
    xy = rng.normal(size=(len(fine), 2))
    pred = localize_global(queries, fine, xy, k=5, backend=backend, batch_size=25)
    assert pred.topk.tolist() == [brute_topk(q, fine, 5) for q in queries]
    np.testing.assert_array_equal(pred.table["x_est"], xy[pred.topk[:, 0], 0])
    assert (pred.table["search_ms"] >= 0).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_shortlists_of_very_different_lengths_rerank_together(backend):
    # one query ties with 120 identical rows, the others have short shortlists: they are
    # re-ranked in different padded blocks and must still match the brute force
    rng = np.random.default_rng(5)
    v = unit_rows(rng, 1, 8)
    base = np.concatenate([np.tile(v, (120, 1)), unit_rows(rng, 80, 8)])
    base = base[rng.permutation(len(base))]
    tied = np.flatnonzero((base == v).all(axis=1))
    queries = np.concatenate([v, unit_rows(rng, 40, 8)])
    got = search(queries, base, 7, backend=backend, batch_size=64)
    assert got.tolist() == [brute_topk(q, base, 7) for q in queries]
    assert got[0].tolist() == tied[:7].tolist()


def test_candidates_padded_keeps_each_querys_rows_in_order():
    found = FlatIndex(np.eye(4, dtype=np.float32), "numpy").shortlist(np.eye(4)[[3, 0]], 1)
    assert [found.of(q).tolist() for q in range(2)] == [[3], [0]]
    padded = Candidates(np.array([0, 0, 0, 2]), np.array([5, 1, 9, 4]), 3).padded(np.arange(3))
    assert padded.tolist() == [[5, 1, 9], [-1, -1, -1], [4, -1, -1]]


def test_auto_builds_a_faiss_index_only_where_a_batch_can_use_it(monkeypatch):
    import vprbench.search as s

    tiny = s.FAISS_MIN_ROWS
    # under FAISS_MIN_ROWS no batch goes to faiss, so no faiss copy of the map is made
    assert s.resolve_backend("auto", tiny - 1) == "numpy"
    assert s.resolve_backend("auto", tiny) == "auto" and s.resolve_backend("auto") == "auto"
    assert s.resolve_backend("numpy", 10**7) == "numpy"
    assert s.resolve_backend("faiss", 10) == "faiss"
    assert FlatIndex(np.eye(3, dtype=np.float32))._faiss is None
    assert FlatIndex(np.eye(3, dtype=np.float32), "faiss")._faiss is not None
    monkeypatch.setattr(s, "FAISS_MIN_ROWS", 3)
    assert FlatIndex(np.eye(3, dtype=np.float32))._faiss is not None
    assert FlatIndex(np.eye(3, dtype=np.float32), "numpy")._faiss is None


def test_auto_falls_back_to_numpy_without_faiss(monkeypatch):
    import vprbench.search as search_module

    monkeypatch.setattr(search_module, "faiss_available", lambda: False)
    assert search_module.resolve_backend("auto", 10**6) == "numpy"
    with pytest.raises(VPRBenchError, match="faiss is not installed"):
        search_module.resolve_backend("faiss", 10)


def test_which_path_auto_scores_a_batch_with():
    """The measured rule (docs/benchmarks.md): numpy under FAISS_MIN_QUERIES queries at any
    size, for any batch on an index under FAISS_MIN_ROWS rows and for batches of
    SMALL_INDEX_NUMPY_QUERIES or more on one under SMALL_INDEX_ROWS; faiss otherwise."""
    import vprbench.search as s

    min_q, tiny, small, many, faiss_batch = (
        s.FAISS_MIN_QUERIES, s.FAISS_MIN_ROWS, s.SMALL_INDEX_ROWS,
        s.SMALL_INDEX_NUMPY_QUERIES, s.faiss_batch,
    )  # fmt: skip
    assert tiny <= small and 1 <= min_q <= many
    for rows in (10, tiny, small, 10**6):
        assert not faiss_batch(rows, min_q - 1)
    assert not faiss_batch(tiny - 1, min_q) and faiss_batch(tiny, min_q)
    assert faiss_batch(small - 1, many - 1) and not faiss_batch(small - 1, many)
    assert not faiss_batch(tiny, 1000) and faiss_batch(small, many)
    assert faiss_batch(small, 1000) and faiss_batch(10**6, min_q)
    # 1e6 rows in 16 rooms, 200 queries: 62,500 rows per room, ~12 queries each -> faiss
    assert faiss_batch(10**6 // 16, 12)


@pytest.mark.parametrize("n_queries", [1, 2, 5, 23])
def test_every_path_ranks_alike_and_auto_follows_its_rule(n_queries, monkeypatch):
    import vprbench.search as search_module

    rng = np.random.default_rng(8)
    base = tied_map(rng, n_unique=60, dim=8, copies=3)
    queries = unit_rows(rng, n_queries, 8, np.float64)
    want = [brute_topk(q, base, 7) for q in queries]
    calls = []
    real = FlatIndex._shortlist_faiss
    monkeypatch.setattr(
        FlatIndex, "_shortlist_faiss", lambda self, *a: calls.append(len(a[0])) or real(self, *a)
    )
    monkeypatch.setattr(search_module, "FAISS_MIN_ROWS", 100)  # the 180 rows: "small"
    monkeypatch.setattr(search_module, "SMALL_INDEX_NUMPY_QUERIES", 3)
    for backend in ("auto", "faiss", "numpy"):
        calls.clear()
        assert search(queries, base, 7, backend=backend, batch_size=4).tolist() == want
        batches = [len(queries[i : i + 4]) for i in range(0, len(queries), 4)]
        # auto: one library for the whole call, by its first batch's size
        auto = search_module.faiss_batch(len(base), batches[0])
        expected = {"faiss": batches, "numpy": [], "auto": batches if auto else []}[backend]
        assert calls == expected, backend


def test_a_search_over_several_indexes_uses_one_library():
    import vprbench.search as s

    tiny, small, many = s.FAISS_MIN_ROWS, s.SMALL_INDEX_ROWS, s.SMALL_INDEX_NUMPY_QUERIES
    assert s.search_library([]) == "numpy" and s.search_library([(10**6, 0)]) == "numpy"
    # rooms of 5,000 rows getting 40-60 queries each, which faiss_batch alone would
    # split between the two libraries: the average room gets 50 -> numpy
    rooms = [(small // 2, q) for q in [many - 10, many + 10] * 8]
    assert {s.faiss_batch(r, q) for r, q in rooms} == {True, False}
    assert s.search_library(rooms) == "numpy"
    assert s.search_library([(small // 2, q) for q in [many - 10, many + 8] * 8]) == "faiss"
    assert s.search_library([(tiny - 1, 10)] * 4) == "numpy"
    # the rows the average query meets: most queries go to one large room
    assert s.search_library([(10 * small, 100), (10, 1)]) == "faiss"
    assert s.search_library([(10**6, 1)] * 3) == "numpy"


def test_hierarchical_search_scores_every_room_with_one_library(monkeypatch):
    import vprbench.search as search_module
    from vprbench.localize import RoomIndex

    rng = np.random.default_rng(9)
    base = unit_rows(rng, 120, 8)
    rooms = np.repeat(np.arange(4), 30)
    queries = unit_rows(rng, 10, 8)
    sent = [np.array([q % 4, (q + 1) % 4]) for q in range(10)]
    monkeypatch.setattr(search_module, "FAISS_MIN_ROWS", 10)
    seen = []
    for name in ("_shortlist_faiss", "_shortlist_numpy"):
        real = getattr(FlatIndex, name)
        monkeypatch.setattr(
            FlatIndex,
            name,
            lambda self, *a, real=real, name=name: seen.append(name) or real(self, *a),
        )
    index = RoomIndex(base, rooms, np.arange(4), "auto")
    got = index.search(queries, sent, 3)
    assert len(set(seen)) == 1 and len(seen) == 4  # 4 rooms, one library
    # the same ranking as a forced library
    seen.clear()
    monkeypatch.setattr(search_module, "FAISS_MIN_ROWS", 1000)
    assert RoomIndex(base, rooms, np.arange(4), "numpy").search(queries, sent, 3).tolist() == (
        got.tolist()
    )


def test_candidates_read_as_a_list_of_arrays_and_rerank_takes_either():
    rng = np.random.default_rng(6)
    base = tied_map(rng, n_unique=30, dim=8, copies=2)
    queries = unit_rows(rng, 25, 8)
    found = FlatIndex(base, "numpy").shortlist(queries, 4)
    lists = list(found)
    assert len(found) == len(lists) == 25 and found[-1].tolist() == lists[-1].tolist()
    from vprbench.search import rerank_many

    np.testing.assert_array_equal(
        rerank_many(queries, lists, base, 4), rerank_many(queries, found, base, 4)
    )
    assert Candidates.from_lists(lists).row.tolist() == found.row.tolist()
    with pytest.raises(IndexError):
        found[25]


def test_ranks_within_runs():
    from vprbench.search import ranks_within

    assert ranks_within(np.array([2, 0, 3])).tolist() == [0, 1, 0, 1, 2]
    assert ranks_within(np.array([], dtype=np.int64)).tolist() == []


def _timeout_seen(code: str, env: dict) -> list[str]:
    import os
    import subprocess
    import sys

    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    out = subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_numpy_blas_idle_threads_sleep_soon_when_vprbench_loads_first():
    # imported before numpy, vprbench sets the OpenBLAS idle-thread timeout numpy loads
    # with (so its threads stop spinning on faiss's cores); a user's value wins; numpy
    # loaded first keeps OpenBLAS's default, and the run records None
    code = (
        "import os, {first}, {second}, vprbench; "
        "print(os.environ['OPENBLAS_THREAD_TIMEOUT'], vprbench.blas_thread_timeout())"
    )
    first = code.format(first="vprbench", second="numpy")
    assert _timeout_seen(first, {}) == ["20", "20"]
    assert _timeout_seen(first, {"OPENBLAS_THREAD_TIMEOUT": "24"}) == ["24", "24"]
    late = code.format(first="numpy", second="vprbench")
    assert _timeout_seen(late, {}) == ["20", "None"]
    assert _timeout_seen(late, {"OPENBLAS_THREAD_TIMEOUT": "24"}) == ["24", "24"]
