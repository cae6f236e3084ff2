"""The protocol as a whole: its top-level model, its hash, and schema-only parsing with
one-line errors (``key.path: what is wrong``). Names are checked one layer up
(:mod:`vprbench.validate`)."""

from __future__ import annotations

import difflib
import hashlib
import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError, field_validator

from vprbench.errors import ProtocolError, excerpt
from vprbench.gate_rules import GateRules
from vprbench.protocol.sections import (
    CellConf,
    DatasetConf,
    DescribeExecConf,
    LocalizationConf,
    OutputsConf,
    Seed,
    SelectionConf,
    _Strict,
)
from vprbench.protocol.sweep import SweepConf
from vprbench.protocol.training import LossPair, TrainingConf

NAME_MAX = 100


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


def parse_schema(raw: Any, source: str = "<protocol>") -> Protocol:
    """Validate a raw dict against the schema alone; one-line errors naming ``source``."""
    if not isinstance(raw, dict):
        raise ProtocolError(f"{source}: expected a YAML mapping at the top level")
    try:
        return Protocol.model_validate(raw)
    except ValidationError as exc:
        errors = [_error_text(err) for err in exc.errors()]
        more = ""
        if len(errors) == 2:  # the second one in full: it is often the one that matters
            more = f" (and {errors[1]})"
        elif len(errors) > 2:  # where the others are, so none is hidden
            places = ", ".join(e.split(":")[0] for e in errors[1:6])
            more = f" (and {len(errors) - 1} more at {places}{', ...' if len(errors) > 6 else ''})"
        raise ProtocolError(f"{source}: {errors[0]}{more}") from None
