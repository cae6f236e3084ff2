"""Frozen-prefix caching: the frozen units' output for every image, computed once.

Frozen-prefix caching (``cache_frozen=True``, with ``freeze=k > 0``): frozen units are
in eval mode and get no gradient, so the first ``k`` units are a fixed function of the
image, yet they cost most of a step (on 2 CPU cores EfficientNet-Lite0 at 64x256 trains
~14 triplets/s at ``freeze=12``, ~32 at ``freeze=17``). With the option
:func:`~vprbench.train.train` runs the prefix once per image the triplets use
(:func:`fill_cache`: no grad, ``3 * batch_size`` images at a time, on the device), keeps
the outputs on the device, and each step runs only the rest
(:func:`~vprbench.describe.freezing.split_frozen`) on them. Loss, gradients and RNG
draws (dropout, drop connect) are those of the uncached run: the weights agree up to
float rounding, since a convolution may round differently in another batch (in float32
~1e-6 after a few steps; ``bn="train"`` on tiny feature maps amplifies it, in float64
the runs agree to ~1e-14).

The cache takes ``n_images * C * h * w * 4`` bytes (float32): ``n_images`` distinct
indices in the triplets, ``(C, h, w)`` the prefix's output for one ``H x W`` image:

| model, freeze                           | (C, h, w)        | per image at 64x256 |
|:----------------------------------------|:-----------------|--------------------:|
| EfficientNet-Lite0, 12 (blocks 0..10)   | 112, H/16, W/16  |             28.7 kB |
| EfficientNet-Lite0, 17 (blocks 0..15)   | 320, H/32, W/32  |             20.5 kB |
| EfficientNet-Lite0, 18 (and the head)   | 1280, H/32, W/32 |             81.9 kB |
| EigenPlaces VGG16, 10 (conv blocks 1-2) | 128, H/4, W/4    |              524 kB |
| EigenPlaces VGG16, 24 (conv blocks 1-4) | 512, H/16, W/16  |              131 kB |

so 1000 images at 64x256 and EfficientNet ``freeze=12`` take ~29 MB; 128x512 takes 4x
as much. Each call rebuilds the cache (a resumed run from the checkpoint's weights); it
is never written to disk.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from vprbench.data.lazy import LazyImages
from vprbench.describe.freezing import Stage
from vprbench.errors import VPRBenchError
from vprbench.train.checkpoint import rng_state, set_rng_state

__all__ = ["fill_cache"]


def fill_cache(
    model: nn.Module,
    split: tuple[Stage, Stage],
    images: np.ndarray | LazyImages,
    triplets: np.ndarray,
    preprocess: Callable[[np.ndarray], torch.Tensor],
    device: torch.device,
    chunk: int,
    progress: bool,
) -> tuple[torch.Tensor, np.ndarray]:
    """The prefix's output for each image the triplets use ``(n, C, h, w)``, and image -> row.

    Every used image, not only those of the steps left after a resume, so a resumed run
    trains on the same cache, bit for bit. ``chunk`` images at a time: a training step
    already fits that many through the whole network with gradients. The model is left
    in eval mode; the RNG state is restored, so the steps draw what uncached ones would.
    """
    prefix, rest = split
    used = np.unique(triplets)
    rows = np.full(len(images), -1, np.int64)
    rows[used] = np.arange(len(used))
    rng = rng_state(device)
    model.eval()
    cache: torch.Tensor | None = None
    bar = tqdm(total=len(used), unit="image", desc="cache frozen", disable=not progress)
    with torch.no_grad(), bar:
        for i in range(0, len(used), chunk):
            x = preprocess(images[used[i : i + chunk]]).to(device)  # (c, 3, H, W)
            out = prefix(x)  # (c, C, h, w)
            if cache is None:
                _check_split(model, rest, x[:2], out[:2].clone())  # rest may work in place
                cache = torch.empty((len(used), *out.shape[1:]), dtype=out.dtype, device=device)
            cache[i : i + len(out)] = out
            bar.update(len(out))
    set_rng_state(rng, device)
    assert cache is not None  # triplets are never empty
    return cache, rows


def _check_split(model: nn.Module, rest: Stage, x: torch.Tensor, features: torch.Tensor) -> None:
    """Raise unless ``rest(features) == model(x)`` in eval mode, ``features = prefix(x)``.

    A model with the right layout but another forward (say, an extra step between the
    backbone and the aggregation) would otherwise silently train a different network.
    """
    want, got = model(x), rest(features)
    same = (
        isinstance(want, torch.Tensor)
        and isinstance(got, torch.Tensor)
        and want.shape == got.shape
        and torch.allclose(got, want, rtol=1e-3, atol=1e-4 * max(1.0, float(want.abs().max())))
    )
    if not same:
        raise VPRBenchError(
            f"train: cache_frozen: {type(model).__name__}'s output differs from its frozen "
            "prefix followed by the rest (its forward is not the composition split_frozen "
            "assumes); train it with cache_frozen=False"
        )
