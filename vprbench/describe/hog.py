"""Global HOG: one histogram-of-oriented-gradients vector for the whole image.

Two cell layouts. ``bands`` (the default for panoramas): each cell is a horizontal band
spanning the full 360 degrees, with horizontal gradients taken circularly across the
seam, so the descriptor is exactly invariant to the robot's heading (a circular column
shift), as in the global-appearance descriptors of Paya et al. for omnidirectional
images. ``grid``: Dalal-Triggs square cells in 2x2 blocks, which keeps where in the
panorama each gradient lies and therefore depends on the heading.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vprbench.describe.base import Describer
from vprbench.describe.raw import resize_area, to_gray


def _orientation_votes(
    gx: np.ndarray, gy: np.ndarray, bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Soft-bin unsigned orientations in [0, 180): (low bin, high bin, their weights)."""
    mag = np.hypot(gx, gy)
    # Bin centres at (i + 0.5) * 180 / bins; each pixel votes into its two nearest bins.
    pos = (np.arctan2(gy, gx) % np.pi) * (bins / np.pi) - 0.5
    lo = np.floor(pos)
    w_hi = (pos - lo) * mag
    w_lo = mag - w_hi
    lo = lo.astype(np.int64) % bins
    return lo, (lo + 1) % bins, w_lo, w_hi


def _l2_hys(x: np.ndarray, eps: float, clip: float) -> np.ndarray:
    """L2 normalise the last axis, clip at ``clip``, normalise again (Lowe's L2-Hys)."""
    x = x / np.sqrt((x**2).sum(-1, keepdims=True) + eps**2)
    x = np.minimum(x, clip)
    return x / np.sqrt((x**2).sum(-1, keepdims=True) + 1e-12)


def hog_bands(gray: np.ndarray, band: int, bins: int, clip: float = 0.2) -> np.ndarray:
    """Heading-invariant HOG of panoramas ``(B, H, W)``, H a multiple of ``band`` -> ``(B, D)``.

    One orientation histogram per horizontal band of ``band`` rows over the whole width,
    L2-Hys normalised per band; gx wraps around the seam, so a circular shift of the
    columns leaves the descriptor unchanged. D = (H / band) * bins.
    """
    b, h, w = gray.shape
    gx = np.roll(gray, -1, axis=2) - np.roll(gray, 1, axis=2)  # circular: no seam edge
    p = np.pad(gray, ((0, 0), (1, 1), (0, 0)), mode="edge")
    gy = p[:, 2:] - p[:, :-2]
    lo, hi, w_lo, w_hi = _orientation_votes(gx, gy, bins)
    hist = np.zeros((b, h // band, bins), np.float32)
    for k in range(bins):
        votes = np.where(lo == k, w_lo, 0.0) + np.where(hi == k, w_hi, 0.0)  # (B, H, W)
        hist[..., k] = votes.reshape(b, h // band, band * w).sum(axis=2)
    return _l2_hys(hist, 1e-3 * band * w, clip).reshape(b, -1)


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
    lo, hi, w_lo, w_hi = _orientation_votes(gx, gy, bins)
    hist = np.zeros((b, ny, nx, bins), np.float32)
    for k in range(bins):
        votes = np.where(lo == k, w_lo, 0.0) + np.where(hi == k, w_hi, 0.0)  # (B, H, W)
        hist[..., k] = votes.reshape(b, ny, cell, nx, cell).sum(axis=(2, 4))

    blocks = np.concatenate(
        [hist[:, :-1, :-1], hist[:, :-1, 1:], hist[:, 1:, :-1], hist[:, 1:, 1:]], axis=-1
    )  # (B, ny - 1, nx - 1, 4 * bins)
    # eps keeps flat (gradient-free) blocks at ~0 instead of amplified noise
    return _l2_hys(blocks, 1e-3 * cell * cell, clip).reshape(b, -1)


class HOG(Describer):
    """Global HOG descriptor of the grayscale image resized to ``size``.

    d = HOG(area-resize(gray(I), size)) / ||.||; see :func:`hog_bands` (``layout:
    bands``, ``cell`` = band height, the default: invariant to the heading) and
    :func:`hog` (``layout: grid``, e.g. ``cell: 16``) for the formulas.
    A constant image has no gradients and gives the zero vector.

        >>> HOG().describe(np.zeros((2, 64, 256, 3), np.uint8)).shape
        (2, 144)
    """

    name = "hog"
    default_conf: ClassVar[dict[str, Any]] = {
        "size": (64, 256),
        "layout": "bands",
        "cell": 4,
        "bins": 9,
    }

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        self.size = self._size("size")
        self.cell = self._int("cell")
        self.bins = self._int("bins", minimum=2)
        self.layout = self.conf["layout"]
        if self.layout not in ("bands", "grid"):
            raise self._conf_error("layout", "must be 'bands' or 'grid'")
        h, w = self.size
        if self.layout == "bands" and h % self.cell:
            raise self._conf_error("size", f"height must be a multiple of cell={self.cell}")
        if self.layout == "grid" and (h % self.cell or w % self.cell or min(h, w) < 2 * self.cell):
            raise self._conf_error(
                "size", f"must be multiples of cell={self.cell}, at least 2 cells each"
            )

    @property
    def dim(self) -> int:
        h, w = self.size
        if self.layout == "bands":
            return h // self.cell * self.bins
        return (h // self.cell - 1) * (w // self.cell - 1) * 4 * self.bins

    def _describe(self, images: np.ndarray) -> np.ndarray:
        gray = resize_area(to_gray(images), self.size)
        if self.layout == "bands":
            return hog_bands(gray, self.cell, self.bins)
        return hog(gray, self.cell, self.bins)
