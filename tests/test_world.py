"""The synthetic world: records, determinism, cache, lighting, geometry, export."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydantic import ValidationError

from vprbench.errors import VPRBenchError
from vprbench.world import ENVIRONMENTS, World, WorldParams, get_world
from vprbench.world.cache import CHUNK
from vprbench.world.export import write_cold_layout

SMALL = {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.2}


@pytest.fixture(scope="module")
def office() -> World:
    return get_world("synth-office-a", SMALL)


@pytest.fixture(scope="module")
def courtyard() -> World:
    return get_world("synth-courtyard", {**SMALL, "map_spacing": 2.0, "query_spacing": 2.5})


def test_registry_lists_the_environments():
    names = ENVIRONMENTS.names()
    for name in ("synth-office-a", "synth-office-b", "synth-lab-a", "synth-courtyard"):
        assert name in names
    assert ENVIRONMENTS.get("synth-office-a").conditions == ("cloudy", "night", "sunny")
    assert ENVIRONMENTS.get("synth-office-b").conditions == ("cloudy", "sunny")
    assert ENVIRONMENTS.get("synth-lab-a").conditions == ("cloudy", "night")
    assert not ENVIRONMENTS.get("synth-courtyard").has_rooms
    with pytest.raises(VPRBenchError, match="did you mean 'synth-office-a'"):
        get_world("synth-ofice-a")


def test_params_are_strict_and_frozen():
    with pytest.raises(ValidationError):
        WorldParams(heigth=64)
    with pytest.raises(ValidationError):
        WorldParams(height=2)
    params = WorldParams()
    assert (params.height, params.width) == (128, 512)
    with pytest.raises(ValidationError):
        params.height = 64  # type: ignore[misc]


def test_records_columns_roles_and_conditions(office):
    table = office.records()
    assert list(table.columns) == [
        "id",
        "environment",
        "sequence",
        "condition",
        "role",
        "room",
        "x",
        "y",
        "yaw",
        "key",
    ]
    assert table["id"].is_unique
    assert set(table["role"]) == {"map", "query", "validation"}
    maps = table[table["role"] == "map"]
    assert set(maps["sequence"]) == {"map"} and set(maps["condition"]) == {"cloudy"}
    queries = table[table["role"] == "query"]
    assert set(queries["sequence"]) == {"query-cloudy", "query-night", "query-sunny"}
    for seq, rows in queries.groupby("sequence"):
        assert set(rows["condition"]) == {seq.removeprefix("query-")}
    assert (table["room"] != "").all()
    assert table["yaw"].between(0, 360).all()
    assert table["id"].iloc[0] == "synth-office-a/map/00000"


def test_default_sizes_fit_the_quickstart():
    counts = get_world("synth-office-a").records().groupby("sequence").size()
    assert 250 <= counts["map"] <= 350
    for cond in ("cloudy", "night", "sunny"):
        assert 250 <= counts[f"query-{cond}"] <= 300
    assert 250 <= counts["validation"] <= 300  # one validation image < 0.4 points


def test_rooms_of_several_kinds_with_aliased_twins(office):
    rooms = office.rooms
    assert len(rooms) >= 7
    assert len({r.kind for r in rooms}) >= 7
    names = [r.name for r in rooms]
    assert len(set(names)) == len(names)
    assert all(re.fullmatch(r"[a-z]+(-\d+)?", n) for n in names)
    assert "corridor" in names and sum(r.kind == "office" for r in rooms) >= 2
    for room in rooms:
        assert room.polygon.shape[1] == 2
        assert office.room_of(*room.center) == room.name


def test_every_image_lies_in_its_room(office):
    table = office.records()
    for row in table.itertuples():
        assert office.room_of(row.x, row.y) == row.room


def test_renders_are_deterministic(office):
    keys = list(office.records()["key"].iloc[[0, 5, -1]])
    first = np.stack([office.render(k) for k in keys])
    assert first.dtype == np.uint8 and first.shape == (3, 32, 128, 3)
    assert np.array_equal(first, np.stack([office.render(k) for k in keys]))
    fresh = get_world("synth-office-a", SMALL)
    assert np.array_equal(first, fresh.render_many(keys))
    assert office.fingerprint() == fresh.fingerprint()


def test_unknown_key_is_an_error(office):
    with pytest.raises(VPRBenchError, match="no image"):
        office.render("synth-office-a/map/99999")


def test_cache_hit_and_invalidation(office, tmp_path, monkeypatch):
    keys = list(office.records()["key"].iloc[:3])
    first = office.render_many(keys, cache_dir=tmp_path, progress=False)
    folder = tmp_path / f"synth-office-a-{office.fingerprint()[:12]}"
    assert (folder / "manifest.json").exists() and list(folder.glob("*.npy"))

    def fail(self, key):
        raise AssertionError("rendered although cached")

    monkeypatch.setattr(World, "render", fail)
    assert np.array_equal(office.render_many(keys, cache_dir=tmp_path), first)
    other = get_world("synth-office-a", {**SMALL, "noise": 0.5})
    assert other.fingerprint() != office.fingerprint()
    with pytest.raises(AssertionError, match="rendered although cached"):
        other.render_many(keys, cache_dir=tmp_path)


def test_corrupt_cache_is_rendered_again(office, tmp_path):
    keys = list(office.records()["key"].iloc[:2])
    first = office.render_many(keys, cache_dir=tmp_path)
    chunk = next((tmp_path / f"synth-office-a-{office.fingerprint()[:12]}").glob("*.npy"))
    data = bytearray(chunk.read_bytes())
    data[-100:] = bytes(100)  # flip pixels, the header stays valid
    chunk.write_bytes(bytes(data))
    assert np.array_equal(office.render_many(keys, cache_dir=tmp_path), first)
    chunk.write_bytes(chunk.read_bytes()[:50])  # truncated
    assert np.array_equal(office.render_many(keys, cache_dir=tmp_path), first)


def test_cache_chunks_cover_whole_sequences(office, tmp_path):
    keys = list(office.records()["key"])
    images = office.render_many(keys, cache_dir=tmp_path)
    assert images.shape == (len(keys), 32, 128, 3)
    counts = office.records().groupby("sequence").size()
    expected = sum(-(-n // CHUNK) for n in counts)
    assert len(list(tmp_path.glob("*/*.npy"))) == expected


def test_conditions_look_different(office):
    table = office.records()
    maps = table[table["role"] == "map"].iloc[::7]
    diffs = {"night": [], "sunny": []}
    means = {"cloudy": [], "night": []}
    for row in maps.itertuples():
        base = office.render_pose(row.x, row.y, row.yaw, "query-cloudy").astype(float)
        means["cloudy"].append(base.mean())
        for cond in diffs:
            other = office.render_pose(row.x, row.y, row.yaw, f"query-{cond}").astype(float)
            diffs[cond].append(np.abs(other - base).mean())
            if cond == "night":
                means["night"].append(other.mean())
    assert np.mean(diffs["night"]) > 25
    assert np.mean(diffs["sunny"]) > 12
    assert np.mean(means["night"]) < 0.85 * np.mean(means["cloudy"])


def test_yaw_turns_the_panorama(office):
    row = office.records().iloc[10]
    width = office.params.width
    a = office.render_pose(row.x, row.y, row.yaw, "map").astype(int)
    b = office.render_pose(row.x, row.y, row.yaw + 90.0, "map").astype(int)
    shifted = np.roll(a, width // 4, axis=1)
    assert np.abs(shifted - b).mean() < 1.0
    assert (np.abs(shifted - b).max(axis=2) > 2).mean() < 0.01
    assert np.abs(a - b).mean() > 5  # and it is not a constant image


def test_sensor_noise_is_seeded_per_image(office):
    table = office.records()
    key = table["key"].iloc[3]
    row = table.iloc[3]
    clean = office.render_pose(row.x, row.y, row.yaw, "map")
    noisy = office.render(key)
    assert not np.array_equal(clean, noisy)
    assert np.corrcoef(clean.ravel(), noisy.ravel())[0, 1] > 0.9
    other = office.render(table["key"].iloc[4])
    assert not np.array_equal(noisy, other)


def test_movable_objects_differ_between_sequences(office):
    office.render(office.records()["key"].iloc[0])
    scenes = [office._scene(s) for s in ("map", "query-cloudy")]
    assert len(scenes[0].partial) != len(scenes[1].partial) or not np.array_equal(
        scenes[0].partial.ax, scenes[1].partial.ax
    )


def test_courtyard_has_no_rooms(courtyard):
    assert courtyard.rooms == []
    table = courtyard.records()
    assert (table["room"] == "").all()
    assert courtyard.room_of(10.0, 10.0) == ""
    assert set(table["condition"]) == set(courtyard.spec.conditions)
    image = courtyard.render(table["key"].iloc[0])
    assert image.shape == (32, 128, 3) and image.std() > 5


def test_cold_export_names_and_counts(courtyard, tmp_path):
    root = write_cold_layout(courtyard, tmp_path)
    files = sorted(root.rglob("*.png"))
    table = courtyard.records()
    assert len(files) == len(table)
    sets = {p.relative_to(root).parts[0] for p in files}
    tests = {f"Test{c.capitalize()}" for c in courtyard.spec.conditions}
    assert sets == {"Train", "Validation", *tests}
    assert {p.parent.name for p in files} == {"none"}
    pattern = re.compile(r"img\d{5}_x-?\d+\.\d{3}_y-?\d+\.\d{3}_a-?\d+\.\d{2}\.png")
    assert all(pattern.fullmatch(p.name) for p in files)
    first = table.iloc[0]
    name = f"img00000_x{first.x:.3f}_y{first.y:.3f}_a{first.yaw:.2f}.png"
    assert (root / "Train" / "none" / name).exists()
    assert len(list((root / "Train").rglob("*.png"))) == (table["role"] == "map").sum()


def test_angular_culling_changes_no_pixel(office):
    table = office.records()
    camera = office._camera
    try:
        for row in table.iloc[::9].itertuples():
            camera.cull = True
            culled = office.render_pose(row.x, row.y, row.yaw, row.sequence)
            camera.cull = False
            assert np.array_equal(culled, office.render_pose(row.x, row.y, row.yaw, row.sequence))
    finally:
        camera.cull = True


@pytest.mark.parametrize("name", ["synth-office-b", "synth-lab-a"])
def test_other_environments_render(name):
    world = get_world(name, {**SMALL, "map_spacing": 2.0, "query_spacing": 2.5})
    table = world.records()
    assert set(table["condition"]) == set(world.spec.conditions)
    assert len(world.rooms) >= 7
    images = world.render_many(list(table["key"].iloc[[0, -1]]))
    assert images.shape == (2, 32, 128, 3) and images.std() > 5
