"""Movable things that differ between sequences: chairs, boxes, bins, people, door leaves.

They are drawn per sequence from a generator seeded by (environment, sequence), placed by
rejection sampling away from that sequence's camera path, walls, doors and furniture.
"""

from __future__ import annotations

import math

import numpy as np

from vprbench.world import palette
from vprbench.world.noise import stable_seed
from vprbench.world.plan import DOOR_HEIGHT, Decal, Face, Plan, Segment, box

#: movable objects per room kind (expected count at density 1) and which kinds
PER_ROOM = {
    "office": (2.0, ["chair", "chair", "box", "bin", "person"]),
    "terminal": (2.5, ["chair", "chair", "person", "box"]),
    "lab": (2.0, ["box", "box", "chair", "person", "trolley"]),
    "kitchen": (2.0, ["chair", "person", "bin", "box"]),
    "meeting": (2.0, ["chair", "chair", "chair", "person"]),
    "printer": (1.5, ["box", "trolley", "person", "bin"]),
    "corridor": (4.0, ["person", "person", "box", "trolley", "bin"]),
    "hall": (3.0, ["person", "person", "box", "chair"]),
    "bathroom": (0.5, ["bin"]),
    "stairs": (1.0, ["person", "box"]),
    "lounge": (2.0, ["chair", "person", "box"]),
    "storage": (1.5, ["box", "box", "trolley"]),
    "courtyard": (14.0, ["person", "person", "bike", "bin", "box"]),
}
RADIUS = {"chair": 0.36, "box": 0.35, "bin": 0.2, "person": 0.3, "trolley": 0.5, "bike": 0.9}


def _person(x: float, y: float, ang: float, rng: np.random.Generator, room: int) -> list[Segment]:
    legs = palette.pick(rng, [*palette.CLOTHES[:4], (0.15, 0.2, 0.35)])
    shirt = palette.pick(rng, palette.CLOTHES)
    skin = palette.pick(rng, palette.SKIN)
    height = float(rng.uniform(1.6, 1.9))
    hip, neck = height * 0.5, height * 0.82
    seed = int(rng.integers(1 << 30))
    segs = box(
        x,
        y,
        0.34,
        0.2,
        0.0,
        hip,
        Face("fabric", legs, seed, room),
        Face("cap", legs, 0, room),
        ang,
        "dynamic",
    )
    segs += box(
        x,
        y,
        0.46,
        0.26,
        hip,
        neck,
        Face("fabric", shirt, seed + 1, room),
        Face("cap", shirt, 0, room),
        ang,
        "dynamic",
    )
    segs += box(
        x,
        y,
        0.2,
        0.22,
        neck,
        height,
        Face("plastic", skin, seed + 2, room),
        Face("cap", (0.15, 0.1, 0.08), 0, room),
        ang,
        "dynamic",
    )
    return segs


def _object(kind: str, x: float, y: float, rng: np.random.Generator, room: int) -> list[Segment]:
    ang = float(rng.uniform(0, 2 * math.pi))
    seed = int(rng.integers(1 << 30))
    if kind == "person":
        return _person(x, y, ang, rng, room)
    if kind == "chair":
        col = palette.pick(rng, palette.FABRICS)
        segs = box(
            x,
            y,
            0.5,
            0.5,
            0.0,
            0.48,
            Face("fabric", col, seed, room),
            Face("cap", col, 0, room),
            ang,
            "dynamic",
        )
        c, s = math.cos(ang), math.sin(ang)
        bx, by = x - 0.22 * s, y + 0.22 * c
        a = (bx - 0.23 * c, by - 0.23 * s)
        b = (bx + 0.23 * c, by + 0.23 * s)
        back = Face("fabric", col, seed + 1, room)
        return [*segs, Segment(a, b, 0.5, 0.98, back, back, "dynamic")]
    if kind == "box":
        size = float(rng.uniform(0.35, 0.6))
        col = palette.pick(rng, [(0.62, 0.46, 0.3), (0.7, 0.55, 0.36)], 0.04)
        segs = box(
            x,
            y,
            size,
            size * float(rng.uniform(0.7, 1.0)),
            0.0,
            float(rng.uniform(0.3, 0.55)),
            Face("laminate", col, seed, room),
            Face("cap", col, 0, room),
            ang,
            "dynamic",
        )
        if rng.random() < 0.4:
            top = segs[0].z1
            segs += box(
                x,
                y,
                size * 0.8,
                size * 0.7,
                top,
                top + float(rng.uniform(0.25, 0.4)),
                Face("laminate", col, seed + 1, room),
                Face("cap", col, 0, room),
                ang + 0.3,
                "dynamic",
            )
        return segs
    if kind == "bin":
        col = palette.pick(rng, [(0.2, 0.2, 0.22), (0.1, 0.3, 0.6), (0.7, 0.6, 0.1)])
        return box(
            x,
            y,
            0.32,
            0.32,
            0.0,
            0.5,
            Face("plastic", col, seed, room),
            Face("cap", (0.05, 0.05, 0.05), 0, room),
            ang,
            "dynamic",
        )
    if kind == "trolley":
        col = palette.pick(rng, [(0.6, 0.6, 0.62), (0.2, 0.3, 0.5)])
        return box(
            x,
            y,
            0.8,
            0.5,
            0.0,
            0.95,
            Face("metal", col, seed, room),
            Face("cap", col, 0, room),
            ang,
            "dynamic",
        )
    if kind == "bike":
        col = palette.pick(rng, palette.ACCENTS)
        return [
            Segment(
                (x - 0.85 * math.cos(ang), y - 0.85 * math.sin(ang)),
                (x + 0.85 * math.cos(ang), y + 0.85 * math.sin(ang)),
                0.05,
                1.05,
                Face("metal", col, seed, room),
                Face("metal", col, seed, room),
                "dynamic",
            )
        ]
    raise ValueError(f"unknown movable object {kind!r}")


def _door_leaves(plan: Plan, rng: np.random.Generator) -> list[Segment]:
    out = []
    for k, door in enumerate(plan.doors):
        if not door.leaf:
            continue
        static = np.random.default_rng(stable_seed("leaf", k, door.center))
        hinge_sign = 1.0 if static.random() < 0.5 else -1.0
        nx, ny = door.normal
        px, py = -ny * hinge_sign, nx * hinge_sign
        hx = door.center[0] + px * door.width / 2
        hy = door.center[1] + py * door.width / 2
        # open 90-115 degrees into the room: against the wall, clear of the passage
        ang = math.radians(float(rng.uniform(90, 115)))
        dx0, dy0 = -px, -py  # from the hinge across the opening
        c, s = math.cos(ang * hinge_sign), math.sin(ang * hinge_sign)
        dx, dy = c * dx0 - s * dy0, s * dx0 + c * dy0
        if dx * nx + dy * ny < 0:  # rotate the other way: into room b
            c, s = math.cos(-ang * hinge_sign), math.sin(-ang * hinge_sign)
            dx, dy = c * dx0 - s * dy0, s * dx0 + c * dy0
        length = door.width - 0.04
        color = palette.pick(static, [(0.55, 0.38, 0.22), (0.72, 0.7, 0.66), (0.3, 0.4, 0.55)])
        faces = []
        for _ in range(2):
            face = Face("laminate", color, int(static.integers(1 << 30)), door.b)
            face.decals.append(
                Decal(
                    "door",
                    0.0,
                    length,
                    0.0,
                    DOOR_HEIGHT - 0.02,
                    color,
                    int(static.integers(1 << 30)),
                )
            )
            faces.append(face)
        a = (hx + dx * 0.02, hy + dy * 0.02)
        b = (hx + dx * length, hy + dy * length)
        out.append(Segment(a, b, 0.01, DOOR_HEIGHT - 0.02, faces[0], faces[1], "dynamic"))
    return out


def dynamic_segments(
    plan: Plan,
    env_seed: int,
    sequence: str,
    path_xy: np.ndarray,
    density: float,
) -> list[Segment]:
    """Movable objects of one sequence, clear of its camera path."""
    rng = np.random.default_rng(stable_seed(env_seed, "dynamic", sequence))
    segments = _door_leaves(plan, rng)
    if density <= 0:
        return segments
    blocked = [
        (float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max()))
        for p in plan.footprints
    ]
    placed: list[tuple[float, float, float]] = []
    for i, room in enumerate(plan.rooms):
        expected, kinds = PER_ROOM.get(room.kind, (1.0, ["box"]))
        count = int(rng.poisson(expected * density))
        x0, y0, x1, y1 = room.rect
        for _ in range(count):
            kind = str(rng.choice(kinds))
            r = RADIUS[kind]
            for _attempt in range(30):
                x = (
                    float(rng.uniform(x0 + r + 0.15, x1 - r - 0.15))
                    if x1 - x0 > 2 * r + 0.3
                    else None
                )
                y = (
                    float(rng.uniform(y0 + r + 0.15, y1 - r - 0.15))
                    if y1 - y0 > 2 * r + 0.3
                    else None
                )
                if x is None or y is None:
                    break
                if len(path_xy) and np.min(np.hypot(path_xy[:, 0] - x, path_xy[:, 1] - y)) < (
                    r + 0.55
                ):
                    continue
                if any(b[0] - r < x < b[2] + r and b[1] - r < y < b[3] + r for b in blocked):
                    continue
                if any(math.hypot(x - d.center[0], y - d.center[1]) < 1.2 + r for d in plan.doors):
                    continue
                if any(math.hypot(x - px, y - py) < r + pr + 0.1 for px, py, pr in placed):
                    continue
                placed.append((x, y, r))
                segments += _object(kind, x, y, rng, i if not plan.outdoor else 0)
                break
    return segments
