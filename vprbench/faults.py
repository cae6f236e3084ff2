"""Environment faults: one clear line instead of a traceback, and nothing half-written.

- :func:`os_error_line` turns an OSError (disk full, read-only, not a directory, name
  too long, permission denied) into one line naming the path and the cause;
  :func:`vprbench.results.write_atomic` raises it as a :class:`ResourceError` (exit 2)
  after removing its temporary file.
- :func:`check_writable` is called on the results and cache folders before any work
  (rendering, describing), so a read-only folder is found in a second, not an hour.
- :func:`clean_stale_temporaries` removes what a killed writer left behind (the
  ``.<name>.<random><suffix>`` temporaries of ``write_atomic``, ``*.tmp``); it runs
  while the folder's lock is held, so no live writer's temporary is touched.
- :func:`folder_lock`: one lock per results folder and per cache (``filelock``), so two
  runs never do the same work twice or interleave their writes. The second waits, after
  saying who holds the lock (pid, host, start time, from ``.vprbench.lock.holder``), or
  gives up after ``timeout`` seconds with exit 2.
- :func:`sigterm_as_interrupt`: SIGTERM behaves like Ctrl-C (finished cells are kept,
  a rerun resumes).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vprbench.errors import ResourceError

__all__ = [
    "LOCK_NAME",
    "check_writable",
    "clean_stale_temporaries",
    "folder_lock",
    "os_error_line",
    "remove_if_only_lock",
    "sigterm_as_interrupt",
]

LOCK_NAME = ".vprbench.lock"
HOLDER_NAME = ".vprbench.lock.holder"
_CAUSES = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "the path is a folder",
    errno.ENAMETOOLONG: "file name too long",
    errno.EEXIST: "a file of that name is in the way",
    errno.ENOENT: "no such file or folder",
    errno.EIO: "input/output error",
}
# mkstemp's temporaries: ".<name>.<8 random chars><suffix>" (see write_atomic)
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?$")


def os_error_line(exc: OSError, path: Path | str | None = None, doing: str = "write") -> str:
    """``cannot write <path>: <cause>``; the cause in words, with the errno name."""
    where = path if path is not None else (exc.filename or "?")
    cause = _CAUSES.get(exc.errno or -1, exc.strerror or str(exc))
    code = errno.errorcode.get(exc.errno or -1)
    return f"cannot {doing} {where}: {cause}" + (f" ({code})" if code else "")


def check_writable(folder: Path, what: str) -> Path:
    """Create ``folder`` if needed and prove a file can be written there; else ResourceError."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".vprbench-probe.", suffix=".tmp")
        try:
            os.write(fd, b"ok")
            os.fsync(fd)
        finally:
            os.close(fd)
            Path(probe).unlink(missing_ok=True)
    except OSError as exc:
        raise ResourceError(f"the {what} is not usable: {os_error_line(exc, folder)}") from None
    return folder


def clean_stale_temporaries(folder: Path) -> list[Path]:
    """Remove leftover temporaries under ``folder`` (call it with the folder's lock held)."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for root, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if not d.startswith(".")]  # e.g. a bless staging folder
        for name in files:
            if name in (LOCK_NAME, HOLDER_NAME):
                continue
            if name.endswith(".tmp") or (name.startswith(".") and _TEMPORARY.match(name)):
                path = Path(root) / name
                with contextlib.suppress(OSError):
                    path.unlink()
                    removed.append(path)
    return removed


def remove_if_only_lock(folder: Path) -> None:
    """Remove ``folder`` when it holds nothing but the lock files (a run that did nothing)."""
    folder = Path(folder)
    try:
        if {p.name for p in folder.iterdir()} <= {LOCK_NAME, HOLDER_NAME}:
            for name in (LOCK_NAME, HOLDER_NAME):
                (folder / name).unlink(missing_ok=True)
            folder.rmdir()
    except OSError:
        pass  # not ours to clean, or already gone


def _holder_text(folder: Path) -> str:
    try:
        info = json.loads((folder / HOLDER_NAME).read_text())
        return f"pid {info['pid']} on {info['host']} (since {info['since']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


@contextlib.contextmanager
def folder_lock(folder: Path, what: str, timeout: float | None = None) -> Iterator[None]:
    """Hold ``<folder>/.vprbench.lock`` for the block; wait (or give up after ``timeout`` s)."""
    from filelock import FileLock, Timeout

    folder = check_writable(folder, what)
    lock = FileLock(str(folder / LOCK_NAME))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        holder = _holder_text(folder)
        wait = "" if timeout is None else f" up to {timeout:g} s"
        print(
            f"vprbench: the {what} {folder} is in use by {holder}; waiting{wait}", file=sys.stderr
        )
        try:
            lock.acquire(timeout=-1 if timeout is None else timeout)
        except Timeout:
            raise ResourceError(
                f"the {what} {folder} is in use by {holder}; gave up after {timeout:g} s "
                "(--lock-timeout)"
            ) from None
    except OSError as exc:
        raise ResourceError(f"cannot lock the {what}: {os_error_line(exc, folder)}") from None
    holder = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": " ".join(sys.argv[:3]),
    }
    try:
        with contextlib.suppress(OSError):
            (folder / HOLDER_NAME).write_text(json.dumps(holder) + "\n")
        yield
    finally:
        with contextlib.suppress(OSError):
            (folder / HOLDER_NAME).unlink()
        lock.release()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (so it is handled like Ctrl-C)."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt("SIGTERM")

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
