"""The validation layer: a protocol checked against the registries before any work.

``validate``, ``plan`` and ``run`` (and :func:`vprbench.run`) all load a protocol through
:func:`load_protocol` / :func:`parse_protocol`, so ``validate`` cannot pass what ``run``
rejects. Below it, :mod:`vprbench.protocol` is the schema alone; this layer adds what
needs the plug-in registries and the data adapters:

- ``sweep.suite`` expanded into the suite's axes (:mod:`vprbench.perturb.vprc`);
- names: adapters, environments and their conditions, describers, losses,
  perturbations (:mod:`~vprbench.validate.names`);
- plug-ins: describer confs and files, the trainable contract, perturbations bound to
  each environment's camera (:mod:`~vprbench.validate.plugins`);
- the run matrix: it expands, and ``sweep.reference`` names one of its models.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vprbench.protocol import Protocol, parse_schema, read_raw
from vprbench.registry import add_search_path
from vprbench.validate.names import check_names, expand_suite

__all__ = ["check_names", "load_protocol", "parse_protocol"]


def parse_protocol(raw: Any, source: str = "<protocol>") -> Protocol:
    """Validate a raw dict against the schema and the registries; one-line errors."""
    protocol = parse_schema(expand_suite(raw, source), source)
    check_names(protocol, source)
    return protocol


def load_protocol(
    path: str | Path, overrides: list[str] | None = None, profile: str | None = None
) -> Protocol:
    """Read (bounded: see :mod:`vprbench.protocol_input`), apply a profile and overrides,
    and validate a protocol file.

    A profile (``--profile paper``) renames the run ``<name>-<profile>``, so its results
    never mix with the default run's.
    """
    path = Path(path)
    # "module:attr" plug-ins next to the protocol import without PYTHONPATH
    add_search_path(path.parent)
    return parse_protocol(read_raw(path, overrides, profile), str(path))
