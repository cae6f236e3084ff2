"""VPR-C v2: every type degrades more at every severity, at every size the suite supports.

The property: for each type of ``vprc-2``, the measured degradation (PSNR against the
clean image for photometric types, the geometric quantity for the others;
:mod:`vprbench.perturb.measure`) grows strictly from severity 1 to 5 at 32x128, 64x256
and 128x512 (and, marked slow, at a 6144x3072 panorama), SSIM falls too at 64x256 and
128x512; ``vprc-1`` fails it on fog and pixelate. Fog and pixelate, implemented by
vprbench, are checked against their definitions.
"""

from __future__ import annotations

import functools
import itertools

import cv2
import numpy as np
import pytest

from vprbench.perturb import build_perturbation
from vprbench.perturb.direct import HAZE, SHARE, block_starts, haze_field
from vprbench.perturb.measure import (
    azimuth_panorama,
    geometric,
    grows_strictly,
    psnr,
    severity_curve,
    ssim,
)
from vprbench.perturb.vprc import CHECKED_SHAPES, SUITES, SUPERSEDED

SHAPES = [(32, 128), (64, 256), (128, 512)]


@functools.cache
def _world_images(shape: tuple[int, int], n: int = 2) -> np.ndarray:
    """``n`` rendered panoramas of synth-office-a (a cloudy and a night one)."""
    from vprbench.world import get_world

    world = get_world("synth-office-a", {"height": shape[0], "width": shape[1]})
    table = world.records()
    keys = list(table["key"][:: max(1, len(table) // n)][:n])
    return world.render_many(keys)


def _failures(
    version: str, images: np.ndarray, kinds: list[str] | None = None
) -> dict[str, list[float]]:
    bad = {}
    for kind in SUITES[version] if kinds is None else kinds:
        measure, values = severity_curve(version, kind, images)
        if not grows_strictly(measure, values):
            bad[kind] = values
    return bad


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_every_v2_type_degrades_more_at_every_severity(shape):
    assert _failures("vprc-2", _world_images(shape)) == {}


@pytest.mark.parametrize("shape", SHAPES[1:], ids=lambda s: f"{s[0]}x{s[1]}")
def test_v2_photometric_types_lose_ssim_at_every_severity_too(shape):
    from vprbench.perturb.measure import measure_of
    from vprbench.suite.measure import ssim_curve

    images = _world_images(shape)
    for kind in SUITES["vprc-2"]:
        if measure_of(kind) == "psnr":
            values = ssim_curve("vprc-2", kind, images)
            assert all(np.diff(values) < 0), (kind, values)


def test_v1_fails_the_property_on_fog_and_pixelate_only():
    assert set(_failures("vprc-1", _world_images((64, 256)))) == {"fog", "pixelate"}
    assert "vprc-1" in SUPERSEDED


@pytest.mark.slow
def test_every_v2_type_degrades_more_at_a_full_size_360loc_panorama():
    # 360Loc's 6144x3072 equirectangular size; the world renders at most 1024 rows, so
    # the renders are upscaled (the suite's values scale with the image, as in a run).
    # Two images, as at the other sizes: the measure is a mean over images, and one image
    # alone can break it where every block is far above the texture's scale (renderer
    # 4's first map image: pixelate's blocks of 120 and 144 px give 21.37 then 21.40 dB)
    # Gaussian blur and the three noises are checked on the first image only. A wider
    # Gaussian attenuates every spatial frequency more (its transfer function
    # exp(-sigma^2 w^2 / 2) falls with sigma at every w), and a noise of larger spread
    # moves every pixel further in expectation (clipping included), which 56 million
    # pixels estimate to within 0.01%: so their PSNR falls on any image, and a second
    # image adds no check but 90 s for the blur (sigma 288 px at severity 5, a 2,017-tap
    # kernel) and 40 s for the noises
    assert CHECKED_SHAPES[-1] == (3072, 6144)
    images = _world_images((1024, 2048), 2)
    big = np.stack([cv2.resize(im, (6144, 3072), interpolation=cv2.INTER_CUBIC) for im in images])
    per_image = ["gaussian_blur", "gaussian_noise", "shot_noise", "iso_noise"]
    rest = [kind for kind in SUITES["vprc-2"] if kind not in per_image]
    assert _failures("vprc-2", big, rest) == {}
    assert _failures("vprc-2", big[:1], per_image) == {}


# ----------------------------------------------------------------------------- fog


def test_fog_is_its_definition():
    image = _world_images((32, 128))[0]
    fog = build_perturbation("fog", 0.5)
    out = fog.apply(image, np.random.default_rng(3))
    field = haze_field(image.shape[:2], np.random.default_rng(3))
    expect = np.empty(image.shape, np.float64)
    for r in range(image.shape[0]):  # float64 loops over the definition
        for c in range(image.shape[1]):
            a = 0.5 * (1 - SHARE + SHARE * field[r, c])
            for k in range(3):
                expect[r, c, k] = (1 - a) * float(image[r, c, k]) + a * HAZE
    assert np.array_equal(out, np.clip(np.rint(expect), 0, 255).astype(np.uint8))


def test_the_haze_field_is_smooth_periodic_and_the_same_at_every_size():
    small = haze_field((32, 128), np.random.default_rng(5))
    large = haze_field((64, 256), np.random.default_rng(5))
    assert small.min() == 0 and small.max() == 1
    # the same continuous field sampled twice as finely
    assert np.corrcoef(small.ravel(), large[::2, ::2].ravel())[0, 1] > 0.999
    # no edge at the seam: column W - 1 is as close to column 0 as neighbours are
    seam = np.abs(small[:, -1] - small[:, 0]).mean()
    inner = np.abs(np.diff(small, axis=1)).mean()
    assert seam < 3 * inner


@pytest.mark.parametrize("shape", [*SHAPES, (16, 64)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_v2_fog_is_visibly_foggy_at_every_severity(shape):
    dark = np.full((*shape, 3), 20, np.uint8)
    for severity, strength in enumerate(SUITES["vprc-2"]["fog"].values, start=1):
        out = build_perturbation("vprc2.fog", severity).apply(dark, np.random.default_rng(0))
        lift = (out.astype(np.float64) - 20) / (HAZE - 20)  # the opacity each pixel got
        assert lift.min() >= strength * (1 - SHARE) - 0.01
        assert lift.max() <= strength + 0.01


# ----------------------------------------------------------------------------- pixelate


@pytest.mark.parametrize("block", [1.25, 2.0, 2.5, 5.0])
def test_pixelate_is_its_definition(block):
    image = _world_images((32, 128))[0]
    out = build_perturbation("pixelate", block).apply(image, np.random.default_rng(0))
    h, w = image.shape[:2]
    cuts_r = [int(np.floor(k * block)) for k in range(int(np.ceil(h / block)))] + [h]
    cuts_c = [int(np.floor(k * block)) for k in range(int(np.ceil(w / block)))] + [w]
    assert block_starts(h, block).tolist() == sorted(set(cuts_r[:-1]))
    expect = np.empty(image.shape, np.uint8)
    for r0, r1 in itertools.pairwise(cuts_r):
        for c0, c1 in itertools.pairwise(cuts_c):
            if r1 > r0 and c1 > c0:
                mean = image[r0:r1, c0:c1].reshape(-1, 3).astype(np.float64).mean(axis=0)
                expect[r0:r1, c0:c1] = np.rint(mean).astype(np.uint8)
    assert np.array_equal(out, expect)
    assert build_perturbation("pixelate", 1).apply(image, None) is image


# ----------------------------------------------------------------------------- the measures


def test_ssim_and_psnr_against_hand_computed_values():
    a = np.full((16, 16), 100, np.uint8)
    b = np.full((16, 16), 110, np.uint8)
    assert psnr(a, b) == pytest.approx(10 * np.log10(255**2 / 100))
    c1 = (0.01 * 255) ** 2
    # constant images: SSIM is the luminance term alone
    assert ssim(a, b) == pytest.approx((2 * 100 * 110 + c1) / (100**2 + 110**2 + c1))
    assert ssim(a, a) == pytest.approx(1.0)


def test_the_geometric_measures_read_back_what_was_done():
    clean = azimuth_panorama((32, 128))
    occluded = clean.copy()
    occluded[:, 10:42] = 0
    assert geometric("occluded", occluded, clean) == 0.25
    assert geometric("yaw", np.roll(clean, 32, axis=1), clean) == pytest.approx(90, abs=0.5)
    half = cv2.resize(clean[:, 32:96], (128, 32), interpolation=cv2.INTER_LINEAR)
    assert geometric("missing_fov", half, clean) == pytest.approx(180, abs=3)
