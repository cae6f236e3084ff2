"""Baking: irradiance on every texel under one condition, exposure, display values.

Irradiance (:mod:`vprbench.world.irradiance`) is evaluated once per condition on all
static texels (coarse grid, bilinearly upsampled, because diffuse light varies slowly)
plus full-resolution direct sun, whose patches must keep hard edges and the shadows of
window mullions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vprbench.world.conditions import Condition
from vprbench.world.irradiance import FaceRef, Irradiance, WindowLight, face_normal
from vprbench.world.noise import fbm, hash2, stable_seed
from vprbench.world.plan import Segment
from vprbench.world.textures import Raster

__all__ = ["Baker", "FaceRef", "WindowLight", "face_normal", "sky_radiance"]


@dataclass
class Baker(Irradiance):
    """Irradiance and exposure of one plan under one condition."""

    exposure: float = 1.0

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
