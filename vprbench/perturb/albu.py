"""Any albumentations transform as a perturbation, reseeded for every image.

albumentations is imported on first use, so importing vprbench stays cheap.
"""

from __future__ import annotations

import inspect
import random
from collections.abc import Mapping
from typing import Any

import numpy as np

from vprbench.errors import VPRBenchError, excerpt
from vprbench.perturb.base import PERTURBATIONS, Perturbation, did_you_mean


def _albumentations_class(transform: str) -> type:
    import albumentations as A

    cls = getattr(A, transform, None) if transform.isidentifier() else None
    if not (isinstance(cls, type) and issubclass(cls, A.BasicTransform)):
        names = [
            n for n, c in vars(A).items() if isinstance(c, type) and issubclass(c, A.BasicTransform)
        ]
        raise VPRBenchError(
            f"unknown albumentations transform '{excerpt(transform)}'"
            f"{did_you_mean(transform[:200], names)}"
        )
    return cls


def _transform_params(cls: type) -> dict[str, inspect.Parameter]:
    sig = inspect.signature(cls.__init__)
    kinds = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return {n: p for n, p in sig.parameters.items() if n != "self" and p.kind not in kinds}


@PERTURBATIONS.register("albumentations")
class Albumentations(Perturbation):
    """An albumentations transform ``transform(**params, p=1)`` reseeded for every image.

    Protocol form: ``{name: albumentations, level: 1, params: {transform: RandomFog,
    params: {fog_coef_range: [0.3, 0.5]}}}``. ``level`` 0 is the identity; with
    ``level_param`` the level is written into that transform parameter (as
    ``(level, level)`` where the parameter's default is a range), otherwise any
    non-zero level applies ``params`` as given. Parameter names are checked against the
    transform's ``__init__`` (albumentations itself only warns). Before each image the
    transform's numpy and Python generators are replaced with ones seeded from the
    image's rng (``set_random_state``), so outputs do not depend on call order; one
    instance is therefore not safe to share between threads.
    """

    name = "albumentations"

    def __init__(
        self,
        level: float = 1,
        transform: str = "",
        params: Mapping[str, Any] | None = None,
        level_param: str | None = None,
    ) -> None:
        if not isinstance(transform, str):
            raise VPRBenchError(
                f"albumentations transform must be a class name, got {type(transform).__name__}"
            )
        if params is not None and not isinstance(params, Mapping):
            raise VPRBenchError(
                f"albumentations {transform}: params must be a mapping of the transform's "
                f"parameters, got {type(params).__name__}"
            )
        if level_param is not None and not isinstance(level_param, str):
            raise VPRBenchError(
                f"albumentations {transform}: level_param must be a parameter name, got "
                f"{type(level_param).__name__}"
            )
        params = dict(params or {})
        cls = _albumentations_class(transform)
        allowed = _transform_params(cls)
        for key in [*params, *([level_param] if level_param else [])]:
            if key == "p":
                raise VPRBenchError(f"{transform}: 'p' is fixed at 1.0 by the benchmark")
            if key not in allowed:
                raise VPRBenchError(
                    f"albumentations {transform} has no parameter '{key}'"
                    f"{did_you_mean(key, list(allowed))} (parameters: {', '.join(allowed)})"
                )
        extra = {"transform": transform, "params": params}
        if level_param is not None:
            extra["level_param"] = level_param
        super().__init__(level, **extra)
        kwargs = dict(params)
        if level_param is not None:
            default = allowed[level_param].default
            kwargs[level_param] = (level, level) if isinstance(default, tuple) else level
        try:
            self.transform = cls(**kwargs, p=1.0)
        except Exception as exc:  # pydantic ValidationError, TypeError, ValueError
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            if len(lines) >= 3 and "validation error" in lines[0]:  # pydantic's, in a ValueError
                lines = [f"{lines[1]}: {lines[2].split(' [type=')[0]}"]
            why = "; ".join(lines)
            raise VPRBenchError(
                f"albumentations {transform}{excerpt(kwargs, 120)}: {excerpt(why, 200)}"
            ) from None

    def _fingerprint_extra(self) -> dict[str, Any]:
        import albumentations as A

        return {"albumentations": A.__version__}

    def _apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        np_seed, py_seed = (int(s) for s in rng.integers(0, 2**63, size=2))
        self.transform.set_random_state(np.random.default_rng(np_seed), random.Random(py_seed))
        return np.ascontiguousarray(self.transform(image=image)["image"])
