"""Run a protocol: expand its matrix, train, describe, localize, score, write results.

    protocol -> matrix -> data -> (finetune) -> describe (cached) -> localize -> score -> report

Each finished cell's per-query records are stored under ``cells/`` as soon as the cell
ends, tagged with a hash of everything the cell depends on (its config, the dataset
fingerprint, the untrained describers' fingerprints); a rerun (after a crash or Ctrl-C,
or with more levels added to a sweep) skips those cells and ends with the same tables.
Descriptors go through the on-disk :class:`~vprbench.cache.DescriptorCache`, so no
image is described twice by the same model under the same perturbation.
"""

from __future__ import annotations

import contextlib
import json
import logging
import resource
import sys
import threading
import time
import types
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from tqdm import tqdm

from vprbench.cache import DescriptorCache
from vprbench.data import ADAPTERS, PlaceSet, representatives, select
from vprbench.describe import Describer, build_describer
from vprbench.describe.backend import (
    backend_of,
    configure,
    set_threads,
    thread_count,
    tune_allocator,
)
from vprbench.describe.memo import FingerprintMemo
from vprbench.device import resolve_device
from vprbench.errors import VPRBenchError
from vprbench.faults import clean_stale_temporaries, folder_lock, remove_if_only_lock
from vprbench.finetune import finetune
from vprbench.folder import MARKER, FolderInUse, claim, owner
from vprbench.integrity import (
    check_descriptors,
    check_records,
    file_sha256,
    read_cell_records,
    seal,
    write_cell_records,
)
from vprbench.localize import (
    GlobalLocalizer,
    HierarchicalLocalizer,
    LocalizerCache,
    Prediction,
)
from vprbench.matrix import Cell, Matrix, Setting, cell_slug, config_hash, expand
from vprbench.metrics import CELL_KEYS, SCORING_VERSION, score_queries
from vprbench.output_index import RUN_ONLY, unchanged_manifest
from vprbench.outputs import write_outputs
from vprbench.pipeline import describe_stream
from vprbench.plugins import describer_class
from vprbench.protocol import Protocol
from vprbench.results import (
    git_commit,
    package_versions,
    write_json,
    write_text,
)
from vprbench.runlog import LOG_FILE, log, run_log
from vprbench.runlog import stage as log_stage
from vprbench.timing import StageTimer as _Timer  # stages exclusive: render inside describe

__all__ = ["RunResult", "is_finished", "load_environment", "run_protocol", "subsample_map"]

logger = logging.getLogger(__name__)


@dataclass
class RunResult:
    """A finished run: ``summary`` (one row per cell and condition), ``records`` (one row
    per query; also as ``queries``), the results folder ``out_dir`` and its manifest."""

    out_dir: Path
    summary: pd.DataFrame
    records: pd.DataFrame
    files: list[Path] = field(default_factory=list)
    skipped_cells: list[str] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    #: This invocation's own clock and counters (stage_seconds, cache, ...): the same as
    #: the manifest's, except after a rerun that changed nothing, which keeps the manifest
    #: of the run that made the outputs.
    invocation: dict[str, Any] = field(default_factory=dict)

    @property
    def queries(self) -> pd.DataFrame:
        """The per-query records (``queries.csv``)."""
        return self.records


def _peak_memory_mb() -> dict[str, float]:
    peak = {"cpu_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    torch = sys.modules.get("torch")  # not imported: this run put nothing on a GPU
    if torch is not None and torch.cuda.is_available():
        peak["cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return peak


def subsample_map(
    map_rows: pd.DataFrame, size: int | str, sampling: str, seed: int
) -> pd.DataFrame:
    """``size`` map images: evenly spaced along the trajectory, or at random with ``seed``."""
    n = len(map_rows)
    if size == "all" or int(size) >= n:
        return map_rows
    if sampling == "even":
        keep = np.unique(np.round(np.linspace(0, n - 1, int(size))).astype(int))
    else:
        keep = np.sort(np.random.default_rng(seed).choice(n, int(size), replace=False))
    return map_rows.iloc[keep].reset_index(drop=True)


class ImageStore:
    """The pixels of an environment's images: up to ``KEEP_MAX`` images are loaded once
    on first use and kept; a larger environment streams, each request loading (from the
    adapter's render or pixel cache) only the rows asked for, so memory does not grow
    with the number of images. Fine-tuning reads through it too, a batch at a time
    (:class:`~vprbench.data.lazy.LazyImages`)."""

    #: Above this many images (about 800 MB at 128x512) nothing is held.
    KEEP_MAX = 4096

    def __init__(self, places: PlaceSet, rows: pd.DataFrame) -> None:
        self.places, self.rows = places, rows.drop_duplicates("id").reset_index(drop=True)
        self.streaming = len(self.rows) > self.KEEP_MAX
        self._images: np.ndarray | None = None
        self._index: dict[str, int] = {}
        self._width: int | None = None

    def ensure(self) -> None:
        """Load (render) every image, the first time any is needed (unless streaming)."""
        if self._images is None and not self.streaming:
            self._images = self.places.load(self.rows)
            self._index = {image_id: i for i, image_id in enumerate(self.rows["id"])}
            self._width = int(self._images.shape[2])

    def __call__(self, rows: pd.DataFrame) -> np.ndarray:
        if self.streaming:
            images = self.places.load(rows)
            self._width = int(images.shape[2])
            return images
        self.ensure()
        assert self._images is not None
        return self._images[[self._index[i] for i in rows["id"]]]

    @property
    def width(self) -> int | None:
        return self._width

    @classmethod
    def for_cells(
        cls, places: PlaceSet, map_all: pd.DataFrame, query_rows: pd.DataFrame, cells: list[Cell]
    ) -> ImageStore:
        """The store ``cells`` read from: map and queries, and the validation images when
        one of them fine-tunes (checkpoint selection), so those are rendered only then."""
        trains = any(c.stage_loss(s) != "none" for c in cells for s in Models.stages(c))
        validation = places.table[places.table["role"] == "validation"]
        return cls(places, pd.concat([map_all, query_rows, *([validation] if trains else [])]))


class Models:
    """The describer of each (cell, stage): untrained ones shared, trained ones fine-tuned once.

    A model is dropped once the last pending cell that uses it is done.
    """

    #: A Dask worker process (vprbench.graph) keeps its last few describers here across
    #: tasks, so a task does not rebuild, reload or re-export what the last one used;
    #: None (no sharing) in a local run.
    shared: dict[tuple[str, ...], Describer] | None = None
    SHARED_MAX = 8
    #: a worker with several threads runs several tasks at once (dask-jobqueue's
    #: ``cores=8, processes=1``): each one's look-up and insert is whole
    _lock = threading.Lock()

    def _shared(self, key: tuple[str, ...], build: Any) -> Describer:
        shared = Models.shared
        if shared is None:
            return build()
        with Models._lock:
            if key in shared:
                shared[key] = describer = shared.pop(key)  # most recently used last
                return describer
        describer = build()
        with Models._lock:
            shared[key] = describer
            while len(shared) > self.SHARED_MAX:
                shared.pop(next(iter(shared)))
        return describer

    def __init__(
        self,
        protocol: Protocol,
        checkpoint_root: Path,
        progress: bool,
        cache_dir: Path | None = None,
    ) -> None:
        self.protocol, self.root, self.progress = protocol, checkpoint_root, progress
        self.memo = FingerprintMemo(cache_dir)  # None: no memo, every describer is built
        self.base: dict[str, Describer] = {}
        self.trained: dict[str, Describer] = {}
        self.info: dict[str, dict[str, Any]] = {}
        self.uses: dict[str, int] = {}

    def count(self, cells: list[Cell]) -> None:
        """Count the pending cells that use each model, so each is dropped after its last."""
        for cell in cells:
            for stage in self.stages(cell):
                self.uses[self.key(cell, stage)] = self.uses.get(self.key(cell, stage), 0) + 1

    @staticmethod
    def stages(cell: Cell) -> tuple[str, ...]:
        return ("coarse", "fine") if cell.hierarchical else ("fine",)

    @staticmethod
    def key(cell: Cell, stage: str) -> str:
        conf = getattr(cell.describers, stage)
        loss = cell.stage_loss(stage)
        if loss == "none":
            return f"{conf.label}"
        return config_hash(
            [conf.model_dump(mode="json"), stage, loss, cell.setting.environment,
             cell.train_size, cell.seed]
        )  # fmt: skip

    def untrained(self, conf: Any) -> Describer:
        if conf.label not in self.base:
            self.base[conf.label] = self._shared(
                ("base", config_hash(conf.model_dump(mode="json")), self.protocol.device),
                lambda: build_describer(conf.name, conf.conf, device=self.protocol.device),
            )
        return self.base[conf.label]

    def base_fingerprint(self, conf: Any) -> str:
        """The untrained describer's fingerprint; remembered in the cache where its class
        declares its build inputs, so a rerun of finished cells builds no network."""
        if conf.label in self.base:
            return self.base[conf.label].fingerprint()
        device = self.protocol.device
        if device not in ("auto", "cpu"):
            resolve_device(device)  # a missing accelerator is an error, built or not
        cls = describer_class(conf.name)
        return self.memo.fingerprint(cls, conf.conf, device, lambda: self.untrained(conf))

    def get(
        self, cell: Cell, stage: str, places: PlaceSet, map_rows: pd.DataFrame, store: ImageStore
    ) -> Describer:
        conf, loss = getattr(cell.describers, stage), cell.stage_loss(stage)
        if loss == "none":
            return self.untrained(conf)
        key = self.key(cell, stage)
        if key not in self.trained and Models.shared is not None:
            shared = ("trained", self.protocol.hash(), str(self.root), key)
            self.trained[key] = self._shared(
                shared, lambda: self._finetune(cell, stage, places, map_rows, store)
            )
        if key not in self.trained:
            self.trained[key] = self._finetune(cell, stage, places, map_rows, store)
        return self.trained[key]

    def _finetune(
        self, cell: Cell, stage: str, places: PlaceSet, map_rows: pd.DataFrame, store: ImageStore
    ) -> Describer:
        conf, loss = getattr(cell.describers, stage), cell.stage_loss(stage)
        training = self.protocol.training
        name = f"{cell.model} [{stage}] {cell.setting.environment} n={cell.train_size}"
        log.info("fine-tuning %s with %s: started", name, loss)
        start = time.perf_counter()
        model = finetune(
            conf, stage, loss, getattr(training, stage), training.validation, places,
            map_rows, store, seed=cell.seed, d=cell.setting.d,
            checkpoint_root=self.root, device=self.protocol.device, progress=self.progress,
        )  # fmt: skip
        log.info("fine-tuning %s: finished in %.1f s", name, time.perf_counter() - start)
        self.info[f"{name} seed={cell.seed}"] = model.info
        return model.describer

    def done(self, cell: Cell) -> None:
        for stage in self.stages(cell):
            key = self.key(cell, stage)
            self.uses[key] -= 1
            if self.uses[key] <= 0:
                self.trained.pop(key, None)


def is_finished(path: Path, tag: str) -> bool:
    """A cell's records are stored at ``path`` with this run's tag and an intact checksum."""
    meta = path.with_suffix(".json")
    try:
        cell = json.loads(meta.read_text()).get("cell")
    except (OSError, ValueError, AttributeError):
        return False
    return read_cell_records(path, tag, str(cell))[0] is not None


def _finished_cell(
    path: Path, tag: str, cell: Cell, query_rows: pd.DataFrame, state: dict[str, Any]
) -> pd.DataFrame | None:
    """The stored records of ``cell`` if they are intact and complete; else None (recompute).

    Damage is reported in ``state["recomputed"]`` (manifest) and on stderr.
    """
    records, meta, why = read_cell_records(path, tag, cell.cell_id)
    if records is not None:
        expected = {
            c: query_rows.loc[query_rows["condition"] == c, "id"].astype(str).tolist()
            for c in cell.setting.query_conditions
        }
        why = check_records(records, expected)
    if why is not None:
        _note_recomputed(state, f"cell records {path.name}", why)
        return None
    for name, entry in (meta.get("describe") or {}).items():
        _add_timing(state, name, entry)
    return records


def _rooms_absent_from_map(map_rows: pd.DataFrame, query_rows: pd.DataFrame) -> dict[str, int]:
    """{room: number of queries} for query rooms that no map image has."""
    rooms = query_rows["room"].astype(str)
    absent = rooms[(rooms != "") & ~rooms.isin(set(map_rows["room"].astype(str)))]
    return {str(k): int(v) for k, v in absent.value_counts().sort_index().items()}


def _check_counts(records: pd.DataFrame, datasets: dict[str, dict[str, Any]]) -> None:
    """Every (cell, condition) holds one record per query of its condition, no more, no less."""
    groups = records.groupby([*CELL_KEYS, "condition"], sort=False, dropna=False)
    for key, group in groups:
        parts = dict(zip([*CELL_KEYS, "condition"], key, strict=True))
        expected = datasets[parts["environment"]]["n_queries"].get(parts["condition"])
        if expected != len(group) or group["query_id"].duplicated().any():
            raise VPRBenchError(
                f"cell {parts['cell']} / {parts['condition']}: {len(group)} records for "
                f"{expected} queries; the results folder is inconsistent (rerun)"
            )


def _note_recomputed(state: dict[str, Any], what: str, why: str) -> None:
    state["recomputed"].append({"what": what, "why": why})
    logger.warning("vprbench: %s: %s; recomputing it", what, why)


def _add_timing(state: dict[str, Any], name: str, entry: dict[str, Any]) -> None:
    total = state["describers"].setdefault(name, {"seconds": 0.0, "images": 0})
    total["seconds"] += float(entry.get("seconds", 0.0))
    total["images"] += int(entry.get("images", 0))
    if "backend" in entry:  # stored with the cell, so a resumed run reports it too
        total["backend"] = entry["backend"]


def cell_tag(protocol: Protocol, cell: Cell, places: PlaceSet, base_fps: dict[str, str]) -> str:
    stages = Models.stages(cell)
    return config_hash(
        {
            "cell": cell.config(),
            "dataset": [protocol.dataset.model_dump(mode="json"), places.fingerprint],
            "selection": [protocol.map.sequences, protocol.queries.sequences],
            "localization": protocol.localization.identity(exclude=("d", "mode")),
            "training": {
                stage: protocol.training.model_dump(mode="json")[stage]
                for stage in stages
                if cell.stage_loss(stage) != "none"
            },
            "validation": protocol.training.validation.model_dump(mode="json"),
            "train_sampling": protocol.sweep.train_sampling,
            "describers": {s: base_fps[getattr(cell.describers, s).label] for s in stages},
            "scoring": [SCORING_VERSION, CELL_KEYS],
        }
    )


class CachedDescribe:
    """Descriptors of table rows by one model under a cell's perturbation, through the cache."""

    def __init__(
        self,
        cache: DescriptorCache,
        places: PlaceSet,
        store: ImageStore,
        progress: bool,
        timer: _Timer,
        workers: int = 1,
        execution: Any = None,
    ) -> None:
        self.cache, self.places, self.store, self.progress = cache, places, store, progress
        self.timer, self.workers = timer, workers
        self.execution = execution  # protocol.describe: backend and threads
        self.seconds: dict[str, float] = {}
        self.images: dict[str, int] = {}
        self.backends: dict[str, str] = {}

    def __call__(
        self, describer: Describer, rows: pd.DataFrame, cell: Cell, which: str
    ) -> np.ndarray:
        perturbation = (
            cell.perturbation.build().bind(self.places.meta)  # a view needs the camera model
            if cell.perturbation.touches(which)
            else None
        )
        identity = perturbation is None or perturbation.is_identity(self.store.width)
        key = self.cache.key(
            describer.fingerprint(),  # the weights' hash: a fine-tuned model is a new one
            self.places.fingerprint,
            "none" if identity else perturbation.fingerprint(),
            None if identity else cell.seed,
        )

        def compute(positions: np.ndarray) -> np.ndarray:
            sub = rows.iloc[positions]

            def load(idx: np.ndarray) -> np.ndarray:
                images = self.store(sub.iloc[idx])
                if identity:
                    return images
                ids = sub["id"].iloc[idx].tolist()
                return perturbation.apply_batch(images, ids, cell.seed, n_jobs=self.workers)

            with self.timer("render"):
                self.store.ensure()
            start = time.perf_counter()
            if self.execution is not None and not hasattr(describer, "_backend"):
                root = self.cache.root  # the exports live beside the descriptors
                onnx_dir = None if root is None else root.parent / "onnx"
                configure(describer, self.execution.backend, onnx_dir, self.execution.threads)
            # The next batch is read and perturbed while this one goes through the model.
            out = describe_stream(
                describer, len(sub), load, progress=self.progress, desc=describer.name
            )
            check_descriptors(out, describer, sub["id"].tolist())
            self.backends[describer.name] = backend_of(describer)
            self.seconds[describer.name] = (
                self.seconds.get(describer.name, 0.0) + time.perf_counter() - start
            )
            self.images[describer.name] = self.images.get(describer.name, 0) + len(sub)
            return out

        return self.cache.get(key, rows["id"].tolist(), compute)


#: this process's last localizer (vprbench.localize.LocalizerCache)
LOCALIZERS = LocalizerCache()


def _localize(
    cell: Cell,
    protocol: Protocol,
    map_rows: pd.DataFrame,
    query_rows: pd.DataFrame,
    coarse: tuple[np.ndarray, np.ndarray] | None,
    fine: tuple[np.ndarray, np.ndarray],
    reps: pd.DataFrame | None,
) -> pd.DataFrame:
    loc = protocol.localization
    map_xy = map_rows[["x", "y"]].to_numpy(dtype=np.float64)
    options: dict[str, Any] = {"k": max(loc.k, 5), "index": loc.index.spec()}
    # one localizer per map: built once for every query condition, and for every cell
    # of a query-only sweep (LOCALIZERS)
    if coarse is not None and reps is not None:
        map_rooms = map_rows["room"].to_numpy()
        rep_coarse, rep_rooms = coarse[0][reps.index.to_numpy()], reps["room"].to_numpy()
        options.update(
            h1=loc.h1, h2=loc.h2, confidence=loc.confidence.kind,
            temperature=loc.confidence.temperature,
        )  # fmt: skip
        rooms = LOCALIZERS.get(
            HierarchicalLocalizer, rep_coarse, rep_rooms, fine[0], map_rooms, map_xy, **options
        )

        def locate(mask: np.ndarray) -> Prediction:
            return rooms.locate(coarse[1][mask], fine[1][mask])
    else:
        single = LOCALIZERS.get(GlobalLocalizer, fine[0], map_xy, **options)

        def locate(mask: np.ndarray) -> Prediction:
            return single.locate(fine[1][mask])

    parts = []
    for condition in cell.setting.query_conditions:
        mask = (query_rows["condition"] == condition).to_numpy()
        queries = query_rows[mask].reset_index(drop=True)
        prediction = locate(mask)
        parts.append(score_queries(queries, map_rows, prediction, cell.setting.d))
    records = pd.concat(parts, ignore_index=True)
    keys = pd.DataFrame(cell.keys(), index=records.index)
    return pd.concat([keys[CELL_KEYS], records], axis=1)


def _seed_everything(seed: int) -> None:
    np.random.seed(seed)
    try:
        import torch

        torch.manual_seed(seed)
    except ImportError:
        pass


def load_environment(
    protocol: Protocol, setting: Setting, cache_dir: Path, progress: bool = False
) -> tuple[PlaceSet, pd.DataFrame, pd.DataFrame]:
    """(places, map rows, query rows) of one environment, as every run and task selects them."""
    adapter = ADAPTERS.get(protocol.dataset.adapter)
    places = adapter.load(
        setting.environment, protocol.dataset.params, cache_dir, progress=progress
    )
    map_all = select(
        places.table, "map", list(setting.map_conditions), protocol.map.sequences, "map"
    )
    query_rows = select(
        places.table,
        "query",
        list(setting.query_conditions),
        protocol.queries.sequences,
        "queries",
    )
    return places, map_all, query_rows


def _run_environment(
    protocol: Protocol,
    setting: Setting,
    cells: list[Cell],
    out_dir: Path,
    cache_dir: Path,
    cache: DescriptorCache,
    timer: _Timer,
    progress: bool,
    state: dict[str, Any],
) -> dict[str, pd.DataFrame]:
    # The describers first: a bad conf or weights file fails before any rendering.
    models = Models(protocol, out_dir / "checkpoints", progress, cache_dir)
    base_fps: dict[str, str] = {}
    for cell in cells:
        for stage in Models.stages(cell):
            conf = getattr(cell.describers, stage)
            if conf.label not in base_fps:
                base_fps[conf.label] = models.base_fingerprint(conf)
    with timer("load"), log_stage(f"load {setting.environment}"):
        places, map_all, query_rows = load_environment(protocol, setting, cache_dir, progress)
    done: dict[str, pd.DataFrame] = {}
    pending = []
    for cell in cells:
        path = out_dir / "cells" / f"{cell_slug(cell.cell_id)}.csv"
        tag = cell_tag(protocol, cell, places, base_fps)
        finished = _finished_cell(path, tag, cell, query_rows, state)
        if finished is not None:
            done[cell.cell_id] = finished
        else:
            pending.append((cell, path, tag))
    absent = _rooms_absent_from_map(map_all, query_rows)
    if absent:
        text = ", ".join(f"{room} ({n} queries)" for room, n in absent.items())
        message = (
            f"{setting.environment}: query rooms absent from the map: {text}; their room "
            "retrieval can only fail (counted as misses)"
        )
        state["warnings"].append(message)
        logger.warning("vprbench: warning: %s", message)
    state["plans"][setting.environment] = places.draw_plan
    state["map_rows"][setting.environment] = map_all
    state["datasets"][setting.environment] = {
        "fingerprint": places.fingerprint,
        "n_map": len(map_all),
        "n_queries": {
            c: int((query_rows["condition"] == c).sum()) for c in setting.query_conditions
        },
        **setting.as_dict(),
        **places.meta,
        **({"queries_in_rooms_absent_from_map": absent} if absent else {}),
    }
    log.info(
        "%s: %d map images, %d queries; %d cells to run, %d finished before",
        setting.environment, len(map_all), len(query_rows), len(pending), len(done),
    )  # fmt: skip
    if not pending:
        return done
    set_threads(protocol.describe.threads)
    _seed_everything(protocol.seed)
    models.count([cell for cell, _, _ in pending])
    store = ImageStore.for_cells(places, map_all, query_rows, [c for c, _, _ in pending])
    describe = CachedDescribe(
        cache, places, store, progress, timer, protocol.sweep.workers, protocol.describe
    )
    bar = tqdm(
        pending,
        desc=f"cells [{setting.environment}]",
        unit="cell",
        disable=not progress or len(pending) < 2,
    )
    for number, (cell, path, tag) in enumerate(bar, start=1):
        cell_start = time.perf_counter()
        log.debug("cell %s: started", cell.cell_id)
        before = {n: (describe.seconds[n], describe.images[n]) for n in describe.seconds}
        map_rows = subsample_map(map_all, cell.train_size, protocol.sweep.train_sampling, cell.seed)
        with timer("train"):
            stage_models = {
                s: models.get(cell, s, places, map_rows, store) for s in Models.stages(cell)
            }
        with timer("describe"):
            desc = {
                stage: (
                    describe(m, map_rows, cell, "map"),
                    describe(m, query_rows, cell, "queries"),
                )
                for stage, m in stage_models.items()
            }
        with timer("localize"):
            reps = None
            if cell.hierarchical:
                reps = representatives(
                    map_rows, places.room_centers, places.meta.get("representatives")
                )
            records = _localize(
                cell, protocol, map_rows, query_rows, desc.get("coarse"), desc["fine"], reps
            )
        # The describing time of this cell is stored with its records, so a resumed
        # run still reports the time per image of every image, not of the new ones only.
        timing = {
            n: {
                "seconds": describe.seconds[n] - before.get(n, (0.0, 0))[0],
                "images": describe.images[n] - before.get(n, (0.0, 0))[1],
                **({"backend": describe.backends[n]} if n in describe.backends else {}),
            }
            for n in describe.seconds
        }
        for name, entry in state.get("unit_timing", {}).items():
            # described by a distributed describe task (vprbench.graph): its time counts here
            mine = timing.setdefault(name, {"seconds": 0.0, "images": 0})
            mine["seconds"] += float(entry["seconds"])
            mine["images"] += int(entry["images"])
            if "backend" in entry:
                mine.setdefault("backend", entry["backend"])
        write_cell_records(path, records, tag, cell.cell_id, describe=timing)
        done[cell.cell_id] = records
        log.info(
            "cell %d/%d %s: %s (%.1f s)", number, len(pending), cell.cell_id,
            headline(records), time.perf_counter() - cell_start,
        )  # fmt: skip
        state["ran"].append(cell.cell_id)
        models.done(cell)
        for name, entry in timing.items():
            _add_timing(state, name, entry)
    state["training"].update(models.info)
    for name, info in models.info.items():
        for why in info.get("recomputed", []):
            state["recomputed"].append({"what": f"checkpoint of {name}", "why": why})
    state["examples"].setdefault(setting.environment, _examples(protocol, cells, query_rows, store))
    return done


def headline(records: pd.DataFrame) -> str:
    """A cell's headline numbers per condition: room accuracy (if any) and Recall@1, in %."""
    parts = []
    for condition, rows in records.groupby("condition", sort=False):
        text = f"{condition} R@1 {rows['correct'].astype(float).mean() * 100:.2f}%"
        if "room_correct" in rows and rows["room_correct"].notna().all():
            text += f" room {rows['room_correct'].astype(float).mean() * 100:.2f}%"
        parts.append(text)
    return ", ".join(parts)


def _examples(
    protocol: Protocol, cells: list[Cell], query_rows: pd.DataFrame, store: ImageStore
) -> dict[str, Any]:
    """The first query image under every swept perturbation level (Figure 6 style)."""
    if not protocol.sweep.perturbations or query_rows.empty:
        return {}
    first = query_rows.iloc[:1]
    image = store(first)
    examples: dict[str, list[tuple[float, np.ndarray]]] = {}
    seen = set()
    for cell in cells:
        p = cell.perturbation
        if (p.name, p.level, p.params_json) in seen:
            continue
        seen.add((p.name, p.level, p.params_json))
        built = p.build().bind(store.places.meta)
        out = built.apply_batch(image, first["id"].tolist(), cell.seed)[0]
        examples.setdefault(p.name, []).append((float(p.level), out))
    return examples


def _dataset_fingerprint(datasets: dict[str, dict[str, Any]]) -> str:
    """One environment's fingerprint, or a hash of all of them (what the gate compares)."""
    prints = {env: entry["fingerprint"] for env, entry in datasets.items()}
    return next(iter(prints.values())) if len(prints) == 1 else config_hash(prints)


def run_protocol(
    protocol: Protocol,
    *,
    overrides: list[str] | None = None,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
    source: str = "",
    profile: str | None = None,
    overwrite: bool = False,
    lock_timeout: float | None = None,
    cells_only: set[str] | None = None,
    unit_timing: dict[str, dict[str, Any]] | None = None,
) -> RunResult:
    """Run every cell of ``protocol`` and write its results folder; return the summary.

    The results folder and the cache are checked to be writable and locked first
    (``vprbench.faults``): another run of them waits, or gives up after ``lock_timeout``
    seconds; then the temporaries a killed run left there are removed. The folder
    belongs to the protocol's hash: another protocol's folder is refused
    (:class:`~vprbench.folder.FolderInUse`, exit 2) unless ``overwrite`` clears its old
    outputs first. ``run.log`` records the run; the report is rewritten at the end.

    ``cells_only`` (a worker's task, vprbench.distributed): run just those cells, storing
    their records under ``cells/``, and write no log or report (the summary is left
    empty). Such tasks are idempotent and every file is written atomically, so the tasks
    of one run share the folders without the run lock (the client holds none meanwhile).
    They only write into a folder the client has claimed for this protocol
    (``.protocol_hash``); ``unit_timing`` is the describing time the cell's describe
    tasks measured (name -> seconds, images), stored with its records.
    """
    out_dir = protocol.results_dir(results_root)
    cache_dir = Path(cache_dir or (out_dir.parent / "cache"))
    if cells_only is not None:
        if owner(out_dir) != protocol.hash():
            raise FolderInUse(
                f"{out_dir}: not claimed for this protocol (hash {protocol.hash()[:12]}, "
                f"{MARKER} says {owner(out_dir) or 'nothing'}); a worker task writes only "
                "into a results folder its client has claimed"
            )
        return _run(protocol, out_dir, overrides, cache_dir, progress, source, profile,
                    cells_only, unit_timing)  # fmt: skip
    created = [p for p in [out_dir, *out_dir.parents] if not p.exists()]  # innermost first
    new_cache = not cache_dir.exists()
    try:
        with contextlib.ExitStack() as locks:
            for folder, what in ((out_dir, "results folder"), (cache_dir, "cache")):
                if folder.resolve() != out_dir.resolve() or what == "results folder":
                    locks.enter_context(folder_lock(folder, what, lock_timeout))
                clean_stale_temporaries(folder)
            removed = claim(out_dir, protocol.hash(), overwrite)
            return _logged_run(protocol, out_dir, removed, overrides, cache_dir, progress,
                               source, profile)  # fmt: skip
    except BaseException as exc:
        # bad input found on the way (a describer that cannot be built, no images for a
        # selection) or an interruption before any cell: the folders this run created go
        # again if they hold nothing else than its marker, log and lock, so nothing
        # half-written stays
        if created and isinstance(exc, VPRBenchError):
            for name in (MARKER, LOG_FILE):
                with contextlib.suppress(OSError):  # e.g. the folder could not be made
                    (out_dir / name).unlink(missing_ok=True)
        if new_cache:  # remembered fingerprints are cheap to remake: they go with it
            FingerprintMemo(cache_dir).clear()
            remove_if_only_lock(cache_dir)
        for folder in created:
            remove_if_only_lock(folder)
            if folder.exists():
                break  # not empty: something else was written, keep it
        raise


def _logged_run(
    protocol: Protocol,
    out_dir: Path,
    removed: list[Path],
    overrides: list[str] | None,
    cache_dir: Path,
    progress: bool,
    source: str,
    profile: str | None,
) -> RunResult:
    with run_log(out_dir):
        if removed:
            log.info("--overwrite: removed %d old outputs from %s", len(removed), out_dir)
        log.debug("run %s (protocol hash %s) into %s", protocol.name, protocol.hash()[:12], out_dir)
        try:
            result = _run(protocol, out_dir, overrides, cache_dir, progress, source, profile)
        finally:
            # a local run's last map is not needed after it; a Dask worker's task (which
            # does not come here) keeps it for the next cell of the same map
            LOCALIZERS.clear()
        log.info("results in %s (%d files)", out_dir, len(result.files))
        return result


def _run(
    protocol: Protocol,
    out_dir: Path,
    overrides: list[str] | None,
    cache_dir: Path,
    progress: bool,
    source: str,
    profile: str | None,
    cells_only: set[str] | None = None,
    unit_timing: dict[str, dict[str, Any]] | None = None,
) -> RunResult:
    started = datetime.now(timezone.utc)
    timer = _Timer()
    # applied to torch when a cell is to run: a rerun of finished cells imports no torch
    threads = thread_count(protocol.describe.threads)
    allocator = tune_allocator()  # no mmap/munmap of every large activation
    cache = DescriptorCache(cache_dir / "descriptors")
    matrix: Matrix = expand(protocol, source)
    state: dict[str, Any] = {
        "datasets": {}, "training": {}, "describers": {}, "examples": {}, "ran": [],
        "plans": {}, "map_rows": {}, "recomputed": [], "warnings": [],
        "unit_timing": unit_timing or {},
    }  # fmt: skip
    done: dict[str, pd.DataFrame] = {}
    for environment, setting in matrix.settings.items():
        cells = [c for c in matrix.cells if c.setting.environment == environment]
        if cells_only is not None:
            cells = [c for c in cells if c.cell_id in cells_only]
        if cells:
            done.update(
                _run_environment(
                    protocol, setting, cells, out_dir, cache_dir, cache, timer, progress, state
                )
            )
    if cells_only is not None:
        return RunResult(out_dir, pd.DataFrame(), pd.concat(done.values()), [], [], {})
    with timer("report"), log_stage("summary and figures"):
        records = pd.concat([done[c.cell_id] for c in matrix.cells], ignore_index=True)
        _check_counts(records, state["datasets"])
        summary, files = write_outputs(protocol, matrix, out_dir, records, state)
        as_run = yaml.safe_dump(protocol.model_dump(mode="json"), sort_keys=False)
        files.append(write_text(out_dir / "protocol.yaml", as_run))
    resumed = sorted(set(done) - set(state["ran"]))
    manifest = {
        "protocol": protocol.model_dump(mode="json"),
        "protocol_hash": protocol.hash(),
        "protocol_source": source,
        "profile": profile,
        "overrides": list(overrides or []),
        "seeds": {
            "protocol": protocol.seed,
            "cells": sorted({c.seed for c in matrix.cells}),
            "world": {
                env: d.get("world_params", {}).get("seed") for env, d in state["datasets"].items()
            },
        },
        "matrix": {
            "cells": len(matrix.cells),
            "skipped": [{"cell": c, "why": why} for c, why in matrix.skipped],
        },
        "dataset": {
            "adapter": protocol.dataset.adapter,
            "fingerprint": _dataset_fingerprint(state["datasets"]),
            "params": protocol.dataset.params,
            "environments": state["datasets"],
        },
        "describers": {
            name: {**v, "ms_per_image": v["seconds"] / max(v["images"], 1) * 1e3}
            for name, v in state["describers"].items()
        },
        "training": state["training"],
        "cache": cache.stats.as_dict(),
        "cells_resumed": resumed,
        "recomputed": state["recomputed"],
        "warnings": state["warnings"],
        "versions": package_versions(),
        "git": git_commit(),
        "started": started.isoformat(),
        "finished": datetime.now(timezone.utc).isoformat(),
        "stage_seconds": timer.totals(),  # exclusive; with "other" they add up to the wall
        "execution": {"threads": threads, "glibc_no_mmap": allocator},
        "peak_memory": _peak_memory_mb(),
    }
    # The manifest vouches for the per-query tables the gate and the reports read.
    manifest["files_sha256"] = {
        name: file_sha256(out_dir / name)
        for name in ("queries.csv", "summary.csv")
        if (out_dir / name).exists()
    }
    invocation = {k: manifest[k] for k in RUN_ONLY if k in manifest}
    kept = None if state["ran"] else unchanged_manifest(out_dir / "manifest.json", manifest)
    if kept is None:
        manifest = seal(manifest)  # what the file holds, as a kept manifest would be
        files.append(write_json(out_dir / "manifest.json", manifest))
    else:  # nothing computed, nothing changed: the manifest of the run that made the outputs
        log.info(
            "nothing computed, no input changed: the manifest of the run finished %s "
            "kept as it was", kept["finished"],
        )  # fmt: skip
        manifest = kept
        files.append(out_dir / "manifest.json")
    files.append(write_results_json(out_dir / "results.json", summary, manifest))
    with log_stage("report"):
        from vprbench.report.html import write_report

        files += write_report(out_dir)
    return RunResult(out_dir, summary, records, files, resumed, manifest, invocation)


def write_results_json(path: Path, summary: pd.DataFrame, manifest: dict[str, Any]) -> Path:
    """``results.json`` for dashboards: the manifest's headline and every summary row."""
    git = manifest.get("git") or {}
    head = {
        "protocol": manifest["protocol"]["name"],
        "protocol_hash": manifest["protocol_hash"],
        "protocol_source": manifest.get("protocol_source"),
        "profile": manifest.get("profile"),
        "overrides": manifest.get("overrides"),
        "dataset": {
            k: manifest["dataset"][k]
            for k in ("adapter", "fingerprint")
            if k in manifest["dataset"]
        },
        "seeds": manifest.get("seeds"),
        "git_commit": git.get("commit"),
        "git_dirty": git.get("dirty"),
        "vprbench": manifest.get("versions", {}).get("vprbench"),
        "started": manifest.get("started"),
        "finished": manifest.get("finished"),
        "cells": manifest.get("matrix", {}).get("cells"),
    }
    # NaN is not JSON: a missing metric (no rooms in global mode) is null
    rows = json.loads(summary.to_json(orient="records", double_precision=15))
    return write_json(path, {"run": head, "summary": rows})


class _CallableModule(types.ModuleType):
    """``vprbench.run`` is this module once it is imported: calling it runs the API."""

    def __call__(self, *args: Any, **kwargs: Any) -> RunResult:
        from vprbench.api import run

        return run(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
