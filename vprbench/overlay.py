"""A cache on a read-only disk, used through a writable overlay.

Teams reuse work through a shared cache that is often read-only where it is read (a CI
artefact, a cluster's NFS export). A run opens such a cache for reading: the overlay (a
folder the user names with ``--cache-overlay``, else a temporary one removed after the
run) gets a symbolic link to every file of the cache, and the run uses the overlay as
its cache. Every entry the cache holds is reused through its link, verified on read as
any cache entry is; what is missing is computed and written into the overlay only,
because every cache writer writes a temporary file and renames it over the path, which
replaces a link and never touches the file it pointed to. The cache itself is never
written, not even its lock.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from vprbench.errors import ResourceError
from vprbench.faults import HOLDER_NAME, LOCK_NAME, check_writable
from vprbench.runlog import log

__all__ = ["usable_cache"]

#: what a folder we may not write into says when probed
_READ_ONLY = {errno.EROFS, errno.EACCES, errno.EPERM}


def _read_only(folder: Path) -> bool:
    """Whether ``folder`` exists and can be read but not written."""
    if not folder.is_dir() or not os.access(folder, os.R_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".vprbench-probe.", suffix=".tmp")
    except OSError as exc:
        return exc.errno in _READ_ONLY
    os.close(fd)
    Path(probe).unlink(missing_ok=True)
    return False


def _link_tree(base: Path, top: Path) -> int:
    """Link every file of ``base`` into ``top`` where ``top`` has none of its own;
    returns how many files of ``base`` ``top`` reuses."""
    reused = 0
    for root, dirs, files in os.walk(base):
        dirs[:] = [d for d in dirs if not d.startswith(".")]  # staging and temporaries
        here = top / Path(root).relative_to(base)
        here.mkdir(parents=True, exist_ok=True)
        for name in files:
            if name in (LOCK_NAME, HOLDER_NAME) or name.startswith("."):
                continue
            source, target = Path(root, name).absolute(), here / name
            if target.is_symlink() and not target.exists():
                target.unlink()  # a link into an older state of the cache
            if not target.exists():
                target.symlink_to(source)
            reused += target.is_symlink() and target.resolve() == source.resolve()
    return reused


@contextlib.contextmanager
def usable_cache(cache_dir: Path, overlay: Path | None = None) -> Iterator[Path]:
    """The cache folder a run writes into: ``cache_dir`` itself when it is writable and
    no ``overlay`` is named, else an overlay over it (see the module docstring)."""
    cache_dir = Path(cache_dir)
    if overlay is None and not _read_only(cache_dir):
        yield cache_dir
        return
    if overlay is not None and Path(overlay).absolute() == cache_dir.absolute():
        raise ResourceError(f"--cache-overlay {overlay}: must be another folder than the cache")
    temporary = None
    if overlay is None:
        temporary = Path(tempfile.mkdtemp(prefix="vprbench-cache-overlay-"))
        top, where = temporary, "computed for this run only (--cache-overlay DIR keeps it)"
    else:
        top = check_writable(Path(overlay), "cache overlay")
        where = f"written to the overlay {top}"
    try:
        links = _link_tree(cache_dir, top) if cache_dir.is_dir() else 0
        log.warning(
            "warning: the cache %s is %s: reusing the %d files it holds, what is missing is %s",
            cache_dir, "read-only" if overlay is None else "read only here", links, where,
        )  # fmt: skip
        yield top
    finally:
        if temporary is not None:
            shutil.rmtree(temporary, ignore_errors=True)
