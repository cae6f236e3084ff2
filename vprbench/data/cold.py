"""The ``cold`` adapter: the COLD database in the layout the paper's authors' code prepares.

Layout (``root`` from ``dataset.params.root`` or the environment variable
``VPRBENCH_COLD_ROOT``; the environment is a folder in it)::

    <root>/<ENV>/<Set>/<room>/<name>_x<X>_y<Y>_a<A>.<jpeg|jpg|png|...>

========== ============== ==================== ======================================
Set        role           condition            notes
========== ============== ==================== ======================================
Train      map            ``map_condition``    the visual map (default cloudy)
RepImages  (see below)    ``map_condition``    optional: one image per room
Validation validation     ``map_condition``
Test<C>    query          ``c`` (lower case)   TestCloudy, TestNight, TestSunny
========== ============== ==================== ======================================

Set names are matched as said above; other folders are ignored (listed in
``meta["ignored"]``). The room folder ``none`` means "no room" (room ""), which is how
``vprbench render`` writes room-less synthetic worlds; any other room folder is the room
label. Coordinates come from the ``_x``, ``_y`` and ``_a`` fields of the file name
(floats, possibly negative or in exponent form): x, y in metres and a the heading in
**radians**, COLD's unit (its odometry, and the authors' preparation code), stored as
degrees in the ``yaw`` column; ``yaw_unit: deg`` reads files named in degrees. A
coordinate that is not finite (``_x1e999``) is an error naming the file. The
``sequence`` column holds the set folder's name, so ``queries.sequences: [TestNight]``
selects a set. Set names are normalised: case, spaces, ``_`` and ``-`` are ignored
(``Test Night`` is the set ``TestNight``, condition ``night``).

Environment folders: ``FR-A`` is found as ``FR-A/`` or under the authors' names
``FR_A/`` or ``FRIBURGO_A/`` (likewise FR-B, SA-A ``SA_A``/``SAARBRUECKEN_A``, SA-B).
An unreadable folder is one error line naming it.

The conditions of an environment are read from its folders (the map condition plus one
per ``Test<C>`` folder). The COLD release has FR-A and SA-B: cloudy/night/sunny, FR-B:
cloudy/sunny, SA-A: cloudy/night (``KNOWN_CONDITIONS``); folders that differ win.

Room representatives. When ``RepImages/<room>/`` holds an image, it is that room's
representative: ``PlaceSet.meta["representatives"]`` maps room -> image id. The id is the
``Train`` image with the same file name (or the same x, y, a) when there is one; otherwise
the RepImages image is a row of its own with role ``representative`` (not part of the
map). Rooms without a RepImages image are absent from the mapping; the harness then falls
back to the map image closest to the room's centre. Without a RepImages folder the key is
absent.

Raw omnidirectional images. The COLD release itself holds catadioptric (mirror) images.
With ``unwrap: {center: [cx, cy], radii: [r_inner, r_outer]}`` (and optionally
``start_angle``, ``outer_at_top``, ``flip``; see ``vprbench.data.unwrap``) every image
of the layout above is unwrapped into a panorama before resizing; the panoramas are
cached image by image (key: file path, mtime, size and the parameters). The raw
release's own label and position files (its ``places.lst``, odometry/localization
logs) were not available to test against, so this adapter does not read them: sort the
raw images into ``<Set>/<room>/`` folders under names carrying ``_x``, ``_y``, ``_a``
(as the authors' preparation does) and let ``unwrap`` do the rest.

Camera model. Unwrapped panoramas are cylindrical with column 0 along the heading; their
vertical field of view depends on the unwrap radii and the mirror, so a pinhole or
fisheye ``view`` needs ``vfov`` (degrees) in the params (validation says so otherwise).

Bad input is a VPRBenchError naming the file: an image name without coordinates, a room
folder in Train without map images, an image in a set twice (the same name in two rooms,
or with two extensions), an image directly in a set folder, a RepImages room with no or
several images or with no map images. Unreadable images: see ``vprbench.data.images``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from vprbench.data.adapter import Adapter
from vprbench.data.camera import camera_model
from vprbench.data.images import (
    ImageParams,
    ImageRecord,
    build_placeset,
    is_image_file,
    list_folder,
    locate_environment,
    parse_params,
    resolve_root,
)
from vprbench.data.places import EnvironmentInfo, PlaceSet
from vprbench.data.unwrap import UnwrapParams
from vprbench.errors import ProtocolError, VPRBenchError

ENV_VAR = "VPRBENCH_COLD_ROOT"
KNOWN_CONDITIONS = {
    "FR-A": ("cloudy", "night", "sunny"),
    "FR-B": ("cloudy", "sunny"),
    "SA-A": ("cloudy", "night"),
    "SA-B": ("cloudy", "night", "sunny"),
}
NO_ROOM = "none"
_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
NAME_PATTERN = re.compile(rf"^(?P<name>.*)_x(?P<x>{_FLOAT})_y(?P<y>{_FLOAT})_a(?P<a>{_FLOAT})$")
EXPECTED_NAME = "<name>_x<X>_y<Y>_a<A>.<ext>, e.g. t1_rlp_0_x-1.234_y5.6_a-90.5.jpeg"
_CONDITION_ORDER = ("cloudy", "night", "sunny")


#: The authors' folder names for each environment: ``FRIBURGO_A`` in the paper's code,
#: ``FR_A`` in the same group's handcrafted-feature code.
ALIASES = {
    "FR-A": ("FR_A", "FRIBURGO_A", "Friburgo_A"),
    "FR-B": ("FR_B", "FRIBURGO_B", "Friburgo_B"),
    "SA-A": ("SA_A", "SAARBRUECKEN_A", "SAARBRUCKEN_A", "Saarbruecken_A"),
    "SA-B": ("SA_B", "SAARBRUECKEN_B", "SAARBRUCKEN_B", "Saarbruecken_B"),
}


class ColdParams(ImageParams):
    map_condition: str = "cloudy"
    #: unit of the ``_a`` field: radians in COLD (its odometry) and the authors' code
    yaw_unit: Literal["deg", "rad"] = "rad"
    unwrap: UnwrapParams | None = None
    #: vertical field of view (degrees) of the unwrapped panoramas: it depends on the
    #: unwrap radii and the mirror, so COLD cannot know it; a ``view`` needs it
    vfov: float | None = Field(None, gt=0, lt=180)


def _camera(params: ColdParams) -> dict[str, Any]:
    """Unwrapped COLD panoramas are cylindrical, column 0 along the heading."""
    return camera_model("cylindrical", params.vfov, "column0", "dataset.params.vfov")


def parse_name(path: Path) -> tuple[float, float, float] | None:
    """(x, y, a) from ``<name>_x<X>_y<Y>_a<A>.<ext>``, or None when the name has no coordinates.

    A coordinate too large for a float (``_x1e999``) is a VPRBenchError naming the file.
    """
    match = NAME_PATTERN.match(path.stem)
    if match is None:
        return None
    values = float(match["x"]), float(match["y"]), float(match["a"])
    for name, value in zip("xya", values, strict=True):
        if not np.isfinite(value):
            raise VPRBenchError(
                f"{path}: coordinate _{name}{match[name]} is not a finite number; "
                f"expected {EXPECTED_NAME}"
            )
    return values


def set_key(name: str) -> str:
    """A set folder's name, normalised: case, spaces, ``_`` and ``-`` do not matter
    (``Test Night``, ``test_night`` and ``TestNight`` are one set, condition ``night``)."""
    return re.sub(r"[\s_-]+", "", name).lower()


SetFolders = dict[str, tuple[Path, str, str]]


def _set_folders(env_dir: Path, map_condition: str) -> tuple[SetFolders, list[str]]:
    """{kind: (folder, role, condition)} with kind train/repimages/validation/test<c>."""
    sets: SetFolders = {}
    ignored: list[str] = []
    for folder in list_folder(env_dir, "environment folder"):
        key = set_key(folder.name)
        if key in sets and folder.is_dir():
            raise ProtocolError(
                f"root: {env_dir} has two folders for one set: {sets[key][0].name} and "
                f"{folder.name}; keep one"
            )
        if not folder.is_dir() or folder.name.startswith("."):
            ignored.append(folder.name)
        elif key == "train":
            sets[key] = (folder, "map", map_condition)
        elif key == "repimages":
            sets[key] = (folder, "representative", map_condition)
        elif key == "validation":
            sets[key] = (folder, "validation", map_condition)
        elif key.startswith("test") and len(key) > 4:
            sets[key] = (folder, "query", key[4:])
        else:
            ignored.append(folder.name)
    if "train" not in sets:
        raise ProtocolError(
            f"root: {env_dir} has no Train folder (the map); expected the COLD layout "
            f"<ENV>/<Set>/<room>/{EXPECTED_NAME} with Set in Train, RepImages, Validation, "
            "TestCloudy, TestNight, TestSunny"
        )
    return sets, ignored


def _conditions(sets: SetFolders) -> tuple[str, ...]:
    found = {cond for _, _, cond in sets.values()}

    def order(c: str) -> tuple[int, str]:
        return (_CONDITION_ORDER.index(c) if c in _CONDITION_ORDER else len(_CONDITION_ORDER), c)

    first = sets["train"][2]
    return (first, *sorted(found - {first}, key=order))


def _rooms(set_dir: Path) -> list[Path]:
    entries = list_folder(set_dir, "set folder")
    return [p for p in entries if p.is_dir() and not p.name.startswith(".")]


class ColdAdapter(Adapter):
    name = "cold"

    def environments(self) -> list[str]:
        return list(KNOWN_CONDITIONS)

    def _locate(self, environment: str, params: ColdParams) -> Path:
        if params.root is not None or os.environ.get(ENV_VAR):
            root = resolve_root(params.root, ENV_VAR, "COLD", "FR-A/, FR-B/, ...", environment)
            if not (root / environment).is_dir():
                for alias in ALIASES.get(environment.upper().replace("_", "-"), ()):
                    if (root / alias).is_dir():
                        return root / alias
        return locate_environment(
            params.root, ENV_VAR, "COLD", environment, list(KNOWN_CONDITIONS), "FR-A/, FR-B/, ..."
        )

    def describe_environment(self, environment: str, params: dict[str, Any]) -> EnvironmentInfo:
        p = parse_params(ColdParams, params)
        env_dir = self._locate(environment, p)
        sets, _ = _set_folders(env_dir, p.map_condition)
        has_rooms = any(room.name != NO_ROOM for room in _rooms(sets["train"][0]))
        return EnvironmentInfo(
            environment, _conditions(sets), has_rooms, (p.map_condition,), camera=_camera(p)
        )

    def load(
        self, environment: str, params: dict[str, Any], cache_dir: Path, progress: bool = False
    ) -> PlaceSet:
        p = parse_params(ColdParams, params)
        env_dir = self._locate(environment, p)
        sets, ignored = _set_folders(env_dir, p.map_condition)
        records: list[ImageRecord] = []
        reps: list[ImageRecord] = []
        for kind, (set_dir, role, condition) in sets.items():
            found = self._scan_set(env_dir, set_dir, role, condition, p.yaw_unit, ignored)
            (reps if kind == "repimages" else records).extend(found)
        map_records = [r for r in records if r.role == "map"]
        if not map_records:
            raise VPRBenchError(
                f"{sets['train'][0]}: no map images; expected {sets['train'][0].name}/<room>/"
                f"{EXPECTED_NAME}"
            )
        for room_dir in _rooms(sets["train"][0]):
            room = "" if room_dir.name == NO_ROOM else room_dir.name
            if not any(r.room == room for r in map_records):
                raise VPRBenchError(
                    f"{room_dir}: room folder has no map images; expected files named "
                    f"{EXPECTED_NAME}"
                )
        meta: dict[str, Any] = {"ignored": sorted(ignored), "camera": _camera(p)}
        if "repimages" in sets:
            meta["representatives"], extra = _representatives(sets["repimages"][0], reps, records)
            records.extend(extra)
        has_rooms = any(r.room for r in map_records)
        info = EnvironmentInfo(
            environment, _conditions(sets), has_rooms, (p.map_condition,), camera=_camera(p)
        )
        transform, key = None, ""
        if p.unwrap is not None:
            transform, key = p.unwrap.transform(p.size), p.unwrap.key()
        return build_placeset("COLD", records, info, p, cache_dir, progress, meta, transform, key)

    def _scan_set(
        self,
        env_dir: Path,
        set_dir: Path,
        role: str,
        condition: str,
        yaw_unit: str,
        ignored: list[str],
    ) -> list[ImageRecord]:
        records = []
        names: dict[str, Path] = {}
        for entry in list_folder(set_dir, "set folder"):
            rel = entry.relative_to(env_dir).as_posix()
            if entry.is_file() and is_image_file(entry):
                raise VPRBenchError(
                    f"{entry}: image directly in the set folder; COLD images go in a room "
                    f"folder: {set_dir.name}/<room>/{EXPECTED_NAME} (room '{NO_ROOM}' for none)"
                )
            if not entry.is_dir() or entry.name.startswith("."):
                ignored.append(rel)
                continue
            room = "" if entry.name == NO_ROOM else entry.name
            for path in list_folder(entry, "room folder"):
                if not (path.is_file() and is_image_file(path)):
                    ignored.append(path.relative_to(env_dir).as_posix())
                    continue
                coords = parse_name(path)
                if coords is None:
                    raise VPRBenchError(
                        f"{path}: file name has no coordinates; expected {EXPECTED_NAME}"
                    )
                if path.stem in names:
                    raise VPRBenchError(
                        f"{path}: image listed twice in {set_dir.name} "
                        f"(also {names[path.stem]}); keep one"
                    )
                names[path.stem] = path
                x, y, a = coords
                records.append(
                    ImageRecord(
                        id=path.relative_to(env_dir).as_posix(),
                        path=path,
                        sequence=set_dir.name,
                        condition=condition,
                        role=role,
                        room=room,
                        x=x,
                        y=y,
                        yaw=float(np.degrees(a)) if yaw_unit == "rad" else a,
                        where=f"COLD set {set_dir.name}",
                    )
                )
        return records


def _representatives(
    rep_dir: Path, reps: list[ImageRecord], records: list[ImageRecord]
) -> tuple[dict[str, str], list[ImageRecord]]:
    """{room: image id} from RepImages, plus the RepImages images that are not in Train."""
    by_room: dict[str, list[ImageRecord]] = {}
    for rec in reps:
        by_room.setdefault(rec.room, []).append(rec)
    for room_dir in _rooms(rep_dir):
        room = "" if room_dir.name == NO_ROOM else room_dir.name
        if room not in by_room:
            raise VPRBenchError(
                f"{room_dir}: no representative image; expected one file named {EXPECTED_NAME}"
            )
    chosen: dict[str, str] = {}
    extra: list[ImageRecord] = []
    for room, group in sorted(by_room.items()):
        folder = group[0].path.parent
        if len(group) > 1:
            raise VPRBenchError(
                f"{folder}: {len(group)} representative images; expected one per room"
            )
        rep = group[0]
        if not room:
            raise VPRBenchError(f"{folder}: a representative needs a room, not '{NO_ROOM}'")
        same_room = [r for r in records if r.role == "map" and r.room == room]
        if not same_room:
            raise VPRBenchError(f"{folder}: room '{room}' has no map images in Train")
        match = next((r for r in same_room if r.path.stem == rep.path.stem), None)
        if match is None:
            match = next(
                (r for r in same_room if (r.x, r.y, r.yaw) == (rep.x, rep.y, rep.yaw)), None
            )
        if match is None:
            extra.append(rep)
            match = rep
        chosen[room] = match.id
    return chosen, extra


COLD = ColdAdapter()
