"""Describers the tests plug in by "module:attr" reference, as a user would."""

from __future__ import annotations

import os

import numpy as np

from vprbench.describe.raw import Raw


class DegradableRaw(Raw):
    """``raw``, but with strong descriptor noise when VPRBENCH_TEST_DEGRADE is set.

    The protocol stays byte-identical while the "model" gets worse, which is exactly
    the change a regression gate must catch.
    """

    name = "degradable-raw"

    def _describe(self, images: np.ndarray) -> np.ndarray:
        desc = super()._describe(images)
        if os.environ.get("VPRBENCH_TEST_DEGRADE"):
            rng = np.random.default_rng(0)
            scale = np.linalg.norm(desc, axis=1, keepdims=True) / np.sqrt(desc.shape[1])
            desc = desc + rng.normal(0.0, 10.0, desc.shape).astype(np.float32) * scale
        return desc


class NaNRaw(Raw):
    """``raw``, but NaN for every seventh image of a batch: a broken plug-in to refuse."""

    name = "nan-raw"

    def _describe(self, images: np.ndarray) -> np.ndarray:
        desc = np.array(super()._describe(images), dtype=np.float32)
        desc[::7] = np.nan
        return desc
