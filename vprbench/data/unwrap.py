"""Unwrap catadioptric (omnidirectional) images into panoramas.

A catadioptric camera looks up (or down) at a curved mirror: the scene all around the
robot appears as a ring between an inner radius r_inner (the mirror's centre, where the
camera sees itself) and an outer radius r_outer around the image point (cx, cy).
Unwrapping maps that ring to a rectangle, column j <-> angle theta_j, row i <-> radius r_i::

    theta_j = start_angle + s * 360 * (j + 0.5) / W         degrees, s = -1 if flip else +1
    r_i     = r_outer - (r_outer - r_inner) * (i + 0.5) / H  (outer_at_top; else reversed)
    u = cx + r_i * cos(theta_j),   v = cy + r_i * sin(theta_j)

Angles are measured in image coordinates (x to the right, y down) from the +x axis, so
increasing theta runs clockwise on screen; ``flip`` makes it counter-clockwise, which is
what a mirror seen from below needs for the panorama not to be mirror-reversed. The ring
is sampled with ``cv2.remap`` (bilinear) at its natural resolution (r_outer - r_inner rows,
2 pi r_outer columns, at least the output size), then reduced to ``out_size`` with
``cv2.INTER_AREA``, so a large omnidirectional image does not alias into a small panorama.

Example: ``unwrap_omni(omni, center=(320, 240), r_inner=40, r_outer=230, out_size=(128, 512))``
returns a (128, 512, 3) panorama of a 640x480 catadioptric image.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache, partial
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from vprbench.errors import VPRBenchError


class UnwrapParams(BaseModel):
    """``dataset.params.unwrap``: where the mirror's ring lies in the omnidirectional image."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    center: tuple[float, float] = Field(description="ring centre (cx, cy) in pixels")
    radii: tuple[float, float] = Field(description="(r_inner, r_outer) in pixels")
    start_angle: float = Field(0.0, description="angle (deg) of the first panorama column")
    outer_at_top: bool = Field(True, description="the outer radius becomes the top row")
    flip: bool = Field(False, description="counter-clockwise instead of clockwise")

    @model_validator(mode="after")
    def _radii_order(self) -> UnwrapParams:
        r_inner, r_outer = self.radii
        if not 0 <= r_inner < r_outer:
            raise ValueError(f"radii must satisfy 0 <= r_inner < r_outer (got {list(self.radii)})")
        return self

    def key(self) -> str:
        """Text that changes whenever the unwrapped pixels would (for cache keys)."""
        return json.dumps({"unwrap": self.model_dump(mode="json")}, sort_keys=True)

    def transform(self, out_size: tuple[int, int]) -> Any:
        """``image -> panorama`` with these parameters and ``out_size`` (H, W)."""
        return partial(
            unwrap_omni,
            center=self.center,
            r_inner=self.radii[0],
            r_outer=self.radii[1],
            out_size=out_size,
            start_angle=self.start_angle,
            outer_at_top=self.outer_at_top,
            flip=self.flip,
        )


@lru_cache(maxsize=8)
def _polar_maps(
    cx: float,
    cy: float,
    r_inner: float,
    r_outer: float,
    h: int,
    w: int,
    start_angle: float,
    outer_at_top: bool,
    flip: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Source coordinates (map_x, map_y), each (h, w) float32, for cv2.remap."""
    sign = -1.0 if flip else 1.0
    theta = np.radians(start_angle + sign * 360.0 * (np.arange(w) + 0.5) / w)  # (w,)
    t = (np.arange(h) + 0.5) / h  # (h,)
    r = r_outer - (r_outer - r_inner) * t if outer_at_top else r_inner + (r_outer - r_inner) * t
    map_x = (cx + r[:, None] * np.cos(theta)[None, :]).astype(np.float32)  # (h, w)
    map_y = (cy + r[:, None] * np.sin(theta)[None, :]).astype(np.float32)  # (h, w)
    map_x.setflags(write=False)
    map_y.setflags(write=False)
    return map_x, map_y


def unwrap_omni(
    image: np.ndarray,
    center: tuple[float, float],
    r_inner: float,
    r_outer: float,
    out_size: tuple[int, int] | None,
    *,
    start_angle: float = 0.0,
    outer_at_top: bool = True,
    flip: bool = False,
) -> np.ndarray:
    """Panorama (H, W[, C]) of the ring ``r_inner..r_outer`` around ``center`` of ``image``.

    ``out_size`` is (H, W); None keeps the natural size (r_outer - r_inner, 2 pi r_outer).
    Pixels of the ring that fall outside the image are black.
    """
    if image.ndim not in (2, 3):
        raise VPRBenchError(f"unwrap: expected an (H, W) or (H, W, C) image, got {image.shape}")
    if not 0 <= r_inner < r_outer:
        raise VPRBenchError(f"unwrap: need 0 <= r_inner < r_outer (got {r_inner}, {r_outer})")
    ih, iw = image.shape[:2]
    cx, cy = float(center[0]), float(center[1])
    if not (0 <= cx < iw and 0 <= cy < ih):
        raise VPRBenchError(
            f"unwrap: centre ({cx:g}, {cy:g}) lies outside the {iw}x{ih} image; "
            "check dataset.params.unwrap.center (x, y in pixels)"
        )
    nat_h = max(1, math.ceil(r_outer - r_inner))
    nat_w = max(8, math.ceil(2 * math.pi * r_outer))
    out_h, out_w = (nat_h, nat_w) if out_size is None else (int(out_size[0]), int(out_size[1]))
    h, w = max(nat_h, out_h), max(nat_w, out_w)
    map_x, map_y = _polar_maps(
        cx, cy, float(r_inner), float(r_outer), h, w, float(start_angle), outer_at_top, flip
    )
    pano = cv2.remap(
        image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )  # (h, w[, C])
    if (h, w) != (out_h, out_w):
        pano = cv2.resize(pano, (out_w, out_h), interpolation=cv2.INTER_AREA)  # (H, W[, C])
    return pano
