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


@pytest.mark.slow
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


@pytest.mark.slow
def test_cache_chunks_cover_whole_sequences(office, tmp_path):
    keys = list(office.records()["key"])
    images = office.render_many(keys, cache_dir=tmp_path)
    assert images.shape == (len(keys), 32, 128, 3)
    counts = office.records().groupby("sequence").size()
    expected = sum(-(-n // CHUNK) for n in counts)
    assert len(list(tmp_path.glob("*/*.npy"))) == expected


@pytest.mark.slow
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
    # mean absolute difference per pixel (0-255) from the same pose by cloudy day: dark
    # windows at night (the lamps are on in both since renderer version 3, so less than
    # the 15 of version 2), sun patches, glare and exposure shifts by sun
    assert np.mean(diffs["night"]) > 8
    assert np.mean(diffs["sunny"]) > 25
    # the lamps and the adapted camera keep night interiors about as bright as by day
    assert abs(np.mean(means["night"]) / np.mean(means["cloudy"]) - 1) < 0.2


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


@pytest.mark.slow
def test_courtyard_has_no_rooms(courtyard):
    assert courtyard.rooms == []
    table = courtyard.records()
    assert (table["room"] == "").all()
    assert courtyard.room_of(10.0, 10.0) == ""
    assert set(table["condition"]) == set(courtyard.spec.conditions)
    image = courtyard.render(table["key"].iloc[0])
    assert image.shape == (32, 128, 3) and image.std() > 5


@pytest.mark.slow
def test_cold_export_names_and_counts(courtyard, tmp_path):
    root = write_cold_layout(courtyard, tmp_path)
    files = sorted(root.rglob("*.png"))
    table = courtyard.records()
    assert len(files) == len(table)
    sets = {p.relative_to(root).parts[0] for p in files}
    tests = {f"Test{c.capitalize()}" for c in courtyard.spec.conditions}
    assert sets == {"Train", "Validation", *tests}
    assert {p.parent.name for p in files} == {"none"}
    # _a in radians, COLD's unit
    pattern = re.compile(r"img\d{5}_x-?\d+\.\d{3}_y-?\d+\.\d{3}_a-?\d+\.\d{6}\.png")
    assert all(pattern.fullmatch(p.name) for p in files)
    first = table.iloc[0]
    name = f"img00000_x{first.x:.3f}_y{first.y:.3f}_a{np.radians(first.yaw):.6f}.png"
    assert (root / "Train" / "none" / name).exists()
    assert len(list((root / "Train").rglob("*.png"))) == (table["role"] == "map").sum()


@pytest.mark.slow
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


@pytest.mark.slow
@pytest.mark.parametrize("name", ["synth-office-b", "synth-lab-a"])
def test_other_environments_render(name):
    world = get_world(name, {**SMALL, "map_spacing": 2.0, "query_spacing": 2.5})
    table = world.records()
    assert set(table["condition"]) == set(world.spec.conditions)
    assert len(world.rooms) >= 7
    images = world.render_many(list(table["key"].iloc[[0, -1]]))
    assert images.shape == (2, 32, 128, 3) and images.std() > 5


# --- lighting definitions (the calibration against COLD, issue 11) -------------------

LUMA = np.float32([0.3, 0.59, 0.11])


def _face_display(world: World, condition: str, k: int) -> np.ndarray:
    """Display luminance (nz, nu) of static face ``k`` as baked under ``condition``."""
    baked = world._bake(condition)
    nu, nz = int(baked.face_nu[k]), int(baked.face_nz[k])
    start = int(baked.face_off[k])
    rgb = baked.atlas[start : start + nu * nz].reshape(nu, nz, 3).transpose(1, 0, 2)
    return rgb.astype(np.float32) @ LUMA


def _floor_display(world: World, condition: str) -> np.ndarray:
    """Display luminance (ny, nx) of the floor raster baked under ``condition``."""
    baked = world._bake(condition)
    raster = world._static()[1]
    n = raster.nx * raster.ny
    rgb = baked.atlas[baked.floor_off : baked.floor_off + n].reshape(raster.ny, raster.nx, 3)
    return rgb.astype(np.float32) @ LUMA


def test_night_windows_are_dark_and_lamps_light_the_rooms(office):
    refs, raster = office._static()
    blinds = office._bake("night").baker.blinds | office._bake("cloudy").baker.blinds
    glass = {"cloudy": [], "night": []}
    wall = {"cloudy": [], "night": []}
    for k, ref in enumerate(refs):
        if ref.tex.window is None or ref.room < 0 or ref.room in blinds:
            continue
        for cond in glass:
            lum = _face_display(office, cond, k)
            glass[cond].append(lum[ref.tex.window > 0.5])
            wall[cond].append(lum[ref.tex.window == 0])
    cloudy, night = np.concatenate(glass["cloudy"]), np.concatenate(glass["night"])
    assert len(night) > 100
    # overcast windows glow brighter than the walls around them; at night they are dark
    assert cloudy.mean() > 150 and cloudy.mean() > np.median(np.concatenate(wall["cloudy"]))
    assert night.mean() < 0.5 * np.median(np.concatenate(wall["night"]))
    assert night.mean() < 0.4 * cloudy.mean()
    # every room is lit by its ceiling lamps: its floor is about as bright as by day
    floor = {c: _floor_display(office, c) for c in ("cloudy", "night")}
    for i, room in enumerate(office.plan.rooms):
        inside = raster.room == i
        day, lamp = np.median(floor["cloudy"][inside]), np.median(floor["night"][inside])
        assert lamp > 0.6 * day, room.name
    # and the lamp fixtures on the ceiling glow
    baked = office._bake("night")
    n = raster.nx * raster.ny
    ceiling = baked.atlas[baked.ceiling_off : baked.ceiling_off + n].reshape(
        raster.ny, raster.nx, 3
    )
    assert np.median(ceiling[raster.lamp >= 0].astype(np.float32) @ LUMA) > 240


def test_sunny_casts_sun_patches_brighter_than_the_cloudy_floor(office):
    raster = office._static()[1]
    baker = office._bake("sunny").baker
    xs, ys = raster.centers()
    gx, gy = np.meshgrid(xs, ys)
    patch = np.zeros((raster.ny, raster.nx), bool)
    for i in range(len(office.plan.rooms)):
        inside = raster.room == i
        p = np.stack([gx[inside], gy[inside], np.zeros(inside.sum())], 1)
        patch[inside] = baker._sun_transmittance(p, i) > 0.5
    assert patch.sum() > 50  # the sun reaches the floor of some rooms
    sunny, cloudy = _floor_display(office, "sunny"), _floor_display(office, "cloudy")
    in_rooms = raster.room >= 0
    assert np.median(sunny[patch]) > np.percentile(cloudy[in_rooms], 95)
    assert np.median(sunny[patch]) > 1.5 * np.median(cloudy[patch])
    # outside the patches the sunny exposure leaves the room darker: strong contrast
    shade = in_rooms & ~patch
    assert np.median(sunny[patch]) > 2.0 * np.median(sunny[shade])


def test_lighting_is_deterministic_under_the_seed(office):
    fresh = get_world("synth-office-a", SMALL)
    other = get_world("synth-office-a", {**SMALL, "seed": 1})
    for cond in ("night", "sunny"):
        assert np.array_equal(office._bake(cond).atlas, fresh._bake(cond).atlas)
        assert office._bake(cond).baker.blinds == fresh._bake(cond).baker.blinds
    assert other.fingerprint() != office.fingerprint()


def test_draw_plan_draws_every_segment_and_door_inside_the_axis_limits():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world = get_world("synth-office-a", {"height": 32, "width": 128})
    fig, ax = plt.subplots()
    world.draw_plan(ax)
    drawn = [seg for c in ax.collections for seg in c.get_segments()]
    assert len(drawn) == len(world.plan.segments)
    # every wall, lintel and furniture edge, at its own coordinates
    want = sorted(tuple(np.round(np.ravel([s.a, s.b]), 9)) for s in world.plan.segments)
    got = sorted(tuple(np.round(np.ravel(seg), 9)) for seg in drawn)
    assert got == want
    (doors,) = ax.lines  # one marker line for all door openings
    assert len(doors.get_xdata()) == len(world.plan.doors)
    xs = [p[0] for s in world.plan.segments for p in (s.a, s.b)]
    lo, hi = ax.get_xlim()
    assert lo <= min(xs) and hi >= max(xs)
    plt.close(fig)


def test_runs_record_which_renderer_made_them_and_old_ones_still_read(tmp_path):
    from vprbench.data.synthetic import SYNTHETIC
    from vprbench.report.details import run_blocks
    from vprbench.world import RENDERER_VERSION

    places = SYNTHETIC.load("synth-office-a", SMALL, tmp_path)
    assert places.meta["renderer_version"] == RENDERER_VERSION == "4"

    def renderer(envs: dict) -> str | None:
        manifest = {"dataset": {"adapter": "synthetic", "environments": envs}}
        return run_blocks(manifest)[0].content[1][0].content.get("renderer")

    assert renderer({"synth-office-a": {"renderer_version": "3"}}) == "3"
    # a folder made before version 3 (report/ ships some) has no such field
    assert renderer({"synth-office-a": {"fingerprint": "x"}}) == "2 or older (not recorded)"


def test_look_alike_offices_share_their_size_but_not_their_walls(office):
    from vprbench.world.materials import WALL_COVERINGS

    plan = office.plan
    offices = [i for i, r in enumerate(plan.rooms) if r.kind == "office"]
    size = {
        i: np.round(np.subtract(plan.rooms[i].rect[2:], plan.rooms[i].rect[:2]), 6) for i in offices
    }
    twins = [(i, j) for i in offices for j in offices if i < j and (size[i] == size[j]).all()]
    assert twins, "every office building has a pair of look-alike offices"
    walls: dict[int, set] = {}  # room -> {(material, colour)} of the wall faces it lights
    for seg in plan.segments:
        for face in (seg.left, seg.right):
            if face is not None and face.material in ("paint", *WALL_COVERINGS):
                walls.setdefault(face.room, set()).add((face.material, face.color))
    for i, j in twins:
        (mi, ci), (mj, cj) = next(iter(walls[i])), next(iter(walls[j]))
        assert mi != mj and ci != cj, "look-alike offices differ in pattern and colour"
    # every room's walls are one covering, and no two rooms of the building share one
    assert all(len(w) == 1 for w in walls.values()), walls
    firsts = [next(iter(walls[i])) for i in range(len(plan.rooms)) if i in walls]
    assert len(set(firsts)) == len(firsts)
    kinds = {plan.rooms[i].kind: next(iter(walls[i]))[0] for i in walls}
    assert kinds["corridor"] == "paint" and kinds["office"] in WALL_COVERINGS


def test_wall_coverings_follow_their_patterns():
    # each covering is the room's colour on its pattern and a light tint of it elsewhere,
    # both under paint's roller noise; checked at the centres of pattern cells
    from vprbench.world import materials

    color, seed = (0.6, 0.3, 0.2), 7
    c, light = np.array(color), np.clip(np.array(color) * 0.45 + 0.5, 0, 1)
    noise = materials.paint(np.array([[0.09, 0.27]]), np.array([[1.5, 1.5]]), (1, 1, 1), seed)
    got = materials.stripes(np.array([[0.09, 0.27]]), np.array([[1.5, 1.5]]), color, seed)
    np.testing.assert_allclose(got[0, 0], c * noise[0, 0], rtol=1e-5)  # 0.09 m: coloured half
    np.testing.assert_allclose(got[0, 1], light * noise[0, 1], rtol=1e-5)  # 0.27 m: tint
    u, z = np.array([[0.25, 0.75]]), np.array([[0.25, 0.25]])
    got, noise = materials.checks(u, z, color, seed), materials.paint(u, z, (1, 1, 1), seed)
    np.testing.assert_allclose(got[0], [c * noise[0, 0], light * noise[0, 1]], rtol=1e-5)
    uu, zz = np.meshgrid(np.linspace(0, 3, 120), np.linspace(0, 2.6, 60))
    looks = []
    for name, covering in materials.WALL_COVERINGS.items():
        out = covering(uu.astype(np.float32), zz.astype(np.float32), color, seed)
        assert out.shape == (60, 120, 3) and out.dtype == np.float32, name
        assert np.isfinite(out).all() and out.min() >= 0 and out.max() <= 1, name
        assert out.std(axis=(0, 1)).max() > 0.03, f"{name} has no visible pattern"
        looks.append(out)
    assert all(not np.allclose(a, b) for i, a in enumerate(looks) for b in looks[i + 1 :])


def test_courtyard_facades_differ_and_their_windows_light_at_night(courtyard):
    from vprbench.world.materials import FACADES
    from vprbench.world.textures import paint_face

    facades = [s for s in courtyard.plan.segments if s.kind == "facade"]
    looks = [(s.left.material, s.left.color) for s in facades]  # the courtyard side
    assert all(m in FACADES for m, _ in looks)
    assert all(looks[k] != looks[(k + 1) % len(looks)] for k in range(len(looks)))
    tex = paint_face(facades[0].left, facades[0], 0.1)
    assert tex.nightwin is not None and 0 < tex.nightwin.mean() < 0.5
