"""Building blocks of the tiny example model (a helper module the describer imports).

Editing this file changes the describer's fingerprint: the harness hashes every module
of the plug-in's folder that the plug-in imports, not only the describer's own file.
"""

from __future__ import annotations

import torch
from torch import nn


class GlobalMeanPool(nn.Module):
    """``(B, C, H, W) -> (B, C)``: the mean over all positions."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.mean(dim=(2, 3))


class UnitRows(nn.Module):
    """Row-wise L2 normalisation, ``x / max(||x||, eps)``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(x, dim=1, eps=1e-12)


def conv_block(c_in: int, c_out: int) -> list[nn.Module]:
    """3x3 conv (stride 2) + ReLU: halves the resolution."""
    return [nn.Conv2d(c_in, c_out, kernel_size=3, stride=2, padding=1), nn.ReLU()]
