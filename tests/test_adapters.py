"""The real-dataset adapters (cold, 360loc, folder) on small trees in their exact layouts."""

from __future__ import annotations

import contextlib
import logging
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from vprbench.data import ADAPTERS
from vprbench.data.cold import COLD, parse_name
from vprbench.data.folder import FOLDER
from vprbench.data.images import ImageReader
from vprbench.data.loc360 import LOC360, yaw_from_quaternion
from vprbench.data.unwrap import unwrap_omni
from vprbench.errors import ProtocolError, RegistryError, VPRBenchError
from vprbench.matrix import resolve_setting
from vprbench.runlog import configure_console, log
from vprbench.validate import parse_protocol
from vprbench.world import get_world
from vprbench.world.export import write_cold_layout


@contextlib.contextmanager
def logged_warning(pattern: str):
    """The block logs a warning matching ``pattern`` on the vprbench logger."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]
    log.addHandler(handler)
    try:
        yield records
    finally:
        log.removeHandler(handler)
    assert any(re.search(pattern, r.getMessage()) for r in records), [
        r.getMessage() for r in records
    ]


SIZE = [8, 32]


def write_image(path: Path, seed: int = 0, shape: tuple[int, int] = (24, 96)) -> Path:
    """A small colourful image (BGR on disk); the same seed gives the same pixels."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image)
    return path


def truncate(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def protocol(adapter: str, environment: str, params: dict, **extra) -> dict:
    return {
        "name": "t",
        "dataset": {"adapter": adapter, "environment": environment, "params": params},
        "map": {"conditions": [extra.pop("map_condition", "cloudy")]},
        "queries": {"conditions": [extra.pop("query_condition", "night")]},
        "describers": ["raw"],
        **extra,
    }


# ----------------------------------------------------------------------------- COLD

COLD_FILES = {
    "Train/corridor": [
        "t1_rlp_0_x-1.234_y5.6_a-90.5.jpeg",
        "t1_rlp_1_x-0.5_y5.75_a-88.0.jpg",
        "t1_rlp_2_x0.25_y6_a0.png",
    ],
    "Train/kitchen": ["t1_rlp_7_x3.5_y-2.25_a179.99.jpeg", "t1_rlp_8_x4_y-2.5_a1e1.jpeg"],
    "RepImages/corridor": ["t1_rlp_1_x-0.5_y5.75_a-88.0.jpeg"],
    "RepImages/kitchen": ["rep_x3.9_y-2.4_a5.png"],
    "Validation/kitchen": ["v_0_x3.6_y-2.3_a12.5.jpeg"],
    "TestCloudy/corridor": ["c_0_x-1.2_y5.5_a-91.jpeg"],
    "TestNight/corridor": ["n_0_x-1.1_y5.4_a-92.png", "n_1_x-0.4_y5.7_a-87.jpg"],
    "TestNight/kitchen": ["n_2_x3.4_y-2.2_a178.jpeg"],
    "TestSunny/kitchen": ["s_0_x3.3_y-2.1_a177.jpeg"],
}


def cold_tree(root: Path, env: str = "FR-A", files: dict | None = None) -> Path:
    for n, (folder, names) in enumerate((files or COLD_FILES).items()):
        for k, name in enumerate(names):
            write_image(root / env / folder / name, seed=10 * n + k)
    return root


def test_parse_name_reads_signed_and_exponent_coordinates():
    assert parse_name(Path("t1_rlp_0_x-1.234_y5.6_a-90.5.jpeg")) == (-1.234, 5.6, -90.5)
    assert parse_name(Path("a_b_x1e-2_y+3_a.5.png")) == (0.01, 3.0, 0.5)
    assert parse_name(Path("img00001_x1.000_y2.000.png")) is None


def test_cold_reads_the_prepared_layout(tmp_path):
    root = cold_tree(tmp_path / "cold")
    params = {"root": str(root), "size": SIZE}
    info = COLD.describe_environment("FR-A", params)
    assert info.conditions == ("cloudy", "night", "sunny") and info.has_rooms
    places = COLD.load("FR-A", params, tmp_path / "cache")
    t = places.table.set_index("id")
    counts = places.table.groupby(["role", "condition"]).size().to_dict()
    assert counts == {
        ("map", "cloudy"): 5,
        ("representative", "cloudy"): 1,
        ("validation", "cloudy"): 1,
        ("query", "cloudy"): 1,
        ("query", "night"): 3,
        ("query", "sunny"): 1,
    }
    row = t.loc["Train/corridor/t1_rlp_0_x-1.234_y5.6_a-90.5.jpeg"]
    # _a is in radians (COLD's unit); the yaw column is in degrees
    assert (row.x, row.y, row.yaw, row.room, row.sequence) == (
        -1.234,
        5.6,
        np.degrees(-90.5),
        "corridor",
        "Train",
    )
    assert t.loc["Train/kitchen/t1_rlp_8_x4_y-2.5_a1e1.jpeg", "yaw"] == np.degrees(10.0)
    assert set(t.loc[t["sequence"] == "TestNight", "room"]) == {"corridor", "kitchen"}
    # the corridor representative is a Train image (same name, other extension); the
    # kitchen one is not in Train, so it is a row of its own
    assert places.meta["representatives"] == {
        "corridor": "Train/corridor/t1_rlp_1_x-0.5_y5.75_a-88.0.jpg",
        "kitchen": "RepImages/kitchen/rep_x3.9_y-2.4_a5.png",
    }
    assert places.meta["skipped_images"] == []
    images = places.load(places.table.iloc[:3])
    assert images.shape == (3, *SIZE, 3) and images.dtype == np.uint8


def test_cold_returns_rgb_resized_with_inter_area(tmp_path):
    path = tmp_path / "c" / "E" / "Train" / "none" / "a_x0_y0_a0.png"
    path.parent.mkdir(parents=True)
    bgr = np.zeros((16, 64, 3), np.uint8)
    bgr[..., 2] = 200  # red in BGR
    bgr[:, :32, 1] = 100
    cv2.imwrite(str(path), bgr)
    places = COLD.load("E", {"root": str(tmp_path / "c"), "size": [4, 16]}, tmp_path / "cache")
    image = places.load(places.table)[0]
    expected = cv2.resize(bgr[..., ::-1], (16, 4), interpolation=cv2.INTER_AREA)
    assert np.array_equal(image, expected)
    assert image[0, 0].tolist() == [200, 100, 0]
    assert not places.info.has_rooms and places.table["room"].tolist() == [""]


def test_cold_conditions_come_from_the_folders(tmp_path):
    files = {"Train/office": ["a_x0_y0_a0.jpeg"], "TestSunny/office": ["b_x0_y0_a0.jpeg"]}
    root = cold_tree(tmp_path, "FR-B", files)
    cold_tree(tmp_path, "my-building", {**files, "TestFoggy/office": ["c_x1_y1_a1.png"]})
    assert COLD.describe_environment("FR-B", {"root": str(root)}).conditions == ("cloudy", "sunny")
    info = COLD.describe_environment("my-building", {"root": str(root)})
    assert info.conditions == ("cloudy", "sunny", "foggy")


def test_cold_missing_root_is_a_protocol_error_before_any_work(monkeypatch):
    monkeypatch.delenv("VPRBENCH_COLD_ROOT", raising=False)
    raw = protocol("cold", "FR-A", {"root": "/nope"})
    with pytest.raises(ProtocolError) as exc:
        parse_protocol(raw)
    message = str(exc.value)
    assert "dataset.params: root:" in message
    assert "/nope/FR-A" in message  # the path looked for
    assert "--set dataset.params.root=" in message and "VPRBENCH_COLD_ROOT" in message
    raw["dataset"]["params"] = {}
    with pytest.raises(ProtocolError, match=r"no COLD root given.*VPRBENCH_COLD_ROOT"):
        parse_protocol(raw)


def test_cold_root_from_the_environment_variable(tmp_path, monkeypatch):
    root = cold_tree(tmp_path / "cold")
    monkeypatch.setenv("VPRBENCH_COLD_ROOT", str(root))
    parsed = parse_protocol(protocol("cold", "FR-A", {"size": SIZE}))
    assert parsed.dataset.adapter == "cold"
    places = COLD.load("FR-A", {"size": SIZE}, tmp_path / "cache")
    assert len(places.table) == 12
    monkeypatch.setenv("VPRBENCH_COLD_ROOT", str(tmp_path / "elsewhere"))
    with pytest.raises(ProtocolError, match="from environment variable VPRBENCH_COLD_ROOT"):
        parse_protocol(protocol("cold", "FR-A", {}))


def test_cold_missing_environment_folder_names_the_path(tmp_path):
    root = cold_tree(tmp_path / "cold")
    with pytest.raises(ProtocolError) as exc:
        parse_protocol(protocol("cold", "FR-X", {"root": str(root)}))
    message = str(exc.value)
    assert "dataset.environment:" in message and str(root / "FR-X") in message
    assert "did you mean 'FR-A'?" in message and "dataset.params.root" in message
    (root / "empty").mkdir()
    with pytest.raises(ProtocolError, match="has no Train folder"):
        COLD.describe_environment("empty", {"root": str(root)})


def test_cold_protocol_condition_check_uses_the_folders(tmp_path):
    files = {"Train/office": ["a_x0_y0_a0.jpeg"], "TestSunny/office": ["b_x0_y0_a0.jpeg"]}
    root = cold_tree(tmp_path, "FR-B", files)
    with pytest.raises(ProtocolError, match=r"has no condition 'night'.*cloudy, sunny"):
        parse_protocol(protocol("cold", "FR-B", {"root": str(root)}))


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"roott": "/x"}, r"^roott: unknown parameter; did you mean 'root'\?"),
        ({"size": [0, 10]}, r"^size\.0: "),
        ({"on_bad_image": "ignore"}, r"^on_bad_image: "),
        ({"unwrap": {"centre": [1, 2], "radii": [1, 2]}}, r"did you mean 'center'"),
        ({"unwrap": {"center": [1, 2], "radii": [5, 2]}}, r"^unwrap: .*r_inner < r_outer"),
    ],
)
def test_cold_bad_params(tmp_path, params, match):
    with pytest.raises(ProtocolError, match=match):
        COLD.describe_environment("FR-A", {"root": str(tmp_path), **params})


def test_cold_file_name_without_coordinates(tmp_path):
    root = cold_tree(tmp_path, files={"Train/office": ["a_x0_y0_a0.jpeg", "frame_0001.jpeg"]})
    with pytest.raises(VPRBenchError, match=r"frame_0001\.jpeg: file name has no coordinates"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")


def test_cold_room_folder_without_map_images(tmp_path):
    root = cold_tree(tmp_path, files={"Train/office": ["a_x0_y0_a0.jpeg"]})
    (root / "FR-A" / "Train" / "storage").mkdir()
    (root / "FR-A" / "Train" / "storage" / "notes.txt").write_text("x")
    with pytest.raises(VPRBenchError, match=r"Train/storage: room folder has no map images"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")


@pytest.mark.parametrize(
    "files",
    [
        {"Train/office": ["a_x0_y0_a0.jpeg"], "Train/lab": ["a_x0_y0_a0.jpeg"]},
        {"Train/office": ["a_x0_y0_a0.jpeg", "a_x0_y0_a0.png"]},
    ],
)
def test_cold_image_listed_twice(tmp_path, files):
    root = cold_tree(tmp_path, files=files)
    with pytest.raises(VPRBenchError, match=r"a_x0_y0_a0\.\w+: image listed twice in Train"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")


def test_cold_representatives_must_be_one_per_known_room(tmp_path):
    files = {"Train/office": ["a_x0_y0_a0.jpeg"], "RepImages/office": ["r_x0_y1_a0.jpeg"] * 1}
    root = cold_tree(tmp_path, files={**files, "RepImages/lab": ["r_x5_y5_a0.jpeg"]})
    with pytest.raises(VPRBenchError, match=r"RepImages/lab: room 'lab' has no map images"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")
    root = cold_tree(tmp_path / "2", files={**files, "RepImages/office": ["p_x0_y0_a0.png"]})
    write_image(root / "FR-A" / "RepImages" / "office" / "q_x0_y2_a0.png")
    with pytest.raises(VPRBenchError, match="2 representative images; expected one per room"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")


def test_cold_set_without_images_and_duplicate_set_folders(tmp_path):
    (tmp_path / "FR-A" / "Train").mkdir(parents=True)
    cold_tree(tmp_path, files={"TestNight/office": ["a_x0_y0_a0.jpeg"]})
    with pytest.raises(VPRBenchError, match=r"FR-A/Train: no map images"):
        COLD.load("FR-A", {"root": str(tmp_path)}, tmp_path / "cache")
    (tmp_path / "FR-A" / "train").mkdir()
    with pytest.raises(ProtocolError, match="two folders for one set: Train and train"):
        COLD.describe_environment("FR-A", {"root": str(tmp_path)})


def test_cold_unwrap_error_names_the_file(tmp_path):
    root = cold_tree(tmp_path, files={"Train/office": ["a_x0_y0_a0.png"]})
    params = {"root": str(root), "unwrap": {"center": [500, 10], "radii": [5, 20]}}
    places = COLD.load("FR-A", params, tmp_path / "cache")
    with pytest.raises(VPRBenchError, match=r"a_x0_y0_a0\.png: unwrap: centre \(500, 10\)"):
        places.load(places.table)


def test_cold_unreadable_image_is_an_error_naming_the_file(tmp_path):
    root = cold_tree(tmp_path / "c")
    bad = root / "FR-A" / "TestNight" / "kitchen" / "n_2_x3.4_y-2.2_a178.jpeg"
    bad.write_text("not an image")
    with pytest.raises(VPRBenchError, match=re.escape(str(bad)) + ".*on_bad_image=skip"):
        COLD.load("FR-A", {"root": str(root)}, tmp_path / "cache")


def test_cold_skips_unreadable_images_and_lists_them(tmp_path, capsys):
    root = cold_tree(tmp_path / "c")
    bad = root / "FR-A" / "TestNight" / "kitchen" / "n_2_x3.4_y-2.2_a178.jpeg"
    bad.write_bytes(b"")
    params = {"root": str(root), "on_bad_image": "skip", "size": SIZE}
    console = configure_console(-1)  # as the CLI's -q: warnings still show
    capsys.readouterr()
    try:
        places = COLD.load("FR-A", params, tmp_path / "cache")
    finally:
        log.removeHandler(console)  # it writes to this test's captured stderr
    (line,) = capsys.readouterr().err.splitlines()  # one line, on the console
    assert "skipped 1 unreadable image(s): n_2_x3.4_y-2.2_a178.jpeg" in line
    assert line.startswith("vprbench: warning:") and "empty file" in line
    assert len(places.table) == 11
    assert places.meta["skipped_images"] == [
        {
            "id": "TestNight/kitchen/n_2_x3.4_y-2.2_a178.jpeg",
            "path": str(bad),
            "reason": "empty file",
        }
    ]
    assert places.load(places.table).shape == (11, *SIZE, 3)


def damage_middle(path: Path) -> Path:
    """Zero the middle third of a file: its header and its end chunk stay intact."""
    data = bytearray(path.read_bytes())
    third = len(data) // 3
    data[third : 2 * third] = bytes(third)
    path.write_bytes(bytes(data))
    return path


def test_a_truncated_png_is_found_before_anything_is_loaded(tmp_path):
    root = cold_tree(tmp_path / "c")
    bad = truncate(root / "FR-A" / "Train" / "corridor" / "t1_rlp_2_x0.25_y6_a0.png")
    with pytest.raises(
        VPRBenchError, match=re.escape(str(bad)) + r" \(listed in .*\): truncated PNG"
    ):
        COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")
    assert not (tmp_path / "cache" / "images").exists()  # nothing decoded or cached
    params = {"root": str(root), "on_bad_image": "skip", "size": SIZE}
    places = COLD.load("FR-A", params, tmp_path / "cache")
    assert [s["path"] for s in places.meta["skipped_images"]] == [str(bad)]


def test_a_frame_of_another_shape_is_refused_naming_it(tmp_path):
    root = cold_tree(tmp_path / "c")
    odd = root / "FR-A" / "Train" / "corridor" / "t1_rlp_2_x0.25_y6_a0.png"
    height, width = cv2.imread(str(odd)).shape[:2]
    cv2.imwrite(str(odd), np.zeros((width, width * 4 // 3, 3), np.uint8))  # 4:3, not w:h
    with pytest.raises(VPRBenchError, match=re.escape(str(odd)) + r" \(.*\): its frame is \d+x\d+"):
        COLD.load("FR-A", {"root": str(root), "size": SIZE}, tmp_path / "cache")
    params = {"root": str(root), "on_bad_image": "skip", "size": SIZE}
    places = COLD.load("FR-A", params, tmp_path / "cache")
    (skipped,) = places.meta["skipped_images"]
    assert skipped["path"] == str(odd) and f"e.g. {width}x{height}" in skipped["reason"]


def test_damaged_png_data_header_check_then_full_check(tmp_path):
    root = cold_tree(tmp_path / "c")
    bad = damage_middle(root / "FR-A" / "Train" / "corridor" / "t1_rlp_2_x0.25_y6_a0.png")
    params = {"root": str(root), "on_bad_image": "skip", "size": SIZE}
    places = COLD.load("FR-A", params, tmp_path / "cache")  # its header and end look fine
    assert places.meta["skipped_images"] == []
    with pytest.raises(VPRBenchError, match=re.escape(str(bad)) + ".*check=full"):
        places.load(places.table)
    places = COLD.load("FR-A", {**params, "check": "full"}, tmp_path / "cache")
    assert [s["path"] for s in places.meta["skipped_images"]] == [str(bad)]
    assert "decode" in places.meta["skipped_images"][0]["reason"]
    with pytest.raises(VPRBenchError, match=re.escape(str(bad)) + ".*decode"):
        COLD.load("FR-A", {**params, "check": "full", "on_bad_image": "error"}, tmp_path / "x")


def test_fingerprint_changes_with_files_and_size(tmp_path):
    root = cold_tree(tmp_path / "c")
    params = {"root": str(root), "size": SIZE}
    first = COLD.load("FR-A", params, tmp_path / "cache").fingerprint
    assert COLD.load("FR-A", params, tmp_path / "cache").fingerprint == first
    assert COLD.load("FR-A", {**params, "size": [8, 16]}, tmp_path / "cache").fingerprint != first
    write_image(root / "FR-A" / "TestNight" / "kitchen" / "n_2_x3.4_y-2.2_a178.jpeg", seed=99)
    assert COLD.load("FR-A", params, tmp_path / "cache").fingerprint != first


# ----------------------------------------------------------------------------- unwrap


def omni_image(size: int = 201, sectors: int = 8, rings: tuple[float, ...] = (20, 50, 90)):
    """An omni test card: colour channel 0 = 30 * sector index, channel 1 = 100 * ring index."""
    c = size // 2
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    r = np.hypot(xx - c, yy - c)
    theta = np.degrees(np.arctan2(yy - c, xx - c)) % 360
    image = np.zeros((size, size, 3), np.uint8)
    inside = (r >= rings[0]) & (r < rings[-1])
    sector = (theta // (360 / sectors)).astype(int)
    ring = np.searchsorted(rings, r, side="right") - 1
    image[..., 0] = np.where(inside, 30 * (sector + 1), 0)
    image[..., 1] = np.where(inside, 100 * (ring + 1), 0)
    return image, (c, c)


def test_unwrap_maps_sectors_to_columns_and_rings_to_rows():
    image, center = omni_image()
    pano = unwrap_omni(image, center, 20, 90, (28, 64))
    assert pano.shape == (28, 64, 3)
    # column j looks at angle 360 (j + 0.5) / 64: sector j // 8; away from sector edges
    for j in range(64):
        if j % 8 not in (0, 7):
            assert np.all(pano[2:-2, j, 0] == 30 * (j // 8 + 1)), j
    # rows: outer ring (r 90..50: 40 / 70 of 28 rows) on top, inner ring (50..20) below
    assert np.all(pano[1:15, 4::8, 1] == 200) and np.all(pano[17:-1, 4::8, 1] == 100)
    below = unwrap_omni(image, center, 20, 90, (28, 64), outer_at_top=False)
    assert np.array_equal(below, pano[::-1])
    # flip reverses the direction; start_angle rotates the panorama
    flipped = unwrap_omni(image, center, 20, 90, (28, 64), flip=True, start_angle=360)
    rotated = unwrap_omni(image, center, 20, 90, (28, 64), start_angle=90)
    for j in range(64):
        if j % 8 not in (0, 7):
            assert np.all(flipped[2:-2, j, 0] == 30 * ((63 - j) // 8 + 1)), j
            assert np.all(rotated[2:-2, j, 0] == 30 * ((j + 16) // 8 % 8 + 1)), j
    with pytest.raises(VPRBenchError, match="outside the 201x201 image"):
        unwrap_omni(image, (300, 10), 20, 90, (28, 64))


def test_cold_unwraps_raw_omni_images_with_a_cache(tmp_path):
    image, center = omni_image()
    for name in ("a_x0_y0_a0.png", "b_x1_y0_a0.png"):
        path = tmp_path / "raw" / "FR-A" / "Train" / "office" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), image[..., ::-1])
    unwrap = {"center": list(center), "radii": [20, 90]}
    params = {"root": str(tmp_path / "raw"), "size": [28, 64], "unwrap": unwrap}
    places = COLD.load("FR-A", params, tmp_path / "cache")
    panos = places.load(places.table)
    assert np.array_equal(panos[0], unwrap_omni(image, center, 20, 90, (28, 64)))
    cached = sorted((tmp_path / "cache" / "images").rglob("*.npy"))
    assert len(cached) == 2
    places.load(places.table)  # served from the cache: nothing new
    assert len(sorted((tmp_path / "cache" / "images").rglob("*.npy"))) == 2
    other = COLD.load("FR-A", {**params, "unwrap": {**unwrap, "flip": True}}, tmp_path / "cache")
    assert other.fingerprint != places.fingerprint
    other.load(other.table)
    assert len(sorted((tmp_path / "cache" / "images").rglob("*.npy"))) == 4


def test_image_cache_is_keyed_by_mtime(tmp_path):
    path = write_image(tmp_path / "a.png", seed=1)
    reader = ImageReader((8, 32), tmp_path / "cache")
    first = reader.read(path)
    write_image(path, seed=2)
    second = reader.read(path)
    assert not np.array_equal(first, second)
    assert np.array_equal(second, ImageReader((8, 32)).read(path))


# ----------------------------------------------------------------------------- synthetic round trip


@pytest.mark.parametrize(
    ("environment", "params", "map_condition"),
    [
        ("synth-office-a", {"map_spacing": 2.5, "query_spacing": 3.0}, "cloudy"),
        ("synth-courtyard", {"map_spacing": 4.0, "query_spacing": 5.0}, "day"),
    ],
)
@pytest.mark.slow
def test_rendered_world_reads_back_through_cold(tmp_path, environment, params, map_condition):
    fast = {"height": 16, "width": 64, "texel_size": 0.2, "dynamic_objects": 0.0}
    world = get_world(environment, {**fast, **params})
    write_cold_layout(world, tmp_path / "render" / environment)
    places = COLD.load(
        environment,
        {"root": str(tmp_path / "render"), "size": [16, 64], "map_condition": map_condition},
        tmp_path / "cache",
    )
    written = world.records()
    read = places.table
    assert len(read) == len(written)

    def key(t: pd.DataFrame) -> list[tuple]:
        return sorted(
            zip(
                t["role"],
                t["condition"],
                t["room"],
                [float(f"{v:.3f}") for v in t["x"]],
                [float(f"{v:.3f}") for v in t["y"]],
                [float(f"{v:.2f}") for v in t["yaw"]],
                strict=True,
            )
        )

    assert key(read) == key(written)
    assert places.info.conditions == world.spec.conditions
    assert places.info.has_rooms == world.spec.has_rooms
    # pixels survive too (PNG, same size): match files to world keys by set and index
    for row in read.iloc[:: max(1, len(read) // 5)].itertuples():
        index = int(re.match(r"img(\d+)_", Path(row.id).name)[1])
        sequence = {"map": "map", "validation": "validation"}.get(
            row.role, f"query-{row.condition}"
        )
        expected = world.render(f"{world.name}/{sequence}/{index:05d}")
        assert np.array_equal(places.load(read.loc[[row.Index]])[0], expected)
    mode = "hierarchical" if world.spec.has_rooms else "global"
    parse_protocol(
        protocol(
            "cold",
            environment,
            {"root": str(tmp_path / "render"), "map_condition": map_condition},
            map_condition=map_condition,
            query_condition="night",
            localization={"mode": mode},
        )
    )


# ----------------------------------------------------------------------------- 360Loc


def quaternion_for_heading(theta: float) -> tuple[float, float, float, float]:
    """(qw, qx, qy, qz) of a camera-to-world rotation whose z axis points at ``theta`` deg
    in the world x-y plane, camera y (down) along world -z."""
    t = math.radians(theta)
    forward = np.array([math.cos(t), math.sin(t), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, forward)
    m = np.stack([right, down, forward], axis=1)
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2
    y = math.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2
    z = math.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2
    x = math.copysign(x, m[2, 1] - m[1, 2])
    y = math.copysign(y, m[0, 2] - m[2, 0])
    z = math.copysign(z, m[1, 0] - m[0, 1])
    return w, x, y, z


def pose_line(name: str, x: float, y: float, heading: float, z: float = 1.5) -> str:
    qw, qx, qy, qz = quaternion_for_heading(heading)
    return f"{name} {x} {y} {z} {qw:.9f} {qx:.9f} {qy:.9f} {qz:.9f}"


def loc360_tree(root: Path, scene: str = "atrium") -> Path:
    s = root / scene
    for k in range(3):
        write_image(s / "mapping" / "daytime_360_0" / "image" / f"{k:05d}.jpg", seed=k)
    write_image(s / "query_360" / "daytime_360_1" / "image" / "00000.jpg", seed=10)
    write_image(s / "query_360" / "daytime_360_1" / "image" / "00001.png", seed=11)
    write_image(s / "query_360" / "nighttime_360_0" / "image" / "00000.jpg", seed=12)
    (s / "pose").mkdir(parents=True)
    (s / "pose" / "360_mapping_gt.txt").write_text(
        "# image_name x y z qw qx qy qz\n"
        + pose_line("00000.jpg", 1.0, 2.0, 0.0)
        + "\n"
        + pose_line("image/00001.jpg", -3.5, 4.25, 90.0)
        + "\n\n"
        + pose_line("mapping/daytime_360_0/image/00002.jpg", 10.0, -20.0, -135.0)
        + "\n"
    )
    (s / "pose" / "query_gt_360_day.txt").write_text(
        pose_line("daytime_360_1/image/00000.jpg", 1.1, 2.1, 10.0)
        + "\n"
        + pose_line("00001.png", 1.2, 2.2, 20.0)
        + "\n"
    )
    (s / "pose" / "query_gt_360_night.txt").write_text(pose_line("00000.jpg", 0.9, 1.9, 30.0))
    return root


def test_yaw_from_quaternion_is_the_heading_of_the_viewing_axis():
    for heading in (0.0, 45.0, 90.0, 179.0, -90.0, -30.0):
        assert yaw_from_quaternion(*quaternion_for_heading(heading)) == pytest.approx(heading)


def test_360loc_reads_poses_and_images(tmp_path):
    root = loc360_tree(tmp_path / "360Loc")
    params = {"root": str(root), "size": SIZE}
    info = LOC360.describe_environment("atrium", params)
    assert info.conditions == ("day", "night") and not info.has_rooms
    places = LOC360.load("atrium", params, tmp_path / "cache")
    t = places.table.set_index("id")
    assert places.table.groupby(["role", "condition"]).size().to_dict() == {
        ("map", "day"): 3,
        ("query", "day"): 2,
        ("query", "night"): 1,
    }
    row = t.loc["mapping/daytime_360_0/image/00001.jpg"]
    assert (row.x, row.y, row.sequence, row.room) == (-3.5, 4.25, "daytime_360_0", "")
    assert row.yaw == pytest.approx(90.0)
    assert t.loc["mapping/daytime_360_0/image/00002.jpg", "yaw"] == pytest.approx(-135.0)
    night = t.loc["query_360/nighttime_360_0/image/00000.jpg"]
    assert (night.sequence, night.condition) == ("nighttime_360_0", "night")
    assert night.yaw == pytest.approx(30.0)
    assert t.loc["query_360/daytime_360_1/image/00001.png", "sequence"] == "daytime_360_1"
    assert places.meta["default_d"] == 10.0
    assert places.load(places.table).shape == (6, *SIZE, 3)


def test_360loc_default_d_for_concourse_and_global_mode(tmp_path, monkeypatch):
    root = loc360_tree(tmp_path, "concourse")
    monkeypatch.setenv("VPRBENCH_360LOC_ROOT", str(root))
    assert LOC360.load("concourse", {}, tmp_path / "cache").meta["default_d"] == 5.0
    raw = protocol("360loc", "concourse", {}, map_condition="day")
    # By default (mode auto, d omitted) a room-less scene runs single-step at the paper's d.
    setting = resolve_setting(parse_protocol(raw), "concourse")
    assert (setting.mode, setting.d) == ("global", 5.0)
    with pytest.raises(ProtocolError, match=r"needs rooms.*use mode: global"):
        parse_protocol({**raw, "localization": {"mode": "hierarchical"}})
    explicit = parse_protocol({**raw, "localization": {"mode": "global", "d": 7.5}})
    assert resolve_setting(explicit, "concourse").d == 7.5


def test_360loc_missing_root_and_scene(tmp_path, monkeypatch):
    monkeypatch.delenv("VPRBENCH_360LOC_ROOT", raising=False)
    with pytest.raises(ProtocolError, match=r"no 360Loc root given.*VPRBENCH_360LOC_ROOT"):
        parse_protocol(protocol("360loc", "hall", {}, map_condition="day"))
    root = loc360_tree(tmp_path)
    with pytest.raises(ProtocolError, match=r"dataset.environment: .*did you mean 'atrium'"):
        parse_protocol(protocol("360loc", "atrim", {"root": str(root)}, map_condition="day"))
    (root / "hall").mkdir()
    with pytest.raises(ProtocolError, match=r"360_mapping_gt\.txt not found"):
        LOC360.describe_environment("hall", {"root": str(root)})


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("00000.jpg 1 2 3 1 0 0", r"atrium/pose/360_mapping_gt.txt line 2: expected .*got 7"),
        ("00000.jpg 1 two 3 1 0 0 0", r"line 2: y is not a number \('two'\)"),
        ("00000.jpg 1 2 3 0 0 0 0", r"line 2: the quaternion .* is zero"),
        ("missing.jpg 1 2 3 1 0 0 0", r"line 2: image 'missing.jpg' not found.*atrium/mapping"),
        ("00001.jpg 1 2 3 1 0 0 0", r"line 2: image '00001.jpg' is listed twice \(first on "),
    ],
)
def test_360loc_bad_map_pose_lines(tmp_path, line, match):
    root = loc360_tree(tmp_path)
    (root / "atrium" / "pose" / "360_mapping_gt.txt").write_text(
        pose_line("00001.jpg", 0, 0, 0) + "\n" + line + "\n"
    )
    with pytest.raises(VPRBenchError, match=match):
        LOC360.load("atrium", {"root": str(root)}, tmp_path / "cache")


def test_360loc_query_in_a_sequence_of_the_other_condition(tmp_path):
    root = loc360_tree(tmp_path)
    (root / "atrium" / "pose" / "query_gt_360_day.txt").write_text(
        pose_line("nighttime_360_0/image/00000.jpg", 0, 0, 0)
    )
    (root / "atrium" / "pose" / "query_gt_360_night.txt").unlink()
    with pytest.raises(VPRBenchError, match=r"sequence 'nighttime_360_0' \(night\).*day queries"):
        LOC360.load("atrium", {"root": str(root)}, tmp_path / "cache")


def test_360loc_ambiguous_name(tmp_path):
    root = loc360_tree(tmp_path)
    write_image(root / "atrium" / "mapping" / "daytime_360_5" / "image" / "00000.jpg")
    with pytest.raises(VPRBenchError, match=r"line 2: image '00000.jpg' is ambiguous: 2 files"):
        LOC360.load("atrium", {"root": str(root)}, tmp_path / "cache")


def test_360loc_unreadable_image_skip(tmp_path):
    root = loc360_tree(tmp_path)
    bad = root / "atrium" / "query_360" / "daytime_360_1" / "image" / "00001.png"
    bad.write_text("garbage")
    with pytest.raises(VPRBenchError, match=r"00001\.png \(listed in atrium/pose/query_gt_360_day"):
        LOC360.load("atrium", {"root": str(root)}, tmp_path / "cache")
    with logged_warning("skipped 1 unreadable image"):
        places = LOC360.load("atrium", {"root": str(root), "on_bad_image": "skip"}, tmp_path)
    assert [s["id"] for s in places.meta["skipped_images"]] == [
        "query_360/daytime_360_1/image/00001.png"
    ]
    assert len(places.table) == 5


# ----------------------------------------------------------------------------- folder


def folder_tree(root: Path, manifest: str | None = None) -> Path:
    write_image(root / "map" / "0001.jpg", seed=1)
    write_image(root / "map" / "0002.png", seed=2)
    write_image(root / "q" / "night" / "0001.jpeg", seed=3)
    root.joinpath("manifest.csv").write_text(
        manifest
        or "path,x,y,room,condition,role,sequence,yaw,notes\n"
        "map/0001.jpg,0.0,1.5,kitchen,cloudy,map,,90,first\n"
        "map/0002.png,-2.5,1e1,hall,cloudy,map,run-1,,\n"
        "q/night/0001.jpeg,0.25,1.25,kitchen,night,query,,-45.5,\n"
    )
    return root


def test_folder_reads_the_manifest(tmp_path):
    root = folder_tree(tmp_path / "mine")
    params = {"root": str(root), "size": SIZE}
    info = FOLDER.describe_environment("mine", params)
    assert info.conditions == ("cloudy", "night") and info.has_rooms
    places = FOLDER.load("mine", params, tmp_path / "cache")
    t = places.table.set_index("id")
    assert list(t.index) == ["map/0001.jpg", "map/0002.png", "q/night/0001.jpeg"]
    assert t["x"].tolist() == [0.0, -2.5, 0.25] and t["y"].tolist() == [1.5, 10.0, 1.25]
    assert t["room"].tolist() == ["kitchen", "hall", "kitchen"]
    assert t["role"].tolist() == ["map", "map", "query"]
    assert t["sequence"].tolist() == ["map-cloudy", "run-1", "query-night"]
    assert t.loc["map/0001.jpg", "yaw"] == 90.0 and math.isnan(t.loc["map/0002.png", "yaw"])
    assert places.meta["ignored_columns"] == ["notes"]
    assert places.load(places.table).shape == (3, *SIZE, 3)
    parse_protocol(protocol("folder", "mine", params))


def test_folder_minimal_manifest_and_environment_param(tmp_path):
    root = folder_tree(tmp_path / "d", "path,x,y\nmap/0001.jpg,1,2\nmap/0002.png,3,4\n")
    params = {"root": str(root), "environment": "lab"}
    info = FOLDER.describe_environment("lab", params)
    assert info.conditions == ("default",) and not info.has_rooms
    table = FOLDER.load("lab", params, tmp_path / "cache").table
    assert table["role"].tolist() == ["map", "map"] and set(table["environment"]) == {"lab"}
    with pytest.raises(ProtocolError, match=r"dataset.environment: .*named 'lab'.*not 'd'"):
        parse_protocol(protocol("folder", "d", params))
    with pytest.raises(ProtocolError, match=r"dataset.params: root: no folder dataset root"):
        parse_protocol(protocol("folder", "d", {}))


@pytest.mark.parametrize(
    ("manifest", "match"),
    [
        ("path,x\nmap/0001.jpg,1\n", r"manifest.csv: missing column\(s\) y"),
        ("path,x,y\nmap/0001.jpg,1,2\nmap/0002.png,east,2\n", r"line 3: x 'east' is not a number"),
        ("path,x,y\nmap/0001.jpg,1,\n", r"line 2: y '' is not a number"),
        ("path,x,y\nmap/0001.jpg,1,2\n./map/0001.jpg,1,2\n", r"line 3: .*listed twice.*line 2"),
        (
            "path,x,y,role\nmap/0001.jpg,1,2,querry\n",
            r"line 2: role 'querry'.*did you mean 'query'",
        ),
        ("path,x,y,condtion\nmap/0001.jpg,1,2,night\n", r"unknown column 'condtion'.*'condition'"),
        ("path,x,y,room\nmap/0001.jpg,1,2,a\nmap/0002.png,1,2,\n", r"line 3: some map images"),
        ("path,x,y\nmap/0001.jpg,1,2,3\n", r"line 2: 4 fields, the header has 3"),
        ("", r"empty file"),
        ("path,x,y\n", r"no images listed"),
    ],
)
def test_folder_bad_manifest(tmp_path, manifest, match):
    root = folder_tree(tmp_path / "mine", manifest or "\n")
    with pytest.raises(ProtocolError, match=match):
        parse_protocol(protocol("folder", "mine", {"root": str(root)}))


def test_folder_missing_manifest_and_missing_image(tmp_path):
    root = folder_tree(tmp_path / "mine", "path,x,y\nmap/0001.jpg,1,2\nmap/9999.jpg,1,2\n")
    with pytest.raises(ProtocolError, match=r"other.csv not found"):
        FOLDER.describe_environment("mine", {"root": str(root), "manifest": "other.csv"})
    with pytest.raises(
        VPRBenchError, match=r"9999\.jpg \(listed in .*manifest.csv line 3\): image"
    ):
        FOLDER.load("mine", {"root": str(root), "on_bad_image": "skip"}, tmp_path / "cache")


def test_folder_skips_unreadable_images(tmp_path):
    root = folder_tree(tmp_path / "mine")
    truncate(root / "map" / "0002.png")
    (root / "q" / "night" / "0001.jpeg").write_text("text")
    params = {"root": str(root), "on_bad_image": "skip", "check": "full"}
    with logged_warning("skipped 2"):
        places = FOLDER.load("mine", params, tmp_path / "cache")
    assert places.table["id"].tolist() == ["map/0001.jpg"]
    assert {s["id"] for s in places.meta["skipped_images"]} == {"map/0002.png", "q/night/0001.jpeg"}


def test_adapters_are_registered():
    assert ADAPTERS.get("cold") is COLD
    assert ADAPTERS.get("360loc") is LOC360
    assert ADAPTERS.get("folder") is FOLDER
    with pytest.raises(RegistryError, match="did you mean 'cold'"):
        ADAPTERS.get("colt")


def test_360loc_cross_device_queries(tmp_path):
    root = loc360_tree(tmp_path / "360Loc")
    s = root / "atrium"
    for k in range(2):  # two crops of pinhole frame 0000, listed by the frame's name
        write_image(s / "query_pinhole" / "daytime_pinhole_1" / f"0000_{k}.jpg", seed=20 + k)
    write_image(s / "query_fisheye2" / "nighttime_fisheye_0" / "0003_1.jpg", seed=30)
    (s / "pose" / "query_gt_pinhole_day.txt").write_text(pose_line("0000.jpg", 1.0, 2.0, 45.0))
    (s / "pose" / "query_gt_fisheye2_night.txt").write_text(
        pose_line("nighttime_fisheye_0/0003_1.jpg", 5.0, 6.0, -90.0)
    )
    params = {"root": str(root), "size": SIZE}
    info = LOC360.describe_environment("atrium", params)
    assert info.conditions == ("day", "night", "fisheye2-night", "pinhole-day")
    places = LOC360.load("atrium", params, tmp_path / "cache")
    t = places.table.set_index("id")
    crops = t[t["condition"] == "pinhole-day"]
    assert sorted(crops.index) == [
        "query_pinhole/daytime_pinhole_1/0000_0.jpg",
        "query_pinhole/daytime_pinhole_1/0000_1.jpg",
    ]
    assert (crops["x"] == 1.0).all() and (crops["y"] == 2.0).all()
    assert crops["yaw"].to_numpy() == pytest.approx([45.0, 45.0])
    assert set(crops["sequence"]) == {"pinhole/daytime_pinhole_1"}
    assert set(crops["role"]) == {"query"}
    fish = t.loc["query_fisheye2/nighttime_fisheye_0/0003_1.jpg"]
    assert (fish.condition, fish.x, fish.y) == ("fisheye2-night", 5.0, 6.0)
    assert fish.yaw == pytest.approx(-90.0)
    assert places.meta["camera"]["projection"] == "equirectangular"
    assert places.load(places.table).shape == (9, *SIZE, 3)
    # a protocol compares the devices against the 360 map like lighting conditions
    raw = protocol("360loc", "atrium", {"root": str(root), "size": SIZE}, map_condition="day")
    raw["queries"] = {"conditions": ["day", "pinhole-day", "fisheye2-night"]}
    parse_protocol(raw)


def test_360loc_cross_device_pose_naming_a_missing_crop(tmp_path):
    root = loc360_tree(tmp_path)
    s = root / "atrium"
    (s / "query_pinhole" / "daytime_pinhole_1").mkdir(parents=True)
    (s / "pose" / "query_gt_pinhole_day.txt").write_text(pose_line("0007.jpg", 1.0, 2.0, 0.0))
    with pytest.raises(VPRBenchError, match=r"query_gt_pinhole_day.txt line 1: image '0007.jpg'"):
        LOC360.load("atrium", {"root": str(root), "size": SIZE}, tmp_path / "cache")
