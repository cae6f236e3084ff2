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

import math
import re
from pathlib import Path
from typing import Any

from vprbench.data.adapter import Adapter
from vprbench.data.camera import camera_model
from vprbench.data.images import (
    ImageParams,
    ImageRecord,
    build_placeset,
    is_image_file,
    locate_environment,
    parse_params,
)
from vprbench.data.loc360_devices import device_conditions, device_records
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
POSE_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz")
EXPECTED_LINE = "'image_name x y z qw qx qy qz'"


def condition_of(sequence: str) -> str | None:
    """``day`` or ``night`` from a sequence name like ``daytime_360_1``; else None."""
    match = re.match(r"(day|night)", sequence.lower())
    return match[1] if match else None


def yaw_from_quaternion(qw: float, qx: float, qy: float, qz: float) -> float:
    """Heading (deg) in the world x-y plane of the camera's z axis under R(q), camera to world."""
    # third column of the rotation matrix of the unit quaternion (w, x, y, z)
    fx = 2.0 * (qx * qz + qw * qy)
    fy = 2.0 * (qy * qz - qw * qx)
    return math.degrees(math.atan2(fy, fx))


def read_poses(path: Path, rel: str) -> list[tuple[int, str, tuple[float, ...]]]:
    """(line number, image name, (x, y, z, qw, qx, qy, qz)) of each pose line of ``path``."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of a name
    except UnicodeDecodeError as exc:
        raise VPRBenchError(
            f"{rel}: not UTF-8 text (byte {exc.start}); expected lines {EXPECTED_LINE}"
        ) from None
    except OSError as exc:
        raise VPRBenchError(f"{rel}: cannot read the pose file ({exc.strerror})") from None
    poses = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        parts = stripped.rsplit(None, 7)
        numbers = _numbers_after_name(stripped)
        if len(parts) != 8 or (numbers is not None and numbers != 7):
            fields = len(parts) if numbers is None else numbers + 1
            excerpt = stripped if len(stripped) <= 120 else stripped[:117] + "..."
            raise VPRBenchError(
                f"{rel} line {number}: expected {EXPECTED_LINE} (8 fields: the image name "
                f"and 7 numbers), got {fields}: {excerpt!r}"
            )
        name, values = parts[0], []
        for field, text_value in zip(POSE_FIELDS, parts[1:], strict=True):
            try:
                value = float(text_value)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise VPRBenchError(
                    f"{rel} line {number}: {field} is not a number ({text_value!r}); "
                    f"expected {EXPECTED_LINE}"
                )
            values.append(value)
        norm = math.sqrt(sum(v * v for v in values[3:]))
        if norm < 1e-9:
            raise VPRBenchError(f"{rel} line {number}: the quaternion (qw qx qy qz) is zero")
        q = [v / norm for v in values[3:]]
        poses.append((number, name, (*values[:3], *q)))
    return poses


def _numbers_after_name(line: str) -> int | None:
    """How many fields follow the last one that ends like an image file name, if any.

    Names may hold spaces, so a line with an extra or a missing column still splits into
    "a name and 7 fields"; the image extension tells where the name really ends.
    """
    fields = line.split()
    ends = [i for i, f in enumerate(fields) if is_image_file(Path(f.rsplit("/", 1)[-1]))]
    return None if not ends else len(fields) - ends[-1] - 1


class _Finder:
    """Finds the file a pose line names, under one folder of the scene."""

    def __init__(self, scene: Path, base: Path) -> None:
        self.scene, self.base = scene, base
        self.by_name: dict[str, list[Path]] = {}
        if base.is_dir():
            for path in sorted(base.rglob("*")):
                if is_image_file(path) and path.is_file():
                    self.by_name.setdefault(path.name, []).append(path)

    def sequence(self, path: Path) -> str:
        parts = path.relative_to(self.base).parts
        return parts[0] if len(parts) > 1 else self.base.name

    def find(self, name: str, condition: str | None, where: str) -> Path:
        relative = Path(name)
        if not relative.is_absolute() and ".." not in relative.parts:
            for folder in (self.scene, self.base, self.scene / "pose"):
                candidate = folder / relative
                if candidate.is_file() and candidate.is_relative_to(self.base):
                    return candidate
        wanted = relative.parts
        named = self.by_name.get(relative.name, [])
        matches = [p for p in named if p.parts[-len(wanted) :] == wanted]
        if len(matches) > 1 and condition is not None:
            same = [p for p in matches if condition_of(self.sequence(p)) == condition]
            matches = same or matches
        base = self.base.relative_to(self.scene.parent).as_posix()
        if not matches:
            raise VPRBenchError(
                f"{where}: image {name!r} not found: looked for it under {base}/ "
                "(as a relative path and by file name, in every subfolder)"
            )
        if len(matches) > 1:
            shown = ", ".join(p.relative_to(self.scene).as_posix() for p in matches[:4])
            raise VPRBenchError(
                f"{where}: image {name!r} is ambiguous: {len(matches)} files match ({shown}); "
                "give its path relative to the scene folder"
            )
        return matches[0]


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
            "map": _Finder(scene, scene / "mapping"),
            "query": _Finder(scene, scene / "query_360"),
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


def claim_image(
    path: Path,
    shown: str,
    where: str,
    listed: dict[Path, str],
    finder: _Finder,
    pose_name: str,
    condition: str | None,
) -> tuple[str, str | None]:
    """Record that pose line ``where`` lists ``path``; its (sequence, condition named by it).

    An image listed twice, or a query in a sequence named for another condition than its
    pose file's (``condition``; None for the map), is an error naming the line.
    """
    if path in listed:
        raise VPRBenchError(f"{where}: image {shown!r} is listed twice (first on {listed[path]})")
    listed[path] = where
    sequence = finder.sequence(path)
    named = condition_of(sequence)
    if condition is not None and named is not None and named != condition:
        raise VPRBenchError(
            f"{where}: image {shown!r} lies in sequence '{sequence}' ({named}) "
            f"but {pose_name} lists {condition} queries"
        )
    return sequence, named
