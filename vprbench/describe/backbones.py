"""Backbones of the model zoo, hand-built in torch in the key layout of their releases.

Each builder returns an ``nn.Sequential`` whose children are the units ``freeze=k``
counts (``vprbench.describe.freezing.freeze_units``), in forward order, so a zoo network is
``aggregation(backbone(x))`` and the trainer can freeze and cache any prefix of it:

- :func:`resnet50`: torchvision's ResNet-50 without ``avgpool`` and ``fc``: children
  ``[conv1, bn1, relu, maxpool, layer1, layer2, layer3, layer4]`` (indices 0..7; the
  key layout of CosPlace's and EigenPlaces' ``backbone``), optionally cut after
  ``layer3`` (MixVPR, BoQ);
- :func:`vit_b14`: DINOv2 ViT-B/14: ``[tokens, block 0, ..., block 11, (norm)]``, tokens
  ``(B, 1 + h * w, 768)`` throughout (the class token first);
- VGG16 ``features[:-2]``: :func:`vprbench.describe.vgg16.vgg16_backbone`.

torchvision and timm do not import beside the pinned CPU torch, so the layers are
written here from the papers (He et al., CVPR 2016; Dosovitskiy et al., ICLR 2021;
Oquab et al., "DINOv2", TMLR 2024) with the attribute names of the official code.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

#: ResNet-50 stages: (bottleneck blocks, width); output channels are 4 * width.
RESNET50_STAGES: tuple[tuple[int, int], ...] = ((3, 64), (4, 128), (6, 256), (3, 512))


class Bottleneck(nn.Module):
    """torchvision's ResNet-50 bottleneck (stride on the 3x3 conv, "ResNet v1.5")."""

    expansion = 4

    def __init__(self, inplanes: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out = width * self.expansion
        self.conv1 = nn.Conv2d(inplanes, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or inplanes != out:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, out, 1, stride=stride, bias=False), nn.BatchNorm2d(out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + identity)


def resnet50(stages: int = 4) -> nn.Sequential:
    """ResNet-50 up to ``layer{stages}``: ``(B, 3, H, W) -> (B, 256 * 2**(stages-1), H/s, W/s)``.

    s = 4 * 2**(stages - 1) (stride 32 with all four stages, 16 cut after ``layer3``).
    Initialised as torchvision does (Kaiming-normal convs, unit BatchNorm).
    """
    if not 1 <= stages <= 4:
        raise ValueError(f"resnet50: stages must be 1..4, got {stages}")
    layers: list[nn.Module] = [
        nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False),
        nn.BatchNorm2d(64),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
    ]
    inplanes = 64
    for i, (blocks, width) in enumerate(RESNET50_STAGES[:stages]):
        stride = 1 if i == 0 else 2
        stage = [Bottleneck(inplanes, width, stride)]
        inplanes = width * Bottleneck.expansion
        stage += [Bottleneck(inplanes, width) for _ in range(blocks - 1)]
        layers.append(nn.Sequential(*stage))
    net = nn.Sequential(*layers)
    for m in net.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
    net.out_channels = inplanes  # type: ignore[assignment]
    net.stride = 4 * 2 ** (stages - 1)  # type: ignore[assignment]
    return net


class PatchEmbed(nn.Module):
    """Non-overlapping ``patch x patch`` patches -> tokens, ``(B, 3, H, W) -> (B, h*w, C)``."""

    def __init__(self, patch: int = 14, dim: int = 768) -> None:
        super().__init__()
        self.patch = patch
        self.proj = nn.Conv2d(3, dim, patch, stride=patch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class ViTTokens(nn.Module):
    """Unit 0 of the ViT: patch tokens, the class token, interpolated position embeddings.

    Holds DINOv2's ``cls_token``, ``pos_embed`` (a 37 x 37 grid, trained at 518 x 518),
    ``mask_token`` (used only by DINOv2's masked pre-training, kept so its checkpoints
    load strictly) and ``patch_embed``. Inputs must be multiples of the patch size.
    """

    def __init__(self, patch: int = 14, dim: int = 768, grid: int = 37) -> None:
        super().__init__()
        self.patch = patch
        self.patch_embed = PatchEmbed(patch, dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + grid * grid, dim))
        self.mask_token = nn.Parameter(torch.zeros(1, dim))
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)

    def position(self, h: int, w: int) -> torch.Tensor:
        """Position embeddings for an ``h x w`` patch grid, ``(1, 1 + h*w, C)``.

        Bicubic resampling of the trained grid, with DINOv2's scale factors
        ``(n + 0.1) / M`` (its interpolate_offset), so the same grid gives its values.
        """
        # plain ints: the ONNX export traces sizes as tensors, which interpolate's scale
        # factors refuse; each export is for one input size, so constants are right
        h, w = int(h), int(w)
        n = self.pos_embed.shape[1] - 1
        m = math.isqrt(n)
        if h == m and w == m:
            return self.pos_embed
        pos = self.pos_embed.float()
        grid = pos[:, 1:].reshape(1, m, m, -1).permute(0, 3, 1, 2)  # (1, C, M, M)
        grid = F.interpolate(
            grid, scale_factor=((h + 0.1) / m, (w + 0.1) / m), mode="bicubic", antialias=False
        )
        if grid.shape[-2:] != (h, w):  # pragma: no cover - guards the offset trick
            raise RuntimeError(f"position embeddings resampled to {tuple(grid.shape[-2:])}")
        grid = grid.permute(0, 2, 3, 1).reshape(1, h * w, -1)
        return torch.cat([pos[:, :1], grid], dim=1).to(self.pos_embed.dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, height, width = x.shape
        if height % self.patch or width % self.patch:
            raise ValueError(
                f"ViT input must be a multiple of {self.patch} pixels, got {height}x{width}"
            )
        tokens = self.patch_embed(x)  # (B, h*w, C)
        tokens = torch.cat([self.cls_token.expand(b, -1, -1), tokens], dim=1)
        return tokens + self.position(height // self.patch, width // self.patch)


class Attention(nn.Module):
    """Multi-head self-attention with one fused ``qkv`` Linear (DINOv2's ``attn``)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (B, heads, N, C/heads)
        return self.proj(y.transpose(1, 2).reshape(b, n, c))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class LayerScale(nn.Module):
    def __init__(self, dim: int, init: float = 1.0) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Block(nn.Module):
    """Pre-norm transformer block with LayerScale: x + ls1(attn(norm1 x)), + ls2(mlp(norm2 x))."""

    def __init__(self, dim: int = 768, heads: int = 12, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, heads)
        self.ls1 = LayerScale(dim)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.ls2 = LayerScale(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class TokenNorm(nn.Module):
    """DINOv2's final LayerNorm as the last backbone unit (attribute ``norm``)."""

    def __init__(self, dim: int = 768) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(dim, eps=1e-6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x)


#: DINOv2 ViT-B/14: embedding width, depth, heads, patch size.
VIT_B14 = {"dim": 768, "depth": 12, "heads": 12, "patch": 14}


def vit_b14(final_norm: bool = True) -> nn.Sequential:
    """DINOv2 ViT-B/14 as units ``[tokens, block 0..11, (norm)]``: (B, 3, H, W) -> (B, 1+N, C).

    ``final_norm=False`` ends at the last block, as BoQ uses it (it skips DINOv2's norm).
    Linear weights start truncated-normal (std 0.02) as in DINOv2; loading replaces them.
    """
    dim, depth, heads, patch = (VIT_B14[k] for k in ("dim", "depth", "heads", "patch"))
    units: list[nn.Module] = [ViTTokens(patch, dim)]
    units += [Block(dim, heads) for _ in range(depth)]
    if final_norm:
        units.append(TokenNorm(dim))
    net = nn.Sequential(*units)
    for m in net.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)
    net.out_channels = dim  # type: ignore[assignment]
    net.patch = patch  # type: ignore[assignment]
    return net
