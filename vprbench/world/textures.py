"""Painting: albedo (and emission) textures for every face, the floor and the ceiling.

Faces are sampled on a regular (u, z) texel grid of edge ``ts``; the floor and ceiling
share one world-aligned raster over the plan's bounding box. Textures here carry no
lighting; ``lighting.py`` multiplies them by irradiance per condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vprbench.world.decals import DECALS
from vprbench.world.materials import (
    FACADES,
    MATERIALS,
    ceiling_material,
    facade_windows,
    floor_material,
    screen_emission,
    vending_emission,
)
from vprbench.world.plan import Face, Plan, Segment

#: paint order: background layers first, door frames last
_DECAL_ORDER = {"tiles": 0, "baseboard": 1, "frame": 3}


@dataclass
class FaceTexture:
    albedo: np.ndarray  # (nz, nu, 3) float32
    z0: float
    ts: float  # texel edge (m)
    sky: np.ndarray | None = None  # (nz, nu, 3) view through windows
    screen: np.ndarray | None = None  # (nz, nu, 3) self-lit displays
    window: np.ndarray | None = None  # (nz, nu) sunlight transmittance
    nightwin: np.ndarray | None = None  # (nz, nu) facade windows lit at night
    blind: np.ndarray | None = None  # (nz, nu) slat shading of venetian blinds
    flat: bool = False  # one texel (caps, unseen sides)

    @property
    def shape(self) -> tuple[int, int]:
        return self.albedo.shape[0], self.albedo.shape[1]


#: textures are painted at this many samples per texel edge and box-filtered, so lines
#: thinner than a texel (grout, seams) shade their texels instead of aliasing
SUPERSAMPLE = 2


def _downsample(a: np.ndarray, k: int) -> np.ndarray:
    if k == 1:
        return a
    h, w = a.shape[0] // k, a.shape[1] // k
    return a.reshape(h, k, w, k, *a.shape[2:]).mean(axis=(1, 3)).astype(np.float32)


def paint_face(face: Face | None, seg: Segment, ts: float) -> FaceTexture:
    """Texture of one side of ``seg``; ``None`` (a side nobody sees) is a dark texel."""
    if face is None:
        return FaceTexture(np.full((1, 1, 3), 0.05, np.float32), seg.z0, 1e3, flat=True)
    if face.material == "cap":
        color = np.asarray(face.color, np.float32).reshape(1, 1, 3)
        return FaceTexture(color, seg.z0, 1e3, flat=True)
    k = SUPERSAMPLE
    ts = ts * face.texel_scale
    tex = _paint_fine(face, seg, ts / k, k)
    tex.ts = ts
    tex.albedo = _downsample(tex.albedo, k)
    for name in ("sky", "screen", "window", "nightwin", "blind"):
        layer = getattr(tex, name)
        if layer is not None:
            setattr(tex, name, _downsample(layer, k))
    return tex


def _paint_fine(face: Face, seg: Segment, ts: float, k: int) -> FaceTexture:
    length = seg.length
    nu = max(1, math.ceil(length / (ts * k))) * k
    nz = max(1, math.ceil((seg.z1 - seg.z0) / (ts * k))) * k
    u = np.minimum((np.arange(nu, dtype=np.float32) + 0.5) * ts, length)
    z = np.minimum(seg.z0 + (np.arange(nz, dtype=np.float32) + 0.5) * ts, seg.z1)
    uu, zz = np.meshgrid(u, z)
    tex = FaceTexture(MATERIALS[face.material](uu, zz, face.color, face.seed), seg.z0, ts)
    if face.material == "screen":
        tex.screen = screen_emission(uu, zz, face.seed)
    elif face.material == "vending":
        tex.screen = vending_emission(uu, zz, face.seed)
    elif face.material == "facade" or face.material in FACADES:
        tex.nightwin = facade_windows(uu, zz).astype(np.float32)
        # by day the glass mirrors the sky, so windows are not simply dark holes
        tex.sky = tex.nightwin[..., None] * np.float32([0.32, 0.36, 0.42])
    if face.baseboard:
        low = zz < 0.08
        dark = np.asarray(face.color, np.float32) * 0.45
        tex.albedo = np.where(low[..., None], dark, tex.albedo)
    for decal in sorted(face.decals, key=lambda d: _DECAL_ORDER.get(d.kind, 2)):
        iu0, iu1 = max(0, int(decal.u0 / ts)), min(nu, math.ceil(decal.u1 / ts))
        iz0 = max(0, int((decal.z0 - seg.z0) / ts))
        iz1 = min(nz, math.ceil((decal.z1 - seg.z0) / ts))
        if iu1 <= iu0 or iz1 <= iz0:
            continue
        lu = uu[iz0:iz1, iu0:iu1] - decal.u0
        lz = zz[iz0:iz1, iu0:iu1] - decal.z0
        paint = DECALS[decal.kind](
            lu, lz, decal.u1 - decal.u0, decal.z1 - decal.z0, decal.color, decal.seed
        )
        region = (slice(iz0, iz1), slice(iu0, iu1))
        if paint.alpha is None:
            tex.albedo[region] = paint.albedo
        else:
            a = paint.alpha[..., None]
            tex.albedo[region] = tex.albedo[region] * (1 - a) + paint.albedo * a
        for name in ("sky", "screen"):
            layer = getattr(paint, name)
            if layer is not None:
                if getattr(tex, name) is None:
                    setattr(tex, name, np.zeros((nz, nu, 3), np.float32))
                getattr(tex, name)[region] = layer
        for name in ("window", "blind"):
            layer = getattr(paint, name)
            if layer is not None:
                if getattr(tex, name) is None:
                    setattr(tex, name, np.zeros((nz, nu), np.float32))
                getattr(tex, name)[region] = layer
    return tex


@dataclass
class Raster:
    """A world-aligned (ny, nx) grid of texels over the plan's bounding box."""

    x0: float
    y0: float
    res: float
    nx: int
    ny: int
    room: np.ndarray  # (ny, nx) int16, -1 outside every room
    floor: np.ndarray  # (ny, nx, 3) albedo
    ceiling: np.ndarray | None  # (ny, nx, 3) albedo; None outdoors
    lamp: np.ndarray | None  # (ny, nx) int16 index of the lamp fixture there, -1 none
    ao: np.ndarray  # (ny, nx) ambient occlusion of the floor (walls, furniture)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        xs = self.x0 + (np.arange(self.nx, dtype=np.float32) + 0.5) * self.res
        ys = self.y0 + (np.arange(self.ny, dtype=np.float32) + 0.5) * self.res
        return xs, ys

    def index_box(self, rect: tuple[float, float, float, float]) -> tuple[slice, slice]:
        x0, y0, x1, y1 = rect
        ix0 = max(0, round((x0 - self.x0) / self.res))
        ix1 = min(self.nx, round((x1 - self.x0) / self.res))
        iy0 = max(0, round((y0 - self.y0) / self.res))
        iy1 = min(self.ny, round((y1 - self.y0) / self.res))
        return slice(iy0, iy1), slice(ix0, ix1)


def paint_raster(plan: Plan, res: float) -> Raster:
    """Floor and ceiling albedo, room ids, lamp fixtures and floor ambient occlusion."""
    bx0, by0, bx1, by1 = plan.bbox
    x0, y0 = bx0 - res, by0 - res
    nx = math.ceil((bx1 - bx0) / res) + 2
    ny = math.ceil((by1 - by0) / res) + 2
    room = np.full((ny, nx), -1, np.int16)
    floor = np.full((ny, nx, 3), 0.3, np.float32)
    ceiling = None if plan.outdoor else np.full((ny, nx, 3), 0.7, np.float32)
    lamp = None if plan.outdoor else np.full((ny, nx), -1, np.int16)
    ao = np.ones((ny, nx), np.float32)
    raster = Raster(x0, y0, res, nx, ny, room, floor, ceiling, lamp, ao)
    xs, ys = raster.centers()
    k = SUPERSAMPLE
    sub = (np.arange(k, dtype=np.float32) + 0.5) / k * res - res / 2

    def fine(sx: slice, sy: slice) -> tuple[np.ndarray, np.ndarray]:
        fx = (xs[sx][:, None] + sub[None, :]).ravel()
        fy = (ys[sy][:, None] + sub[None, :]).ravel()
        return np.meshgrid(fx, fy)

    for i, rp in enumerate(plan.rooms):
        sy, sx = raster.index_box(rp.rect)
        gx, gy = np.meshgrid(xs[sx], ys[sy])
        room[sy, sx] = i
        fx, fy = fine(sx, sy)
        floor[sy, sx] = _downsample(
            floor_material(
                rp.floor.material, fx, fy, rp.floor.color, rp.floor.accent, rp.floor.seed
            ),
            k,
        )
        if ceiling is not None:
            ceiling[sy, sx] = _downsample(
                ceiling_material(rp.ceiling.material, fx, fy, rp.ceiling.color, rp.ceiling.seed), k
            )
        rx0, ry0, rx1, ry1 = rp.rect
        d = np.minimum(np.minimum(gx - rx0, rx1 - gx), np.minimum(gy - ry0, ry1 - gy))
        ao[sy, sx] = 1.0 - 0.3 * np.exp(-d / 0.2)
    for rect, surface in plan.ground:
        sy, sx = raster.index_box(rect)
        fx, fy = fine(sx, sy)
        room[sy, sx] = 0
        floor[sy, sx] = _downsample(
            floor_material(surface.material, fx, fy, surface.color, surface.accent, surface.seed), k
        )
    if lamp is not None and ceiling is not None:
        for k, lp in enumerate(plan.lamps):
            rect = (
                lp.x - lp.size[0] / 2,
                lp.y - lp.size[1] / 2,
                lp.x + lp.size[0] / 2,
                lp.y + lp.size[1] / 2,
            )
            sy, sx = raster.index_box(rect)
            lamp[sy, sx] = k
            ceiling[sy, sx] = 0.9
    if plan.footprints:
        mask = np.zeros((ny, nx), np.uint8)
        for poly, cap in zip(plan.footprints, plan.footprint_caps, strict=True):
            pts = np.round((poly - np.array([x0, y0])) / res).astype(np.int32)
            single = np.zeros((ny, nx), np.uint8)
            cv2.fillPoly(single, [pts], 1)
            floor[single > 0] = np.asarray(cap, np.float32)
            mask |= single
        sigma = max(0.5, 0.12 / res)
        blur = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma)
        ao *= np.where(mask > 0, 1.0, 1.0 - 0.55 * np.clip(blur * 1.6, 0, 1))
    return raster
