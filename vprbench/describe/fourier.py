"""Fourier signature: rotation-invariant global descriptor of a panorama."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vprbench.describe.base import Describer
from vprbench.describe.raw import resize_area, to_gray


class Fourier(Describer):
    """Magnitudes of the first ``k`` row-wise DFT coefficients of a panorama.

    G = area-resize of gray(I) to ``rows`` rows (width kept),
    F[r, j] = |sum_x G[r, x] exp(-2 pi i j x / W)|, j = 0..k-1, d = vec(F) / ||vec(F)||.
    A change of heading circularly shifts the columns, which only changes the phase of
    each coefficient, so d is invariant to it. The DFT is taken at full width (only rows
    are resized): a horizontal resize commutes only with shifts by multiples of the
    resize factor, which would make the invariance approximate. Coefficient j means j
    cycles per 360 degrees at any width, so widths need not match.
    Reference: Menegatti, Maeda & Ishiguro, "Image-based memory for robot navigation
    using properties of omnidirectional images", Robotics and Autonomous Systems 2004.

        >>> Fourier().describe(np.zeros((2, 64, 256, 3), np.uint8)).shape
        (2, 512)
    """

    name = "fourier"
    default_conf: ClassVar[dict[str, Any]] = {"rows": 32, "k": 16}

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        self.rows = self._int("rows")
        self.k = self._int("k")

    @property
    def dim(self) -> int:
        return self.rows * self.k

    def _describe(self, images: np.ndarray) -> np.ndarray:
        width = images.shape[2]
        if self.k > width // 2 + 1:
            raise self._conf_error("k", f"must be <= width // 2 + 1 = {width // 2 + 1}")
        gray = resize_area(to_gray(images), (self.rows, width))  # (B, rows, W)
        spectrum = np.fft.rfft(gray, axis=2)[:, :, : self.k]  # (B, rows, k)
        return np.abs(spectrum).reshape(len(images), -1)
