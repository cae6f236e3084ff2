"""Which parts of a describer's network ``freeze=k`` holds fixed, and the network cut there.

A network's *units* are the leading parts ``freeze=k`` counts (:func:`freeze_units`);
:func:`split_frozen` cuts the network after ``k`` of them into ``(prefix, rest)`` with
``rest(prefix(x)) == model(x)``, so fine-tuning (:func:`vprbench.train.train`) can cache
what a frozen prefix computes and train only the rest. Both read the network's structure
only (the layouts of :mod:`vprbench.describe.efficientnet_net`,
:mod:`vprbench.describe.vgg16` and the zoo's :class:`~vprbench.describe.torchnet.ZooNet`),
so they live with the describers; ``vprbench.train`` re-exports them.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from vprbench.describe.efficientnet_arch import NUM_BLOCKS
from vprbench.errors import VPRBenchError

__all__ = ["Stage", "freeze_units", "split_frozen"]

#: A part of a network, as :func:`split_frozen` returns it: a tensor in, a tensor out.
Stage = Callable[[torch.Tensor], torch.Tensor]


def freeze_units(model: nn.Module) -> list[list[nn.Module]]:
    """The leading units ``freeze=k`` counts, in forward order, each a list of modules.

    - an EfficientNet-Lite0 :class:`~vprbench.describe.efficientnet_net.VPRNet` (a
      ``backbone`` with ``_blocks``): ``[stem (conv + BN), block 0, ..., block 15, head
      (1x1 conv + BN)]`` (fewer blocks and no head for a network cut at a block);
    - another model with a ``backbone`` attribute: the backbone's children;
    - any other model: its children.
    """
    backbone = getattr(model, "backbone", None)
    if isinstance(backbone, nn.Module) and hasattr(backbone, "_blocks"):
        units = [[backbone._conv_stem, backbone._bn0]]
        units += [[block] for block in backbone._blocks]
        if getattr(backbone, "head", False):
            units.append([backbone._conv_head, backbone._bn1])
        return units
    parent = backbone if isinstance(backbone, nn.Module) else model
    return [[child] for child in parent.children()]


def _is_plain_sequential(module: object) -> bool:
    """An ``nn.Sequential`` whose forward is the composition of its children."""
    return isinstance(module, nn.Sequential) and type(module).forward is nn.Sequential.forward


def _run_children(children: list[nn.Module], x: torch.Tensor) -> torch.Tensor:
    for child in children:
        x = child(x)
    return x


def _efficientnet_units(
    backbone: nn.Module, x: torch.Tensor, start: int, stop: int
) -> torch.Tensor:
    """Units ``start..stop-1`` of ``Backbone.forward``: 0 the stem, ``1 + i`` block ``i``, head.

    Each block gets the drop-connect rate of its index in the full network, and only
    while the backbone is in train mode, exactly as ``Backbone.forward`` gives it.
    """
    n_blocks = len(backbone._blocks)
    for unit in range(start, stop):
        if unit == 0:
            x = backbone._swish(backbone._bn0(backbone._conv_stem(x)))
        elif unit <= n_blocks:
            idx = unit - 1
            rate = backbone.drop_connect_rate * idx / NUM_BLOCKS if backbone.training else None
            x = backbone._blocks[idx](x, drop_connect_rate=rate)
        else:
            x = backbone._swish(backbone._bn1(backbone._conv_head(x)))
    return x


def split_frozen(model: nn.Module, freeze: int) -> tuple[Stage, Stage]:
    """``model`` cut after ``freeze`` units: ``(prefix, rest)``, ``rest(prefix(x)) == model(x)``.

    The units are those of :func:`freeze_units`; this lets :func:`~vprbench.train.train`
    cache what a frozen prefix computes and train only the rest on it. Both are plain
    functions over the model's own modules (no copies), so they follow its weights and
    train/eval modes. Three kinds of model split:

    - the EfficientNet-Lite0 :class:`~vprbench.describe.efficientnet_net.VPRNet`: ``prefix``
      runs the stem and blocks ``0..freeze-2``, ``rest`` the remaining blocks (each with
      its drop-connect rate from its index in the full network), the head and
      ``model.aggregation``;
    - a model with a ``backbone`` ``nn.Sequential`` (its children are the units) and an
      ``aggregation`` module, whose forward is ``aggregation(backbone(x))`` (the
      EigenPlaces VGG16 layout);
    - an ``nn.Sequential`` model.

    Any other model raises :class:`~vprbench.errors.VPRBenchError`: its forward is
    unknown, so no split can be trusted to be the same function.

        >>> net = nn.Sequential(nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 2))
        >>> prefix, rest = split_frozen(net, 2)
        >>> x = torch.ones(1, 4)
        >>> torch.equal(rest(prefix(x)), net(x))
        True
    """
    units = freeze_units(model)
    if isinstance(freeze, bool) or not isinstance(freeze, int) or not 0 <= freeze <= len(units):
        raise VPRBenchError(
            f"split_frozen: freeze must be an integer in [0, {len(units)}] (this model's "
            f"units), got {freeze!r}"
        )
    backbone = getattr(model, "backbone", None)
    aggregation = getattr(model, "aggregation", None)
    if isinstance(backbone, nn.Module) and hasattr(backbone, "_blocks"):
        if not isinstance(aggregation, nn.Module):
            raise VPRBenchError(
                f"split_frozen: {type(model).__name__} has an EfficientNet backbone but no "
                "'aggregation' module after it"
            )
        n = len(units)

        def prefix(x: torch.Tensor) -> torch.Tensor:
            return _efficientnet_units(backbone, x, 0, freeze)

        def rest(x: torch.Tensor) -> torch.Tensor:
            return aggregation(_efficientnet_units(backbone, x, freeze, n))

        return prefix, rest
    if _is_plain_sequential(backbone) and isinstance(aggregation, nn.Module):
        children = list(backbone.children())
        return (
            lambda x: _run_children(children[:freeze], x),
            lambda x: aggregation(_run_children(children[freeze:], x)),
        )
    if _is_plain_sequential(model):
        children = list(model.children())
        return (
            lambda x: _run_children(children[:freeze], x),
            lambda x: _run_children(children[freeze:], x),
        )
    raise VPRBenchError(
        f"split_frozen: cannot split a {type(model).__name__} into its frozen prefix and the "
        "rest (supported: the EfficientNet-Lite0 VPRNet, a model with a 'backbone' "
        "nn.Sequential and an 'aggregation' module, an nn.Sequential); train it with "
        "cache_frozen=False"
    )
