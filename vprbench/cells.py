"""The steps of one cell that executing it (:mod:`vprbench.execute`, for the local runner
and a Dask cell task alike), a plan (:mod:`vprbench.plan`) and the Dask graph
(:mod:`vprbench.graph`) share: select the environment and the cell's map, tag the cell,
find its stored records, describe through the descriptor cache, localize and score."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.cache import DescriptorCache
from vprbench.data import ADAPTERS, PlaceSet, select
from vprbench.data.store import ImageStore
from vprbench.describe import Describer
from vprbench.describe.backend import backend_of, configure
from vprbench.describe.stream import describe_stream
from vprbench.finetune import training_code
from vprbench.integrity import check_descriptors, check_records, read_cell_records
from vprbench.localize import GlobalLocalizer, HierarchicalLocalizer, LocalizerCache, Prediction
from vprbench.matrix import Cell, Setting, config_hash
from vprbench.metrics import CELL_KEYS, SCORING_VERSION, oracle_room_correct, score_queries
from vprbench.protocol import Protocol
from vprbench.timing import StageTimer

logger = logging.getLogger(__name__)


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


def cell_tag(protocol: Protocol, cell: Cell, places: PlaceSet, base_fps: dict[str, str]) -> str:
    """What a cell's stored records depend on; a stored cell with another tag is rerun."""
    stages = cell.stages
    return config_hash(
        {
            "cell": cell.config(),
            "dataset": [protocol.dataset.model_dump(mode="json"), places.fingerprint],
            "selection": [protocol.map.sequences, protocol.queries.sequences],
            "localization": protocol.localization.identity(exclude=("d", "mode")),
            "training": {
                stage: {
                    **protocol.training.model_dump(mode="json")[stage],
                    "code": training_code(cell.stage_loss(stage)),  # an edit trains again
                }
                for stage in stages
                if cell.stage_loss(stage) != "none"
            },
            "validation": protocol.training.validation.model_dump(mode="json"),
            "train_sampling": protocol.sweep.train_sampling,
            "describers": {s: base_fps[getattr(cell.describers, s).label] for s in stages},
            "scoring": [SCORING_VERSION, CELL_KEYS],
        }
    )


def is_finished(path: Path, tag: str) -> bool:
    """A cell's records are stored at ``path`` with this run's tag and an intact checksum."""
    meta = path.with_suffix(".json")
    try:
        cell = json.loads(meta.read_text()).get("cell")
    except (OSError, ValueError, AttributeError):
        return False
    return read_cell_records(path, tag, str(cell))[0] is not None


def finished_cell(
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
        note_recomputed(state, f"cell records {path.name}", why)
        return None
    for name, entry in (meta.get("describe") or {}).items():
        add_timing(state, name, entry)
    for name, entry in (meta.get("training") or {}).items():
        state["training"].setdefault(name, entry)  # the networks behind resumed records
    return records


def note_recomputed(state: dict[str, Any], what: str, why: str) -> None:
    """Report a damaged artifact: in the manifest (``recomputed``) and on stderr."""
    state["recomputed"].append({"what": what, "why": why})
    logger.warning("vprbench: %s: %s; recomputing it", what, why)


def add_timing(state: dict[str, Any], name: str, entry: dict[str, Any]) -> None:
    """Add one stored or measured describing time to the run's per-describer totals."""
    total = state["describers"].setdefault(name, {"seconds": 0.0, "images": 0})
    total["seconds"] += float(entry.get("seconds", 0.0))
    total["images"] += int(entry.get("images", 0))
    if "backend" in entry:  # stored with the cell, so a resumed run reports it too
        total["backend"] = entry["backend"]


def perturbation_key(
    cell: Cell, which: str, meta: dict[str, Any] | None = None, width: int | None = None
) -> str:
    """The perturbation part of a cell's descriptor block key for ``which`` image set
    (``fingerprint|seed``, or ``none``), as :class:`CachedDescribe` keys it: give the
    images' ``width`` (:attr:`ImageStore.width`), as a level can be the identity at one
    width only."""
    p = cell.perturbation
    if not p.touches(which):
        return "none"
    # bound to the environment's camera as CachedDescribe binds it, so the cache keys agree
    built = p.build().bind(meta or {})
    return "none" if built.is_identity(width) else f"{built.fingerprint()}|{cell.seed}"


class CachedDescribe:
    """Descriptors of table rows by one model under a cell's perturbation, through the cache."""

    def __init__(
        self,
        cache: DescriptorCache,
        places: PlaceSet,
        store: ImageStore,
        progress: bool,
        timer: StageTimer,
        workers: int = 1,
        execution: Any = None,
    ) -> None:
        self.cache, self.places, self.store, self.progress = cache, places, store, progress
        self.timer, self.workers = timer, workers
        self.execution = execution  # protocol.describe: backend and threads
        self.seconds: dict[str, float] = {}
        self.images: dict[str, int] = {}
        self.backends: dict[str, str] = {}
        #: damaged artifacts of describing made anew (ONNX exports), for the manifest
        self.recomputed: list[dict[str, str]] = []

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
            backend = getattr(describer, "_backend", None)
            if backend is not None and backend.recomputed:
                self.recomputed.extend(backend.recomputed)
                backend.recomputed.clear()
            self.seconds[describer.name] = (
                self.seconds.get(describer.name, 0.0) + time.perf_counter() - start
            )
            self.images[describer.name] = self.images.get(describer.name, 0) + len(sub)
            return out

        return self.cache.get(key, rows["id"].tolist(), compute)


#: this process's last localizer (vprbench.localize.LocalizerCache)
LOCALIZERS = LocalizerCache()


def localize_cell(
    cell: Cell,
    protocol: Protocol,
    map_rows: pd.DataFrame,
    query_rows: pd.DataFrame,
    coarse: tuple[np.ndarray, np.ndarray] | None,
    fine: tuple[np.ndarray, np.ndarray],
    reps: pd.DataFrame | None,
) -> pd.DataFrame:
    """The per-query records of ``cell`` under each of its query conditions."""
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

        def oracle(mask: np.ndarray, queries: pd.DataFrame) -> np.ndarray | None:
            # the fine stage alone with the true room given (metrics: oracle-room R@1)
            xy = queries[["x", "y"]].to_numpy(dtype=np.float64)
            return oracle_room_correct(
                fine[1][mask], queries["room"].to_numpy(), xy, fine[0], map_rooms, map_xy,
                cell.setting.d,
            )  # fmt: skip
    else:
        single = LOCALIZERS.get(GlobalLocalizer, fine[0], map_xy, **options)

        def locate(mask: np.ndarray) -> Prediction:
            return single.locate(fine[1][mask])

        def oracle(mask: np.ndarray, queries: pd.DataFrame) -> np.ndarray | None:
            return None  # single-step: no rooms to be given

    parts = []
    for condition in cell.setting.query_conditions:
        mask = (query_rows["condition"] == condition).to_numpy()
        queries = query_rows[mask].reset_index(drop=True)
        prediction = locate(mask)
        hits = oracle(mask, queries)
        parts.append(score_queries(queries, map_rows, prediction, cell.setting.d, hits))
    records = pd.concat(parts, ignore_index=True)
    keys = pd.DataFrame(cell.keys(), index=records.index)
    return pd.concat([keys[CELL_KEYS], records], axis=1)
