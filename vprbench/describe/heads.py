"""Aggregation heads of the model zoo: backbone features -> one global descriptor.

Each head is the ``aggregation`` module of a zoo network, with the attribute names of
its official release (so ``aggregation.<name>`` maps one to one onto the checkpoint's
``aggregator.<name>``, ``pool.<name>``, ...):

| head          | input                        | output              | paper                    |
|:--------------|:-----------------------------|:--------------------|:-------------------------|
| :func:`gem_fc`| (B, C, h, w)                 | fc_dim              | CosPlace, EigenPlaces    |
| MixVPRHead    | (B, 1024, h, w), h * w = 400 | 1024 * 4 = 4096     | Ali-bey et al., WACV 2023|
| SALADHead     | ViT tokens (B, 1 + N, 768)   | 64 * 128 + 256      | Izquierdo, CVPR 2024     |
| BoQHead       | ViT tokens (B, 1 + h*w, 768) | 384 * 32 = 12288    | Ali-bey et al., CVPR 2024|
| NetVLADHead   | (B, 512, h, w)               | 64 * 512 (or PCA)   | Arandjelovic, CVPR 2016  |

Every head returns unit-norm rows ``(B, D)``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vprbench.describe.layers import GeM, L2Norm


def gem_fc(channels: int, fc_dim: int, p: float = 3.0) -> nn.Sequential:
    """L2Norm (channels) -> GeM -> Flatten -> Linear(channels, fc_dim) -> L2Norm.

    CosPlace's and EigenPlaces' ``aggregation`` (``aggregation.1.p``,
    ``aggregation.3.weight``), the same head as :class:`~vprbench.describe.vgg16.EigenPlacesNet`.
    """
    return nn.Sequential(
        L2Norm(dim=1), GeM(p), nn.Flatten(), nn.Linear(channels, fc_dim), L2Norm(dim=1)
    )


class FeatureMixer(nn.Module):
    """x + MLP(LayerNorm(x)) over the flattened spatial axis (MixVPR's ``mix.<i>.mix``)."""

    def __init__(self, hw: int, mlp_ratio: float = 1.0) -> None:
        super().__init__()
        hidden = int(hw * mlp_ratio)
        self.mix = nn.Sequential(
            nn.LayerNorm(hw), nn.Linear(hw, hidden), nn.ReLU(), nn.Linear(hidden, hw)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.mix(x)


class MixVPRHead(nn.Module):
    """MixVPR: feature mixers over the h*w axis, then channel and row projections.

    x (B, C, h, w) -> (B, C, hw) -> depth x mixer -> (B, hw, C) . W_c^T -> (B, C', hw)
    . W_r^T -> (B, C', rows) -> flatten, L2. The released 4096-d model: C = 1024 (ResNet-50
    cut after layer3), hw = 20 * 20 (320 x 320 input), C' = 1024, rows = 4, depth 4.
    """

    def __init__(
        self,
        channels: int = 1024,
        hw: int = 400,
        out_channels: int = 1024,
        depth: int = 4,
        rows: int = 4,
        mlp_ratio: float = 1.0,
    ) -> None:
        super().__init__()
        self.hw = hw
        self.mix = nn.Sequential(*[FeatureMixer(hw, mlp_ratio) for _ in range(depth)])
        self.channel_proj = nn.Linear(channels, out_channels)
        self.row_proj = nn.Linear(hw, rows)  # with a bias, as the release's weights have

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.flatten(2)  # (B, C, hw)
        if x.shape[-1] != self.hw:
            raise ValueError(
                f"MixVPR needs a feature map of {self.hw} cells, got {x.shape[-1]} "
                "(input size / 16 must multiply to it)"
            )
        x = self.mix(x)
        x = self.channel_proj(x.transpose(1, 2)).transpose(1, 2)  # (B, C', hw)
        x = self.row_proj(x)  # (B, C', rows)
        return F.normalize(x.flatten(1), dim=-1)


def log_optimal_transport(scores: torch.Tensor, dustbin: torch.Tensor, iters: int) -> torch.Tensor:
    """Log assignment of m clusters (+ a dustbin row) to n tokens by Sinkhorn iterations.

    scores (B, m, n) -> log P (B, m + 1, n) + log(m + n). Row marginals 1/(m+n) per cluster
    and (n - m)/(m+n) for the dustbin, column marginals 1/(m+n) per token (Sarlin et al.,
    "SuperGlue", CVPR 2020, as SALAD uses it); needs n > m.
    """
    b, m, n = scores.shape
    couplings = torch.cat([scores, dustbin.expand(b, 1, n)], dim=1)  # (B, m+1, n)
    norm = -math.log(m + n)
    log_mu = torch.full((m + 1,), norm, dtype=scores.dtype, device=scores.device)
    log_mu[-1] = math.log(n - m) + norm
    log_nu = torch.full((n,), norm, dtype=scores.dtype, device=scores.device)
    u = torch.zeros(b, m + 1, dtype=scores.dtype, device=scores.device)
    v = torch.zeros(b, n, dtype=scores.dtype, device=scores.device)
    for _ in range(iters):
        u = log_mu - torch.logsumexp(couplings + v[:, None, :], dim=2)
        v = log_nu - torch.logsumexp(couplings + u[:, :, None], dim=1)
    return couplings + u[:, :, None] + v[:, None, :] - norm


class SALADHead(nn.Module):
    """SALAD: optimal-transport soft assignment of ViT tokens to clusters, plus a global token.

    f_i = MLP_f(t_i) (l = 128), S = MLP_s(t_i) (m = 64 clusters), g = MLP_g(t_cls) (256);
    P = Sinkhorn(S, dustbin) without the dustbin row; V_jk = sum_i P_ji f_ik, each cluster
    L2-normalised; d = L2([L2(g), V flattened]) of 64 * 128 + 256 = 8448 dims.
    Tokens are the ViT's after its final norm (``(B, 1 + N, C)``, N > m).
    """

    def __init__(
        self,
        channels: int = 768,
        clusters: int = 64,
        cluster_dim: int = 128,
        token_dim: int = 256,
        dropout: float = 0.3,
    ) -> None:
        super().__init__()
        self.clusters, self.cluster_dim = clusters, cluster_dim
        drop = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.token_features = nn.Sequential(
            nn.Linear(channels, 512), nn.ReLU(), nn.Linear(512, token_dim)
        )
        self.cluster_features = nn.Sequential(
            nn.Conv2d(channels, 512, 1), drop, nn.ReLU(), nn.Conv2d(512, cluster_dim, 1)
        )
        self.score = nn.Sequential(
            nn.Conv2d(channels, 512, 1), drop, nn.ReLU(), nn.Conv2d(512, clusters, 1)
        )
        self.dust_bin = nn.Parameter(torch.tensor(1.0))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        t = tokens[:, 0]  # (B, C)
        x = tokens[:, 1:].transpose(1, 2).unsqueeze(-1)  # (B, C, N, 1): 1x1 convs see tokens
        if x.shape[2] <= self.clusters:
            raise ValueError(
                f"SALAD needs more than {self.clusters} patch tokens, got {x.shape[2]} "
                "(use a larger input size)"
            )
        f = self.cluster_features(x).flatten(2)  # (B, l, N)
        p = self.score(x).flatten(2)  # (B, m, N)
        p = log_optimal_transport(p, self.dust_bin, 3).exp()[:, :-1]  # (B, m, N)
        v = torch.einsum("bln,bmn->blm", f, p)  # (B, l, m)
        v = F.normalize(v, dim=1).flatten(1)  # (B, l * m), l-major as released
        g = F.normalize(self.token_features(t), dim=-1)
        return F.normalize(torch.cat([g, v], dim=-1), dim=-1)


class BoQBlock(nn.Module):
    """One Bag-of-Queries layer: encode tokens, let learned queries cross-attend to them."""

    def __init__(self, dim: int, queries: int, heads: int) -> None:
        super().__init__()
        self.encoder = nn.TransformerEncoderLayer(
            dim, heads, dim_feedforward=4 * dim, dropout=0.0, batch_first=True
        )
        self.queries = nn.Parameter(torch.randn(1, queries, dim))
        self.self_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm_q = nn.LayerNorm(dim)
        self.cross_attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm_out = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.encoder(x)
        q = self.queries.expand(x.shape[0], -1, -1)
        q = self.norm_q(q + self.self_attn(q, q, q, need_weights=False)[0])
        out = self.norm_out(self.cross_attn(q, x, x, need_weights=False)[0])
        return x, out  # (B, N, C), (B, queries, C)


class BoQHead(nn.Module):
    """BoQ: 3x3 conv projection, then Bag-of-Queries layers; their outputs mixed by ``fc``.

    tokens (B, 1 + h*w, C) -> patch map (B, C, h, w) -> proj_c (B, C', h, w) -> LayerNorm
    -> layers, each giving (B, q, C') -> concatenated (B, L*q, C') -> fc over L*q ->
    (B, C', row_dim) -> flatten, L2. Released DINOv2 model: C' = 384, q = 64, L = 2,
    row_dim = 32 (12288 dims), on the ViT's last block without its final norm.
    """

    def __init__(
        self,
        channels: int = 768,
        grid: tuple[int, int] = (16, 16),
        proj_channels: int = 384,
        queries: int = 64,
        layers: int = 2,
        row_dim: int = 32,
    ) -> None:
        super().__init__()
        self.grid = grid
        self.proj_c = nn.Conv2d(channels, proj_channels, kernel_size=3, padding=1)
        self.norm_input = nn.LayerNorm(proj_channels)
        heads = proj_channels // 64
        self.boqs = nn.ModuleList([BoQBlock(proj_channels, queries, heads) for _ in range(layers)])
        self.fc = nn.Linear(layers * queries, row_dim)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        b, n, c = tokens.shape
        h, w = self.grid
        if n - 1 != h * w:
            raise ValueError(f"BoQ was built for a {h}x{w} patch grid, got {n - 1} patch tokens")
        x = tokens[:, 1:].transpose(1, 2).reshape(b, c, h, w)
        x = self.norm_input(self.proj_c(x).flatten(2).transpose(1, 2))  # (B, hw, C')
        outs = []
        for block in self.boqs:
            x, out = block(x)
            outs.append(out)
        out = self.fc(torch.cat(outs, dim=1).transpose(1, 2))  # (B, C', row_dim)
        return F.normalize(out.flatten(1), dim=-1)


class NetVLADHead(nn.Module):
    """NetVLAD with optional whitening PCA: residuals to K centroids, soft-assigned.

    x_i (C) L2-normalised per location; a_ki = softmax_k(w_k . x_i) (1x1 conv, no bias);
    V_k = sum_i a_ki (x_i - c_k), each V_k L2-normalised (intra-normalisation), then all
    of V: K * C dims (64 * 512 = 32768 for VGG16). ``whiten_dim``: a 1x1 conv of the
    flattened V to that many dims and L2 (Patch-NetVLAD's ``WPCA``).
    """

    def __init__(
        self, channels: int = 512, clusters: int = 64, whiten_dim: int | None = None
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, clusters, 1, bias=False)
        self.centroids = nn.Parameter(torch.rand(clusters, channels))
        self.whiten = None if whiten_dim is None else nn.Conv2d(clusters * channels, whiten_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.normalize(x, dim=1)  # (B, C, h, w)
        a = self.conv(x).flatten(2).softmax(dim=1)  # (B, K, hw)
        x = x.flatten(2)  # (B, C, hw)
        vlad = torch.einsum("bkn,bcn->bkc", a, x) - a.sum(-1, keepdim=True) * self.centroids
        vlad = F.normalize(F.normalize(vlad, dim=2).flatten(1), dim=1)  # (B, K * C)
        if self.whiten is not None:
            vlad = F.normalize(self.whiten(vlad[:, :, None, None]).flatten(1), dim=1)
        return vlad
