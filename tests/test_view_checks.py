"""``validate``, ``plan`` and ``run`` reject a ``view`` the environment cannot serve.

One check path (vprbench.validate.plugins.check_perturbations, called by parse_protocol): each
case is exit 2 with one line naming the protocol file, the field and what was expected,
from all three commands, before any image is read.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from vprbench.cli import main
from vprbench.data.cold import COLD
from vprbench.data.folder import FOLDER
from vprbench.data.synthetic import SYNTHETIC

SIZE = [8, 32]
TINY_WORLD = {"height": 16, "width": 64, "map_spacing": 2.0, "query_spacing": 3.0}


def _image(path: Path, seed: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    assert cv2.imwrite(str(path), rng.integers(0, 256, (8, 32, 3), dtype=np.uint8))


def cold_tree(root: Path) -> Path:
    """A COLD FR-A with two map images and one cloudy query (the authors' layout)."""
    names = ["Train/office/m0_x0.0_y0.0_a0.0.png", "Train/office/m1_x1.0_y0.0_a0.0.png"]
    for k, name in enumerate([*names, "TestCloudy/office/q0_x0.2_y0.0_a0.1.png"]):
        _image(root / "FR-A" / name, k)
    return root


def folder_tree(root: Path) -> Path:
    """A folder dataset: two map images and a query, listed in manifest.csv."""
    rows = ["path,x,y,condition,role", "m0.png,0,0,day,map", "m1.png,1,0,day,map"]
    rows.append("q0.png,0.2,0,day,query")
    for k, row in enumerate(rows[1:]):
        _image(root / row.split(",")[0], k)
    (root / "manifest.csv").write_text("\n".join(rows) + "\n")
    return root


def _protocol(tmp_path: Path, dataset: dict, axis: dict, conditions: list[str]) -> Path:
    raw = {
        "name": "views-check",
        "dataset": dataset,
        "map": {"conditions": conditions[:1]},
        "queries": {"conditions": conditions[1:]},
        "describers": ["raw"],
        "localization": {"mode": "global"},
        "sweep": {"perturbations": [axis]},
        "outputs": {"plots": False},
    }
    path = tmp_path / "views-check.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _cold(tmp_path: Path, axis: dict, **params) -> Path:
    root = cold_tree(tmp_path / "cold")
    dataset = {
        "adapter": "cold",
        "environment": "FR-A",
        "params": {"root": str(root), "size": SIZE, **params},
    }
    return _protocol(tmp_path, dataset, axis, ["cloudy", "cloudy"])


def _folder(tmp_path: Path, axis: dict, **params) -> Path:
    root = folder_tree(tmp_path / "shots")
    dataset = {
        "adapter": "folder",
        "environment": "shots",
        "params": {"root": str(root), "size": SIZE, **params},
    }
    return _protocol(tmp_path, dataset, axis, ["day", "day"])


def _synthetic(tmp_path: Path, axis: dict) -> Path:
    dataset = {"adapter": "synthetic", "environment": "synth-office-a", "params": TINY_WORLD}
    return _protocol(tmp_path, dataset, axis, ["cloudy", "night"])


def _rejected_by_all(path: Path, tmp_path: Path, capsys, *expected: str) -> str:
    """validate, plan and run all exit 2 with the same one line; nothing is written."""
    results, cache = tmp_path / "results", tmp_path / "cache"
    lines = []
    for argv in (
        ["validate", str(path)],
        ["plan", str(path), "--no-estimate", "--results", str(results), "--cache", str(cache)],
        ["run", str(path), "--no-progress", "--results", str(results), "--cache", str(cache)],
    ):
        assert main(argv) == 2, argv[0]
        captured = capsys.readouterr()
        err = captured.err.strip()
        assert err.count("\n") == 0 and "Traceback" not in captured.err, err
        lines.append(err)
    assert lines[0] == lines[1] == lines[2]
    assert str(path) in lines[0]
    for text in expected:
        assert text in lines[0], lines[0]
    assert not results.exists()  # rejected before any work
    return lines[0]


PINHOLE = {"name": "view", "levels": [90], "params": {"model": "pinhole"}}


def test_cold_pinhole_view_needs_dataset_params_vfov(tmp_path, capsys):
    path = _cold(tmp_path, PINHOLE)
    line = _rejected_by_all(
        path, tmp_path, capsys, "sweep.perturbations.0", "dataset.params.vfov", "'FR-A'"
    )
    assert "between 0 and 180" in line
    # declared, the same protocol validates, and the run's camera is the declared one
    ok = _cold(tmp_path, PINHOLE, vfov=70.0)
    assert main(["validate", str(ok)]) == 0
    params = {"root": str(tmp_path / "cold"), "size": SIZE, "vfov": 70.0}
    info = COLD.describe_environment("FR-A", params)
    places = COLD.load("FR-A", params, tmp_path / "c2")
    assert info.camera == places.meta["camera"] and info.camera["vfov"] == 70.0


def test_cold_strip_and_suite_partial_fov_need_no_vfov(tmp_path, capsys):
    strip = {"name": "view", "levels": [180], "params": {"model": "cylindrical"}}
    assert main(["validate", str(_cold(tmp_path, strip))]) == 0
    fov = {"name": "vprc.partial_fov", "levels": [0, 5]}
    assert main(["validate", str(_cold(tmp_path, fov))]) == 0
    # a view's own params.vfov also serves
    own = {"name": "view", "levels": [90], "params": {"model": "fisheye", "vfov": 60}}
    assert main(["validate", str(_cold(tmp_path, own))]) == 0


def test_cold_vfov_out_of_range(tmp_path, capsys):
    path = _cold(tmp_path, PINHOLE, vfov=200)
    _rejected_by_all(path, tmp_path, capsys, "dataset.params", "vfov", "200")


def test_folder_without_camera(tmp_path, capsys):
    path = _folder(tmp_path, PINHOLE)
    _rejected_by_all(path, tmp_path, capsys, "dataset.params.camera", "params.projection")
    # the suite's partial FOV is a view too
    fov = _folder(tmp_path, {"name": "vprc.partial_fov", "levels": [0, 3]})
    _rejected_by_all(fov, tmp_path, capsys, "sweep.perturbations.0", "dataset.params.camera")


def test_folder_camera_declared(tmp_path, capsys):
    camera = {"projection": "equirectangular"}
    assert main(["validate", str(_folder(tmp_path, PINHOLE, camera=camera))]) == 0
    params = {"root": str(tmp_path / "shots"), "size": SIZE, "camera": camera}
    info = FOLDER.describe_environment("shots", params)
    assert info.camera["forward"] == "centre"  # equirectangular default: centre column
    assert FOLDER.load("shots", params, tmp_path / "c").meta["camera"] == info.camera
    # a cylindrical one without vfov serves a strip but not a pinhole view
    cyl = {"projection": "cylindrical"}
    _rejected_by_all(
        _folder(tmp_path, PINHOLE, camera=cyl), tmp_path, capsys, "dataset.params.camera.vfov"
    )
    strip = {"name": "view", "levels": [120], "params": {"model": "cylindrical"}}
    assert main(["validate", str(_folder(tmp_path, strip, camera=cyl))]) == 0


@pytest.mark.parametrize(
    ("camera", "expected"),
    [
        ({"projection": "fisheye"}, "camera.projection"),
        ({"projection": "cylindrical", "forward": "left"}, "camera.forward"),
        ({"projection": "cylindrical", "vfov": 0}, "camera.vfov"),
        ({"projection": "cylindrical", "hfov": 90}, "did you mean 'vfov'"),
        ({"vfov": 90}, "camera.projection"),
    ],
)
def test_folder_bad_camera(tmp_path, capsys, camera, expected):
    path = _folder(tmp_path, PINHOLE, camera=camera)
    _rejected_by_all(path, tmp_path, capsys, "dataset.params", expected)


@pytest.mark.parametrize(
    ("level", "params", "expected"),
    [
        (90, {"model": "orthographic"}, "view model must be one of pinhole, fisheye, cylindrical"),
        (180, {"model": "pinhole"}, "< 180"),
        (400, {"model": "fisheye"}, "<= 360"),
        (90, {"size": [0, 10]}, "view size must be [height, width]"),
        (90, {"size": [16, 20000]}, "16384"),
        (90, {"size": [16.5, 64]}, "integers"),
        (90, {"yaw": 400}, "view yaw must be degrees in [-360, 360]"),
        (90, {"yaw": "left"}, "view yaw"),
        (90, {"pitch": -100}, "view pitch must be degrees in [-90, 90]"),
        (90, {"model": "cylindrical", "pitch": 5}, "pitch must be 0"),
        (90, {"projection": "mercator"}, "projection must be one of"),
        (90, {"vfov": 180}, "vfov must be in (0, 180)"),
        (90, {"forward": "back"}, "forward must be one of"),
        (90, {"fov": 90}, "fov"),
    ],
)
def test_bad_view_parameters_on_the_synthetic_world(tmp_path, capsys, level, params, expected):
    axis = {"name": "view", "levels": [level], "params": params}
    _rejected_by_all(
        _synthetic(tmp_path, axis), tmp_path, capsys, "sweep.perturbations.0", expected
    )


def test_synthetic_camera_is_the_renderers(tmp_path):
    params = {**TINY_WORLD, "vfov": 75.0}
    info = SYNTHETIC.describe_environment("synth-office-a", params)
    assert info.camera == {"projection": "cylindrical", "vfov": 75.0, "forward": "column0"}
    assert SYNTHETIC.load("synth-office-a", params, tmp_path).meta["camera"] == info.camera


def test_a_view_smaller_than_a_describer_accepts(tmp_path, capsys):
    axis = {"name": "view", "levels": [90], "params": {"size": [16, 64]}}
    path = _synthetic(tmp_path, axis)
    raw = yaml.safe_load(path.read_text())
    raw["describers"] = ["raw", "efficientnet-lite0"]
    path.write_text(yaml.safe_dump(raw))
    _rejected_by_all(
        path, tmp_path, capsys, "sweep.perturbations.0.params.size", "16x64", "at least 32x32"
    )


def test_no_view_of_360loc_pinhole_or_fisheye_queries(tmp_path, capsys):
    from tests.test_adapters import loc360_tree, pose_line, write_image

    root = loc360_tree(tmp_path / "360Loc")
    scene = root / "atrium"
    write_image(scene / "query_pinhole" / "daytime_pinhole_1" / "0000_0.jpg", seed=20)
    (scene / "pose" / "query_gt_pinhole_day.txt").write_text(pose_line("0000.jpg", 1, 2, 45))
    dataset = {"adapter": "360loc", "environment": "atrium", "params": {"root": str(root)}}
    dataset["params"]["size"] = SIZE
    strip = {"name": "view", "levels": [120], "params": {"model": "cylindrical"}}
    path = _protocol(tmp_path, dataset, strip, ["day", "day", "pinhole-day"])
    _rejected_by_all(
        path, tmp_path, capsys, "queries.conditions", "pinhole-day", "not 360-degree panoramas"
    )
    # the 360 queries alone are fine, and a view of the map only does not touch the crops
    assert main(["validate", str(_protocol(tmp_path, dataset, strip, ["day", "day"]))]) == 0
    on_map = {**strip, "apply_to": "map"}
    ok = _protocol(tmp_path, dataset, on_map, ["day", "day", "pinhole-day"])
    assert main(["validate", str(ok)]) == 0
    # the suite's partial FOV is a view; its other types apply to any image
    fov = {"name": "vprc.partial_fov", "levels": [0, 2]}
    bad = _protocol(tmp_path, dataset, fov, ["day", "day", "pinhole-day"])
    _rejected_by_all(bad, tmp_path, capsys, "queries.conditions", "vprc.partial_fov")
    fog = {"name": "vprc.fog", "levels": [0, 2]}
    assert main(["validate", str(_protocol(tmp_path, dataset, fog, ["day", "pinhole-day"]))]) == 0
