"""``vprbench export-corruptions``: a protocol's perturbed query sets as files, with checksums.

Other tools can then evaluate on the very bytes vprbench scores. For every environment of
the protocol and every swept perturbation level that touches the queries, the perturbed
query images are written as lossless PNG under::

    <out>/<environment>/clean/<layout path>                   the map and the clean queries
    <out>/<environment>/<perturbation>/<level>/<layout path>  each perturbed query set

``<layout path>`` is the dataset's own: the COLD layout for the synthetic world
(``Train`` / ``Test<Condition>/<room>/img<k>_x<X>_y<Y>_a<A>.png``, as ``vprbench render``
writes it) and the image id (its path in the dataset) with a ``.png`` suffix for file
datasets. ``<out>/manifest.json`` lists every file with its sha256, image id, pose,
perturbation, level and seed, and the protocol hash, suite version and dataset
fingerprint; :func:`verify_export` recomputes the checksums. Perturbations are drawn
exactly as in a run (same seed, same per-image generator, the environment's camera model
bound), so descriptors of the exported files equal those the run computed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from vprbench.errors import ProtocolError, VPRBenchError
from vprbench.protocol import Protocol
from vprbench.results import write_atomic, write_json

MANIFEST = "manifest.json"


def layout_paths(table: pd.DataFrame, adapter: str) -> list[str]:
    """The dataset-layout path (with ``.png``) of each row of a place table."""
    if adapter == "synthetic":
        from vprbench.world.export import cold_file_name, cold_set_name

        index = table.groupby("sequence", sort=False).cumcount().to_numpy()
        return [
            f"{cold_set_name(r.role, r.condition)}/{r.room or 'none'}/"
            + cold_file_name(int(k), r.x, r.y, r.yaw)
            for r, k in zip(table.itertuples(), index, strict=True)
        ]
    return [Path(str(i)).with_suffix(".png").as_posix() for i in table["id"]]


def _write_png(path: Path, image: np.ndarray) -> str:
    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VPRBenchError(f"{path}: could not encode the image as PNG")
    payload = data.tobytes()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda tmp: tmp.write_bytes(payload))
    return hashlib.sha256(payload).hexdigest()


def read_png(path: Path) -> np.ndarray:
    """An exported image back as uint8 RGB (H, W, 3)."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise VPRBenchError(f"{path}: cannot read the exported image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def export_corruptions(
    protocol: Protocol, out_dir: Path, cache_dir: Path, source: str = ""
) -> dict[str, Any]:
    """Write the protocol's perturbed query sets under ``out_dir``; return the manifest."""
    from vprbench.cells import load_environment
    from vprbench.matrix import expand

    if not protocol.sweep.perturbations:
        raise ProtocolError(
            f"{source or 'protocol'}: sweep.perturbations: nothing to export (no perturbation "
            "axis and no sweep.suite)"
        )
    matrix = expand(protocol, source)
    out_dir = Path(out_dir)
    files: dict[str, dict[str, Any]] = {}
    environments: dict[str, Any] = {}
    for env, setting in matrix.settings.items():
        places, map_rows, queries = load_environment(protocol, setting, cache_dir)
        environments[env] = {"fingerprint": places.fingerprint, "camera": places.meta.get("camera")}
        rows = pd.concat([map_rows, queries], ignore_index=True)
        paths = dict(zip(rows["id"], layout_paths(rows, protocol.dataset.adapter), strict=True))
        clean = places.load(rows)  # (N, H, W, 3)
        for image, row in zip(clean, rows.itertuples(), strict=True):
            rel = f"{env}/clean/{paths[row.id]}"
            files[rel] = _entry(row, _write_png(out_dir / rel, image), "none", 0, None)
        q_images = clean[len(map_rows) :]
        ids = queries["id"].tolist()
        done = set()
        for cell in matrix.cells:
            p = cell.perturbation
            key = (cell.setting.environment, p.name, p.level, p.params_json, cell.seed)
            if cell.setting.environment != env or not p.touches("queries") or key in done:
                continue
            done.add(key)
            built = p.build().bind(places.meta)
            if built.is_identity(q_images.shape[2]):
                continue
            out = built.apply_batch(q_images, ids, cell.seed, n_jobs=protocol.sweep.workers)
            for image, row in zip(out, queries.itertuples(), strict=True):
                rel = f"{env}/{p.name}/{p.level:g}/{paths[row.id]}"
                files[rel] = _entry(row, _write_png(out_dir / rel, image), p.name, p.level, cell)
    manifest = {
        "protocol": protocol.name,
        "protocol_hash": protocol.hash(),
        "suite": protocol.sweep.suite,
        "adapter": protocol.dataset.adapter,
        "environments": environments,
        "format": "png (lossless, RGB)",
        "files": files,
    }
    write_json(out_dir / MANIFEST, manifest)
    return manifest


def _entry(row: Any, sha: str, name: str, level: Any, cell: Any) -> dict[str, Any]:
    return {
        "sha256": sha,
        "id": str(row.id),
        "role": str(row.role),
        "condition": str(row.condition),
        "x": float(row.x),
        "y": float(row.y),
        "yaw": float(row.yaw),
        "perturbation": name,
        "level": level,
        "seed": None if cell is None else int(cell.seed),
    }


def verify_export(out_dir: Path) -> list[str]:
    """Files of an export whose bytes no longer match the manifest (missing ones included)."""
    out_dir = Path(out_dir)
    try:
        manifest = json.loads((out_dir / MANIFEST).read_text())
        files = manifest["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise VPRBenchError(f"{out_dir / MANIFEST}: not an export manifest ({exc})") from None
    bad = []
    for rel, entry in files.items():
        path = out_dir / rel
        try:
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError:
            bad.append(rel)
            continue
        if digest != entry.get("sha256"):
            bad.append(rel)
    return bad
