"""On-disk descriptor cache, so no image is described twice, in one run or across runs.

A *block* holds the descriptors that one describer produced for the images of one
dataset under one perturbation and seed. :meth:`DescriptorCache.key` names it. A block
is stored under ``<root>/<key[:2]>/<key>/`` as append-only *chunks*: one file for each
:meth:`~DescriptorCache.get` call that computed something. Adding images therefore
never rewrites descriptors that are already stored.

Each chunk file (``<time_ns>-<random>.chunk``: magic, header, float32 descriptors,
with a sha256 over both; :mod:`vprbench.cache_format`) that is truncated, padded,
altered or unreadable is treated as absent and deleted. The ids its header still names
count in ``stats.recomputed`` when they are described again. A chunk whose header is
lost cannot say which ids it held, so those ids count as ordinary misses.

Concurrency: ``write_atomic`` writes each chunk to a dot-prefixed temporary file,
which readers ignore, and then renames it into place. Readers therefore see a whole
chunk or nothing. Two processes that write the same block only ever add different
files, and a reader that keeps a block in memory rereads the folder for chunks it has
not seen before it describes anything. If two processes both describe the same id,
both chunks hold it, and on the next load the chunk written first wins. A
``DescriptorCache`` object is not thread-safe.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.cache_format import DamagedChunk, canonical, decode_chunk, encode_chunk
from vprbench.errors import VPRBenchError
from vprbench.results import write_atomic

#: perturbation fingerprint of the clean images; its seed is ignored, so every cell shares them
IDENTITY = "none"
#: part of every key: bump when the chunk format or the meaning of a key changes
FORMAT = "vprbench-descriptor-cache/1"

_SUFFIX = ".chunk"
_KEY = re.compile(r"[0-9a-f]{64}")


@dataclass
class CacheStats:
    """Counters of one cache object; each unique id in a ``get`` call is a hit or described."""

    described: int = 0  # images actually run through a describer
    hits: int = 0  # images whose descriptor came from the cache (disk or memory)
    recomputed: int = 0  # ids of corrupt/partial chunks described again (also in described)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def block_key(
    describer_fingerprint: str,
    dataset_fingerprint: str,
    perturbation_fingerprint: str,
    seed: int | None,
) -> str:
    """sha256 hex of the format version, the three fingerprints and the seed.

    The identity perturbation (``IDENTITY``) ignores its seed, so its seed is dropped
    and one block of clean descriptors serves every cell.
    """
    parts = {
        "describer_fingerprint": describer_fingerprint,
        "dataset_fingerprint": dataset_fingerprint,
        "perturbation_fingerprint": perturbation_fingerprint,
    }
    for name, value in parts.items():
        if not isinstance(value, str) or not value:
            raise VPRBenchError(f"{name} must be a non-empty string, got {value!r}")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise VPRBenchError(f"seed must be an integer or None, got {seed!r}")
        seed = int(seed)
    if perturbation_fingerprint == IDENTITY:
        seed = None
    payload = {
        "format": FORMAT,
        "describer": describer_fingerprint,
        "dataset": dataset_fingerprint,
        "perturbation": perturbation_fingerprint,
        "seed": seed,
    }
    return hashlib.sha256(canonical(payload)).hexdigest()


class DescriptorCache:
    """Descriptors by (block key, image id), kept on disk under ``root`` and optionally in RAM.

    ``root=None`` means no disk cache. ``memory=True`` keeps every block that has been
    loaded in RAM for the life of the object, so lookups repeated within one run do not
    read the disk again.
    """

    def __init__(self, root: Path | None, *, memory: bool = True) -> None:
        self.root = None if root is None else Path(root)
        self.memory = memory
        self.stats = CacheStats()
        self._blocks: dict[str, _Block] = {}

    key = staticmethod(block_key)

    def get(
        self, key: str, ids: Sequence[str], compute: Callable[[np.ndarray], np.ndarray]
    ) -> np.ndarray:
        """float32 ``(len(ids), D)`` in ``ids`` order; ids not in the cache are computed once.

        ``compute`` is called at most once. It receives the int64 positions in ``ids``
        of the missing ids, taking the first occurrence of each duplicate in ``ids``
        order, and must return a float32 array of shape ``(len(positions), D)``. Those
        rows are stored as one new chunk. If ``ids`` is empty and the block is empty,
        the result has shape ``(0, 0)``.
        """
        _check_key(key)
        ids = _check_ids(ids)
        block = self._blocks.get(key)
        fresh = block is None
        if block is None:
            block = _Block()
            self._refresh(key, block)
            if self.memory:
                self._blocks[key] = block
        first: dict[str, int] = {}
        for position, image_id in enumerate(ids):
            first.setdefault(image_id, position)
        missing = [p for i, p in first.items() if i not in block.index]
        if missing and not fresh and self.root is not None:
            self._refresh(key, block)  # another process may have added them since
            missing = [p for i, p in first.items() if i not in block.index]
        self.stats.hits += len(first) - len(missing)
        if missing:
            self._describe(key, block, ids, missing, compute)
        return block.gather(ids)

    def cached(self, key: str, ids: Sequence[str]) -> int:
        """How many distinct ``ids`` the block already holds (no counter changes)."""
        _check_key(key)
        block = self._blocks.get(key)
        if block is None:
            block = _Block()
            self._refresh(key, block)
        return len(set(_check_ids(ids)) & set(block.index))

    def compact(self, key: str) -> None:
        """Merge a block's chunks into one file, so that loading it opens one file, not many."""
        _check_key(key)
        if self.root is None:
            return
        block = _Block()
        self._refresh(key, block)
        if len(block.files) < 2:
            return
        ids = list(block.index)
        name = self._write(key, ids, block.gather(ids))
        for old in block.files:
            (self._dir(key) / old).unlink(missing_ok=True)
        if key in self._blocks:
            self._blocks[key].seen.add(name)

    def size_bytes(self, key: str | None = None) -> int:
        """Bytes on disk taken by every block, or by one block when ``key`` is given."""
        return sum(path.stat().st_size for path in self._chunk_files(key))

    def clear(self, key: str | None = None) -> None:
        """Delete every block, or the block ``key``, from disk and memory; other files stay."""
        if key is None:
            self._blocks.clear()
        else:
            _check_key(key)
            self._blocks.pop(key, None)
        for path in list(self._chunk_files(key)):
            path.unlink(missing_ok=True)
        for folder in self._block_dirs(key):
            for empty in (folder, folder.parent):
                try:
                    empty.rmdir()
                except OSError:  # not empty (another block, or a file that is not ours)
                    break

    def _describe(
        self,
        key: str,
        block: _Block,
        ids: list[str],
        missing: list[int],
        compute: Callable[[np.ndarray], np.ndarray],
    ) -> None:
        desc = _check_output(compute(np.asarray(missing, dtype=np.int64)), len(missing), block.dim)
        new_ids = [ids[p] for p in missing]
        self.stats.described += len(new_ids)
        redone = block.suspect.intersection(new_ids)
        self.stats.recomputed += len(redone)
        block.suspect -= redone
        if self.root is not None:
            block.seen.add(self._write(key, new_ids, desc))
        block.add(new_ids, desc)

    def _refresh(self, key: str, block: _Block) -> None:
        """Load the chunks of ``key`` that ``block`` has not seen; drop the damaged ones."""
        if self.root is None:
            return
        folder = self._dir(key)
        for _ in range(3):  # a chunk that disappears was merged by compact(): list again
            names = sorted(set(_chunk_names(folder)) - block.seen)
            vanished = False
            for name in names:
                block.seen.add(name)
                try:
                    blob = (folder / name).read_bytes()
                except FileNotFoundError:
                    vanished = True
                    continue
                except OSError:
                    blob = b""
                try:
                    chunk_ids, desc = decode_chunk(blob, key)
                except DamagedChunk as damaged:
                    block.suspect.update(damaged.ids)
                    _remove(folder / name)
                    continue
                if block.dim is not None and desc.shape[1] != block.dim:
                    raise VPRBenchError(
                        f"descriptor cache block {folder} mixes dimensions {block.dim} and "
                        f"{desc.shape[1]}; clear it"
                    )
                block.add(chunk_ids, desc)
                block.files.append(name)
            if not vanished:
                return

    def _write(self, key: str, ids: list[str], desc: np.ndarray) -> str:
        name = f"{time.time_ns():020d}-{uuid.uuid4().hex[:16]}{_SUFFIX}"
        blob = encode_chunk(key, ids, desc)
        try:
            write_atomic(self._dir(key) / name, lambda tmp: tmp.write_bytes(blob))
        except OSError as error:  # a ResourceError: one line naming the file and the cause
            raise VPRBenchError(f"descriptor cache: {error}") from None
        return name

    def _dir(self, key: str) -> Path:
        assert self.root is not None
        return self.root / key[:2] / key

    def _block_dirs(self, key: str | None) -> list[Path]:
        if self.root is None:
            return []
        if key is not None:
            return [self._dir(key)] if self._dir(key).is_dir() else []
        folders = sorted(self.root.glob("??/*"))
        return [f for f in folders if _KEY.fullmatch(f.name) and f.parent.name == f.name[:2]]

    def _chunk_files(self, key: str | None) -> Iterator[Path]:
        """Chunks and leftover temporaries (of killed writers) of the block folders."""
        for folder in self._block_dirs(key):
            for entry in _scan(folder):
                if entry.name.endswith(_SUFFIX) and entry.is_file():
                    yield Path(entry.path)


@dataclass
class _Block:
    """One block in memory: descriptor arrays and where each id's row is."""

    dim: int | None = None
    index: dict[str, tuple[int, int]] = field(default_factory=dict)  # id -> (array, row)
    arrays: list[np.ndarray] = field(default_factory=list)  # each (n_i, dim), read-only
    seen: set[str] = field(default_factory=set)  # chunk names read, written or dropped
    files: list[str] = field(default_factory=list)  # chunk names that loaded intact
    suspect: set[str] = field(default_factory=set)  # ids of damaged chunks not described again

    def add(self, ids: list[str], desc: np.ndarray) -> None:
        self.dim = desc.shape[1]
        number = len(self.arrays)
        self.arrays.append(desc)
        for row, image_id in enumerate(ids):
            self.index.setdefault(image_id, (number, row))  # the first chunk wins

    def gather(self, ids: list[str]) -> np.ndarray:
        out = np.empty((len(ids), self.dim or 0), dtype=np.float32)  # (N, D)
        if not ids:
            return out
        where = np.array([self.index[i] for i in ids], dtype=np.int64)  # (N, 2)
        for number in np.unique(where[:, 0]):
            rows = where[:, 0] == number
            out[rows] = self.arrays[number][where[rows, 1]]
        return out


def _check_key(key: str) -> None:
    if not isinstance(key, str) or not _KEY.fullmatch(key):
        raise VPRBenchError(f"cache key must be 64 lowercase hex digits from key(), got {key!r}")


def _check_ids(ids: Sequence[str]) -> list[str]:
    ids = list(ids)
    for image_id in ids:
        if not isinstance(image_id, str):
            raise VPRBenchError(f"image ids must be strings, got {image_id!r}")
    return ids


def _check_output(out: Any, n: int, dim: int | None) -> np.ndarray:
    """A private, read-only, C-ordered copy of a compute() result that passed the checks."""
    if not isinstance(out, np.ndarray) or out.dtype != np.float32 or out.ndim != 2:
        shape = getattr(out, "shape", None)
        dtype = getattr(out, "dtype", type(out).__name__)
        raise VPRBenchError(f"compute must return a 2-D float32 array, got {dtype} {shape}")
    if out.shape[0] != n or out.shape[1] < 1:
        raise VPRBenchError(f"compute returned shape {out.shape} for {n} images, want ({n}, D>0)")
    if dim is not None and out.shape[1] != dim:
        raise VPRBenchError(
            f"compute returned descriptors of dimension {out.shape[1]}, the block stores {dim}"
        )
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        raise VPRBenchError(
            f"compute returned non-finite descriptors for {int(bad.sum())} of {n} images "
            f"(first at position {int(np.flatnonzero(bad)[0])}); they are never stored"
        )
    desc = np.array(out, dtype=np.float32, order="C", copy=True)
    desc.flags.writeable = False
    return desc


def _scan(folder: Path) -> list[os.DirEntry[str]]:
    try:
        with os.scandir(folder) as entries:
            return list(entries)
    except (FileNotFoundError, NotADirectoryError):
        return []


def _chunk_names(folder: Path) -> list[str]:
    """Names of the committed chunks: temporaries of ``write_atomic`` start with a dot."""
    return [
        entry.name
        for entry in _scan(folder)
        if entry.name.endswith(_SUFFIX) and not entry.name.startswith(".") and entry.is_file()
    ]


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):  # a read-only cache: skipped again next time
        path.unlink(missing_ok=True)
