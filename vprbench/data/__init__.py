"""Sets of places: the data model and the adapter registry (one adapter per data layout)."""

from vprbench.data.adapter import ADAPTERS, Adapter
from vprbench.data.places import COLUMNS, EnvironmentInfo, PlaceSet, representatives, select

__all__ = [
    "ADAPTERS",
    "COLUMNS",
    "Adapter",
    "EnvironmentInfo",
    "PlaceSet",
    "representatives",
    "select",
]
