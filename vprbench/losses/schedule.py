"""The curriculum weight w(t): how much of the easy loss is left at a training step.

A small pure function (nanoGPT ``get_lr`` style) with no torch import, so protocol
checks and plots can use it cheaply.
"""

from __future__ import annotations

import difflib
import math

from vprbench.errors import VPRBenchError

#: Schedule names :func:`curriculum_weight` knows.
SCHEDULES = ("linear", "cosine", "step")


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_schedule(schedule: str, at: float = 0.5) -> None:
    """Raise a VPRBenchError unless ``schedule`` is known and ``0 < at <= 1``."""
    if schedule not in SCHEDULES:
        close = difflib.get_close_matches(str(schedule), SCHEDULES, n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise VPRBenchError(
            f"unknown curriculum schedule {schedule!r}{hint} (known: {', '.join(SCHEDULES)})"
        )
    ok = isinstance(at, (int, float)) and not isinstance(at, bool) and 0.0 < at <= 1.0
    if not ok:
        raise VPRBenchError(f"curriculum schedule: at must be a number in (0, 1], got {at!r}")


def curriculum_weight(
    step: int, total_steps: int, schedule: str = "linear", *, at: float = 0.5
) -> float:
    """Weight ``w`` of the easy loss at ``step`` (0-based) of ``total_steps``.

    The curriculum loss is ``w * L_easy + (1 - w) * L_hard``; ``w`` is 1 at the first
    step and 0 at the last. With progress ``t = step / (total_steps - 1)``:

    - ``"linear"``: ``w = 1 - t``
    - ``"cosine"``: ``w = (1 + cos(pi t)) / 2``
    - ``"step"``: ``w = 1`` while ``t < at``, then 0 (``at`` a fraction in (0, 1])

    A single-step training (``total_steps == 1``) is both first and last step; the
    first wins and ``w = 1``, so it trains on the easy loss only.

        >>> [round(curriculum_weight(s, 5), 2) for s in range(5)]
        [1.0, 0.75, 0.5, 0.25, 0.0]
        >>> [curriculum_weight(s, 5, "step", at=0.5) for s in range(5)]
        [1.0, 1.0, 0.0, 0.0, 0.0]
    """
    check_schedule(schedule, at)
    if not _is_int(total_steps) or total_steps < 1:
        raise VPRBenchError(f"total_steps must be an integer >= 1, got {total_steps!r}")
    if not _is_int(step) or not 0 <= step < total_steps:
        raise VPRBenchError(
            f"step must be an integer in [0, total_steps - 1] = [0, {total_steps - 1}], "
            f"got {step!r}"
        )
    # 1) a single step is both the first and the last: the first wins (easy loss only)
    if total_steps == 1:
        return 1.0
    t = step / (total_steps - 1)  # 0 at the first step, 1 at the last
    # 2) linear: w falls at a constant rate from 1 to 0
    if schedule == "linear":
        return 1.0 - t
    # 3) cosine: half a cosine period, slow at both ends (cos(pi) = -1 exactly, so w = 0)
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * t))
    # 4) step: the easy loss alone before the fraction `at` of training, the hard one after
    return 1.0 if t < at else 0.0
