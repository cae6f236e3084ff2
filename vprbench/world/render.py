"""Vectorised ray caster for cylindrical 360° panoramas over extruded 2D segments.

Per image column one horizontal ray is cast from the camera. The nearest *full* segment
(floor to ceiling: walls, facades) ends the ray; *partial* segments (furniture, lintels,
people) in front of it are sorted by depth and composited per row using each segment's
[z0, z1]: row r sees height z = h + t * tan(phi_r) on a segment at distance t, so a desk
hides only the lower rows and the wall behind shows above it. Rows no segment covers
see the floor (tan < 0) or the ceiling/sky, looked up analytically in world rasters.

Column c looks towards yaw - 360° * c / W (clockwise, like a camera panning right), so
rotating the robot by +90° shifts the panorama circularly by W/4 columns to the right.
Rows are linear in tan(elevation) (a true cylinder), top row looking up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: partial segments composited per column at most (nearest first)
MAX_LAYERS = 6


@dataclass
class SegmentArrays:
    """Struct-of-arrays view of a segment list (float32 for speed)."""

    ax: np.ndarray
    ay: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    length: np.ndarray
    z0: np.ndarray
    z1: np.ndarray
    face: np.ndarray  # (S, 2) int64 atlas face ids, [left, right]

    @classmethod
    def build(cls, rows: np.ndarray, faces: np.ndarray) -> SegmentArrays:
        """``rows`` (S, 6): ax, ay, bx, by, z0, z1."""
        rows = np.asarray(rows, np.float64).reshape(-1, 6)
        ex, ey = rows[:, 2] - rows[:, 0], rows[:, 3] - rows[:, 1]
        f32 = np.float32
        return cls(
            rows[:, 0].astype(f32),
            rows[:, 1].astype(f32),
            ex.astype(f32),
            ey.astype(f32),
            np.hypot(ex, ey).astype(f32),
            rows[:, 4].astype(f32),
            rows[:, 5].astype(f32),
            np.asarray(faces, np.int64).reshape(-1, 2),
        )

    def __len__(self) -> int:
        return len(self.ax)

    def take(self, idx: np.ndarray) -> SegmentArrays:
        return SegmentArrays(
            self.ax[idx],
            self.ay[idx],
            self.ex[idx],
            self.ey[idx],
            self.length[idx],
            self.z0[idx],
            self.z1[idx],
            self.face[idx],
        )


@dataclass
class Scene:
    """Everything one sequence needs to render: geometry, face table, baked atlas."""

    full: SegmentArrays
    partial: SegmentArrays
    atlas: np.ndarray  # (N,) uint32 display colours of all texels, RGB0 bytes (pack_rgb)
    face_off: np.ndarray  # (F,) int32 first texel of each face
    face_nu: np.ndarray  # (F,) int32 texels along u
    face_nz: np.ndarray  # (F,) int32 texels along z
    face_scale: np.ndarray  # (F,) float32 texels per metre
    grid: tuple[float, float, float, int, int]  # floor/ceiling raster x0, y0, res, nx, ny
    floor_off: int
    ceiling_off: int  # -1 outdoors (sky instead)
    ceiling_height: float
    sky_off: int = -1
    sky_shape: tuple[int, int] = (0, 0)  # (elevation bins, azimuth bins)
    sky_tmax: float = 1.0


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> (N,) uint32 so one gather fetches a whole pixel."""
    rgba = np.zeros((len(rgb), 4), np.uint8)
    rgba[:, :3] = rgb
    return rgba.view(np.uint32).ravel()


def _intersect(
    seg: SegmentArrays, x: float, y: float, dx: np.ndarray, dy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter t and segment parameter s, both (W, S); t = inf where missed."""
    rx = seg.ax - np.float32(x)  # (S,)
    ry = seg.ay - np.float32(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = dx[:, None] * seg.ey[None, :] - dy[:, None] * seg.ex[None, :]
        inv = np.float32(1.0) / denom
        t = (rx * seg.ey - ry * seg.ex)[None, :] * inv
        s = (rx[None, :] * dy[:, None] - ry[None, :] * dx[:, None]) * inv
    hit = (t > 1e-3) & (s >= 0) & (s <= 1)
    return np.where(hit, t, np.float32(np.inf)), s


class Camera:
    """Per-resolution constants: column directions (before yaw) and row tangents."""

    def __init__(self, height: int, width: int, vfov_deg: float, camera_height: float) -> None:
        self.height, self.width = height, width
        self.h = float(camera_height)
        self.tmax = math.tan(math.radians(vfov_deg) / 2)
        r = np.arange(height, dtype=np.float32)
        self.tan = (self.tmax * (1 - 2 * (r + 0.5) / height)).astype(np.float32)  # (H,)
        self.rows = r[:, None]  # (H, 1)
        self.cols = np.arange(width, dtype=np.int64)
        self.cols32 = self.cols.astype(np.int32)
        self.cull = True  # angular culling of partial segments (tests compare with False)
        self.bins = min(32, width)
        self.bin_starts = (np.arange(self.bins) * width // self.bins).astype(np.int64)
        self.col_angle = (-2 * math.pi * self.cols / width).astype(np.float64)
        self.tan_col = self.tan[:, None]
        self.pad_zero = np.zeros((1, width), np.float32)
        self.pad_int = np.zeros((1, width), np.int32)
        lower = self.tan < 0
        self.n_upper = int((~lower).sum())
        with np.errstate(divide="ignore"):
            self.floor_dist = (self.h / np.maximum(-self.tan[lower], 1e-6)).astype(np.float32)
            self.ceil_dist_unit = (1.0 / np.maximum(self.tan[~lower], 1e-6)).astype(np.float32)

    def render(self, scene: Scene, x: float, y: float, yaw_deg: float) -> np.ndarray:
        """Panorama (H, W, 3) uint8 of ``scene`` from (x, y) facing ``yaw_deg``."""
        packed = self.render_packed(scene, x, y, yaw_deg)
        return packed.view(np.uint8).reshape(self.height, self.width, 4)[..., :3].copy()

    def render_packed(self, scene: Scene, x: float, y: float, yaw_deg: float) -> np.ndarray:
        """Panorama (H, W) uint32, RGB bytes packed little-endian (the atlas's format)."""
        az = math.radians(yaw_deg) + self.col_angle
        dx = np.cos(az).astype(np.float32)
        dy = np.sin(az).astype(np.float32)
        cols = self.cols

        # 1. nearest full-height segment per column ends the ray
        tfull_all, sfull_all = _intersect(scene.full, x, y, dx, dy)
        jf = np.argmin(tfull_all, axis=1)
        tf = tfull_all[cols, jf]
        sf = sfull_all[cols, jf]
        full = scene.full
        side_f = (full.ex * (np.float32(y) - full.ay) - full.ey * (np.float32(x) - full.ax)) <= 0
        face_f = full.face[jf, side_f[jf].astype(np.int64)]
        layers = [(tf, sf * full.length[jf], face_f, full.z0[jf], full.z1[jf])]

        # 2. partial segments closer than that wall, nearest MAX_LAYERS per column
        part = scene.partial
        if len(part):
            near = self._maybe_visible(part, x, y, az[0], tf) if self.cull else None
            sub = part if near is None else part.take(np.nonzero(near)[0])
            if len(sub):
                layers = self._partial_layers(sub, x, y, dx, dy, tf) + layers

        # 3. per pixel, the first layer whose [z0, z1] covers the row's height
        with np.errstate(invalid="ignore"):  # rays that hit nothing carry t = inf, s = nan
            return self._composite(scene, x, y, dx, dy, az, layers)

    def _composite(
        self,
        scene: Scene,
        x: float,
        y: float,
        dx: np.ndarray,
        dy: np.ndarray,
        az: np.ndarray,
        layers: list[tuple[np.ndarray, ...]],
    ) -> np.ndarray:
        """Texel of every pixel from the depth-ordered layers, then the atlas lookup."""
        hh, ww = self.height, self.width
        nl = len(layers)
        t_l, u_l, face_l, z0_l, z1_l = (np.stack(a) for a in zip(*layers, strict=True))  # (L, W)
        nu = scene.face_nu[face_l]
        nz = scene.face_nz[face_l]
        scale = scene.face_scale[face_l]  # texels per metre
        iu = np.minimum((u_l * scale).astype(np.int32), nu - 1)
        base = scene.face_off[face_l] + np.maximum(iu, 0) * nz  # (L, W)
        # texel row of height z = h + t * tan: (h - z0) * scale + (t * scale) * tan
        offset_l = (np.float32(self.h) - z0_l) * scale
        slope_l = t_l * scale
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_t = np.float32(1.0) / (t_l * np.float32(self.tmax))
            half = np.float32(hh / 2)
            r_top = half * (1 - (z1_l - np.float32(self.h)) * inv_t) - np.float32(0.5)
            r_bot = half * (1 - (z0_l - np.float32(self.h)) * inv_t) - np.float32(0.5)
        rows = self.rows
        idx = np.full((hh, ww), nl, np.int8)
        for layer in range(nl - 1, -1, -1):
            cover = rows >= r_top[layer]
            cover &= rows <= r_bot[layer]
            np.copyto(idx, np.int8(layer), where=cover)

        # 4. texel index of every pixel: segment texel or floor / ceiling / sky texel
        flat = idx.astype(np.int32)
        flat *= ww
        flat += self.cols32  # (H, W); idx == nl picks the padding row below
        slope_pix = np.concatenate([slope_l, self.pad_zero]).ravel().take(flat)
        offset_pix = np.concatenate([offset_l, self.pad_zero]).ravel().take(flat)
        base_pix = np.concatenate([base, self.pad_int]).ravel().take(flat)
        nzm1 = np.concatenate([nz - 1, self.pad_int]).ravel().take(flat)
        z_pix = slope_pix
        z_pix *= self.tan_col
        z_pix += offset_pix
        iz = np.minimum(np.maximum(z_pix, 0).astype(np.int32), nzm1)
        iz += base_pix
        fc = self._floor_ceiling(scene, x, y, dx, dy, az)
        np.copyto(iz, fc, where=idx == nl)
        return scene.atlas.take(iz)

    def _partial_layers(
        self,
        sub: SegmentArrays,
        x: float,
        y: float,
        dx: np.ndarray,
        dy: np.ndarray,
        tf: np.ndarray,
    ) -> list[tuple[np.ndarray, ...]]:
        """Hits of partial segments in front of the wall, as depth-ordered (W,) layers.

        Hits are sparse (a few per column among many segments), so they are listed and
        sorted by (column, depth) instead of sorting a dense (W, S) array.
        """
        tp, sp = _intersect(sub, x, y, dx, dy)
        col, seg = np.nonzero(tp < tf[:, None])
        if len(col) == 0:
            return []
        t = tp[col, seg]
        order = np.lexsort((t, col))
        col, seg, t = col[order], seg[order], t[order]
        rank = np.arange(len(col)) - np.searchsorted(col, col, side="left")
        k = int(min(rank.max() + 1, MAX_LAYERS))
        keep = rank < k
        col, seg, t, rank = col[keep], seg[keep], t[keep], rank[keep]
        side = (sub.ex * (np.float32(y) - sub.ay) - sub.ey * (np.float32(x) - sub.ax)) <= 0
        ww = self.width
        t_l = np.full((k, ww), np.inf, np.float32)
        u_l = np.zeros((k, ww), np.float32)
        face_l = np.zeros((k, ww), np.int64)
        z0_l = np.zeros((k, ww), np.float32)
        z1_l = np.zeros((k, ww), np.float32)
        t_l[rank, col] = t
        u_l[rank, col] = sp[col, seg] * sub.length[seg]
        face_l[rank, col] = sub.face[seg, side[seg].astype(np.int64)]
        z0_l[rank, col] = sub.z0[seg]
        z1_l[rank, col] = sub.z1[seg]
        return [(t_l[i], u_l[i], face_l[i], z0_l[i], z1_l[i]) for i in range(k)]

    def _maybe_visible(
        self, seg: SegmentArrays, x: float, y: float, yaw: float, tf: np.ndarray
    ) -> np.ndarray:
        """Segments that may show in front of the walls: a conservative angular cull.

        A segment can only be seen in the columns it spans, and only if it is nearer than
        the farthest wall there. Columns are grouped in bins; the largest wall distance over
        a circular range of bins comes from a sparse table (O(1) per segment).
        """
        ww, nb = self.width, self.bins
        finite = np.where(np.isfinite(tf), tf, np.float32(1e9))
        binmax = np.maximum.reduceat(finite, self.bin_starts)
        table = [np.concatenate([binmax, binmax])]
        while 2 ** len(table) <= nb:
            prev, step = table[-1], 2 ** (len(table) - 1)
            table.append(np.maximum(prev[:-step], prev[step:]))
        scale = ww / (2 * math.pi)
        c0 = np.mod((yaw - np.arctan2(seg.ay - y, seg.ax - x)) * scale, ww)
        c1 = np.mod((yaw - np.arctan2(seg.ay + seg.ey - y, seg.ax + seg.ex - x)) * scale, ww)
        span = np.mod(c1 - c0, ww)
        wide = span > ww / 2  # the segment's shorter arc runs the other way round
        start = np.mod(np.where(wide, c1, c0) - 1.0, ww)  # a column of slack each side
        length = np.where(wide, ww - span, span) + 2.0
        b0 = np.floor(start * nb / ww).astype(np.int64)
        nbins = np.floor((start + length) * nb / ww).astype(np.int64) - b0 + 1
        nbins = np.clip(nbins, 1, nb)
        level = np.floor(np.log2(nbins)).astype(np.int64)
        reach = np.empty(len(seg), np.float32)
        for k in np.unique(level):
            sel = level == k
            row = table[k]
            reach[sel] = np.maximum(row[b0[sel]], row[b0[sel] + nbins[sel] - 2**k])
        return _distance_to_segments(seg, x, y) < reach + np.float32(1e-3)

    def _floor_ceiling(
        self, scene: Scene, x: float, y: float, dx: np.ndarray, dy: np.ndarray, az: np.ndarray
    ) -> np.ndarray:
        gx0, gy0, res, nx, ny = scene.grid
        inv = np.float32(1.0 / res)
        ox, oy = np.float32((x - gx0) / res), np.float32((y - gy0) / res)
        d = self.floor_dist[:, None] * inv
        ix = np.minimum(np.maximum(ox + d * dx, 0).astype(np.int32), nx - 1)
        iy = np.minimum(np.maximum(oy + d * dy, 0).astype(np.int32), ny - 1)
        lower = iy * nx + ix + scene.floor_off
        if scene.ceiling_off >= 0:
            d = (scene.ceiling_height - self.h) * self.ceil_dist_unit[:, None] * inv
            ix = np.minimum(np.maximum(ox + d * dx, 0).astype(np.int32), nx - 1)
            iy = np.minimum(np.maximum(oy + d * dy, 0).astype(np.int32), ny - 1)
            upper = iy * nx + ix + scene.ceiling_off
        else:
            n_el, n_az = scene.sky_shape
            el = np.arctan(self.tan[: self.n_upper]) / math.atan(scene.sky_tmax)
            ie = np.clip((el * n_el).astype(np.int32), 0, n_el - 1)
            ia = (np.mod(az, 2 * math.pi) / (2 * math.pi) * n_az).astype(np.int32) % n_az
            upper = scene.sky_off + ie[:, None] * n_az + ia[None, :]
        return np.concatenate([upper, lower]).astype(np.int32, copy=False)


def _distance_to_segments(seg: SegmentArrays, x: float, y: float) -> np.ndarray:
    """Euclidean distance from (x, y) to every segment (S,)."""
    px, py = np.float32(x) - seg.ax, np.float32(y) - seg.ay
    l2 = np.maximum(seg.ex * seg.ex + seg.ey * seg.ey, np.float32(1e-12))
    t = np.clip((px * seg.ex + py * seg.ey) / l2, 0, 1)
    return np.hypot(px - t * seg.ex, py - t * seg.ey)
