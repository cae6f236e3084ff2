"""A results folder belongs to one protocol: runs of different protocols never mix.

The folder's owner is the protocol hash written in ``.protocol_hash`` when a run starts
(or, for folders written before that file existed, the ``protocol_hash`` of its
``manifest.json``). A run with another hash refuses before doing any work, unless asked
to ``overwrite``: then every output of the old run is removed first. What is kept is
what is checked before it is reused, so it can never leak a stale number: ``cells/``
(each cell's records carry the hash of everything the cell depends on and are only
resumed on an exact match), ``checkpoints/`` (keyed by their training config) and the
shared render/descriptor cache (which lives outside the folder by default).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from vprbench.errors import VPRBenchError
from vprbench.results import write_text

__all__ = ["KEPT", "MARKER", "FolderInUse", "claim", "owner"]

MARKER = ".protocol_hash"
#: Entries an overwrite keeps: caches whose entries are verified before reuse.
#: The run lock is held while an overwrite clears, so it stays too.
KEPT = ("cells", "checkpoints", "cache", ".vprbench.lock", ".vprbench.lock.holder")


class FolderInUse(VPRBenchError):
    """The results folder holds the results of another protocol."""

    exit_code = 2


def owner(out_dir: Path) -> str | None:
    """The protocol hash the folder's results belong to, or None for a new folder."""
    marker = Path(out_dir) / MARKER
    if marker.is_file():
        return marker.read_text().strip() or None
    manifest = Path(out_dir) / "manifest.json"
    if manifest.is_file():
        try:
            return json.loads(manifest.read_text()).get("protocol_hash")
        except (OSError, ValueError, AttributeError):
            return None
    return None


def claim(out_dir: Path, protocol_hash: str, overwrite: bool = False) -> list[Path]:
    """Make ``out_dir`` this protocol's folder; return what an overwrite removed.

    Raises :class:`FolderInUse` (one line naming the folder and both ways out) when the
    folder belongs to another protocol and ``overwrite`` is False.
    """
    out_dir = Path(out_dir)
    current = owner(out_dir)
    removed: list[Path] = []
    if current is not None and current != protocol_hash:
        if not overwrite:
            raise FolderInUse(
                f"{out_dir}: holds the results of another protocol (hash {current[:12]}, this "
                f"run's is {protocol_hash[:12]}); give this run its own folder with "
                "--set name=NEW_NAME, or replace the old results with --overwrite"
            )
        removed = clear(out_dir)
    elif overwrite and out_dir.is_dir():
        removed = clear(out_dir)
    write_text(out_dir / MARKER, protocol_hash + "\n")
    return removed


def clear(out_dir: Path) -> list[Path]:
    """Remove every output in ``out_dir`` except the verified caches (``KEPT``)."""
    removed = []
    for entry in sorted(Path(out_dir).iterdir()):
        if entry.name in KEPT:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
        removed.append(entry)
    return removed
