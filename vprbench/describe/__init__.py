"""Describe: images -> global descriptors, one unit-norm float32 row per image.

Built-in describers (``DESCRIBERS`` names):

- ``raw``: downsampled, mean-centred grayscale image
- ``hog``: global histogram of oriented gradients
- ``fourier``: rotation-invariant Fourier signature of a panorama
- ``efficientnet-lite0``: ImageNet EfficientNet-Lite0 + GeM (imports torch on first use)
- ``eigenplaces-vgg16``: EigenPlaces VGG16 + GeM + Linear; needs conf ``weights`` (a local file)
- the model zoo (:mod:`vprbench.describe.zoo`; each needs conf ``weights``, a local file of
  its official release): ``cosplace``, ``eigenplaces`` (ResNet-50 + GeM + FC), ``mixvpr``
  (ResNet-50 + MixVPR), ``salad``, ``boq`` (DINOv2 ViT-B/14 + SALAD / BoQ), ``netvlad``
  (VGG16 + NetVLAD), and ``torchhub`` (any model of a local ``torch.hub`` directory)

Your own describer is a :class:`Describer` (or, to fine-tune it,
:class:`TrainableDescriber`) subclass named by ``"mypkg.mod:MyDescriber"``; the contract
is in :mod:`vprbench.describe.base`.

    >>> import numpy as np
    >>> d = build_describer("raw", {"size": [8, 32]})
    >>> describe_images(d, np.zeros((3, 64, 256, 3), np.uint8)).shape
    (3, 256)
"""

from __future__ import annotations

from typing import Any

from vprbench.describe.base import (
    Describer,
    TrainableDescriber,
    check_images,
    describe_images,
    l2_normalize,
)
from vprbench.describe.fourier import Fourier
from vprbench.describe.hog import HOG
from vprbench.describe.raw import Raw
from vprbench.errors import VPRBenchError
from vprbench.registry import Registry

__all__ = [
    "DESCRIBERS",
    "Describer",
    "TrainableDescriber",
    "build_describer",
    "check_images",
    "describe_images",
    "l2_normalize",
]

DESCRIBERS: Registry[type[Describer]] = Registry(
    "describer",
    expect=lambda obj: isinstance(obj, type) and issubclass(obj, Describer),
    expected="a subclass of vprbench.describe.Describer (subclass it and implement dim and "
    "_describe)",
)
DESCRIBERS.register("raw", Raw)
DESCRIBERS.register("hog", HOG)
DESCRIBERS.register("fourier", Fourier)
DESCRIBERS.register("efficientnet-lite0", "vprbench.describe.efficientnet:EfficientNetLite0")
DESCRIBERS.register("eigenplaces-vgg16", "vprbench.describe.vgg16:EigenPlacesVGG16")
# The model zoo (vprbench.describe.zoo): weights only from local files the user names.
for _name, _cls in (("cosplace", "CosPlace"), ("eigenplaces", "EigenPlaces"),
                    ("mixvpr", "MixVPR"), ("salad", "SALAD"), ("boq", "BoQ"),
                    ("netvlad", "NetVLAD"), ("torchhub", "TorchHub")):  # fmt: skip
    DESCRIBERS.register(_name, f"vprbench.describe.zoo:{_cls}")


def build_describer(
    name_or_ref: str, conf: dict[str, Any] | None = None, device: str = "auto"
) -> Describer:
    """Instantiate a registered describer, or a ``"module:attr"`` Describer subclass."""
    cls = DESCRIBERS.get(name_or_ref)
    if not (isinstance(cls, type) and issubclass(cls, Describer)):
        raise VPRBenchError(
            f"describer '{name_or_ref}' resolved to {cls!r}, which is not a subclass of "
            "vprbench.describe.Describer (subclass it and implement dim and _describe)"
        )
    return cls(conf, device=device)
