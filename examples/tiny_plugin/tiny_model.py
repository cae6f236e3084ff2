"""An example trainable describer: a tiny CNN that vprbench can fine-tune.

It follows the contract of ``vprbench.describe.base`` (see docs/plugins.md): subclass
``TrainableDescriber``, list every conf key with its default in ``default_conf``, build
``self.model`` and set ``self.torch_device`` in ``__init__``, implement ``dim`` and
``preprocess``. The harness does the rest: batching, L2
normalisation, the fingerprint (this folder's code and the model's actual tensors),
fine-tuning with any loss, freezing ``training.<stage>.freeze`` leading units of
``model.backbone`` (an ``nn.Sequential``, so frozen features can be cached).

Use it from a protocol next to this file, no PYTHONPATH needed:

    describers: [tiny_model:TinyCNN]
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from tiny_layers import GlobalMeanPool, UnitRows, conv_block
from torch import nn

from vprbench.describe import TrainableDescriber
from vprbench.device import resolve_device
from vprbench.errors import VPRBenchError


class TinyNet(nn.Module):
    """``backbone`` (conv blocks) -> ``aggregation`` (mean pool, Linear, L2): ``(B, dim)``."""

    def __init__(self, width: int, dim: int, blocks: int, seed: int) -> None:
        super().__init__()
        # A fixed seed: the untrained model, hence its fingerprint, is the same every run.
        gen = torch.Generator().manual_seed(seed)
        layers: list[nn.Module] = []
        channels = 3
        for _ in range(blocks):
            layers += conv_block(channels, width)
            channels = width
        self.backbone = nn.Sequential(*layers)
        self.aggregation = nn.Sequential(GlobalMeanPool(), nn.Linear(width, dim), UnitRows())
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=gen) * (1.0 / max(p[0].numel(), 1)) ** 0.5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregation(self.backbone(x))  # (B, 3, H, W) -> (B, dim)


class TinyCNN(TrainableDescriber):
    """A few strided 3x3 convs, mean pooling and a Linear to ``dim``; random init."""

    name = "tiny-cnn"
    default_conf: ClassVar[dict[str, Any]] = {
        "batch_size": 32,
        "width": 8,  # channels of every conv
        "dim": 16,  # descriptor length
        "blocks": 2,  # conv blocks (each one freezable unit = conv + ReLU)
        "seed": 0,  # of the random initialisation
    }
    min_size = 8

    @classmethod
    def check_conf(cls, conf: Any) -> dict[str, Any]:
        # Value checks that need no model: `vprbench validate` runs them.
        merged = super().check_conf(conf)
        for key in ("width", "dim", "blocks"):
            value = merged[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise VPRBenchError(f"describer '{cls.name}': conf '{key}' must be an integer >= 1")
        return merged

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        c = self.conf
        self.torch_device = resolve_device(device)
        self.model = TinyNet(c["width"], c["dim"], c["blocks"], c["seed"]).to(self.torch_device)
        self.model.eval()

    @property
    def dim(self) -> int:
        return int(self.conf["dim"])

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` -> float ``(B, 3, H, W)`` in [-1, 1] on the device."""
        x = torch.from_numpy(np.ascontiguousarray(images)).to(self.torch_device)
        return x.permute(0, 3, 1, 2).float() / 127.5 - 1.0
