"""Outputs redrawn only when their inputs changed: a rerun that changes nothing rewrites nothing.

A derived output of a results folder (a figure with its PDF, a pair of tables) is made
under a key, with a digest of everything it is drawn from: the data handed to the
drawing function, the source of the code that draws it (``vprbench/report/``,
``outputs.py``, ``results.py``) and the versions of the libraries that render it.
``.outputs.json`` in the results folder records, per key, that digest and the sha256 of
every file it wrote. A rerun whose digest matches and whose files still hold those bytes
keeps them untouched (bytes and modification time); a changed input, a changed drawing
code, a missing or altered file redraws that output, and only that one.

Text outputs need no index: :func:`vprbench.results.write_atomic` keeps an existing file
whose bytes equal the new ones (compare before replace).

    >>> index = OutputIndex(out_dir)                                  # doctest: +SKIP
    >>> index.produce("bars", (rows, metrics), lambda: plot_bars(rows, path))  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.integrity import file_sha256
from vprbench.results import write_json

__all__ = ["INDEX_FILE", "OutputIndex", "input_digest"]

INDEX_FILE = ".outputs.json"
#: Bumped when the meaning of an entry changes; an index of another version is ignored.
INDEX_VERSION = 1


def _feed(h: Any, value: Any) -> None:
    """Hash ``value`` into ``h`` by content, with its type, so 1, 1.0 and "1" differ."""
    if isinstance(value, pd.DataFrame):
        h.update(b"frame")
        _feed(h, [str(c) for c in value.columns])
        # values, not dtype names: a column read back from CSV may be "str" where the
        # computed one was "object", with the same strings (and the same figure)
        _feed(h, value.index.to_numpy())
        for column in value.columns:
            _feed(h, value[column].to_numpy())
    elif isinstance(value, pd.Series):
        h.update(b"series")
        _feed(h, value.to_frame())
    elif isinstance(value, np.ndarray):
        h.update(f"array{value.dtype.str}{value.shape}".encode())
        if value.dtype == object:
            items = value.reshape(-1).tolist()
            if all(type(item) is str for item in items):
                # a column of strings in one go (a per-element walk was a warm rerun's
                # largest cost); the NUL starts no per-element encoding, so none collide
                h.update(b"\0strs" + json.dumps(items).encode())
            else:  # None, NaN, mixed: by type and repr, one per element
                for item in items:
                    _feed(h, item)
        else:
            h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, Mapping):
        h.update(b"map%d" % len(value))
        for key in sorted(value, key=str):
            _feed(h, str(key))
            _feed(h, value[key])
    elif isinstance(value, (list, tuple)):
        h.update(b"seq%d" % len(value))
        for item in value:
            _feed(h, item)
    elif isinstance(value, float):
        h.update(b"f" + np.float64(value).tobytes())  # exact, NaN included
    elif isinstance(value, (str, int, bool, type(None), np.generic, Path)):
        h.update(f"{type(value).__name__}:{value!r}|".encode())
    else:  # by repr: one that shows an address only redraws every time, never wrongly reuses
        h.update(f"{type(value).__qualname__}:{value!r}|".encode())


def input_digest(*parts: Any) -> str:
    """sha256 of ``parts`` by content (frames, arrays, mappings, sequences, scalars)."""
    h = hashlib.sha256()
    _feed(h, list(parts))
    return h.hexdigest()


@lru_cache(maxsize=1)
def drawing_code() -> str:
    """A digest of the code that draws and writes outputs and of the libraries it uses.

    Any change to it redraws every output (the figures could look different).
    """
    from importlib import metadata

    root = Path(__file__).resolve().parent
    files = sorted((root / "report").rglob("*.py")) + [
        root / name for name in ("outputs.py", "results.py", "metrics.py", "stats.py")
    ]
    h = hashlib.sha256()
    for path in files:
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    for package in ("matplotlib", "numpy", "pandas", "seaborn"):
        try:
            h.update(f"{package}={metadata.version(package)};".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{package}=none;".encode())
    return h.hexdigest()


class OutputIndex:
    """Which outputs of ``out_dir`` were made from which inputs (``.outputs.json``)."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / INDEX_FILE
        self.entries: dict[str, dict[str, Any]] = {}
        self.kept: list[str] = []  # keys reused by this run
        self.made: list[str] = []  # keys (re)drawn by this run
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return  # none yet, or unreadable: everything is redrawn
        if isinstance(data, dict) and data.get("version") == INDEX_VERSION:
            entries = data.get("entries")
            self.entries = entries if isinstance(entries, dict) else {}

    def _intact(self, entry: Any, digest: str) -> list[Path] | None:
        """The entry's files if it was made from ``digest`` and every file is unaltered."""
        if not isinstance(entry, dict) or entry.get("inputs") != digest:
            return None
        files = entry.get("files")
        if not isinstance(files, dict) or not files:
            return None
        paths = []
        for name, sha in files.items():
            path = self.out_dir / name
            if not path.is_file() or file_sha256(path) != sha:
                return None
            paths.append(path)
        return paths

    def produce(
        self, key: str, inputs: Any, make: Callable[[], Path | Iterable[Path] | None]
    ) -> list[Path]:
        """The files of output ``key``: kept if made from the same ``inputs``, else ``make()``.

        ``make`` writes the files and returns their paths (a PNG's PDF twin is added).
        """
        digest = input_digest(drawing_code(), key, inputs)
        kept = self._intact(self.entries.get(key), digest)
        if kept is not None:
            self.kept.append(key)
            returned = self.entries[key].get("returned") or []
            return [self.out_dir / name for name in returned]  # as make() returned them
        made = make()
        paths = [] if made is None else [made] if isinstance(made, Path) else list(made)
        files = {}
        for path in paths:
            for each in (path, path.with_suffix(".pdf")) if path.suffix == ".png" else (path,):
                if each.is_file():
                    files[each.relative_to(self.out_dir).as_posix()] = file_sha256(each)
        if files:
            returned = [p.relative_to(self.out_dir).as_posix() for p in paths]
            self.entries[key] = {"inputs": digest, "files": files, "returned": returned}
        else:
            self.entries.pop(key, None)
        self.made.append(key)
        self.save()  # at once: a run stopped later still reuses what it drew
        return paths

    def save(self) -> Path:
        """Write the index (unchanged bytes leave the file as it was)."""
        return write_json(self.path, {"version": INDEX_VERSION, "entries": self.entries})


#: Manifest entries that describe one invocation rather than what the outputs hold: its
#: clock, its memory, its cache counters, which cells it resumed, its thread count, the
#: models it trained (none when every cell was resumed) and the seal over all of it.
RUN_ONLY = (
    "started",
    "finished",
    "stage_seconds",
    "peak_memory",
    "cache",
    "cells_resumed",
    "execution",
    "training",
    "sha256",
)


def unchanged_manifest(path: Path, manifest: dict[str, Any]) -> dict[str, Any] | None:
    """The intact manifest at ``path`` when it says all ``manifest`` says beyond ``RUN_ONLY``.

    For a rerun that computed nothing (every cell resumed): its manifest would differ
    from the stored one only in the run's clock and counters, so the stored one (the
    record of the run that made these outputs) is kept, and with it every file made from
    it (``results.json``, the report). None: write the new one.
    """
    from vprbench.integrity import unseal

    try:
        stored = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if unseal(stored) is not None:
        return None  # damaged or unsealed: replace it

    def body(data: dict[str, Any]) -> Any:
        return json.loads(
            json.dumps({k: v for k, v in data.items() if k not in RUN_ONLY}, default=str)
        )

    return stored if body(stored) == body(manifest) else None
