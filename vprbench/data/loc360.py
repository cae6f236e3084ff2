"""The ``360loc`` adapter: the 360Loc dataset's 360° (equirectangular) images and poses.

Layout (``root`` from ``dataset.params.root`` or the environment variable
``VPRBENCH_360LOC_ROOT``; the environment is a scene: atrium, concourse, hall,
piatrium)::

    <root>/<scene>/mapping/...                       map images (any depth)
    <root>/<scene>/query_360/<sequence>/image/...    query images
    <root>/<scene>/pose/360_mapping_gt.txt           map poses
    <root>/<scene>/pose/query_gt_360_<day|night>.txt query poses (condition = <...>)

A pose file holds one image a line, ``image_name x y z qw qx qy qz``: the camera-to-world
pose in the COLMAP convention (camera x right, y down, z forward; for a 360Loc panorama
the centre column looks along camera +z). Blank lines and lines starting with ``#`` are
skipped; the image name may contain spaces (the last seven fields are the numbers).

- Position: ``x``, ``y`` are the camera centre's world x and y, used as given (z is
  dropped). That assumes the world's x-y plane is the ground plane.
- Yaw: the heading, in that plane, of the camera's viewing axis, in degrees:
  ``f = R(q) @ [0, 0, 1]``, ``yaw = atan2(f_y, f_x)``. (It is 0 when the axis is vertical.)
- Finding images, liberally: an image name is tried as a path relative to the scene,
  to ``mapping/`` (or ``query_360/``) and to ``pose/``; failing that, the files under
  ``mapping/`` (``query_360/``) are searched for one whose path ends with the name (a bare
  ``00012.jpg`` matches ``mapping/daytime_360_0/image/00012.jpg``), preferring sequences of
  the pose file's condition. No match, or several, is an error naming the pose file and
  line.
- Sequence: the first folder under ``mapping/`` or ``query_360/`` (``mapping`` for images
  directly in it). Condition: ``day``/``night`` from the sequence name
  (``daytime_360_1`` -> day); a query whose sequence says otherwise than its pose file is
  an error; map images in sequences without a day/night name are day.
- Cross-device queries (``query_pinhole/``, ``query_fisheye1..3/``): see
  :mod:`vprbench.data.loc360_devices` (conditions ``pinhole-day``, ``fisheye1-night``, ...).
- No rooms: ``EnvironmentInfo(has_rooms=False)``, so protocols use ``mode: global``.
- ``PlaceSet.meta["default_d"]``: the success radius the paper uses for the scene, 10 m
  (5 m for concourse). The protocol keeps its own ``localization.d``; set it to this.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from vprbench.data.adapter import Adapter
from vprbench.data.camera import camera_model
from vprbench.data.images import (
    ImageParams,
    ImageRecord,
    build_placeset,
    locate_environment,
    parse_params,
)
from vprbench.data.loc360_devices import device_conditions, device_records
from vprbench.data.loc360_poses import (
    EXPECTED_LINE,
    ImageFinder,
    claim_image,
    condition_of,
    read_poses,
    yaw_from_quaternion,
)
from vprbench.data.places import EnvironmentInfo, PlaceSet
from vprbench.errors import ProtocolError, VPRBenchError

ENV_VAR = "VPRBENCH_360LOC_ROOT"
SCENES = ("atrium", "concourse", "hall", "piatrium")
DEFAULT_D = {"concourse": 5.0}
DEFAULT_D_OTHER = 10.0
#: 360Loc panoramas are equirectangular, the centre column along the camera's +z


def _camera(scene: Path) -> dict[str, Any]:
    """The scene's camera model; its pinhole and fisheye crops are not panoramas."""
    camera = camera_model("equirectangular", None, "centre")
    camera["not_panoramic"] = sorted(device_conditions(scene))
    return camera


MAP_POSES = "pose/360_mapping_gt.txt"
QUERY_POSES = re.compile(r"^query_gt_360_(?P<condition>[A-Za-z0-9-]+)\.txt$")


class Loc360Adapter(Adapter):
    name = "360loc"

    def environments(self) -> list[str]:
        return list(SCENES)

    def _locate(self, environment: str, params: ImageParams) -> Path:
        scene = locate_environment(
            params.root, ENV_VAR, "360Loc", environment, SCENES, "atrium/, concourse/, ..."
        )
        if not (scene / MAP_POSES).is_file():
            raise ProtocolError(
                f"root: {scene / MAP_POSES} not found (the map's poses); expected the 360Loc "
                "layout <scene>/mapping/, <scene>/query_360/<sequence>/image/, <scene>/pose/"
            )
        return scene

    @staticmethod
    def _query_files(scene: Path) -> list[tuple[Path, str]]:
        found = []
        for path in sorted((scene / "pose").iterdir()):
            match = QUERY_POSES.match(path.name)
            if match and path.is_file():
                found.append((path, match["condition"].lower()))
        return found

    def describe_environment(self, environment: str, params: dict[str, Any]) -> EnvironmentInfo:
        p = parse_params(ImageParams, params)
        scene = self._locate(environment, p)
        conditions = {"day"}
        mapping = scene / "mapping"
        if mapping.is_dir():
            named = [condition_of(d.name) for d in mapping.iterdir() if d.is_dir()]
            conditions |= {c for c in named if c}
        conditions |= {cond for _, cond in self._query_files(scene)}
        conditions |= device_conditions(scene)  # pinhole-day, fisheye1-night, ...
        ordered = sorted(conditions, key=lambda c: (c != "day", c != "night", c))
        d = DEFAULT_D.get(environment, DEFAULT_D_OTHER)
        return EnvironmentInfo(environment, tuple(ordered), False, ("day",), d, _camera(scene))

    def load(
        self, environment: str, params: dict[str, Any], cache_dir: Path, progress: bool = False
    ) -> PlaceSet:
        p = parse_params(ImageParams, params)
        scene = self._locate(environment, p)
        records: list[ImageRecord] = []
        listed: dict[Path, str] = {}
        pose_files = [(scene / MAP_POSES, None), *self._query_files(scene)]
        finders = {
            "map": ImageFinder(scene, scene / "mapping"),
            "query": ImageFinder(scene, scene / "query_360"),
        }
        for pose_file, file_condition in pose_files:
            role = "map" if file_condition is None else "query"
            finder = finders[role]
            rel = pose_file.relative_to(scene.parent).as_posix()
            for number, name, (x, y, _z, qw, qx, qy, qz) in read_poses(pose_file, rel):
                where = f"{rel} line {number}"
                path = finder.find(name, file_condition, where)
                sequence, named = claim_image(
                    path, name, where, listed, finder, pose_file.name, file_condition
                )
                records.append(
                    ImageRecord(
                        id=path.relative_to(scene).as_posix(),
                        path=path,
                        sequence=sequence,
                        condition=named or file_condition or "day",
                        role=role,
                        room="",
                        x=x,
                        y=y,
                        yaw=yaw_from_quaternion(qw, qx, qy, qz),
                        where=where,
                    )
                )
        records.extend(device_records(scene, listed))  # pinhole and fisheye queries
        if not any(r.role == "map" for r in records):
            raise VPRBenchError(f"{scene / MAP_POSES}: no pose lines; expected {EXPECTED_LINE}")
        conditions = sorted(
            {r.condition for r in records}, key=lambda c: (c != "day", c != "night", c)
        )
        d = DEFAULT_D.get(environment, DEFAULT_D_OTHER)
        camera = _camera(scene)
        info = EnvironmentInfo(environment, tuple(conditions), False, ("day",), d, camera)
        meta = {"default_d": DEFAULT_D.get(environment, DEFAULT_D_OTHER), "camera": camera}
        return build_placeset("360Loc", records, info, p, cache_dir, progress, meta)


LOC360 = Loc360Adapter()
