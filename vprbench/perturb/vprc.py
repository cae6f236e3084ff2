"""VPR-C corruptions as perturbations: the pinned suite ``vprc-1``'s types and values.

Each corruption type is the perturbation ``vprc.<type>`` (level = severity 1-5, 0 the
clean image, queries only by default), built from albumentations where it has the
transform (:mod:`vprbench.perturb.albu`) or from vprbench's own panorama effects, with
the five parameter values fixed here (:data:`CORRUPTIONS`); values that are sizes are
given in pixels at :data:`REFERENCE_SHAPE` and scale with the image. The suite as a
benchmark (what the version pins, the reference that normalises CE, ``sweep.suite``) is
described in :mod:`vprbench.suite`; the pinned reference's data in
:mod:`vprbench.perturb.vprc_reference`.

    >>> from vprbench.perturb.vprc import CORRUPTIONS
    >>> CORRUPTIONS["jpeg"].values
    (60, 40, 25, 15, 8)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vprbench.errors import VPRBenchError
from vprbench.perturb.base import PERTURBATIONS, Perturbation, as_int_level, build_perturbation
from vprbench.perturb.view import CAMERA_KEYS

SUITE = "vprc-1"
SEVERITIES = (1, 2, 3, 4, 5)
PREFIX = "vprc."
#: (rows, columns) at which the values that are pixel sizes are given ("px at 32 rows");
#: at any other image size they scale with it (see each type's builder)
REFERENCE_SHAPE = (32, 128)
#: The world of the pinned reference (and of protocols/vprc.yaml, which must match it):
#: synth-office-a at 64x256, map every 0.5 m (170 images), queries every 1 m along the
#: query sequences (85 per condition, so one query is 1.2 points). Sized so the
#: reference run is about 10 CPU-minutes here (benchmarks/bench_suite.py).
SUITE_WORLD: dict[str, Any] = {
    "adapter": "synthetic",
    "environment": "synth-office-a",
    "params": {"height": 64, "width": 256, "map_spacing": 0.5, "query_spacing": 1.0},
}

Builder = Callable[[Any, tuple[int, int]], Perturbation]


def _albu(transform: str, make: Callable[[Any], dict[str, Any]]) -> Builder:
    def build(value: Any, shape: tuple[int, int]) -> Perturbation:
        return build_perturbation("albumentations", 1, transform=transform, params=make(value))

    return build


def _ours(name: str, make: Callable[[Any, tuple[int, int]], Any], **params: Any) -> Builder:
    def build(value: Any, shape: tuple[int, int]) -> Perturbation:
        return build_perturbation(name, make(value, shape), **params)

    return build


@dataclass(frozen=True)
class Corruption:
    """One corruption type of the suite: how it is made and its five parameter values."""

    name: str
    family: str
    source: str  # what implements it, e.g. "albumentations.GaussNoise"
    parameter: str  # what the five values are
    values: tuple[Any, ...]
    build: Builder

    def at(self, severity: int, shape: tuple[int, int]) -> Perturbation:
        """The underlying perturbation at ``severity`` (1-5) for images of ``shape``."""
        return self.build(self.values[severity - 1], shape)


_RAIN = {"drop_width": 1, "blur_value": 3, "drop_color": [200, 200, 200]}
_DOWNSCALE = {"downscale": 3, "upscale": 0}  # cv2.INTER_AREA down, INTER_NEAREST up

_TYPES = [
    Corruption(
        "gaussian_noise",
        "noise",
        "albumentations.GaussNoise",
        "std (0-1 units)",
        (0.04, 0.08, 0.12, 0.18, 0.26),
        _albu("GaussNoise", lambda v: {"std_range": [v, v]}),
    ),
    Corruption(
        "shot_noise",
        "noise",
        "albumentations.ShotNoise",
        "scale (1 / photons per unit)",
        (0.005, 0.01, 0.02, 0.035, 0.06),
        _albu("ShotNoise", lambda v: {"scale_range": [v, v]}),
    ),
    Corruption(
        "iso_noise",
        "noise",
        "albumentations.ISONoise",
        "intensity (colour shift 0.05)",
        (0.2, 0.4, 0.6, 0.8, 1.0),
        _albu("ISONoise", lambda v: {"intensity": [v, v], "color_shift": [0.05, 0.05]}),
    ),
    Corruption(
        "gaussian_blur",
        "blur",
        "albumentations.GaussianBlur",
        "sigma (px at 32 rows; rel.)",
        (0.5, 1.0, 1.5, 2.0, 3.0),
        # sigma scales with the image height so the blur is the same angular size
        lambda v, shape: build_perturbation(
            "albumentations",
            1,
            transform="GaussianBlur",
            params={"sigma_limit": [v * shape[0] / 32] * 2, "blur_limit": 0},
        ),
    ),
    Corruption(
        "defocus_blur",
        "blur",
        "albumentations.Defocus",
        "radius (px at 32 rows; rel.)",
        (1, 2, 3, 4, 6),
        lambda v, shape: build_perturbation(
            "albumentations",
            1,
            transform="Defocus",
            params={"radius": [max(1, round(v * shape[0] / 32))] * 2, "alias_blur": [0.1, 0.1]},
        ),
    ),
    Corruption(
        "motion_blur",
        "blur",
        "vprbench motion_blur (horizontal, wraps the seam; paper)",
        "kernel (px at 128 columns; rel.)",
        (3, 5, 7, 11, 15),
        _ours("motion_blur", lambda v, shape: max(1, round(v * shape[1] / 128)) | 1),
    ),
    Corruption(
        "jpeg",
        "digital",
        "albumentations.ImageCompression",
        "JPEG quality",
        (60, 40, 25, 15, 8),
        _albu("ImageCompression", lambda v: {"quality_range": [v, v]}),
    ),
    Corruption(
        "pixelate",
        "digital",
        "albumentations.Downscale (area down, nearest up)",
        "scale",
        (0.6, 0.5, 0.4, 0.3, 0.25),
        _albu("Downscale", lambda v: {"scale_range": [v, v], "interpolation_pair": _DOWNSCALE}),
    ),
    Corruption(
        "brightness",
        "photometric",
        "albumentations.RandomBrightnessContrast",
        "brightness",
        (0.1, 0.2, 0.3, 0.4, 0.5),
        _albu(
            "RandomBrightnessContrast",
            lambda v: {"brightness_limit": [v, v], "contrast_limit": [0, 0]},
        ),
    ),
    Corruption(
        "contrast",
        "photometric",
        "albumentations.RandomBrightnessContrast",
        "contrast",
        (-0.2, -0.35, -0.5, -0.65, -0.8),
        _albu(
            "RandomBrightnessContrast",
            lambda v: {"brightness_limit": [0, 0], "contrast_limit": [v, v]},
        ),
    ),
    Corruption(
        "fog",
        "weather",
        "albumentations.RandomFog (alpha 0.16)",
        "fog coefficient",
        (0.3, 0.45, 0.6, 0.8, 1.0),
        _albu("RandomFog", lambda v: {"fog_coef_range": [v, v], "alpha_coef": 0.16}),
    ),
    Corruption(
        "rain",
        "weather",
        "albumentations.RandomRain (drops 1/8 of the height)",
        "rain type / brightness",
        ("drizzle/0.9", "default/0.85", "heavy/0.8", "heavy/0.7", "torrential/0.65"),
        lambda v, shape: build_perturbation(
            "albumentations",
            1,
            transform="RandomRain",
            params={
                **_RAIN,
                "rain_type": v.split("/")[0],
                "brightness_coefficient": float(v.split("/")[1]),
                "drop_length": max(1, round(shape[0] / 8)),
            },
        ),
    ),
    Corruption(
        "snow",
        "weather",
        "albumentations.RandomSnow (bleach, brightness 2.0)",
        "snow point",
        (0.1, 0.2, 0.3, 0.4, 0.5),
        _albu(
            "RandomSnow",
            lambda v: {"snow_point_range": [v, v], "brightness_coeff": 2.0, "method": "bleach"},
        ),
    ),
    Corruption(
        "sun_flare",
        "weather",
        "albumentations.RandomSunFlare (physics-based, upper half)",
        "source radius (fraction of the height)",
        (0.25, 0.5, 0.75, 1.0, 1.5),
        lambda v, shape: build_perturbation(
            "albumentations",
            1,
            transform="RandomSunFlare",
            params={
                "src_radius": max(1, round(v * shape[0])),
                "flare_roi": [0, 0, 1, 0.5],
                "method": "physics_based",
                "num_flare_circles_range": [3, 6],
            },
        ),
    ),
    Corruption(
        "occlusion",
        "panorama",
        "vprbench occlusion (one run of black columns, wraps)",
        "fraction of the columns",
        (0.0625, 0.125, 0.25, 0.375, 0.5),
        _ours("occlusion", lambda v, shape: round(v * shape[1])),
    ),
    Corruption(
        "yaw_shift",
        "panorama",
        "vprbench rotation (seam moves: circular column shift)",
        "degrees",
        (30, 60, 90, 135, 180),
        _ours("rotation", lambda v, shape: v),
    ),
    Corruption(
        "exposure",
        "panorama",
        "vprbench exposure (linear light, gamma 2.2)",
        "stops (EV)",
        (-0.5, -1.0, -1.5, -2.0, -2.5),
        _ours("exposure", lambda v, shape: v),
    ),
    Corruption(
        "partial_fov",
        "panorama",
        "vprbench view (cylindrical strip at the input size)",
        "horizontal FOV (degrees)",
        (300, 240, 180, 120, 90),
        _ours("view", lambda v, shape: v, model="cylindrical"),
    ),
]
CORRUPTIONS: dict[str, Corruption] = {c.name: c for c in _TYPES}


class SuiteCorruption(Perturbation):
    """Base of the ``vprc.<type>`` perturbations: level = severity (0 clean, 1-5)."""

    corruption: Corruption
    suite = SUITE
    default_apply_to = "queries"

    def __init__(self, level: int, camera: Mapping[str, Any] | None = None) -> None:
        severity = as_int_level(level, f"{self.name} severity")
        if severity > len(SEVERITIES):
            raise VPRBenchError(f"{self.name} severity must be 0-5, got {level!r}")
        super().__init__(severity, **({} if camera is None else {"camera": dict(camera)}))
        self._inner: dict[tuple[int, int], Perturbation] = {}
        self._meta: Mapping[str, Any] = self.params  # what the inner perturbation binds to

    def inner(self, shape: tuple[int, int]) -> Perturbation:
        """The underlying perturbation for images of ``shape`` (bound to the camera)."""
        key = tuple(shape[:2])
        if key not in self._inner:
            built = self.corruption.at(self.level, key)
            self._inner[key] = built.bind(self._meta)
        return self._inner[key]

    def bind(self, meta: Mapping[str, Any]) -> Perturbation:
        if self.corruption.name != "partial_fov":
            return self
        given = meta.get("camera") or {}
        # the camera's known values only (they are part of the fingerprint); its
        # ``set_with`` hint still reaches the inner view's error messages
        camera = {k: given[k] for k in CAMERA_KEYS if given.get(k) is not None}
        bound = type(self)(self.level, camera=camera or None)
        bound._meta = {"camera": dict(given)}
        return bound

    def check_ready(self) -> None:
        if self.corruption.name == "partial_fov" and not self.is_identity():
            self.inner(REFERENCE_SHAPE).check_ready()

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.inner(image.shape[:2]).apply(image, rng)

    def _fingerprint_extra(self) -> dict[str, Any]:
        # the suite version and what actually runs (albumentations' version included)
        extra: dict[str, Any] = {"suite": SUITE, "values": list(map(str, self.corruption.values))}
        try:
            import albumentations as A

            extra["albumentations"] = A.__version__
        except ImportError:  # pragma: no cover - a declared dependency
            pass
        return extra


def _register(corruption: Corruption) -> type[SuiteCorruption]:
    cls = type(
        f"VPRC_{corruption.name}",
        (SuiteCorruption,),
        {
            "name": PREFIX + corruption.name,
            "corruption": corruption,
            "__doc__": corruption.source,
            "needs_panorama": corruption.name == "partial_fov",  # a view
        },
    )
    PERTURBATIONS.register(cls.name, cls)
    return cls


SUITE_PERTURBATIONS = {c.name: _register(c) for c in _TYPES}


def suite_axes(version: str = SUITE) -> list[dict[str, Any]]:
    """The sweep axes of a suite version: every type at severities 0 (clean) to 5."""
    if version != SUITE:
        raise VPRBenchError(f"unknown corruption suite {version!r}; known: {SUITE}")
    return [
        {"name": PREFIX + c.name, "levels": [0, *SEVERITIES], "apply_to": "queries"} for c in _TYPES
    ]


def suite_table() -> list[dict[str, Any]]:
    """The suite as rows (type, family, source, parameter, five values), for docs and list."""
    return [
        {
            "type": c.name,
            "family": c.family,
            "source": c.source,
            "parameter": c.parameter,
            **{f"s{s}": c.values[s - 1] for s in SEVERITIES},
        }
        for c in _TYPES
    ]


def print_suite() -> None:
    """The suite as ``vprbench list`` shows it."""
    print(f"corruption suite {SUITE} (protocols/vprc.yaml; sweep.suite: {SUITE}; queries only):")
    for c in _TYPES:
        values = ", ".join(str(v) for v in c.values)
        print(f"  {PREFIX}{c.name} [{c.family}]: {c.parameter} = {values}; {c.source}")
