"""Protocol files: a YAML schema (pydantic), command-line overrides, hashing.

A protocol declares everything a run depends on. This package is the bottom of the
run's layers: it is a schema and knows no registry, matrix or suite. Loading a protocol
for a run goes through :mod:`vprbench.validate` (``load_protocol`` / ``parse_protocol``),
which adds the checks that need registries: unknown names (with a "did you mean"),
impossible values and combinations that cannot run (hierarchical localization on a
room-less environment, an empty query set). Every failure is a ``ProtocolError`` whose
message is one line naming the file, the key path and what was expected.

- :mod:`~vprbench.protocol.sections`: dataset, selections, describers, localization,
  execution, outputs;
- :mod:`~vprbench.protocol.training`: loss specs, the losses axis, training;
- :mod:`~vprbench.protocol.sweep`: the sweep's axes;
- :mod:`~vprbench.protocol.schema`: :class:`Protocol`, its hash, :func:`parse_schema`;
- :mod:`~vprbench.protocol.overrides`: ``--set``, profiles, reading a file.
"""

from vprbench.protocol.overrides import apply_overrides, apply_profile, read_raw
from vprbench.protocol.schema import NAME_MAX, Protocol, parse_schema
from vprbench.protocol.sections import (
    SEED_MAX,
    CellConf,
    ConfidenceConf,
    DatasetConf,
    DescribeExecConf,
    DescriberConf,
    IndexConf,
    LocalizationConf,
    OutputsConf,
    Seed,
    SelectionConf,
)
from vprbench.protocol.sweep import AXES, Level, PerturbationAxis, SweepConf
from vprbench.protocol.training import (
    LossPair,
    LossSpec,
    StageTraining,
    TrainingConf,
    ValidationConf,
    check_loss_shape,
    loss_label,
)

__all__ = [
    "AXES", "NAME_MAX", "SEED_MAX", "CellConf", "ConfidenceConf", "DatasetConf",
    "DescribeExecConf", "DescriberConf", "IndexConf", "Level", "LocalizationConf",
    "LossPair", "LossSpec", "OutputsConf", "PerturbationAxis", "Protocol", "Seed",
    "SelectionConf", "StageTraining", "SweepConf", "TrainingConf", "ValidationConf",
    "apply_overrides", "apply_profile", "check_loss_shape", "loss_label", "parse_schema",
    "read_raw",
]  # fmt: skip
