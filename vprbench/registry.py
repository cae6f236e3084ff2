"""One registry mechanism for every plug-in kind (datasets, environments, describers, ...).

A registry maps names to objects. Entries may be registered eagerly (a decorator or
``add``) or lazily as ``"module:attr"`` strings that are imported on first use, so a
package listing does not import torch. Any ``"module:attr"`` reference that is not a
registered name resolves too: that is how users plug in their own code from a
protocol without editing the package. Installed packages may also add entries via the
``vprbench.<kind>`` entry-point group.

    >>> describers = Registry("describer")
    >>> @describers.register("raw")
    ... class Raw: ...
    >>> describers.get("raw") is Raw
    True
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from vprbench.errors import RegistryError

T = TypeVar("T")


def import_reference(ref: str) -> Any:
    """Import ``"package.module:attr"`` (attr may be dotted) and return the object."""
    module_name, _, attr = ref.partition(":")
    if not module_name or not attr:
        raise RegistryError(f"'{ref}' is not a 'module:attr' reference")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise RegistryError(f"cannot import module '{module_name}' of '{ref}': {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise RegistryError(f"module '{module_name}' has no attribute '{attr}'") from None
    return obj


class Registry(Generic[T]):
    """Name -> object table for one plug-in kind, with lazy entries and suggestions."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, T | str] = {}
        self._entry_points_loaded = False

    def register(self, name: str, obj: T | str | None = None) -> Callable[[T], T] | None:
        """Register ``obj`` under ``name``; without ``obj``, return a decorator."""
        if obj is not None:
            self._add(name, obj)
            return None

        def decorator(target: T) -> T:
            self._add(name, target)
            return target

        return decorator

    def _add(self, name: str, obj: T | str) -> None:
        if name in self._entries and self._entries[name] is not obj:
            raise RegistryError(f"{self.kind} '{name}' is already registered")
        self._entries[name] = obj

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in entry_points(group=f"vprbench.{self.kind}"):
            if ep.name not in self._entries:
                self._entries[ep.name] = ep.value

    def names(self) -> list[str]:
        self._load_entry_points()
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load_entry_points()
        return name in self._entries or (isinstance(name, str) and ":" in name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def check(self, name: str) -> None:
        """Raise a RegistryError with a did-you-mean suggestion if ``name`` is unknown.

        ``"module:attr"`` references are not imported here (validation stays cheap);
        they are checked when resolved.
        """
        self._load_entry_points()
        if name in self._entries or ":" in name:
            return
        close = difflib.get_close_matches(name, self._entries, n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        known = ", ".join(sorted(self._entries))
        raise RegistryError(f"unknown {self.kind} '{name}'{hint} (known: {known})")

    def get(self, name: str) -> T:
        """Resolve a registered name or a ``"module:attr"`` reference."""
        self.check(name)
        entry = self._entries.get(name, name)
        if isinstance(entry, str):
            entry = import_reference(entry)
            if name in self._entries:
                self._entries[name] = entry
        return entry  # type: ignore[return-value]
