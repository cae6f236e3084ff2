"""The units of a run as a task graph keyed by content hashes (run by vprbench.distributed).

    train (model x stage x seed)  ->  describe (model x image set x perturbation)  ->  cell

A run is made of three kinds of unit:

- ``train``: one fine-tuning job, keyed by its checkpoint folder's name
  (``<stage>-<loss>-<key>``, the hash of the describer, loss, training and validation
  config, training images and seed, :func:`vprbench.finetune.checkpoint_dir`). Cells
  that need the same model share it; it writes only into that checkpoint folder.
- ``describe``: one model's descriptors of one image set (a cell's map rows, or the
  queries) under one perturbation level, keyed by the descriptor cache's block key
  (:func:`vprbench.cache.block_key`: describer fingerprint, dataset fingerprint,
  perturbation fingerprint, seed) plus a hash of the image ids. A fine-tuned model's
  weights are known only once it is trained, so its key hashes the checkpoint folder's
  key in place of the weights' fingerprint. It writes one cache chunk.
- ``cell``: localization and scoring of one cell, keyed by the cell's tag (the hash its
  stored records carry, everything the cell depends on). It depends on the describe
  units of its models (and so on their training) and finds every descriptor in the cache.

Two cells needing the same descriptors or model therefore share one unit, and a unit
that already ran is a cache hit when it runs again (a finished training is loaded, a
described image is not described again, a finished cell is skipped by its tag). Every
unit writes atomically, so one lost with its worker is simply run again. Units that run
a torch model on CUDA (training, describing with a torch model when the device resolves
to CUDA) ask for one ``GPU`` worker resource; the others ask for none (a protocol with
an explicit ``device: cuda...`` makes cell units ask too, since they load models there).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vprbench.cache import DescriptorCache, block_key
from vprbench.matrix import Cell, cell_slug, config_hash, expand
from vprbench.protocol import Protocol

__all__ = ["Unit", "build_graph", "prerender", "run_unit", "wants_gpu"]


@dataclass
class Unit:
    """One task: ``key`` (content hash), ``kind``, what to run and the keys it needs."""

    key: str
    kind: str  # "train" | "describe" | "cell"
    spec: dict[str, Any]
    deps: list[str] = field(default_factory=list)
    gpu: bool = False


def wants_gpu(protocol: Protocol) -> bool:
    """Whether torch work of ``protocol`` runs on CUDA (``device`` cuda, or auto with CUDA).

    An explicit ``cuda`` is taken as is: the client that builds the graph need not have
    the GPU its workers have.
    """
    if protocol.device == "auto":
        from vprbench.device import resolve_device

        return resolve_device("auto").type == "cuda"
    return protocol.device.startswith("cuda")


def _is_torch(describer: Any) -> bool:
    return getattr(describer, "model", None) is not None


def build_graph(
    protocol: Protocol,
    *,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    source: str = "",
) -> list[Unit]:
    """The units of ``protocol``'s pending cells, each after the units it depends on.

    Cells already finished (stored with their tag) add nothing.
    """
    from vprbench.cells import (
        cell_tag,
        is_finished,
        load_environment,
        perturbation_key,
        subsample_map,
    )
    from vprbench.data.store import ImageStore
    from vprbench.finetune import checkpoint_dir, resolve_stage, split_validation
    from vprbench.models import Models

    out_dir = protocol.results_dir(results_root)
    cache_dir = Path(cache_dir or (out_dir.parent / "cache"))
    matrix = expand(protocol, source)
    helper = Models(protocol, out_dir / "checkpoints", progress=False, cache_dir=cache_dir)
    gpu = wants_gpu(protocol)
    units: dict[str, Unit] = {}
    for env, setting in matrix.settings.items():
        cells = [c for c in matrix.cells if c.setting.environment == env]
        places, map_all, query_rows = load_environment(protocol, setting, cache_dir)
        width = ImageStore(places, map_all).width  # a level's identity depends on it
        confs = {
            getattr(c.describers, s).label: getattr(c.describers, s)
            for c in cells
            for s in c.stages
        }
        base_fps = {label: helper.base_fingerprint(conf) for label, conf in confs.items()}
        for cell in cells:
            tag = cell_tag(protocol, cell, places, base_fps)
            if is_finished(out_dir / "cells" / f"{cell_slug(cell.cell_id)}.csv", tag):
                continue
            map_rows = subsample_map(
                map_all, cell.train_size, protocol.sweep.train_sampling, cell.seed
            )
            needs: list[str] = []
            for stage in cell.stages:
                conf = getattr(cell.describers, stage)
                loss = cell.stage_loss(stage)
                where = {"environment": env, "cell": cell.cell_id, "stage": stage}
                model_id, train_key = base_fps[conf.label], None
                if loss != "none":
                    spec, training = resolve_stage(stage, loss, getattr(protocol.training, stage))
                    train_rows, val_rows = split_validation(
                        map_rows, places, protocol.training.validation
                    )
                    directory = checkpoint_dir(
                        helper.untrained(conf), stage, spec, training, protocol.training.validation,
                        places, train_rows, val_rows, seed=cell.seed, d=setting.d,
                        root=out_dir / "checkpoints",
                    )  # fmt: skip
                    train_key = f"vprbench-train-{directory.name}"
                    units.setdefault(
                        train_key, Unit(train_key, "train", {**where, "kind": "train"}, gpu=gpu)
                    )
                    model_id = f"trained:{directory.name}"
                    needs.append(train_key)
                for which, rows in (("map", map_rows), ("queries", query_rows)):
                    pkey = perturbation_key(cell, which, places.meta, width)
                    pfp, _, seed = pkey.partition("|")
                    block = block_key(
                        model_id, places.fingerprint, pfp, int(seed) if seed else None
                    )
                    ids = config_hash(rows["id"].astype(str).tolist())
                    key = f"vprbench-describe-{block[:24]}-{which}-{ids[:12]}"
                    units.setdefault(
                        key,
                        Unit(key, "describe", {**where, "kind": "describe", "which": which},
                             [train_key] if train_key else [],
                             gpu=gpu and _is_torch(helper.untrained(conf))),
                    )  # fmt: skip
                    needs.append(key)
            key = f"vprbench-cell-{tag[:32]}"
            units[key] = Unit(
                key, "cell", {"kind": "cell", "cell": cell.cell_id}, list(dict.fromkeys(needs)),
                gpu=protocol.device.startswith("cuda"),
            )  # fmt: skip
    return list(units.values())  # insertion order: every unit after its dependencies


def prerender(protocol: Protocol, cache_dir: Path) -> None:
    """Render every image the run's cells read into the render cache, once, here: the
    workers then read them instead of each rendering the same images at the same time
    (run by the client of a local cluster while its workers start)."""
    from vprbench.cells import load_environment
    from vprbench.data.store import ImageStore

    matrix = expand(protocol)
    for env, setting in matrix.settings.items():
        places, map_all, query_rows = load_environment(protocol, setting, cache_dir)
        cells = [c for c in matrix.cells if c.setting.environment == env]
        ImageStore.for_cells(places, map_all, query_rows, cells).ensure()


def run_unit(
    payload: dict[str, Any],
    spec: dict[str, Any],
    results_root: str | None,
    cache_dir: str | None,
    *needed: Any,
) -> dict[str, Any]:
    """Run one unit (on a worker); ``needed`` are the results of the units it depends on.

    Returns the describing time it measured ({describer: {seconds, images}}), which a
    cell unit stores with its records so the run still reports time per image.
    """
    from vprbench.describe.backend import set_threads, tune_allocator
    from vprbench.models import Models

    if Models.shared is None and _on_worker():
        Models.shared = {}  # this worker's later tasks reuse the describers it built
        _Environment.shared = {}  # and the environment the last one loaded
    protocol = Protocol.model_validate(payload)
    root = None if results_root is None else Path(results_root)
    cache = None if cache_dir is None else Path(cache_dir)
    if spec["kind"] == "cell":
        timing: dict[str, dict[str, Any]] = {}
        for result in needed:
            for name, entry in result.items():
                total = timing.setdefault(name, {"seconds": 0.0, "images": 0})
                total["seconds"] += entry["seconds"]
                total["images"] += entry["images"]
                if "backend" in entry:
                    total["backend"] = entry["backend"]
        _cell_unit(protocol, spec["cell"], root, cache, timing)
        return {}
    set_threads(protocol.describe.threads)  # as a run sets them: same numerics
    tune_allocator()
    return _model_unit(protocol, spec, root, cache)


def _on_worker() -> bool:
    """Whether this runs inside a Dask worker (not in the client or a local run)."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


class _Environment:
    """An environment's places, map and query tables and image store, as a local run
    loads them once (validation images included when any of its cells fine-tunes)."""

    #: A Dask worker keeps its last environment here (keyed by protocol hash, environment
    #: and cache folder), so a task does not load and read in again what the last one
    #: did; None (load every time) outside a worker.
    shared: dict[tuple[str, str, str], tuple[Any, ...]] | None = None
    _lock = threading.Lock()  # tasks of one worker may run in several threads at once

    @classmethod
    def get(cls, protocol: Protocol, matrix: Any, setting: Any, cache_dir: Path) -> tuple:
        key = (protocol.hash(), setting.environment, str(cache_dir))
        shared = cls.shared
        if shared is not None:
            with cls._lock:
                if key in shared:
                    return shared[key]
        from vprbench.cells import load_environment
        from vprbench.data.store import ImageStore

        places, map_all, query_rows = load_environment(protocol, setting, cache_dir)
        cells = [c for c in matrix.cells if c.setting.environment == setting.environment]
        store = ImageStore.for_cells(places, map_all, query_rows, cells)
        loaded = (places, map_all, query_rows, store)
        if shared is not None:
            with cls._lock:
                shared.clear()  # one environment at a time: its images can be large
                shared[key] = loaded
        return loaded


def _model_unit(
    protocol: Protocol, spec: dict[str, Any], root: Path | None, cache_dir: Path | None
) -> dict[str, Any]:
    """A train or describe unit: what ``_run_environment`` does for that part of one cell."""
    from vprbench.cells import CachedDescribe, subsample_map
    from vprbench.models import Models
    from vprbench.timing import StageTimer

    out_dir = _claimed(protocol, root)
    cache_dir = Path(cache_dir or (out_dir.parent / "cache"))
    matrix = expand(protocol)
    cell: Cell = next(c for c in matrix.cells if c.cell_id == spec["cell"])
    setting = matrix.settings[spec["environment"]]
    places, map_all, query_rows, store = _Environment.get(protocol, matrix, setting, cache_dir)
    map_rows = subsample_map(map_all, cell.train_size, protocol.sweep.train_sampling, cell.seed)
    models = Models(protocol, out_dir / "checkpoints", progress=False)
    model = models.get(cell, spec["stage"], places, map_rows, store)
    if spec["kind"] == "train":  # the checkpoint folder is the result
        return {}
    cache = DescriptorCache(cache_dir / "descriptors")
    describe = CachedDescribe(
        cache, places, store, False, StageTimer(), protocol.sweep.workers, protocol.describe
    )
    rows = map_rows if spec["which"] == "map" else query_rows
    describe(model, rows, cell, spec["which"])
    return {
        name: {
            "seconds": describe.seconds[name],
            "images": describe.images[name],
            **({"backend": describe.backends[name]} if name in describe.backends else {}),
        }
        for name in describe.seconds
    }


def _cell_unit(
    protocol: Protocol,
    cell_id: str,
    root: Path | None,
    cache_dir: Path | None,
    timing: dict[str, dict[str, Any]],
) -> None:
    """A cell unit: the cell executed as a local run executes it (:mod:`vprbench.execute`),
    its records stored under ``cells/`` with ``timing``, the describing time its describe
    units measured. Idempotent and atomic, so the tasks of one run share the folders
    without the run lock; only into a folder the client has claimed for this protocol."""
    from vprbench.describe.backend import tune_allocator
    from vprbench.execute import new_state, run_cells
    from vprbench.timing import StageTimer

    tune_allocator()  # as a local run: no mmap/munmap of every large activation
    out_dir = _claimed(protocol, root)
    cache_dir = Path(cache_dir or (out_dir.parent / "cache"))
    cache = DescriptorCache(cache_dir / "descriptors")
    state = new_state(protocol, timing)
    run_cells(
        protocol, expand(protocol), out_dir, cache_dir, cache, StageTimer(), False, state,
        {cell_id},
    )  # fmt: skip


def _claimed(protocol: Protocol, root: Path | None) -> Path:
    """The results folder of ``protocol``, which its client must have claimed."""
    from vprbench.folder import MARKER, FolderInUse, owner

    out_dir = protocol.results_dir(root)
    if owner(out_dir) != protocol.hash():
        raise FolderInUse(
            f"{out_dir}: not claimed for this protocol (hash {protocol.hash()[:12]}, "
            f"{MARKER} says {owner(out_dir) or 'nothing'}); a worker task writes only "
            "into a results folder its client has claimed"
        )
    return out_dir
