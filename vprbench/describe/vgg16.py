"""EigenPlaces VGG16 describer: the paper's backbone, for users who bring the weights.

The paper fine-tunes EigenPlaces (Berton et al., ICCV 2023) with a VGG16 trunk. Its
weights cannot ship with vprbench and torchvision is not a dependency, so the network is
built here by hand with the module layout of the public ``GeoLocalizationNet``: a user's
EigenPlaces checkpoint (``backbone.<i>``, ``aggregation.<i>``) loads as it is, and so
does a torchvision ImageNet VGG16 state dict (``features.<i>``; the classifier is
ignored and the Linear keeps a fixed random orthogonal init until fine-tuned).

Freezing (``vprbench.train.train(..., freeze=k)``) counts the 29 children of
``model.backbone``, VGG16 ``features[:-2]`` in forward order (conv, ReLU and MaxPool
layers; only the convs have weights), so ``freeze=k`` freezes backbone layers
``0..k-1`` and a conv at backbone index ``i`` is frozen iff ``k > i``:

| freeze=k | frozen convs          | trained                                    |
|---------:|:----------------------|:-------------------------------------------|
| 0        | none (the paper)      | conv1_1 .. conv5_3, GeM p, Linear          |
| 5        | conv1_1, conv1_2      | conv2_1 .. conv5_3, GeM p, Linear          |
| 10       | blocks conv1, conv2   | conv3_1 .. conv5_3, GeM p, Linear          |
| 17       | blocks conv1 .. conv3 | conv4_1 .. conv5_3, GeM p, Linear          |
| 24       | blocks conv1 .. conv4 | conv5_1 .. conv5_3, GeM p, Linear (1)      |
| 29       | the whole backbone    | GeM p, Linear                              |

(1) EigenPlaces' own training setting (it freezes ``layers[:-5]``).

``FREEZE_THROUGH_BLOCK[b]`` is the ``k`` that freezes blocks 1..b. Importing this module
imports torch; the describer registry names it lazily.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
from torch import nn

from vprbench.describe.base import TrainableDescriber
from vprbench.describe.efficientnet_net import _mismatch
from vprbench.describe.layers import GeM, L2Norm
from vprbench.describe.state_dict import read_state_dict
from vprbench.describe.weights import weights_file_inputs
from vprbench.device import resolve_device
from vprbench.errors import VPRBenchError

#: VGG16 ``features`` (configuration "D" of Simonyan & Zisserman): conv widths, "M" = MaxPool.
VGG16_CFG: tuple[int | str, ...] = (
    64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M",
)  # fmt: skip
#: EigenPlaces drops the last ReLU and MaxPool: the backbone ends at conv5_3 (512 channels).
DROP_LAST = 2
CHANNELS = 512


def _layer_names() -> list[str]:
    names, block, conv = [], 1, 1
    for v in VGG16_CFG:
        if v == "M":
            names.append(f"pool{block}")
            block, conv = block + 1, 1
        else:
            names += [f"conv{block}_{conv}", f"relu{block}_{conv}"]
            conv += 1
    return names[:-DROP_LAST]


#: Name of each backbone index (``"conv1_1"``, ``"relu1_1"``, ..., ``"pool4"``, ``"conv5_3"``).
LAYER_NAMES: tuple[str, ...] = tuple(_layer_names())
#: Backbone indices of the 13 convs (the only layers with weights).
CONV_INDICES: tuple[int, ...] = tuple(i for i, n in enumerate(LAYER_NAMES) if n.startswith("conv"))
#: ``freeze=FREEZE_THROUGH_BLOCK[b]`` freezes conv blocks 1..b (b = 5: the whole backbone).
FREEZE_THROUGH_BLOCK: dict[int, int] = {
    **{b: LAYER_NAMES.index(f"pool{b}") + 1 for b in range(1, 5)},
    5: len(LAYER_NAMES),
}
#: (mean, std) per RGB channel in 0..255 units; EigenPlaces and torchvision use ImageNet's.
NORMALIZATIONS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "imagenet": ((123.675, 116.28, 103.53), (58.395, 57.12, 57.375)),
}


def vgg16_backbone(device: str | torch.device | None = None) -> nn.Sequential:
    """VGG16 ``features[:-2]`` with torchvision's indices, randomly initialised.

    ``device="meta"`` builds the layers without memory or init (see ``EigenPlacesNet``).
    """
    layers: list[nn.Module] = []
    channels = 3
    for v in VGG16_CFG:
        if v == "M":
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            conv = nn.Conv2d(channels, int(v), kernel_size=3, padding=1, device=device)
            layers += [conv, nn.ReLU(inplace=True)]
            channels = int(v)
    return nn.Sequential(*layers[:-DROP_LAST])


class EigenPlacesNet(nn.Module):
    """VGG16 conv5_3 -> L2Norm (channels) -> GeM -> Flatten -> Linear -> L2Norm, ``(B, D)``.

    Attribute names and ``aggregation`` indices are those of EigenPlaces'
    ``GeoLocalizationNet`` (``aggregation.1.p``, ``aggregation.3.weight``), so its state
    dicts load without renaming. ``init=False`` leaves the convs and the Linear as
    uninitialised memory (GeM ``p`` is set), for callers that load them next, as the
    describer does: random init of 15M weights and the QR of the projection cost ~0.5 s
    a build, and the global torch RNG stays untouched.
    """

    def __init__(self, fc_dim: int = 512, p: float = 3.0, init: bool = True) -> None:
        super().__init__()
        device = None if init else "meta"
        self.backbone = vgg16_backbone(device=device)
        proj = nn.Linear(CHANNELS, fc_dim, device=device)
        if not init:
            self.backbone.to_empty(device="cpu")
            proj.to_empty(device="cpu")
        self.aggregation = nn.Sequential(L2Norm(dim=1), GeM(p), nn.Flatten(), proj, L2Norm(dim=1))
        self.dim = fc_dim
        if init:
            self.reset_projection()

    def reset_projection(self) -> None:
        """Set the Linear to the fixed seed-0 random orthogonal matrix, zero bias.

        Untrained until fine-tuned (a torchvision VGG16 has no such layer): an orthogonal
        projection roughly preserves cosine similarities, and the fixed seed keeps the
        fingerprint stable, as in the EfficientNet describer.
        """
        proj = self.aggregation[3]
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            nn.init.orthogonal_(proj.weight, generator=gen)
            nn.init.zeros_(proj.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.backbone(x)  # (B, 3, H, W) -> (B, 512, H/16, W/16)
        return self.aggregation(x)  # (B, D)


def _shapes(module: nn.Module, prefix: str = "") -> dict[str, tuple[int, ...]]:
    return {prefix + k: tuple(v.shape) for k, v in module.state_dict().items()}


def load_weights(model: EigenPlacesNet, path: Path) -> str:
    """Load ``path`` into ``model`` with a strict key and shape check; return its layout.

    ``"eigenplaces"``: a ``GeoLocalizationNet`` / :class:`EigenPlacesNet` state dict
    (everything loads, including GeM ``p`` and the Linear). ``"torchvision"``: an
    ImageNet VGG16 state dict (``features.<i>``; ``classifier.*`` ignored): the backbone
    loads and the Linear is reset (:meth:`EigenPlacesNet.reset_projection`). Wrappers
    (``{"state_dict": ...}``, ``{"model_state_dict": ...}``) and DataParallel's
    ``module.`` prefix are removed first.
    """
    state = read_state_dict(path)
    if any(k.startswith(("backbone.", "aggregation.")) for k in state):
        want = _shapes(model)
        _mismatch(path, state, want, f"EigenPlaces VGG16 with fc_dim={model.dim}")
        model.load_state_dict(state, strict=True)
        return "eigenplaces"
    if any(k.startswith("features.") for k in state):
        trunk = {k: v for k, v in state.items() if not k.startswith("classifier.")}
        _mismatch(path, trunk, _shapes(model.backbone, "features."), "torchvision VGG16")
        model.backbone.load_state_dict(
            {k.removeprefix("features."): v for k, v in trunk.items()}, strict=True
        )
        model.reset_projection()
        return "torchvision"
    first = next(iter(state), None)
    raise VPRBenchError(
        f"weights file '{path}' holds neither EigenPlaces VGG16 keys (backbone.*, "
        f"aggregation.*) nor torchvision VGG16 keys (features.*); first key: {first!r}"
    )


class EigenPlacesVGG16(TrainableDescriber):
    """EigenPlaces VGG16: GeM over conv5_3 features, projected to ``fc_dim``, unit norm.

    d = L2(W . GeM_p(L2_c(f(norm(I))))), f = VGG16 ``features[:-2]`` (Simonyan &
    Zisserman, ICLR 2015), L2_c the per-location channel L2 norm, W the Linear(512,
    fc_dim). Berton et al., "EigenPlaces", ICCV 2023. Weights are not shipped: conf
    ``weights`` names a local EigenPlaces or torchvision VGG16 state dict. ``self.model``
    is the ``nn.Module`` (input: ``self.preprocess(images)``), so training code can
    fine-tune it in place; see the module docstring for ``freeze=k``.

        >>> d = EigenPlacesVGG16({"weights": "eigenplaces_VGG16_512.pth"})  # doctest: +SKIP
        >>> d.describe(np.zeros((2, 128, 512, 3), np.uint8)).shape  # doctest: +SKIP
        (2, 512)
    """

    name = "eigenplaces-vgg16"
    default_conf: ClassVar[dict[str, Any]] = {
        "batch_size": 8,
        "weights": None,  # required: local EigenPlaces or torchvision VGG16 state dict file
        "fc_dim": 512,  # descriptor length D (the Linear's output)
        "p": 3.0,  # GeM power (learnable when fine-tuning; a loaded EigenPlaces p wins)
        "normalize": "imagenet",  # input mean/std, see NORMALIZATIONS
        "size": None,  # [height, width] to resize to first; None keeps the input size
    }
    #: Four 2x2 max-pools before conv5_3: smaller inputs pool to nothing.
    min_size = 16

    @classmethod
    def build_inputs(cls, conf: dict[str, Any]) -> dict[str, Any] | None:
        """The weights file sets every tensor, or the backbone's with the seeded Linear."""
        return weights_file_inputs(conf["weights"])

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        c = self.conf
        fc_dim = self._int("fc_dim")
        if isinstance(c["p"], bool) or not isinstance(c["p"], (int, float)) or c["p"] <= 0:
            raise self._conf_error("p", "must be a positive number")
        if c["normalize"] not in NORMALIZATIONS:
            raise self._conf_error("normalize", f"must be one of {sorted(NORMALIZATIONS)}")
        self.size = None if c["size"] is None else self._size("size", minimum=self.min_size)
        if c["weights"] is None:
            raise VPRBenchError(
                f"describer '{self.name}': VGG16/EigenPlaces weights are not shipped; give a "
                "local state dict file as conf 'weights: /path/to/file.pth'"
            )
        if not isinstance(c["weights"], (str, Path)):
            raise self._conf_error("weights", "must be the path of a local state dict file")
        self.weights_path = Path(c["weights"]).expanduser()
        if not self.weights_path.is_file():
            raise VPRBenchError(
                f"describer '{self.name}': weights file '{self.weights_path}' not found"
            )

        self.torch_device = resolve_device(device)
        # load_weights sets every conv and the Linear, so random init would be wasted.
        self.model = EigenPlacesNet(fc_dim=fc_dim, p=float(c["p"]), init=False)
        self.weights_layout = load_weights(self.model, self.weights_path)
        self.model.to(self.torch_device).eval()
        mean, std = NORMALIZATIONS[c["normalize"]]
        self._mean = torch.tensor(mean, device=self.torch_device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, device=self.torch_device).view(1, 3, 1, 1)

    @property
    def dim(self) -> int:
        return self.model.dim

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` RGB -> normalised float ``(B, 3, H, W)`` on the device."""
        if self.size is not None and images.shape[1:3] != self.size:
            h, w = self.size
            images = np.stack([cv2.resize(i, (w, h), interpolation=cv2.INTER_AREA) for i in images])
        # Move uint8 (4x fewer bytes than float) and convert on the device.
        x = torch.from_numpy(np.ascontiguousarray(images)).to(self.torch_device)
        x = x.permute(0, 3, 1, 2).float()  # (B, 3, H, W)
        return (x - self._mean) / self._std

    def _fingerprint_conf(self) -> dict[str, Any]:
        # The weights enter through their hash; the path would make the key machine-specific.
        return {k: v for k, v in super()._fingerprint_conf().items() if k != "weights"}
