"""A set of places: a pandas table of image records plus a way to load their pixels."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import ProtocolError, VPRBenchError

#: Columns every adapter provides; ``source`` says how to load the pixels (a path or a key).
COLUMNS = ["id", "environment", "sequence", "condition", "role", "room", "x", "y", "yaw", "source"]


@dataclass(frozen=True)
class EnvironmentInfo:
    """What validation needs to know about an environment without loading it."""

    name: str
    conditions: tuple[str, ...]
    has_rooms: bool
    #: Conditions of the map images (the protocol's default map); empty: the first condition.
    map_conditions: tuple[str, ...] = ()
    #: The success radius the literature uses for this environment, when it is not 0.5 m.
    default_d: float | None = None
    #: The panoramas' camera model (vprbench/data/camera.py); None: unknown.
    camera: dict[str, Any] | None = field(default=None, hash=False)

    @property
    def map_default(self) -> tuple[str, ...]:
        return self.map_conditions or self.conditions[:1]


@dataclass
class PlaceSet:
    """Image records of one environment and the means to load their pixels.

    ``load(rows)`` returns uint8 RGB images (N, H, W, 3) for a slice of ``table``.
    ``room_centers`` are geometric room centres when the environment knows its floor
    plan; ``draw_plan(ax)`` draws that plan under trajectory plots.
    """

    table: pd.DataFrame
    load: Callable[[pd.DataFrame], np.ndarray]
    fingerprint: str
    info: EnvironmentInfo
    room_centers: dict[str, tuple[float, float]] | None = None
    draw_plan: Callable[[Any], None] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c for c in COLUMNS if c not in self.table.columns]
        if missing:
            raise VPRBenchError(f"place table lacks columns {missing}")
        if self.table["id"].duplicated().any():
            dup = self.table.loc[self.table["id"].duplicated(), "id"].iloc[0]
            raise VPRBenchError(f"image id {dup!r} appears twice in {self.info.name}")


def select(
    table: pd.DataFrame,
    role: str,
    conditions: Sequence[str],
    sequences: Sequence[str] | None = None,
    what: str = "queries",
) -> pd.DataFrame:
    """Rows of ``role`` under ``conditions`` (and ``sequences``); an empty result is an error."""
    mask = (table["role"] == role) & table["condition"].isin(list(conditions))
    if sequences is not None:
        mask &= table["sequence"].isin(list(sequences))
    rows = table.loc[mask].reset_index(drop=True)
    if rows.empty:
        raise ProtocolError(
            f"{what}: no {role} images for conditions {list(conditions)}"
            + (f" and sequences {list(sequences)}" if sequences is not None else "")
        )
    return rows


def representatives(
    map_table: pd.DataFrame,
    room_centers: dict[str, tuple[float, float]] | None = None,
    given: dict[str, str] | None = None,
) -> pd.DataFrame:
    """One map image per room: the one captured closest to the room's geometric centre.

    The centre is the floor plan's when known, else the centroid of the room's map
    positions. Ties go to the first image in map order, so the choice is deterministic.
    ``given`` (room -> image id, e.g. a dataset's RepImages) takes precedence for rooms
    whose named image is in the map. Returns the chosen rows of ``map_table`` (index
    preserved), ordered by room name.
    """
    chosen = []
    for room, rows in map_table.groupby("room", sort=True):
        if room == "":
            raise VPRBenchError("map images without a room cannot have room representatives")
        named = rows.index[rows["id"] == (given or {}).get(room)]
        if len(named):
            chosen.append(named[0])
            continue
        if room_centers and room in room_centers:
            cx, cy = room_centers[room]
        else:
            cx, cy = rows["x"].mean(), rows["y"].mean()
        dist = np.hypot(rows["x"].to_numpy() - cx, rows["y"].to_numpy() - cy)
        chosen.append(rows.index[int(np.argmin(dist))])
    return map_table.loc[chosen]
