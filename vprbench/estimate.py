"""The rates a plan's time estimate rests on, measured on this machine: images per second
of each describer (on the run's backend and threads), triplets per second of each
training stage, seconds per image of loading or rendering, images per second of each
perturbation. A few images and one training step each: a rough guide, not a benchmark."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import pandas as pd

from vprbench.finetune import resolve_stage
from vprbench.matrix import Cell
from vprbench.protocol import Protocol

__all__ = ["LOAD_SAMPLE", "load_rate", "model_rates", "perturb_rates"]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """The run's logger says warnings only within the block."""
    from vprbench.runlog import log

    level = log.level
    log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        log.setLevel(level)


def model_rates(
    protocol: Protocol, cells: list[Cell], models: Mapping[str, Any], image: np.ndarray
) -> dict[str, float]:
    """Images per second of each describer and triplets per second of each training stage."""
    from vprbench.describe import build_describer
    from vprbench.describe.backend import configure, set_threads

    rates: dict[str, float] = {}
    batch = np.repeat(image[None], 8, axis=0)
    confs = {
        (cell.describers.coarse if stage == "coarse" else cell.describers.fine).label: getattr(
            cell.describers, stage
        )
        for cell in cells
        for stage in cell.stages
    }
    set_threads(protocol.describe.threads)
    for label, conf in confs.items():
        describer = build_describer(conf.name, conf.conf, device=protocol.device)
        # timed on the backend and threads the run will use (ONNX Runtime is several
        # times faster than eager torch on a CPU); the warm-up pays the export
        configure(describer, protocol.describe.backend, None, protocol.describe.threads)
        describer.describe(batch[:2])  # warm-up
        start = time.perf_counter()
        describer.describe(batch)
        rates[f"{label} img"] = len(batch) / (time.perf_counter() - start)
        if any(m.trained and m.describer == label for m in models.values()):
            from vprbench.losses import build_loss
            from vprbench.train import train

            for stage in ("coarse", "fine"):
                _, conf_t = resolve_stage(stage, "TL", getattr(protocol.training, stage))
                assert conf_t.batch_size is not None
                n = 2 * conf_t.batch_size
                images = np.repeat(image[None], n, axis=0)
                triplets = np.arange(3 * n).reshape(n, 3) % n
                with _quiet():  # the probe's own training steps are not the run's news
                    result = train(
                        describer.model, images, triplets, build_loss("TL"),
                        batch_size=conf_t.batch_size, freeze=conf_t.freeze, bn=conf_t.bn,
                        cache_frozen=conf_t.cache_frozen, preprocess=describer.preprocess,
                        device=describer.torch_device,
                    )  # fmt: skip
                # filling the frozen-prefix cache is paid once per training run; the
                # two-step probe would overstate it, so only the step rate is used
                rates[f"{label} {stage} triplets"] = result.triplets_per_second
    return rates


#: images a load rate is timed on: one chunk of the synthetic world's render cache
LOAD_SAMPLE = 64


def load_rate(places: Any, rows: pd.DataFrame) -> tuple[np.ndarray, float]:
    """(the first image, seconds per image a run's loading or rendering costs).

    The first load pays what an environment costs once (a synthetic world's painting and
    lighting, its first render chunk); the rate is timed on the next ``LOAD_SAMPLE``
    images, which cost what each further block of images does.
    """
    first = places.load(rows.iloc[:1])[0]
    block = rows.iloc[LOAD_SAMPLE : 2 * LOAD_SAMPLE]
    if block.empty:
        block = rows.iloc[1:LOAD_SAMPLE]
    if block.empty:
        return first, 0.0
    start = time.perf_counter()
    places.load(block)
    return first, (time.perf_counter() - start) / len(block)


def perturb_rates(perturbations: dict[str, tuple[str, Any]], image: np.ndarray) -> dict[str, float]:
    """Images per second of each perturbation the matrix applies, timed on 4 copies."""
    batch = np.repeat(image[None], 4, axis=0)
    ids = [f"plan-{i}" for i in range(len(batch))]
    rates = {}
    for label, perturbation in perturbations.values():
        if f"perturb {label}" in rates:
            continue
        start = time.perf_counter()
        perturbation.apply_batch(batch, ids, 0)
        rates[f"perturb {label}"] = len(batch) / max(time.perf_counter() - start, 1e-9)
    return rates
