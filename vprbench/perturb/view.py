"""``view``: a pinhole, fisheye or partial-FOV camera image rendered from a panorama.

The level is the view's horizontal field of view in degrees. The panorama's projection is
the environment's camera model (``PlaceSet.meta["camera"]``, bound by the harness with
:meth:`View.bind`) unless the params name it:

- ``cylindrical`` (COLD, the synthetic world): column ``c`` looks ``360 c / W`` degrees
  to the right of the forward column, row ``r`` at elevation ``e`` with ``tan e =
  tan(vfov / 2) (1 - 2 (r + 0.5) / H)`` (rows linear in the tangent; ``vfov`` from the
  camera model);
- ``equirectangular`` (360Loc): rows linear in elevation from +90 (top) to -90 degrees.

``forward`` says which panorama column looks along the camera's heading: ``column0``
(the synthetic world and COLD: column 0, ``vprbench/world/render.py``) or ``centre``
(360Loc: the centre column, continuous coordinate W / 2, i.e. index ``W / 2 - 0.5``).

Output models (square pixels, principal point at the image centre ``((W-1)/2, (H-1)/2)``,
camera x right, y down, z forward):

- ``pinhole``: ``f = (W / 2) / tan(fov / 2)``, ray ``((u - cx) / f, (v - cy) / f, 1)``;
  fov < 180.
- ``fisheye`` (equidistant): ``theta = r / f`` with ``f = (W / 2) / (fov / 2)``, so the
  horizontal edge of the image is at ``fov / 2`` from the axis; pixels beyond fov / 2 are
  black; fov <= 360.
- ``cylindrical``: a strip of the panorama ``fov`` degrees wide centred on the view
  direction, rows as in the source (pitch must be 0). At fov 360 there is no centre: the
  strip keeps the panorama's own layout, so fov 360 at the input size is the identity.

``pitch`` (degrees, positive up) rotates the ray about the camera x axis, then ``yaw``
(degrees, positive right) about the vertical; yaw is therefore an exact rotation of the
view. Rays that leave the panorama's vertical field are black. Sampling is bilinear with
``cv2.remap``; the panorama is padded with one wrapped column so the seam interpolates.

Checks. The parameters (model, FOV range, yaw in [-360, 360], pitch in [-90, 90], size)
are checked when the view is built; the camera model it needs from the environment
(``EnvironmentInfo.camera``, vprbench/data/camera.py) when the protocol is validated
(:func:`vprbench.validate.plugins.check_perturbations`, the path ``validate``, ``plan`` and ``run``
share): an unknown projection, or the unknown vertical FOV of a cylindrical panorama
under a pinhole or fisheye view, is an error naming the field to set; so are a ``size``
below a describer's ``min_size`` and queries that are not panoramas (360Loc's crops).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from vprbench.errors import VPRBenchError
from vprbench.perturb.base import PERTURBATIONS, Perturbation, as_number

MODELS = ("pinhole", "fisheye", "cylindrical")
PROJECTIONS = ("cylindrical", "equirectangular")
FORWARD = ("column0", "centre")
#: what a view takes from the environment's camera model (vprbench/data/camera.py)
CAMERA_KEYS = ("projection", "vfov", "forward")
MAX_SIZE = (8192, 16384)  # the largest image an adapter accepts (data/images.py)


def _good_size(size: Any) -> bool:
    return (
        isinstance(size, list | tuple)
        and len(size) == 2
        and all(isinstance(s, int) and not isinstance(s, bool) for s in size)
        and all(1 <= s <= m for s, m in zip(size, MAX_SIZE, strict=True))
    )


def _source_coords(
    az: np.ndarray, elev: np.ndarray, shape: tuple[int, int], camera: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray]:
    """Panorama (column, row) index coordinates of rays at azimuth / elevation (radians)."""
    height, width = shape
    u0 = 0.0 if camera["forward"] == "column0" else width / 2 - 0.5
    col = np.mod(u0 + az * width / (2 * math.pi), width)
    if camera["projection"] == "cylindrical":
        tmax = math.tan(math.radians(camera["vfov"]) / 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.tan(elev)
        row = (1 - t / tmax) * height / 2 - 0.5
        row = np.where(np.abs(elev) < math.pi / 2, row, -10.0)  # behind the poles: outside
    else:
        row = (0.5 - elev / math.pi) * height - 0.5
    return col, row


class View(Perturbation):
    """A camera view of the panorama, ``fov`` degrees wide (see the module docstring)."""

    name = "view"
    version = 1
    parameter = "field of view"
    unit = "degrees"
    default_apply_to = "queries"
    needs_panorama = True

    def __init__(
        self,
        level: float,
        model: str = "pinhole",
        yaw: float = 0.0,
        pitch: float = 0.0,
        size: list[int] | None = None,
        projection: str | None = None,
        vfov: float | None = None,
        forward: str | None = None,
    ) -> None:
        fov = as_number(level, "view fov (degrees)", 0)
        if model not in MODELS:
            raise VPRBenchError(f"view model must be one of {', '.join(MODELS)}, got {model!r}")
        in_range = fov < 180 if model == "pinhole" else fov <= 360
        if not (fov > 0 and in_range):
            bound = "< 180" if model == "pinhole" else "<= 360"
            raise VPRBenchError(f"view fov of a {model} camera must be > 0 and {bound}, got {fov}")
        if model == "cylindrical" and pitch != 0:
            raise VPRBenchError("view pitch must be 0 for a cylindrical strip")
        if not isinstance(yaw, int | float) or isinstance(yaw, bool) or not -360 <= yaw <= 360:
            raise VPRBenchError(f"view yaw must be degrees in [-360, 360], got {yaw!r}")
        if not isinstance(pitch, int | float) or isinstance(pitch, bool) or not -90 <= pitch <= 90:
            raise VPRBenchError(f"view pitch must be degrees in [-90, 90], got {pitch!r}")
        if size is not None and not _good_size(size):
            raise VPRBenchError(
                f"view size must be [height, width], integers in [1, {MAX_SIZE[0]}] and "
                f"[1, {MAX_SIZE[1]}], got {size!r}"
            )
        if projection is not None and projection not in PROJECTIONS:
            raise VPRBenchError(
                f"view projection must be one of {', '.join(PROJECTIONS)}, got {projection!r}"
            )
        if forward is not None and forward not in FORWARD:
            raise VPRBenchError(
                f"view forward must be one of {', '.join(FORWARD)}, got {forward!r}"
            )
        if vfov is not None and not 0 < as_number(vfov, "view vfov") < 180:
            raise VPRBenchError(f"view vfov must be in (0, 180) degrees, got {vfov}")
        params: dict[str, Any] = {"model": model, "yaw": yaw, "pitch": pitch}
        for key, value in (("size", size), ("projection", projection), ("vfov", vfov)):
            if value is not None:
                params[key] = value
        if forward is not None:
            params["forward"] = forward
        super().__init__(fov, **params)

    #: where the environment's camera model is declared (``camera["set_with"]``), for errors
    _set_with: str | None = None

    def bind(self, meta: Mapping[str, Any]) -> View:
        """This view with the camera model the params leave open taken from ``meta``."""
        camera = dict(meta.get("camera") or {})
        params = {k: v for k, v in self.params.items()}
        for key in CAMERA_KEYS:
            if key not in params and camera.get(key) is not None:
                params[key] = camera[key]
        bound = View(self.level, **params)
        bound._set_with = camera.get("set_with")
        return bound

    def check_ready(self) -> None:
        self.camera()

    def camera(self) -> dict[str, Any]:
        """The panorama's camera model; a VPRBenchError says what is missing and where."""
        projection = self.params.get("projection")
        where = f"{self._set_with} or " if self._set_with else ""
        if projection is None:
            raise VPRBenchError(
                "view: the panoramas' camera model is unknown (the environment declares none); "
                f"expected {where}the view's params.projection (cylindrical or equirectangular)"
            )
        # only a pinhole or fisheye view of a cylinder needs its elevations; a strip
        # resamples the rows as they are
        needs_vfov = projection == "cylindrical" and self.params["model"] != "cylindrical"
        if needs_vfov and self.params.get("vfov") is None:
            key = self._set_with or "a vfov in the environment's camera model"
            raise VPRBenchError(
                f"view: a {self.params['model']} view of a cylindrical panorama needs its "
                f"vertical field of view, which the environment does not know; expected {key} "
                "or the view's params.vfov (degrees, between 0 and 180)"
            )
        default_forward = "column0" if projection == "cylindrical" else "centre"
        return {
            "projection": projection,
            "vfov": self.params.get("vfov"),
            "forward": self.params.get("forward", default_forward),
        }

    def output_shape(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        size = self.params.get("size")
        return shape if size is None else (size[0], size[1], *shape[2:])

    def is_identity(self, width: int | None = None) -> bool:
        return False  # even fov 360 of a cylindrical strip is computed, not assumed

    def maps(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(source column, source row, valid) per output pixel, each ``(h, w)``."""
        out_h, out_w = self.output_shape(shape)[:2]
        camera = self.camera()
        fov = math.radians(self.level)
        yaw = math.radians(self.params["yaw"])
        v, u = np.mgrid[0:out_h, 0:out_w].astype(np.float64)  # (h, w)
        cx, cy = out_w / 2 - 0.5, out_h / 2 - 0.5
        model = self.params["model"]
        valid = np.ones((out_h, out_w), bool)
        if model == "cylindrical":
            in_h, in_w = shape
            if self.level == 360:
                # the full circle keeps the panorama's layout: output u sits where u sits
                u0 = 0.0 if camera["forward"] == "column0" else out_w / 2 - 0.5
                az = (u - u0) * 2 * math.pi / out_w + yaw
            else:
                az = (u - cx) * fov / out_w + yaw
            col = np.mod(
                (0.0 if camera["forward"] == "column0" else in_w / 2 - 0.5)
                + az * in_w / (2 * math.pi),
                in_w,
            )
            row = (v + 0.5) * in_h / out_h - 0.5  # same elevations, resampled rows
            return col, row, valid
        if model == "pinhole":
            f = (out_w / 2) / math.tan(fov / 2)
            x, y, z = (u - cx) / f, (v - cy) / f, np.ones_like(u)
        else:  # equidistant fisheye
            f = (out_w / 2) / (fov / 2)
            r = np.hypot(u - cx, v - cy)
            theta = r / f
            valid = theta <= fov / 2
            phi = np.arctan2(v - cy, u - cx)
            x, y, z = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)
        pitch = math.radians(self.params["pitch"])
        y, z = y * math.cos(pitch) - z * math.sin(pitch), y * math.sin(pitch) + z * math.cos(pitch)
        az = np.arctan2(x, z) + yaw
        elev = np.arctan2(-y, np.hypot(x, z))
        col, row = _source_coords(az, elev, shape, camera)
        return col, row, valid

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        col, row, valid = self.maps(image.shape[:2])
        padded = np.concatenate([image, image[:, :1]], axis=1)  # the seam interpolates
        out = cv2.remap(
            padded,
            col.astype(np.float32),
            row.astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
        out[~valid] = 0
        return out


PERTURBATIONS.register("view", View)
