"""The ``folder`` adapter: any images plus a CSV manifest; the universal way in.

``<root>/manifest.csv`` (or ``dataset.params.manifest``, relative to the root or absolute)
has one image a row::

    path,x,y,room,condition,role,sequence,yaw
    map/0001.jpg,0.0,1.5,kitchen,cloudy,map,,90
    night/0001.png,0.1,1.4,kitchen,night,query,night-1,

``path``, ``x`` and ``y`` are required; ``path`` is relative to the manifest's folder (or
absolute) and is also the image id. Optional columns and the value of an empty cell:
``room`` "" (no room), ``condition`` "default", ``role`` map (one of map, query,
validation), ``sequence`` "<role>-<condition>", ``yaw`` NaN (degrees). Other columns are
ignored (listed in ``meta["ignored_columns"]``) unless their name is close to a known one,
which is an error with a "did you mean". ``root`` has no environment variable fallback.

The environment's name is the root folder's name, or ``dataset.params.environment``;
the protocol's ``dataset.environment`` must name it. Its conditions are those in the
manifest; it has rooms when every map image has one (a mix is an error).

``camera: {projection: cylindrical | equirectangular, vfov: <deg>, forward: column0 |
centre}`` declares the panoramas' camera model (vprbench/data/camera.py), which a
``view`` query transform (and the suite's ``partial_fov``) needs; without it such a
protocol is rejected at validation.

The manifest is read and checked when the protocol is validated (it is small): a missing
column, a non-numeric coordinate, an unknown role, a path listed twice are a
ProtocolError naming the manifest and line. Missing image files are found when the set
is loaded; unreadable ones as described in ``vprbench.data.images``.
"""

from __future__ import annotations

import csv
import difflib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vprbench.data.adapter import Adapter
from vprbench.data.camera import CameraParams, from_params
from vprbench.data.images import (
    ImageParams,
    ImageRecord,
    build_placeset,
    parse_params,
    resolve_root,
)
from vprbench.data.places import EnvironmentInfo, PlaceSet
from vprbench.errors import ProtocolError, RegistryError

REQUIRED = ("path", "x", "y")
OPTIONAL = ("room", "condition", "role", "sequence", "yaw")
ROLES = ("map", "query", "validation")
CAMERA_FIELD = "dataset.params.camera"
DEFAULT_CONDITION = "default"


class FolderParams(ImageParams):
    manifest: str = "manifest.csv"
    environment: str | None = None
    #: the panoramas' camera model (vprbench/data/camera.py); a ``view`` needs it
    camera: CameraParams | None = None


@dataclass(frozen=True)
class Manifest:
    path: Path
    name: str
    records: list[ImageRecord]
    ignored_columns: list[str]

    camera: dict[str, Any]

    def info(self) -> EnvironmentInfo:
        conditions = tuple(dict.fromkeys(r.condition for r in self.records))
        on_map = tuple(dict.fromkeys(r.condition for r in self.records if r.role == "map"))
        has_rooms = any(r.room for r in self.records)
        return EnvironmentInfo(self.name, conditions, has_rooms, on_map, camera=self.camera)


def read_manifest(params: FolderParams) -> Manifest:
    """Read and check the manifest (a ProtocolError "manifest: <file> line N: ..." if bad)."""
    root = resolve_root(params.root, None, "folder dataset", f"the images and {params.manifest}")
    path = Path(params.manifest).expanduser()
    path = path if path.is_absolute() else root / path
    name = params.environment or root.resolve().name

    def fail(message: str, line: int | None = None) -> ProtocolError:
        at = f" line {line}" if line is not None else ""
        return ProtocolError(f"manifest: {path}{at}: {message}")

    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            if not any(header):
                raise fail(f"empty file; expected a header line with columns {', '.join(REQUIRED)}")
            reader.fieldnames = header
            missing = [c for c in REQUIRED if c not in header]
            if missing:
                raise fail(
                    f"missing column(s) {', '.join(missing)} (has: {', '.join(header)}); "
                    f"expected columns {', '.join(REQUIRED)} and optionally {', '.join(OPTIONAL)}"
                )
            ignored = [c for c in header if c not in REQUIRED + OPTIONAL]
            for column in ignored:
                close = difflib.get_close_matches(column, REQUIRED + OPTIONAL, n=1, cutoff=0.75)
                if close:
                    raise fail(f"unknown column '{column}'; did you mean '{close[0]}'?")
            rows = [(reader.line_num, row) for row in reader]
    except FileNotFoundError:
        raise ProtocolError(
            f"manifest: {path} not found; expected a CSV with columns "
            f"{', '.join(REQUIRED)} (set dataset.params.manifest to use another file)"
        ) from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise fail(f"cannot read it ({exc})") from None

    base = path.parent
    records: list[ImageRecord] = []
    first_line: dict[str, int] = {}
    for line, row in rows:
        if None in row:
            raise fail(f"{len(header) + len(row[None])} fields, the header has {len(header)}", line)
        cells = {k: (v or "").strip() for k, v in row.items()}
        if not any(cells.values()):
            continue
        image = cells["path"]
        if not image:
            raise fail("empty path; expected an image path relative to the manifest", line)
        values = {}
        for column in ("x", "y", "yaw"):
            text = cells.get(column, "")
            if column == "yaw" and not text:
                values[column] = math.nan
                continue
            try:
                values[column] = float(text)
            except ValueError:
                values[column] = math.nan
            if not math.isfinite(values[column]):
                raise fail(f"{column} {text!r} is not a number; expected metres", line)
        role = cells.get("role") or "map"
        if role not in ROLES:
            close = difflib.get_close_matches(role, ROLES, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"role '{role}' is not one of {', '.join(ROLES)}{hint}", line)
        condition = cells.get("condition") or DEFAULT_CONDITION
        image_path = Path(image).expanduser()
        image_path = image_path if image_path.is_absolute() else base / image_path
        key = os.path.normpath(image_path)
        if key in first_line:
            raise fail(f"image {image!r} is listed twice (first on line {first_line[key]})", line)
        first_line[key] = line
        records.append(
            ImageRecord(
                id=Path(image).as_posix(),
                path=Path(key),
                sequence=cells.get("sequence") or f"{role}-{condition}",
                condition=condition,
                role=role,
                room=cells.get("room", ""),
                x=values["x"],
                y=values["y"],
                yaw=values["yaw"],
                where=f"{path} line {line}",
            )
        )
    if not records:
        raise fail("no images listed")
    maps = [r for r in records if r.role == "map"]
    with_room = [r for r in maps if r.room]
    if with_room and len(with_room) != len(maps):
        lacking = next(r for r in maps if not r.room)
        raise fail(
            "some map images have a room and some do not; give every map image a room or none",
            first_line[str(lacking.path)],
        )
    return Manifest(path, name, records, ignored, from_params(params.camera, CAMERA_FIELD))


class FolderAdapter(Adapter):
    name = "folder"

    def environments(self) -> list[str]:
        return []

    def _manifest(self, environment: str, params: dict[str, Any]) -> tuple[FolderParams, Manifest]:
        p = parse_params(FolderParams, params)
        manifest = read_manifest(p)
        if environment != manifest.name:
            source = "dataset.params.environment" if p.environment else "the root folder's name"
            raise RegistryError(
                f"the folder dataset at {manifest.path.parent} is named '{manifest.name}' "
                f"({source}), not '{environment}'; set dataset.environment: {manifest.name} "
                "(or choose the name with dataset.params.environment)"
            )
        return p, manifest

    def describe_environment(self, environment: str, params: dict[str, Any]) -> EnvironmentInfo:
        return self._manifest(environment, params)[1].info()

    def load(
        self, environment: str, params: dict[str, Any], cache_dir: Path, progress: bool = False
    ) -> PlaceSet:
        p, manifest = self._manifest(environment, params)
        meta = {
            "manifest": str(manifest.path),
            "ignored_columns": manifest.ignored_columns,
            "camera": manifest.camera,
        }
        return build_placeset(
            "folder", manifest.records, manifest.info(), p, cache_dir, progress, meta
        )


FOLDER = FolderAdapter()
