"""What every loss shares: input checks, parameter checks and the ``TripletLoss`` base.

A loss maps a batch of N triplets of descriptors, ``anchor``, ``positive`` and
``negative`` of shape ``(N, D)``, to a scalar tensor. Each loss is a typed function
plus a thin :class:`TripletLoss` wrapper whose constructor keywords are its parameters.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from vprbench.errors import VPRBenchError


class LossInputError(VPRBenchError, ValueError):
    """A loss got tensors or a parameter it cannot work with."""


def check_triplets(anchor: Any, positive: Any, negative: Any) -> None:
    """Raise a :class:`LossInputError` naming the argument unless the batch is valid.

    Valid: three floating-point tensors of the same shape ``(N, D)`` with N, D >= 1.
    """
    for arg, value in (("anchor", anchor), ("positive", positive), ("negative", negative)):
        if not isinstance(value, Tensor):
            raise LossInputError(f"{arg} must be a torch.Tensor, got {type(value).__name__}")
        if not value.is_floating_point():
            raise LossInputError(f"{arg} must be a floating-point tensor, got {value.dtype}")
    if anchor.ndim != 2:
        raise LossInputError(f"anchor must have shape (N, D), got {tuple(anchor.shape)}")
    if anchor.shape[0] < 1 or anchor.shape[1] < 1:
        raise LossInputError(
            f"anchor must hold at least one triplet (N >= 1) of D >= 1 values, "
            f"got shape {tuple(anchor.shape)}"
        )
    for arg, value in (("positive", positive), ("negative", negative)):
        if value.shape != anchor.shape:
            raise LossInputError(
                f"{arg} must have the shape of anchor {tuple(anchor.shape)}, "
                f"got {tuple(value.shape)}"
            )


def check_param(
    who: str, key: str, value: Any, low: float, high: float = math.inf, open_low: bool = False
) -> float:
    """Return ``value`` as a float if it is a real number in ``[low, high)`` (``(low, ...)``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if open_low else value >= low) and value < high
    if not ok:
        bound = f"> {low:g}" if open_low else f">= {low:g}"
        bound += f" and < {high:g}" if math.isfinite(high) else ""
        raise LossInputError(f"{who}: {key} must be a finite number {bound}, got {value!r}")
    return float(value)


def signature_defaults(factory: Callable[..., Any]) -> dict[str, Any]:
    """The keyword parameters of a loss class or factory with their defaults.

    A parameter without a default maps to ``inspect.Parameter.empty``.
    """
    target = factory.__init__ if isinstance(factory, type) else factory
    params = list(inspect.signature(target).parameters.values())
    if isinstance(factory, type):
        params = params[1:]  # self
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {p.name: p.default for p in params if p.kind in kinds}


def pairwise_distance(x: Tensor, y: Tensor) -> Tensor:
    """Row-wise Euclidean distance ``||x_i - y_i||``: ``(N, D), (N, D) -> (N,)``.

    The gradient at ``x_i == y_i`` is 0 (torch's subgradient of the norm), not NaN.
    """
    return torch.linalg.vector_norm(x - y, dim=1)


class TripletLoss(nn.Module):
    """Base class of the losses: ``loss(anchor, positive, negative) -> scalar tensor``.

    A subclass sets ``name`` and ``function`` (the functional form, called with the
    parameters as keywords) and stores each ``__init__`` keyword as an attribute of the
    same name. ``default_conf`` is read off the ``__init__`` signature, so the defaults
    are written once.

        >>> class Zero(TripletLoss):
        ...     name = "zero"
        ...     function = staticmethod(lambda a, p, n, scale: 0 * scale * a.sum())
        ...     def __init__(self, scale: float = 1.0):
        ...         super().__init__()
        ...         self.scale = scale
        >>> Zero.default_conf
        {'scale': 1.0}
        >>> Zero()(*torch.eye(3).split(1)).item()
        0.0
    """

    name: ClassVar[str] = ""
    default_conf: ClassVar[dict[str, Any]] = {}
    function: ClassVar[Callable[..., Tensor]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not cls.__dict__.get("name"):
            cls.name = cls.__name__
        cls.default_conf = signature_defaults(cls)

    @property
    def conf(self) -> dict[str, Any]:
        """The parameters this instance was built with."""
        return {key: getattr(self, key) for key in self.default_conf}

    def _check(
        self, key: str, value: Any, low: float, high: float = math.inf, open_low: bool = False
    ) -> float:
        return check_param(f"loss '{self.name}'", key, value, low, high, open_low)

    def forward(self, anchor: Tensor, positive: Tensor, negative: Tensor) -> Tensor:
        return type(self).function(anchor, positive, negative, **self.conf)

    def extra_repr(self) -> str:
        return ", ".join(f"{key}={value!r}" for key, value in self.conf.items())
