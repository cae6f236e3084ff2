"""Camera routes: a tour through every room, sampled as map and query sequences.

Indoors the robot walks the corridor's spine and makes an excursion into every room it
passes: through the door, once round a small loop in the room's free centre, and back
out. Outdoors it walks one loop in front of the facades. The map samples the route at
``map_spacing``; each query sequence samples it at ``query_spacing`` from its own start
offset, pushed sideways by a smooth random lateral offset (never closer than 0.3 m to a
wall or piece of furniture) and with its own heading wobble.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vprbench.world.plan import Plan

LOOP_MAX = (0.6, 0.8)  # largest in-room loop (m); bounds the number of images per room
CLEARANCE = 0.3  # closest approach of a query camera to any segment (m)


@dataclass
class Path:
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray  # degrees


def route(plan: Plan) -> np.ndarray:
    """The tour's waypoints (N, 2)."""
    if plan.outdoor:
        return np.asarray(plan.route_hint, np.float64)
    (sx, sy), (ex, ey) = plan.route_hint
    start, end = np.array([sx, sy]), np.array([ex, ey])
    axis = (end - start) / np.linalg.norm(end - start)
    stops = []
    for door in plan.doors:
        center = np.array(door.center)
        t = float(np.clip((center - start) @ axis, 0, np.linalg.norm(end - start)))
        stops.append((t, door))
    stops.sort(key=lambda item: item[0])
    pts: list[np.ndarray] = [start]
    for t, door in stops:
        anchor = start + axis * t
        center = np.array(door.center)
        normal = np.array(door.normal)
        inside = center + normal * 0.8
        loop = _room_loop(plan, door.b, inside)
        pts += [anchor, center, inside, *loop, inside, center, anchor]
    pts.append(end)
    out = [pts[0]]
    for p in pts[1:]:
        if np.linalg.norm(p - out[-1]) > 1e-6:
            out.append(p)
    return np.array(out)


def _room_loop(plan: Plan, room: int, entry: np.ndarray) -> list[np.ndarray]:
    """Counter-clockwise loop in the free centre of ``room``, starting nearest ``entry``."""
    rp = plan.rooms[room]
    x0, y0, x1, y1 = rp.rect
    cs, ce, cn, cw = rp.clearance
    margin = 0.6
    fx0, fx1 = x0 + cw + margin, x1 - ce - margin
    fy0, fy1 = y0 + cs + margin, y1 - cn - margin
    if fx1 < fx0:
        fx0 = fx1 = (fx0 + fx1) / 2
    if fy1 < fy0:
        fy0 = fy1 = (fy0 + fy1) / 2
    mx, my = (fx0 + fx1) / 2, (fy0 + fy1) / 2
    hx = min((fx1 - fx0) / 2, LOOP_MAX[0] / 2)
    hy = min((fy1 - fy0) / 2, LOOP_MAX[1] / 2)
    if rp.rect[2] - rp.rect[0] > rp.rect[3] - rp.rect[1]:
        hx, hy = min((fx1 - fx0) / 2, LOOP_MAX[1] / 2), min((fy1 - fy0) / 2, LOOP_MAX[0] / 2)
    corners = [
        np.array(c)
        for c in ((mx + hx, my - hy), (mx + hx, my + hy), (mx - hx, my + hy), (mx - hx, my - hy))
    ]
    if hx < 0.05 and hy < 0.05:
        return [np.array([mx, my])]
    start = int(np.argmin([np.linalg.norm(c - entry) for c in corners]))
    ordered = corners[start:] + corners[:start]
    return [*ordered, ordered[0]]


def resample(points: np.ndarray, spacing: float, start: float = 0.0) -> tuple[np.ndarray, ...]:
    """Points every ``spacing`` along the polyline, with the direction of travel (rad)."""
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 1e-9
    seg, lengths = seg[keep], lengths[keep]
    starts = np.concatenate([[0.0], np.cumsum(lengths)])
    base = points[:-1][keep]
    total = starts[-1]
    s = np.arange(start, total, spacing)
    k = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - starts[k]) / lengths[k]
    xy = base[k] + seg[k] * frac[:, None]
    heading = np.arctan2(seg[k, 1], seg[k, 0])
    return xy, heading, s


def _smooth_noise(s: np.ndarray, rng: np.random.Generator, wavelength: float) -> np.ndarray:
    """A smooth random function of arc length, roughly within [-1, 1]."""
    out = np.zeros_like(s)
    for k in range(3):
        lam = wavelength * (0.6 + 0.8 * rng.random()) / (k + 1)
        out += np.sin(2 * math.pi * s / lam + rng.uniform(0, 2 * math.pi)) / (k + 1)
    return out / 1.6


def distance_to_segments(xy: np.ndarray, seg_rows: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point to the nearest segment of ``seg_rows`` (S, 4)."""
    a = seg_rows[None, :, :2]
    e = seg_rows[None, :, 2:4] - seg_rows[None, :, :2]
    p = xy[:, None, :] - a
    l2 = np.maximum((e * e).sum(-1), 1e-12)
    t = np.clip((p * e).sum(-1) / l2, 0, 1)
    d = p - t[..., None] * e
    return np.sqrt((d * d).sum(-1)).min(1)


def sample_path(
    plan: Plan,
    seg_rows: np.ndarray,
    spacing: float,
    offset: float,
    yaw_jitter: float,
    rng: np.random.Generator,
) -> Path:
    """Sample the tour; ``offset`` and ``yaw_jitter`` give the lateral and heading wobble."""
    waypoints = route(plan)
    start = float(rng.uniform(0, spacing)) if offset > 0 else 0.0
    xy, heading, s = resample(waypoints, spacing, start)
    if offset > 0:
        lateral = offset * np.clip(_smooth_noise(s, rng, 5.0), -1, 1)
        normal = np.stack([-np.sin(heading), np.cos(heading)], 1)
        out = xy.copy()
        todo = np.ones(len(xy), bool)
        # shrink the offset where it would bring the camera too close to a wall or desk
        for factor in (1.0, 0.6, 0.3, 0.0):
            out[todo] = xy[todo] + normal[todo] * (lateral[todo] * factor)[:, None]
            todo &= distance_to_segments(out, seg_rows) < CLEARANCE
            if not todo.any():
                break
        xy = out
    wobble = yaw_jitter * _smooth_noise(s, rng, 4.0) if yaw_jitter > 0 else 0.0
    yaw = np.mod(np.degrees(heading) + wobble, 360.0)
    return Path(xy[:, 0], xy[:, 1], yaw)
