"""What the file-based adapters share: parameters, finding the root, checking and loading images.

Parameters every file-based adapter (``cold``, ``360loc``, ``folder``) accepts in
``dataset.params``::

    root          the dataset root (each adapter names its environment variable fallback)
    size          [H, W] working resolution, default [128, 512]; images are resized with
                  cv2.INTER_AREA and returned as uint8 RGB (N, H, W, 3)
    on_bad_image  error (default) | skip
    check         header (default) | full: when unreadable images are detected (below)
    cache         true (default): keep every resized image in <cache_dir>/images
    workers       4 (default): threads decoding images

When unreadable images are detected. Building a place set stats every listed file and
asks OpenCV whether it has a decoder for it (``cv2.haveImageReader`` reads the file's
signature, not its pixels), which is cheap even for tens of thousands of files. That finds
empty files, non-image files and files OpenCV cannot open. A file with a valid signature
but broken data (a truncated PNG) is only found when its pixels are decoded: with
``check: full`` every image is decoded while the set is built (the results go into the
image cache, so the work is not lost) and such files are skipped or reported like the
others; with ``check: header`` loading stops at such a file with a VPRBenchError that
names it. A PNG cut short is found by its missing end chunk before anything is loaded
(:mod:`vprbench.data.headers`); libjpeg decodes a truncated JPEG with a grey tail and
only warns, so those images are not detected. A frame whose aspect ratio is not the
one most of the dataset's frames have (a 640x480 camera frame among 1024x512
panoramas) is unusable too: resizing it to the working size would distort it. A file
that is listed (in a pose file or a manifest) but does not exist is always an error,
whatever ``on_bad_image`` says: the listing is wrong.

With ``on_bad_image: skip`` the unreadable images are left out of the table, and every one
is listed (id, path, reason) in ``PlaceSet.meta["skipped_images"]`` and counted in a
warning; nothing is dropped silently.

The image cache (``cache``): see :mod:`vprbench.data.reader`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.data.headers import odd_frames
from vprbench.data.params import (
    IMAGE_EXTENSIONS,
    ImageParams,
    is_image_file,
    list_folder,
    locate_environment,
    parse_params,
    resolve_root,
)
from vprbench.data.places import COLUMNS, EnvironmentInfo, PlaceSet
from vprbench.data.reader import (
    LATE_HINT,
    LOADER_VERSION,
    REDUCED_DECODES,
    SKIP_HINT,
    BadImageError,
    ImageReader,
    probe,
)
from vprbench.errors import VPRBenchError
from vprbench.pipeline import ordered_map
from vprbench.runlog import log

__all__ = [  # with what the adapters share from vprbench.data.params and .reader
    "IMAGE_EXTENSIONS",
    "LATE_HINT",
    "LOADER_VERSION",
    "REDUCED_DECODES",
    "SKIP_HINT",
    "BadImageError",
    "ImageParams",
    "ImageReader",
    "ImageRecord",
    "build_placeset",
    "is_image_file",
    "list_folder",
    "locate_environment",
    "parse_params",
    "probe",
    "resolve_root",
]


@dataclass(frozen=True)
class ImageRecord:
    """One image an adapter found; ``where`` says where it was listed (for error messages)."""

    id: str
    path: Path
    sequence: str
    condition: str
    role: str
    room: str
    x: float
    y: float
    yaw: float
    where: str = ""


def build_placeset(
    adapter: str,
    records: Sequence[ImageRecord],
    info: EnvironmentInfo,
    params: ImageParams,
    cache_dir: Path | None,
    progress: bool = False,
    meta: dict[str, Any] | None = None,
    transform: Callable[[np.ndarray], np.ndarray] | None = None,
    transform_key: str = "",
) -> PlaceSet:
    """Check the images (see the module docstring), then make the table, loader and fingerprint."""
    if not records:
        raise VPRBenchError(f"{adapter} environment '{info.name}' has no images")
    seen: dict[str, ImageRecord] = {}
    for rec in records:
        if rec.id in seen:
            raise VPRBenchError(
                f"image {rec.id!r} is listed twice in {info.name}"
                f" ({seen[rec.id].where or seen[rec.id].path} and {rec.where or rec.path})"
            )
        seen[rec.id] = rec
        # an overflowing coordinate (``_x1e999``) would become inf and, e.g., be picked as
        # its room's representative: refuse it where it enters
        for name in ("x", "y"):
            value = getattr(rec, name)
            if not isinstance(value, int | float) or not np.isfinite(value):
                raise VPRBenchError(
                    f"{rec.path}{f' (listed in {rec.where})' if rec.where else ''}: "
                    f"coordinate {name} = {value!r} is not a finite number (metres)"
                )
    image_cache = (Path(cache_dir) / "images") if (params.cache and cache_dir) else None
    reader = ImageReader(params.size, image_cache, params.workers, transform, transform_key)

    kept: list[ImageRecord] = []
    stats: list[tuple[int, int]] = []
    skipped: list[dict[str, str]] = []

    def bad(rec: ImageRecord, reason: str) -> None:
        if params.on_bad_image == "error":
            raise BadImageError(rec.path, reason, rec.where)
        skipped.append({"id": rec.id, "path": str(rec.path), "reason": reason})

    with ThreadPoolExecutor(max_workers=params.workers) as pool:
        probes = list(pool.map(probe, [rec.path for rec in records]))
    sizes: list[tuple[int, int] | None] = []
    for rec, (reason, st, size) in zip(records, probes, strict=True):
        if reason == "file not found":
            listed = f" (listed in {rec.where})" if rec.where else ""
            raise VPRBenchError(f"{rec.path}{listed}: image file not found")
        if reason is not None:
            bad(rec, reason)
            continue
        kept.append(rec)
        stats.append(st)
        sizes.append(size)
    odd, _ = odd_frames(sizes)  # before any pixel is decoded or cached
    for i in sorted(odd):
        bad(kept[i], odd[i])
    kept = [rec for i, rec in enumerate(kept) if i not in odd]
    stats = [st for i, st in enumerate(stats) if i not in odd]
    if params.check == "full" and kept:
        kept, stats = _decode_all(kept, stats, reader, bad, progress, info.name)
    if not kept:
        raise VPRBenchError(
            f"{adapter} environment '{info.name}': none of its {len(records)} images is readable"
        )
    if skipped:
        # on the console (a warning shows even with -q) as in run.log: the query count drops
        names = ", ".join(Path(s["path"]).name for s in skipped[:3])
        more = f" and {len(skipped) - 3} more" if len(skipped) > 3 else ""
        log.warning(
            "warning: %s '%s': skipped %d unreadable image(s): %s%s (first: %s); all are "
            "listed in the run manifest under dataset.skipped_images",
            adapter, info.name, len(skipped), names, more, skipped[0]["reason"],
        )  # fmt: skip

    table = pd.DataFrame(
        {
            "id": [r.id for r in kept],
            "environment": info.name,
            "sequence": [r.sequence for r in kept],
            "condition": [r.condition for r in kept],
            "role": [r.role for r in kept],
            "room": [r.room for r in kept],
            "x": np.array([r.x for r in kept], np.float64),
            "y": np.array([r.y for r in kept], np.float64),
            "yaw": np.array([r.yaw for r in kept], np.float64),
            "source": [str(r.path) for r in kept],
        }
    )[COLUMNS]
    wheres = {str(r.path): r.where for r in kept}

    def load(rows: pd.DataFrame) -> np.ndarray:
        sources = list(rows["source"])
        return reader.read_many(
            sources, [wheres.get(s, "") for s in sources], progress, f"load {info.name}"
        )

    digest = hashlib.sha256()
    digest.update(json.dumps({"adapter": adapter, "pixels": reader.pixel_key()}).encode())
    digest.update(table.drop(columns="source").to_csv(index=False).encode())
    digest.update(json.dumps(stats).encode())
    return PlaceSet(
        table=table,
        load=load,
        fingerprint=digest.hexdigest(),
        info=info,
        meta={**(meta or {}), "image_size": list(params.size), "skipped_images": skipped},
    )


def _decode_all(
    kept: list[ImageRecord],
    stats: list[tuple[int, int]],
    reader: ImageReader,
    bad: Callable[[ImageRecord, str], None],
    progress: bool,
    name: str,
    n_jobs: int | None = None,
) -> tuple[list[ImageRecord], list[tuple[int, int]]]:
    """``check: full``: decode every image (filling the cache); drop or report failures.

    ``n_jobs`` threads decode (default ``reader.workers``); the failures are handed to
    ``bad`` afterwards in ``kept`` order, so what is skipped or reported first does not
    depend on ``n_jobs``.
    """
    from tqdm.auto import tqdm

    def attempt(rec: ImageRecord) -> str | None:
        try:
            reader.read(rec.path, rec.where)
        except BadImageError as exc:
            return exc.reason
        return None

    jobs = reader.workers if n_jobs is None else n_jobs
    reasons: list[str | None] = []
    with tqdm(total=len(kept), desc=f"check {name}", disable=not progress, unit="img") as bar:
        for reason in ordered_map(attempt, kept, jobs):
            reasons.append(reason)
            bar.update(1)
    good_recs, good_stats = [], []
    for rec, st, reason in zip(kept, stats, reasons, strict=True):
        if reason is None:
            good_recs.append(rec)
            good_stats.append(st)
        else:
            bad(rec, reason)
    return good_recs, good_stats
