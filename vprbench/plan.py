"""``vprbench plan``: what a run would do, what is already done, and roughly how long.

The minimum number of forward passes of a matrix is the number of distinct
(model, image, perturbation draw) triples it needs: every model describes the map
under the cell's map-side perturbation and the queries under the query-side one, and
an identity level (sigma 0, kernel 1, 0 columns) is the clean image, shared by every
cell. Validation passes of fine-tuning (validation and training images, once per saved
checkpoint) come on top and are counted apart. The time estimate times a few images
and one training step on this machine; it is a rough guide, not a measurement.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.cache import DescriptorCache
from vprbench.cells import (
    cell_tag,
    is_finished,
    load_environment,
    perturbation_key,
    subsample_map,
)
from vprbench.data.store import ImageStore
from vprbench.estimate import load_rate, model_rates, perturb_rates
from vprbench.finetune import checkpoint_dir, resolve_stage, split_validation
from vprbench.matrix import SINGLE_STEP, Cell, cell_slug, expand
from vprbench.models import Models
from vprbench.protocol import Protocol

__all__ = ["Plan", "plan_protocol"]


@dataclass
class ModelPlan:
    label: str
    stage: str
    trained: bool
    describer: str
    images: set[tuple[str, str]] = field(default_factory=set)  # (image id, perturbation key)
    cached: int = 0
    status: str = ""
    triplets: int = 0
    validation_passes: int = 0
    fingerprint: str | None = None  # of a trained model, once it is trained


@dataclass
class Plan:
    protocol: Protocol
    cells: list[Cell]
    skipped: list[tuple[str, str]]
    finished: int
    models: dict[str, ModelPlan]
    environments: list[str]
    estimate_s: float | None = None
    rates: dict[str, float] = field(default_factory=dict)
    #: seconds of the estimate per stage a run pays (describe, train, load, perturb)
    stages: dict[str, float] = field(default_factory=dict)
    #: perturbation key -> (its label, the bound perturbation), to time it
    perturbations: dict[str, tuple[str, Any]] = field(default_factory=dict)
    #: images a run would load (render, for the synthetic world) before describing
    images_to_load: int = 0

    @property
    def forward_passes(self) -> int:
        return sum(len(m.images) for m in self.models.values())

    @property
    def to_describe(self) -> int:
        return sum(len(m.images) - m.cached for m in self.models.values())

    def text(self) -> str:
        p = self.protocol
        sizes = {  # protocol axis -> (count, what it counts)
            "describers": (len(p.describers), "describers"),
            "losses": (len(p.losses), "losses"),
            "perturbations": (
                sum(len(a.levels) for a in p.sweep.perturbations) or 1,
                "perturbation levels",
            ),
            "train_size": (len(p.sweep.train_size), "train sizes"),
            "environments": (len(self.environments), "environments"),
            "seeds": (len(p.sweep.seeds or [p.seed]), "seeds"),
        }
        factors = []
        for group in p.sweep.zip:  # zipped axes step together: one factor, not a product
            names = " + ".join(sizes[axis][1] for axis in group)
            factors.append(f"{sizes[group[0]][0]} ({names}, zipped)")
        zipped = {axis for group in p.sweep.zip for axis in group}
        factors += [f"{n} {what}" for axis, (n, what) in sizes.items() if axis not in zipped]
        lines = [
            f"protocol {p.name} (hash {p.hash()[:12]}): {len(self.cells)} cells "
            f"({' x '.join(factors)}"
            + ("; losses entries with their own seeds" if any(x.seeds for x in p.losses) else "")
            + (
                "; single-step baselines added"
                if any(c.losses.loss_id == SINGLE_STEP for c in self.cells)
                else ""
            )
            + f"), {len(self.skipped)} skipped, {self.finished} already finished",
        ]
        lines += [f"  skipped {cell}: {why}" for cell, why in self.skipped[:10]]
        trained = [m for m in self.models.values() if m.trained]
        if trained:
            lines.append(f"models to fine-tune: {len(trained)}")
            lines += [
                f"  {m.label} [{m.stage}]: {m.triplets} triplets; {m.status}" for m in trained
            ]
        lines.append("forward passes (minimum for this matrix):")
        width = max(len(m.label) + len(m.stage) + 3 for m in self.models.values())
        lines.append(f"  {'model'.ljust(width)}  {'images':>8}  {'cached':>8}  {'to describe':>11}")
        for m in self.models.values():
            name = f"{m.label} [{m.stage}]".ljust(width)
            cached = "?" if m.trained and m.fingerprint is None else m.cached
            lines.append(
                f"  {name}  {len(m.images):>8}  {cached!s:>8}  {len(m.images) - m.cached:>11}"
            )
        validation = sum(m.validation_passes for m in trained)
        lines.append(
            f"  total {self.forward_passes} passes, {self.to_describe} still to run"
            + (f" (+ up to {validation} validation passes)" if validation else "")
        )
        if self.estimate_s is not None:
            rates = ", ".join(f"{k} {v:.1f}/s" for k, v in self.rates.items())
            parts = ", ".join(f"{k} {v / 60:.1f}" for k, v in self.stages.items())
            lines.append(
                f"estimated time on this machine: about {self.estimate_s / 60:.1f} min "
                f"({parts} min; not counted: the tables and the report, under a second; "
                f"measured now: {rates})"
            )
        return "\n".join(lines)


def plan_protocol(
    protocol: Protocol,
    *,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    source: str = "",
    measure: bool = True,
) -> Plan:
    out_dir = protocol.results_dir(results_root)
    cache_dir = cache_dir or (out_dir.parent / "cache")
    cache = DescriptorCache(cache_dir / "descriptors", memory=False)
    matrix = expand(protocol, source)
    models: dict[str, ModelPlan] = {}
    helper = Models(protocol, out_dir / "checkpoints", progress=False, cache_dir=cache_dir)
    finished = 0
    first_image = None
    perturbations: dict[str, tuple[str, Any]] = {}
    load_seconds: list[float] = []  # per image, as a run loads (or renders) it
    to_load = 0
    for env, setting in matrix.settings.items():
        cells = [c for c in matrix.cells if c.setting.environment == env]
        places, map_all, queries = load_environment(protocol, setting, cache_dir)
        width = ImageStore(places, map_all).width  # a level's identity depends on it
        if measure:
            first, per_image = load_rate(places, map_all)
            load_seconds.append(per_image)
            first_image = first if first_image is None else first_image
        # as a run fingerprints them: remembered, so a finished run's plan builds no network
        confs = {
            getattr(c.describers, s).label: getattr(c.describers, s)
            for c in cells
            for s in c.stages
        }
        base_fps = {label: helper.base_fingerprint(conf) for label, conf in confs.items()}
        # finished = stored with the tag a run would accept (same check as run.py)
        finished += sum(
            is_finished(out_dir / "cells" / f"{cell_slug(c.cell_id)}.csv",
                         cell_tag(protocol, c, places, base_fps))
            for c in cells
        )  # fmt: skip
        for cell in cells:
            map_rows = subsample_map(
                map_all, cell.train_size, protocol.sweep.train_sampling, cell.seed
            )
            for stage in cell.stages:
                key = f"{helper.key(cell, stage)}@{env}"
                conf = getattr(cell.describers, stage)
                trained = cell.stage_loss(stage) != "none"
                label = cell.model if trained else conf.label
                if trained:
                    label += f" {env} n={cell.train_size} seed={cell.seed}"
                model = models.setdefault(
                    key,
                    ModelPlan(
                        label if trained or len(matrix.settings) == 1 else f"{label} {env}",
                        stage if trained else "any",
                        trained,
                        conf.label,
                    ),
                )
                for rows, which in ((map_rows, "map"), (queries, "queries")):
                    pkey = perturbation_key(cell, which, places.meta, width)
                    model.images.update((i, pkey) for i in rows["id"])
                    if pkey != "none" and pkey not in perturbations:
                        built = cell.perturbation.build().bind(places.meta)
                        perturbations[pkey] = (cell.perturbation.label, built)
                if trained and not model.status:
                    spec, training = resolve_stage(
                        stage, cell.stage_loss(stage), getattr(protocol.training, stage)
                    )
                    train_rows, val_rows = split_validation(
                        map_rows, places, protocol.training.validation
                    )
                    directory = checkpoint_dir(
                        helper.untrained(conf), stage, spec, training,
                        protocol.training.validation, places, train_rows, val_rows,
                        seed=cell.seed, d=setting.d, root=out_dir / "checkpoints",
                    )  # fmt: skip
                    model.triplets = training.triplets
                    if len(val_rows):
                        model.validation_passes = training.checkpoints * (
                            len(train_rows) + len(val_rows)
                        )
                    model.status = _training_status(directory, training.checkpoints)
                    model.fingerprint = _trained_fingerprint(directory)
        for key, model in models.items():
            if model.images and key.endswith(f"@{env}"):
                if model.trained:
                    fingerprint = model.fingerprint
                else:
                    conf = _conf(cells, model.describer)
                    fingerprint = None if conf is None else helper.base_fingerprint(conf)
                if fingerprint is None:
                    continue  # not trained yet: nothing of it can be cached
                by_perturbation: dict[str, list[str]] = {}
                for image_id, pkey in model.images:
                    by_perturbation.setdefault(pkey, []).append(image_id)
                model.cached = 0
                for pkey, ids in by_perturbation.items():
                    pfp, _, seed = pkey.partition("|")
                    block = cache.key(
                        fingerprint, places.fingerprint, pfp, int(seed) if seed else None
                    )
                    model.cached += cache.cached(block, ids)
        # a run loads every image of an environment with something left to describe
        pending = {i for k, m in models.items() if k.endswith(f"@{env}") and
                   len(m.images) > m.cached for i, _ in m.images}  # fmt: skip
        to_load += len(pending)
    plan = Plan(protocol, matrix.cells, matrix.skipped, finished, models, list(matrix.settings))
    plan.perturbations, plan.images_to_load = perturbations, to_load
    if measure and first_image is not None:
        plan.rates = model_rates(protocol, matrix.cells, models, first_image)
        plan.rates["load img"] = 1.0 / max(float(np.mean(load_seconds)), 1e-6)
        plan.rates |= perturb_rates(perturbations, first_image)
        if protocol.outputs.plots:
            plan.rates["figure"] = _figure_rate()
        plan.estimate_s = _estimate(plan)
    return plan


def _conf(cells: list[Cell], label: str) -> Any:
    for cell in cells:
        for stage in ("coarse", "fine"):
            conf = getattr(cell.describers, stage)
            if conf.label == label:
                return conf
    return None


def _trained_fingerprint(directory: Path) -> str | None:
    import json

    try:
        return json.loads((directory / "selection.json").read_text()).get("fingerprint")
    except (OSError, ValueError):
        return None


def _training_status(directory: Path, wanted: int) -> str:
    if (directory / "selection.json").exists():
        return "trained"
    saved = len(list(directory.glob("step_*.pt"))) if directory.is_dir() else 0
    return f"{saved} of {wanted} checkpoints saved, resumes" if saved else "to train"


def _estimate(plan: Plan) -> float:
    """Seconds a run would take, per stage it pays (kept in ``plan.stages``)."""
    stages = {"describe": 0.0, "train": 0.0, "load/render": 0.0, "perturb": 0.0, "figures": 0.0}
    for m in plan.models.values():
        rate = plan.rates.get(f"{m.describer} img")
        if rate:
            stages["describe"] += (len(m.images) - m.cached + m.validation_passes) / rate
        if m.trained and m.status != "trained":
            tps = plan.rates.get(f"{m.describer} {m.stage} triplets")
            if tps:
                stages["train"] += m.triplets / tps
        if len(m.images) > m.cached:  # an uncached model perturbs what it describes
            for _, pkey in m.images:
                label = plan.perturbations[pkey][0] if pkey in plan.perturbations else None
                perturb = plan.rates.get(f"perturb {label}")
                if perturb:
                    stages["perturb"] += 1.0 / perturb
    stages["load/render"] = plan.images_to_load / plan.rates.get("load img", float("inf"))
    pending = len(plan.cells) > plan.finished  # a finished run keeps its figures
    figure = plan.rates.get("figure")
    stages["figures"] = _figure_count(plan) / figure if pending and figure else 0.0
    plan.stages = stages
    return sum(stages.values())


def _figure_count(plan: Plan) -> int:
    """The figures a run draws: a bar chart per environment, a map per cell (up to
    ``MAX_PLOTTED_CELLS`` an environment), a degradation figure per perturbation, and
    one each for the loss, training-size and environment reports."""
    from vprbench.outputs import MAX_PLOTTED_CELLS

    p = plan.protocol
    if not p.outputs.plots:
        return 0
    count = 0
    for env in plan.environments:
        cells = sum(c.setting.environment == env for c in plan.cells)
        count += 1 + (cells if cells <= MAX_PLOTTED_CELLS else 0)
    count += len({a.name for a in p.sweep.perturbations})
    count += (len(p.losses) > 1) + (p.sweep.train_size != ["all"]) + (len(plan.environments) > 1)
    return count


def _figure_rate() -> float:
    """Figures per second: a two-panel line figure drawn and saved as PNG and PDF, as
    the report's figures are (vprbench.results.save_figure)."""
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vprbench.results import save_figure

    start = time.perf_counter()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax in axes:
        ax.plot(np.arange(50), np.sin(np.arange(50) / 5), marker="o")
        ax.fill_between(np.arange(50), -1, 1, alpha=0.1)
    with tempfile.TemporaryDirectory() as folder:
        save_figure(fig, Path(folder) / "probe.png")
    plt.close(fig)
    return 1.0 / max(time.perf_counter() - start, 1e-6)


def plan_table(plan: Plan) -> pd.DataFrame:
    """The per-model rows of a plan as a table (for tests and benchmarks)."""
    return pd.DataFrame(
        [
            {"model": m.label, "stage": m.stage, "images": len(m.images), "cached": m.cached}
            for m in plan.models.values()
        ]
    )
