"""The descriptor cache against a reference describer: counters, positions, damage, isolation."""

from __future__ import annotations

import hashlib
import multiprocessing
import os
from pathlib import Path

import numpy as np
import pytest

from vprbench.cache import DescriptorCache
from vprbench.errors import VPRBenchError

D = 6
KEY = DescriptorCache.key("describer:abc", "dataset:123", "gaussian_noise:42", 7)
OTHER = DescriptorCache.key("describer:abc", "dataset:123", "gaussian_noise:42", 8)


def reference(image_id: str, salt: str = "") -> np.ndarray:
    """The descriptor a deterministic fake describer gives ``image_id``: (D,) float32."""
    seed = int.from_bytes(hashlib.sha256((salt + image_id).encode()).digest()[:8], "little")
    return np.random.default_rng(seed).standard_normal(D).astype(np.float32)


def references(ids: list[str], salt: str = "") -> np.ndarray:
    return np.stack([reference(i, salt) for i in ids])


class Describer:
    """A ``compute`` for ``ids`` that records the positions of every call."""

    def __init__(self, ids: list[str], salt: str = "", dim: int = D) -> None:
        self.ids, self.salt, self.dim = ids, salt, dim
        self.calls: list[list[int]] = []

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        assert positions.dtype == np.int64
        self.calls.append(positions.tolist())
        rows = [reference(self.ids[p], self.salt) for p in positions]
        out = np.stack(rows) if rows else np.empty((0, D), np.float32)
        return np.resize(out, (len(rows), self.dim)).astype(np.float32)


def never(positions: np.ndarray) -> np.ndarray:
    raise AssertionError(f"compute called with {positions.tolist()}")


def chunks(root: Path, key: str = KEY) -> list[Path]:
    return sorted((root / key[:2] / key).glob("[!.]*.chunk"))


def ids_of(n: int, prefix: str = "img") -> list[str]:
    return [f"{prefix}-{i:03d}" for i in range(n)]


# --- hits, misses, positions ---------------------------------------------------------------


def test_miss_then_hit(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    ids = ids_of(5)
    compute = Describer(ids)
    first = cache.get(KEY, ids, compute)
    assert compute.calls == [[0, 1, 2, 3, 4]]
    assert first.dtype == np.float32 and first.shape == (5, D)
    np.testing.assert_array_equal(first, references(ids))
    assert cache.stats.as_dict() == {"described": 5, "hits": 0, "recomputed": 0}

    second = cache.get(KEY, ids, never)
    np.testing.assert_array_equal(second, first)
    assert cache.stats.as_dict() == {"described": 5, "hits": 5, "recomputed": 0}
    assert len(chunks(tmp_path)) == 1


def test_partial_overlap_computes_only_missing_positions(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    cache.get(KEY, ["a", "b", "c"], Describer(["a", "b", "c"]))
    ids = ["d", "b", "e", "a", "f"]
    compute = Describer(ids)
    out = cache.get(KEY, ids, compute)
    assert compute.calls == [[0, 2, 4]]
    np.testing.assert_array_equal(out, references(ids))
    assert cache.stats.as_dict() == {"described": 6, "hits": 2, "recomputed": 0}
    assert len(chunks(tmp_path)) == 2  # appended as a new chunk, the first one untouched


def test_order_and_duplicates(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    ids = ["c", "a", "c", "b", "a"]
    compute = Describer(ids)
    out = cache.get(KEY, ids, compute)
    assert compute.calls == [[0, 1, 3]]  # first occurrence of each, in ids order
    np.testing.assert_array_equal(out, references(ids))
    assert cache.stats.described == 3 and cache.stats.hits == 0

    again = ["b", "b", "z", "c", "z"]
    compute = Describer(again)
    out = cache.get(KEY, again, compute)
    assert compute.calls == [[2]]
    np.testing.assert_array_equal(out, references(again))
    assert cache.stats.as_dict() == {"described": 4, "hits": 2, "recomputed": 0}


def test_returned_array_is_a_copy(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    out = cache.get(KEY, ["a", "b"], Describer(["a", "b"]))
    out[:] = 0
    np.testing.assert_array_equal(cache.get(KEY, ["a", "b"], never), references(["a", "b"]))


def test_empty_ids(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    assert cache.get(KEY, [], never).shape == (0, 0)  # D unknown before anything is stored
    cache.get(KEY, ["a"], Describer(["a"]))
    assert cache.get(KEY, [], never).shape == (0, D)
    assert cache.stats.as_dict() == {"described": 1, "hits": 0, "recomputed": 0}


# --- persistence, memory, isolation --------------------------------------------------------


def test_persists_across_instances(tmp_path: Path) -> None:
    ids = ids_of(8)
    DescriptorCache(tmp_path).get(KEY, ids, Describer(ids))
    later = DescriptorCache(tmp_path)
    out = later.get(KEY, ids[::-1], never)
    np.testing.assert_array_equal(out, references(ids[::-1]))
    assert later.stats.as_dict() == {"described": 0, "hits": 8, "recomputed": 0}


def test_memory_keeps_blocks_and_no_memory_rereads(tmp_path: Path) -> None:
    ids = ids_of(4)
    kept = DescriptorCache(tmp_path)
    unkept = DescriptorCache(tmp_path, memory=False)
    kept.get(KEY, ids, Describer(ids))
    np.testing.assert_array_equal(unkept.get(KEY, ids, never), references(ids))
    for path in chunks(tmp_path):
        path.unlink()
    np.testing.assert_array_equal(kept.get(KEY, ids, never), references(ids))  # from RAM
    compute = Describer(ids)
    unkept.get(KEY, ids, compute)  # memory=False went back to the (now empty) disk
    assert compute.calls == [[0, 1, 2, 3]]


def test_memory_block_sees_chunks_of_other_writers(tmp_path: Path) -> None:
    reader, writer = DescriptorCache(tmp_path), DescriptorCache(tmp_path)
    reader.get(KEY, ["a"], Describer(["a"]))
    writer.get(KEY, ["b", "c"], Describer(["b", "c"]))
    ids = ["a", "b", "c", "d"]
    compute = Describer(ids)
    np.testing.assert_array_equal(reader.get(KEY, ids, compute), references(ids))
    assert compute.calls == [[3]]
    assert reader.stats.as_dict() == {"described": 2, "hits": 3, "recomputed": 0}


def test_earliest_chunk_wins_when_two_writers_described_one_id(tmp_path: Path) -> None:
    early, late = DescriptorCache(tmp_path), DescriptorCache(tmp_path)
    describe_late = Describer(["a"], salt="late")

    def concurrent(positions: np.ndarray) -> np.ndarray:  # early writes "a" meanwhile
        early.get(KEY, ["a"], Describer(["a"], salt="early"))
        return describe_late(positions)

    np.testing.assert_array_equal(late.get(KEY, ["a"], concurrent), references(["a"], "late"))
    assert len(chunks(tmp_path)) == 2
    for _ in range(2):
        fresh = DescriptorCache(tmp_path)
        np.testing.assert_array_equal(fresh.get(KEY, ["a"], never), references(["a"], "early"))


def test_root_none_is_memory_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    cache = DescriptorCache(None)
    ids = ids_of(3)
    compute = Describer(ids)
    cache.get(KEY, ids, compute)
    np.testing.assert_array_equal(cache.get(KEY, ids, never), references(ids))
    assert compute.calls == [[0, 1, 2]]
    assert cache.stats.as_dict() == {"described": 3, "hits": 3, "recomputed": 0}
    assert list(tmp_path.iterdir()) == [] and cache.size_bytes() == 0

    nothing = DescriptorCache(None, memory=False)
    compute = Describer(ids)
    nothing.get(KEY, ids, compute)
    nothing.get(KEY, ids, compute)
    assert compute.calls == [[0, 1, 2], [0, 1, 2]]


def test_keys_are_isolated(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    ids = ids_of(3)
    first, second = Describer(ids, salt="one"), Describer(ids, salt="two")
    np.testing.assert_array_equal(cache.get(KEY, ids, first), references(ids, "one"))
    np.testing.assert_array_equal(cache.get(OTHER, ids, second), references(ids, "two"))
    later = DescriptorCache(tmp_path)
    np.testing.assert_array_equal(later.get(KEY, ids, never), references(ids, "one"))
    np.testing.assert_array_equal(later.get(OTHER, ids, never), references(ids, "two"))
    assert len(first.calls) == len(second.calls) == 1


# --- damaged chunks ------------------------------------------------------------------------


def _flip(offset_from_end: int):
    def damage(path: Path) -> None:
        blob = bytearray(path.read_bytes())
        blob[-offset_from_end] ^= 0x40
        path.write_bytes(bytes(blob))

    return damage


def _flip_in_header(path: Path) -> None:
    blob = path.read_bytes()
    at = blob.index(b'"sha256":"') + len(b'"sha256":"')
    digit = b"0" if blob[at : at + 1] != b"0" else b"1"
    path.write_bytes(blob[:at] + digit + blob[at + 1 :])


def _truncate_data(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:-5])


def _pad(path: Path) -> None:
    path.write_bytes(path.read_bytes() + b"\0\0\0\0")


READABLE_HEADER = {
    "flip last byte": _flip(1),
    "flip a middle descriptor byte": _flip(3 * D * 4 // 2),
    "flip the checksum": _flip_in_header,
    "truncate the descriptors": _truncate_data,
    "trailing bytes": _pad,
}


@pytest.mark.parametrize("damage", READABLE_HEADER.values(), ids=READABLE_HEADER.keys())
def test_damaged_chunk_is_recomputed_and_counted(tmp_path: Path, damage) -> None:
    kept, damaged = ["k0", "k1"], ["d0", "d1", "d2"]
    DescriptorCache(tmp_path).get(KEY, kept, Describer(kept))
    DescriptorCache(tmp_path).get(KEY, damaged, Describer(damaged))
    good_chunk, bad_chunk = chunks(tmp_path)  # names start with the write time
    damage(bad_chunk)

    cache = DescriptorCache(tmp_path)
    ids = ["d2", "k1", "d0", "x", "d1", "k0"]
    compute = Describer(ids)
    np.testing.assert_array_equal(cache.get(KEY, ids, compute), references(ids))
    assert compute.calls == [[0, 2, 3, 4]]
    assert cache.stats.as_dict() == {"described": 4, "hits": 2, "recomputed": 3}
    assert not bad_chunk.exists() and good_chunk.exists()

    after = DescriptorCache(tmp_path)
    np.testing.assert_array_equal(after.get(KEY, ids, never), references(ids))
    assert after.stats.as_dict() == {"described": 0, "hits": 6, "recomputed": 0}


def test_chunk_of_another_block_is_rejected(tmp_path: Path) -> None:
    ids = ["a", "b"]
    DescriptorCache(tmp_path).get(OTHER, ids, Describer(ids, salt="other"))
    (tmp_path / KEY[:2] / KEY).mkdir(parents=True)
    (stray,) = chunks(tmp_path, OTHER)
    stray.rename(tmp_path / KEY[:2] / KEY / stray.name)  # a chunk of OTHER, filed under KEY
    cache = DescriptorCache(tmp_path)
    np.testing.assert_array_equal(cache.get(KEY, ids, Describer(ids)), references(ids))
    assert cache.stats.as_dict() == {"described": 2, "hits": 0, "recomputed": 2}


LOST_HEADER = {
    "empty file": lambda path: path.write_bytes(b""),
    "cut inside the header": lambda path: path.write_bytes(path.read_bytes()[:40]),
    "wrong magic": lambda path: path.write_bytes(b"X" + path.read_bytes()[1:]),
    "deleted": lambda path: path.unlink(),
}


@pytest.mark.parametrize("damage", LOST_HEADER.values(), ids=LOST_HEADER.keys())
def test_chunk_without_a_header_is_a_plain_miss(tmp_path: Path, damage) -> None:
    ids = ids_of(3)
    DescriptorCache(tmp_path).get(KEY, ids, Describer(ids))
    (chunk,) = chunks(tmp_path)
    damage(chunk)
    cache = DescriptorCache(tmp_path)
    compute = Describer(ids)
    np.testing.assert_array_equal(cache.get(KEY, ids, compute), references(ids))
    assert compute.calls == [[0, 1, 2]]
    # which ids a headerless chunk held is unknown, so they are misses, not recomputations
    assert cache.stats.as_dict() == {"described": 3, "hits": 0, "recomputed": 0}
    assert chunk not in chunks(tmp_path) and len(chunks(tmp_path)) == 1


def test_temporaries_of_a_killed_writer_are_ignored(tmp_path: Path) -> None:
    folder = tmp_path / KEY[:2] / KEY
    folder.mkdir(parents=True)
    (folder / ".0001-abc.chunk.k2j3.chunk").write_bytes(b"VPRBENCH-DESC-1\n half")
    cache = DescriptorCache(tmp_path)
    compute = Describer(["a"])
    cache.get(KEY, ["a"], compute)
    assert compute.calls == [[0]] and cache.stats.recomputed == 0
    assert (folder / ".0001-abc.chunk.k2j3.chunk").exists()  # may be another writer's


# --- bad input -----------------------------------------------------------------------------


def test_dimension_mismatch(tmp_path: Path) -> None:
    DescriptorCache(tmp_path).get(KEY, ["a"], Describer(["a"]))
    size = DescriptorCache(tmp_path).size_bytes()
    cache = DescriptorCache(tmp_path)
    with pytest.raises(VPRBenchError, match="dimension 7, the block stores 6"):
        cache.get(KEY, ["a", "b"], Describer(["a", "b"], dim=D + 1))
    assert DescriptorCache(tmp_path).size_bytes() == size  # nothing was written
    assert cache.stats.described == 0


@pytest.mark.parametrize(
    ("result", "message"),
    [
        (np.zeros((2, D), np.float64), "float32"),
        (np.zeros((3, D), np.float32), "for 2 images"),
        (np.zeros((2, 0), np.float32), "for 2 images"),
        (np.zeros(2 * D, np.float32), "2-D"),
        ([[0.0] * D] * 2, "2-D float32"),
    ],
)
def test_bad_compute_result(tmp_path: Path, result, message: str) -> None:
    cache = DescriptorCache(tmp_path)
    with pytest.raises(VPRBenchError, match=message):
        cache.get(KEY, ["a", "b"], lambda positions: result)
    assert cache.size_bytes() == 0 and cache.stats.described == 0


def test_bad_key_and_ids(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    for key in ["../../etc", KEY.upper(), KEY[:-1], 5]:
        with pytest.raises(VPRBenchError, match="cache key"):
            cache.get(key, ["a"], never)
    with pytest.raises(VPRBenchError, match="image ids must be strings"):
        cache.get(KEY, ["a", 3], never)


# --- keys ----------------------------------------------------------------------------------


def test_key_is_stable() -> None:
    key = DescriptorCache.key("efficientnet-lite0:abc", "synth-office-a:123", "noise:42", 7)
    assert key == "6dd4c6be0704fe90cb2d16643f27d0958eeb5dd55f3d05a847d3aecda5f9de04"


def test_key_changes_with_every_part() -> None:
    base = ("describer", "dataset", "perturbation", 0)
    keys = {DescriptorCache.key(*base)}
    for i, other in enumerate(["describer2", "dataset2", "perturbation2", 1]):
        parts = list(base)
        parts[i] = other
        keys.add(DescriptorCache(None).key(*parts))
    keys.add(DescriptorCache.key("describer", "dataset", "perturbation", None))
    assert len(keys) == 6
    assert DescriptorCache.key(*base) == DescriptorCache.key(*base)
    assert DescriptorCache.key(*base) == DescriptorCache.key(*base[:3], np.int64(0))


def test_identity_perturbation_ignores_its_seed() -> None:
    clean = DescriptorCache.key("describer", "dataset", "none", None)
    assert DescriptorCache.key("describer", "dataset", "none", 3) == clean


@pytest.mark.parametrize(
    "parts",
    [("", "d", "p", None), ("a", None, "p", None), ("a", "d", "p", 1.5), ("a", "d", "p", True)],
)
def test_key_rejects_bad_parts(parts) -> None:
    with pytest.raises(VPRBenchError):
        DescriptorCache.key(*parts)


# --- housekeeping --------------------------------------------------------------------------


def test_size_clear_and_compact(tmp_path: Path) -> None:
    cache = DescriptorCache(tmp_path)
    for part in (ids_of(3, "a"), ids_of(2, "b"), ids_of(4, "a")):  # the last overlaps the first
        cache.get(KEY, part, Describer(part))
    cache.get(OTHER, ["z"], Describer(["z"]))
    (tmp_path / "renders").mkdir()
    (tmp_path / "renders" / "keep.npy").write_bytes(b"not ours")
    on_disk = sum(p.stat().st_size for p in tmp_path.rglob("*.chunk"))
    assert cache.size_bytes() == on_disk
    assert cache.size_bytes(KEY) + cache.size_bytes(OTHER) == on_disk
    assert len(chunks(tmp_path)) == 3

    cache.compact(KEY)
    assert len(chunks(tmp_path)) == 1
    ids = ids_of(4, "a") + ids_of(2, "b")
    fresh = DescriptorCache(tmp_path)
    np.testing.assert_array_equal(fresh.get(KEY, ids, never), references(ids))
    np.testing.assert_array_equal(cache.get(KEY, ids, never), references(ids))

    cache.clear(KEY)
    assert not (tmp_path / KEY[:2] / KEY).exists() and cache.size_bytes(OTHER) > 0
    compute = Describer(["a-000"])
    cache.get(KEY, ["a-000"], compute)  # gone from memory too
    assert compute.calls == [[0]]
    cache.clear()
    assert cache.size_bytes() == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["renders"]


def _write_many(root: str, start: int) -> None:
    cache = DescriptorCache(Path(root), memory=False)
    for i in range(start, start + 12):
        part = ids_of(i % 7 + 3)[i % 5 :]
        cache.get(KEY, part, Describer(part))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_two_processes_write_one_block(tmp_path: Path) -> None:
    context = multiprocessing.get_context("fork")
    workers = [context.Process(target=_write_many, args=(str(tmp_path), s)) for s in (0, 5)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(30)
        assert worker.exitcode == 0
    assert not [n for n in os.listdir(tmp_path / KEY[:2] / KEY) if n.startswith(".")]
    ids = ids_of(9)
    cache = DescriptorCache(tmp_path)
    np.testing.assert_array_equal(cache.get(KEY, ids, never), references(ids))
    assert cache.stats.recomputed == 0
