"""An example custom loss: the soft-margin triplet loss.

L = mean_i softplus(s * (D_ap^i - D_an^i)) / s, a smooth triplet margin without the
margin hyperparameter (Hermans, Beyer and Leibe, "In Defense of the Triplet Loss for
Person Re-Identification", 2017). A loss is an ``nn.Module`` called as
``loss(anchor, positive, negative) -> scalar`` on ``(N, D)`` L2-normalised descriptors;
its constructor keywords are its parameters (``{name: tiny_loss:SoftMarginTriplet,
scale: 4}`` in a protocol).
"""

from __future__ import annotations

import torch
from torch import nn


class SoftMarginTriplet(nn.Module):
    """``mean softplus(scale * (D_ap - D_an)) / scale`` over the batch's triplets."""

    def __init__(self, scale: float = 4.0) -> None:
        super().__init__()
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale}")
        self.scale = float(scale)

    def forward(
        self, anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor
    ) -> torch.Tensor:
        d_ap = (anchor - positive).norm(dim=1)  # (N,)
        d_an = (anchor - negative).norm(dim=1)  # (N,)
        return nn.functional.softplus(self.scale * (d_ap - d_an)).mean() / self.scale

    def extra_repr(self) -> str:
        return f"scale={self.scale}"
