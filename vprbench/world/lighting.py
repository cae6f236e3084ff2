"""Baking: irradiance on every texel under one condition, exposure, display values.

Irradiance is evaluated once per condition on all static texels (coarse grid, bilinearly
upsampled, because diffuse light varies slowly) plus full-resolution direct sun, whose
patches must keep hard edges and the shadows of window mullions. Light from a window or
lamp reaches only its own room (rooms are convex, so nothing inside can shadow it). What
leaks between rooms comes through the doors: each open door is a dim area light carrying
the brightness of the room behind it, and each room's ambient term is a share of its own
and its neighbours' direct light. Outdoors the sun is traced against every segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from vprbench.world.conditions import Condition
from vprbench.world.noise import fbm, hash2, stable_seed
from vprbench.world.plan import Plan, Segment
from vprbench.world.textures import FaceTexture, Raster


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
class Baker:
    """Irradiance and exposure of one plan under one condition."""

    plan: Plan
    cond: Condition
    ts: float
    windows: list[WindowLight] = field(default_factory=list)
    ambient: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    exposure: float = 1.0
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

    # --- baking --------------------------------------------------------------------

    def bake_face(self, ref: FaceRef) -> np.ndarray:
        """Linear radiance (nz, nu, 3) of one face."""
        tex, seg = ref.tex, ref.seg
        nz, nu = tex.shape
        n = face_normal(seg, ref.side)
        a = np.array(seg.a)
        e = (np.array(seg.b) - a) / max(seg.length, 1e-9)
        if tex.flat:
            if ref.room < 0 and not self.plan.outdoor:
                return tex.albedo * 0.02
            top = seg.z1 < 1.0 + 1e-6 or seg.z0 < 0.05
            z = seg.z1 if top else seg.z0
            mid = (a + np.array(seg.b)) / 2
            p = np.array([[mid[0], mid[1], z]])
            nn = np.array([[0.0, 0.0, 1.0 if top else -1.0]])
            return tex.albedo * self.irradiance(p, nn, np.array([ref.room]))[0]
        step = 0.15
        cu = max(2, math.ceil(seg.length / step) + 1)
        cz = max(2, math.ceil((seg.z1 - seg.z0) / step) + 1)
        us = np.linspace(0, seg.length, cu)
        zs = np.linspace(seg.z0, seg.z1, cz)
        uu, zz = np.meshgrid(us, zs)
        p = np.stack([a[0] + e[0] * uu.ravel(), a[1] + e[1] * uu.ravel(), zz.ravel()], 1)
        p[:, :2] += n[:2] * 0.02
        nn = np.tile(n, (len(p), 1))
        rooms = np.full(len(p), ref.room)
        cond = self.cond
        sun = cond.sun > 0
        # indoor sun patches are added at full resolution below, outdoor shadows stay soft
        coarse = self.irradiance(p, nn, rooms, sun=self.plan.outdoor)
        irr = cv2.resize(coarse.reshape(cz, cu, 3), (nu, nz), interpolation=cv2.INTER_LINEAR)
        irr = irr.reshape(nz, nu, 3)
        if sun and not self.plan.outdoor and ref.room >= 0:
            u = (np.arange(nu) + 0.5) * seg.length / nu
            z = seg.z0 + (np.arange(nz) + 0.5) * (seg.z1 - seg.z0) / nz
            fu, fz = np.meshgrid(u, z)
            pf = np.stack(
                [
                    a[0] + e[0] * fu.ravel() + n[0] * 0.02,
                    a[1] + e[1] * fu.ravel() + n[1] * 0.02,
                    fz.ravel(),
                ],
                1,
            )
            t = self._sun_transmittance(pf, ref.room) * max(0.0, float(n @ self.sun_dir()))
            irr = irr + (t.reshape(nz, nu, 1) * cond.sun * np.asarray(cond.sun_color, np.float32))
        albedo, sky_view = tex.albedo, tex.sky
        if tex.blind is not None and tex.window is not None and ref.room in self.blinds:
            glass = tex.window[..., None]
            slats = tex.blind[..., None] * np.float32([0.86, 0.85, 0.8])
            albedo = albedo * (1 - glass) + slats * glass
            if sky_view is not None:  # translucent slats glow with the daylight behind them
                sky_view = sky_view * (1 - glass) + glass * slats * np.float32(0.06)
        radiance = albedo * irr
        if ref.room < 0 and not self.plan.outdoor:
            radiance = radiance * 0.05
        if sky_view is not None:
            radiance = radiance + sky_view * (
                cond.sky * cond.view * np.asarray(cond.sky_color, np.float32)
            )
        if tex.screen is not None:
            radiance = radiance + tex.screen * cond.screen
        if tex.nightwin is not None and cond.night:
            lit = _lit_windows(seg, tex.shape, tex.ts)
            radiance = radiance + (tex.nightwin * lit)[..., None] * np.float32([1.6, 1.2, 0.7])
        return radiance.astype(np.float32)

    def bake_raster(self, raster: Raster) -> tuple[np.ndarray, np.ndarray | None]:
        """Linear radiance of the floor (ny, nx, 3) and the ceiling (or None outdoors)."""
        floor = np.zeros_like(raster.floor)
        ceiling = None if raster.ceiling is None else np.zeros_like(raster.ceiling)
        xs, ys = raster.centers()
        regions: list[tuple[int, tuple[float, float, float, float]]]
        if self.plan.outdoor:
            regions = [(0, self.plan.bbox)]
        else:
            regions = [(i, r.rect) for i, r in enumerate(self.plan.rooms)]
        step = 0.12 if not self.plan.outdoor else 0.2
        for i, rect in regions:
            sy, sx = raster.index_box(rect)
            h, w = sy.stop - sy.start, sx.stop - sx.start
            if h <= 0 or w <= 0:
                continue
            x0, y0, x1, y1 = rect
            cu = max(2, math.ceil((x1 - x0) / step) + 1)
            cv = max(2, math.ceil((y1 - y0) / step) + 1)
            gx, gy = np.meshgrid(np.linspace(x0, x1, cu), np.linspace(y0, y1, cv))
            for which, z, nz_ in (("floor", 0.0, 1.0), ("ceiling", self.plan.ceiling_height, -1.0)):
                if which == "ceiling" and ceiling is None:
                    continue
                p = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], 1)
                nn = np.tile(np.array([0.0, 0.0, nz_]), (len(p), 1))
                rooms = np.full(len(p), i)
                base = self.cond
                coarse = self.irradiance(p, nn, rooms, sun=False)
                irr = cv2.resize(
                    coarse.reshape(cv, cu, 3), (w, h), interpolation=cv2.INTER_LINEAR
                ).reshape(h, w, 3)
                if which == "floor" and base.sun > 0:
                    fx, fy = np.meshgrid(xs[sx], ys[sy])
                    pf = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], 1)
                    if self.plan.outdoor:
                        sun_t = self._unshadowed_fine(pf, step, fx.shape)
                    else:
                        sun_t = self._sun_transmittance(pf, i).reshape(fx.shape)
                    irr = irr + (sun_t * self.sun_dir()[2])[..., None] * base.sun * np.asarray(
                        base.sun_color, np.float32
                    )
                if which == "floor":
                    irr = irr * raster.ao[sy, sx, None]
                    floor[sy, sx] = raster.floor[sy, sx] * irr
                else:
                    assert ceiling is not None and raster.ceiling is not None
                    ceiling[sy, sx] = raster.ceiling[sy, sx] * irr
        if ceiling is not None and raster.lamp is not None:
            on = np.array([self.lamp_on(k) for k in range(len(self.plan.lamps))] + [False])
            lit = on[raster.lamp].astype(np.float32)
            ceiling = ceiling + lit[..., None] * 6.0 * self.cond.lamp_power * np.asarray(
                self.cond.lamp_color, np.float32
            )
        return floor.astype(np.float32), None if ceiling is None else ceiling.astype(np.float32)

    def _unshadowed_fine(self, p: np.ndarray, step: float, shape: tuple[int, int]) -> np.ndarray:
        """Sun visibility on a fine grid, traced at ``step`` and upsampled (soft edges)."""
        h, w = shape
        sub = max(1, round(step / max(self.ts, 1e-3) / 2))
        grid = p.reshape(h, w, 3)[::sub, ::sub]
        vis = self._unshadowed(grid.reshape(-1, 3)).reshape(grid.shape[:2])
        return cv2.resize(vis, (w, h), interpolation=cv2.INTER_LINEAR)

    def set_exposure(self, samples: list[np.ndarray]) -> None:
        lum = np.concatenate([s.reshape(-1, 3) @ np.float32([0.3, 0.59, 0.11]) for s in samples])
        key = float(np.median(lum)) if len(lum) else 1.0
        self.exposure = self.cond.target / max(key, 1e-6)

    def to_display(self, radiance: np.ndarray) -> np.ndarray:
        """Exposure, white balance and a gamma-2.2 transfer curve; highlights clip (blow out)."""
        wb = np.asarray(self.cond.white_balance, np.float32)
        x = np.clip(radiance * (self.exposure * wb), 0.0, 1.0)
        return np.round(np.power(x, 1 / 2.2) * 255).astype(np.uint8)


def _lit_windows(seg: Segment, shape: tuple[int, int], ts: float) -> np.ndarray:
    """Which facade windows glow at night: a fixed random subset per facade bay."""
    nz, nu = shape
    u = (np.arange(nu) + 0.5) * ts
    z = seg.z0 + (np.arange(nz) + 0.5) * ts
    uu, zz = np.meshgrid(u, z)
    seed = stable_seed("nightwin", round(seg.a[0], 2), round(seg.a[1], 2))
    return (hash2(np.floor(uu / 2.4), np.floor(zz / 3.2), seed) > 0.65).astype(np.float32)


def sky_radiance(cond: Condition, n_el: int, n_az: int, seed: int) -> np.ndarray:
    """Outdoor sky (n_el, n_az, 3), elevation bins from the horizon up, azimuth 0..2 pi."""
    el = (np.arange(n_el) + 0.5) / n_el
    az = (np.arange(n_az) + 0.5) / n_az * 2 * np.pi
    ee, aa = np.meshgrid(el, az, indexing="ij")
    # clouds on a seamless azimuth circle
    cx, cy = np.cos(aa) * 3.0, np.sin(aa) * 3.0
    clouds = np.clip(fbm(cx + ee * 2.0, cy + ee * 5.0, 1.2, seed, 4) * 2.2 + 0.3, 0, 1)
    if cond.night:
        # dark blue, with an orange glow of city light near the horizon
        base = (
            np.float32([0.4, 0.5, 1.0]) + np.float32([1.2, 0.8, 0.4]) * np.exp(-ee * 5)[..., None]
        )
        return (base * cond.sky * (1 + 0.4 * clouds[..., None])).astype(np.float32)
    horizon = np.float32([0.95, 0.95, 0.95])
    zenith = np.float32([0.45, 0.62, 0.95])
    blue = horizon + (zenith - horizon) * np.sqrt(ee)[..., None]
    white = np.float32([1.0, 1.0, 1.0]) * (0.85 + 0.15 * clouds)[..., None]
    rgb = blue + (white - blue) * (clouds**1.5)[..., None] * 0.8
    return (rgb * cond.sky).astype(np.float32)
