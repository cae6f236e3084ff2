"""Distance-based triplet losses of the paper's Table 1: TL, LE, LT, SH and BH.

``D_ap``, ``D_an``, ``D_pn`` are the Euclidean distances within the i-th triplet,
``[x]+ = max(0, x)`` and N the batch size. Each loss is a typed function (checks its
input, returns a scalar) and an ``nn.Module`` wrapping it, whose defaults are the
paper's best coarse-stage parameters (Table 4).
"""

from __future__ import annotations

import torch
from torch import Tensor

from vprbench.losses.base import TripletLoss, check_param, check_triplets, pairwise_distance


def triplet_margin(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float) -> Tensor:
    """Functional :class:`TripletMargin`: ``mean_i [D_ap - D_an + m]+``."""
    check_triplets(anchor, positive, negative)
    check_param("triplet_margin", "margin", margin, 0.0)
    d_ap = pairwise_distance(anchor, positive)  # (N,)
    d_an = pairwise_distance(anchor, negative)  # (N,)
    return torch.relu(d_ap - d_an + margin).mean()


def lifted_embedding(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float) -> Tensor:
    """Functional :class:`LiftedEmbedding`: ``mean_i [D_ap + ln(e^(m-D_an) + e^(m-D_pn))]+``."""
    check_triplets(anchor, positive, negative)
    check_param("lifted_embedding", "margin", margin, 0.0)
    d_ap = pairwise_distance(anchor, positive)  # (N,)
    d_an = pairwise_distance(anchor, negative)  # (N,)
    d_pn = pairwise_distance(positive, negative)  # (N,)
    return torch.relu(d_ap + torch.logaddexp(margin - d_an, margin - d_pn)).mean()


def lazy_triplet(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float) -> Tensor:
    """Functional :class:`LazyTriplet`: ``[max_i (D_ap - D_an + m)]+``."""
    check_triplets(anchor, positive, negative)
    check_param("lazy_triplet", "margin", margin, 0.0)
    d_ap = pairwise_distance(anchor, positive)  # (N,)
    d_an = pairwise_distance(anchor, negative)  # (N,)
    return torch.relu((d_ap - d_an + margin).max())


def semi_hard(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float) -> Tensor:
    """Functional :class:`SemiHard`: ``mean_i [D_ap - min_j D_an^j + m]+``."""
    check_triplets(anchor, positive, negative)
    check_param("semi_hard", "margin", margin, 0.0)
    d_ap = pairwise_distance(anchor, positive)  # (N,)
    d_an = pairwise_distance(anchor, negative)  # (N,)
    return torch.relu(d_ap - d_an.min() + margin).mean()


def batch_hard(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float) -> Tensor:
    """Functional :class:`BatchHard`: ``[max_i D_ap - min_i D_an + m]+``."""
    check_triplets(anchor, positive, negative)
    check_param("batch_hard", "margin", margin, 0.0)
    d_ap = pairwise_distance(anchor, positive)  # (N,)
    d_an = pairwise_distance(anchor, negative)  # (N,)
    return torch.relu(d_ap.max() - d_an.min() + margin)


class TripletMargin(TripletLoss):
    r"""Triplet Margin (TL): mean_i [D_ap - D_an + m]+, the mean hinge over the batch.

    .. math:: L = \frac{1}{N} \sum_i [D_{ap}^i - D_{an}^i + m]_+

    Reference: Schroff et al., "FaceNet", CVPR 2015; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)  # (1, 3) each, every distance sqrt(2)
        >>> TripletMargin(margin=1.0)(a, p, n).item()
        1.0
    """

    name = "TL"
    function = staticmethod(triplet_margin)

    def __init__(self, margin: float = 1.0) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)


class LiftedEmbedding(TripletLoss):
    r"""Lifted Embedding (LE): mean_i [D_ap + ln(e^(m - D_an) + e^(m - D_pn))]+.

    .. math:: L = \frac{1}{N} \sum_i [D_{ap}^i + \ln(e^{m - D_{an}^i} + e^{m - D_{pn}^i})]_+

    The log-sum-exp is evaluated stably (``torch.logaddexp``). The bracket is at least
    ``D_ap + m + ln 2 - max(D_an, D_pn)``, so a triplet adds zero only when its negative
    is far from both anchor and positive; with unit-norm descriptors (distances <= 2)
    that is possible only for ``m < 2 - ln 2 ~ 1.31``.

    Reference: Hermans et al., "In Defense of the Triplet Loss for Person
    Re-Identification", 2017; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)  # sqrt(2) + 0.25 + ln 2 - sqrt(2)
        >>> round(LiftedEmbedding(margin=0.25)(a, p, n).item(), 4)
        0.9431
    """

    name = "LE"
    function = staticmethod(lifted_embedding)

    def __init__(self, margin: float = 0.25) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)


class LazyTriplet(TripletLoss):
    r"""Lazy Triplet (LT): [max_i (D_ap - D_an + m)]+, the hinge of the worst triplet.

    .. math:: L = [\max_i (D_{ap}^i - D_{an}^i + m)]_+

    Reference: Uy and Lee, "PointNetVLAD", CVPR 2018; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)
        >>> LazyTriplet(margin=0.5)(a, p, n).item()
        0.5
    """

    name = "LT"
    function = staticmethod(lazy_triplet)

    def __init__(self, margin: float = 0.5) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)


class SemiHard(TripletLoss):
    r"""Semi Hard (SH): mean_i [D_ap - min_j D_an^j + m]+, against the closest negative.

    .. math:: L = \frac{1}{N} \sum_i [D_{ap}^i - \min_j D_{an}^j + m]_+

    As the table writes it: the ReLU acts per triplet and the minimum runs over all
    anchor-negative distances of the batch (there is no semi-hard mining step).

    Reference: Schroff et al., "FaceNet", CVPR 2015; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)
        >>> SemiHard(margin=0.75)(a, p, n).item()
        0.75
    """

    name = "SH"
    function = staticmethod(semi_hard)

    def __init__(self, margin: float = 0.75) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)


class BatchHard(TripletLoss):
    r"""Batch Hard (BH): [max_i D_ap - min_i D_an + m]+, hardest positive and negative.

    .. math:: L = [\max_i D_{ap}^i - \min_i D_{an}^i + m]_+

    Reference: Hermans et al., "In Defense of the Triplet Loss for Person
    Re-Identification", 2017; the paper's Table 1.

        >>> a, p, n = torch.eye(3).split(1)
        >>> BatchHard(margin=1.0)(a, p, n).item()
        1.0
    """

    name = "BH"
    function = staticmethod(batch_hard)

    def __init__(self, margin: float = 1.0) -> None:
        super().__init__()
        self.margin = self._check("margin", margin, 0.0)
