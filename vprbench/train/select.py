"""Model selection: the checkpoint that scores best on a validation split.

The paper reports each network at its best training iteration on validation data;
:func:`select_checkpoint` does the same over the checkpoints :func:`~vprbench.train.train`
saved. ``evaluate(path) -> score`` is the caller's (e.g. load the checkpoint with
:func:`~vprbench.train.load_checkpoint`, describe the validation queries, return room
accuracy or Recall@1); higher is better, and a tie goes to the latest checkpoint, as in
:func:`vprbench.finetune.select_best` (which breaks ties on the validation margin first):
on a saturated validation set "earliest" would keep models that barely trained.

    >>> best, scores = select_checkpoint(result.checkpoints, evaluate)  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

from vprbench.errors import VPRBenchError
from vprbench.train.checkpoint import CHECKPOINT_RE

__all__ = ["select_checkpoint"]


def _step(path: Path) -> int | None:
    match = CHECKPOINT_RE.match(Path(path).name)
    return int(match.group(1)) if match else None


def select_checkpoint(
    checkpoints: Sequence[Path], evaluate: Callable[[Path], float]
) -> tuple[Path, dict[Path, float]]:
    """``(best checkpoint, {checkpoint: score})``, checkpoints taken in step order.

    "Latest" is by the step in a ``step_XXXXXX.pt`` name; when a name has none, the
    order given. A score that is not a finite number is a VPRBenchError naming the file.
    """
    paths = [Path(p) for p in checkpoints]
    if not paths:
        raise VPRBenchError("select_checkpoint: no checkpoints to choose from")
    steps = [_step(p) for p in paths]
    if all(s is not None for s in steps):
        paths = [p for _, p in sorted(zip(steps, paths, strict=True), key=lambda sp: sp[0])]
    scores: dict[Path, float] = {}
    best: Path | None = None
    for path in paths:
        score = evaluate(path)
        if (
            isinstance(score, bool)
            or not isinstance(score, (int, float))
            or not math.isfinite(score)
        ):
            raise VPRBenchError(
                f"select_checkpoint: evaluate('{path}') returned {score!r}, not a finite number"
            )
        scores[path] = float(score)
        if best is None or score >= scores[best]:  # ties go to the later one
            best = path
    assert best is not None
    return best, scores
