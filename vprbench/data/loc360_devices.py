"""360Loc's cross-device queries: the pinhole and fisheye crops beside ``query_360/``.

Layout (per scene; every part optional, a scene without them has 360 queries only)::

    <scene>/query_pinhole/<sequence>/.../<idx>_<k>.jpg    crops k of query frame idx
    <scene>/query_fisheye1/<sequence>/.../<idx>_<k>.jpg   (fisheye2, fisheye3 alike)
    <scene>/pose/query_gt_<device>_<day|night>.txt        'image_name x y z qw qx qy qz'

A pose line names a crop (``<idx>_<k>.jpg``, found like the 360 images: as a path or by
file name) or a whole frame (``<idx>.jpg``): a frame's pose is then given to each of its
crops ``<idx>_<k>.*`` in that folder (the crops of one frame share the camera centre; the
yaw is the frame's heading). Each crop is a query with

- ``condition = "<device>-<day|night>"`` (``pinhole-day``, ``fisheye2-night``), so a
  protocol compares devices like lighting conditions:
  ``queries: {conditions: [day, pinhole-day, fisheye1-day]}`` against the 360 map;
- ``sequence = "<device>/<first folder>"``.

The crops are resized to the working ``size`` like every image of the place set (the
harness keeps one image size per environment), so their aspect ratio is not preserved.
"""

from __future__ import annotations

import re
from pathlib import Path

from vprbench.data.images import ImageRecord
from vprbench.data.loc360_poses import (
    ImageFinder,
    claim_image,
    read_poses,
    yaw_from_quaternion,
)
from vprbench.data.params import is_image_file
from vprbench.errors import VPRBenchError

DEVICES = ("pinhole", "fisheye1", "fisheye2", "fisheye3")
DEVICE_POSES = re.compile(
    r"^query_gt_(?P<device>pinhole|fisheye[123])_(?P<condition>[A-Za-z0-9-]+)\.txt$"
)
CROP = re.compile(r"^(?P<frame>.+)_(?P<k>\d+)$")


def device_pose_files(scene: Path) -> list[tuple[Path, str, str]]:
    """(pose file, device, day/night) for each cross-device pose file of ``scene``."""
    pose_dir = scene / "pose"
    if not pose_dir.is_dir():
        return []
    found = []
    for path in sorted(pose_dir.iterdir()):
        match = DEVICE_POSES.match(path.name)
        if match and path.is_file():
            found.append((path, match["device"], match["condition"].lower()))
    return found


def device_conditions(scene: Path) -> set[str]:
    return {f"{device}-{cond}" for _, device, cond in device_pose_files(scene)}


def _crops_of(folder: Path, frame_name: str) -> list[Path]:
    """Crops ``<stem>_<k>.*`` of the frame file ``frame_name`` anywhere under ``folder``."""
    stem = Path(frame_name).stem
    parent = Path(frame_name).parent
    out = []
    for path in sorted(folder.rglob(f"{stem}_*")):
        match = CROP.match(path.stem)
        if not (match and match["frame"] == stem and is_image_file(path) and path.is_file()):
            continue
        if parent.parts and path.parent.parts[-len(parent.parts) :] != parent.parts:
            continue
        out.append(path)
    return out


def device_records(scene: Path, listed: dict[Path, str]) -> list[ImageRecord]:
    """The cross-device query records of ``scene``; ``listed`` (path -> where) is shared
    with the 360 records so an image listed twice is an error."""
    records: list[ImageRecord] = []
    finders: dict[str, ImageFinder] = {}
    for pose_file, device, condition in device_pose_files(scene):
        base = scene / f"query_{device}"
        finder = finders.setdefault(device, ImageFinder(scene, base))
        rel = pose_file.relative_to(scene.parent).as_posix()
        for number, name, (x, y, _z, qw, qx, qy, qz) in read_poses(pose_file, rel):
            where = f"{rel} line {number}"
            try:
                paths = [finder.find(name, condition, where)]
            except VPRBenchError:
                paths = _crops_of(base, name) if base.is_dir() else []
                if not paths:
                    raise
            for path in paths:
                sequence, _ = claim_image(
                    path, path.name, where, listed, finder, pose_file.name, condition
                )
                records.append(
                    ImageRecord(
                        id=path.relative_to(scene).as_posix(),
                        path=path,
                        sequence=f"{device}/{sequence}",
                        condition=f"{device}-{condition}",
                        role="query",
                        room="",
                        x=x,
                        y=y,
                        yaw=yaw_from_quaternion(qw, qx, qy, qz),
                        where=where,
                    )
                )
    return records
