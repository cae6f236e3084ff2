"""The describers of a run's cells: untrained ones built once and shared, trained ones
fine-tuned once per (model, stage, loss, environment, training size, seed)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pandas as pd

from vprbench.data import PlaceSet
from vprbench.data.store import ImageStore
from vprbench.describe import DESCRIBERS, Describer, build_describer
from vprbench.describe.memo import FingerprintMemo
from vprbench.device import resolve_device
from vprbench.finetune import finetune
from vprbench.matrix import Cell, config_hash
from vprbench.protocol import Protocol
from vprbench.runlog import log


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
            for stage in cell.stages:
                self.uses[self.key(cell, stage)] = self.uses.get(self.key(cell, stage), 0) + 1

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

    @staticmethod
    def network_name(cell: Cell, stage: str) -> str:
        """The name a trained network goes by in the manifest's ``training`` block."""
        return (
            f"{cell.model} [{stage}] {cell.setting.environment} n={cell.train_size} "
            f"seed={cell.seed}"
        )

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
        cls = DESCRIBERS.get(conf.name)  # a Describer subclass (checked by vprbench.validate)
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
        self.info[self.network_name(cell, stage)] = model.info
        return model.describer

    def done(self, cell: Cell) -> None:
        for stage in cell.stages:
            key = self.key(cell, stage)
            self.uses[key] -= 1
            if self.uses[key] <= 0:
                self.trained.pop(key, None)
