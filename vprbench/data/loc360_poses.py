"""360Loc's pose files, and finding the images they name, for the 360 and the cross-device
queries alike (:mod:`vprbench.data.loc360`, :mod:`vprbench.data.loc360_devices`).

A pose line is ``image_name x y z qw qx qy qz`` (:func:`read_poses`); the heading comes
from the quaternion (:func:`yaw_from_quaternion`); an :class:`ImageFinder` finds the file
a line names, and :func:`claim_image` records it (an image listed twice is an error).
The conventions are in :mod:`vprbench.data.loc360`'s docstring.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from vprbench.data.params import is_image_file
from vprbench.errors import VPRBenchError

__all__ = [
    "EXPECTED_LINE",
    "POSE_FIELDS",
    "ImageFinder",
    "claim_image",
    "condition_of",
    "read_poses",
    "yaw_from_quaternion",
]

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


class ImageFinder:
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


def claim_image(
    path: Path,
    shown: str,
    where: str,
    listed: dict[Path, str],
    finder: ImageFinder,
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
