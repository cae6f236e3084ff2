"""Stage timings that do not overlap: a stage entered inside another pauses the outer one.

Rendering happens inside describing (images are drawn when first needed), training
inside a cell's loop: with plain nested timers their seconds would be counted twice.
Here each second goes to the innermost stage running, and ``totals(wall)`` adds an
``other`` entry (time in no stage), so the stages add up to the run's wall time.

    >>> t = StageTimer()
    >>> with t("describe"):
    ...     with t("render"):
    ...         pass
    >>> sorted(t.stages)
    ['describe', 'render']
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class StageTimer:
    """Exclusive wall-clock seconds per stage name (single-threaded use)."""

    def __init__(self) -> None:
        self.stages: dict[str, float] = {}
        self._running: list[list] = []  # [name, start of its current slice]
        self.started = time.perf_counter()

    def _add(self, name: str, seconds: float) -> None:
        self.stages[name] = self.stages.get(name, 0.0) + seconds

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        now = time.perf_counter()
        if self._running:  # pause the enclosing stage
            outer = self._running[-1]
            self._add(outer[0], now - outer[1])
        self._running.append([name, now])
        try:
            yield
        finally:
            now = time.perf_counter()
            inner = self._running.pop()
            self._add(inner[0], now - inner[1])
            if self._running:  # resume the enclosing stage
                self._running[-1][1] = now

    def totals(self) -> dict[str, float]:
        """The stages plus ``other`` (wall time since creation in no stage)."""
        wall = time.perf_counter() - self.started
        return {**self.stages, "other": max(0.0, wall - sum(self.stages.values()))}
