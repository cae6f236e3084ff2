"""Decals: windows, doors, posters, whiteboards, radiators... painted onto wall faces.

A decal function gets local metric coordinates (lu, lz) measured from the decal's lower
left corner, its size (w, h), colour and seed, and returns a ``DecalPaint``: albedo,
coverage (alpha) and optional emission ("sky" through windows, "screen") and window
transmittance (where sunlight passes).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vprbench.world.noise import cell_random, fbm, hash2, value_noise
from vprbench.world.plan import RGB


@dataclass
class DecalPaint:
    albedo: np.ndarray  # (h, w, 3)
    alpha: np.ndarray | None = None  # (h, w); None: fully opaque
    sky: np.ndarray | None = None  # (h, w, 3) view through glass, scaled by the sky radiance
    screen: np.ndarray | None = None  # (h, w, 3) self-lit displays
    window: np.ndarray | None = None  # (h, w) in [0, 1]: sunlight transmittance
    blind: np.ndarray | None = None  # (h, w) venetian-blind slat shading, where lowered


DecalFn = Callable[[np.ndarray, np.ndarray, float, float, RGB, int], DecalPaint]


def _rgb(color: RGB | tuple[float, float, float], shape: tuple[int, ...]) -> np.ndarray:
    return np.broadcast_to(np.asarray(color, np.float32), (*shape, 3)).copy()


def _border(lu: np.ndarray, lz: np.ndarray, w: float, h: float, b: float) -> np.ndarray:
    return (lu < b) | (lu > w - b) | (lz < b) | (lz > h - b)


def window(lu, lz, w, h, color, seed) -> DecalPaint:
    frame = _border(lu, lz, w, h, 0.06)
    if w > 1.0:
        frame |= np.abs(lu - w / 2) < 0.03
    frame |= np.abs(lz - 0.72 * h) < 0.025
    albedo = np.where(frame[..., None], _rgb(color, lu.shape), np.float32(0.05))
    # outside view: distant buildings and trees below a ragged skyline, sky above
    skyline = 0.35 + 0.25 * value_noise(lu, np.zeros_like(lu), 0.5, seed)
    frac = lz / h
    sky = np.float32([0.85, 0.9, 1.0]) * (0.85 + 0.15 * frac)[..., None]
    ground = (
        np.float32([0.32, 0.36, 0.3]) * (0.6 + 0.6 * value_noise(lu, lz, 0.15, seed + 1))[..., None]
    )
    view = np.where((frac < skyline)[..., None], ground, sky) * (~frame)[..., None]
    slats = 0.75 + 0.25 * np.cos(2 * np.pi * lz / 0.05)
    return DecalPaint(
        albedo,
        sky=view.astype(np.float32),
        window=(~frame).astype(np.float32),
        blind=slats.astype(np.float32),
    )


def glassdoor(lu, lz, w, h, color, seed) -> DecalPaint:
    return window(lu, lz, w, h, color, seed)


def radiator(lu, lz, w, h, color, seed) -> DecalPaint:
    fins = 0.72 + 0.28 * np.abs(np.sin(np.pi * lu / 0.05))
    fins = np.where((lz < 0.04) | (lz > h - 0.04), 1.0, fins)
    return DecalPaint(_rgb(color, lu.shape) * fins[..., None])


def frame(lu, lz, w, h, color, seed) -> DecalPaint:
    return DecalPaint(_rgb(color, lu.shape))


def door(lu, lz, w, h, color, seed) -> DecalPaint:
    edge = _border(lu, lz, w, h + 1.0, 0.07)
    grain = 1.0 + 0.12 * fbm(lu * 0.15, lz * 2, 0.03, seed, 2)
    panel = _rgb(color, lu.shape) * grain[..., None]
    handle = (np.abs(lz - 1.02) < 0.025) & (np.abs(lu - (w - 0.17)) < 0.07)
    plate = (np.abs(lz - 1.45) < 0.05) & (np.abs(lu - w / 2) < 0.1)
    out = np.where(edge[..., None], np.float32(0.88), panel)
    out = np.where(handle[..., None], np.float32(0.7), out)
    out = np.where(plate[..., None], np.float32([0.85, 0.85, 0.8]), out)
    return DecalPaint(out)


def poster(lu, lz, w, h, color, seed) -> DecalPaint:
    rng_vals = hash2(np.arange(8), np.zeros(8), seed)
    bg = np.float32([0.9, 0.9, 0.86]) if rng_vals[0] < 0.5 else np.asarray(color, np.float32)
    fg = np.asarray(color, np.float32) if rng_vals[0] < 0.5 else np.float32([0.95, 0.92, 0.85])
    out = _rgb(bg, lu.shape)
    fu, fz = lu / w, lz / h
    # picture block, title band and a few text lines, placed by the poster's seed
    top = 0.45 + 0.25 * rng_vals[1]
    pic = (fz > 0.12) & (fz < top) & (fu > 0.1) & (fu < 0.9)
    pic_col = np.float32([rng_vals[2], rng_vals[3], rng_vals[4]]) * 0.8
    blob = value_noise(lu, lz, 0.08 + 0.1 * rng_vals[5], seed + 3)[..., None]
    out = np.where(pic[..., None], pic_col * (0.5 + blob) + fg * 0.2, out)
    title = (fz > top + 0.08) & (fz < top + 0.2) & (fu > 0.08) & (fu < 0.92)
    out = np.where(title[..., None], fg, out)
    text = (
        (fz > top + 0.25)
        & (fz < 0.92)
        & (np.mod(lz, 0.035) < 0.012)
        & (fu > 0.1)
        & (fu < 0.1 + 0.8 * cell_random(lu, lz, 10.0, 0.035, seed + 4))
    )
    out = np.where(text[..., None], np.float32(0.25), out)
    out = np.where(_border(lu, lz, w, h, 0.012)[..., None], np.float32(0.2), out)
    return DecalPaint(np.clip(out, 0, 1).astype(np.float32))


def whiteboard(lu, lz, w, h, color, seed) -> DecalPaint:
    out = _rgb((0.9, 0.9, 0.9), lu.shape)
    strokes = (np.abs(fbm(lu, lz * 3, 0.25, seed, 2)) < 0.012) & (lz > 0.25) & (lz < h - 0.15)
    ink = (
        np.float32([0.1, 0.15, 0.5])
        if hash2(np.array(1), np.array(2), seed) < 0.6
        else (np.float32([0.6, 0.1, 0.1]))
    )
    out = np.where(strokes[..., None], ink, out)
    out = np.where(_border(lu, lz, w, h, 0.025)[..., None], np.float32(0.6), out)
    tray = lz < 0.04
    return DecalPaint(np.where(tray[..., None], np.float32(0.5), out))


def board(lu, lz, w, h, color, seed) -> DecalPaint:
    cork = _rgb(color, lu.shape) * (0.85 + 0.3 * value_noise(lu, lz, 0.01, seed))[..., None]
    cells = cell_random(lu, lz, 0.2, 0.26, seed + 1)
    local_u, local_z = np.mod(lu, 0.2), np.mod(lz, 0.26)
    sheet = (
        (cells > 0.35) & (local_u > 0.02) & (local_u < 0.18) & (local_z > 0.02) & (local_z < 0.24)
    )
    tint = np.where(cells[..., None] > 0.8, np.float32([0.95, 0.9, 0.5]), np.float32(0.92))
    out = np.where(sheet[..., None], tint, cork)
    return DecalPaint(np.where(_border(lu, lz, w, h, 0.03)[..., None], np.float32(0.45), out))


def tiles(lu, lz, w, h, color, seed) -> DecalPaint:
    tone = cell_random(lu, lz, 0.15, 0.15, seed)
    pu, pz = np.mod(lu, 0.15), np.mod(lz, 0.15)
    grout = (pu < 0.005) | (pu > 0.145) | (pz < 0.005) | (pz > 0.145)
    out = _rgb(color, lu.shape) * (0.94 + 0.08 * tone)[..., None]
    return DecalPaint(np.where(grout[..., None], np.float32(0.55), out))


def mirror(lu, lz, w, h, color, seed) -> DecalPaint:
    grad = 0.75 + 0.35 * (lz / h) + 0.1 * value_noise(lu, lz, 0.3, seed)
    out = _rgb(color, lu.shape) * grad[..., None]
    return DecalPaint(np.where(_border(lu, lz, w, h, 0.02)[..., None], np.float32(0.6), out))


def sign(lu, lz, w, h, color, seed) -> DecalPaint:
    out = _rgb(color, lu.shape)
    text = (
        (np.abs(lz - h / 2) < h * 0.2)
        & (cell_random(lu, lz, 0.025, 1.0, seed) > 0.35)
        & (lu > 0.03)
        & (lu < w - 0.03)
    )
    ink = np.float32(0.95) if np.mean(color) < 0.5 else np.float32(0.1)
    return DecalPaint(np.where(text[..., None], ink, out))


def extinguisher(lu, lz, w, h, color, seed) -> DecalPaint:
    body = np.abs(lu - w / 2) < w * 0.35
    out = np.where((lz > h - 0.1)[..., None], np.float32(0.1), _rgb(color, lu.shape))
    return DecalPaint(out, alpha=body.astype(np.float32))


def clock(lu, lz, w, h, color, seed) -> DecalPaint:
    r = np.hypot(lu - w / 2, lz - h / 2)
    rad = min(w, h) / 2
    out = np.where((r > rad * 0.85)[..., None], np.float32(0.15), _rgb(color, lu.shape))
    hands = (np.abs(lu - w / 2) < 0.006) & (lz > h / 2) & (lz < h / 2 + rad * 0.7)
    hands |= (np.abs(lz - h / 2) < 0.006) & (lu > w / 2) & (lu < w / 2 + rad * 0.5)
    out = np.where(hands[..., None], np.float32(0.05), out)
    return DecalPaint(out, alpha=(r < rad).astype(np.float32))


def pigeonholes(lu, lz, w, h, color, seed) -> DecalPaint:
    cu, cz = np.mod(lu, 0.2), np.mod(lz, 0.15)
    wall = (cu < 0.015) | (cz < 0.015)
    full = cell_random(lu, lz, 0.2, 0.15, seed) > 0.4
    inner = np.where((full & (cz < 0.07))[..., None], np.float32(0.85), np.float32(0.12))
    return DecalPaint(np.where(wall[..., None], _rgb(color, lu.shape), inner))


def screen(lu, lz, w, h, color, seed) -> DecalPaint:
    out = np.where(_border(lu, lz, w, h, 0.03)[..., None], np.float32(0.1), np.float32(0.03))
    glow = (
        np.float32([0.25, 0.3, 0.45])
        * (~_border(lu, lz, w, h, 0.03))[..., None]
        * (0.6 + 0.4 * value_noise(lu, lz, 0.3, seed))[..., None]
    )
    return DecalPaint(out.astype(np.float32), screen=glow.astype(np.float32))


def dispenser(lu, lz, w, h, color, seed) -> DecalPaint:
    slot = (np.abs(lz - 0.06) < 0.015) & (np.abs(lu - w / 2) < w * 0.3)
    return DecalPaint(np.where(slot[..., None], np.float32(0.1), _rgb(color, lu.shape)))


def baseboard(lu, lz, w, h, color, seed) -> DecalPaint:
    return DecalPaint(_rgb(color, lu.shape))


DECALS: dict[str, DecalFn] = {
    "window": window,
    "glassdoor": glassdoor,
    "radiator": radiator,
    "frame": frame,
    "door": door,
    "poster": poster,
    "whiteboard": whiteboard,
    "board": board,
    "tiles": tiles,
    "mirror": mirror,
    "sign": sign,
    "extinguisher": extinguisher,
    "clock": clock,
    "pigeonholes": pigeonholes,
    "screen": screen,
    "dispenser": dispenser,
    "baseboard": baseboard,
    "feature": baseboard,
}
