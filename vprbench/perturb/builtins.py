"""Built-in panorama effects of the paper: noise, occlusion, motion blur, yaw rotation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vprbench.errors import VPRBenchError
from vprbench.perturb.base import PERTURBATIONS, Perturbation, as_int_level, as_number


@PERTURBATIONS.register("none")
class Identity(Perturbation):
    """The clean cell: every level is the identity."""

    name = "none"

    def __init__(self, level: Any = 0) -> None:
        super().__init__(level)

    def is_identity(self, width: int | None = None) -> bool:
        return True


@PERTURBATIONS.register("gaussian_noise")
class GaussianNoise(Perturbation):
    """``clip(rint(x + sigma * z), 0, 255)``, z ~ N(0, 1) per pixel and channel (float32)."""

    name = "gaussian_noise"
    parameter, unit = "noise σ", "grey levels, 0-255"

    def __init__(self, level: float) -> None:
        super().__init__(as_number(level, "gaussian_noise sigma", 0))

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(self.level)
        return np.clip(np.rint(image + noise), 0, 255).astype(np.uint8)


@PERTURBATIONS.register("occlusion")
class Occlusion(Perturbation):
    """Black columns ``(start + j) % W`` for ``j < columns``, start uniform in ``[0, W)``."""

    name = "occlusion"
    parameter, unit = "occluded width", "columns"

    def __init__(self, level: int) -> None:
        super().__init__(as_int_level(level, "occlusion columns"))

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        width = image.shape[1]
        out = image.copy()
        if self.level >= width:
            out[:] = 0
            return out
        start = int(rng.integers(0, width))
        out[:, (start + np.arange(self.level)) % width] = 0
        return out


@PERTURBATIONS.register("motion_blur")
class MotionBlur(Perturbation):
    """Horizontal box filter: ``y[:, c] = round(mean(x[:, (c - r .. c + r) % W]))``, r = k // 2.

    Computed exactly in integers (cumulative sums over a circularly padded copy, rounded
    half up), so a horizontally constant image is returned unchanged bit for bit.
    """

    name = "motion_blur"
    parameter, unit = "blur kernel width", "px"

    def __init__(self, level: int) -> None:
        k = as_int_level(level, "motion_blur kernel")
        if k > 1 and k % 2 == 0:
            raise VPRBenchError(f"motion_blur kernel must be odd, got {k}")
        super().__init__(k)

    def is_identity(self, width: int | None = None) -> bool:
        return self.level <= 1

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        k, width = self.level, image.shape[1]
        r = k // 2
        padded = np.take(image, np.arange(-r, width + r) % width, axis=1).astype(np.int32)
        csum = np.zeros((image.shape[0], width + k, 3), np.int32)  # (H, W + k, 3)
        np.cumsum(padded, axis=1, out=csum[:, 1:])
        sums = csum[:, k:] - csum[:, :width]  # (H, W, 3) window sums
        return ((sums + k // 2) // k).astype(np.uint8)


@PERTURBATIONS.register("rotation")
class Rotation(Perturbation):
    """Yaw: ``np.roll(x, floor(degrees / 360 * W + 0.5), axis=1)`` (positive = to the right)."""

    name = "rotation"
    parameter, unit = "yaw", "degrees"
    default_apply_to = "queries"

    def __init__(self, level: float) -> None:
        super().__init__(as_number(level, "rotation degrees"))

    def shift(self, width: int) -> int:
        return math.floor(self.level / 360 * width + 0.5) % width

    def is_identity(self, width: int | None = None) -> bool:
        return self.level % 360 == 0 or (width is not None and self.shift(width) == 0)

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.roll(image, self.shift(image.shape[1]), axis=1)
