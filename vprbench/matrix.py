"""The run matrix: a protocol's axes expanded into cells, each one localization run.

    describers x losses x (perturbation, level) x train_size x environments x seeds

A losses entry with its own ``seeds`` runs with those instead of the seeds axis.
Axes named together in ``sweep.zip`` advance together (equal lengths) instead of
multiplying. A cell pairing a fine-tuning loss with a describer that cannot be trained
(``raw``, ``hog``, ...) is not run; :func:`expand` lists it among the skipped cells with
the reason, and ``vprbench plan`` shows them; so is a cell whose describer takes its
weights from an unset environment variable (``weights: ${VAR}``, see
:mod:`vprbench.describe.weights`).

The paper's baseline is single-step localization without fine-tuning (Sec. 4.2, Table
5). Whenever the losses axis compares fine-tuned losses with the untrained ``none`` in an
environment localized hierarchically, :func:`expand` adds, in front of each untrained
cell, its single-step twin: the same untrained describer with global localization, loss
label ``single-step`` (model ``<describer> single-step``). It reuses the untrained
descriptors, so it costs only the search. Reports call it "baseline (single-step)";
the hierarchical untrained cell stays as a second, labelled row.

A cell id names only the axes the protocol varies, so a protocol without sweeps keeps
the short ids of the foundation (``hog``, ``efficientnet-lite0``), and a swept cell
reads ``efficientnet-lite0 | loss=TL | gaussian_noise=10 | n=100 | env=... | seed=1``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field, replace
from typing import Any

from vprbench.data import ADAPTERS, EnvironmentInfo
from vprbench.errors import ProtocolError
from vprbench.protocol import CellConf, LossPair, Protocol

__all__ = [
    "SINGLE_STEP",
    "Cell",
    "Matrix",
    "PerturbationLevel",
    "Setting",
    "cell_slug",
    "expand",
    "is_trainable",
]

#: The clean "perturbation" of a protocol that sweeps none.
CLEAN = "none"
#: The loss label of the paper's baseline: untrained, single-step (global) localization.
SINGLE_STEP = "single-step"


@dataclass(frozen=True)
class Setting:
    """One environment with the protocol's choices resolved against it."""

    environment: str
    info: EnvironmentInfo
    map_conditions: tuple[str, ...]
    query_conditions: tuple[str, ...]
    mode: str  # "hierarchical" | "global"
    d: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "environment": self.environment,
            "map_conditions": list(self.map_conditions),
            "query_conditions": list(self.query_conditions),
            "mode": self.mode,
            "d": self.d,
        }


@dataclass(frozen=True)
class PerturbationLevel:
    """A perturbation at one severity, and which image sets it touches."""

    name: str
    level: float | int = 0
    apply_to: str = "none"  # "queries" | "map" | "both" | "none"
    params_json: str = "{}"

    @property
    def params(self) -> dict[str, Any]:
        return json.loads(self.params_json)

    def build(self) -> Any:
        from vprbench.perturb import build_perturbation

        return build_perturbation(self.name, self.level, **self.params)

    @property
    def label(self) -> str:
        return f"{self.name}={self.level:g}"

    def touches(self, which: str) -> bool:
        return self.apply_to in (which, "both")


@dataclass(frozen=True)
class Cell:
    describers: CellConf
    losses: LossPair
    perturbation: PerturbationLevel
    train_size: int | str
    setting: Setting
    seed: int
    cell_id: str

    @property
    def model(self) -> str:
        """The model pair, independent of perturbation, size, environment and seed."""
        if self.losses.loss_id == "none":
            return self.describers.cell_id
        return f"{self.describers.cell_id} {self.losses.loss_id}"

    @property
    def hierarchical(self) -> bool:
        return self.setting.mode == "hierarchical"

    @property
    def stages(self) -> tuple[str, ...]:
        """The stages that have a model: coarse and fine, or fine alone (global mode)."""
        return ("coarse", "fine") if self.hierarchical else ("fine",)

    def stage_loss(self, stage: str) -> Any:
        return getattr(self.losses, stage)

    def keys(self) -> dict[str, Any]:
        """The CELL_KEYS columns of this cell's records and summary rows."""
        return {
            "cell": self.cell_id,
            "model": self.model,
            "describer_coarse": self.describers.coarse.label,
            "describer_fine": self.describers.fine.label,
            "loss_coarse": self.losses.coarse_label,
            "loss_fine": self.losses.fine_label,
            "perturbation": self.perturbation.name,
            "level": self.perturbation.level,
            "apply_to": self.perturbation.apply_to,
            "train_size": str(self.train_size),
            "environment": self.setting.environment,
            "seed": self.seed,
            "mode": self.setting.mode,
        }

    def config(self) -> dict[str, Any]:
        """Everything this cell's result depends on, besides data and describer code."""
        return {
            "describers": self.describers.model_dump(mode="json", exclude={"label"}),
            "losses": self.losses.model_dump(mode="json", exclude={"label"}),
            "perturbation": [
                self.perturbation.name,
                self.perturbation.level,
                self.perturbation.apply_to,
                self.perturbation.params,
            ],
            "train_size": self.train_size,
            "setting": self.setting.as_dict(),
            "seed": self.seed,
        }


@dataclass
class Matrix:
    cells: list[Cell]
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (cell id, why)
    settings: dict[str, Setting] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.cells)


def is_trainable(describer_name: str) -> bool:
    """A describer is meant to be fine-tuned (``preprocess`` or a TrainableDescriber).

    The cells of the others (``raw``, ``hog``) are skipped; a describer meant to be
    trained that breaks the contract is an error (``vprbench.validate.plugins``), not a skip.
    """
    from vprbench.describe import DESCRIBERS
    from vprbench.describe.contract import claims_trainable

    return claims_trainable(DESCRIBERS.get(describer_name))


def resolve_setting(protocol: Protocol, environment: str, source: str = "") -> Setting:
    """The map and query conditions, mode and radius of ``protocol`` in ``environment``."""
    where = f"{source}: " if source else ""
    adapter = ADAPTERS.get(protocol.dataset.adapter)
    info = adapter.describe_environment(environment, protocol.dataset.params)
    map_conditions = tuple(protocol.map.conditions or info.map_default)
    query_conditions = tuple(protocol.queries.conditions or info.conditions)
    mode = protocol.localization.mode
    if mode == "auto":
        mode = "hierarchical" if info.has_rooms else "global"
    if mode == "hierarchical" and not info.has_rooms:
        raise ProtocolError(
            f"{where}localization.mode: hierarchical localization needs rooms, environment "
            f"'{info.name}' has none; use mode: global (or auto)"
        )
    d = protocol.localization.d or info.default_d or 0.5
    return Setting(environment, info, map_conditions, query_conditions, mode, float(d))


def _perturbation_levels(protocol: Protocol) -> list[PerturbationLevel]:
    if not protocol.sweep.perturbations:
        return [PerturbationLevel(CLEAN)]
    from vprbench.perturb import build_perturbation

    levels = []
    for axis in protocol.sweep.perturbations:
        default = build_perturbation(axis.name, axis.levels[0], **axis.params).default_apply_to
        params_json = json.dumps(axis.params, sort_keys=True)
        for level in axis.levels:
            levels.append(
                PerturbationLevel(axis.name, level, axis.apply_to or default, params_json)
            )
    return levels


def _axes(protocol: Protocol) -> dict[str, list[Any]]:
    sweep = protocol.sweep
    return {
        "describers": list(protocol.describers),
        "losses": list(protocol.losses),
        "perturbations": _perturbation_levels(protocol),
        "train_size": list(sweep.train_size),
        "environments": list(sweep.environments or [protocol.dataset.environment]),
        # the union with every losses entry's own seeds; expand keeps each entry's
        "seeds": list(dict.fromkeys([*_base_seeds(protocol), *_entry_seeds(protocol)])),
    }


def _base_seeds(protocol: Protocol) -> list[int]:
    sweep = protocol.sweep
    return list(sweep.seeds if sweep.seeds is not None else [protocol.seed])


def _entry_seeds(protocol: Protocol) -> list[int]:
    return [s for pair in protocol.losses for s in (pair.seeds or [])]


def _combinations(
    axes: dict[str, list[Any]], zipped: list[list[str]], source: str = ""
) -> list[dict[str, Any]]:
    where = f"{source}: " if source else ""
    groups: list[list[dict[str, Any]]] = []
    used: set[str] = set()
    for names in zipped:
        lengths = {name: len(axes[name]) for name in names}
        if len(set(lengths.values())) > 1 or used & set(names):
            raise ProtocolError(
                f"{where}sweep.zip: axes {names} must have equal lengths and appear in one group "
                f"only (lengths: {lengths})"
            )
        used |= set(names)
        columns = zip(*(axes[n] for n in names), strict=True)
        groups.append([dict(zip(names, values, strict=True)) for values in columns])
    for name, values in axes.items():
        if name not in used:
            groups.append([{name: v} for v in values])
    return [
        {k: v for part in combo for k, v in part.items()} for combo in itertools.product(*groups)
    ]


def _cell_id(parts: dict[str, Any], varies: dict[str, bool]) -> str:
    pieces = [parts["describers"].cell_id]
    if varies["losses"]:
        pieces.append(f"loss={parts['losses'].loss_id}")
    if varies["perturbations"]:
        pieces.append(parts["perturbations"].label)
    if varies["train_size"]:
        pieces.append(f"n={parts['train_size']}")
    if varies["environments"]:
        pieces.append(f"env={parts['environments']}")
    if varies["seeds"]:
        pieces.append(f"seed={parts['seeds']}")
    return " | ".join(pieces)


def expand(protocol: Protocol, source: str = "") -> Matrix:
    """The cells of ``protocol`` in a stable order (the product order of the axes)."""
    axes = _axes(protocol)
    varies = {
        "losses": len(axes["losses"]) > 1 or axes["losses"][0].loss_id != "none",
        "perturbations": bool(protocol.sweep.perturbations),
        "train_size": axes["train_size"] != ["all"],
        "environments": len(axes["environments"]) > 1,
        "seeds": protocol.sweep.seeds is not None or bool(_entry_seeds(protocol)),
    }
    if _entry_seeds(protocol) and any({"losses", "seeds"} & set(z) for z in protocol.sweep.zip):
        raise ProtocolError(
            f"{source}: losses: per-entry seeds cannot be combined with sweep.zip over "
            "losses or seeds; use one or the other"
        )
    base_seeds = set(_base_seeds(protocol))
    settings = {env: resolve_setting(protocol, env, source) for env in axes["environments"]}
    matrix = Matrix([], settings=settings)
    seen: set[str] = set()
    compares = any(p.loss_id != "none" for p in axes["losses"])
    for parts in _combinations(axes, protocol.sweep.zip, source):
        if parts["seeds"] not in set(parts["losses"].seeds or base_seeds):
            continue  # a losses entry runs only with its own seeds
        setting = settings[parts["environments"]]
        variants = [(parts, setting)]
        if compares and parts["losses"].loss_id == "none" and setting.mode == "hierarchical":
            twin = {**parts, "losses": LossPair(label=SINGLE_STEP, seeds=parts["losses"].seeds)}
            variants.insert(0, (twin, replace(setting, mode="global")))
        for part, where in variants:
            cell = Cell(
                describers=part["describers"],
                losses=part["losses"],
                perturbation=part["perturbations"],
                train_size=part["train_size"],
                setting=where,
                seed=part["seeds"],
                cell_id=_cell_id(part, varies),
            )
            why = _unrunnable(cell)
            if why:
                matrix.skipped.append((cell.cell_id, why))
            elif cell.cell_id not in seen:
                seen.add(cell.cell_id)
                matrix.cells.append(cell)
    if not matrix.cells:
        why = matrix.skipped[0][1] if matrix.skipped else "no combination of the axes"
        raise ProtocolError(f"{source}: the run matrix has no runnable cell ({why})")
    return matrix


def _unrunnable(cell: Cell) -> str:
    from vprbench.describe.weights import missing_weights

    stages = ("coarse", "fine") if cell.hierarchical else ("fine",)
    for stage in stages:
        describer = getattr(cell.describers, stage)
        # A zoo model whose weights come from an unset environment variable is skipped.
        why = missing_weights(describer.name, describer.conf)
        if why:
            return why
        loss = getattr(cell.losses, f"{stage}_label")
        if loss != "none" and not is_trainable(describer.name):
            return f"describer '{describer.name}' cannot be fine-tuned (loss {loss})"
    return ""


def cell_slug(cell_id: str) -> str:
    """A file-name-safe, still readable form of a cell id."""
    slug = re.sub(r"[^A-Za-z0-9_.=+-]+", "_", cell_id).strip("_")
    if len(slug) > 120:  # file names have limits; the hash keeps long ids apart
        slug = f"{slug[:100]}-{config_hash(cell_id)[:12]}"
    return slug


def config_hash(payload: Any) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()
