"""Deterministic procedural noise: integer hashing and value noise over metric coordinates.

Textures must be identical on every run and platform, so they come from a stateless
integer hash of lattice coordinates (uint32 arithmetic wraps identically everywhere)
instead of a random generator that would depend on call order.
"""

from __future__ import annotations

import hashlib

import numpy as np

_M1 = np.uint32(0x8DA6B343)
_M2 = np.uint32(0xD8163841)
_M3 = np.uint32(0xCB1AB31F)
_M4 = np.uint32(0x5BD1E995)


def stable_seed(*parts: object) -> int:
    """A 32-bit seed from arbitrary parts (str/int), stable across runs (unlike ``hash``)."""
    digest = hashlib.sha256("\x1f".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:4], "little")


def hash2(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform float32 in [0, 1) per integer lattice point (ix, iy)."""
    with np.errstate(over="ignore"):
        ix, iy = np.broadcast_arrays(np.asarray(ix), np.asarray(iy))
        h = ix.astype(np.int64).astype(np.uint32) * _M1
        h ^= iy.astype(np.int64).astype(np.uint32) * _M2
        h ^= np.uint32(seed & 0xFFFFFFFF) * _M3
        h ^= h >> np.uint32(15)
        h *= _M4
        h ^= h >> np.uint32(13)
        h *= _M1
        h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _is_grid(u: np.ndarray, v: np.ndarray) -> bool:
    """True when u varies only along axis 1 and v only along axis 0 (a meshgrid).

    Checked on the first, middle and last rows and columns only: textures are always
    painted on (transformed) meshgrids, and a full check would cost more than the noise.
    """
    if u.ndim != 2 or u.shape != v.shape or u.size == 0:
        return False
    rows = [0, u.shape[0] // 2, u.shape[0] - 1]
    cols = [0, u.shape[1] // 2, u.shape[1] - 1]
    return all(np.array_equal(u[r], u[0]) for r in rows) and all(
        np.array_equal(v[:, c], v[:, 0]) for c in cols
    )


def _smooth_axis(coord: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    f = coord.astype(np.float64) / scale
    i = np.floor(f)
    t = (f - i).astype(np.float32)
    return i.astype(np.int64), t * t * (3.0 - 2.0 * t)


def _value_noise_grid(u1: np.ndarray, v1: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Separable evaluation on a grid: hash the lattice once, interpolate rows then columns."""
    iu, tu = _smooth_axis(u1, scale)
    iv, tv = _smooth_axis(v1, scale)
    u0, v0 = iu.min(), iv.min()
    lu = np.arange(u0, iu.max() + 2)
    lv = np.arange(v0, iv.max() + 2)
    lattice = hash2(lu[None, :], lv[:, None], seed)  # (lat_v, lat_u)
    cu = iu - u0
    along_u = lattice[:, cu] * (1 - tu) + lattice[:, cu + 1] * tu  # (lat_v, nu)
    cv = iv - v0
    return along_u[cv] * (1 - tv)[:, None] + along_u[cv + 1] * tv[:, None]


def value_noise(u: np.ndarray, v: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] with feature size ``scale`` (metres)."""
    u, v = np.asarray(u), np.asarray(v)
    if u.shape == v.shape and _is_grid(u, v):
        return _value_noise_grid(u[0], v[:, 0], scale, seed)
    fu = np.asarray(u, dtype=np.float64) / scale
    fv = np.asarray(v, dtype=np.float64) / scale
    iu = np.floor(fu)
    iv = np.floor(fv)
    tu = (fu - iu).astype(np.float32)
    tv = (fv - iv).astype(np.float32)
    tu = tu * tu * (3.0 - 2.0 * tu)
    tv = tv * tv * (3.0 - 2.0 * tv)
    iu = iu.astype(np.int64)
    iv = iv.astype(np.int64)
    a = hash2(iu, iv, seed)
    b = hash2(iu + 1, iv, seed)
    c = hash2(iu, iv + 1, seed)
    d = hash2(iu + 1, iv + 1, seed)
    top = a + (b - a) * tu
    bottom = c + (d - c) * tu
    return top + (bottom - top) * tv


def fbm(u: np.ndarray, v: np.ndarray, scale: float, seed: int, octaves: int = 3) -> np.ndarray:
    """Fractal sum of value noise octaves, zero-mean, roughly in [-0.5, 0.5]."""
    total = np.zeros(np.broadcast(u, v).shape, dtype=np.float32)
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        total += amplitude * (value_noise(u, v, scale / 2**octave, seed + 7919 * octave) - 0.5)
        norm += amplitude
        amplitude *= 0.5
    return total / norm


def cell_random(
    u: np.ndarray, v: np.ndarray, size_u: float, size_v: float, seed: int
) -> np.ndarray:
    """One uniform value per rectangular cell (tiles, planks, book spines)."""
    return hash2(np.floor(u / size_u), np.floor(v / size_v), seed)
