"""Furniture and wall pieces the room recipes of :mod:`vprbench.world.rooms` share.

Each piece places itself through a room's ``RoomCtx`` and draws from its random
generator, in a fixed order, so a recipe that calls the same pieces gets the same room.
"""

from __future__ import annotations

from vprbench.world import palette
from vprbench.world.placement import RoomCtx
from vprbench.world.plan import Face, box

__all__ = ["cabinet", "desk", "plant", "posters", "shelf", "windows"]


def windows(ctx: RoomCtx, big: bool = False) -> None:
    """Evenly spaced windows with radiators on every exterior side."""
    sill, top = (0.3, 2.35) if big else (0.88, 2.25)
    for side in ctx.sides_of("exterior"):
        length = ctx.room.edge_length(side)
        n = max(1, int(length / 2.4))
        width = min(1.5, length / n - 0.6)
        if width < 0.6:
            continue
        for k in range(n):
            s = (k + 0.5) * length / n
            ctx.decal(side, "window", s - width / 2, s + width / 2, sill, top, (0.9, 0.9, 0.9))
            if not big:
                ctx.decal(
                    side,
                    "radiator",
                    s - width / 2 + 0.1,
                    s + width / 2 - 0.1,
                    0.15,
                    0.7,
                    (0.85, 0.85, 0.83),
                )


def posters(ctx: RoomCtx, n: int, sides: list[int] | None = None) -> None:
    sides = sides if sides is not None else [0, 1, 2, 3]
    for _ in range(n):
        side = int(ctx.rng.choice(sides))
        w = float(ctx.rng.uniform(0.45, 0.8))
        h = w * float(ctx.rng.uniform(1.2, 1.45))
        z0 = float(ctx.rng.uniform(1.05, 1.35))
        ctx.decal_free(side, "poster", w, z0, z0 + h, palette.pick(ctx.rng, palette.ACCENTS))


def plant(ctx: RoomCtx, side: int) -> None:
    s = ctx.free_along(side, 0.5, 0.5, True, "end")
    if s is None:
        return
    pot = ctx.face("pot", (0.55, 0.28, 0.16))
    ctx.place(side, s, 0.38, 0.38, 0.0, 0.38, pot, (0.2, 0.14, 0.08))
    leaves = ctx.face("foliage", palette.pick(ctx.rng, [(0.12, 0.32, 0.10), (0.18, 0.40, 0.14)]))
    cx, cy, ang, _ = ctx.frame(side, s, 0.27)
    ctx.segments += box(
        cx,
        cy,
        0.5,
        0.5,
        0.38,
        float(ctx.rng.uniform(1.1, 1.5)),
        leaves,
        Face("cap", (0.10, 0.25, 0.08), 0, ctx.index),
        ang,
    )


def desk(ctx: RoomCtx, side: int, where: str = "any", monitor: bool = True) -> bool:
    width, depth = float(ctx.rng.uniform(1.4, 1.7)), 0.75
    color = palette.pick(ctx.rng, palette.LAMINATES, 0.02)
    s = ctx.place_free(
        side,
        width,
        depth,
        0.0,
        0.74,
        ctx.face("desk", color),
        tuple(min(1.0, c * 1.1) for c in color),
        where,
    )
    if s is None:
        return False
    if monitor:
        off = float(ctx.rng.uniform(-0.3, 0.3))
        screen = ctx.face("screen", (0.05, 0.05, 0.06))
        back = ctx.face("plastic", (0.15, 0.15, 0.16))
        ctx.panel(side, s + off, 0.56, 0.25, 0.8, 1.16, screen, back)
    return True


def shelf(ctx: RoomCtx, side: int, paper: bool = False, where: str = "any") -> None:
    wood = ctx.face("wood", palette.pick(ctx.rng, palette.WOODS))
    front = ctx.face("paper" if paper else "books", wood.color)
    w = float(ctx.rng.choice([0.8, 0.9, 1.0]))
    h = float(ctx.rng.uniform(1.75, 2.05))
    ctx.place_free(side, w, 0.38, 0.0, h, [wood, wood, front, wood], wood.color, where)


def cabinet(ctx: RoomCtx, side: int, tall: bool = False) -> None:
    color = palette.pick(ctx.rng, [(0.62, 0.63, 0.64), (0.78, 0.78, 0.76), (0.45, 0.32, 0.2)])
    h = float(ctx.rng.uniform(1.8, 2.0)) if tall else float(ctx.rng.uniform(0.72, 1.1))
    ctx.place_free(
        side,
        float(ctx.rng.choice([0.8, 1.0, 1.2])),
        0.45,
        0.0,
        h,
        ctx.face("cabinet", color),
        color,
    )
