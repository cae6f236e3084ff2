"""Irradiance: the light sources of a plan under one condition, and the light at a point.

Light from a window or lamp reaches only its own room (rooms are convex, so nothing
inside can shadow it). What leaks between rooms comes through the doors: each open door
is a dim area light carrying the brightness of the room behind it, and each room's
ambient term is a share of its own and its neighbours' direct light. Outdoors the sun is
traced against every segment. :class:`~vprbench.world.lighting.Baker` evaluates it on
every texel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vprbench.world.conditions import Condition
from vprbench.world.noise import stable_seed
from vprbench.world.plan import Plan, Segment
from vprbench.world.textures import FaceTexture

__all__ = ["FaceRef", "Irradiance", "WindowLight", "face_normal"]


@dataclass
class WindowLight:
    room: int
    points: np.ndarray  # (M, 3) samples on the glass
    normal: np.ndarray  # (3,) into the room
    area: float  # glass area per sample (m^2)
    a: np.ndarray  # (2,) segment start
    e: np.ndarray  # (2,) unit direction
    z0: float
    mask: np.ndarray  # (nz, nu) transmittance of the whole face
    ts: float  # the mask's texel edge (m)


@dataclass
class FaceRef:
    """A static face to bake: its segment, which side, and the painted texture."""

    seg: Segment
    side: int  # 0 left, 1 right
    tex: FaceTexture
    room: int


def face_normal(seg: Segment, side: int) -> np.ndarray:
    ex, ey = seg.b[0] - seg.a[0], seg.b[1] - seg.a[1]
    n = np.array([-ey, ex, 0.0]) / max(seg.length, 1e-9)
    return n if side == 0 else -n


@dataclass
class Irradiance:
    """The light sources of one plan under one condition, and the irradiance they give."""

    plan: Plan
    cond: Condition
    ts: float
    windows: list[WindowLight] = field(default_factory=list)
    ambient: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    occluders: np.ndarray | None = None  # (S, 6) a.x a.y e.x e.y z0 z1, outdoor shadows
    blinds: set[int] = field(default_factory=set)  # rooms with lowered blinds
    door_lights: list[tuple[int, np.ndarray, np.ndarray, float, np.ndarray]] = field(
        default_factory=list
    )  # (room, samples (M, 3), normal, area, radiance (3,))
    _lights: dict[int, tuple[np.ndarray, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # whoever sits in a room decides about its blinds; fixed per condition and world
        self.blinds = {
            i
            for i, r in enumerate(self.plan.rooms)
            if stable_seed("blinds", self.cond.name, r.name, r.rect) % 1000
            < 1000 * self.cond.blinds
        }

    # --- light sources -------------------------------------------------------------

    def collect_windows(self, faces: list[FaceRef]) -> None:
        """Register the glass of every window decal as an area light of its room."""
        for ref in faces:
            tex = ref.tex
            if tex.window is None or ref.room < 0:
                continue
            seg = ref.seg
            a = np.array(seg.a, np.float64)
            e = (np.array(seg.b) - a) / max(seg.length, 1e-9)
            n = face_normal(seg, ref.side)
            face = seg.left if ref.side == 0 else seg.right
            assert face is not None
            for d in face.decals:
                if d.kind not in ("window", "glassdoor"):
                    continue
                us = np.linspace(d.u0, d.u1, 5)[1:-1]  # 3 x 3 samples across the glass
                zs = np.linspace(d.z0, d.z1, 5)[1:-1]
                uu, zz = np.meshgrid(us, zs)
                pts = np.stack([a[0] + e[0] * uu.ravel(), a[1] + e[1] * uu.ravel(), zz.ravel()], 1)
                area = (d.u1 - d.u0) * (d.z1 - d.z0) * 0.8 / len(pts)
                if ref.room in self.blinds:
                    area *= 0.35
                self.windows.append(
                    WindowLight(
                        ref.room, pts + n * 0.05, n, area, a[:2], e[:2], seg.z0, tex.window, tex.ts
                    )
                )

    def lamp_on(self, k: int) -> bool:
        """Whether lamp ``k`` of the plan is switched on under this condition."""
        mode = self.cond.lamps
        lamp = self.plan.lamps[k]
        rp = self.plan.rooms[lamp.room]
        if mode == "all":
            return True
        if mode == "windowless":
            return rp.lamps_by_day
        if mode == "rooms":  # daylight sensors switch every other corridor lamp off
            if rp.kind in ("corridor", "hall"):
                return k % 2 == 0
            return rp.lamps_by_day
        return False

    def sun_dir(self) -> np.ndarray:
        """Unit vector towards the sun (world frame, z up)."""
        el, az = self.plan.sun_elevation, self.plan.sun_azimuth
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    # --- irradiance ----------------------------------------------------------------

    def direct(
        self, p: np.ndarray, n: np.ndarray, room: np.ndarray, sun: bool = True
    ) -> np.ndarray:
        """Direct irradiance (n, 3) from windows, lamps and sun at points p with normals n."""
        out = np.zeros((len(p), 3), np.float32)
        if len(p) == 0:
            return out
        if self.plan.outdoor:
            return self._direct_outdoor(p, n, sun)
        cond = self.cond
        sun_vec = self.sun_dir()
        sun_col = cond.sun * np.asarray(cond.sun_color, np.float32)
        for r in np.unique(room):
            if r < 0:
                continue
            idx = np.nonzero(room == r)[0]
            pr, nr = p[idx].astype(np.float32), n[idx].astype(np.float32)
            area_q, area_n, area_w, lamp_q, lamp_w = self._room_lights(int(r))
            e = np.zeros((len(idx), 3), np.float32)
            if len(area_q):  # windows and door openings: small Lambertian area lights
                v = area_q[None, :, :] - pr[:, None, :]  # (n, M, 3)
                d2 = np.maximum((v * v).sum(2), 0.05)
                inv = 1.0 / np.sqrt(d2)
                cos_p = np.clip((v * nr[:, None, :]).sum(2) * inv, 0, None)
                cos_q = np.clip(-(v * area_n[None]).sum(2) * inv, 0, None)
                e += (cos_p * cos_q / d2) @ area_w
            if len(lamp_q):  # ceiling lamps: points radiating mostly downwards
                v = lamp_q[None, :, :] - pr[:, None, :]
                d2 = np.maximum((v * v).sum(2), 0.05)
                inv = 1.0 / np.sqrt(d2)
                cos_p = np.clip((v * nr[:, None, :]).sum(2) * inv, 0, None)
                cos_l = np.clip(v[:, :, 2] * inv, 0, None)
                e += (cos_p * (0.25 + 0.75 * cos_l) / d2) @ lamp_w
            if sun and cond.sun > 0:
                t = self._sun_transmittance(pr, int(r))
                e = e + (t * np.clip(nr @ sun_vec.astype(np.float32), 0, None))[:, None] * sun_col
            out[idx] = e
        return out

    def _room_lights(self, room: int) -> tuple[np.ndarray, ...]:
        """Light samples of one room: area lights (positions, normals, weights), lamps."""
        if room in self._lights:
            return self._lights[room]
        cond = self.cond
        sky = cond.sky * np.asarray(cond.sky_color, np.float32)
        q, nq, wq = [], [], []
        for w in self.windows:
            if w.room == room:
                q.append(w.points)
                nq.append(np.tile(w.normal, (len(w.points), 1)))
                wq.append(np.tile(sky * (w.area / math.pi), (len(w.points), 1)))
        for dr, pts, dn, area, rad in self.door_lights:
            if dr == room:
                q.append(pts)
                nq.append(np.tile(dn, (len(pts), 1)))
                wq.append(np.tile(rad * (area / math.pi), (len(pts), 1)))
        lq, lw = [], []
        lamp_col = cond.lamp_power * np.asarray(cond.lamp_color, np.float32)
        zc = self.plan.ceiling_height - 0.03
        for k, lamp in enumerate(self.plan.lamps):
            if lamp.room == room and self.lamp_on(k):
                lq.append((lamp.x, lamp.y, zc))
                lw.append(lamp_col * lamp.intensity)

        def stack(parts: list[np.ndarray], width: int) -> np.ndarray:
            return (
                np.concatenate(parts).astype(np.float32)
                if parts
                else np.zeros((0, width), np.float32)
            )

        lights = (
            stack(q, 3),
            stack(nq, 3),
            stack(wq, 3),
            np.array(lq, np.float32).reshape(-1, 3),
            np.array(lw, np.float32).reshape(-1, 3),
        )
        self._lights[room] = lights
        return lights

    def _sun_transmittance(self, p: np.ndarray, room: int) -> np.ndarray:
        """Share of the sun reaching p through the windows of its room (mullions cast shadows)."""
        sun = self.sun_dir()
        sh = sun[:2] / np.linalg.norm(sun[:2])
        slope = sun[2] / np.linalg.norm(sun[:2])
        out = np.zeros(len(p), np.float32)
        seen: set[int] = set()
        for w in self.windows:
            if w.room != room or id(w.mask) in seen:
                continue
            seen.add(id(w.mask))
            nw = w.normal[:2]
            denom = sh @ nw
            if denom >= -1e-6:
                continue  # the sun is behind this wall
            th = ((w.a - p[:, :2]) @ nw) / denom
            hit = p[:, :2] + th[:, None] * sh
            u = (hit - w.a) @ w.e
            z = p[:, 2] + th * slope
            nz, nu = w.mask.shape
            iu = np.floor(u / w.ts).astype(np.int64)
            iz = np.floor((z - w.z0) / w.ts).astype(np.int64)
            ok = (th > 0) & (iu >= 0) & (iu < nu) & (iz >= 0) & (iz < nz)
            vals = np.zeros(len(p), np.float32)
            vals[ok] = w.mask[iz[ok], iu[ok]]
            if room in self.blinds:  # light through the slats: stripes, mostly blocked
                vals *= 0.35 * (1 + np.cos(2 * np.pi * z / 0.3)).astype(np.float32)
            out = np.maximum(out, vals)
        return out

    def _direct_outdoor(self, p: np.ndarray, n: np.ndarray, sun: bool) -> np.ndarray:
        cond = self.cond
        out = np.zeros((len(p), 3), np.float32)
        if sun and cond.sun > 0:
            sun = self.sun_dir()
            lit = self._unshadowed(p) * np.clip(n @ sun, 0, None)
            out += lit[:, None] * cond.sun * np.asarray(cond.sun_color, np.float32)
        if cond.night:
            acc = np.zeros(len(p), np.float32)
            for lx, ly, lz in self.plan.lamp_posts:
                v = np.array([lx, ly, lz]) - p
                d2 = np.maximum((v * v).sum(1), 0.1)
                inv = 1.0 / np.sqrt(d2)
                cos_p = np.clip((v * n).sum(1) * inv, 0, None)
                down = np.clip(v[:, 2] * inv, 0, None)  # lanterns shine mostly downwards
                acc += cos_p * (0.05 + 0.95 * down * down) / d2
            out += acc[:, None] * cond.lamp_power * np.asarray(cond.lamp_color, np.float32)
        return out

    def _unshadowed(self, p: np.ndarray) -> np.ndarray:
        """1 where the sun is visible from p (no segment in the way), else 0."""
        occ = self.occluders
        if occ is None or len(occ) == 0:
            return np.ones(len(p), np.float32)
        sun = self.sun_dir()
        sh = sun[:2] / np.linalg.norm(sun[:2])
        slope = sun[2] / np.linalg.norm(sun[:2])
        out = np.ones(len(p), np.float32)
        ax, ay, ex, ey, z0, z1 = (occ[:, k] for k in range(6))
        denom = sh[0] * ey - sh[1] * ex  # cross(sun, e)
        ok_seg = np.abs(denom) > 1e-9
        denom = np.where(ok_seg, denom, 1.0)
        for start in range(0, len(p), 4096):
            q = p[start : start + 4096]
            rx = ax[None, :] - q[:, 0:1]
            ry = ay[None, :] - q[:, 1:2]
            t = (rx * ey - ry * ex) / denom
            s = (rx * sh[1] - ry * sh[0]) / denom
            z = q[:, 2:3] + t * slope
            blocked = ok_seg & (t > 1e-3) & (s >= 0) & (s <= 1) & (z >= z0) & (z <= z1)
            out[start : start + len(q)] = np.where(blocked.any(1), 0.0, 1.0)
        return out

    def sky_view(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Outdoor ambient occlusion: open ground sees more sky than a facade's foot."""
        x0, y0, x1, y1 = self.plan.bbox
        d = np.minimum(
            np.minimum(p[:, 0] - x0, x1 - p[:, 0]), np.minimum(p[:, 1] - y0, y1 - p[:, 1])
        )
        up = np.clip(n[:, 2], 0, 1)
        ground = 1.0 - 0.45 * np.exp(-np.maximum(d, 0) / 5.0)
        wall = 0.45 + 0.35 * np.clip(p[:, 2] / max(self.plan.ceiling_height, 1.0), 0, 1)
        return (up * ground + (1 - up) * wall).astype(np.float32)

    def compute_ambient(self) -> None:
        """Per-room ambient irradiance: interreflection of the room's and neighbours' light."""
        rooms = self.plan.rooms
        if self.plan.outdoor:
            self.ambient = np.full((max(1, len(rooms)), 3), self.cond.ambient, np.float32)
            return
        mean = np.zeros((len(rooms), 3), np.float32)
        for i, rp in enumerate(rooms):
            x0, y0, x1, y1 = rp.rect
            gx, gy = np.meshgrid(
                np.linspace(x0 + 0.3, x1 - 0.3, 6), np.linspace(y0 + 0.3, y1 - 0.3, 6)
            )
            pts, nrm = [], []
            for z, normal in (
                (0.0, (0, 0, 1)),
                (1.2, (1, 0, 0)),
                (1.2, (-1, 0, 0)),
                (1.2, (0, 1, 0)),
                (1.2, (0, -1, 0)),
            ):
                pts.append(np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], 1))
                nrm.append(np.tile(np.array(normal, np.float64), (gx.size, 1)))
            p, nn = np.concatenate(pts), np.concatenate(nrm)
            mean[i] = self.direct(p, nn, np.full(len(p), i)).mean(0)
        neighbours: list[list[int]] = [[] for _ in rooms]
        for door in self.plan.doors:
            neighbours[door.a].append(door.b)
            neighbours[door.b].append(door.a)
        amb = np.zeros_like(mean)
        for i in range(len(rooms)):
            spill = np.mean([mean[j] for j in neighbours[i]], 0) if neighbours[i] else 0.0
            amb[i] = self.cond.ambient + 0.55 * mean[i] + 0.1 * spill
        self.ambient = amb
        self._lights.clear()  # door lights join the light lists below
        # an open door glows with the light of the room behind it, onto the floor in front
        for door in self.plan.doors:
            height = min(2.0, self.plan.ceiling_height)
            n = np.array([door.normal[0], door.normal[1], 0.0])
            along = np.array([-n[1], n[0], 0.0])
            us = np.linspace(-door.width / 2, door.width / 2, 4)[1:-1]
            zs = np.linspace(0.0, height, 5)[1:-1]
            uu, zz = np.meshgrid(us, zs)
            c = np.array([door.center[0], door.center[1], 0.0])
            pts = c + uu.ravel()[:, None] * along + zz.ravel()[:, None] * np.array([0, 0, 1.0])
            area = door.width * height / len(pts)
            # room a sees the door lit by room b, and vice versa
            for room, behind, normal in ((door.a, door.b, -n), (door.b, door.a, n)):
                radiance = 0.45 * (mean[behind] + amb[behind]) * 0.6
                self.door_lights.append((room, pts + normal * 0.05, normal, area, radiance))

    def irradiance(
        self, p: np.ndarray, n: np.ndarray, room: np.ndarray, sun: bool = True
    ) -> np.ndarray:
        """Direct plus ambient irradiance; ``sun=False`` leaves the (sharp) sun term out."""
        e = self.direct(p, n, room, sun)
        if self.plan.outdoor:
            amb = (
                self.cond.ambient
                * self.sky_view(p, n)[:, None]
                * np.asarray(self.cond.sky_color, np.float32)
            )
            return e + amb
        safe = np.clip(room, 0, len(self.ambient) - 1)
        # corners and the wall's foot receive less interreflected light
        z = p[:, 2]
        ceiling = self.plan.ceiling_height
        ao = 1.0 - 0.22 * np.exp(-z / 0.25) - 0.12 * np.exp(-(ceiling - z) / 0.2)
        return e + self.ambient[safe] * ao[:, None]
