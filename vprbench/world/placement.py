"""Placement state of one room while it is furnished: free wall stretches and floor.

Furniture stands against walls and never in front of a door, which leaves a free central
area for the camera route (``RoomCtx.clearance`` records how deep furniture reaches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vprbench.world.plan import RGB, Decal, EdgeDecal, Face, RoomPlan, Segment, box, box_polygon

Rect = tuple[float, float, float, float]


def _overlaps(a: Rect, b: Rect, margin: float = 0.0) -> bool:
    return not (
        a[2] + margin <= b[0]
        or b[2] + margin <= a[0]
        or a[3] + margin <= b[1]
        or b[3] + margin <= a[1]
    )


@dataclass
class RoomCtx:
    """Placement state of one room while it is being furnished."""

    index: int
    room: RoomPlan
    rng: np.random.Generator
    sides: list[str]  # per side: "door", "exterior" or "interior"
    door_zones: list[Rect]  # floor kept free in front of doors
    door_spans: list[list[tuple[float, float]]]  # per side, arc-length gaps of doors
    segments: list[Segment] = field(default_factory=list)
    edge_decals: list[EdgeDecal] = field(default_factory=list)
    footprints: list[np.ndarray] = field(default_factory=list)
    caps: list[RGB] = field(default_factory=list)
    boxes: list[Rect] = field(default_factory=list)
    wall_used: list[list[tuple[float, float, float, float]]] = field(
        default_factory=lambda: [[], [], [], []]
    )
    clearance: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])

    def face(self, material: str, color: RGB) -> Face:
        return Face(material, color, int(self.rng.integers(1 << 30)), self.index)

    def frame(self, side: int, s: float, depth: float) -> tuple[float, float, float, float]:
        """World point at arc s on ``side`` moved ``depth`` into the room, and edge angle."""
        (ax, ay), (bx, by) = self.room.edge(side)
        length = self.room.edge_length(side)
        ex, ey = (bx - ax) / length, (by - ay) / length
        return ax + ex * s - ey * depth, ay + ey * s + ex * depth, math.atan2(ey, ex), length

    def free_along(
        self, side: int, width: float, depth: float, tall: bool, where: str = "any"
    ) -> float | None:
        """A free arc position for an item of ``width`` x ``depth`` against ``side``."""
        length = self.room.edge_length(side)
        candidates = np.arange(width / 2 + 0.05, length - width / 2 - 0.05 + 1e-9, 0.1)
        if len(candidates) == 0:
            return None
        if where == "start":
            order = candidates
        elif where == "end":
            order = candidates[::-1]
        elif where == "middle":
            order = candidates[np.argsort(np.abs(candidates - length / 2))]
        else:
            order = candidates[self.rng.permutation(len(candidates))]
        for s in order:
            rect = self._rect(side, s, width, depth)
            if any(_overlaps(rect, z) for z in self.door_zones):
                continue
            if any(_overlaps(rect, b, 0.04) for b in self.boxes):
                continue
            if tall and self._hits_wall_item(side, s - width / 2, s + width / 2, 0.8, 2.0):
                continue
            return float(s)
        return None

    def _rect(self, side: int, s: float, width: float, depth: float) -> Rect:
        cx, cy, ang, _ = self.frame(side, s, depth / 2 + 0.02)
        poly = box_polygon(cx, cy, width, depth, ang)
        return (poly[:, 0].min(), poly[:, 1].min(), poly[:, 0].max(), poly[:, 1].max())

    def _hits_wall_item(self, side: int, s0: float, s1: float, z0: float, z1: float) -> bool:
        for u0, u1, w0, w1 in self.wall_used[side]:
            if u0 < s1 and s0 < u1 and w0 < z1 and z0 < w1:
                return True
        return any(g0 - 0.1 < s1 and s0 < g1 + 0.1 for g0, g1 in self.door_spans[side])

    def place(
        self,
        side: int,
        s: float,
        width: float,
        depth: float,
        z0: float,
        z1: float,
        outer: Face | list[Face],
        cap: RGB,
        gap: float = 0.02,
    ) -> None:
        """A box against ``side`` centred at arc ``s``."""
        cx, cy, ang, _ = self.frame(side, s, depth / 2 + gap)
        cap_face = Face("cap", cap, 0, self.index)
        self.segments += box(cx, cy, width, depth, z0, z1, outer, cap_face, ang)
        self.boxes.append(self._rect(side, s, width, depth))
        if z0 < 0.05:
            self.footprints.append(box_polygon(cx, cy, width, depth, ang))
            self.caps.append(cap)
        self.clearance[side] = max(self.clearance[side], depth + gap)
        if z1 > 0.8:
            self.wall_used[side].append((s - width / 2, s + width / 2, z0, z1))

    def place_free(
        self,
        side: int,
        width: float,
        depth: float,
        z0: float,
        z1: float,
        outer: Face | list[Face],
        cap: RGB,
        where: str = "any",
    ) -> float | None:
        s = self.free_along(side, width, depth, z1 > 0.8, where)
        if s is not None:
            self.place(side, s, width, depth, z0, z1, outer, cap)
        return s

    def panel(
        self,
        side: int,
        s: float,
        width: float,
        depth: float,
        z0: float,
        z1: float,
        front: Face,
        back: Face,
    ) -> None:
        """A thin two-sided panel parallel to ``side`` (front faces into the room)."""
        ax, ay, ang, _ = self.frame(side, s - width / 2, depth)
        bx, by = ax + width * math.cos(ang), ay + width * math.sin(ang)
        self.segments.append(Segment((ax, ay), (bx, by), z0, z1, front, back, "furniture"))

    def decal(
        self,
        side: int,
        kind: str,
        s0: float,
        s1: float,
        z0: float,
        z1: float,
        color: RGB = (1.0, 1.0, 1.0),
        seed: int | None = None,
    ) -> None:
        seed = int(self.rng.integers(1 << 30)) if seed is None else seed
        self.edge_decals.append(
            EdgeDecal(self.index, side, Decal(kind, s0, s1, z0, z1, color, seed))
        )
        self.wall_used[side].append((s0, s1, z0, z1))

    def decal_free(
        self,
        side: int,
        kind: str,
        width: float,
        z0: float,
        z1: float,
        color: RGB = (1.0, 1.0, 1.0),
        where: str = "any",
    ) -> bool:
        length = self.room.edge_length(side)
        candidates = np.arange(width / 2 + 0.15, length - width / 2 - 0.15 + 1e-9, 0.1)
        if where == "middle":
            candidates = candidates[np.argsort(np.abs(candidates - length / 2))]
        else:
            candidates = candidates[self.rng.permutation(len(candidates))]
        for s in candidates:
            if not self._hits_wall_item(side, s - width / 2 - 0.1, s + width / 2 + 0.1, z0, z1):
                self.decal(side, kind, s - width / 2, s + width / 2, z0, z1, color)
                return True
        return False

    def sides_of(self, kind: str) -> list[int]:
        return [i for i, k in enumerate(self.sides) if k == kind]

    def inner(self, side: int) -> bool:
        return self.sides[side] != "door"
