"""Approximate search indexes (faiss HNSW, IVF): exact re-rank, reproducibility, recall
against brute force, and the protocol option that runs them."""

import copy

import numpy as np
import pandas as pd
import pytest
import yaml

from tests.test_cli import TINY as TINY_CLI
from tests.test_search import brute_topk, tied_map, unit_rows
from vprbench.approximate import ApproxIndex, IndexSpec, build_index, index_recall, ivf_lists
from vprbench.cli import main
from vprbench.errors import ProtocolError, VPRBenchError
from vprbench.integrity import check_records
from vprbench.localize import (
    GlobalLocalizer,
    HierarchicalLocalizer,
    LocalizerCache,
    RoomIndex,
    content_key,
    localize_global,
    localize_hierarchical,
)
from vprbench.protocol import Protocol
from vprbench.search import rerank_many, search
from vprbench.validate import parse_protocol

pytest.importorskip("faiss")


def clustered_rows(rng, n, dim, centers=20, spread=0.3):
    """Unit rows around a few centres: the structure an IVF index relies on."""
    mid = rng.normal(size=(centers, dim))
    x = mid[rng.integers(0, centers, n)] + spread * rng.normal(size=(n, dim))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def brute_recall(found, exact):
    """Per query, by Python sets: top-1 agreement and share of the exact top k found."""
    top1, share = [], []
    for f, e in zip(found.tolist(), exact.tolist(), strict=True):
        want = {x for x in e if x >= 0}
        top1.append(f[0] == e[0])
        share.append(len(want & set(f)) / len(want) if want else 1.0)
    return np.array(top1), np.array(share)


def approx_topk(base, queries, spec, k):
    index = build_index(base, spec)
    return rerank_many(queries, index.shortlist(queries, k), index.base, k)


def test_unknown_kind_and_exact_spec_are_errors():
    with pytest.raises(VPRBenchError, match="unknown search index 'annoy'"):
        IndexSpec(kind="annoy")
    with pytest.raises(VPRBenchError, match="approximate kind"):
        ApproxIndex(np.zeros((4, 2), np.float32), IndexSpec())


def test_ivf_lists_default_and_bound():
    assert ivf_lists(100_000, None) == 1265  # 4 sqrt(rows)
    assert ivf_lists(10_000, None) == 10_000 // 39
    assert ivf_lists(10_000, 50) == 50
    assert ivf_lists(1_000, 100) == 1_000 // 39  # at most one list per 39 rows
    assert ivf_lists(10, None) == 1


@pytest.mark.parametrize(
    "spec",
    [IndexSpec("ivf", nlist=8, nprobe=8), IndexSpec("hnsw", m=16, ef_search=400)],
    ids=["ivf-exhaustive", "hnsw-wide"],
)
def test_an_exhaustive_index_ranks_like_brute_force(spec):
    rng = np.random.default_rng(0)
    base, queries = unit_rows(rng, 400, 16), unit_rows(rng, 30, 16)
    got = approx_topk(base, queries, spec, 5)
    want = [brute_topk(q, base, 5) for q in queries]
    assert got.tolist() == want


@pytest.mark.parametrize("kind", ["ivf", "hnsw"])
def test_exact_ties_go_to_the_lower_map_index(kind):
    """Every vector appears four times: the re-rank orders the copies by map index."""
    rng = np.random.default_rng(1)
    base = tied_map(rng, n_unique=60, dim=8, copies=4)
    spec = (
        IndexSpec("ivf", nlist=4, nprobe=4) if kind == "ivf" else IndexSpec("hnsw", ef_search=240)
    )
    queries = base[[0, 5, 17]] + 1e-3
    got = approx_topk(base, queries, spec, 4)
    assert got.tolist() == [brute_topk(q, base, 4) for q in queries]
    for row in got:
        assert list(row) == sorted(row)  # four equal rows: by position


def test_rows_not_more_than_k_are_all_returned():
    base = unit_rows(np.random.default_rng(2), 3, 8)
    got = approx_topk(base, base, IndexSpec("hnsw"), 5)
    assert (got[:, 3:] == -1).all() and sorted(got[0, :3]) == [0, 1, 2]


@pytest.mark.parametrize("kind", ["ivf", "hnsw"])
def test_builds_are_reproducible(kind):
    """Two builds on the same rows give the same shortlists (the build runs on one thread)."""
    rng = np.random.default_rng(3)
    base, queries = clustered_rows(rng, 3000, 32), clustered_rows(rng, 200, 32)
    spec = IndexSpec("ivf", nprobe=2) if kind == "ivf" else IndexSpec("hnsw", m=8, ef_search=10)
    first, second = (build_index(base, spec).shortlist(queries, 5) for _ in range(2))
    assert np.array_equal(first.query, second.query) and np.array_equal(first.row, second.row)


def test_index_recall_matches_sets():
    hand = (
        np.array([[0, 2, 9], [4, 3, -1], [8, 9, 10], [-1, -1, -1]]),
        np.array([[0, 1, 2], [3, 4, -1], [5, 6, 7], [-1, -1, -1]]),
    )
    rng = np.random.default_rng(4)
    ranked = [rng.permuted(np.tile(np.arange(12), (200, 1)), axis=1)[:, :5] for _ in range(2)]
    for found, exact in (hand, tuple(ranked)):
        top1, share = index_recall(found, exact)
        want1, want_share = brute_recall(found, exact)
        assert top1.tolist() == want1.tolist() and np.allclose(share, want_share)


def test_global_localization_reports_the_index_recall():
    rng = np.random.default_rng(5)
    base, queries = clustered_rows(rng, 2000, 16), clustered_rows(rng, 150, 16)
    xy = rng.uniform(0, 10, size=(2000, 2))
    spec = IndexSpec("ivf", nlist=40, nprobe=1)
    pred = localize_global(queries, base, xy, k=5, index=spec)
    exact = search(queries, base, 5)
    assert pred.topk.tolist() == approx_topk(base, queries, spec, 5).tolist()
    top1, share = brute_recall(pred.topk, exact)
    assert pred.table["index_recall_1"].tolist() == top1.astype(float).tolist()
    assert np.allclose(pred.table["index_recall_k"], share)
    assert 0 < pred.table["index_recall_k"].mean() < 1  # one list of forty misses some
    exact_pred = localize_global(queries, base, xy, k=5)
    assert "index_recall_1" not in exact_pred.table  # exact cells keep their columns


def test_hierarchical_localization_recall_is_against_the_same_rooms():
    rng = np.random.default_rng(6)
    n_rooms, per_room, dim = 4, 500, 16
    base = clustered_rows(rng, n_rooms * per_room, dim)
    rooms = np.repeat(np.array(["a", "b", "c", "d"]), per_room)
    xy = rng.uniform(0, 10, size=(len(base), 2))
    reps = np.stack([base[rooms == r].mean(axis=0) for r in "abcd"])
    reps /= np.linalg.norm(reps, axis=1, keepdims=True)
    queries = clustered_rows(rng, 80, dim)
    spec = IndexSpec("hnsw", m=4, ef_search=5)
    args = (queries, queries, reps, np.array(list("abcd")), base, rooms, xy)
    pred = localize_hierarchical(*args, k=5, index=spec)
    plain = localize_hierarchical(*args, k=5)
    # the coarse stage is exact either way: the same rooms go on
    assert pred.table["room_pred"].tolist() == plain.table["room_pred"].tolist()
    sent = [
        [list("abcd").index(r) for r in (a, b) if r]
        for a, b in zip(plain.table["room_pred"], plain.table["room_pred2"], strict=True)
    ]
    exact = RoomIndex(base, rooms, np.array(list("abcd"))).search(queries, sent, 5)
    assert exact.tolist() == plain.topk.tolist()
    top1, share = brute_recall(pred.topk, exact)
    assert pred.table["index_recall_1"].tolist() == top1.astype(float).tolist()
    assert np.allclose(pred.table["index_recall_k"], share)


@pytest.mark.parametrize("value", [1.5, float("nan"), -0.1])
def test_records_with_a_bad_index_recall_are_rejected(value):
    records = pd.DataFrame(
        {
            "query_id": ["q0", "q1"],
            "condition": ["cloudy", "cloudy"],
            "correct": [True, False],
            "error_m": [0.1, 2.0],
            "index_recall_1": [1.0, value],
        }
    )
    assert "index_recall_1" in check_records(records, {"cloudy": ["q0", "q1"]})
    records["index_recall_1"] = [1.0, 0.0]
    assert check_records(records, {"cloudy": ["q0", "q1"]}) is None


TINY = {**TINY_CLI, "name": "tiny-ann", "describers": ["raw", "hog"]}


def with_index(**index):
    data = copy.deepcopy(TINY)
    data["localization"]["index"] = index
    return data


def test_an_exact_index_keeps_the_protocol_hash():
    plain = parse_protocol(copy.deepcopy(TINY))
    assert parse_protocol(with_index(kind="exact")).hash() == plain.hash()
    assert parse_protocol(with_index(kind="hnsw")).hash() != plain.hash()
    assert (
        parse_protocol(with_index(kind="ivf", nprobe=2)).hash()
        != parse_protocol(with_index(kind="ivf", nprobe=4)).hash()
    )


@pytest.mark.parametrize("index", [{"kind": "exact"}, {"kind": "ivf", "nprobe": 2}])
def test_an_index_conf_survives_a_dump_and_reload(index):
    """Dask tasks get the protocol as a full dump, every field set."""
    protocol = parse_protocol(with_index(**index))
    again = Protocol.model_validate(protocol.model_dump(mode="json"))
    assert (
        again.hash() == protocol.hash() and again.localization.index == protocol.localization.index
    )


@pytest.mark.parametrize(
    ("index", "message"),
    [
        ({"kind": "hnsw", "nprobe": 4}, "nprobe is not a parameter of index kind 'hnsw'"),
        ({"kind": "exact", "m": 8}, "m is not a parameter of index kind 'exact'"),
        ({"kind": "ivf", "nlist": 0}, "localization.index.nlist"),
        ({"kind": "flat"}, "localization.index.kind"),
    ],
)
def test_bad_index_options_are_one_line_errors(index, message):
    with pytest.raises(ProtocolError, match=message) as err:
        parse_protocol(with_index(**index), "p.yaml")
    assert "\n" not in str(err.value) and "Value error" not in str(err.value)


@pytest.mark.slow
def test_a_run_with_an_approximate_index_reports_its_recall_and_repeats(tmp_path, capsys):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(with_index(kind="hnsw", m=4, ef_search=5)))
    cache = tmp_path / "cache"
    tables = []
    for n in range(2):
        root = tmp_path / f"r{n}"
        assert main(["run", str(path), "--results", str(root), "--cache", str(cache), "-q"]) == 0
        tables.append(pd.read_csv(root / "tiny-ann" / "queries.csv").drop(columns="search_ms"))
    pd.testing.assert_frame_equal(tables[0], tables[1])  # same protocol and seed: same records
    printed = capsys.readouterr().out
    assert "Approximate search index" in printed
    summary = pd.read_csv(tmp_path / "r0" / "tiny-ann" / "summary.csv")
    assert summary["index_recall_at_1"].between(0, 100).all()
    assert summary["index_recall_at_k"].between(0, 100).all()
    queries = pd.read_csv(tmp_path / "r0" / "tiny-ann" / "queries.csv")
    by_cell = queries.groupby(["cell", "condition"], sort=False)["index_recall_1"].mean() * 100
    assert np.allclose(by_cell.to_numpy(), summary["index_recall_at_1"].to_numpy())


def test_a_localizer_serves_several_query_sets_as_the_one_call_does():
    rng = np.random.default_rng(7)
    base = clustered_rows(rng, 400, 16)
    rooms = np.repeat(np.array(["a", "b"]), 200)
    xy = rng.uniform(0, 10, size=(400, 2))
    reps = base[[0, 200]]
    spec = IndexSpec("ivf", nprobe=1)
    localizer = HierarchicalLocalizer(reps, np.array(["a", "b"]), base, rooms, xy, index=spec)
    single = GlobalLocalizer(base, xy, index=spec)
    for n in (5, 40):
        queries = clustered_rows(rng, n, 16)
        one = localize_hierarchical(queries, queries, reps, np.array(["a", "b"]), base, rooms, xy,
                                    index=spec)  # fmt: skip
        got = localizer.locate(queries, queries)
        drop = ["search_ms"]
        pd.testing.assert_frame_equal(got.table.drop(columns=drop), one.table.drop(columns=drop))
        flat = localize_global(queries, base, xy, index=spec)
        pd.testing.assert_frame_equal(
            single.locate(queries).table.drop(columns=drop), flat.table.drop(columns=drop)
        )


@pytest.fixture
def fast_switching():
    """Threads switch every microsecond, so a race shows up within a short test."""
    import sys

    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(before)


@pytest.fixture
def built(monkeypatch):
    """One entry per RoomIndex built (the last localizer forgotten first)."""
    from vprbench import cells

    monkeypatch.setattr(cells, "LOCALIZERS", LocalizerCache())
    calls = []
    original = RoomIndex.__init__

    def counting(self, *args, **kwargs):
        calls.append(1)
        original(self, *args, **kwargs)

    monkeypatch.setattr(RoomIndex, "__init__", counting)
    return calls


@pytest.mark.slow
def test_a_run_builds_each_cells_indexes_once_for_all_conditions(tmp_path, built):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(with_index(kind="ivf", nprobe=1)))  # 2 cells, 2 conditions
    assert main(["run", str(path), "--results", str(tmp_path / "r"), "-q"]) == 0
    assert len(built) == 2 * 2  # per cell: the approximate rooms and the exact reference


@pytest.mark.slow
def test_a_local_run_lets_its_last_localizer_go(tmp_path, built):
    from vprbench import cells

    kept = []
    original = LocalizerCache.get

    def spy(self, cls, *arrays, **options):
        kept.append(original(self, cls, *arrays, **options))
        return kept[-1]

    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(with_index(kind="ivf", nprobe=1)))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(LocalizerCache, "get", spy)
        assert main(["run", str(path), "--results", str(tmp_path / "r"), "-q"]) == 0
    assert kept and cells.LOCALIZERS.key is None and cells.LOCALIZERS.localizer is None


def test_content_key_follows_values_shapes_dtypes_and_options():
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    rooms = np.array(["a", "b"], dtype=object)
    key = content_key("X", (a, rooms), {"k": 5})
    assert key == content_key("X", (a.copy(), rooms.copy()), {"k": 5})
    changed = a.copy()
    changed[1, 2] += 1
    for other in (
        content_key("X", (changed, rooms), {"k": 5}),
        content_key("X", (a.reshape(3, 2), rooms), {"k": 5}),
        content_key("X", (a.astype(np.float64), rooms), {"k": 5}),
        content_key("X", (a, np.array(["a", "c"], dtype=object)), {"k": 5}),
        content_key("X", (a, rooms), {"k": 6}),
        content_key("Y", (a, rooms), {"k": 5}),
    ):
        assert other != key


@pytest.mark.slow
def test_a_query_only_sweep_builds_each_map_index_once(tmp_path, monkeypatch, built):
    """VPR-C-style cells share the clean map: the last localizer is reused for them."""
    from vprbench import cells

    data = with_index(kind="ivf", nprobe=1)
    data["sweep"] = {
        "perturbations": [{"name": "gaussian_noise", "levels": [0, 10, 20], "apply_to": "queries"}]
    }
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["run", str(path), "--results", str(tmp_path / "r"), "-q"]) == 0
    summary = pd.read_csv(tmp_path / "r" / "tiny-ann" / "summary.csv")
    assert summary["cell"].nunique() == 6  # 2 describers x 3 levels
    assert len(built) == 2 * 2  # per describer: the approximate rooms and the exact ones
    # and the records are those of a run that builds every cell's own
    monkeypatch.setattr(cells, "LOCALIZERS", FreshLocalizers())
    assert main(["run", str(path), "--results", str(tmp_path / "fresh"), "-q"]) == 0
    reused = pd.read_csv(tmp_path / "r" / "tiny-ann" / "queries.csv").drop(columns="search_ms")
    fresh = pd.read_csv(tmp_path / "fresh" / "tiny-ann" / "queries.csv").drop(columns="search_ms")
    pd.testing.assert_frame_equal(reused, fresh)
    assert len(built) == 2 * 2 + 6 * 2


class FreshLocalizers(LocalizerCache):
    def get(self, cls, *arrays, **options):
        return cls(*arrays, **options)


def test_the_localizer_cache_gives_every_thread_the_localizer_of_its_map(fast_switching):
    """Cell tasks of a multi-threaded Dask worker share the cache (its lock)."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    class Slow:
        def __init__(self, map_fine):
            time.sleep(0.002)  # a build long enough for the threads to interleave
            self.map_fine = map_fine

    cache = LocalizerCache()
    maps = [np.full((3, 2), i, np.float32) for i in range(4)]

    def task(i):
        return all(np.array_equal(cache.get(Slow, maps[i]).map_fine, maps[i]) for _ in range(50))

    with ThreadPoolExecutor(4) as pool:
        assert all(pool.map(task, range(4)))
