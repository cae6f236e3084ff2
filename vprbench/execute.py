"""Execute the cells of a run, one environment at a time: the stage functions in order.

    select (environment, map) -> train -> describe (cached) -> localize -> score -> write

The steps themselves are :mod:`vprbench.cells` (select, tag, describe, localize and
score) and :mod:`vprbench.models` (build or fine-tune a stage's describer). The local
runner (:mod:`vprbench.run`) and a Dask cell task (:mod:`vprbench.graph`) both execute
cells through :func:`run_cells`, so a cell is computed the same way on either.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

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
from vprbench.describe.backend import set_threads
from vprbench.describe.weights import weights_provenance
from vprbench.integrity import read_cell_records, write_cell_records
from vprbench.matrix import Cell, Matrix, Setting, cell_slug
from vprbench.models import Models
from vprbench.protocol import Protocol
from vprbench.runlog import log
from vprbench.runlog import stage as log_stage
from vprbench.timing import StageTimer

__all__ = ["headline", "new_state", "run_cells", "run_environment"]

logger = logging.getLogger(__name__)


def new_state(
    protocol: Protocol, unit_timing: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """What executing cells gathers for the manifest and the outputs (one per run).

    ``unit_timing``: describing time measured by a cell's Dask describe tasks."""
    return {
        "datasets": {}, "training": {}, "describers": {}, "examples": {}, "ran": [],
        "plans": {}, "map_rows": {}, "recomputed": [], "warnings": [],
        "unit_timing": unit_timing or {},
        "weights": _checkpoints(protocol),
    }  # fmt: skip


def run_cells(
    protocol: Protocol,
    matrix: Matrix,
    out_dir: Path,
    cache_dir: Path,
    cache: DescriptorCache,
    timer: StageTimer,
    progress: bool,
    state: dict[str, Any],
    cells_only: set[str] | None = None,
) -> dict[str, pd.DataFrame]:
    """{cell id: records} of the matrix's cells (just ``cells_only``, if given)."""
    done: dict[str, pd.DataFrame] = {}
    for environment, setting in matrix.settings.items():
        cells = [c for c in matrix.cells if c.setting.environment == environment]
        if cells_only is not None:
            cells = [c for c in cells if c.cell_id in cells_only]
        if cells:
            done.update(
                run_environment(
                    protocol, setting, cells, out_dir, cache_dir, cache, timer, progress, state
                )
            )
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


def _rooms_absent_from_map(map_rows: pd.DataFrame, query_rows: pd.DataFrame) -> dict[str, int]:
    """{room: number of queries} for query rooms that no map image has."""
    rooms = query_rows["room"].astype(str)
    absent = rooms[(rooms != "") & ~rooms.isin(set(map_rows["room"].astype(str)))]
    return {str(k): int(v) for k, v in absent.value_counts().sort_index().items()}


def _seed_everything(seed: int) -> None:
    np.random.seed(seed)
    try:
        import torch

        torch.manual_seed(seed)
    except ImportError:
        pass


def run_environment(
    protocol: Protocol,
    setting: Setting,
    cells: list[Cell],
    out_dir: Path,
    cache_dir: Path,
    cache: DescriptorCache,
    timer: StageTimer,
    progress: bool,
    state: dict[str, Any],
) -> dict[str, pd.DataFrame]:
    """Run ``cells`` of one environment: select, then per pending cell train -> describe
    -> localize -> score -> write its records under ``out_dir/cells``; return every
    cell's records (finished ones read back). ``state`` gathers what the manifest reports."""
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
        # and who trained its networks: a resumed run's manifest still names them
        names = [models.network_name(cell, s) for s in cell.stages]
        trained = {n: models.info[n] for n in names if n in models.info}
        write_cell_records(
            path, records, tag, cell.cell_id, describe=timing, weights=weights, training=trained
        )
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
