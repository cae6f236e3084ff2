"""Floor-plan data model: rooms, extruded vertical segments, faces, decals, doors and lamps.

Everything the renderer draws is a vertical segment (a, b) extruded over [z0, z1]. A
segment has two faces; the *left* face is the one seen from the left of a -> b. Boxes are
counter-clockwise rings of segments whose left (inner) face is the box's top or bottom
cap: a ray that passes over a box's front edge hits the inside of its back face exactly
where it would have hit the top, so painting the inner faces with the cap colour draws
the top surface without a horizontal primitive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RGB = tuple[float, float, float]
DOOR_HEIGHT = 2.05


@dataclass
class Decal:
    """A painted rectangle on a face: window, door, poster, whiteboard, radiator, ..."""

    kind: str
    u0: float
    u1: float
    z0: float
    z1: float
    color: RGB = (1.0, 1.0, 1.0)
    seed: int = 0


@dataclass
class Face:
    """Appearance of one side of a segment; ``room`` is the plan room index lighting it."""

    material: str
    color: RGB
    seed: int
    room: int
    decals: list[Decal] = field(default_factory=list)
    baseboard: bool = False
    texel_scale: float = 1.0  # coarser texels for big, always distant surfaces (facades)


@dataclass
class Segment:
    a: tuple[float, float]
    b: tuple[float, float]
    z0: float
    z1: float
    left: Face | None
    right: Face | None
    kind: str = "wall"

    @property
    def length(self) -> float:
        return math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1])


@dataclass
class Surface:
    """Floor or ceiling appearance of a room."""

    material: str
    color: RGB
    seed: int
    accent: RGB = (0.5, 0.5, 0.5)


@dataclass
class RoomPlan:
    name: str
    kind: str
    rect: tuple[float, float, float, float]  # x0, y0, x1, y1
    floor: Surface
    ceiling: Surface
    lamps_at_night: bool = True
    lamps_by_day: bool = False
    clearance: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # furniture depth S,E,N,W

    @property
    def center(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.rect
        return ((x0 + x1) / 2, (y0 + y1) / 2)

    def edge(self, side: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """Edge ``side`` (0 south, 1 east, 2 north, 3 west), counter-clockwise."""
        x0, y0, x1, y1 = self.rect
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        return corners[side], corners[(side + 1) % 4]

    def edge_length(self, side: int) -> float:
        x0, y0, x1, y1 = self.rect
        return x1 - x0 if side % 2 == 0 else y1 - y0


@dataclass
class Door:
    """An opening between rooms ``a`` (parent, towards the route's root) and ``b``."""

    a: int
    b: int
    center: tuple[float, float]
    normal: tuple[float, float]  # unit, from a into b
    width: float
    leaf: bool = True  # False: an open passage without a door leaf


@dataclass
class Lamp:
    x: float
    y: float
    room: int
    size: tuple[float, float] = (0.6, 1.2)  # fixture extent along x, y (m)
    intensity: float = 1.0


@dataclass
class EdgeDecal:
    """A decal placed on room ``room``'s edge ``side`` at arc length [s0, s1]."""

    room: int
    side: int
    decal: Decal


@dataclass
class Plan:
    """A complete static world: geometry plus the appearance of every surface."""

    rooms: list[RoomPlan]
    segments: list[Segment]
    doors: list[Door]
    lamps: list[Lamp]
    bbox: tuple[float, float, float, float]
    ceiling_height: float
    outdoor: bool = False
    sun_azimuth: float = 0.0  # direction towards the sun (rad, world frame)
    sun_elevation: float = math.radians(35.0)
    footprints: list[np.ndarray] = field(default_factory=list)  # static furniture polygons
    footprint_caps: list[RGB] = field(default_factory=list)
    route_hint: list[tuple[float, float]] = field(default_factory=list)  # outdoor loop
    ground: list[tuple[tuple[float, float, float, float], Surface]] = field(default_factory=list)
    lamp_posts: list[tuple[float, float, float]] = field(default_factory=list)  # x, y, z

    def room_index(self, x: float, y: float) -> int:
        """Index of the room containing (x, y), half-open rectangles; -1 outside all."""
        for i, room in enumerate(self.rooms):
            x0, y0, x1, y1 = room.rect
            if x0 <= x < x1 and y0 <= y < y1:
                return i
        return -1


def box(
    cx: float,
    cy: float,
    sx: float,
    sy: float,
    z0: float,
    z1: float,
    outer: Face | list[Face],
    cap: Face,
    angle: float = 0.0,
    kind: str = "furniture",
) -> list[Segment]:
    """A rectangular prism as four counter-clockwise segments (inner faces = cap)."""
    c, s = math.cos(angle), math.sin(angle)
    local = [(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)]
    pts = [(cx + c * px - s * py, cy + s * px + c * py) for px, py in local]
    faces = outer if isinstance(outer, list) else [outer] * 4
    return [Segment(pts[i], pts[(i + 1) % 4], z0, z1, cap, faces[i], kind=kind) for i in range(4)]


def box_polygon(cx: float, cy: float, sx: float, sy: float, angle: float = 0.0) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([cx, cy])


def _overlap(a0: float, a1: float, b0: float, b1: float) -> tuple[float, float] | None:
    lo, hi = max(a0, b0), min(a1, b1)
    return (lo, hi) if hi - lo > 1e-6 else None


def _edge_coord(room: RoomPlan, side: int, p: tuple[float, float]) -> float:
    """Arc length of point p along the room's counter-clockwise edge ``side``."""
    (ax, ay), (bx, by) = room.edge(side)
    length = room.edge_length(side)
    return ((p[0] - ax) * (bx - ax) + (p[1] - ay) * (by - ay)) / length


def neighbour_spans(rooms: list[RoomPlan], i: int, side: int) -> list[tuple[float, float, int]]:
    """Pieces of room i's edge shared with another room: (s0, s1, other) in arc length."""
    x0, y0, x1, y1 = rooms[i].rect
    spans = []
    for j, other in enumerate(rooms):
        if j == i:
            continue
        ox0, oy0, ox1, oy1 = other.rect
        if side == 0 and abs(oy1 - y0) < 1e-6:
            ov = _overlap(x0, x1, ox0, ox1)
            if ov:
                spans.append((ov[0] - x0, ov[1] - x0, j))
        elif side == 2 and abs(oy0 - y1) < 1e-6:
            ov = _overlap(x0, x1, ox0, ox1)
            if ov:
                spans.append((x1 - ov[1], x1 - ov[0], j))
        elif side == 1 and abs(ox0 - x1) < 1e-6:
            ov = _overlap(y0, y1, oy0, oy1)
            if ov:
                spans.append((ov[0] - y0, ov[1] - y0, j))
        elif side == 3 and abs(ox1 - x0) < 1e-6:
            ov = _overlap(y0, y1, oy0, oy1)
            if ov:
                spans.append((y1 - ov[1], y1 - ov[0], j))
    return sorted(spans)


def _point_on_edge(room: RoomPlan, side: int, s: float) -> tuple[float, float]:
    (ax, ay), (bx, by) = room.edge(side)
    t = s / room.edge_length(side)
    return (ax + t * (bx - ax), ay + t * (by - ay))


def _decals_for(
    edge_decals: list[EdgeDecal],
    room: int,
    side: int,
    a: tuple[float, float],
    b: tuple[float, float],
    rooms: list[RoomPlan],
) -> list[Decal]:
    """Decals of (room, side) that fall on segment a -> b, in the segment's u coordinate."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    length = math.hypot(ex, ey)
    out = []
    for ed in edge_decals:
        if ed.room != room or ed.side != side:
            continue
        d = ed.decal
        p0 = _point_on_edge(rooms[room], side, d.u0)
        p1 = _point_on_edge(rooms[room], side, d.u1)
        u0 = ((p0[0] - a[0]) * ex + (p0[1] - a[1]) * ey) / length
        u1 = ((p1[0] - a[0]) * ex + (p1[1] - a[1]) * ey) / length
        u0, u1 = min(u0, u1), max(u0, u1)
        ov = _overlap(u0, u1, 0.0, length)
        if ov:
            out.append(Decal(d.kind, u0, u1, d.z0, d.z1, d.color, d.seed))
    return out


def build_walls(
    rooms: list[RoomPlan],
    doors: list[Door],
    wall_faces: list[Face],
    edge_decals: list[EdgeDecal],
    ceiling: float,
    frame_color: RGB = (0.92, 0.92, 0.9),
) -> list[Segment]:
    """Zero-thickness walls for axis-aligned rectangular rooms, with door gaps and lintels.

    A wall shared by rooms i < j is emitted once, from room i's edge; its left face belongs
    to room i (counter-clockwise edges have the interior on their left) and its right face
    to room j. Edges with no neighbour are exterior walls whose outer side is never seen.
    """
    segments: list[Segment] = []
    for i, room in enumerate(rooms):
        for side in range(4):
            length = room.edge_length(side)
            pieces: list[tuple[float, float, int]] = []
            cursor = 0.0
            for s0, s1, j in neighbour_spans(rooms, i, side):
                if s0 > cursor + 1e-6:
                    pieces.append((cursor, s0, -1))
                pieces.append((s0, s1, j))
                cursor = s1
            if cursor < length - 1e-6:
                pieces.append((cursor, length, -1))
            for s0, s1, j in pieces:
                if j != -1 and j < i:
                    continue  # emitted from the other room
                gaps = []
                for door in doors:
                    if {door.a, door.b} != {i, j}:
                        continue
                    sc = _edge_coord(room, side, door.center)
                    if s0 - 1e-6 <= sc <= s1 + 1e-6:
                        gaps.append((sc - door.width / 2, sc + door.width / 2))
                gaps.sort()
                solid: list[tuple[float, float, bool, bool]] = []  # s0, s1, frame@start, @end
                cur, frame_start = s0, False
                for g0, g1 in gaps:
                    if g0 > cur + 1e-6:
                        solid.append((cur, g0, frame_start, True))
                    cur, frame_start = g1, True
                if cur < s1 - 1e-6:
                    solid.append((cur, s1, frame_start, False))
                for p0, p1, f0, f1 in solid:
                    segments.append(
                        _wall_segment(
                            room,
                            rooms,
                            i,
                            j,
                            side,
                            p0,
                            p1,
                            f0,
                            f1,
                            wall_faces,
                            edge_decals,
                            0.0,
                            ceiling,
                            frame_color,
                        )
                    )
                for g0, g1 in gaps:
                    lintel = _wall_segment(
                        room,
                        rooms,
                        i,
                        j,
                        side,
                        g0,
                        g1,
                        False,
                        False,
                        wall_faces,
                        edge_decals,
                        DOOR_HEIGHT,
                        ceiling,
                        frame_color,
                    )
                    lintel.kind = "lintel"
                    for face in (lintel.left, lintel.right):
                        if face is not None:
                            face.decals.append(
                                Decal(
                                    "frame",
                                    0.0,
                                    g1 - g0,
                                    DOOR_HEIGHT,
                                    DOOR_HEIGHT + 0.07,
                                    frame_color,
                                )
                            )
                    segments.append(lintel)
    return segments


def _wall_segment(
    room: RoomPlan,
    rooms: list[RoomPlan],
    i: int,
    j: int,
    side: int,
    s0: float,
    s1: float,
    frame_start: bool,
    frame_end: bool,
    wall_faces: list[Face],
    edge_decals: list[EdgeDecal],
    z0: float,
    z1: float,
    frame_color: RGB,
) -> Segment:
    a = _point_on_edge(room, side, s0)
    b = _point_on_edge(room, side, s1)
    length = s1 - s0
    faces: list[Face | None] = []
    for owner in (i, j):
        if owner == -1:
            faces.append(None)
            continue
        base = wall_faces[owner]
        owner_side = side if owner == i else (side + 2) % 4
        face = Face(
            base.material,
            base.color,
            base.seed,
            owner,
            _decals_for(edge_decals, owner, owner_side, a, b, rooms),
            baseboard=z0 == 0.0,
        )
        # door frames hug the gap on both faces
        top = min(DOOR_HEIGHT + 0.07, z1)
        if frame_start and z0 == 0.0:
            face.decals.append(Decal("frame", 0.0, 0.07, 0.0, top, frame_color))
        if frame_end and z0 == 0.0:
            face.decals.append(Decal("frame", length - 0.07, length, 0.0, top, frame_color))
        faces.append(face)
    return Segment(a, b, z0, z1, faces[0], faces[1])
