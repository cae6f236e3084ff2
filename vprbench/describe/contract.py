"""Checks of the plug-in contract of :mod:`vprbench.describe.base`, each one line.

:func:`trainability_problem` says what a describer class or instance lacks to be
fine-tuned; :func:`claims_trainable` tells a describer meant to be trained (it has a
``preprocess`` or subclasses :class:`~vprbench.describe.base.TrainableDescriber`) from a
handcrafted one (``raw``, ``hog``: a fine-tuning cell of those is skipped, not an error).

    >>> from vprbench.describe.raw import Raw
    >>> claims_trainable(Raw), trainability_problem(Raw)[:40]
    (False, "describer 'raw' cannot be fine-tuned: it")
"""

from __future__ import annotations

import sys
from typing import Any

from vprbench.describe.base import Describer, TrainableDescriber

__all__ = ["check_trainable", "claims_trainable", "trainability_problem"]

_HINT = "(subclass vprbench.describe.TrainableDescriber)"


def _declared(cls: type, attr: str) -> bool:
    """``attr`` exists on the class (attribute, property) or is annotated on a class."""
    if attr in dir(cls):
        return True
    return any(attr in getattr(k, "__annotations__", {}) for k in cls.__mro__)


def claims_trainable(obj: Any) -> bool:
    """A describer meant to be fine-tuned: it has ``preprocess`` or is a TrainableDescriber."""
    cls = obj if isinstance(obj, type) else type(obj)
    return issubclass(cls, TrainableDescriber) or callable(getattr(cls, "preprocess", None))


def _missing_on_class(cls: type) -> list[str]:
    missing = []
    preprocess = getattr(cls, "preprocess", None)
    if not callable(preprocess) or preprocess is TrainableDescriber.preprocess:
        missing.append("no 'preprocess' method")
    for attr in ("model", "torch_device"):
        if not _declared(cls, attr):
            missing.append(f"no '{attr}'")
    return missing


def _missing_on_instance(describer: Any) -> list[str]:
    torch = sys.modules.get("torch")
    missing = []
    preprocess = getattr(type(describer), "preprocess", None)
    if not callable(preprocess) or preprocess is TrainableDescriber.preprocess:
        missing.append("no 'preprocess' method")
    model = getattr(describer, "model", None)
    if model is None:
        missing.append("no 'model'")
    elif torch is None or not isinstance(model, torch.nn.Module):
        missing.append(f"'model' is a {type(model).__name__}, not a torch.nn.Module")
    device = getattr(describer, "torch_device", None)
    if device is None:
        missing.append("no 'torch_device'")
    elif torch is not None and not isinstance(device, (torch.device, str)):
        missing.append(f"'torch_device' is a {type(device).__name__}, not a torch.device")
    batch = getattr(describer, "batch_size", None)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        missing.append("'batch_size' is not an integer >= 1")
    return missing


def trainability_problem(obj: Any) -> str:
    """One line saying what ``obj`` (a describer class or instance) lacks; ``""`` if nothing.

    A class is checked without building it: ``model`` and ``torch_device`` must then be
    declared (as on TrainableDescriber). An instance is checked for the real thing.
    """
    cls = obj if isinstance(obj, type) else type(obj)
    name = getattr(cls, "name", "") or cls.__name__
    if not (isinstance(cls, type) and issubclass(cls, Describer)):
        return f"'{name}' is not a vprbench.describe.Describer subclass"
    missing = _missing_on_class(cls) if obj is cls else _missing_on_instance(obj)
    if not missing:
        return ""
    listed = ", ".join(missing[:-1]) + (" and " if len(missing) > 1 else "") + missing[-1]
    return f"describer '{name}' cannot be fine-tuned: it has {listed} {_HINT}"


def check_trainable(describer: Any, freeze: int = 0, cache_frozen: bool = True) -> str:
    """:func:`trainability_problem` of an instance, plus whether ``freeze`` can be honoured."""
    problem = trainability_problem(describer)
    if problem or not freeze:
        return problem
    from vprbench.describe.freezing import freeze_units, split_frozen  # torch: on demand
    from vprbench.errors import VPRBenchError

    name = getattr(describer, "name", type(describer).__name__)
    units = len(freeze_units(describer.model))
    if freeze > units:
        return (
            f"describer '{name}': training freeze={freeze} but its model has {units} "
            "freezable units (see vprbench.train.freeze_units)"
        )
    if cache_frozen:
        try:
            split_frozen(describer.model, freeze)
        except VPRBenchError as exc:
            return f"describer '{name}': {exc}"
    return ""
