"""The descriptor cache's chunk files: encoding, decoding and checking one chunk.

A chunk file ``<time_ns>-<random>.chunk`` holds, little-endian::

    b"VPRBENCH-DESC-1\\n"     magic (16 bytes)
    uint64                    length of the header
    header, UTF-8 JSON        {"dim", "ids", "key", "n", "sha256"}
    float32[n, dim]           the descriptors, row i for ids[i]

``sha256`` covers the header's other fields and the descriptor bytes. A chunk that is
truncated, padded, altered or unreadable is refused (:class:`DamagedChunk`, with the
ids its header still names).

:class:`vprbench.cache.DescriptorCache` writes and reads them; see it for what a
damaged chunk costs.
"""

from __future__ import annotations

import hashlib
import json
import struct
from typing import Any

import numpy as np

__all__ = ["FIELDS", "LENGTH", "MAGIC", "DamagedChunk", "canonical", "decode_chunk", "encode_chunk"]

MAGIC = b"VPRBENCH-DESC-1\n"
LENGTH = struct.Struct("<Q")
FIELDS = {"dim", "ids", "key", "n"}


class DamagedChunk(Exception):
    """A chunk failed its checks; ``ids`` are the ids its header still names (maybe none)."""

    def __init__(self, ids: list[str]) -> None:
        super().__init__(len(ids))
        self.ids = ids


def canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def _digest(fields: dict[str, Any], data: bytes | memoryview) -> str:
    hasher = hashlib.sha256(canonical(fields))
    hasher.update(data)
    return hasher.hexdigest()


def encode_chunk(key: str, ids: list[str], desc: np.ndarray) -> bytes:
    data = np.ascontiguousarray(desc, dtype="<f4").tobytes()
    fields: dict[str, Any] = {"dim": int(desc.shape[1]), "ids": ids, "key": key, "n": len(ids)}
    header = canonical({**fields, "sha256": _digest(fields, data)})
    return MAGIC + LENGTH.pack(len(header)) + header + data


def decode_chunk(blob: bytes, key: str) -> tuple[list[str], np.ndarray]:
    """``(ids, desc)`` of an intact chunk of block ``key``; else raises ``DamagedChunk``."""
    start = len(MAGIC) + LENGTH.size
    if len(blob) < start or not blob.startswith(MAGIC):
        raise DamagedChunk([])
    (size,) = LENGTH.unpack_from(blob, len(MAGIC))
    try:
        fields = json.loads(blob[start : start + size])
    except ValueError:
        raise DamagedChunk([]) from None
    ids = fields.get("ids") if isinstance(fields, dict) else None
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise DamagedChunk([])
    digest = fields.pop("sha256", None)
    n, dim = fields.get("n"), fields.get("dim")
    data = memoryview(blob)[start + size :]
    intact = (
        set(fields) == FIELDS
        and fields["key"] == key
        and type(n) is int
        and type(dim) is int
        and n == len(ids)
        and dim >= 1
        and len(data) == n * dim * 4
        and digest == _digest(fields, data)
    )
    if not intact:
        raise DamagedChunk(ids)
    desc = np.frombuffer(data, dtype="<f4").reshape(n, dim).astype(np.float32, copy=False)
    if not np.isfinite(desc).all():
        raise DamagedChunk(ids)  # never written by this cache: it refuses non-finite rows
    return ids, desc
