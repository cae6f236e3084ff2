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

The image cache holds one ``.npy`` per image (followed by its sha256: a damaged file is
decoded again, never reused), keyed by the file's path, modification time
and size and by everything that changes the pixels (the size, an unwrapping step); a
changed file or parameter simply misses the cache.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import io
import json
import os
import stat
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import cv2
import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from vprbench.data.headers import frame_size, odd_frames, png_truncated
from vprbench.data.places import COLUMNS, EnvironmentInfo, PlaceSet
from vprbench.errors import ProtocolError, RegistryError, VPRBenchError
from vprbench.pipeline import effective_jobs, ordered_map
from vprbench.results import write_atomic
from vprbench.runlog import log

#: File name extensions taken to be images when a layout is scanned.
IMAGE_EXTENSIONS = frozenset(
    {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pnm"}
)
#: Bumped whenever the way pixels are produced changes (part of cache keys and fingerprints).
LOADER_VERSION = 2  # 2: large JPEGs decoded at reduced scale (ImageReader._decode)
#: (factor, OpenCV flag), largest reduction first.
REDUCED_DECODES = (
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)


def is_image_file(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_EXTENSIONS and not path.name.startswith(".")


def list_folder(folder: Path, what: str = "folder") -> list[Path]:
    """The entries of ``folder``, sorted; an unreadable folder is one VPRBenchError line."""
    try:
        return sorted(Path(folder).iterdir())
    except OSError as exc:
        raise VPRBenchError(
            f"{folder}: cannot read this {what} ({exc.strerror or exc}); check its permissions"
        ) from None


# ----------------------------------------------------------------------------- parameters


class ImageParams(BaseModel):
    """The parameters every file-based adapter accepts (adapters subclass this)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    root: str | None = None
    size: tuple[Annotated[int, Field(ge=4, le=8192)], Annotated[int, Field(ge=4, le=16384)]] = (
        128,
        512,
    )
    on_bad_image: Literal["error", "skip"] = "error"
    check: Literal["header", "full"] = "header"
    cache: bool = True
    workers: int = Field(4, ge=1, le=64)


P = TypeVar("P", bound=BaseModel)


def _fields_at(model: type[BaseModel], loc: Sequence[Any]) -> list[str]:
    """Field names of the (nested) model that ``loc`` points into."""
    current: Any = model
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(current, "model_fields", {}).get(part)
        if field is None:
            return []
        args = getattr(field.annotation, "__args__", ()) or (field.annotation,)
        current = next((a for a in args if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if current is None:
            return []
    return list(getattr(current, "model_fields", {}))


def parse_params(model: type[P], params: Any) -> P:
    """Validate ``params`` against ``model``; errors are a ProtocolError "key: message"."""
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ProtocolError(f"expected a mapping of parameters (got {params!r})")
    try:
        return model.model_validate(params)
    except ValidationError as exc:
        errors = exc.errors()  # an unknown key explains a missing one (a misspelt name)
        err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
        loc = ".".join(str(p) for p in err["loc"]) or "<params>"
        if err["type"] == "extra_forbidden":
            fields = _fields_at(model, err["loc"])
            close = difflib.get_close_matches(str(err["loc"][-1]), fields, n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            msg = f"unknown parameter{hint} (known: {', '.join(fields)})"
        else:
            msg = err["msg"]
            if err["type"] != "missing" and "input" in err:
                msg += f" (got {err['input']!r})"
        raise ProtocolError(f"{loc}: {msg}") from None


def _how_to_point(env_var: str | None) -> str:
    how = "point at it with dataset.params.root (or --set dataset.params.root=PATH)"
    return how + (f" or the environment variable {env_var}" if env_var else "")


def resolve_root(
    value: str | None, env_var: str | None, dataset: str, holds: str, child: str | None = None
) -> Path:
    """The dataset root from the parameter, else from ``env_var``; it must be a folder.

    ``holds`` says what the root should hold and ``child`` which path in it is wanted
    (both only for the error message).
    """
    source = "dataset.params.root"
    if value is None and env_var:
        value = os.environ.get(env_var) or None
        source = f"environment variable {env_var}"
    if value is None:
        raise ProtocolError(
            f"root: no {dataset} root given (the folder that holds {holds}); "
            + _how_to_point(env_var)
        )
    root = Path(value).expanduser()
    if not root.is_dir():
        looked = root / child if child else root
        raise ProtocolError(
            f"root: {dataset} root {root} (from {source}) does not exist or is not a folder; "
            f"looked for {looked}; " + _how_to_point(env_var)
        )
    return root


def locate_environment(
    value: str | None,
    env_var: str | None,
    dataset: str,
    environment: str,
    known: Sequence[str],
    holds: str,
) -> Path:
    """``<root>/<environment>``: the root must exist, and the environment folder in it."""
    root = resolve_root(value, env_var, dataset, holds, environment)
    folder = root / environment
    if folder.is_dir():
        return folder
    found = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    close = difflib.get_close_matches(environment, found, n=1, cutoff=0.5) or (
        difflib.get_close_matches(environment, known, n=1, cutoff=0.5)
    )
    hint = f"; did you mean '{close[0]}'?" if close else ""
    raise RegistryError(
        f"no {dataset} environment '{environment}': looked for the folder {folder}{hint} "
        f"(found: {', '.join(found) or 'nothing'}); if the dataset is elsewhere, "
        + _how_to_point(env_var)
    )


# ----------------------------------------------------------------------------- records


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


# ----------------------------------------------------------------------------- loading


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


# ----------------------------------------------------------------------------- assembly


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
