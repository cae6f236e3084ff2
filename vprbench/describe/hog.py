"""Global HOG: one histogram-of-oriented-gradients vector for the whole image."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vprbench.describe.base import Describer
from vprbench.describe.raw import resize_area, to_gray


def hog(gray: np.ndarray, cell: int, bins: int, clip: float = 0.2) -> np.ndarray:
    """HOG of float32 ``(B, H, W)`` images with H, W multiples of ``cell`` -> ``(B, D)``.

    Unsigned orientations in [0, 180) are soft-binned into ``bins`` bins weighted by the
    gradient magnitude, per ``cell x cell`` cell; blocks of 2x2 cells (stride one cell)
    are L2-Hys normalised (L2, clip at ``clip``, L2 again).
    D = (H / cell - 1) * (W / cell - 1) * 4 * bins.
    Reference: Dalal & Triggs, "Histograms of Oriented Gradients for Human Detection",
    CVPR 2005.
    """
    b, h, w = gray.shape
    ny, nx = h // cell, w // cell
    # Central differences; edge padding gives one-sided differences at the border.
    p = np.pad(gray, ((0, 0), (1, 1), (1, 1)), mode="edge")
    gx = p[:, 1:-1, 2:] - p[:, 1:-1, :-2]
    gy = p[:, 2:, 1:-1] - p[:, :-2, 1:-1]
    mag = np.hypot(gx, gy)
    # Bin centres at (i + 0.5) * 180 / bins; each pixel votes into its two nearest bins.
    pos = (np.arctan2(gy, gx) % np.pi) * (bins / np.pi) - 0.5
    lo = np.floor(pos)
    w_hi = (pos - lo) * mag
    w_lo = mag - w_hi
    lo = lo.astype(np.int64) % bins
    hi = (lo + 1) % bins

    hist = np.zeros((b, ny, nx, bins), np.float32)
    for k in range(bins):
        votes = np.where(lo == k, w_lo, 0.0) + np.where(hi == k, w_hi, 0.0)  # (B, H, W)
        hist[..., k] = votes.reshape(b, ny, cell, nx, cell).sum(axis=(2, 4))

    blocks = np.concatenate(
        [hist[:, :-1, :-1], hist[:, :-1, 1:], hist[:, 1:, :-1], hist[:, 1:, 1:]], axis=-1
    )  # (B, ny - 1, nx - 1, 4 * bins)
    eps = 1e-3 * cell * cell  # keeps flat (gradient-free) blocks at ~0 instead of noise
    blocks = blocks / np.sqrt((blocks**2).sum(-1, keepdims=True) + eps**2)
    blocks = np.minimum(blocks, clip)
    blocks = blocks / np.sqrt((blocks**2).sum(-1, keepdims=True) + 1e-12)
    return blocks.reshape(b, -1)


class HOG(Describer):
    """Global HOG descriptor of the grayscale image resized to ``size``.

    d = HOG(area-resize(gray(I), size)) / ||.||; see :func:`hog` for the formula.
    Coarse cells (16 px at 64x256) make it tolerant to small viewpoint changes.
    A constant image has no gradients and gives the zero vector.

        >>> HOG().describe(np.zeros((2, 64, 256, 3), np.uint8)).shape
        (2, 1620)
    """

    name = "hog"
    default_conf: ClassVar[dict[str, Any]] = {"size": (64, 256), "cell": 16, "bins": 9}

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        self.size = self._size("size")
        self.cell = self._int("cell")
        self.bins = self._int("bins", minimum=2)
        h, w = self.size
        if h % self.cell or w % self.cell or min(h, w) < 2 * self.cell:
            raise self._conf_error(
                "size", f"must be multiples of cell={self.cell}, at least 2 cells each"
            )

    @property
    def dim(self) -> int:
        h, w = self.size
        return (h // self.cell - 1) * (w // self.cell - 1) * 4 * self.bins

    def _describe(self, images: np.ndarray) -> np.ndarray:
        return hog(resize_area(to_gray(images), self.size), self.cell, self.bins)
