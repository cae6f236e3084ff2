"""Names a protocol uses, checked against the registries and the datasets' facts."""

from __future__ import annotations

import difflib
from collections import Counter
from typing import Any

from vprbench.data import ADAPTERS
from vprbench.describe import DESCRIBERS
from vprbench.errors import ProtocolError, RegistryError, VPRBenchError, excerpt
from vprbench.losses import build_loss
from vprbench.matrix import expand
from vprbench.perturb import build_perturbation
from vprbench.perturb.vprc import suite_axes
from vprbench.protocol import Protocol
from vprbench.search import faiss_available
from vprbench.validate.plugins import (
    check_describers,
    check_perturbations,
    check_trainable_cells,
)


def expand_suite(raw: Any, source: str) -> Any:
    """``sweep.suite: vprc-1`` appends the suite's axes to ``sweep.perturbations``; an axis
    the protocol already lists (the protocol as run lists them all) is not added twice."""
    sweep = raw.get("sweep") if isinstance(raw, dict) else None
    if not isinstance(sweep, dict) or sweep.get("suite") is None:
        return raw
    try:
        axes = suite_axes(str(sweep["suite"]))
    except VPRBenchError as exc:
        raise ProtocolError(f"{source}: sweep.suite: {exc}") from None
    given = sweep.get("perturbations") or []
    if not isinstance(given, list):
        return raw  # the schema reports its type
    names = {a.get("name") if isinstance(a, dict) else None for a in given}
    extra = [a for a in axes if a["name"] not in names]
    return {**raw, "sweep": {**sweep, "perturbations": [*given, *extra]}}


def _check_index(protocol: Protocol, fail: Any) -> None:
    kind = protocol.localization.index.kind
    if kind != "exact" and not faiss_available():
        fail("localization.index.kind", f"index kind {kind!r} needs faiss (pip install faiss-cpu)")


def check_names(protocol: Protocol, source: str) -> None:
    """Check names against registries and dataset facts, before any work starts."""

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
    _check_index(protocol, fail)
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
    for path, spec in specs:
        try:
            build_loss(spec)
        except VPRBenchError as exc:
            fail(path, str(exc))


def _check_perturbations(protocol: Protocol, fail: Any, error: type[Exception]) -> None:
    if not protocol.sweep.perturbations:
        return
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
