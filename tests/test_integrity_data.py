"""Dataset input faults on real-layout trees (COLD, 360Loc): one line each, never a
silent wrong number."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.test_adapters import COLD_FILES, SIZE, cold_tree, loc360_tree, pose_line
from vprbench.data.cold import COLD, parse_name, set_key
from vprbench.data.loc360 import LOC360, read_poses
from vprbench.errors import VPRBenchError


def test_unreadable_room_folder_is_one_line(tmp_path, monkeypatch):
    root = cold_tree(tmp_path / "c")
    locked = root / "FR-A" / "TestNight" / "kitchen"
    real = Path.iterdir

    def iterdir(self):
        if self == locked:  # tests run as root, so chmod would not stop the read
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    with pytest.raises(VPRBenchError, match=rf"^{locked}: cannot read this room folder"):
        COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")


@pytest.mark.parametrize("bad", ["_x1e999_y1_a0", "_x1_y-1e400_a0", "_x1_y1_a1e999"])
def test_overflowing_coordinate_names_the_file(tmp_path, bad):
    files = {**COLD_FILES, "TestNight/kitchen": [f"n_2{bad}.jpeg"]}
    root = cold_tree(tmp_path / "c", files=files)
    with pytest.raises(VPRBenchError, match=r"n_2_x.*not a finite number"):
        COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")


def test_nan_coordinate_is_not_a_coordinate():
    assert parse_name(Path("a_xnan_y1_a0.png")) is None  # reported as "no coordinates"


@pytest.mark.parametrize("folder", ["Test Night", "test_night", "TEST-NIGHT", "TestNight "])
def test_set_folder_names_are_normalised(tmp_path, folder):
    files = {k.replace("TestNight", folder): v for k, v in COLD_FILES.items()}
    root = cold_tree(tmp_path / "c", files=files)
    places = COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")
    assert set(places.table["condition"]) == {"cloudy", "night", "sunny"}
    assert set_key(folder) == "testnight"


@pytest.mark.parametrize("folder", ["FR_A", "FRIBURGO_A"])
def test_cold_accepts_the_authors_environment_folders(tmp_path, folder):
    root = cold_tree(tmp_path / "c", env=folder)
    places = COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")
    assert len(places.table) == 12  # as from an FR-A folder
    assert COLD.describe_environment("FR-A", {"root": str(root)}).conditions == (
        "cloudy",
        "night",
        "sunny",
    )


def test_cold_reads_a_in_radians_by_default(tmp_path):
    root = cold_tree(tmp_path / "c")
    rad = COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache").table
    deg = COLD.load(
        "FR-A", {"root": str(root), "size": SIZE, "yaw_unit": "deg"}, tmp_path / "cache"
    ).table
    row = "TestSunny/kitchen/s_0_x3.3_y-2.1_a177.jpeg"
    assert rad.set_index("id").loc[row, "yaw"] == pytest.approx(math.degrees(177.0))
    assert deg.set_index("id").loc[row, "yaw"] == 177.0


def test_pose_file_with_a_byte_order_mark_works(tmp_path):
    root = loc360_tree(tmp_path / "l")
    poses = root / "atrium" / "pose" / "360_mapping_gt.txt"
    poses.write_bytes(b"\xef\xbb\xbf" + poses.read_bytes().split(b"\n", 1)[1])  # BOM first
    places = LOC360.load("atrium", {"root": str(root), "size": SIZE}, tmp_path / "cache")
    assert (places.table["role"] == "map").sum() == 3


@pytest.mark.parametrize(
    "line, got",
    [
        (pose_line("00000.jpg", 1, 2, 0) + " 7.5", "got 9"),  # an extra column
        ("00000.jpg 1 2 3 1 0 0", "got 7"),  # a missing one
        ("my image.jpg 1 2 3 1 0 0", "got 7"),  # a missing one after a name with a space
    ],
)
def test_pose_line_with_wrong_column_count_names_file_and_line(tmp_path, line, got):
    path = tmp_path / "poses.txt"
    path.write_text("# header\n" + line + "\n")
    with pytest.raises(VPRBenchError, match=rf"^pose.txt line 2: expected .* {got}: "):
        read_poses(path, "pose.txt")


def test_pose_with_overflowing_or_nan_value_names_file_and_line(tmp_path):
    for value in ("1e999", "nan", "-inf"):
        path = tmp_path / "poses.txt"
        path.write_text(f"00000.jpg {value} 2 3 1 0 0 0\n")
        with pytest.raises(VPRBenchError, match=r"^p.txt line 1: x is not a number"):
            read_poses(path, "p.txt")


def test_non_utf8_pose_file_is_one_line(tmp_path):
    path = tmp_path / "poses.txt"
    path.write_bytes(b"00000.jpg 1 2 3 1 0 0 0\n\xff\xfe\n")
    with pytest.raises(VPRBenchError, match=r"^p.txt: not UTF-8 text \(byte 24\)"):
        read_poses(path, "p.txt")


def test_query_room_absent_from_the_map_is_warned_and_counted():
    import pandas as pd

    from vprbench.execute import _rooms_absent_from_map

    map_rows = pd.DataFrame({"room": ["a", "a", "b"]})
    query_rows = pd.DataFrame({"room": ["a", "c", "c", "", "b", "d"]})
    assert _rooms_absent_from_map(map_rows, query_rows) == {"c": 2, "d": 1}
    assert _rooms_absent_from_map(map_rows, query_rows[query_rows["room"] != "c"]) == {"d": 1}


def test_damaged_image_cache_file_is_decoded_again(tmp_path):
    root = cold_tree(tmp_path / "c")
    params = {"root": str(root), "size": SIZE}
    first = COLD.load("FR-A", params, tmp_path / "cache")
    reference = first.load(first.table)
    files = sorted((tmp_path / "cache" / "images").rglob("*.npy"))
    assert files
    for path in files:  # flip one pixel byte in every cached image
        blob = bytearray(path.read_bytes())
        blob[-40] ^= 0xFF
        path.write_bytes(bytes(blob))
    again = COLD.load("FR-A", params, tmp_path / "cache")
    assert np.array_equal(again.load(again.table), reference)
