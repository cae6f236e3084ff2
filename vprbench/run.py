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

import json
import resource
import time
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
from vprbench.describe.backend import backend_of, configure, set_threads, tune_allocator
from vprbench.finetune import finetune
from vprbench.localize import Prediction, localize_global, localize_hierarchical
from vprbench.matrix import Cell, Matrix, Setting, cell_slug, config_hash, expand
from vprbench.metrics import CELL_KEYS, SCORING_VERSION, restore_strings, score_queries
from vprbench.outputs import write_outputs
from vprbench.pipeline import describe_stream
from vprbench.protocol import Protocol
from vprbench.results import (
    git_commit,
    package_versions,
    read_table,
    write_json,
    write_table,
    write_text,
)
from vprbench.timing import StageTimer as _Timer  # stages exclusive: render inside describe

__all__ = ["RunResult", "is_finished", "run_protocol", "subsample_map"]


@dataclass
class RunResult:
    out_dir: Path
    summary: pd.DataFrame
    records: pd.DataFrame
    files: list[Path] = field(default_factory=list)
    skipped_cells: list[str] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)


def _peak_memory_mb() -> dict[str, float]:
    peak = {"cpu_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    try:
        import torch

        if torch.cuda.is_available():
            peak["cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    except ImportError:
        pass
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
    with the number of images."""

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


class Models:
    """The describer of each (cell, stage): untrained ones shared, trained ones fine-tuned once.

    A model is dropped once the last pending cell that uses it is done.
    """

    def __init__(self, protocol: Protocol, checkpoint_root: Path, progress: bool) -> None:
        self.protocol, self.root, self.progress = protocol, checkpoint_root, progress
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
            self.base[conf.label] = build_describer(
                conf.name, conf.conf, device=self.protocol.device
            )
        return self.base[conf.label]

    def get(
        self, cell: Cell, stage: str, places: PlaceSet, map_rows: pd.DataFrame, store: ImageStore
    ) -> Describer:
        conf, loss = getattr(cell.describers, stage), cell.stage_loss(stage)
        if loss == "none":
            return self.untrained(conf)
        key = self.key(cell, stage)
        if key not in self.trained:
            training = self.protocol.training
            model = finetune(
                conf, stage, loss, getattr(training, stage), training.validation, places,
                map_rows, store, seed=cell.seed, d=cell.setting.d,
                checkpoint_root=self.root, device=self.protocol.device, progress=self.progress,
            )  # fmt: skip
            self.trained[key] = model.describer
            name = f"{cell.model} [{stage}] {cell.setting.environment} n={cell.train_size}"
            self.info[f"{name} seed={cell.seed}"] = model.info
        return self.trained[key]

    def done(self, cell: Cell) -> None:
        for stage in self.stages(cell):
            key = self.key(cell, stage)
            self.uses[key] -= 1
            if self.uses[key] <= 0:
                self.trained.pop(key, None)


def is_finished(path: Path, tag: str) -> bool:
    """A cell's records are stored at ``path`` with the tag this run would give them."""
    meta = path.with_suffix(".json")
    try:
        return path.exists() and json.loads(meta.read_text()).get("tag") == tag
    except (OSError, ValueError):
        return False


def _finished_cell(path: Path, tag: str) -> pd.DataFrame | None:
    if not is_finished(path, tag):
        return None
    try:
        return restore_strings(read_table(path))
    except (OSError, ValueError, pd.errors.ParserError):
        return None  # unreadable: recompute the cell


def _cell_tag(protocol: Protocol, cell: Cell, places: PlaceSet, base_fps: dict[str, str]) -> str:
    stages = Models.stages(cell)
    return config_hash(
        {
            "cell": cell.config(),
            "dataset": [protocol.dataset.model_dump(mode="json"), places.fingerprint],
            "selection": [protocol.map.sequences, protocol.queries.sequences],
            "localization": protocol.localization.model_dump(mode="json", exclude={"d", "mode"}),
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


class _Describe:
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
            self.backends[describer.name] = backend_of(describer)
            self.seconds[describer.name] = (
                self.seconds.get(describer.name, 0.0) + time.perf_counter() - start
            )
            self.images[describer.name] = self.images.get(describer.name, 0) + len(sub)
            return out

        return self.cache.get(key, rows["id"].tolist(), compute)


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
    depth = max(loc.k, 5)
    parts = []
    for condition in cell.setting.query_conditions:
        mask = (query_rows["condition"] == condition).to_numpy()
        queries = query_rows[mask].reset_index(drop=True)
        prediction: Prediction
        if coarse is not None and reps is not None:
            prediction = localize_hierarchical(
                coarse[1][mask], fine[1][mask], coarse[0][reps.index.to_numpy()],
                reps["room"].to_numpy(), fine[0], map_rows["room"].to_numpy(), map_xy,
                h1=loc.h1, h2=loc.h2, confidence=loc.confidence.kind,
                temperature=loc.confidence.temperature, k=depth,
            )  # fmt: skip
        else:
            prediction = localize_global(fine[1][mask], fine[0], map_xy, k=depth)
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
    models = Models(protocol, out_dir / "checkpoints", progress)
    base_fps: dict[str, str] = {}
    for cell in cells:
        for stage in Models.stages(cell):
            conf = getattr(cell.describers, stage)
            base_fps.setdefault(conf.label, models.untrained(conf).fingerprint())
    with timer("load"):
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
    done: dict[str, pd.DataFrame] = {}
    pending = []
    for cell in cells:
        path = out_dir / "cells" / f"{cell_slug(cell.cell_id)}.csv"
        tag = _cell_tag(protocol, cell, places, base_fps)
        finished = _finished_cell(path, tag)
        if finished is not None:
            done[cell.cell_id] = finished
        else:
            pending.append((cell, path, tag))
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
    }
    if not pending:
        return done
    _seed_everything(protocol.seed)
    models.count([cell for cell, _, _ in pending])
    validation = places.table[places.table["role"] == "validation"]
    trains = any(c.stage_loss(s) != "none" for c, _, _ in pending for s in Models.stages(c))
    # validation images are rendered only when a model is fine-tuned (checkpoint selection)
    store = ImageStore(places, pd.concat([map_all, query_rows, *([validation] if trains else [])]))
    describe = _Describe(
        cache, places, store, progress, timer, protocol.sweep.workers, protocol.describe
    )
    bar = tqdm(
        pending,
        desc=f"cells [{setting.environment}]",
        unit="cell",
        disable=not progress or len(pending) < 2,
    )
    for cell, path, tag in bar:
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
        write_table(path, records)
        write_json(path.with_suffix(".json"), {"tag": tag, "cell": cell.cell_id})
        done[cell.cell_id] = records
        state["ran"].append(cell.cell_id)
        models.done(cell)
    state["training"].update(models.info)
    for name, seconds in describe.seconds.items():
        entry = state["describers"].setdefault(name, {"seconds": 0.0, "images": 0})
        entry["seconds"] += seconds
        entry["images"] += describe.images[name]
        entry["backend"] = describe.backends.get(name, "torch")
    state["examples"].setdefault(setting.environment, _examples(protocol, cells, query_rows, store))
    return done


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
    cells_only: set[str] | None = None,
) -> RunResult:
    """Run every cell of ``protocol`` and write its results folder; return the summary.

    ``cells_only`` (a worker's task, vprbench.distributed): run just those cells, storing
    their records under ``cells/``, and write no report (the summary is left empty).
    """
    started = datetime.now(timezone.utc)
    timer = _Timer()
    threads = set_threads(protocol.describe.threads)
    allocator = tune_allocator()  # no mmap/munmap of every large activation
    out_dir = protocol.results_dir(results_root)
    cache_dir = cache_dir or (out_dir.parent / "cache")
    cache = DescriptorCache(cache_dir / "descriptors")
    matrix: Matrix = expand(protocol, source)
    state: dict[str, Any] = {
        "datasets": {}, "training": {}, "describers": {}, "examples": {}, "ran": [],
        "plans": {}, "map_rows": {},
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
    with timer("report"):
        records = pd.concat([done[c.cell_id] for c in matrix.cells], ignore_index=True)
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
        "versions": package_versions(),
        "git": git_commit(),
        "started": started.isoformat(),
        "finished": datetime.now(timezone.utc).isoformat(),
        "stage_seconds": timer.totals(),  # exclusive; with "other" they add up to the wall
        "execution": {"threads": threads, "glibc_no_mmap": allocator},
        "peak_memory": _peak_memory_mb(),
    }
    files.append(write_json(out_dir / "manifest.json", manifest))
    return RunResult(out_dir, summary, records, files, resumed, manifest)
