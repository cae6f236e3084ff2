"""The registered synthetic environments (templates, seeds and lighting conditions)."""

from __future__ import annotations

from dataclasses import dataclass

from vprbench.registry import Registry


@dataclass(frozen=True)
class EnvironmentSpec:
    """A named synthetic environment: which template, which seed, which conditions."""

    name: str
    template: str  # "office" | "lab" | "courtyard"
    seed: int
    conditions: tuple[str, ...]  # the first one is the map's
    has_rooms: bool
    description: str
    # movable objects relative to WorldParams.dynamic_objects: calibrates how hard a
    # same-condition query is per environment (issue 24's bands)
    clutter: float = 1.0


ENVIRONMENTS: Registry[EnvironmentSpec] = Registry(
    "environment",
    expect=lambda obj: isinstance(obj, EnvironmentSpec),
    expected="an EnvironmentSpec",
)

for _spec in (
    EnvironmentSpec(
        "synth-office-a",
        "office",
        11,
        ("cloudy", "night", "sunny"),
        True,
        "office floor, corridor with rooms on both sides (mirrors COLD Freiburg A)",
    ),
    EnvironmentSpec(
        "synth-office-b",
        "office",
        23,
        ("cloudy", "sunny"),
        True,
        "another office floor, other layout and paints (mirrors COLD Freiburg B)",
        clutter=2.0,
    ),
    EnvironmentSpec(
        "synth-lab-a",
        "lab",
        37,
        ("cloudy", "night"),
        True,
        "labs and offices off a corridor ending in an entrance hall (mirrors COLD Saarbruecken A)",
        clutter=1.6,
    ),
    EnvironmentSpec(
        "synth-courtyard",
        "courtyard",
        41,
        ("day", "night"),
        False,
        "open courtyard between building facades with trees and benches (global localization)",
        clutter=0.5,
    ),
):
    ENVIRONMENTS.register(_spec.name, _spec)
