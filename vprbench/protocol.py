"""Protocol files: a YAML schema (pydantic), command-line overrides, hashing.

A protocol declares everything a run depends on. It is validated completely before
any work starts: unknown keys, wrong types, unknown names (with a "did you mean"),
impossible values and combinations that cannot run (hierarchical localization on a
room-less environment, an empty query set) are a ``ProtocolError`` whose message is
one line naming the file, the key path and what was expected.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
from collections import Counter
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from vprbench.approximate import EXACT, PARAMS, IndexSpec
from vprbench.errors import ProtocolError, RegistryError, excerpt
from vprbench.gate_rules import GateRules
from vprbench.plugins import check_describers, check_perturbations, check_trainable_cells

#: Seeds reach ``np.random.seed`` (0 .. 2**32 - 1) and ``torch.manual_seed``.
SEED_MAX = 2**32 - 1
Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]
NAME_MAX = 100


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DatasetConf(_Strict):
    adapter: str = "synthetic"
    environment: str = "synth-office-a"
    params: dict[str, Any] = Field(default_factory=dict)


class SelectionConf(_Strict):
    """Which images of the dataset form a set: by condition and optionally by sequence.

    ``conditions`` omitted: the environment's own (the map's conditions for ``map``, all
    of them for ``queries``), which is what a sweep over environments needs.
    """

    conditions: list[str] | None = Field(default=None, min_length=1)
    sequences: list[str] | None = Field(default=None, min_length=1)  # [] would select nothing


class DescriberConf(_Strict):
    name: str
    conf: dict[str, Any] = Field(default_factory=dict)

    @property
    def label(self) -> str:
        if not self.conf:
            return self.name
        return f"{self.name}[{','.join(f'{k}={v}' for k, v in sorted(self.conf.items()))}]"


def _as_describer(value: Any) -> Any:
    return {"name": value} if isinstance(value, str) else value


class CellConf(_Strict):
    """One entry of the run matrix: the describer of each stage (a string = both stages)."""

    coarse: DescriberConf
    fine: DescriberConf
    label: str | None = None

    @field_validator("coarse", "fine", mode="before")
    @classmethod
    def _shorthand(cls, value: Any) -> Any:
        return _as_describer(value)

    @property
    def cell_id(self) -> str:
        if self.label:
            return self.label
        if self.coarse == self.fine:
            return self.coarse.label
        return f"{self.coarse.label}+{self.fine.label}"


class ConfidenceConf(_Strict):
    """How the coarse stage turns distances to room representatives into confidences.

    ``softmax``: c_r = exp(-d_r / T) / sum_j exp(-d_j / T) over all rooms.
    ``inverse``: c_r = (1 / d_r) / sum_j (1 / d_j).
    """

    kind: Literal["softmax", "inverse"] = "softmax"
    temperature: float = Field(default=0.05, gt=0)


class IndexConf(_Strict):
    """The fine stage's search index: exact (the default), or a faiss approximate index
    for huge maps, which a run reports with its recall against exact (index_recall_*)."""

    kind: Literal["exact", "hnsw", "ivf"] = "exact"
    # the defaults are IndexSpec's (vprbench/approximate.py), the one place they are set
    m: int = Field(default=EXACT.m, ge=2, le=512, description="hnsw: links per node")
    ef_construction: int = Field(
        default=EXACT.ef_construction, ge=1, description="hnsw: build candidate list"
    )
    ef_search: int = Field(
        default=EXACT.ef_search, ge=1, description="hnsw: search candidate list (>= k)"
    )
    nlist: int | None = Field(
        default=EXACT.nlist, ge=1, description="ivf: lists (None: 4 sqrt(rows); at most rows / 39)"
    )
    nprobe: int = Field(default=EXACT.nprobe, ge=1, description="ivf: lists visited per query")

    @model_validator(mode="after")
    def _params_of_kind(self) -> IndexConf:
        # against the defaults, not the fields set: a dumped protocol (a Dask task's) sets all
        own = {"kind", *PARAMS[self.kind]}
        fields = type(self).model_fields
        stray = [n for n, f in fields.items() if n not in own and getattr(self, n) != f.default]
        if stray:
            takes = ", ".join(PARAMS[self.kind]) or "no parameters"
            raise ValueError(f"{stray[0]} is not a parameter of index kind {self.kind!r} ({takes})")
        if self.kind != "exact":
            from vprbench.search import faiss_available

            if not faiss_available():
                raise ValueError(f"index kind {self.kind!r} needs faiss (pip install faiss-cpu)")
        return self

    def spec(self) -> IndexSpec:
        return IndexSpec(**self.model_dump())


class LocalizationConf(_Strict):
    mode: Literal["auto", "hierarchical", "global"] = Field(
        default="auto", description="auto: hierarchical where the environment has rooms"
    )
    d: float | None = Field(
        default=None,
        gt=0,
        le=1000,  # no place-recognition benchmark counts a guess a kilometre off as right
        description="success radius (m); omitted: the environment's, 0.5",
    )
    h1: float = Field(default=0.5, ge=0, le=1)
    h2: float = Field(default=0.1, ge=0, le=1)
    confidence: ConfidenceConf = Field(default_factory=ConfidenceConf)
    k: int = Field(
        default=5, ge=1, le=10_000, description="recall@k is reported for this k (<= 10,000)"
    )
    index: IndexConf = Field(default_factory=IndexConf)

    def identity(self, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
        """What of it can change a result: an exact index is left out, so protocols keep
        the hash they had before the index option existed."""
        out = set(exclude) | ({"index"} if self.index.kind == "exact" else set())
        return self.model_dump(mode="json", exclude=out)


class DescribeExecConf(_Strict):
    """How describers run (speed only: out of the protocol hash; vprbench/describe/backend.py)."""

    backend: Literal["auto", "torch", "onnxruntime"] = Field(
        default="auto", description="auto: ONNX Runtime on CPU when the network exports"
    )
    threads: int | None = Field(
        default=None, ge=1, le=1024, description="torch/ORT threads (<= 1,024); None: all"
    )


LossSpec = str | dict[str, Any]


def check_loss_shape(spec: Any) -> Any:
    """A loss spec has the shape :func:`loss_label` reads (names and parameters are
    checked by ``vprbench.losses.build_loss``, with the same words)."""
    if isinstance(spec, str):
        return spec
    if not isinstance(spec, dict):
        raise ValueError(f"a loss spec must be a name or a mapping, got {type(spec).__name__}")
    if "curriculum" in spec:
        if len(spec) != 1:
            extra = ", ".join(sorted(str(k) for k in spec if k != "curriculum"))
            raise ValueError(
                f"a curriculum loss spec has the single key 'curriculum', got also: {extra}"
            )
        conf = spec["curriculum"]
        if not isinstance(conf, dict):
            raise ValueError(
                "curriculum spec must be a mapping {easy: <loss>, hard: <loss>, schedule: ..., "
                "at: ...}"
            )
        for key in ("easy", "hard"):
            if key not in conf:
                raise ValueError(f"curriculum spec needs '{key}' (a loss spec)")
            check_loss_shape(conf[key])
        return spec
    if "name" not in spec:
        raise ValueError(
            "loss spec needs a 'name' (e.g. {name: TL, margin: 0.5}) or a 'curriculum' key"
        )
    if not isinstance(spec["name"], str):
        raise ValueError(f"loss name must be a string, got {type(spec['name']).__name__}")
    return spec


def loss_label(spec: LossSpec) -> str:
    """A short, stable name for a loss spec: ``TL``, ``CL[gamma=64,margin=0.25]``, ``TL->BH``."""
    if isinstance(spec, str):
        return spec
    if "curriculum" in spec:
        c = spec["curriculum"]
        extra = {k: v for k, v in c.items() if k not in ("easy", "hard")}
        suffix = f"[{','.join(f'{k}={v}' for k, v in sorted(extra.items()))}]" if extra else ""
        return f"{loss_label(c['easy'])}->{loss_label(c['hard'])}{suffix}"
    params = {k: v for k, v in spec.items() if k != "name"}
    if not params:
        return str(spec["name"])
    return f"{spec['name']}[{','.join(f'{k}={v}' for k, v in sorted(params.items()))}]"


class LossPair(_Strict):
    """One entry of the losses axis: the loss of each stage (``none``: not fine-tuned).

    ``seeds``: the seeds this entry runs with instead of the seeds axis, so the rows a
    claim rests on can be repeated without repeating every loss.
    """

    coarse: LossSpec = "none"
    fine: LossSpec = "none"
    label: str | None = None
    seeds: list[Seed] | None = Field(default=None, min_length=1)

    @field_validator("coarse", "fine")
    @classmethod
    def _shape(cls, value: LossSpec) -> LossSpec:
        return check_loss_shape(value)

    @property
    def coarse_label(self) -> str:
        return loss_label(self.coarse)

    @property
    def fine_label(self) -> str:
        return loss_label(self.fine)

    @property
    def loss_id(self) -> str:
        if self.label:
            return self.label
        if self.coarse_label == self.fine_label:
            return self.coarse_label
        return f"{self.coarse_label}/{self.fine_label}"


class ValidationConf(_Strict):
    """Which images pick the best checkpoint (the paper reports its best iteration).

    ``auto``: the dataset's ``validation`` images when it has some (COLD's Validation
    set), else ``holdout``: every ``holdout_every``-th map image along the trajectory is
    kept out of training and used as validation queries against the rest of the map.
    ``none``: keep the last checkpoint.
    """

    split: Literal["auto", "holdout", "role", "none"] = "auto"
    holdout_every: int = Field(default=10, ge=2)


class StageTraining(_Strict):
    """How one stage's network is fine-tuned (paper: 50,000 triplets, SGD, lr 0.001).

    Every number is bounded by what can still mean something: 10 million triplets (200x
    the paper's), batches of 65,536, a learning rate of 10, momentum below 1 (at 1 SGD
    never forgets a step), 1,000 frozen units or checkpoints, radii of 1,000 m.
    """

    triplets: int = Field(default=50_000, ge=1, le=10_000_000)
    params: Literal["paper", "defaults"] = Field(
        default="paper",
        description="paper: each loss's parameters and N from Table 4 (coarse) / 5 (fine); "
        "defaults: the registered loss defaults and N = 8 (vprbench.losses.paramsets)",
    )
    batch_size: int | None = Field(
        default=None, ge=1, le=65_536, description="N; omitted: the parameter set's N"
    )
    optimizer: Literal["sgd", "adam"] = "sgd"
    lr: float = Field(default=0.001, gt=0, le=10)
    momentum: float = Field(default=0.9, ge=0, lt=1)
    weight_decay: float = Field(default=0.0, ge=0, le=1)
    freeze: int = Field(
        default=0, ge=0, le=1000, description="leading units kept frozen (0: all train)"
    )
    bn: Literal["frozen", "train"] = "frozen"
    cache_frozen: bool = True
    checkpoints: int = Field(
        default=5, ge=1, le=1000, description="checkpoints saved and validated"
    )
    r_pos: float = Field(default=0.4, ge=0, le=1000, description="fine: positives within r_pos m")
    r_neg: float = Field(default=0.4, ge=0, le=1000, description="fine: negatives beyond r_neg m")
    adapt_radius: bool = Field(
        default=True,
        description="fine: on a map sparser than r_pos (small train sizes), use 1.5x the "
        "median nearest-neighbour spacing for r_pos and r_neg (recorded in the manifest)",
    )


class TrainingConf(_Strict):
    coarse: StageTraining = Field(default_factory=StageTraining)
    fine: StageTraining = Field(default_factory=StageTraining)
    validation: ValidationConf = Field(default_factory=ValidationConf)


Level = float | int


class PerturbationAxis(_Strict):
    """One perturbation swept over severity levels (level 0 is the clean image)."""

    name: str
    levels: list[Level] = Field(min_length=1)
    apply_to: Literal["queries", "map", "both"] | None = None
    params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("levels")
    @classmethod
    def _distinct(cls, value: list[Level]) -> list[Level]:
        if len(set(value)) != len(value):
            raise ValueError(f"levels must be distinct, got {value}")
        return value


AXES = ("describers", "losses", "perturbations", "train_size", "environments", "seeds")


class SweepConf(_Strict):
    """Axes of the run matrix besides ``describers`` and ``losses`` (their product)."""

    perturbations: list[PerturbationAxis] = Field(default_factory=list)
    train_size: list[int | Literal["all"]] = Field(default_factory=lambda: ["all"])
    train_sampling: Literal["even", "random"] = "even"
    environments: list[str] | None = None
    seeds: list[Seed] | None = Field(default=None, min_length=1)
    zip: list[Annotated[list[Literal[AXES]], Field(min_length=1)]] = Field(  # type: ignore[valid-type]
        default_factory=list
    )
    reference: str | None = Field(default=None, description="model label CE is relative to")
    workers: int = Field(default=1, description="joblib workers for image work (-1: all)")
    suite: str | None = Field(
        default=None, description="pinned corruption suite (vprc-1): adds its perturbation axes"
    )

    @model_validator(mode="before")
    @classmethod
    def _expand_suite(cls, value: Any) -> Any:
        """``suite: vprc-1`` appends the suite's axes (vprbench/suite); an axis the protocol
        already lists (the protocol as run lists them all) is not added twice."""
        if not isinstance(value, dict) or value.get("suite") is None:
            return value
        from vprbench.perturb.vprc import suite_axes

        try:
            axes = suite_axes(str(value["suite"]))
        except Exception as exc:  # VPRBenchError: reported at sweep.suite
            raise ValueError(str(exc)) from None
        given = list(value.get("perturbations") or [])
        names = {a.get("name") if isinstance(a, dict) else None for a in given}
        return {**value, "perturbations": given + [a for a in axes if a["name"] not in names]}

    @field_validator("perturbations", mode="before")
    @classmethod
    def _albumentations_shorthand(cls, value: Any) -> Any:
        if not isinstance(value, list):
            return value
        return [_albumentations_axis(v) if isinstance(v, dict) else v for v in value]

    @field_validator("zip")
    @classmethod
    def _zip_groups(cls, value: list[list[str]]) -> list[list[str]]:
        seen: set[str] = set()
        for group in value:
            twice = next((axis for axis in group if axis in seen or group.count(axis) > 1), None)
            if twice:
                raise ValueError(f"axis '{twice}' appears twice; name each axis in one group once")
            seen.update(group)
        return value

    @field_validator("workers")
    @classmethod
    def _workers(cls, value: int) -> int:
        if value == 0:  # joblib's convention, as vprbench.pipeline.effective_jobs reads it
            raise ValueError("expected a non-zero number of workers (-1: all cores)")
        return value

    @field_validator("train_size")
    @classmethod
    def _sizes(cls, value: list[Any]) -> list[Any]:
        if not value:
            raise ValueError("needs at least one size (a count or 'all')")
        if any(isinstance(v, int) and v < 2 for v in value):
            raise ValueError(f"sizes must be >= 2 images, got {value}")
        return value


def _albumentations_axis(value: dict[str, Any]) -> dict[str, Any]:
    """``{albumentations: {name: RandomFog, params: {...}}, levels: [0, 1]}`` shorthand."""
    if "albumentations" not in value:
        return value
    rest = {k: v for k, v in value.items() if k != "albumentations"}
    spec = value["albumentations"]
    if not isinstance(spec, dict) or "name" not in spec:
        return value  # let validation report the shape
    params = {"transform": spec["name"], "params": spec.get("params", {})}
    if "level_param" in spec:
        params["level_param"] = spec["level_param"]
    return {"name": "albumentations", "levels": [0, 1], **rest, "params": params}


class OutputsConf(_Strict):
    dir: str = "results"
    per_query: Literal["csv"] = "csv"
    plots: bool = True


class Protocol(_Strict):
    # The name is a folder name (results/<name>, plus "-<profile>"): keep it well under
    # the 255 bytes a file name may have.
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=NAME_MAX)
    description: str = ""
    seed: Seed = 0
    device: str = "auto"
    dataset: DatasetConf = Field(default_factory=DatasetConf)
    map: SelectionConf = Field(default_factory=SelectionConf)
    queries: SelectionConf = Field(default_factory=SelectionConf)
    describers: list[CellConf] = Field(min_length=1)
    losses: list[LossPair] = Field(default_factory=lambda: [LossPair()], min_length=1)
    training: TrainingConf = Field(default_factory=TrainingConf)
    sweep: SweepConf = Field(default_factory=SweepConf)
    localization: LocalizationConf = Field(default_factory=LocalizationConf)
    describe: DescribeExecConf = Field(default_factory=DescribeExecConf)
    outputs: OutputsConf = Field(default_factory=OutputsConf)
    gate: GateRules | None = None
    profiles: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @field_validator("device")
    @classmethod
    def _device(cls, value: str) -> str:
        from vprbench.device import check_device_name
        from vprbench.errors import VPRBenchError

        try:
            check_device_name(value)  # availability is the run's to check, on its machine
        except VPRBenchError as exc:
            raise ValueError(str(exc)) from None
        return value

    @field_validator("losses", mode="before")
    @classmethod
    def _loss_pairs(cls, value: Any) -> Any:
        if not isinstance(value, list):
            return value
        return [v if _is_pair(v) else _as_pair(v) for v in value]

    @field_validator("describers", mode="before")
    @classmethod
    def _cells(cls, value: Any) -> Any:
        if not isinstance(value, list):
            return value
        return [_as_cell(v) if isinstance(v, (str, dict)) and _bare(v) else v for v in value]

    def hash(self) -> str:
        """sha256 of everything that can change a result (outputs, gate rules, workers excluded).

        Without a fine-tuned loss the training block cannot change a result, so it stays
        out too: a protocol that trains nothing keeps its hash when training options are
        added to the schema. Likewise an unset ``sweep.suite``. ``describe`` (backend,
        threads) changes descriptors only within the backend's stated tolerance.
        """
        sweep_out = {"workers"} if self.sweep.suite is not None else {"workers", "suite"}
        exclude: dict[str, Any] = {
            "outputs": True, "description": True, "gate": True, "profiles": True,
            "sweep": sweep_out, "describe": True,
        }  # fmt: skip
        if all(pair.loss_id == "none" for pair in self.losses):
            exclude["training"] = True
        payload = self.model_dump(mode="json", exclude=exclude)
        payload["localization"] = self.localization.identity()
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def results_dir(self, root: Path | None = None) -> Path:
        return (root or Path(self.outputs.dir)) / self.name


def _as_cell(value: str | dict[str, Any]) -> dict[str, Any]:
    """One describer for both stages; a ``label`` names the cell, not the describer."""
    if isinstance(value, str):
        return {"coarse": value, "fine": value}
    describer = {k: v for k, v in value.items() if k != "label"}
    cell = {"coarse": describer, "fine": describer}
    if "label" in value:
        cell["label"] = value["label"]
    return cell


def _as_pair(value: Any) -> dict[str, Any]:
    """One loss spec for both stages; ``label`` and ``seeds`` belong to the pair, not the loss.

    A spec left with only its ``name`` is the name itself (``{name: LT, seeds: [0, 1]}``
    is loss ``LT``, labelled as such).
    """
    if isinstance(value, dict) and {"label", "seeds"} & set(value):
        spec: Any = {k: v for k, v in value.items() if k not in ("label", "seeds")}
        if set(spec) == {"name"}:
            spec = spec["name"]
        pair = {"coarse": spec, "fine": spec}
        pair.update({k: value[k] for k in ("label", "seeds") if k in value})
        return pair
    return {"coarse": value, "fine": value}


def _is_pair(value: Any) -> bool:
    """A losses entry naming each stage (``{coarse: TL, fine: LT}``), not one loss spec."""
    return isinstance(value, dict) and bool({"coarse", "fine"} & set(value))


def _bare(value: Any) -> bool:
    """A describer given directly (``raw`` or ``{name: raw, conf: ...}``) rather than a pair."""
    return isinstance(value, str) or ("name" in value and "coarse" not in value)


# ----------------------------------------------------------------------------- loading


def apply_overrides(raw: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw protocol dict."""
    from vprbench.protocol_input import load_yaml

    for item in overrides:
        key, sep, text = item.partition("=")
        shown = excerpt(item)
        if not sep or not key:
            raise ProtocolError(f"--set {shown!r}: expected KEY.PATH=VALUE")
        value = load_yaml(text, f"--set {shown!r}")
        _set_key(raw, key, value, f"--set {shown!r}", f" in {source}")
    return raw


def _set_key(raw: dict[str, Any], key: str, value: Any, where: str, suffix: str = "") -> None:
    """Set ``key.path`` (list items by index) in ``raw``; errors start with ``where``."""
    from vprbench.protocol_input import MAX_DEPTH

    node: Any = raw
    parts = key.split(".")
    if len(parts) > MAX_DEPTH:
        raise ProtocolError(f"{where}: key path deeper than {MAX_DEPTH} levels")
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
            continue
        if not isinstance(node, dict):
            path = ".".join(parts[: depth + 1])
            raise ProtocolError(f"{where}: '{excerpt(path)}' is not a mapping{suffix}")
        node = node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list) and last.isdigit() and int(last) < len(node):
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        parent = ".".join(parts[:-1])
        raise ProtocolError(f"{where}: '{excerpt(parent)}' is not a mapping{suffix}")


def _format_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc) or "<root>"


def _error_text(err: Any) -> str:
    """``key.path: what is wrong`` of one pydantic error, as the user wrote the key."""
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    msg = err["msg"].removeprefix("Value error, ")  # pydantic's prefix for a ValueError
    if err["type"] == "extra_forbidden":
        msg = "unknown key" + _suggest_key(loc)
    elif "input" in err and err["type"] not in ("missing",):
        msg = f"{msg} (got {excerpt(err['input'])})"
    return f"{_format_loc(loc)}: {msg}"


def _suggest_key(loc: tuple[Any, ...]) -> str:
    """'did you mean' for an unknown key, from the fields of the model at that depth."""
    model: Any = Protocol
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return ""
        annotation = field.annotation
        args = getattr(annotation, "__args__", ()) or (annotation,)
        model = next((a for a in args if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if model is None:
            return ""
    fields = list(getattr(model, "model_fields", {}))
    close = difflib.get_close_matches(str(loc[-1]), fields, n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else ""


def parse_protocol(raw: Any, source: str = "<protocol>") -> Protocol:
    """Validate a raw dict against the schema and the registries; one-line errors."""
    if not isinstance(raw, dict):
        raise ProtocolError(f"{source}: expected a YAML mapping at the top level")
    try:
        protocol = Protocol.model_validate(raw)
    except ValidationError as exc:
        errors = [_error_text(err) for err in exc.errors()]
        more = ""
        if len(errors) == 2:  # the second one in full: it is often the one that matters
            more = f" (and {errors[1]})"
        elif len(errors) > 2:  # where the others are, so none is hidden
            places = ", ".join(e.split(":")[0] for e in errors[1:6])
            more = f" (and {len(errors) - 1} more at {places}{', ...' if len(errors) > 6 else ''})"
        raise ProtocolError(f"{source}: {errors[0]}{more}") from None
    check_names(protocol, source)
    return protocol


def check_names(protocol: Protocol, source: str) -> None:
    """Check names against registries and dataset facts, before any work starts."""
    from vprbench.data import ADAPTERS
    from vprbench.describe import DESCRIBERS
    from vprbench.errors import VPRBenchError

    def fail(path: str, message: str) -> None:
        raise ProtocolError(f"{source}: {path}: {message}")

    try:
        adapter = ADAPTERS.get(protocol.dataset.adapter)
    except RegistryError as exc:
        fail("dataset.adapter", str(exc))
    for i, cell in enumerate(protocol.describers):
        for stage in ("coarse", "fine"):
            try:
                DESCRIBERS.check(getattr(cell, stage).name)
            except RegistryError as exc:
                fail(f"describers.{i}.{stage}.name", str(exc))
    describer_ids = [c.cell_id for c in protocol.describers]
    loss_ids = [c.loss_id for c in protocol.losses]
    paired = any({"describers", "losses"} <= set(group) for group in protocol.sweep.zip)
    checks = [("describers", describer_ids), ("losses", loss_ids)]
    if paired:  # zipped: an entry may repeat, a (describer, loss) pair may not
        pairs = [f"{d} with loss {loss}" for d, loss in zip(describer_ids, loss_ids, strict=False)]
        checks = [("losses", pairs)]
    for key, ids in checks:
        # a Counter, not ids.count per id: that made validation quadratic in the entries
        counts = Counter(ids)
        dupes = sorted(c for c, n in counts.items() if n > 1)
        if dupes:
            fail(key, f"duplicate entry {excerpt(dupes[0])!r}; give one of them a 'label'")
    check_describers(protocol, fail)
    _check_losses(protocol, fail)
    _check_perturbations(protocol, fail, VPRBenchError)
    environments = protocol.sweep.environments or [protocol.dataset.environment]
    infos = {}
    for env in environments:
        try:
            info = infos[env] = adapter.describe_environment(env, protocol.dataset.params)
        except RegistryError as exc:
            key = "sweep.environments" if protocol.sweep.environments else "dataset.environment"
            fail(key, str(exc))
        except ProtocolError as exc:
            fail("dataset.params", str(exc))
        for key in ("map", "queries"):
            for condition in getattr(protocol, key).conditions or ():
                if condition not in info.conditions:
                    close = difflib.get_close_matches(condition[:200], info.conditions, n=1)
                    hint = f"; did you mean '{close[0]}'?" if close else ""
                    fail(
                        f"{key}.conditions",
                        f"environment '{info.name}' has no condition '{excerpt(condition)}'{hint} "
                        f"(it has: {', '.join(info.conditions)})",
                    )
    check_perturbations(protocol, infos, fail)
    from vprbench.matrix import expand

    matrix = expand(protocol, source)
    check_trainable_cells(protocol, matrix, fail)
    reference = protocol.sweep.reference
    models = sorted({cell.model for cell in matrix.cells})
    if reference is not None and reference not in models:
        fail("sweep.reference", f"no model {reference!r} in the run matrix (models: {models})")


def _check_losses(protocol: Protocol, fail: Any) -> None:
    specs = [
        (f"losses.{i}.{stage}", getattr(pair, stage))
        for i, pair in enumerate(protocol.losses)
        for stage in ("coarse", "fine")
    ]
    specs = [(path, spec) for path, spec in specs if spec != "none"]
    if not specs:
        return
    from vprbench.errors import VPRBenchError
    from vprbench.losses import build_loss

    for path, spec in specs:
        try:
            build_loss(spec)
        except VPRBenchError as exc:
            fail(path, str(exc))


def _check_perturbations(protocol: Protocol, fail: Any, error: type[Exception]) -> None:
    if not protocol.sweep.perturbations:
        return
    from vprbench.perturb import build_perturbation

    for i, axis in enumerate(protocol.sweep.perturbations):
        for level in axis.levels:
            try:
                build_perturbation(axis.name, level, **axis.params)
            except error as exc:
                fail(f"sweep.perturbations.{i}", str(exc))
            except Exception as exc:  # a plug-in's constructor rejecting a value: still one line
                what = f"{type(exc).__name__}: {excerpt(str(exc), 120)}"
                fail(
                    f"sweep.perturbations.{i}",
                    f"building perturbation '{excerpt(axis.name)}' at level {excerpt(level)} "
                    f"failed: {what}",
                )


def apply_profile(raw: dict[str, Any], profile: str, source: str) -> dict[str, Any]:
    """Apply the ``profiles.<profile>`` overrides (``key.path: value``) of a raw protocol."""
    profiles = raw.get("profiles") or {}
    if not isinstance(profiles, dict):
        raise ProtocolError(
            f"{source}: profiles: expected a mapping of profile name: overrides, got "
            f"{excerpt(profiles)}"
        )
    if profile not in profiles:
        known = ", ".join(excerpt(name) for name in sorted(profiles)) or "none"
        if len(known) > 300:
            known = f"{len(profiles)} profiles"
        raise ProtocolError(
            f"{source}: profiles: no profile '{excerpt(profile)}' (defined: {known})"
        )
    overrides = profiles[profile]
    where = f"{source}: profiles.{excerpt(profile)}"
    if not isinstance(overrides, dict):
        raise ProtocolError(f"{where}: expected a mapping of key.path: value")
    for key, value in overrides.items():
        if not key:
            raise ProtocolError(f"{where}: expected key.path keys, got an empty key")
        # a copy of the value as read (re-parsing its JSON text made 1e-05 a string)
        _set_key(raw, key, copy.deepcopy(value), f"{where}.{excerpt(key)}")
    raw["name"] = f"{raw.get('name', '')}-{profile}"
    return raw


def load_protocol(
    path: str | Path, overrides: list[str] | None = None, profile: str | None = None
) -> Protocol:
    """Read (bounded: see :mod:`vprbench.protocol_input`), apply a profile and overrides,
    and validate a protocol file.

    A profile (``--profile paper``) renames the run ``<name>-<profile>``, so its results
    never mix with the default run's.
    """
    from vprbench.protocol_input import load_yaml, read_text
    from vprbench.registry import add_search_path

    path = Path(path)
    source = str(path)
    raw = load_yaml(read_text(path, source), source)
    # "module:attr" plug-ins next to the protocol import without PYTHONPATH
    add_search_path(path.parent)
    if raw is None:
        raise ProtocolError(f"{source}: empty protocol file")
    if isinstance(raw, dict):
        if profile:
            raw = apply_profile(raw, profile, source)
        raw = apply_overrides(raw, overrides or [], source)
    return parse_protocol(raw, source)
