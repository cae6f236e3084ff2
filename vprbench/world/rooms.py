"""Furniture and wall decoration per room kind (office, kitchen, printer area, ...).

Each function furnishes one room through its ``RoomCtx``. The context's random generator
is seeded by the room's name, so the look-alike offices of a building (one style: same
kind, size and door) get the same kinds of furniture, arranged differently. The pieces
several recipes share (windows, desks, shelves, ...) are in :mod:`vprbench.world.furniture`.
"""

from __future__ import annotations

from collections.abc import Callable

from vprbench.world import furniture, palette
from vprbench.world.placement import RoomCtx
from vprbench.world.plan import DOOR_HEIGHT, RGB, Face, Segment, box


def _office(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    ext = ctx.sides_of("exterior") or ctx.sides_of("interior")
    for side in ext[:1]:
        furniture.desk(ctx, side, "middle")
    inner = ctx.sides_of("interior")
    if inner:
        furniture.desk(ctx, int(ctx.rng.choice(inner)))
        furniture.shelf(ctx, inner[0])
        furniture.shelf(ctx, inner[-1])
        furniture.cabinet(ctx, int(ctx.rng.choice(inner)))
        wb = int(ctx.rng.choice(inner))
        ctx.decal_free(wb, "whiteboard", float(ctx.rng.uniform(1.2, 1.8)), 0.95, 1.95)
    furniture.posters(ctx, int(ctx.rng.integers(1, 4)), inner or None)
    door = ctx.sides_of("door")
    if door:
        ctx.decal_free(door[0], "board", 0.7, 1.2, 1.8, (0.62, 0.45, 0.28))
        furniture.cabinet(ctx, door[0])
    if ctx.rng.random() < 0.7 and inner:
        furniture.plant(ctx, inner[-1])


def _kitchen(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    inner = ctx.sides_of("interior") or ctx.sides_of("exterior")
    side = inner[0]
    length = ctx.room.edge_length(side)
    front = ctx.face("cupboard", palette.pick(ctx.rng, [(0.8, 0.8, 0.78), (0.55, 0.38, 0.24)]))
    top_col = palette.pick(ctx.rng, [(0.2, 0.2, 0.22), (0.45, 0.42, 0.38)])
    run = min(length - 1.2, 3.0)
    s = ctx.free_along(side, run, 0.62, False, "middle")
    if s is not None:
        ctx.place(side, s, run, 0.62, 0.0, 0.9, front, top_col)
        ctx.place(side, s, run, 0.36, 1.45, 2.15, front, (0.3, 0.3, 0.3))
        ctx.decal(side, "tiles", s - run / 2, s + run / 2, 0.9, 1.45, (0.85, 0.85, 0.82))
        cx, cy, ang, _ = ctx.frame(side, s - run / 2 + 0.35, 0.25)
        machine = ctx.face("appliance", (0.12, 0.12, 0.13))
        ctx.segments += box(
            cx, cy, 0.35, 0.4, 0.9, 1.28, machine, Face("cap", (0.1, 0.1, 0.1), 0, ctx.index), ang
        )
        cx, cy, ang, _ = ctx.frame(side, s + run / 2 - 0.4, 0.24)
        ctx.segments += box(
            cx,
            cy,
            0.5,
            0.36,
            0.9,
            1.2,
            ctx.face("appliance", (0.75, 0.75, 0.74)),
            Face("cap", (0.7, 0.7, 0.7), 0, ctx.index),
            ang,
        )
    fridge = ctx.face("appliance", (0.86, 0.86, 0.85))
    ctx.place_free(inner[-1], 0.62, 0.66, 0.0, 1.85, fridge, (0.8, 0.8, 0.8), "end")
    ext = ctx.sides_of("exterior") or inner
    table = palette.pick(ctx.rng, palette.LAMINATES)
    ctx.place_free(ext[0], 1.2, 0.75, 0.0, 0.74, ctx.face("desk", table), table, "middle")
    ctx.decal_free(inner[-1], "board", 0.9, 1.15, 1.85, (0.62, 0.45, 0.28))
    furniture.posters(ctx, 1, inner)
    ctx.decal_free(inner[-1], "clock", 0.32, 2.0, 2.32, (0.95, 0.95, 0.95))


def _printer(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    sides = ctx.sides_of("interior") + ctx.sides_of("exterior")
    copier = ctx.face("printer", (0.78, 0.78, 0.76))
    ctx.place_free(sides[0], 0.95, 0.66, 0.0, 1.08, copier, (0.7, 0.7, 0.69), "middle")
    ctx.place_free(
        sides[-1], 0.7, 0.6, 0.0, 0.95, ctx.face("printer", (0.3, 0.3, 0.32)), (0.28, 0.28, 0.3)
    )
    furniture.shelf(ctx, sides[-1], paper=True)
    ctx.decal_free(sides[0], "pigeonholes", 1.2, 1.25, 2.0, (0.6, 0.5, 0.36))
    if len(sides) > 1:
        furniture.cabinet(ctx, sides[1], tall=True)
    ctx.decal_free(sides[-1], "board", 0.8, 1.2, 1.8, (0.62, 0.45, 0.28))
    bin_face = ctx.face("plastic", palette.pick(ctx.rng, [(0.1, 0.3, 0.6), (0.7, 0.6, 0.1)]))
    ctx.place_free(sides[0], 0.4, 0.4, 0.0, 0.6, bin_face, (0.08, 0.08, 0.08))


def _bathroom(ctx: RoomCtx) -> None:
    for side in ctx.sides_of("exterior"):
        length = ctx.room.edge_length(side)
        ctx.decal(side, "window", length / 2 - 0.4, length / 2 + 0.4, 1.7, 2.3, (0.9, 0.9, 0.9))
    for side in range(4):
        ctx.decal(side, "tiles", 0.0, ctx.room.edge_length(side), 0.0, 1.95, (0.82, 0.84, 0.84))
    far = [s for s in range(4) if ctx.sides[(s + 2) % 4] == "door"]
    side_walls = [s for s in range(4) if ctx.sides[s] != "door" and s not in far]
    if side_walls:
        side = side_walls[0]
        vanity = ctx.face("cupboard", (0.85, 0.85, 0.84))
        s = ctx.place_free(side, 1.2, 0.5, 0.0, 0.85, vanity, (0.92, 0.92, 0.92), "middle")
        if s is not None:
            ctx.decal(side, "mirror", s - 0.55, s + 0.55, 1.1, 1.85, (0.7, 0.75, 0.78))
    if far:
        side = far[0]
        length = ctx.room.edge_length(side)
        depth = 1.3
        n = max(1, min(3, int((length - 0.2) / 0.95)))
        stall_w = (length - 0.2) / n
        panel = ctx.face("laminate", palette.pick(ctx.rng, palette.ACCENTS, 0.05))
        for k in range(n):
            s0 = 0.1 + k * stall_w
            # side partition, perpendicular to the wall
            ax, ay, _, _ = ctx.frame(side, s0 + stall_w, 0.0)
            bx, by, _, _ = ctx.frame(side, s0 + stall_w, depth)
            ctx.segments.append(Segment((ax, ay), (bx, by), 0.12, 2.0, panel, panel, "furniture"))
            ctx.panel(side, s0 + stall_w / 2, stall_w - 0.02, depth, 0.12, 2.0, panel, panel)
        ctx.clearance[side] = depth
        ctx.boxes.append(ctx._rect(side, length / 2, length, depth))
    ctx.decal_free(
        side_walls[-1] if side_walls else 0, "dispenser", 0.3, 1.2, 1.55, (0.85, 0.85, 0.85)
    )


def _meeting(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    inner = ctx.sides_of("interior") or ctx.sides_of("exterior")
    ctx.decal_free(inner[0], "screen", 1.6, 1.0, 1.9, (0.05, 0.05, 0.06), "middle")
    if len(inner) > 1:
        ctx.decal_free(inner[1], "whiteboard", 1.8, 0.95, 1.95)
    table = palette.pick(ctx.rng, palette.WOODS)
    ctx.place_free(inner[-1], 2.0, 0.8, 0.0, 0.74, ctx.face("wood", table), table, "middle")
    furniture.posters(ctx, 2, inner)
    furniture.plant(ctx, inner[0])


def _stairs(ctx: RoomCtx) -> None:
    furniture.windows(ctx, big=True)
    inner = ctx.sides_of("interior") or ctx.sides_of("door")
    side = inner[0]
    stone = ctx.face("stone", (0.55, 0.55, 0.53))
    length = ctx.room.edge_length(side)
    run = min(length - 0.6, 2.6)
    steps = 9
    for k in range(steps):
        s = 0.3 + (k + 0.5) * run / steps
        ctx.place(side, s, run / steps, 1.1, 0.0, 0.17 * (k + 1), stone, (0.6, 0.6, 0.58))
    ax, ay, _, _ = ctx.frame(side, 0.3, 1.12)
    bx, by, _, _ = ctx.frame(side, 0.3 + run, 1.12)
    rail = ctx.face("metal", (0.35, 0.35, 0.37))
    ctx.segments.append(
        Segment((ax, ay), (bx, by), 0.95, 1.02 + 0.17 * steps * 0.6, rail, rail, "furniture")
    )
    ctx.decal_free(inner[-1], "sign", 0.4, 1.6, 1.9, (0.1, 0.55, 0.25))
    ctx.decal_free(inner[-1], "extinguisher", 0.25, 0.3, 0.9, (0.75, 0.08, 0.06))
    bench = ctx.face("wood", palette.pick(ctx.rng, palette.WOODS))
    ctx.place_free(inner[-1], 1.4, 0.42, 0.0, 0.45, bench, bench.color)


def _lounge(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    inner = ctx.sides_of("interior") or ctx.sides_of("exterior")
    fabric = palette.pick(ctx.rng, palette.FABRICS)
    for side in inner[:2]:
        s = ctx.place_free(side, 1.9, 0.8, 0.0, 0.45, ctx.face("fabric", fabric), fabric)
        if s is not None:
            ctx.place(side, s, 1.9, 0.22, 0.0, 0.85, ctx.face("fabric", fabric), fabric)
    vend = ctx.face("vending", (0.6, 0.1, 0.1))
    ctx.place_free(inner[-1], 0.9, 0.8, 0.0, 1.85, vend, (0.5, 0.08, 0.08), "end")
    furniture.posters(ctx, 2, inner)
    furniture.plant(ctx, inner[0])


def _storage(ctx: RoomCtx) -> None:
    for side in ctx.sides_of("interior") + ctx.sides_of("exterior"):
        for _ in range(3):
            furniture.shelf(ctx, side)
        furniture.cabinet(ctx, side, tall=True)


def _lab(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    metal = (0.5, 0.52, 0.55)
    for side in (ctx.sides_of("interior") + ctx.sides_of("exterior"))[:2]:
        length = ctx.room.edge_length(side)
        run = min(length - 1.0, 3.2)
        s = ctx.place_free(
            side, run, 0.8, 0.0, 0.9, ctx.face("cabinet", metal), (0.35, 0.36, 0.38), "middle"
        )
        if s is None:
            continue
        for k in range(3):
            col = palette.pick(ctx.rng, [(0.2, 0.2, 0.22), (0.7, 0.7, 0.68), (0.3, 0.35, 0.5)])
            cx, cy, ang, _ = ctx.frame(side, s - run / 3 + k * run / 3, 0.35)
            h = float(ctx.rng.uniform(1.15, 1.45))
            ctx.segments += box(
                cx,
                cy,
                float(ctx.rng.uniform(0.35, 0.6)),
                0.45,
                0.9,
                h,
                ctx.face("appliance", col),
                Face("cap", col, 0, ctx.index),
                ang,
            )
    inner = ctx.sides_of("interior") or ctx.sides_of("exterior")
    furniture.shelf(ctx, inner[-1])
    furniture.cabinet(ctx, inner[-1], tall=True)
    ctx.decal_free(inner[-1], "whiteboard", 1.6, 0.95, 1.95)
    furniture.posters(ctx, 1, inner)
    robot = ctx.face("plastic", (0.8, 0.45, 0.1))
    ctx.place_free(inner[0], 0.55, 0.55, 0.0, 0.5, robot, (0.25, 0.25, 0.25))


def _terminal(ctx: RoomCtx) -> None:
    furniture.windows(ctx)
    for side in ctx.sides_of("interior") + ctx.sides_of("exterior"):
        for _ in range(3):
            furniture.desk(ctx, side)
    furniture.posters(ctx, 1, ctx.sides_of("interior") or None)


def _hall(ctx: RoomCtx) -> None:
    furniture.windows(ctx, big=True)
    ext = ctx.sides_of("exterior")
    desk = ctx.face("desk", (0.55, 0.36, 0.22))
    if ext:
        ctx.place_free(ext[-1], 2.2, 0.7, 0.0, 1.05, desk, (0.7, 0.6, 0.5), "start")
    fabric = palette.pick(ctx.rng, palette.FABRICS)
    for side in ext[:2]:
        s = ctx.place_free(side, 2.0, 0.8, 0.0, 0.45, ctx.face("fabric", fabric), fabric)
        if s is not None:
            ctx.place(side, s, 2.0, 0.22, 0.0, 0.85, ctx.face("fabric", fabric), fabric)
    side = (ctx.sides_of("interior") or ctx.sides_of("door"))[0]
    ctx.place_free(
        side, 0.9, 0.8, 0.0, 1.85, ctx.face("vending", (0.1, 0.25, 0.6)), (0.08, 0.15, 0.4)
    )
    ctx.decal_free(side, "board", 1.4, 1.1, 1.9, (0.62, 0.45, 0.28))
    furniture.plant(ctx, side)
    furniture.posters(ctx, 2)


def _corridor(ctx: RoomCtx) -> None:
    length = [ctx.room.edge_length(s) for s in range(4)]
    ends = [s for s in range(4) if length[s] < 3.0]
    longs = [s for s in range(4) if length[s] >= 3.0]
    door_col = palette.pick(ctx.rng, [(0.55, 0.38, 0.22), (0.70, 0.70, 0.68), (0.3, 0.4, 0.55)])
    for k, side in enumerate(ends):
        if ctx.sides[side] != "exterior":
            continue
        w = length[side]
        # a tall window at one end and a glazed exit at the other: glare along it by sun
        if k == 0:
            ctx.decal(side, "window", w / 2 - 0.8, w / 2 + 0.8, 0.3, 2.4, (0.9, 0.9, 0.9))
        else:
            ctx.decal(side, "glassdoor", w / 2 - 0.8, w / 2 + 0.8, 0.0, 2.3, (0.55, 0.55, 0.5))
            ctx.decal(side, "sign", w / 2 - 0.2, w / 2 + 0.2, 2.2, 2.4, (0.1, 0.6, 0.25))
    for side in longs:
        # closed doors of rooms off the route: the same door again and again down the hall
        n_closed = int(length[side] / 6.0)
        for _ in range(n_closed):
            ctx.decal_free(side, "door", 0.95, 0.0, DOOR_HEIGHT, door_col)
        for _, g1 in ctx.door_spans[side]:  # a room-number plate beside every door
            ctx.decal(side, "sign", g1 + 0.12, g1 + 0.27, 1.45, 1.6, (0.85, 0.85, 0.8))
        ctx.decal_free(side, "board", 1.1, 1.15, 1.85, (0.62, 0.45, 0.28))
        ctx.decal_free(side, "extinguisher", 0.25, 0.3, 0.9, (0.75, 0.08, 0.06))
        furniture.posters(ctx, 2, [side])
    if longs:
        lock = ctx.face("lockers", palette.pick(ctx.rng, [(0.55, 0.6, 0.65), (0.7, 0.5, 0.2)]))
        ctx.place_free(longs[0], 1.8, 0.42, 0.0, 1.8, lock, lock.color)
        bench = ctx.face("wood", palette.pick(ctx.rng, palette.WOODS))
        ctx.place_free(longs[-1], 1.4, 0.4, 0.0, 0.45, bench, bench.color)
        furniture.plant(ctx, longs[-1])


FURNISH: dict[str, Callable[[RoomCtx], None]] = {
    "office": _office,
    "kitchen": _kitchen,
    "printer": _printer,
    "bathroom": _bathroom,
    "meeting": _meeting,
    "stairs": _stairs,
    "lounge": _lounge,
    "storage": _storage,
    "lab": _lab,
    "terminal": _terminal,
    "hall": _hall,
    "corridor": _corridor,
}

FLOORS: dict[str, tuple[str, list[RGB]]] = {
    "office": ("carpet", palette.CARPETS),
    "terminal": ("carpet", palette.CARPETS),
    "meeting": ("wood", palette.WOODS),
    "lounge": ("carpet", palette.CARPETS),
    "kitchen": ("tiles", palette.TILES),
    "bathroom": ("smalltiles", palette.TILES),
    "stairs": ("stone", palette.TILES),
    "hall": ("stone", palette.TILES),
    "corridor": ("linoleum", palette.LINOLEUM),
    "printer": ("linoleum", palette.LINOLEUM),
    "storage": ("linoleum", palette.LINOLEUM),
    "lab": ("linoleum", palette.LINOLEUM),
}
