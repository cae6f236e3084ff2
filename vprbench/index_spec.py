"""Which search index a localization uses, and its parameters: plain data, read by the
protocol's schema and built by :mod:`vprbench.approximate`."""

from __future__ import annotations

from dataclasses import dataclass

from vprbench.errors import VPRBenchError

#: The index kinds and the IndexSpec parameters each one takes.
PARAMS: dict[str, tuple[str, ...]] = {
    "exact": (),
    "hnsw": ("m", "ef_construction", "ef_search"),
    "ivf": ("nlist", "nprobe"),
}
KINDS = tuple(PARAMS)


@dataclass(frozen=True)
class IndexSpec:
    """Which index a search uses, and its parameters (faiss's names).

    ``m``: HNSW links per node; ``ef_construction`` / ``ef_search``: HNSW candidate list
    while building / searching. ``nlist``: IVF lists (None: 4 sqrt(rows)); ``nprobe``:
    lists an IVF search visits.
    """

    kind: str = "exact"
    m: int = 32
    ef_construction: int = 40
    ef_search: int = 64
    nlist: int | None = None
    nprobe: int = 16

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise VPRBenchError(f"unknown search index {self.kind!r} (expected one of {KINDS})")

    @property
    def exact(self) -> bool:
        return self.kind == "exact"


EXACT = IndexSpec()
