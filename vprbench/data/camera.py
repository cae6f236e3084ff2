"""The camera model of an environment's panoramas: what the ``view`` transform needs.

An adapter declares it in ``EnvironmentInfo.camera`` (known without loading any image, so
``validate`` can check a view against it) and puts the same mapping in
``PlaceSet.meta["camera"]`` (what a run binds a view to):

- ``projection``: ``cylindrical`` (rows linear in tan(elevation): COLD, the synthetic
  world) or ``equirectangular`` (rows linear in elevation: 360Loc); ``None``: unknown
  (a folder dataset without ``dataset.params.camera``);
- ``vfov``: a cylindrical panorama's vertical field of view in degrees, ``None`` when the
  environment does not know it (COLD: it depends on the unwrap radii);
- ``forward``: which column looks along the heading, ``column0`` or ``centre``;
- ``set_with`` (optional): the protocol field a user sets to declare what is unknown,
  e.g. ``dataset.params.vfov``; used only in error messages, never in a fingerprint;
- ``not_panoramic`` (optional): conditions whose images are not such panoramas
  (360Loc's pinhole and fisheye crops), which a ``view`` cannot be rendered from.

The folder adapter reads the model from ``dataset.params.camera`` (:class:`CameraParams`).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class CameraParams(BaseModel):
    """``dataset.params.camera`` of a folder dataset."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    projection: Literal["cylindrical", "equirectangular"]
    vfov: float | None = Field(
        None, gt=0, lt=180, description="vertical field of view (degrees) of a cylindrical one"
    )
    forward: Literal["column0", "centre"] | None = Field(
        None,
        description="the column looking along the heading (default: column0 for a "
        "cylindrical panorama, centre for an equirectangular one)",
    )


def camera_model(
    projection: str | None, vfov: float | None, forward: str | None, set_with: str | None = None
) -> dict[str, Any]:
    """The ``camera`` mapping of an environment (see the module docstring)."""
    camera: dict[str, Any] = {"projection": projection, "vfov": vfov, "forward": forward}
    if set_with is not None:
        camera["set_with"] = set_with
    return camera


def from_params(params: CameraParams | None, set_with: str) -> dict[str, Any]:
    """The camera mapping a folder dataset's ``camera`` parameter declares (all unknown
    when it has none, with ``set_with`` saying where to declare it)."""
    if params is None:
        return camera_model(None, None, None, set_with)
    default = "column0" if params.projection == "cylindrical" else "centre"
    # declared: only its vfov can be missing
    forward = params.forward or default
    return camera_model(params.projection, params.vfov, forward, f"{set_with}.vfov")
