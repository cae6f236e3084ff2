"""Protocol files: a YAML schema (pydantic), command-line overrides, hashing.

A protocol declares everything a run depends on. It is validated completely before
any work starts: unknown keys, wrong types, unknown names (with a "did you mean"),
impossible values and combinations that cannot run (hierarchical localization on a
room-less environment, an empty query set) are a ``ProtocolError`` whose message is
one line naming the file, the key path and what was expected.
"""

from __future__ import annotations

import difflib
import hashlib
import json
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from vprbench.errors import ProtocolError, RegistryError
from vprbench.gate import GateRules


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DatasetConf(_Strict):
    adapter: str = "synthetic"
    environment: str = "synth-office-a"
    params: dict[str, Any] = Field(default_factory=dict)


class SelectionConf(_Strict):
    """Which images of the dataset form a set: by condition and optionally by sequence."""

    conditions: list[str] = Field(min_length=1)
    sequences: list[str] | None = None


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


class LocalizationConf(_Strict):
    mode: Literal["hierarchical", "global"] = "hierarchical"
    d: float = Field(default=0.5, gt=0, description="success radius in metres")
    h1: float = Field(default=0.5, ge=0, le=1)
    h2: float = Field(default=0.1, ge=0, le=1)
    confidence: ConfidenceConf = Field(default_factory=ConfidenceConf)
    k: int = Field(default=5, ge=1, description="recall@k is reported for this k")


class OutputsConf(_Strict):
    dir: str = "results"
    per_query: Literal["csv"] = "csv"
    plots: bool = True


class Protocol(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    description: str = ""
    seed: int = 0
    device: str = "auto"
    dataset: DatasetConf = Field(default_factory=DatasetConf)
    map: SelectionConf
    queries: SelectionConf
    describers: list[CellConf] = Field(min_length=1)
    localization: LocalizationConf = Field(default_factory=LocalizationConf)
    outputs: OutputsConf = Field(default_factory=OutputsConf)
    gate: GateRules | None = None

    @field_validator("describers", mode="before")
    @classmethod
    def _cells(cls, value: Any) -> Any:
        if not isinstance(value, list):
            return value
        return [_as_cell(v) if isinstance(v, (str, dict)) and _bare(v) else v for v in value]

    def hash(self) -> str:
        """sha256 of everything that can change a result (outputs and gate rules excluded)."""
        payload = self.model_dump(mode="json", exclude={"outputs", "description", "gate"})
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


def _bare(value: Any) -> bool:
    """A describer given directly (``raw`` or ``{name: raw, conf: ...}``) rather than a pair."""
    return isinstance(value, str) or ("name" in value and "coarse" not in value)


# ----------------------------------------------------------------------------- loading


def apply_overrides(raw: dict[str, Any], overrides: list[str], source: str) -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw protocol dict."""
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ProtocolError(f"--set {item!r}: expected KEY.PATH=VALUE")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ProtocolError(f"--set {item!r}: value is not valid YAML") from None
        node: Any = raw
        parts = key.split(".")
        for depth, part in enumerate(parts[:-1]):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
                continue
            if not isinstance(node, dict):
                path = ".".join(parts[: depth + 1])
                raise ProtocolError(f"--set {item!r}: '{path}' is not a mapping in {source}")
            node = node.setdefault(part, {})
        last = parts[-1]
        if isinstance(node, list) and last.isdigit() and int(last) < len(node):
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            parent = ".".join(parts[:-1])
            raise ProtocolError(f"--set {item!r}: '{parent}' is not a mapping in {source}")
    return raw


def _format_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc) or "<root>"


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
        err = exc.errors()[0]
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key" + _suggest_key(loc)
        elif "input" in err and err["type"] not in ("missing",):
            msg = f"{msg} (got {err['input']!r})"
        more = f" (and {exc.error_count() - 1} more errors)" if exc.error_count() > 1 else ""
        raise ProtocolError(f"{source}: {_format_loc(loc)}: {msg}{more}") from None
    check_names(protocol, source)
    return protocol


def check_names(protocol: Protocol, source: str) -> None:
    """Check names against registries and dataset facts, before any work starts."""
    from vprbench.data import ADAPTERS
    from vprbench.describe import DESCRIBERS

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
    ids = [cell.cell_id for cell in protocol.describers]
    dupes = sorted({c for c in ids if ids.count(c) > 1})
    if dupes:
        fail("describers", f"duplicate cell {dupes[0]!r}; give one of them a 'label'")
    try:
        info = adapter.describe_environment(protocol.dataset.environment, protocol.dataset.params)
    except RegistryError as exc:
        fail("dataset.environment", str(exc))
    except ProtocolError as exc:
        fail("dataset.params", str(exc))
    for key in ("map", "queries"):
        for condition in getattr(protocol, key).conditions:
            if condition not in info.conditions:
                close = difflib.get_close_matches(condition, info.conditions, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                fail(
                    f"{key}.conditions",
                    f"environment '{info.name}' has no condition '{condition}'{hint} "
                    f"(it has: {', '.join(info.conditions)})",
                )
    if protocol.localization.mode == "hierarchical" and not info.has_rooms:
        fail(
            "localization.mode",
            f"hierarchical localization needs rooms, environment '{info.name}' has none; "
            "use mode: global",
        )


def load_protocol(path: str | Path, overrides: list[str] | None = None) -> Protocol:
    """Read, override and validate a protocol file."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ProtocolError(f"{source}: no such protocol file") from None
    except OSError as exc:
        raise ProtocolError(f"{source}: cannot read: {exc.strerror}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark else ""
        raise ProtocolError(f"{source}: not valid YAML{where}") from None
    if raw is None:
        raise ProtocolError(f"{source}: empty protocol file")
    if isinstance(raw, dict):
        raw = apply_overrides(raw, overrides or [], source)
    return parse_protocol(raw, source)
