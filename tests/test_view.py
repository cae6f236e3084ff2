"""The ``view`` transform against the geometry of cylindrical and equirectangular panoramas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vprbench.errors import VPRBenchError
from vprbench.perturb import build_perturbation

H, W = 64, 256
CYL = {"projection": "cylindrical", "vfov": 90.0}
EQUI = {"projection": "equirectangular"}


def pattern() -> np.ndarray:
    """Red = column, green = 4 x row, blue = 0: a pixel tells where it came from."""
    img = np.zeros((H, W, 3), np.uint8)
    img[..., 0] = np.arange(W)[None, :]
    img[..., 1] = (4 * np.arange(H))[:, None]
    return img


def smooth() -> np.ndarray:
    """A panorama that is smooth across the seam (periodic in the column)."""
    c = np.arange(W)
    r = np.arange(H)
    red = 127.5 + 100 * np.cos(2 * np.pi * c / W)[None, :] + 0 * r[:, None]
    green = 127.5 + 100 * np.sin(4 * np.pi * c / W)[None, :] * np.cos(np.pi * r / H)[:, None]
    blue = np.broadcast_to((2 * r)[:, None], (H, W))
    return np.rint(np.stack([red, green, blue], -1)).astype(np.uint8)


def test_fov_360_of_a_cylindrical_panorama_is_the_identity():
    img = pattern()
    view = build_perturbation("view", 360, model="cylindrical", **CYL)
    assert np.array_equal(view.apply(img, np.random.default_rng(0)), img)
    # equirectangular too: the strip keeps the panorama's layout
    view = build_perturbation("view", 360, model="cylindrical", **EQUI)
    assert np.array_equal(view.apply(img, np.random.default_rng(0)), img)


def test_cylindrical_strip_picks_the_centred_columns():
    img = pattern()
    # 90 degrees of a 256-column panorama = 64 columns around column 128 (equirectangular
    # forward = index 127.5): output width 64 at fov 90 samples exactly columns 96..159
    view = build_perturbation("view", 90, model="cylindrical", size=[H, 64], **EQUI)
    out = view.apply(img, None)
    assert out[:, :, 0].tolist() == [list(range(96, 160))] * H
    assert np.array_equal(out[:, :, 1], img[:, :64, 1])


def test_pinhole_horizon_row_follows_atan():
    """Pinhole column u sees azimuth atan((u - cx) / f): red = 360-degree column index."""
    img = pattern()
    out_w, out_h = 101, 41
    view = build_perturbation("view", 90, size=[out_h, out_w], **EQUI)
    col, row, valid = view.maps((H, W))
    cx, f = (out_w - 1) / 2, (out_w / 2) / math.tan(math.radians(45))
    for u in (0, 20, 50, 77, 100):
        az = math.degrees(math.atan((u - cx) / f))
        assert col[20, u] == pytest.approx(W / 2 - 0.5 + az * W / 360, abs=1e-9)
        assert row[20, u] == pytest.approx(H / 2 - 0.5, abs=1e-9)  # the horizon
    assert valid.all()
    out = view.apply(img, None)
    assert out[20, 50, 0] == 127 or out[20, 50, 0] == 128  # centre column: forward = 127.5


def test_pinhole_centre_column_is_linear_in_rows_of_a_cylinder():
    """On a cylindrical panorama (rows linear in tan(elevation)) a pinhole's centre column
    is a straight vertical line sampled uniformly: row = (1 - tan e / tan 45) H / 2 - 0.5."""
    view = build_perturbation("view", 60, size=[31, 101], **CYL)
    col, row, _ = view.maps((H, W))
    f = (101 / 2) / math.tan(math.radians(30))
    for v in (0, 7, 15, 30):
        tan_e = (15 - v) / f
        assert row[v, 50] == pytest.approx((1 - tan_e) * H / 2 - 0.5, abs=1e-9)
        assert col[v, 50] == pytest.approx(0.0, abs=1e-9)  # column 0 looks forward


def test_yaw_is_a_rotation_of_the_view():
    img = smooth()
    rng = np.random.default_rng(0)
    for model, fov in (("pinhole", 90), ("fisheye", 200), ("cylindrical", 120)):
        turned = build_perturbation("view", fov, model=model, yaw=45, **CYL).apply(img, rng)
        # yawing 45 degrees right = the panorama rolled 32 columns left, seen straight ahead
        rolled = np.roll(img, -32, axis=1)
        ahead = build_perturbation("view", fov, model=model, **CYL).apply(rolled, rng)
        assert np.abs(turned.astype(int) - ahead.astype(int)).max() <= 1, model


def test_pitch_moves_the_horizon_up_or_down():
    view = build_perturbation("view", 90, pitch=20, size=[41, 101], **EQUI)
    _, row, _ = view.maps((H, W))
    # the centre pixel looks 20 degrees up: row = (0.5 - 20 / 180) H - 0.5
    assert row[20, 50] == pytest.approx((0.5 - 20 / 180) * H - 0.5, abs=1e-9)


def test_fisheye_is_equidistant_and_black_outside_its_circle():
    view = build_perturbation("view", 180, model="fisheye", size=[63, 64], **EQUI)
    col, _, valid = view.maps((H, W))
    f = 32 / (math.pi / 2)
    # along the horizontal through the centre, azimuth = (u - cx) / f exactly (radians)
    for u in (0, 10, 40, 63):
        az = math.degrees((u - 31.5) / f)
        expected = (W / 2 - 0.5 + az * W / 360) % W
        assert col[31, u] == pytest.approx(expected, abs=1e-6)
    assert not valid[0, 0] and valid[31, 31]
    out = view.apply(np.full((H, W, 3), 200, np.uint8), None)
    assert (out[0, 0] == 0).all() and (out[32, 32] == 200).all()


def test_rays_outside_the_vertical_field_are_black():
    # a 90-degree cylinder cannot show 60 degrees up
    view = build_perturbation("view", 60, pitch=60, **CYL)
    out = view.apply(np.full((H, W, 3), 200, np.uint8), None)
    assert (out[H // 2, W // 2] == 0).all()


def test_camera_model_comes_from_the_environment():
    view = build_perturbation("view", 90)
    with pytest.raises(VPRBenchError, match="projection"):
        view.apply(pattern(), None)
    bound = view.bind({"camera": {"projection": "cylindrical", "vfov": 90.0, "forward": "column0"}})
    assert bound.params["vfov"] == 90
    assert bound.fingerprint() != view.fingerprint()
    with pytest.raises(VPRBenchError, match="vfov"):
        build_perturbation("view", 90, projection="cylindrical").apply(pattern(), None)


@pytest.mark.parametrize(
    ("level", "params", "match"),
    [
        (180, {}, "< 180"),
        (361, {"model": "fisheye"}, "<= 360"),
        (90, {"model": "orthographic"}, "model"),
        (90, {"model": "cylindrical", "pitch": 10}, "pitch"),
        (90, {"size": [0, 10]}, "size"),
    ],
)
def test_bad_view_parameters(level, params, match):
    with pytest.raises(VPRBenchError, match=match):
        build_perturbation("view", level, **params)


def test_batch_with_another_output_size():
    view = build_perturbation("view", 90, size=[32, 48], **CYL)
    imgs = np.stack([pattern(), smooth()])
    out = view.apply_batch(imgs, ["a", "b"], seed=0)
    assert out.shape == (2, 32, 48, 3)
    assert np.array_equal(out[1], view.apply(smooth(), None))


def test_exposure_in_linear_light():
    img = np.array([[[0, 64, 255]]], np.uint8)
    one_up = build_perturbation("exposure", 1).apply(img, None)
    expected = [round(255 * min(1.0, (v / 255) ** 2.2 * 2) ** (1 / 2.2)) for v in (0, 64, 255)]
    assert one_up[0, 0].tolist() == expected
    assert build_perturbation("exposure", 0).apply(img, None) is img
