"""The open, room-less template: a courtyard enclosed by building facades.

Facades are one closed counter-clockwise ring (interior on the left), so every ray ends
on a facade; trees, benches, lamp posts, planters and a kiosk stand inside. The camera
walks a loop a few metres in front of the facades. Repeated window grids on the facades
are the outdoor counterpart of the office corridor's repeated doors; every facade has its
own colour and ground-floor covering (``materials.FACADES``), as every room has its walls.
"""

from __future__ import annotations

import math

import numpy as np

from vprbench.world import palette
from vprbench.world.materials import FACADES
from vprbench.world.noise import stable_seed
from vprbench.world.plan import Decal, Face, Plan, RoomPlan, Segment, Surface, box


def _ring(
    cx: float, cy: float, r: float, n: int, z0: float, z1: float, outer: Face, cap: Face
) -> list[Segment]:
    pts = [
        (cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n))
        for k in range(n)
    ]
    return [Segment(pts[k], pts[(k + 1) % n], z0, z1, cap, outer, "furniture") for k in range(n)]


def courtyard_plan(env_seed: int) -> Plan:
    """A ~32 x 24 m courtyard with an entrance recess and a protruding wing."""
    rng = np.random.default_rng(stable_seed(env_seed, "courtyard"))
    w, h = 32.0 + float(rng.uniform(-2, 2)), 24.0 + float(rng.uniform(-2, 2))
    e0, e1 = w * 0.38, w * 0.56
    g0, g1 = h * 0.42, h * 0.66
    ring = [
        (0.0, 0.0),
        (e0, 0.0),
        (e0, -3.0),
        (e1, -3.0),
        (e1, 0.0),
        (w, 0.0),
        (w, g0),
        (w - 3.5, g0),
        (w - 3.5, g1),
        (w, g1),
        (w, h),
        (0.0, h),
    ]
    colors = list(rng.permutation(len(palette.FEATURES)))
    facades = [list(FACADES)[i] for i in rng.permutation(len(FACADES))]
    segments: list[Segment] = []
    heights = []
    for k in range(len(ring)):
        a, b = ring[k], ring[(k + 1) % len(ring)]
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        height = float(rng.choice([9.6, 12.8, 16.0]))
        heights.append(height)
        col = palette.FEATURES[int(colors[k % len(colors)])]
        material = facades[k % len(facades)]
        face = Face(
            material, palette.pick(rng, [col], 0.02), int(rng.integers(1 << 30)), 0, texel_scale=3.0
        )
        n_doors = int(length // 9)
        for j in range(n_doors):
            u = (j + 0.5) * length / n_doors + float(rng.uniform(-1, 1))
            kind = "glassdoor" if rng.random() < 0.5 else "door"
            face.decals.append(
                Decal(
                    kind, u - 0.9, u + 0.9, 0.0, 2.5, (0.3, 0.3, 0.32), int(rng.integers(1 << 30))
                )
            )
        if length > 4:
            face.decals.append(
                Decal(
                    "sign",
                    1.0,
                    2.2,
                    2.7,
                    3.1,
                    palette.pick(rng, palette.ACCENTS),
                    int(rng.integers(1 << 30)),
                )
            )
        segments.append(Segment(a, b, 0.0, height, face, None, "facade"))

    cx, cy = w / 2, h / 2
    # free loop a few metres inside the facades, the camera route
    inset = 4.2
    loop = _rounded_rect(inset, inset, w - inset, h - inset, 2.0)
    footprints: list[np.ndarray] = []
    caps = []

    def blocked(x: float, y: float, r: float) -> bool:
        d = np.min(np.hypot(loop[:, 0] - x, loop[:, 1] - y))
        return d < r + 1.0

    trees = []
    for _ in range(200):
        if len(trees) >= 7:
            break
        x, y = float(rng.uniform(7.5, w - 7.5)), float(rng.uniform(7.5, h - 7.5))
        if blocked(x, y, 2.0) or any(math.hypot(x - tx, y - ty) < 4.5 for tx, ty in trees):
            continue
        trees.append((x, y))
    for x, y in trees:
        bark = Face("bark", (0.32, 0.24, 0.17), int(rng.integers(1 << 30)), 0)
        segments += box(x, y, 0.35, 0.35, 0.0, 2.6, bark, Face("cap", (0.2, 0.15, 0.1), 0, 0))
        leaves = Face(
            "foliage",
            palette.pick(rng, [(0.15, 0.35, 0.12), (0.25, 0.4, 0.12)]),
            int(rng.integers(1 << 30)),
            0,
        )
        r = float(rng.uniform(1.6, 2.3))
        segments += _ring(
            x,
            y,
            r,
            8,
            2.2,
            float(rng.uniform(5.5, 7.5)),
            leaves,
            Face("cap", (0.06, 0.14, 0.05), 0, 0),
        )
        footprints.append(
            np.array(
                [(x - 0.2, y - 0.2), (x + 0.2, y - 0.2), (x + 0.2, y + 0.2), (x - 0.2, y + 0.2)]
            )
        )
        caps.append((0.2, 0.15, 0.1))

    lamp_posts = []
    for k in range(12):
        t = (k + 0.5) / 12
        p = loop[int(t * (len(loop) - 1))]
        # lamp posts stand 1.3 m outside the loop, towards the facades
        dxy = np.array([p[0] - cx, p[1] - cy])
        dxy = dxy / max(np.linalg.norm(dxy), 1e-6)
        lx, ly = float(p[0] + 1.4 * dxy[0]), float(p[1] + 1.4 * dxy[1])
        metal = Face("metal", (0.2, 0.22, 0.24), int(rng.integers(1 << 30)), 0)
        segments += box(lx, ly, 0.14, 0.14, 0.0, 3.6, metal, Face("cap", (0.2, 0.2, 0.2), 0, 0))
        head = Face("plastic", (0.9, 0.9, 0.85), int(rng.integers(1 << 30)), 0)
        segments += box(lx, ly, 0.4, 0.4, 3.6, 3.85, head, Face("cap", (0.95, 0.9, 0.8), 0, 0))
        lamp_posts.append((lx, ly, 3.7))

    # benches, planters and bins along the loop's outer side; a kiosk in the middle
    for k in range(10):
        t = (k + 0.25) / 10
        p = loop[int(t * (len(loop) - 1))]
        dxy = np.array([p[0] - cx, p[1] - cy])
        dxy = dxy / max(np.linalg.norm(dxy), 1e-6)
        bx, by = float(p[0] + 1.5 * dxy[0]), float(p[1] + 1.5 * dxy[1])
        ang = math.atan2(dxy[1], dxy[0]) + math.pi / 2
        kind = ["bench", "planter", "bench", "bin", "bikes"][k % 5]
        if kind == "bench":
            wood = Face("wood", palette.pick(rng, palette.WOODS), int(rng.integers(1 << 30)), 0)
            segments += box(bx, by, 1.8, 0.5, 0.0, 0.45, wood, Face("cap", wood.color, 0, 0), ang)
        elif kind == "planter":
            stone = Face("stone", (0.5, 0.5, 0.48), int(rng.integers(1 << 30)), 0)
            segments += box(
                bx, by, 1.2, 1.2, 0.0, 0.6, stone, Face("cap", (0.2, 0.35, 0.12), 0, 0), ang
            )
            bush = Face("hedge", (0.2, 0.42, 0.15), int(rng.integers(1 << 30)), 0)
            segments += box(
                bx, by, 0.9, 0.9, 0.6, 1.3, bush, Face("cap", (0.15, 0.3, 0.1), 0, 0), ang
            )
        elif kind == "bin":
            col = palette.pick(rng, [(0.1, 0.3, 0.15), (0.2, 0.2, 0.22)])
            segments += box(
                bx, by, 0.5, 0.5, 0.0, 0.9, Face("metal", col, 1, 0), Face("cap", col, 0, 0), ang
            )
        else:
            rack = Face("metal", (0.5, 0.5, 0.52), int(rng.integers(1 << 30)), 0)
            segments += box(
                bx, by, 2.4, 0.6, 0.0, 0.9, rack, Face("cap", (0.3, 0.3, 0.3), 0, 0), ang
            )
    kx, ky = cx + float(rng.uniform(-2, 2)), cy + float(rng.uniform(-1, 1))
    kiosk = Face("paint", palette.pick(rng, palette.ACCENTS), int(rng.integers(1 << 30)), 0)
    kiosk.decals.append(Decal("glassdoor", 0.4, 2.0, 0.9, 2.2, (0.3, 0.3, 0.3), 5))
    if not blocked(kx, ky, 2.0):
        segments += box(kx, ky, 3.0, 2.2, 0.0, 2.8, kiosk, Face("cap", (0.3, 0.3, 0.3), 0, 0))

    ground = [
        (
            (-4.0, -4.0, w + 4.0, h + 4.0),
            Surface("paving", (0.5, 0.48, 0.45), int(rng.integers(1 << 30))),
        )
    ]
    lawn = (inset + 2.2, inset + 2.2, w - inset - 2.2, h - inset - 2.2)
    ground.append((lawn, Surface("grass", (0.22, 0.36, 0.14), int(rng.integers(1 << 30)))))
    ground.append(
        (
            (cx - 3.2, lawn[1], cx + 3.2, lawn[3]),
            Surface("gravel", (0.55, 0.52, 0.46), int(rng.integers(1 << 30))),
        )
    )
    site = RoomPlan(
        "courtyard",
        "courtyard",
        (0.0, -3.0, w, h),
        Surface("paving", (0.5, 0.5, 0.5), 0),
        Surface("plaster", (0.5, 0.5, 0.5), 0),
    )
    return Plan(
        rooms=[site],
        segments=segments,
        doors=[],
        lamps=[],
        bbox=(0.0, -3.0, w, h),
        ceiling_height=min(heights),
        outdoor=True,
        sun_azimuth=math.radians(float(rng.uniform(200, 240))),
        sun_elevation=math.radians(52.0),
        footprints=footprints,
        footprint_caps=caps,
        route_hint=[(float(x), float(y)) for x, y in loop],
        ground=ground,
        lamp_posts=lamp_posts,
    )


def _rounded_rect(x0: float, y0: float, x1: float, y1: float, r: float) -> np.ndarray:
    """Counter-clockwise closed polyline (N, 2) of a rectangle with rounded corners."""
    pts = []
    corners = [
        (x1 - r, y0 + r, -90),
        (x1 - r, y1 - r, 0),
        (x0 + r, y1 - r, 90),
        (x0 + r, y0 + r, 180),
    ]
    for cxx, cyy, start in corners:
        for k in range(7):
            a = math.radians(start + 15 * k)
            pts.append((cxx + r * math.cos(a), cyy + r * math.sin(a)))
    pts.append(pts[0])
    return np.array(pts)
