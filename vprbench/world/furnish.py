"""Furnishing a layout: surfaces, doors, furniture, lamps and walls of every room.

Rooms of one *style* share their size and door (``layouts.py``); wall covering (colour
and pattern), floor tone and furniture arrangement are every room's own (renderer
version 4). Walls are built last so that the decals placed by the furnishers land on
the right segments.
"""

from __future__ import annotations

import math

import numpy as np

from vprbench.world import palette
from vprbench.world.layouts import Layout
from vprbench.world.materials import WALL_COVERINGS
from vprbench.world.noise import stable_seed
from vprbench.world.placement import Rect, RoomCtx
from vprbench.world.plan import (
    RGB,
    Door,
    EdgeDecal,
    Face,
    Lamp,
    Plan,
    RoomPlan,
    Segment,
    Surface,
    build_walls,
    neighbour_spans,
)
from vprbench.world.rooms import FLOORS, FURNISH

#: room kinds whose walls are plainly painted: tiled bathrooms, and corridors, which
#: every room opens onto
PLAIN_WALLS = ("bathroom", "corridor")


def _door_geometry(layout: Layout, i: int) -> Door:
    slot = layout.slots[i]
    parent = layout.slots[slot.parent]
    x0, y0, x1, y1 = slot.rect
    _, py0, px1, py1 = parent.rect
    if abs(y0 - py1) < 1e-6 or abs(y1 - py0) < 1e-6:  # horizontal shared wall
        y = y0 if abs(y0 - py1) < 1e-6 else y1
        x = x0 + slot.door_frac * (x1 - x0)
        normal = (0.0, 1.0) if y == y0 else (0.0, -1.0)
        center = (x, y)
    else:
        x = x0 if abs(x0 - px1) < 1e-6 else x1
        y = y0 + slot.door_frac * (y1 - y0)
        normal = (1.0, 0.0) if x == x0 else (-1.0, 0.0)
        center = (x, y)
    return Door(slot.parent, i, center, normal, slot.door_width, slot.door_leaf)


def _door_side(room: RoomPlan, door: Door) -> tuple[int, float]:
    """Side of ``room`` holding the door and its arc-length centre."""
    for side in range(4):
        (ax, ay), (bx, by) = room.edge(side)
        length = room.edge_length(side)
        ex, ey = (bx - ax) / length, (by - ay) / length
        dx, dy = door.center[0] - ax, door.center[1] - ay
        if abs(dx * ey - dy * ex) < 1e-6:
            s = dx * ex + dy * ey
            if -1e-6 <= s <= length + 1e-6:
                return side, s
    raise ValueError(f"door at {door.center} is not on a wall of {room.name}")


def furnish_layout(layout: Layout, env_seed: int) -> Plan:
    """Turn a layout into a complete static plan (walls, furniture, lamps, surfaces)."""
    rooms: list[RoomPlan] = []
    wall_faces: list[Face] = []
    # every room of a building covers its walls in its own colour and pattern (a
    # permutation of the palettes), so look-alike rooms share size and furniture but not
    # their walls; corridors and bathrooms keep plain paint
    order = np.random.default_rng(stable_seed(env_seed, "paints"))
    paints = [palette.WALL_PAINTS[k] for k in order.permutation(len(palette.WALL_PAINTS))]
    colours = [palette.FEATURES[k] for k in order.permutation(len(palette.FEATURES))]
    names = list(WALL_COVERINGS)
    coverings = [names[k] for k in order.permutation(len(names))]
    floor_turn: dict[str, int] = {}
    floor_orders: dict[str, np.ndarray] = {}
    for i, slot in enumerate(layout.slots):
        rng = np.random.default_rng(stable_seed(env_seed, "surfaces", slot.name))
        floor_mat, floor_cols = FLOORS[slot.kind]
        # rooms with one floor material take its colours in turn, so that two wooden or
        # carpeted rooms of a building differ in tone
        # (a permutation is drawn for every room and kept at a material's first room: the
        # draws fix renderer 4's tones)
        nth = floor_turn.get(floor_mat, 0)
        floor_turn[floor_mat] = nth + 1
        drawn = order.permutation(len(floor_cols))
        tones = floor_orders.setdefault(floor_mat, drawn)
        floor = Surface(
            floor_mat,
            palette.pick(rng, [floor_cols[int(tones[nth % len(floor_cols)])]]),
            int(rng.integers(1 << 30)),
            palette.pick(rng, floor_cols),
        )
        ceil_mat = "plaster" if slot.kind in ("bathroom", "kitchen", "stairs") else "acoustic"
        ceiling = Surface(
            ceil_mat, palette.pick(rng, [(0.82, 0.82, 0.80)], 0.02), int(rng.integers(1 << 30))
        )
        rooms.append(RoomPlan(slot.name, slot.kind, slot.rect, floor, ceiling))
        if slot.kind in PLAIN_WALLS:
            material, colour = "paint", paints[i % len(paints)]
        else:
            material, colour = coverings[i % len(coverings)], colours[i % len(colours)]
        colour = palette.pick(rng, [colour], 0.02)
        wall_faces.append(Face(material, colour, int(rng.integers(1 << 30)), i))
    doors = [_door_geometry(layout, i) for i, s in enumerate(layout.slots) if s.parent >= 0]
    segments: list[Segment] = []
    edge_decals: list[EdgeDecal] = []
    lamps: list[Lamp] = []
    footprints: list[np.ndarray] = []
    caps: list[RGB] = []
    for i, (slot, room) in enumerate(zip(layout.slots, rooms, strict=True)):
        sides = []
        for side in range(4):
            spans = neighbour_spans(rooms, i, side)
            covered = sum(s1 - s0 for s0, s1, _ in spans)
            sides.append("exterior" if covered < room.edge_length(side) - 0.5 else "interior")
        door_zones: list[Rect] = []
        door_spans: list[list[tuple[float, float]]] = [[], [], [], []]
        for door in doors:
            if i not in (door.a, door.b):
                continue
            side, s = _door_side(room, door)
            door_spans[side].append((s - door.width / 2, s + door.width / 2))
            if door.b == i or layout.slots[i].kind != "corridor":
                sides[side] = "door"
            nx, ny = door.normal if door.b == i else (-door.normal[0], -door.normal[1])
            cx, cy = door.center
            half, reach = door.width / 2 + 0.35, 1.2
            px, py = -ny, nx
            pts = np.array(
                [
                    (cx + px * half, cy + py * half),
                    (cx - px * half, cy - py * half),
                    (cx + px * half + nx * reach, cy + py * half + ny * reach),
                    (cx - px * half + nx * reach, cy - py * half + ny * reach),
                ]
            )
            door_zones.append((pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()))
        rng = np.random.default_rng(stable_seed(env_seed, "furnish", slot.name))
        ctx = RoomCtx(i, room, rng, sides, door_zones, door_spans)
        FURNISH[slot.kind](ctx)
        room.clearance = (ctx.clearance[0], ctx.clearance[1], ctx.clearance[2], ctx.clearance[3])
        has_window = any(d.room == i and d.decal.kind == "window" for d in ctx.edge_decals)
        room.lamps_by_day = not has_window or slot.kind in ("corridor", "hall")
        segments += ctx.segments
        edge_decals += ctx.edge_decals
        footprints += ctx.footprints
        caps += ctx.caps
        lamps += _lamps(room, i, slot.kind)
    walls = build_walls(rooms, doors, wall_faces, edge_decals, layout.ceiling)
    xs = [r.rect[0] for r in rooms] + [r.rect[2] for r in rooms]
    ys = [r.rect[1] for r in rooms] + [r.rect[3] for r in rooms]
    bbox = (min(xs), min(ys), max(xs), max(ys))
    # a low sun from the south-west shines through the south and west facades
    sun_az = math.radians(-135.0 if layout.spine[0][1] == layout.spine[1][1] else 200.0)
    return Plan(
        rooms,
        walls + segments,
        doors,
        lamps,
        bbox,
        layout.ceiling,
        sun_azimuth=sun_az,
        sun_elevation=math.radians(28.0),
        footprints=footprints,
        footprint_caps=caps,
    )


def _lamps(room: RoomPlan, index: int, kind: str) -> list[Lamp]:
    x0, y0, x1, y1 = room.rect
    w, h = x1 - x0, y1 - y0
    spacing = 2.6 if kind != "corridor" else 3.0
    nx, ny = max(1, round(w / spacing)), max(1, round(h / spacing))
    size = (0.6, 1.2) if h >= w else (1.2, 0.6)
    if kind == "corridor":
        size = (0.5, 0.5)
    out = []
    for i in range(nx):
        for j in range(ny):
            out.append(Lamp(x0 + (i + 0.5) * w / nx, y0 + (j + 0.5) * h / ny, index, size))
    return out
