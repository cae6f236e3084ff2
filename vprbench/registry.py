"""One registry mechanism for every plug-in kind (datasets, environments, describers, ...).

A registry maps names to objects. Entries may be registered eagerly (a decorator or
``add``) or lazily as ``"module:attr"`` strings that are imported on first use, so a
package listing does not import torch. Any ``"module:attr"`` reference that is not a
registered name resolves too: that is how users plug in their own code from a
protocol without editing the package. Installed packages may also add entries via the
``vprbench.<kind>s`` entry-point group (``vprbench.describers``, ``vprbench.losses``,
``vprbench.perturbations``, ...; the singular ``vprbench.<kind>`` is read too).

A ``"module:attr"`` module that is not importable from ``sys.path`` is looked for in
the folders of the protocol files loaded so far and in the working directory (see
:func:`add_search_path`), so a plug-in next to its protocol needs no ``PYTHONPATH``.
``Registry.origin`` says where each entry came from (built-in, an entry point's
distribution, a module file).

    >>> describers = Registry("describer")
    >>> @describers.register("raw")
    ... class Raw: ...
    >>> describers.get("raw") is Raw
    True
"""

from __future__ import annotations

import difflib
import importlib
import os
import sys
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Generic, TypeVar

from vprbench.errors import RegistryError, excerpt

T = TypeVar("T")

#: Folders searched, after ``sys.path``, for a ``"module:attr"`` plug-in module.
_SEARCH_PATHS: list[Path] = []


def add_search_path(folder: str | Path) -> None:
    """Let ``"module:attr"`` references import modules from ``folder`` (a protocol's folder).

    The folder is only put on ``sys.path`` (at its end, so installed modules keep
    precedence) when a reference is not importable otherwise.
    """
    path = Path(folder).resolve()
    if path not in _SEARCH_PATHS:
        _SEARCH_PATHS.append(path)


def _import_module(module_name: str) -> Any:
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        top = module_name.split(".")[0]
        if exc.name not in (top, module_name) and not module_name.startswith(f"{exc.name}."):
            raise  # the plug-in was found but one of its own imports is missing
        added = False
        for folder in [*_SEARCH_PATHS, Path(os.getcwd()).resolve()]:
            if str(folder) not in sys.path and (
                (folder / f"{top}.py").is_file() or (folder / top).is_dir()
            ):
                sys.path.append(str(folder))
                added = True
        if not added:
            raise
        importlib.invalidate_caches()
        return importlib.import_module(module_name)


def import_reference(ref: str) -> Any:
    """Import ``"package.module:attr"`` (attr may be dotted) and return the object."""
    module_name, _, attr = ref.partition(":")
    if not module_name or not attr:
        raise RegistryError(f"'{excerpt(ref)}' is not a 'module:attr' reference")
    try:
        obj: Any = _import_module(module_name)
    except ImportError as exc:
        raise RegistryError(
            f"cannot import module '{excerpt(module_name)}' of '{excerpt(ref)}': "
            f"{excerpt(str(exc), 120)} (looked in sys.path, the protocol's folder and the "
            "working directory)"
        ) from None
    except Exception as exc:  # the plug-in module itself raised while being imported
        raise RegistryError(
            f"importing module '{excerpt(module_name)}' of '{excerpt(ref)}' failed: "
            f"{type(exc).__name__}: {excerpt(str(exc), 120)}"
        ) from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            names = [n for n in dir(obj) if not n.startswith("_")]
            close = difflib.get_close_matches(part[:200], names, n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise RegistryError(
                f"module '{excerpt(module_name)}' has no attribute '{excerpt(attr)}'{hint}"
            ) from None
    return obj


def _module_origin(module_name: str) -> str:
    if module_name == "vprbench" or module_name.startswith("vprbench."):
        return "built-in"
    module = sys.modules.get(module_name)
    path = getattr(module, "__file__", None)
    return f"module {path}" if path else f"module {module_name}"


class Registry(Generic[T]):
    """Name -> object table for one plug-in kind, with lazy entries and suggestions.

    ``expect`` (a predicate, described by ``expected``) checks what a name resolves
    to, so a reference to the wrong kind of object (``dataset.environment=json:loads``)
    is a one-line error instead of a crash later.
    """

    def __init__(
        self,
        kind: str,
        expect: Callable[[Any], bool] | None = None,
        expected: str = "",
    ) -> None:
        self.kind = kind
        self._entries: dict[str, T | str] = {}
        self._origins: dict[str, str] = {}
        self._entry_points_loaded = False
        self._expect, self._expected = expect, expected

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
        module = obj.partition(":")[0] if isinstance(obj, str) else getattr(obj, "__module__", "")
        self._origins[name] = _module_origin(module or "")

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        plural = f"{self.kind}es" if self.kind.endswith("s") else f"{self.kind}s"
        for group in (f"vprbench.{plural}", f"vprbench.{self.kind}"):
            for ep in entry_points(group=group):
                if ep.name not in self._entries:  # a built-in name keeps its built-in
                    self._entries[ep.name] = ep.value
                    dist = getattr(ep, "dist", None)
                    where = f"{dist.name} {dist.version}" if dist is not None else "?"
                    self._origins[ep.name] = f"entry point {group} of {where} ({ep.value})"

    def reload_entry_points(self) -> None:
        """Read the entry points again (after installing a package into this process)."""
        self._entry_points_loaded = False
        self._load_entry_points()

    def origin(self, name: str) -> str:
        """Where ``name`` comes from: ``built-in``, ``entry point ... of DIST``, ``module FILE``."""
        self._load_entry_points()
        if name in self._origins:
            return self._origins[name]
        if ":" in name:
            self.get(name)
            return _module_origin(name.partition(":")[0])
        self.check(name)
        return "?"

    def module_of(self, name: str) -> str:
        """The module ``name``'s entry comes from, found without importing it ("" when it
        is an object without one)."""
        self.check(name)
        entry = self._entries.get(name, name)
        if isinstance(entry, str):
            return entry.partition(":")[0]
        # a class, a factory function, or an instance (whose class's module it reads)
        module = getattr(entry, "__module__", None)
        return module if isinstance(module, str) else ""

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
        close = difflib.get_close_matches(name[:200], self._entries, n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        known = ", ".join(sorted(self._entries))
        raise RegistryError(f"unknown {self.kind} '{excerpt(name)}'{hint} (known: {known})")

    def get(self, name: str) -> T:
        """Resolve a registered name or a ``"module:attr"`` reference."""
        self.check(name)
        entry = self._entries.get(name, name)
        if isinstance(entry, str):
            entry = import_reference(entry)
            if self._expect is not None and not self._expect(entry):
                raise RegistryError(
                    f"{self.kind} '{excerpt(name)}' resolved to {excerpt(repr(entry))}, which is "
                    f"not {self._expected or 'a ' + self.kind}"
                )
            if name in self._entries:
                self._entries[name] = entry
        return entry  # type: ignore[return-value]
