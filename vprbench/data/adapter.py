"""The adapter base class and registry; adapters turn a data layout into a PlaceSet."""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

from vprbench.data.places import EnvironmentInfo, PlaceSet
from vprbench.registry import Registry


class Adapter:
    """Base class: list environments, describe one cheaply, load one as a PlaceSet."""

    name: ClassVar[str]

    def environments(self) -> list[str]:
        raise NotImplementedError

    def describe_environment(self, environment: str, params: dict[str, Any]) -> EnvironmentInfo:
        """Validate ``environment`` and ``params`` without loading images.

        Its ``camera`` (vprbench/data/camera.py) must be the ``meta["camera"]`` that
        ``load`` gives: validation checks a ``view`` against the one, a run binds the other.
        """
        raise NotImplementedError

    def load(
        self, environment: str, params: dict[str, Any], cache_dir: Path, progress: bool = False
    ) -> PlaceSet:
        raise NotImplementedError


ADAPTERS: Registry[Adapter] = Registry(
    "dataset", expect=lambda obj: isinstance(obj, Adapter), expected="a vprbench.data Adapter"
)
ADAPTERS.register("synthetic", "vprbench.data.synthetic:SYNTHETIC")
ADAPTERS.register("cold", "vprbench.data.cold:COLD")
ADAPTERS.register("360loc", "vprbench.data.loc360:LOC360")
ADAPTERS.register("folder", "vprbench.data.folder:FOLDER")
