"""Reading images: the cheap header check, decoding, resizing and the image cache.

:func:`probe` finds what a header shows (an empty file, no decoder, a PNG cut short,
the frame's size) without decoding; :class:`ImageReader` decodes (a large JPEG at
reduced scale), transforms, resizes to the working size and caches each image; a file
that cannot be read is a :class:`BadImageError` naming it. See
:mod:`vprbench.data.images` for when each check runs.

The image cache holds one ``.npy`` per image (followed by its sha256: a damaged file is
decoded again, never reused), keyed by the file's path, modification time
and size and by everything that changes the pixels (the size, an unwrapping step); a
changed file or parameter simply misses the cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import stat
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from vprbench.data.headers import frame_size, png_truncated
from vprbench.errors import VPRBenchError
from vprbench.pipeline import effective_jobs, ordered_map
from vprbench.results import write_atomic

__all__ = [
    "LATE_HINT",
    "LOADER_VERSION",
    "REDUCED_DECODES",
    "SKIP_HINT",
    "BadImageError",
    "ImageReader",
    "probe",
]

#: Bumped whenever the way pixels are produced changes (part of cache keys and fingerprints).
LOADER_VERSION = 2  # 2: large JPEGs decoded at reduced scale (ImageReader._decode)
#: (factor, OpenCV flag), largest reduction first.
REDUCED_DECODES = (
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)


SKIP_HINT = "set dataset.params.on_bad_image=skip to skip unreadable images"
LATE_HINT = (
    "it passed the header check when the place set was built; set dataset.params.check=full "
    "and dataset.params.on_bad_image=skip to find and skip such files before loading"
)


class BadImageError(VPRBenchError):
    """An image file that exists but cannot be read or decoded."""

    def __init__(self, path: Path, reason: str, where: str = "", hint: str = SKIP_HINT) -> None:
        self.path, self.reason, self.where = Path(path), reason, where
        listed = f" (listed in {where})" if where else ""
        super().__init__(f"{path}{listed}: {reason}; expected a readable image ({hint})")


def probe(path: Path) -> tuple[str | None, tuple[int, int], tuple[int, int] | None]:
    """Cheap header check: (reason the file is unusable or None, (size, mtime_ns), its
    frame's (width, height) when its header says, :mod:`vprbench.data.headers`)."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return "file not found", (0, 0), None
    except OSError as exc:
        return f"cannot read it ({exc.strerror})", (0, 0), None
    if not stat.S_ISREG(st.st_mode):
        return "not a regular file", (0, 0), None
    stats = (st.st_size, st.st_mtime_ns)
    if st.st_size == 0:
        return "empty file", stats, None
    if not os.access(path, os.R_OK):
        return "no permission to read it", stats, None
    if not cv2.haveImageReader(str(path)):
        return "not an image OpenCV can decode (unknown file signature)", stats, None
    if png_truncated(path):
        return "truncated PNG (it does not end with its IEND chunk)", stats, None
    return None, stats, frame_size(path)


class ImageReader:
    """Decode, transform (e.g. unwrap), resize to (H, W) and cache images one by one."""

    def __init__(
        self,
        size: tuple[int, int],
        cache_dir: Path | None = None,
        workers: int = 4,
        transform: Callable[[np.ndarray], np.ndarray] | None = None,
        transform_key: str = "",
    ) -> None:
        self.size = (int(size[0]), int(size[1]))
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.workers = workers
        self.transform = transform
        self.transform_key = transform_key

    def pixel_key(self) -> str:
        """Everything besides the file that changes the pixels."""
        return json.dumps(
            {"v": LOADER_VERSION, "size": self.size, "transform": self.transform_key},
            sort_keys=True,
        )

    def _cache_file(self, path: Path, st: os.stat_result) -> Path | None:
        if self.cache_dir is None:
            return None
        text = f"{path.absolute()}|{st.st_mtime_ns}|{st.st_size}|{self.pixel_key()}"
        key = hashlib.sha256(text.encode()).hexdigest()
        return self.cache_dir / key[:2] / f"{key}.npy"

    def read(self, path: Path, where: str = "") -> np.ndarray:
        """One image (H, W, 3) uint8 RGB; a BadImageError names the file if it cannot be read."""
        path = Path(path)
        try:
            st = path.stat()
        except OSError as exc:
            raise BadImageError(path, f"cannot read it ({exc.strerror})", where) from None
        cached = self._cache_file(path, st)
        if cached is not None and cached.exists():
            image = _load_npy(cached)
            if image is not None and image.shape == (*self.size, 3) and image.dtype == np.uint8:
                return image
            # a damaged, torn or foreign cache file: decode again (and overwrite it)
        try:
            data = np.fromfile(path, np.uint8)
        except OSError as exc:
            raise BadImageError(path, f"cannot read it ({exc.strerror})", where) from None
        image = self._decode(data) if data.size else None
        if image is None:
            raise BadImageError(path, "OpenCV could not decode it (broken or truncated)", where)
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)  # (h, w, 3)
        if self.transform is not None:
            try:
                image = self.transform(image)
            except VPRBenchError as exc:
                raise VPRBenchError(f"{path}: {exc}") from None
        h, w = self.size
        if image.shape[:2] != (h, w):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)  # (H, W, 3)
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if cached is not None:
            _save_npy(cached, image)
        return image

    def _decode(self, data: np.ndarray) -> np.ndarray | None:
        """Decode a file's bytes (BGR), at 1/2, 1/4 or 1/8 scale when that still leaves
        at least the working size: a JPEG's DCT scaling skips most of the work and memory
        of a full decode (a 6144x3072 panorama for a 128x512 working size decodes at
        768x384). Only JPEGs without a transform (an unwrap needs the full geometry): for
        other formats OpenCV would decode in full and then shrink."""
        if self.transform is not None or bytes(data[:3]) != b"\xff\xd8\xff":
            return cv2.imdecode(data, cv2.IMREAD_COLOR)
        # the 1/8 decode costs about 1/64 of a full one and gives the file's size
        small = cv2.imdecode(data, cv2.IMREAD_REDUCED_COLOR_8)
        if small is None:
            return None
        # the 1/8 image is ceil(size / 8): the smallest full size that gives it, and so
        # the smallest size each reduced decode (ceil(size / factor)) can have
        low_h, low_w = 8 * (small.shape[0] - 1) + 1, 8 * (small.shape[1] - 1) + 1
        h, w = self.size
        for factor, flag in REDUCED_DECODES:
            if -(-low_h // factor) >= h and -(-low_w // factor) >= w:
                return small if factor == 8 else cv2.imdecode(data, flag)
        return cv2.imdecode(data, cv2.IMREAD_COLOR)

    def read_many(
        self,
        paths: Sequence[Path],
        wheres: Sequence[str] | None = None,
        progress: bool = False,
        desc: str = "load images",
        n_jobs: int | None = None,
    ) -> np.ndarray:
        """Images (N, H, W, 3) uint8 RGB, in the order of ``paths``.

        ``n_jobs`` threads decode (default ``self.workers``; ``-1``: all cores; OpenCV
        releases the GIL). Each image depends only on its file, and a failure is reported
        for the first bad file in ``paths`` order, so neither depends on ``n_jobs``.
        """
        from tqdm.auto import tqdm

        paths = [Path(p) for p in paths]
        wheres = list(wheres) if wheres is not None else [""] * len(paths)
        if len(wheres) != len(paths):
            raise VPRBenchError(f"read_many: {len(paths)} paths but {len(wheres)} wheres")
        jobs = self.workers if n_jobs is None else n_jobs
        out = np.empty((len(paths), *self.size, 3), np.uint8)
        if not paths:
            effective_jobs(jobs, 1)  # still reject a bad n_jobs
            return out
        with tqdm(total=len(paths), desc=desc, disable=not progress, unit="img") as bar:
            images = ordered_map(
                lambda pw: self.read(*pw), list(zip(paths, wheres, strict=True)), jobs
            )
            try:
                for n, image in enumerate(images):
                    out[n] = image
                    bar.update(1)
            except BadImageError as exc:
                raise BadImageError(exc.path, exc.reason, exc.where, LATE_HINT) from None
        return out


def _save_npy(path: Path, array: np.ndarray) -> None:
    """Write via a temporary file and rename, so a reader never sees half an image.

    The file is a ``.npy`` followed by the sha256 (32 bytes) of the ``.npy`` bytes, so
    a flipped pixel is detected (:func:`_load_npy`) instead of reused.
    """
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    data = buffer.getvalue()
    blob = data + hashlib.sha256(data).digest()
    # the cache is an optimisation; a read-only cache folder only costs time
    with contextlib.suppress(OSError):
        write_atomic(path, lambda tmp: tmp.write_bytes(blob))


def _load_npy(path: Path) -> np.ndarray | None:
    """The array of an intact cache file written by :func:`_save_npy`, else None."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    data, digest = blob[:-32], blob[-32:]
    if len(blob) <= 32 or hashlib.sha256(data).digest() != digest:
        return None
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, ValueError):
        return None
