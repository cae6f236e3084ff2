"""Camera response: lens glare, partial auto-exposure, exposure jitter and read noise."""

from __future__ import annotations

import cv2
import numpy as np

from vprbench.world.conditions import Condition


def bloom(img: np.ndarray, strength: float, veil: float = 0.0) -> np.ndarray:
    """Glare: blown-out regions bleed light into their surroundings (computed at 1/4 size).

    ``veil`` adds veiling glare, light scattered in the lens over a wide angle, which
    washes out the contrast of everything around a sunlit window. The panorama wraps
    around horizontally, so the blur does too.
    """
    h, w = img.shape[:2]
    small = cv2.resize(img, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
    hot = np.maximum(small - np.float32(220), 0) * np.float32(strength * 255 / 35)
    glow = _wrapped_blur(hot, max(1.0, w / 170))
    if veil > 0:
        glow += _wrapped_blur(hot, max(1.0, w / 40)) * np.float32(veil)
    return cv2.resize(glow, (w, h), interpolation=cv2.INTER_LINEAR)


def _wrapped_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur that wraps around the panorama's seam (columns)."""
    pad = min(int(3 * sigma) + 1, img.shape[1])
    wrapped = np.concatenate([img[:, -pad:], img, img[:, :pad]], axis=1)
    glow = cv2.GaussianBlur(wrapped, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
    return glow[:, pad:-pad]


class Sensor:
    """Turns a clean rendering into a camera image, deterministically per image seed.

    Read noise is a window of a fixed bank of normal deviates at a seeded random offset:
    as white as fresh draws at a fraction of their cost (drawing 200k normals per image
    would take as long as rendering it).
    """

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._bank: np.ndarray | None = None

    def __call__(
        self, clean: np.ndarray, cond: Condition, noise_scale: float, seed: int
    ) -> np.ndarray:
        """``clean`` (H, W, 3) uint8 -> noisy (H, W, 3) uint8."""
        rng = np.random.default_rng(seed)
        if self._bank is None or len(self._bank) < 2 * clean.size:
            bank_rng = np.random.default_rng(self.seed)
            self._bank = bank_rng.standard_normal(3 * clean.size + 4096, np.float32)
        if cond.bloom > 0:
            img = clean.astype(np.float32)
            img += bloom(img, cond.bloom, cond.veil)
            mean = float(img[::4, ::4].mean()) / 255
        else:
            img = None
            mean = float(clean[::4, ::4].mean()) / 255
        # auto-exposure compensates part of the brightness difference, plus jitter; a
        # glaring view (bloom counted in the mean) makes the whole frame darker
        ae = cond.auto_exposure
        lo, hi = 0.85 ** (ae / 0.25), 1.25 ** (ae / 0.25)
        gain = float(np.clip((0.42 / max(mean, 1e-3)) ** ae, lo, hi))
        gain *= float(1.0 + cond.exposure_jitter * rng.standard_normal())
        start = int(rng.integers(len(self._bank) - clean.size))
        noise = self._bank[start : start + clean.size].reshape(clean.shape)
        sigma = np.float32(cond.noise * noise_scale * 255)
        out = np.multiply(noise, sigma)
        out += clean if img is None else img
        out *= np.float32(gain)
        out += np.float32(0.5)
        np.clip(out, 0, 255, out=out)
        return out.astype(np.uint8)
