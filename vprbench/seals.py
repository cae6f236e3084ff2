"""Digests that vouch for what a run persists, checked before anything is reused.

- sealed JSON (:func:`seal`, :func:`unseal`): an embedded ``"sha256"`` over the
  canonical JSON of every other key (``selection.json``, ``manifest.json``, the
  fingerprint memo, cell-record sidecars);
- files with a sidecar digest ``<file>.sha256`` (:func:`write_sidecar_digest`,
  :func:`sidecar_damage`): training checkpoints and ONNX exports.

Nothing here knows what the files mean, so every layer may use it (a describer's
backend as much as a run); :mod:`vprbench.integrity` adds what is checked of a run's
records and descriptors.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from vprbench.results import write_atomic

__all__ = [
    "file_sha256",
    "read_sidecar_digest",
    "remove_with_sidecar",
    "seal",
    "sidecar_damage",
    "unseal",
    "write_sidecar_digest",
]


# ----------------------------------------------------------------------------- sealed JSON


def _canonical(data: Any) -> bytes:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str).encode()


def seal(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` plus ``"sha256"``: the digest of the canonical JSON of the other keys."""
    body = {k: v for k, v in data.items() if k != "sha256"}
    # round trip first, so the digest is that of what a reader will parse
    body = json.loads(json.dumps(body, default=str))
    return {**body, "sha256": hashlib.sha256(_canonical(body)).hexdigest()}


def unseal(data: Any, *, required: bool = True) -> str | None:
    """What is wrong with a sealed object, or None when its digest matches.

    ``required=False`` accepts an object with no seal at all (files of older versions).
    """
    if not isinstance(data, dict):
        return "not a JSON object"
    if "sha256" not in data:
        return "no checksum" if required else None
    body = {k: v for k, v in data.items() if k != "sha256"}
    if hashlib.sha256(_canonical(body)).hexdigest() != data["sha256"]:
        return "checksum mismatch (edited or damaged)"
    return None


# ----------------------------------------------------------------------------- checkpoints


def file_sha256(path: Path) -> str:
    hasher = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


def _digest_path(path: Path) -> Path:
    return Path(path).with_name(Path(path).name + ".sha256")


def write_sidecar_digest(path: Path, digest: str) -> None:
    """The sidecar ``<file>.sha256`` (written after the file itself)."""
    write_atomic(_digest_path(path), lambda tmp: tmp.write_text(f"{digest}  {Path(path).name}\n"))


def read_sidecar_digest(path: Path) -> str | None:
    try:
        text = _digest_path(path).read_text().split()
    except (OSError, UnicodeDecodeError):
        return None
    return text[0] if text and len(text[0]) == 64 else None


def sidecar_damage(path: Path, data: bytes | None = None) -> str | None:
    """Why the file at ``path`` must not be used, or None when it matches its sidecar
    digest; ``data``: its bytes, when the caller has read them already."""
    path = Path(path)
    if data is None and not path.is_file():
        return "missing"
    expected = read_sidecar_digest(path)
    if expected is None:
        return "no checksum"
    try:
        actual = hashlib.sha256(data).hexdigest() if data is not None else file_sha256(path)
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    return None if actual == expected else "checksum mismatch"


def remove_with_sidecar(path: Path) -> None:
    Path(path).unlink(missing_ok=True)
    _digest_path(path).unlink(missing_ok=True)
