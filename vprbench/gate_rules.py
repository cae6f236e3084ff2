"""The gate's rules: when a comparison fails (a protocol's ``gate:`` block).

Apart from :mod:`vprbench.gate` so the protocol schema and the CLI's help read them
without importing what comparing runs needs (pandas, the statistics).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["GateRules"]


class GateRules(BaseModel):
    """When a cell fails. A protocol's ``gate:`` block; command-line flags override it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    metrics: list[Literal["room_accuracy", "recall_at_1", "recall_at_5"]] = Field(
        default_factory=lambda: ["room_accuracy", "recall_at_1"], min_length=1
    )
    max_drop: float | None = Field(default=2.0, ge=0, description="largest allowed drop (points)")
    alpha: float | None = Field(default=0.05, gt=0, lt=1, description="McNemar + Holm level")
    require: Literal["all", "any"] = "all"
    n_boot: int = Field(default=2000, ge=100)
    seed: int = 0
