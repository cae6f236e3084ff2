"""On-disk render cache: chunks of rendered panoramas plus a manifest, written atomically.

Layout: ``<cache_dir>/<env>-<fingerprint[:12]>/manifest.json`` and one ``.npy`` per chunk
of up to ``CHUNK`` consecutive images of a sequence. The manifest records each chunk's
keys, shape and SHA-256; a chunk that is missing, truncated or altered fails the check
and is rendered again.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from vprbench.results import write_atomic, write_text

CHUNK = 64


def _digest(images: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(images).data).hexdigest()


class RenderCache:
    """Chunk store of one world (one fingerprint)."""

    def __init__(self, root: Path, name: str, fingerprint: str, meta: dict[str, Any]) -> None:
        self.dir = Path(root) / f"{name}-{fingerprint[:12]}"
        self.fingerprint = fingerprint
        self.meta = meta
        self.manifest_path = self.dir / "manifest.json"

    def _manifest(self) -> dict[str, Any]:
        try:
            data = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError):
            return {}
        if not isinstance(data, dict) or data.get("fingerprint") != self.fingerprint:
            return {}
        return data

    def load(self, chunk: str, keys: list[str], shape: tuple[int, ...]) -> np.ndarray | None:
        """The cached images of ``chunk`` if present and intact, else None."""
        entry = self._manifest().get("chunks", {}).get(chunk)
        if not entry or entry.get("keys") != keys:
            return None
        try:
            images = np.load(self.dir / entry["file"], allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None
        if images.shape != (len(keys), *shape) or images.dtype != np.uint8:
            return None
        if _digest(images) != entry.get("sha256"):
            return None
        return images

    def save(self, chunk: str, keys: list[str], images: np.ndarray) -> None:
        file = f"{chunk}.npy"
        write_atomic(self.dir / file, lambda tmp: np.save(tmp, images, allow_pickle=False))
        manifest = self._manifest() or {"fingerprint": self.fingerprint, **self.meta, "chunks": {}}
        manifest.setdefault("chunks", {})[chunk] = {
            "file": file,
            "keys": keys,
            "shape": list(images.shape),
            "sha256": _digest(images),
        }
        text = json.dumps(manifest, indent=1, sort_keys=True)
        write_text(self.manifest_path, text)
