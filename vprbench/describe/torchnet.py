"""What every trainable torch describer of the zoo needs, written once.

A zoo model is a :class:`ZooNet`: ``aggregation(backbone(x))`` with ``backbone`` an
``nn.Sequential`` of freezable units (see :mod:`vprbench.describe.backbones`) and
``aggregation`` a head (:mod:`vprbench.describe.heads`), so ``vprbench.train`` can
freeze (``freeze=k``), cache the frozen prefix (``cache_frozen``) and fine-tune it with
the paper's losses. :class:`ZooDescriber` adds, for every model:

- **weights** from a local file only (conf ``weights``; ``${VAR}`` names an environment
  variable), read as tensors (never pickled code) and checked strictly against each
  :class:`Layout` the model declares (its official release's key names, and the
  harness's own for a saved fine-tuned model); a mismatch is one line naming the first
  bad key;
- **panorama** handling (conf ``panorama``): ``full`` resizes the whole panorama to the
  model's input (``size``, or the class default, rounded to the model's multiple);
  ``{crops: k}`` cuts it into k sectors of 360/k degrees, resizes each to ``size``, lays
  them side by side, and the network describes each sector and averages the unit
  descriptors (then L2). The option is part of the conf, hence of the fingerprint;
- ImageNet input normalisation, the device, eval-mode inference and the weights hash.

With ``crops`` the forward is no longer ``aggregation(backbone(x))``: fine-tuning works,
frozen-prefix caching does not (``split_frozen`` refuses it with a one-line error).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vprbench.describe.base import TrainableDescriber
from vprbench.describe.state_dict import (
    OWN,
    Layout,
    Rename,
    load_layouts,
    match_layouts,
    read_state_dict,
)
from vprbench.describe.weights import expand_weights, weights_file_inputs
from vprbench.device import resolve_device
from vprbench.errors import VPRBenchError

__all__ = [  # with the weights layouts of vprbench.describe.state_dict, re-exported
    "IMAGENET",
    "OWN",
    "RESIZES",
    "InputSpec",
    "Layout",
    "Rename",
    "ZooDescriber",
    "ZooNet",
    "load_layouts",
    "match_layouts",
    "read_state_dict",
]

#: (mean, std) per RGB channel in 0..255 units; every zoo release trains with ImageNet's.
IMAGENET = ((123.675, 116.28, 103.53), (58.395, 57.12, 57.375))


class _ViewsBackbone(nn.Sequential):
    """An ``nn.Sequential`` that ``split_frozen`` refuses: with views, the network is not
    ``aggregation(backbone(x))`` of the input it is given, so no prefix cache is valid."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for unit in self:
            x = unit(x)
        return x


class ZooNet(nn.Module):
    """``aggregation(backbone(x))``, or with ``views = k > 1`` the mean over k side-by-side views.

    x (B, 3, H, k * W): view j is columns ``[j W, (j + 1) W)``; each is described alone,
    the k unit descriptors are averaged and L2-normalised, ``(B, D)``.
    """

    def __init__(
        self, backbone: nn.Sequential, aggregation: nn.Module, dim: int, views: int = 1
    ) -> None:
        super().__init__()
        if views > 1:  # same children and keys; only split_frozen sees the difference
            backbone.__class__ = _ViewsBackbone
        self.backbone = backbone
        self.aggregation = aggregation
        self.dim = dim
        self.views = views

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.views == 1:
            return self.aggregation(self.backbone(x))  # (B, D)
        b, c, h, kw = x.shape
        k = self.views
        x = x.reshape(b, c, h, k, kw // k).permute(0, 3, 1, 2, 4).reshape(b * k, c, h, kw // k)
        d = self.aggregation(self.backbone(x))  # (B * k, D)
        return F.normalize(d.reshape(b, k, -1).mean(dim=1), dim=-1)


#: How a view is resized to a model's input, named for the library the release uses:
#: the same pixels as the release's evaluation transform (a resize differs by up to tens
#: of grey levels at edges between libraries and filters).
RESIZES = {
    "opencv-area": "OpenCV, INTER_AREA when shrinking, else INTER_LINEAR",
    "pil-bilinear": "Pillow bilinear (antialiased), as torchvision's Resize on a PIL image",
    "pil-bicubic": "Pillow bicubic (antialiased), as torchvision's Resize on a PIL image",
    "torch-bicubic-antialias": "torch interpolate, bicubic, antialias=True, on float pixels",
}


@dataclass(frozen=True)
class InputSpec:
    """A model's input: default view sizes, the multiple its sides must have, how it is
    resized, and the feature grid its weights are tied to.

    ``release`` says what the official release evaluates with, for ``vprbench list`` and
    the docs; ``grid`` (``(rows, columns)`` of feature cells, i.e. side / ``multiple``)
    is set where the weights only work on that grid (MixVPR's token mixer mixes fixed
    positions), and any other view size is refused.
    """

    full: tuple[int, int] | None = None  # None: keep the panorama's size
    crop: tuple[int, int] | None = None  # None: a sector keeps its size
    multiple: int = 1
    extra: dict[str, Any] = field(default_factory=dict)
    resize: str = "opencv-area"
    grid: tuple[int, int] | None = None
    release: str = ""

    def describe(self) -> str:
        """One line for ``vprbench list``: the release's input and vprbench's defaults."""
        full = "the panorama's own size" if self.full is None else "x".join(map(str, self.full))
        crop = "its own size" if self.crop is None else "x".join(map(str, self.crop))
        grid = f"; needs a {self.grid[0]}x{self.grid[1]} feature grid" if self.grid else ""
        return (
            f"release: {self.release or 'not stated'}; vprbench: panorama full at {full}, "
            f"a crop at {crop}, resized with {RESIZES[self.resize]}{grid}"
        )


class ZooDescriber(TrainableDescriber):
    """Base of the zoo's describers: a subclass builds its :class:`ZooNet` and names its layouts.

    Subclasses set ``layouts`` (release layouts first), ``inputs`` and ``what`` and
    implement :meth:`build_net` (random weights at the view size ``self.view_size``).
    ``self.model``, ``self.preprocess``, ``self.torch_device`` and ``self.batch_size`` are
    what ``vprbench.train`` fine-tunes.
    """

    default_conf: ClassVar[dict[str, Any]] = {
        "batch_size": 4,
        "weights": None,  # required: a local checkpoint file ('${VAR}': an environment variable)
        "panorama": "full",  # or {crops: k}: k sectors around the circle, descriptors averaged
        "size": None,  # [height, width] of one view; None: the model's default
    }
    layouts: ClassVar[tuple[Layout, ...]] = (OWN,)
    inputs: ClassVar[InputSpec] = InputSpec()
    #: What the checkpoint is, for messages and the README.
    what: ClassVar[str] = ""
    #: False: the subclass loads what it needs itself in build_net (torchhub).
    weights_required: ClassVar[bool] = True
    min_size = 32

    @classmethod
    def build_inputs(cls, conf: dict[str, Any]) -> dict[str, Any] | None:
        """The weights file sets every tensor (the net is built without init)."""
        return weights_file_inputs(conf["weights"]) if cls.weights_required else None

    def __init__(self, conf: dict[str, Any] | None = None, device: str = "auto") -> None:
        super().__init__(conf, device)
        self._configure()
        self.torch_device = resolve_device(device)
        if self.weights_required:
            # Loading sets every tensor: build without memory or random init (~10 s for a
            # ViT-B on 2 cores), then allocate.
            with torch.device("meta"):
                net = self.build_net()
            net.to_empty(device="cpu")
        else:
            net = self.build_net()
        self.weights_layout = ""
        if self.weights_required:
            self.weights_layout = load_layouts(
                net, self.weights_path, self.layouts, self.what or self.name
            )
        self.model = net.to(self.torch_device).eval()
        mean, std = IMAGENET
        self._mean = torch.tensor(mean, device=self.torch_device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, device=self.torch_device).view(1, 3, 1, 1)

    @classmethod
    def check_files(cls, conf: Mapping[str, Any] | None) -> None:
        """The weights file exists and holds this network in one of its layouts (names
        and shapes, the file mapped, not read; the network built on the meta device):
        what building it would refuse, said the same way, at ``validate``."""
        if not cls.weights_required or expand_weights((conf or {}).get("weights")) is None:
            return  # no file named: a skipped cell (missing_weights), or the build says so
        shell = cls.__new__(cls)
        TrainableDescriber.__init__(shell, dict(conf or {}), device="cpu")
        shell._configure()
        with torch.device("meta"):
            net = shell.build_net()
        state = read_state_dict(shell.weights_path, mmap=True)
        match_layouts(net, state, cls.layouts, cls.what or cls.name, shell.weights_path)

    # -- conf ------------------------------------------------------------------------
    def _configure(self) -> None:
        """What the conf says of the views and the weights file (checked)."""
        self.views = self._views()
        self.view_size = self._view_size()
        self.weights_path = self._weights_path()

    def _views(self) -> int:
        value = self.conf["panorama"]
        if value == "full":
            return 1
        crops = value.get("crops") if isinstance(value, Mapping) and len(value) == 1 else None
        if isinstance(crops, bool) or not isinstance(crops, int) or crops < 2:
            raise self._conf_error(
                "panorama", "must be 'full' or {crops: k} with an integer k >= 2"
            )
        return crops

    def _view_size(self) -> tuple[int, int] | None:
        if self.conf["size"] is not None:
            size = self._size("size", minimum=self.min_size)
        else:
            size = self.inputs.full if self.views == 1 else self.inputs.crop
        m, grid = self.inputs.multiple, self.inputs.grid
        if size is not None and (size[0] % m or size[1] % m):
            raise self._conf_error("size", f"must be multiples of {m} pixels")
        if grid is not None and (size is None or (size[0] // m, size[1] // m) != grid):
            need = f"[{grid[0] * m}, {grid[1] * m}]"
            raise VPRBenchError(
                f"describer '{self.name}': conf 'size' must be {need} (a {grid[0]}x{grid[1]} "
                f"grid of {m}-pixel feature cells, the one its weights were trained on), got "
                f"{'the panorama size' if size is None else list(size)}"
            )
        return size

    def _weights_path(self) -> Path:
        value = self.conf["weights"]
        if value is not None and not isinstance(value, (str, Path)):
            raise self._conf_error("weights", "must be the path of a local checkpoint file")
        path = expand_weights(value)
        if path is None:
            raise VPRBenchError(
                f"describer '{self.name}': no weights file given; conf 'weights' must name a "
                f"local {self.what or 'checkpoint'} (weights are never downloaded)"
            )
        if not path.is_file():
            raise VPRBenchError(f"describer '{self.name}': weights file '{path}' not found")
        return path

    def _number(self, key: str, minimum: float = 0.0) -> float:
        value = self.conf[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= minimum:
            raise self._conf_error(key, f"must be a number > {minimum}")
        return float(value)

    # -- network ---------------------------------------------------------------------
    def build_net(self) -> ZooNet:
        """The network with random weights, ``views = self.views``."""
        raise NotImplementedError

    @property
    def dim(self) -> int:
        return int(self.model.dim)

    def _target(self, h: int, w: int, size: tuple[int, int] | None) -> tuple[int, int]:
        if size is not None:
            return size
        m = self.inputs.multiple
        return (max(m, h // m * m), max(m, w // m * m))

    def _resize(self, image: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
        """uint8 ``(h, w, 3)`` resized as the release does (:data:`RESIZES`)."""
        h, w = image.shape[:2]
        size = self._target(h, w, size)
        if (h, w) == size:
            return image
        if self.inputs.resize.startswith("pil-"):
            from PIL import Image

            bicubic = self.inputs.resize == "pil-bicubic"
            mode = Image.Resampling.BICUBIC if bicubic else Image.Resampling.BILINEAR
            resized = Image.fromarray(np.ascontiguousarray(image)).resize((size[1], size[0]), mode)
            return np.asarray(resized)
        shrink = size[0] <= h and size[1] <= w
        interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        return cv2.resize(image, (size[1], size[0]), interpolation=interp)

    def _sectors(self, image: np.ndarray) -> tuple[list[np.ndarray], tuple[int, int] | None]:
        """The views of one panorama before resizing, and the size each is resized to."""
        if self.views == 1:
            return [image], self.view_size
        edges = np.linspace(0, image.shape[1], self.views + 1).round().astype(int)
        sectors = [image[:, a:b] for a, b in itertools.pairwise(edges)]
        return sectors, self.view_size or (image.shape[0], int(edges[1] - edges[0]))

    def views_of(self, image: np.ndarray) -> np.ndarray:
        """One panorama ``(H, W, 3)`` -> its views side by side ``(h, k * w, 3)``."""
        sectors, size = self._sectors(image)
        return np.concatenate([self._resize(s, size) for s in sectors], axis=1)

    def _float_views(self, image: np.ndarray) -> torch.Tensor:
        """``views_of`` for a release that resizes float pixels with torch: ``(3, h, k w)``."""
        sectors, size = self._sectors(image)
        parts = []
        for sector in sectors:
            t = torch.from_numpy(np.ascontiguousarray(sector)).to(self.torch_device)
            t = t.permute(2, 0, 1)[None].float()  # (1, 3, h, w), 0..255 like the others
            target = self._target(t.shape[2], t.shape[3], size)
            if tuple(t.shape[2:]) != target:
                t = F.interpolate(t, size=target, mode="bicubic", antialias=True)
            parts.append(t[0])
        return torch.cat(parts, dim=2)

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` RGB -> normalised ``(B, 3, h, k * w)`` float on the device."""
        if self.inputs.resize == "torch-bicubic-antialias":
            x = torch.stack([self._float_views(i) for i in images])
        else:
            batch = np.stack([self.views_of(i) for i in images])
            # Move uint8 (4x fewer bytes than float) and convert on the device.
            x = torch.from_numpy(np.ascontiguousarray(batch)).to(self.torch_device)
            x = x.permute(0, 3, 1, 2).float()  # (B, 3, h, k * w)
        return (x - self._mean) / self._std

    def _fingerprint_conf(self) -> dict[str, Any]:
        # The weights enter through their hash; the path would make the key machine-specific.
        return {k: v for k, v in super()._fingerprint_conf().items() if k != "weights"}
