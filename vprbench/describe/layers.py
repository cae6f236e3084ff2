"""Aggregation layers for CNN global descriptors (GeM pooling, L2 normalisation)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def gem(x: torch.Tensor, p: torch.Tensor | float = 3.0, eps: float = 1e-6) -> torch.Tensor:
    """Generalised-mean pooling over the spatial axes, ``(B, C, H, W) -> (B, C, 1, 1)``.

    GeM(x)_c = (mean_{h,w} max(x_{c,h,w}, eps)^p)^(1/p); p = 1 is average pooling and
    p -> inf max pooling.
    Reference: Radenovic, Tolias & Chum, "Fine-tuning CNN Image Retrieval with No Human
    Annotation", TPAMI 2018.
    """
    if x.ndim != 4:
        raise ValueError(f"gem expects (B, C, H, W), got shape {tuple(x.shape)}")
    # adaptive pooling to 1x1 (not avg_pool2d with the input's size as kernel) exports
    # to ONNX as GlobalAveragePool, for any input size
    return F.adaptive_avg_pool2d(x.clamp(min=eps).pow(p), 1).pow(1.0 / p)


class GeM(nn.Module):
    """:func:`gem` with a learnable power ``p`` (initialised to ``p``)."""

    def __init__(self, p: float = 3.0, eps: float = 1e-6) -> None:
        super().__init__()
        self.p = nn.Parameter(torch.ones(1) * p)
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return gem(x, self.p, self.eps)

    def extra_repr(self) -> str:
        return f"p={self.p.item():.4f}, eps={self.eps}"


class L2Norm(nn.Module):
    """L2 normalisation along ``dim``: ``x / max(||x||_2, eps)`` (dim=1: channels)."""

    def __init__(self, dim: int = 1, eps: float = 1e-12) -> None:
        super().__init__()
        self.dim = dim
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(x, p=2.0, dim=self.dim, eps=self.eps)
