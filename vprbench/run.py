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
import logging
import resource
import sys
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

from vprbench import cells as cell_steps
from vprbench.cache import DescriptorCache
from vprbench.cells import (
    CachedDescribe,
    add_timing,
    cell_tag,
    finished_cell,
    load_environment,
    localize_cell,
    subsample_map,
)
from vprbench.data import representatives
from vprbench.data.store import ImageStore
from vprbench.describe.backend import set_threads, thread_count, tune_allocator
from vprbench.describe.memo import FingerprintMemo
from vprbench.describe.weights import weights_provenance
from vprbench.errors import VPRBenchError
from vprbench.faults import clean_stale_temporaries, folder_lock, remove_if_only_lock
from vprbench.folder import MARKER, FolderInUse, claim, owner
from vprbench.integrity import file_sha256, read_cell_records, seal, write_cell_records
from vprbench.matrix import Cell, Matrix, Setting, cell_slug, config_hash, expand
from vprbench.metrics import CELL_KEYS
from vprbench.models import Models
from vprbench.output_index import RUN_ONLY, unchanged_manifest
from vprbench.outputs import write_outputs
from vprbench.overlay import usable_cache
from vprbench.protocol import Protocol
from vprbench.results import (
    git_commit,
    package_versions,
    write_json,
    write_results_json,
    write_text,
)
from vprbench.runlog import LOG_FILE, log, run_log
from vprbench.runlog import stage as log_stage
from vprbench.timing import StageTimer as _Timer  # stages exclusive: render inside describe

__all__ = ["RunResult", "run_protocol", "write_results_json"]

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
    models = Models(protocol, out_dir / "checkpoints", progress, cache_dir)
    base_fps: dict[str, str] = {}
    for cell in cells:
        for stage in cell.stages:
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
        finished = finished_cell(path, tag, cell, query_rows, state)
        if finished is not None:
            done[cell.cell_id] = finished
        else:
            pending.append((cell, path, tag))
    extent = _extent(pd.concat([map_all[["x", "y"]], query_rows[["x", "y"]]]))
    if setting.d > extent > 0:
        message = (
            f"{setting.environment}: localization.d = {setting.d:g} m exceeds the extent of "
            f"the map and queries ({extent:.1f} m across): every prediction counts as correct"
        )
        state["warnings"].append(message)
        logger.warning("vprbench: warning: %s", message)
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
            stage_models = {s: models.get(cell, s, places, map_rows, store) for s in cell.stages}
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
            records = localize_cell(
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
        state["recomputed"].extend(describe.recomputed)
        describe.recomputed.clear()
        # which checkpoint made these records, by content, beside them
        labels = {getattr(cell.describers, s).label for s in cell.stages}
        weights = {k: v["sha256"] for k, v in state["weights"].items() if k in labels}
        write_cell_records(path, records, tag, cell.cell_id, describe=timing, weights=weights)
        # what a rerun reads back, not the frame in memory: the outputs drawn from them
        # (their index digests) must not depend on whether a cell was computed or resumed
        # (a single-step cell's room outcomes are None in memory, NaN read back)
        stored = read_cell_records(path, tag, cell.cell_id)[0]
        done[cell.cell_id] = records if stored is None else stored
        log.info(
            "cell %d/%d %s: %s (%.1f s)", number, len(pending), cell.cell_id,
            headline(records), time.perf_counter() - cell_start,
        )  # fmt: skip
        state["ran"].append(cell.cell_id)
        models.done(cell)
        for name, entry in timing.items():
            add_timing(state, name, entry)
    state["training"].update(models.info)
    for name, info in models.info.items():
        for why in info.get("recomputed", []):
            state["recomputed"].append({"what": f"checkpoint of {name}", "why": why})
    state["examples"].setdefault(setting.environment, _examples(protocol, cells, query_rows, store))
    return done


def _checkpoints(protocol: Protocol) -> dict[str, dict[str, Any]]:
    """{describer label: the weights file it was built from (path, size, sha256)}, for
    every describer whose conf names one: a random and a real checkpoint of the same
    model read differently in every result."""
    out: dict[str, dict[str, Any]] = {}
    for pair in protocol.describers:
        for conf in (pair.coarse, pair.fine):
            if conf.label in out or "weights" not in conf.conf:
                continue
            found = weights_provenance(conf.conf["weights"])
            if found is not None:
                out[conf.label] = found
    return out


def _extent(rows: pd.DataFrame) -> float:
    """The diagonal of the places' bounding box (m): no two of them are farther apart."""
    if rows.empty:
        return 0.0
    xy = rows[["x", "y"]].to_numpy(np.float64)
    return float(np.hypot(*(xy.max(axis=0) - xy.min(axis=0))))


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
    cache_overlay: Path | None = None,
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

    A cache on a read-only disk (or any cache, with ``cache_overlay``) is read, never
    written: what it holds is reused and what is missing goes to ``cache_overlay``, or,
    without one, to a temporary folder removed afterwards (:mod:`vprbench.overlay`).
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
    with usable_cache(cache_dir, cache_overlay) as cache_dir:
        return _claimed_run(protocol, out_dir, cache_dir, overrides, progress, source,
                            profile, overwrite, lock_timeout)  # fmt: skip


def _claimed_run(
    protocol: Protocol,
    out_dir: Path,
    cache_dir: Path,
    overrides: list[str] | None,
    progress: bool,
    source: str,
    profile: str | None,
    overwrite: bool,
    lock_timeout: float | None,
) -> RunResult:
    """Lock and claim the folders, run, and on a failure leave nothing half-made."""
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
            cell_steps.LOCALIZERS.clear()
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
        "weights": _checkpoints(protocol),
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
        "weights": state["weights"],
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


class _CallableModule(types.ModuleType):
    """``vprbench.run`` is this module once it is imported: calling it runs the API."""

    def __call__(self, *args: Any, **kwargs: Any) -> RunResult:
        from vprbench.api import run

        return run(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
