"""``exposure``: a camera exposure change of ``level`` stops, in linear light.

``y = 255 * clip((x / 255) ** 2.2 * 2 ** ev, 0, 1) ** (1 / 2.2)``, rounded: the image is
taken to (approximately) linear radiance with the sRGB-like gamma 2.2, scaled by 2^ev and
re-encoded, so highlights clip as a sensor's do (unlike an additive brightness shift).
Level 0 is the identity; negative stops darken (a robot's auto-exposure lagging at night).
"""

from __future__ import annotations

import numpy as np

from vprbench.perturb.base import PERTURBATIONS, Perturbation, as_number

GAMMA = 2.2


@PERTURBATIONS.register("exposure")
class Exposure(Perturbation):
    """Exposure change of ``level`` stops (EV) in linear light, gamma 2.2."""

    name = "exposure"

    def __init__(self, level: float) -> None:
        super().__init__(as_number(level, "exposure stops"))

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # one lookup table of the 256 input values, computed in float64
        x = np.arange(256, dtype=np.float64) / 255
        lut = 255 * np.clip(x**GAMMA * 2.0**self.level, 0, 1) ** (1 / GAMMA)
        return np.rint(lut).astype(np.uint8)[image]
