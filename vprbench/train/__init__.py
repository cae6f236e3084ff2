"""Train: triplet samplers, the training loop with resumable checkpoints, model selection.

- :mod:`~vprbench.train.sampling`: :func:`coarse_triplets` (same room / other room) and
  :func:`fine_triplets` (within ``r_pos`` / beyond ``r_neg`` metres) over a map table;
- :mod:`~vprbench.train.trainer`: :func:`train` (SGD over the triplets in order,
  curriculum progress, frozen BatchNorm, frozen-prefix feature caching, checkpoints
  every k steps, resume), :func:`split_frozen` and :func:`checkpoint_key`;
- :mod:`~vprbench.train.select`: :func:`select_checkpoint`, the best checkpoint on a
  validation split.

The losses live in :mod:`vprbench.losses`. Importing this package imports torch.
"""

from vprbench.train.sampling import coarse_triplets, fine_triplets
from vprbench.train.select import select_checkpoint
from vprbench.train.trainer import (
    OPTIMIZERS,
    TrainResult,
    checkpoint_key,
    checkpoints,
    freeze_units,
    load_checkpoint,
    split_frozen,
    to_tensor,
    train,
)

__all__ = [
    "OPTIMIZERS",
    "TrainResult",
    "checkpoint_key",
    "checkpoints",
    "coarse_triplets",
    "fine_triplets",
    "freeze_units",
    "load_checkpoint",
    "select_checkpoint",
    "split_frozen",
    "to_tensor",
    "train",
]
