"""Perturbation base class, per-image seeding, the registry and ``build_perturbation``."""

from __future__ import annotations

import copy
import difflib
import hashlib
import inspect
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Literal

import numpy as np

from vprbench.errors import VPRBenchError
from vprbench.pipeline import effective_jobs, ordered_map
from vprbench.registry import Registry

ApplyTo = Literal["queries", "map", "both"]

PERTURBATIONS: Registry[type[Perturbation]] = Registry(
    "perturbation",
    expect=lambda obj: isinstance(obj, type) and issubclass(obj, Perturbation),
    expected="a vprbench.perturb.Perturbation subclass",
)


def did_you_mean(name: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else ""


def _canonical(value: Any) -> Any:
    """JSON-ready copy: tuples -> lists, numpy scalars -> Python, integral floats -> int."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple | np.ndarray):
        return [_canonical(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise VPRBenchError(f"perturbation parameter value {value!r} is not JSON-serialisable")


def _hash(obj: Any) -> bytes:
    text = json.dumps(_canonical(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).digest()


def image_rng(seed: int, name: str, level: Any, params: Mapping[str, Any], image_id: str):
    """The generator of one image: sha256 of ``[seed, name, level, params, id]`` -> 128 bits."""
    digest = _hash([int(seed), name, level, dict(params), str(image_id)])
    return np.random.default_rng(int.from_bytes(digest[:16], "little"))


def check_image(image: np.ndarray, arg: str = "image", batch: bool = False) -> np.ndarray:
    image = np.asarray(image)
    ndim, shape = (4, "(N, H, W, 3)") if batch else (3, "(H, W, 3)")
    if image.dtype != np.uint8 or image.ndim != ndim or image.shape[-1] != 3:
        raise VPRBenchError(
            f"{arg} must be a uint8 {shape} RGB array, got {image.dtype} {image.shape}"
        )
    return image


def as_number(level: Any, what: str, minimum: float = -math.inf) -> float:
    ok = isinstance(level, int | float | np.number) and not isinstance(level, bool)
    if not ok or not math.isfinite(level) or level < minimum:
        raise VPRBenchError(f"{what} must be a finite number >= {minimum}, got {level!r}")
    return level


def as_int_level(level: Any, what: str) -> int:
    if not float(as_number(level, what, 0)).is_integer():
        raise VPRBenchError(f"{what} must be an integer >= 0, got {level!r}")
    return int(level)


class Perturbation:
    """Base class: subclasses set ``name`` and implement ``_apply`` (never called at identity)."""

    name: ClassVar[str] = ""
    version: ClassVar[int] = 1
    default_apply_to: ClassVar[ApplyTo] = "both"
    #: What ``level`` measures and its unit, named on figure axes ("noise σ", "grey levels").
    parameter: ClassVar[str] = "level"
    unit: ClassVar[str] = ""
    #: Renders from a 360-degree panorama (a camera view): validation refuses it on
    #: conditions whose images are not panoramas (``camera["not_panoramic"]``).
    needs_panorama: ClassVar[bool] = False

    @classmethod
    def axis_label(cls) -> str:
        """The level's name with its unit, e.g. "noise σ (grey levels, 0-255)"."""
        return f"{cls.parameter} ({cls.unit})" if cls.unit else cls.parameter

    def __init__(self, level: Any, **params: Any) -> None:
        self.level = _canonical(level)
        self.params: dict[str, Any] = _canonical(params)

    def is_identity(self, width: int | None = None) -> bool:
        return self.level == 0

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def output_shape(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        """Shape of the output for an input of ``shape`` (a camera view may resize)."""
        return shape

    def bind(self, meta: Mapping[str, Any]) -> Perturbation:
        """This perturbation with what it needs from the environment (``PlaceSet.meta``)."""
        return self

    def check_ready(self) -> None:
        """Raise a VPRBenchError when this (bound) perturbation cannot run; validation calls
        it on ``bind({"camera": EnvironmentInfo.camera})`` so a run cannot fail on it later."""

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Perturb one uint8 ``(H, W, 3)`` image; at the identity, return ``image`` itself."""
        image = check_image(image)
        if self.is_identity(image.shape[1]):
            return image
        out = self._apply(image, rng)
        if out.shape != self.output_shape(image.shape) or out.dtype != np.uint8:
            raise VPRBenchError(
                f"perturbation '{self.name}' changed the image to {out.dtype} {out.shape}"
            )
        return out

    def rng_for(self, image_id: str, seed: int) -> np.random.Generator:
        return image_rng(seed, self.name, self.level, self.params, image_id)

    def apply_batch(
        self, images: np.ndarray, ids: Sequence[str], seed: int, n_jobs: int = 1
    ) -> np.ndarray:
        """Perturb ``(N, H, W, 3)`` images, image ``i`` with ``rng_for(ids[i], seed)``.

        With ``n_jobs > 1`` (``-1``: all cores) the batch is cut into ``n_jobs`` runs of
        consecutive images, each perturbed by its own copy of this perturbation on a joblib
        thread (albumentations transforms are reseeded per image, so one instance must not
        be shared between threads; a subclass must survive ``copy.deepcopy``). Every image
        still gets only its own generator, so the output is the same bytes for any
        ``n_jobs`` and any batch order.

        Threads, not processes: numpy and OpenCV release the GIL, while a process pool
        pickles the images both ways. Median of 7, 64 images, on 2 cores shared with other
        jobs (so noisy), serial / 2 threads / 2 loky processes in ms: 64x256 gaussian_noise
        62 / 45 / 154, motion_blur 29 / 43 / 47, albumentations GaussNoise 125 / 120 / 232;
        128x512 gaussian_noise 740 / 507 / 696, motion_blur 139 / 96 / 264, GaussNoise
        144 / 139 / 309. Processes never won; threads win where the work per image is long
        and lose on short work (a joblib call costs ~10-20 ms), hence the default of 1.
        """
        images = check_image(images, "images", batch=True)
        if len(ids) != len(images):
            raise VPRBenchError(f"got {len(images)} images but {len(ids)} ids")
        workers = effective_jobs(n_jobs, len(images))
        if self.is_identity(images.shape[2]):
            return images
        ids = list(ids)  # positional, also for a pandas Series
        out = np.empty((len(images), *self.output_shape(images.shape[1:])), np.uint8)

        def run(bounds: tuple[int, int], perturbation: Perturbation = self) -> None:
            for i in range(*bounds):
                out[i] = perturbation.apply(images[i], perturbation.rng_for(ids[i], seed))

        if workers == 1:
            run((0, len(images)))
            return out
        cuts = np.linspace(0, len(images), workers + 1).round().astype(int)
        chunks = list(zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True))
        for _ in ordered_map(lambda b: run(b, copy.deepcopy(self)), chunks, workers):
            pass
        return out

    def spec(self) -> dict[str, Any]:
        return {"name": self.name, "level": self.level, "params": dict(self.params)}

    def _fingerprint_extra(self) -> dict[str, Any]:
        return {}

    def fingerprint(self) -> str:
        """Stable cache key: sha256 of class, version and spec (plus dependency versions)."""
        cls = type(self)
        key = [
            f"{cls.__module__}.{cls.__qualname__}",
            cls.version,
            self.spec(),
            self._fingerprint_extra(),
        ]
        return _hash(key).hex()

    def __repr__(self) -> str:
        extra = "".join(f", {k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}(level={self.level!r}{extra})"


_SPEC_KEYS = {"name", "level", "params"}


def build_perturbation(
    name_or_spec: str | Mapping[str, Any], level: Any = None, **params: Any
) -> Perturbation:
    """Build from a registry name / ``"module:attr"`` or a ``spec()`` dict.

    Explicit ``level`` and ``params`` override those of a spec. Unknown params are an
    error with a did-you-mean.
    """
    if isinstance(name_or_spec, Mapping):
        unknown = set(name_or_spec) - _SPEC_KEYS
        if unknown or "name" not in name_or_spec:
            raise VPRBenchError(
                f"perturbation spec needs 'name' and only {sorted(_SPEC_KEYS)}, got "
                f"{sorted(name_or_spec)}"
            )
        name = str(name_or_spec["name"])
        level = name_or_spec.get("level") if level is None else level
        params = {**dict(name_or_spec.get("params") or {}), **params}
    else:
        name = name_or_spec
    cls = PERTURBATIONS.get(name)
    if not (isinstance(cls, type) and issubclass(cls, Perturbation)):
        raise VPRBenchError(f"perturbation '{name}' is not a vprbench.perturb.Perturbation class")
    sig = inspect.signature(cls.__init__).parameters
    accepted = [n for n in sig if n not in ("self", "level")]
    open_kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.values())
    for key in params:
        if key not in accepted and not open_kwargs:
            raise VPRBenchError(
                f"perturbation '{name}' has no parameter '{key}'{did_you_mean(key, accepted)}"
            )
    return cls(**params) if level is None else cls(level, **params)
