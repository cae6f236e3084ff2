"""Raw appearance: the downsampled, mean-centred grayscale image."""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from vprbench.describe.base import Describer

# ITU-R BT.601 luma, the weights cv2.COLOR_RGB2GRAY uses.
LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def to_gray(images: np.ndarray) -> np.ndarray:
    """uint8 RGB ``(B, H, W, 3)`` -> float32 luma ``(B, H, W)``, ``0.299 R + 0.587 G + 0.114 B``."""
    return images.astype(np.float32) @ LUMA


def resize_area(gray: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Area-average resize of ``(B, H, W)`` float32 to ``(B, h, w)`` (exact block means
    when ``H/h`` and ``W/w`` are integers)."""
    h, w = size
    if gray.shape[1:] == (h, w):
        return gray
    return np.stack([cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA) for g in gray])


class Raw(Describer):
    """Downsampled, mean-centred grayscale image, the classic global-appearance baseline.

    d = vec(G - mean(G)) / ||vec(G - mean(G))||, G = area-resize(gray(I), size).
    Mean-centring removes a global brightness offset; the L2 norm removes gain.
    A constant image has no signal and gives the zero vector.
    Reference: Milford & Wyeth, "SeqSLAM", ICRA 2012 (low-resolution image matching).

        >>> Raw().describe(np.zeros((2, 64, 256, 3), np.uint8)).shape
        (2, 1024)
    """

    name = "raw"
    default_conf: ClassVar[dict[str, Any]] = {"size": (16, 64)}

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        self.size = self._size("size")

    @property
    def dim(self) -> int:
        return self.size[0] * self.size[1]

    def _describe(self, images: np.ndarray) -> np.ndarray:
        small = resize_area(to_gray(images), self.size)  # (B, h, w)
        flat = small.reshape(len(small), -1)
        return flat - flat.mean(axis=1, keepdims=True)
