"""Curriculum losses: ``w * L_easy + (1 - w) * L_hard`` with ``w`` going from 1 to 0.

The trainer tells the loss where training stands with ``set_progress(step,
total_steps)``; the call signature stays ``loss(anchor, positive, negative)``.
"""

from __future__ import annotations

from typing import Any, ClassVar

from torch import Tensor, nn

from vprbench.losses.base import LossInputError, signature_defaults
from vprbench.losses.schedule import check_schedule, curriculum_weight
from vprbench.losses.triplet import BatchHard, LazyTriplet, TripletMargin


class Curriculum(nn.Module):
    r"""Curriculum CV_{L1->L2}: w L1 + (1 - w) L2, w from 1 (first step) to 0 (last).

    .. math:: L = w(t) \cdot L_1 + (1 - w(t)) \cdot L_2

    ``easy`` (L1) is the less demanding loss. ``w(t)`` is
    :func:`~vprbench.losses.schedule.curriculum_weight` of the progress set by
    :meth:`set_progress` (``schedule`` and ``at`` are passed on to it); before the first
    call the loss is at step 0, ``w = 1``. The paper fixes the end points only; the
    ``"linear"`` schedule is this project's default.

    Reference: Alfaro et al., "Hierarchical place recognition with omnidirectional
    images and curriculum learning-based loss functions", Table 1 and Eq. (1).

        >>> import torch
        >>> from vprbench.losses import BatchHard, TripletMargin
        >>> loss = Curriculum(TripletMargin(0.75), BatchHard(1.0), schedule="linear")
        >>> loss.set_progress(step=1, total_steps=5)
        >>> loss.w
        0.75
        >>> round(loss(*torch.eye(3).split(1)).item(), 4)  # 0.75 * 0.75 + 0.25 * 1.0
        0.8125
    """

    name: str = "curriculum"

    def __init__(
        self, easy: nn.Module, hard: nn.Module, schedule: str = "linear", at: float = 0.5
    ) -> None:
        super().__init__()
        for arg, value in (("easy", easy), ("hard", hard)):
            if not isinstance(value, nn.Module):
                raise LossInputError(
                    f"curriculum: {arg} must be a loss module (torch.nn.Module), "
                    f"got {type(value).__name__}"
                )
        check_schedule(schedule, at)
        self.easy, self.hard = easy, hard
        self.schedule, self.at = schedule, float(at)
        self.step, self.total_steps = 0, 1
        easy_name = getattr(easy, "name", type(easy).__name__)
        hard_name = getattr(hard, "name", type(hard).__name__)
        self.name = f"CV_{easy_name}->{hard_name}"

    def set_progress(self, step: int, total_steps: int) -> None:
        """Place the loss at ``step`` (0-based) of ``total_steps`` training steps."""
        curriculum_weight(step, total_steps, self.schedule, at=self.at)  # validates
        self.step, self.total_steps = step, total_steps

    @property
    def w(self) -> float:
        """The weight of the easy loss at the current progress."""
        return curriculum_weight(self.step, self.total_steps, self.schedule, at=self.at)

    @property
    def conf(self) -> dict[str, Any]:
        return {"schedule": self.schedule, "at": self.at}

    def forward(self, anchor: Tensor, positive: Tensor, negative: Tensor) -> Tensor:
        w = self.w
        return w * self.easy(anchor, positive, negative) + (1.0 - w) * self.hard(
            anchor, positive, negative
        )

    def extra_repr(self) -> str:
        return f"schedule={self.schedule!r}, at={self.at}, step={self.step}/{self.total_steps}"


class _PaperCurriculum(Curriculum):
    """A proposed curriculum: fixed pair of losses, their margins as parameters."""

    easy_cls: ClassVar[type[nn.Module]]
    hard_cls: ClassVar[type[nn.Module]]
    default_conf: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.default_conf = signature_defaults(cls)

    def __init__(
        self, easy_margin: float, hard_margin: float, schedule: str = "linear", at: float = 0.5
    ) -> None:
        easy, hard = self.easy_cls(margin=easy_margin), self.hard_cls(margin=hard_margin)
        super().__init__(easy, hard, schedule, at)

    @property
    def conf(self) -> dict[str, Any]:
        margins = {"easy_margin": self.easy.margin, "hard_margin": self.hard.margin}
        return {**margins, **super().conf}


class CurriculumTLtoLT(_PaperCurriculum):
    """CV_TL->LT: w * TL + (1 - w) * LT, w from 1 at the first step to 0 at the last.

    easy_margin is m_TL and hard_margin m_LT; the defaults are the paper's Table 4
    (coarse stage) values, m_TL = 0.75 and m_LT = 1.
    """

    easy_cls, hard_cls = TripletMargin, LazyTriplet

    def __init__(
        self,
        easy_margin: float = 0.75,
        hard_margin: float = 1.0,
        schedule: str = "linear",
        at: float = 0.5,
    ) -> None:
        super().__init__(easy_margin, hard_margin, schedule, at)


class CurriculumTLtoBH(_PaperCurriculum):
    """CV_TL->BH: w * TL + (1 - w) * BH, w from 1 at the first step to 0 at the last.

    easy_margin is m_TL and hard_margin m_BH; the defaults are the paper's Table 4
    (coarse stage) values, m_TL = 0.75 and m_BH = 1.
    """

    easy_cls, hard_cls = TripletMargin, BatchHard

    def __init__(
        self,
        easy_margin: float = 0.75,
        hard_margin: float = 1.0,
        schedule: str = "linear",
        at: float = 0.5,
    ) -> None:
        super().__init__(easy_margin, hard_margin, schedule, at)


class CurriculumLTtoBH(_PaperCurriculum):
    """CV_LT->BH: w * LT + (1 - w) * BH, w from 1 at the first step to 0 at the last.

    easy_margin is m_LT and hard_margin m_BH; the defaults are the paper's Table 4
    (coarse stage) values, m_LT = 0.5 and m_BH = 0.75.
    """

    easy_cls, hard_cls = LazyTriplet, BatchHard

    def __init__(
        self,
        easy_margin: float = 0.5,
        hard_margin: float = 0.75,
        schedule: str = "linear",
        at: float = 0.5,
    ) -> None:
        super().__init__(easy_margin, hard_margin, schedule, at)
