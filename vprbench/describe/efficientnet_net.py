"""The EfficientNet-Lite0 network of the ``efficientnet-lite0`` describer (torch).

Apart from :mod:`vprbench.describe.efficientnet` so that checking a protocol's
describer settings, or rerunning a finished run, does not import torch.
"""

from __future__ import annotations

import functools
from pathlib import Path

import torch
from efficientnet_lite_pytorch import EfficientNet
from torch import nn

from vprbench.describe.efficientnet_arch import ARCH, NUM_BLOCKS
from vprbench.describe.layers import GeM, L2Norm
from vprbench.describe.state_dict import read_state_dict
from vprbench.errors import VPRBenchError


class Backbone(nn.Module):
    """EfficientNet-Lite0 trunk: stem, MBConv blocks ``0..n_blocks-1``, optional 1x1 head.

    Submodules keep the upstream names (``_conv_stem``, ``_blocks.N``, ``_conv_head``) so
    the ImageNet state dict loads without renaming. Blocks after the cut are dropped,
    so they cost nothing and are not trained.
    """

    def __init__(self, net: EfficientNet, n_blocks: int = NUM_BLOCKS, head: bool = True) -> None:
        super().__init__()
        self._conv_stem, self._bn0, self._swish = net._conv_stem, net._bn0, net._swish
        self._blocks = nn.ModuleList(net._blocks[:n_blocks])
        self.head = head
        if head:
            self._conv_head, self._bn1 = net._conv_head, net._bn1
            self.out_channels = net._bn1.num_features
        else:
            self.out_channels = self._blocks[-1]._block_args.output_filters
        self.drop_connect_rate = net._global_params.drop_connect_rate or 0.0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self._swish(self._bn0(self._conv_stem(x)))  # (B, 32, H/2, W/2)
        for idx, block in enumerate(self._blocks):
            # Stochastic depth grows with depth over the *full* network, as upstream, so a
            # cut network trains its kept blocks exactly as the full one would.
            rate = self.drop_connect_rate * idx / NUM_BLOCKS if self.training else None
            x = block(x, drop_connect_rate=rate)
        if self.head:
            x = self._swish(self._bn1(self._conv_head(x)))  # (B, 1280, H/32, W/32)
        return x


class VPRNet(nn.Module):
    """Backbone -> L2Norm (channels) -> GeM -> Flatten -> [Linear] -> L2Norm, ``(B, D)``."""

    def __init__(self, backbone: Backbone, p: float = 3.0, dim: int | None = None) -> None:
        super().__init__()
        self.backbone = backbone
        layers: list[nn.Module] = [L2Norm(dim=1), GeM(p), nn.Flatten()]
        if dim is not None:
            proj = nn.Linear(backbone.out_channels, dim)
            # Untrained until fine-tuned: a fixed random orthogonal projection roughly
            # preserves cosine similarities, and the fixed seed keeps the fingerprint stable.
            gen = torch.Generator().manual_seed(0)
            nn.init.orthogonal_(proj.weight, generator=gen)
            nn.init.zeros_(proj.bias)
            layers.append(proj)
        layers.append(L2Norm(dim=1))
        self.aggregation = nn.Sequential(*layers)
        self.dim = dim if dim is not None else backbone.out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregation(self.backbone(x))  # (B, 3, H, W) -> (B, D)


def _efficientnet() -> EfficientNet:
    # image_size=None selects TF-"same" padding computed per input, so any H, W works
    # (the static default pads for 224x224 squares only).
    return EfficientNet.from_name(ARCH, image_size=None)


@functools.cache
def _arch_shapes() -> dict[str, tuple[int, ...]]:
    """Key -> shape of the full EfficientNet-Lite0 state dict (the strict-check reference)."""
    return {k: tuple(v.shape) for k, v in _efficientnet().state_dict().items()}


def build_model(layer: str | int = "head", p: float = 3.0, dim: int | None = None) -> VPRNet:
    """Build the (randomly initialised) network; ``layer`` is ``"head"`` or a block index."""
    net = _efficientnet()
    if layer == "head":
        return VPRNet(Backbone(net), p=p, dim=dim)
    return VPRNet(Backbone(net, n_blocks=int(layer) + 1, head=False), p=p, dim=dim)


def _mismatch(
    path: Path, got: dict[str, torch.Tensor], want: dict[str, tuple[int, ...]], what: str
) -> None:
    missing = sorted(set(want) - set(got))
    unexpected = sorted(set(got) - set(want))
    wrong = [
        f"{k} {tuple(got[k].shape)} != {want[k]}"
        for k in sorted(set(got) & set(want))
        if tuple(got[k].shape) != want[k]
    ]
    problems = [
        f"{label} ({len(items)}): {', '.join(items[:4])}{' ...' if len(items) > 4 else ''}"
        for label, items in (("missing", missing), ("unexpected", unexpected), ("shape", wrong))
        if items
    ]
    if problems:
        raise VPRBenchError(f"weights file '{path}' does not match {what}: " + "; ".join(problems))


def load_weights(model: VPRNet, path: Path, layer: str | int, dim: int | None) -> None:
    """Load ``path`` into ``model`` with a strict key and shape check.

    Accepts an EfficientNet-Lite0 ImageNet state dict (``_conv_stem...``; ``_fc`` may be
    absent; blocks past the cut are ignored) or a saved ``VPRNet.state_dict()``
    (``backbone...``, ``aggregation...``), e.g. after fine-tuning.
    """
    state = read_state_dict(path)
    if any(k.startswith(("backbone.", "aggregation.")) for k in state):
        want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        _mismatch(path, state, want, f"this describer's network (layer={layer!r}, dim={dim!r})")
        model.load_state_dict(state, strict=True)
        return
    arch = _arch_shapes()
    fc = {k for k in arch if k.startswith("_fc.")}
    _mismatch(path, state, {k: s for k, s in arch.items() if k not in fc or k in state}, ARCH)
    kept = model.backbone.state_dict().keys()
    model.backbone.load_state_dict({k: state[k] for k in kept}, strict=True)
