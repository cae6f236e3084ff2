"""Procedural surface materials: albedo as a function of metric surface coordinates.

Wall and furniture materials take (u along the segment, z height); floor and ceiling
materials take world (x, y). All return float32 linear RGB albedo of shape (..., 3).
Emissive materials (monitors, vending machines) also return an emission layer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vprbench.world.noise import cell_random, fbm, hash2, value_noise
from vprbench.world.plan import RGB

Material = Callable[[np.ndarray, np.ndarray, RGB, int], np.ndarray]


def _tint(color: RGB, shade: np.ndarray) -> np.ndarray:
    return np.clip(shade[..., None] * np.asarray(color, dtype=np.float32), 0.0, 1.0)


def _lines(coord: np.ndarray, period: float, width: float) -> np.ndarray:
    """1 on thin lines every ``period`` (grout, seams), 0 elsewhere."""
    phase = np.mod(coord, period)
    return ((phase < width) | (phase > period - width)).astype(np.float32)


def paint(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    shade = 1.0 + 0.07 * fbm(u, z, 0.9, seed) + 0.03 * fbm(u, z, 0.08, seed + 1, 2)
    return _tint(color, shade)


def plaster(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.05 * fbm(u, z, 0.5, seed) + 0.03 * fbm(u, z, 0.05, seed + 3, 2))


def wood(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    plank = cell_random(u, z, 10.0, 0.16, seed)
    grain = fbm(u * 0.08, z * 2.5, 0.02, seed + 5, 2)
    shade = 0.85 + 0.25 * plank + 0.35 * grain - 0.25 * _lines(z, 0.16, 0.004)
    return _tint(color, shade)


def laminate(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.04 * fbm(u, z, 0.3, seed))


def desk(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    # the front edge of the top catches light; the modesty panel below sits in shadow
    shade = np.where(z > 0.69, 1.15, np.where(z > 0.25, 0.72, 0.45))
    return _tint(color, shade * (1.0 + 0.04 * fbm(u, z, 0.3, seed)))


def books(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    board = _lines(z, 0.38, 0.012) + (z < 0.08) + (z > z.max() - 0.03)
    spine_w = 0.035 + 0.02 * hash2(np.floor(z / 0.38), np.zeros_like(z), seed)
    spine = hash2(np.floor(u / spine_w), np.floor(z / 0.38), seed + 1)
    top = 0.2 + 0.14 * hash2(np.floor(u / spine_w), np.floor(z / 0.38), seed + 2)
    above = np.mod(z, 0.38) > top
    pal = np.array(
        [
            (0.55, 0.1, 0.08),
            (0.1, 0.2, 0.45),
            (0.75, 0.7, 0.55),
            (0.15, 0.35, 0.2),
            (0.8, 0.5, 0.1),
            (0.2, 0.2, 0.22),
            (0.85, 0.85, 0.8),
            (0.45, 0.2, 0.45),
        ],
        dtype=np.float32,
    )
    rgb = pal[np.minimum((spine * len(pal)).astype(int), len(pal) - 1)]
    rgb = np.where(above[..., None], np.float32(0.06), rgb)
    return np.where((board > 0)[..., None], np.asarray(color, np.float32), rgb)


def paper(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    board = _lines(z, 0.3, 0.012) + (z < 0.08)
    stack = 0.12 + 0.12 * cell_random(u, z, 0.3, 0.3, seed)
    filled = np.mod(z, 0.3) < stack
    sheet = 0.8 + 0.15 * cell_random(u, z, 0.3, 0.008, seed + 1)
    rgb = np.where(filled[..., None], sheet[..., None] * np.float32([1.0, 0.98, 0.92]), 0.07)
    return np.where((board > 0)[..., None], np.asarray(color, np.float32), rgb).astype(np.float32)


def cabinet(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    seams = np.maximum(_lines(u, 0.4, 0.006), _lines(z, 0.36, 0.006))
    handle = (np.abs(np.mod(z, 0.36) - 0.3) < 0.012) & (np.abs(np.mod(u, 0.4) - 0.2) < 0.06)
    shade = 1.0 - 0.35 * seams - 0.55 * handle + 0.03 * fbm(u, z, 0.2, seed)
    return _tint(color, shade)


def cupboard(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    seams = _lines(u, 0.6, 0.006)
    handle = (np.abs(np.mod(u, 0.6) - 0.52) < 0.01) & (np.abs(np.mod(z, 0.9) - 0.72) < 0.08)
    shade = 1.0 - 0.35 * seams - 0.6 * handle + 0.03 * fbm(u, z, 0.3, seed)
    return _tint(color, shade)


def appliance(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    handle = (np.abs(np.mod(u, 0.62) - 0.08) < 0.015) & (z > 0.9) & (z < 1.6)
    shade = 1.0 + 0.03 * fbm(u * 4, z * 0.3, 0.1, seed) - 0.5 * handle - 0.3 * _lines(z, 1.2, 0.005)
    return _tint(color, shade)


def printer(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    trays = _lines(z, 0.14, 0.01) * (z < 0.6)
    panel = (z > 0.95) & (np.mod(u, 0.95) > 0.55) & (np.mod(u, 0.95) < 0.85)
    shade = 1.0 - 0.4 * trays - 0.6 * panel + 0.03 * fbm(u, z, 0.2, seed)
    return _tint(color, shade)


def plastic(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.03 * fbm(u, z, 0.15, seed))


def metal(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.06 * fbm(u * 0.2, z * 3, 0.05, seed, 2))


def fabric(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.12 * fbm(u, z, 0.05, seed, 2) + 0.06 * fbm(u, z, 0.4, seed + 9))


def foliage(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    leaves = value_noise(u, z, 0.06, seed) * 0.7 + value_noise(u, z, 0.02, seed + 1) * 0.6
    return _tint(color, 0.3 + leaves)


def stone(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    speck = (value_noise(u, z, 0.01, seed) > 0.8).astype(np.float32)
    return _tint(color, 1.0 + 0.1 * fbm(u, z, 0.3, seed + 1) - 0.15 * speck)


def lockers(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    seams = np.maximum(_lines(u, 0.3, 0.006), _lines(z, 0.9, 0.006))
    vents = (
        (np.mod(z, 0.9) > 0.7) & (np.mod(z, 0.03) < 0.012) & (np.abs(np.mod(u, 0.3) - 0.15) < 0.08)
    )
    lock = (np.abs(np.mod(u, 0.3) - 0.25) < 0.015) & (np.abs(np.mod(z, 0.9) - 0.45) < 0.03)
    return _tint(color, 1.0 - 0.35 * seams - 0.3 * vents - 0.6 * lock)


def screen(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, np.ones_like(u, dtype=np.float32))


def vending(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    window = (z > 0.75) & (z < 1.75) & (np.mod(u, 0.9) > 0.08) & (np.mod(u, 0.9) < 0.65)
    base = _tint(color, 1.0 + 0.05 * fbm(u, z, 0.2, seed))
    return np.where(window[..., None], np.float32(0.05), base)


def vending_emission(u: np.ndarray, z: np.ndarray, seed: int) -> np.ndarray:
    window = (z > 0.75) & (z < 1.75) & (np.mod(u, 0.9) > 0.08) & (np.mod(u, 0.9) < 0.65)
    items = cell_random(u, z, 0.09, 0.2, seed)
    pal = np.array([(1.0, 0.2, 0.1), (0.1, 0.5, 1.0), (1.0, 0.9, 0.2), (0.2, 0.9, 0.3)], np.float32)
    rgb = pal[np.minimum((items * 4).astype(int), 3)] * 0.8 + 0.2
    return rgb * window[..., None]


def screen_emission(u: np.ndarray, z: np.ndarray, seed: int) -> np.ndarray:
    bezel = 0.02
    zz = z - z.min()
    inside = (u > bezel) & (u < u.max() - bezel) & (zz > bezel) & (zz < zz.max() - bezel)
    content = 0.5 + 0.5 * cell_random(u, z, 0.12, 0.02, seed)
    rgb = content[..., None] * np.float32([0.55, 0.65, 0.85])
    return rgb * inside[..., None]


def pot(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 1.0 + 0.05 * fbm(u, z, 0.1, seed))


def cap(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, np.ones(np.broadcast(u, z).shape, np.float32))


def bark(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 0.7 + 0.6 * value_noise(u * 6, z * 0.6, 0.2, seed))


def hedge(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _tint(color, 0.45 + 0.7 * value_noise(u, z, 0.05, seed) * value_noise(u, z, 0.2, seed))


def facade(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    """Building front: plaster with a grid of windows (storeys of 3.2 m, bays of 2.4 m)."""
    base = _tint(color, 1.0 + 0.06 * fbm(u, z, 1.5, seed) + 0.03 * fbm(u, z, 0.1, seed + 1))
    win = facade_windows(u, z)
    sill = (np.mod(z, 3.2) > 0.78) & (np.mod(z, 3.2) < 0.9) & (np.abs(np.mod(u, 2.4) - 1.2) < 0.7)
    band = (np.mod(z, 3.2) < 0.12) & (z > 1.0)
    glass = (
        np.float32([0.12, 0.14, 0.16]) * (0.8 + 0.4 * cell_random(u, z, 2.4, 3.2, seed))[..., None]
    )
    out = np.where(win[..., None], glass, base)
    out = np.where((sill | band)[..., None], out * 0.75 + 0.2, out)
    plinth = z < 0.6
    return np.where(plinth[..., None], out * 0.55, out).astype(np.float32)


def facade_windows(u: np.ndarray, z: np.ndarray) -> np.ndarray:
    return (
        (np.mod(z, 3.2) > 0.9)
        & (np.mod(z, 3.2) < 2.5)
        & (np.abs(np.mod(u, 2.4) - 1.2) < 0.6)
        & (z > 2.0)
    )


# --- wall coverings: a room's own colour in its own pattern (renderer 4, issue 24) -------


def _light(color: RGB) -> np.ndarray:
    """The pale tint of a covering's colour: its second tone, mortar, upper storeys."""
    return np.clip(np.asarray(color, np.float32) * 0.45 + 0.5, 0.0, 1.0)


def _covering(u: np.ndarray, z: np.ndarray, color: RGB, seed: int, mask: np.ndarray) -> np.ndarray:
    """``color`` where ``mask``, its light tint elsewhere, over paint's roller noise."""
    base = np.where(mask[..., None], np.asarray(color, np.float32), _light(color))
    return np.clip(base * paint(u, z, (1.0, 1.0, 1.0), seed), 0.0, 1.0).astype(np.float32)


def _every(coord: np.ndarray, period: float, duty: float) -> np.ndarray:
    return np.mod(coord, period) < duty * period


def stripes(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, _every(u, 0.36, 0.5))


def wainscot(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, (z > 1.05) | (np.abs(z - 1.0) < 0.03))


def checks(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, (np.floor(u / 0.5) + np.floor(z / 0.5)) % 2 == 0)


def bands(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, _every(z, 0.5, 0.5))


def diagonal(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, _every(u + z, 0.5, 0.5))


def grid(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    return _covering(u, z, color, seed, ~(_every(u, 0.3, 0.12) | _every(z, 0.3, 0.12)))


def brick(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    row = np.floor(z / 0.09)
    off = np.mod(row, 2) * 0.12
    mortar = (np.mod(z, 0.09) < 0.012) | (np.mod(u + off, 0.24) < 0.012)
    tone = 0.8 + 0.35 * hash2(np.floor((u + off) / 0.24), row, seed)
    c = np.asarray(color, np.float32)
    return np.where(mortar[..., None], _light(color), c * tone[..., None]).astype(np.float32)


def panels(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    seam = np.mod(u, 0.15) < 0.012
    grain = 0.85 + 0.3 * fbm(u * 4.0, z * 0.3, 0.05, seed, 2)
    c = np.asarray(color, np.float32)
    return np.where(seam[..., None], c * 0.5, c * grain[..., None]).astype(np.float32)


#: the coverings rooms draw their walls from, one per room of a building in turn
WALL_COVERINGS: dict[str, Material] = {
    "stripes": stripes,
    "wainscot": wainscot,
    "brick": brick,
    "panels": panels,
    "checks": checks,
    "bands": bands,
    "diagonal": diagonal,
    "grid": grid,
}


def _covered_facade(covering: Material) -> Material:
    """A facade whose ground floor is covered (shop fronts, cladding), in the facade's
    colour, below storeys of plaster in a light tint of it."""

    def material(u: np.ndarray, z: np.ndarray, color: RGB, seed: int) -> np.ndarray:
        light = _light(color)
        upper = facade(u, z, (float(light[0]), float(light[1]), float(light[2])), seed)
        ground = (z < 2.9) & ~facade_windows(u, z)
        return np.where(ground[..., None], covering(u, z, color, seed), upper)

    return material


#: facades of the courtyard, one per wall in turn (renderer 4)
FACADES: dict[str, Material] = {
    f"facade-{k}": _covered_facade(m) for k, m in WALL_COVERINGS.items()
}


MATERIALS: dict[str, Material] = {
    "paint": paint,
    "plaster": plaster,
    "wood": wood,
    "laminate": laminate,
    "desk": desk,
    "books": books,
    "paper": paper,
    "cabinet": cabinet,
    "cupboard": cupboard,
    "appliance": appliance,
    "printer": printer,
    "plastic": plastic,
    "metal": metal,
    "fabric": fabric,
    "foliage": foliage,
    "stone": stone,
    "lockers": lockers,
    "screen": screen,
    "vending": vending,
    "pot": pot,
    "cap": cap,
    "bark": bark,
    "hedge": hedge,
    "facade": facade,
    **WALL_COVERINGS,
    **FACADES,
}


# --- floors and ceilings (world x, y) -------------------------------------------------


def floor_material(
    kind: str, x: np.ndarray, y: np.ndarray, color: RGB, accent: RGB, seed: int
) -> np.ndarray:
    c = np.asarray(color, np.float32)
    if kind == "carpet":
        tile = cell_random(x, y, 0.5, 0.5, seed)
        shade = 1.0 + 0.14 * fbm(x, y, 0.03, seed + 1, 2) + 0.06 * (tile - 0.5)
        return _tint(color, shade + 0.05 * fbm(x, y, 1.0, seed + 2))
    if kind == "wood":
        plank_row = np.floor(y / 0.16)
        offset = hash2(plank_row, np.zeros_like(plank_row), seed) * 1.2
        plank = hash2(np.floor((x + offset) / 1.2), plank_row, seed + 1)
        grain = fbm(x * 0.1, y * 3.0, 0.02, seed + 2, 2)
        seam = np.maximum(_lines(y, 0.16, 0.004), _lines(x + offset, 1.2, 0.004))
        return _tint(color, 0.8 + 0.3 * plank + 0.4 * grain - 0.3 * seam)
    if kind in ("tiles", "smalltiles", "stone"):
        size = {"tiles": 0.4, "smalltiles": 0.1, "stone": 0.6}[kind]
        tone = cell_random(x, y, size, size, seed)
        grout = np.maximum(_lines(x, size, 0.005), _lines(y, size, 0.005))
        if kind == "stone":
            speck = (value_noise(x, y, 0.012, seed + 3) > 0.78).astype(np.float32)
            shade = 0.9 + 0.15 * tone + 0.08 * fbm(x, y, 0.2, seed + 4) - 0.12 * speck
        else:
            shade = 0.92 + 0.1 * tone + 0.03 * fbm(x, y, 0.1, seed + 4)
        base = _tint(color, shade)
        if kind == "tiles":  # checkerboard of two tile colours
            check = (np.floor(x / size) + np.floor(y / size)) % 2 == 0
            base = np.where(check[..., None], base, _tint(accent, shade))
        return np.where(grout[..., None], c * 0.6 + 0.15, base).astype(np.float32)
    if kind == "linoleum":
        seam = _lines(x, 2.0, 0.004)
        speck = (value_noise(x, y, 0.015, seed) > 0.75).astype(np.float32)
        shade = 1.0 + 0.1 * fbm(x, y, 0.15, seed + 1) + 0.08 * speck - 0.2 * seam
        return _tint(color, shade + 0.05 * fbm(x, y, 1.5, seed + 2))
    if kind == "grass":
        return _tint(
            color, 0.7 + 0.6 * value_noise(x, y, 0.03, seed) * value_noise(x, y, 0.6, seed)
        )
    if kind == "gravel":
        return _tint(color, 0.75 + 0.5 * value_noise(x, y, 0.015, seed))
    if kind == "paving":
        brick_row = np.floor(y / 0.2)
        offset = (brick_row % 2) * 0.1
        tone = hash2(np.floor((x + offset) / 0.2), brick_row, seed)
        grout = np.maximum(_lines(y, 0.2, 0.006), _lines(x + offset, 0.2, 0.006))
        shade = 0.85 + 0.25 * tone + 0.08 * fbm(x, y, 2.0, seed + 1) - 0.3 * grout
        return _tint(color, shade)
    raise ValueError(f"unknown floor material {kind!r}")


def ceiling_material(kind: str, x: np.ndarray, y: np.ndarray, color: RGB, seed: int) -> np.ndarray:
    if kind == "acoustic":
        grid = np.maximum(_lines(x, 0.6, 0.008), _lines(y, 0.6, 0.008))
        pores = value_noise(x, y, 0.01, seed)
        shade = 0.97 + 0.06 * pores - 0.25 * grid + 0.04 * (cell_random(x, y, 0.6, 0.6, seed) - 0.5)
        return _tint(color, shade)
    return _tint(color, 1.0 + 0.03 * fbm(x, y, 0.6, seed))
