"""The files a describer reads while it is built: found, not declared.

A describer's fingerprint must change when anything that made it changes. Its code is
hashed (:mod:`~vprbench.describe.fingerprint`) and the tensors of a torch ``model``
too, but a plug-in can also read a weights file into a numpy array, or a subclass of a
built-in can load its own file on top of the built-in's declared one: neither is seen
by a tensor hash or by ``build_inputs``. So every construction of a describer is
watched (:func:`watched`, applied to each ``__init__`` by
:class:`~vprbench.describe.Describer`): a Python audit hook (PEP 578) notes each file
opened for reading while it runs, and each is hashed once the describer is built.

Files that count: every regular file opened for reading, except

- code (``.py``, ``.pyc``, extension modules): the code hash covers it;
- the Python installation (standard library, installed distributions): they count by
  the versions every result records, and a first build that imports a library would
  otherwise differ from the next one, which does not;
- ``/proc``, ``/sys`` and ``/dev``.

What no audit hook sees (a file read by C code: OpenCV's ``imread``, ONNX Runtime's own
loader, a memory map made outside Python) must be declared by the class, in
``build_inputs`` or ``weights_hash``.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vprbench.describe.fingerprint import installation_file
from vprbench.seals import file_sha256

__all__ = ["BUILD_READS", "build_reads", "watched"]

#: The attribute of a built describer holding ``{path: sha256}`` of the files it read.
BUILD_READS = "_vprbench_build_reads"
_CODE_SUFFIXES = frozenset({".py", ".pyc", ".pyo", ".pyd", ".so", ".dylib", ".dll", ".pth"})
_SYSTEM = ("/proc/", "/sys/", "/dev/")
_WRITES = os.O_WRONLY | os.O_RDWR | os.O_APPEND | os.O_CREAT
_local = threading.local()  # the files of the build running in this thread (None: none)
_installed = threading.Lock()
_hooked = False


def _hook(event: str, args: tuple[Any, ...]) -> None:
    if event != "open":
        return
    files = getattr(_local, "files", None)
    if files is None:
        return
    try:  # an audit hook that raises would fail the open it watches
        path, mode, flags = args
        if path is None or isinstance(path, int):
            return
        if isinstance(mode, str) and any(c in mode for c in "wax+"):
            return
        if mode is None and isinstance(flags, int) and flags & _WRITES:
            return
        files.add(os.fsdecode(os.fspath(path)))
    except Exception:  # whatever the arguments, the open goes on
        pass


def _install() -> None:
    global _hooked
    with _installed:  # an audit hook cannot be removed: one for the process
        if not _hooked:
            sys.addaudithook(_hook)
            _hooked = True


def _counts(name: str) -> Path | None:
    """The file ``name`` as it counts for a fingerprint, or None (see the module docstring)."""
    if name.startswith(_SYSTEM):
        return None
    path = Path(name)
    if path.suffix in _CODE_SUFFIXES:
        return None
    try:
        path = path.resolve()
        if not path.is_file():
            return None
    except OSError:
        return None
    if any(p.suffix in (".dist-info", ".egg-info") for p in path.parents):
        return None
    return None if installation_file(path) else path


def build_reads(files: set[str]) -> dict[str, str]:
    """``{path: sha256}`` of the files in ``files`` that count (sorted by path)."""
    found = {p for p in map(_counts, files) if p is not None}
    out = {}
    for path in sorted(found):
        try:
            out[str(path)] = file_sha256(path)
        except OSError:  # gone since it was read: it made this describer all the same
            out[str(path)] = "unreadable"
    return out


def watched(init: Callable[..., None]) -> Callable[..., None]:
    """``init`` (a describer's ``__init__``) noting the files it reads on the instance,
    under :data:`BUILD_READS`. Nested ``__init__`` calls (``super().__init__``, or a
    describer built inside another) count for the outermost one."""
    if getattr(init, "__vprbench_watched__", False):
        return init

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        if getattr(_local, "files", None) is not None:  # inside an outer build
            init(self, *args, **kwargs)
            return
        _install()
        _local.files = files = set()
        try:
            init(self, *args, **kwargs)
        finally:
            _local.files = None
        object.__setattr__(self, BUILD_READS, build_reads(files))

    wrapper.__vprbench_watched__ = True  # type: ignore[attr-defined]
    return wrapper
