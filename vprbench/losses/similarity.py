"""Similarity-based losses of the paper's Table 1: Circle (CL) and Angular (AL).

Both are a log of one plus a sum of exponentials, ``ln(1 + sum_k e^(z_k))``, evaluated
as ``logsumexp([0, z_1, ..., z_K])`` so large logits do not overflow.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from vprbench.losses.base import TripletLoss, check_param, check_triplets


def _log1p_sum_exp(logits: Tensor) -> Tensor:
    """``ln(1 + sum_k e^(logits_k))`` of a 1-D tensor, stably."""
    return torch.logsumexp(torch.cat([logits.new_zeros(1), logits]), dim=0)


def circle(
    anchor: Tensor, positive: Tensor, negative: Tensor, margin: float, gamma: float
) -> Tensor:
    """Functional :class:`Circle`: ``ln(1 + sum_j e^(g a_n s_n) + sum_i e^(-g a_p s_p))``."""
    check_triplets(anchor, positive, negative)
    check_param("circle", "margin", margin, 0.0)
    check_param("circle", "gamma", gamma, 0.0, open_low=True)
    s_p = F.cosine_similarity(anchor, positive, dim=1)  # (N,)
    s_n = F.cosine_similarity(anchor, negative, dim=1)  # (N,)
    alpha_p = torch.relu((1.0 - margin) - s_p)  # O_p = 1 - m
    alpha_n = torch.relu(s_n - margin)  # O_n = m
    logits = torch.cat([gamma * alpha_n * s_n, -gamma * alpha_p * s_p])  # (2N,)
    return _log1p_sum_exp(logits)


def angular(anchor: Tensor, positive: Tensor, negative: Tensor, alpha: float) -> Tensor:
    """Functional :class:`Angular`: ``ln(1 + sum_i e^(f_i))``, ``alpha`` in degrees."""
    check_triplets(anchor, positive, negative)
    check_param("angular", "alpha", alpha, 0.0, 90.0, open_low=True)
    tan2 = math.tan(math.radians(alpha)) ** 2
    ap_n = ((anchor + positive) * negative).sum(dim=1)  # (N,) (x_a + x_p)^T x_n
    a_p = (anchor * positive).sum(dim=1)  # (N,) x_a^T x_p
    f = 4.0 * tan2 * ap_n - 2.0 * (1.0 + tan2) * a_p  # (N,)
    return _log1p_sum_exp(f)


class Circle(TripletLoss):
    r"""Circle (CL): ln(1 + sum_j e^(g a_n s_n) + sum_i e^(-g a_p s_p)), O_p = 1-m, O_n = m.

    .. math::
        L = \ln\big(1 + \sum_j e^{\gamma a_n^j s_n^j} + \sum_i e^{-\gamma a_p^i s_p^i}\big),
        \quad a_p = [O_p - s_p]_+,\ a_n = [s_n - O_n]_+,\ O_p = 1 - m,\ O_n = m

    ``s_p``, ``s_n`` are the anchor-positive and anchor-negative cosine similarities.
    As the table writes it: the two sums are added, and the weights ``a_p``, ``a_n``
    stay in the graph (common implementations of Sun et al. stop their gradient).
    The loss is never zero: it is ``ln(1 + 2N)`` when every weight vanishes.

    Reference: Sun et al., "Circle Loss", CVPR 2020; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)  # s_p = s_n = 0: ln(1 + e^0 + e^0)
        >>> round(Circle(margin=0.75, gamma=1.0)(a, p, n).item(), 4)
        1.0986
    """

    name = "CL"
    function = staticmethod(circle)

    def __init__(self, margin: float = 0.75, gamma: float = 1.0) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)
        self.gamma = self._check("gamma", gamma, 0.0, open_low=True)


class Angular(TripletLoss):
    r"""Angular (AL): ln(1 + sum_i e^(f_i)), f_i = 4 t (x_a + x_p).x_n - 2 (1 + t) x_a.x_p.

    .. math::
        L = \ln\big(1 + \sum_i e^{f_i}\big),\quad
        f_i = 4 \tan^2\alpha\, (x_a^i + x_p^i)^T x_n^i - 2 (1 + \tan^2\alpha)\, (x_a^i)^T x_p^i

    ``t = tan^2(alpha)``, ``alpha`` in degrees (0 < alpha < 90).

    Reference: Wang et al., "Deep Metric Learning with Angular Loss", ICCV 2017; the
    paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)  # every dot product 0: f = 0, ln(1 + 1)
        >>> round(Angular(alpha=25.0)(a, p, n).item(), 4)
        0.6931
    """

    name = "AL"
    function = staticmethod(angular)

    def __init__(self, alpha: float = 25.0) -> None:
        super().__init__()
        self.alpha = self._check("alpha", alpha, 0.0, 90.0, open_low=True)
