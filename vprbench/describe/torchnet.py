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
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vprbench.describe.base import TrainableDescriber
from vprbench.describe.weights import expand_weights, weights_file_inputs
from vprbench.device import resolve_device
from vprbench.errors import VPRBenchError

#: (mean, std) per RGB channel in 0..255 units; every zoo release trains with ImageNet's.
IMAGENET = ((123.675, 116.28, 103.53), (58.395, 57.12, 57.375))

Rename = tuple[str, str | Callable[[re.Match[str]], str]]


def _load_error(exc: Exception) -> str:
    """The informative first sentence of a ``torch.load`` error (they span many lines)."""
    text = str(exc)
    found = re.search(r"WeightsUnpickler error:\s*(.+)", text)
    text = found.group(1) if found else text
    line = next((t.strip() for t in text.splitlines() if t.strip()), type(exc).__name__)
    return re.sub(r"\x1b\[[0-9;]*m", "", line).split(". ")[0]


def read_state_dict(path: Path, mmap: bool = False) -> dict[str, torch.Tensor]:
    """Read a tensor state dict (never pickled code), unwrapped, without the ``module.``
    segments that ``nn.DataParallel`` adds (``module.x``, a NetVLAD's ``encoder.module.x``).

    ``mmap``: map the file instead of reading it (its shapes are known, its values are
    read only if used), where the file's format allows it.
    """
    try:
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
        except Exception:  # an old (non-zip) format cannot be mapped: read it
            if not mmap:
                raise
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for bad or pickled files
        raise VPRBenchError(
            f"cannot read weights file '{path}' as a torch state dict: {_load_error(exc)}"
        ) from None
    # Lightning and training checkpoints hold the weights one level down.
    for wrapper in ("model_state_dict", "state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(wrapper), dict):
            obj = obj[wrapper]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise VPRBenchError(
            f"weights file '{path}' does not hold a state dict (a mapping of names to tensors)"
        )
    return {_unwrapped(str(k)): v for k, v in obj.items()}


def _unwrapped(key: str) -> str:
    """``key`` without nn.DataParallel's ``module.`` segments."""
    return re.sub(r"(^|\.)module\.", r"\1", key)


@dataclass(frozen=True)
class Layout:
    """How a released checkpoint names this network's tensors.

    ``renames`` map the network's own keys to the release's, first matching pattern wins
    (``re.sub`` on the whole key, count 1); ``ignore`` are key prefixes of the release
    that the network does not use (e.g. a norm the head skips). Identity renames: the
    harness's own layout (a saved :class:`ZooNet` state dict).
    """

    name: str
    renames: tuple[Rename, ...] = ()
    ignore: tuple[str, ...] = ()

    def official(self, key: str) -> str:
        for pattern, repl in self.renames:
            new, n = re.subn(pattern, repl, key, count=1)
            if n:
                return new
        return key


OWN = Layout("vprbench")


def _first_problem(got: Mapping[str, torch.Tensor], want: Mapping[str, tuple[int, ...]]) -> str:
    """'' when keys and shapes agree, else the first bad key (in ``want``'s order) and a count."""
    problems: list[str] = []
    for key, shape in want.items():
        if key not in got:
            problems.append(f"'{key}' is missing")
        elif tuple(got[key].shape) != shape:
            problems.append(f"'{key}' has shape {tuple(got[key].shape)}, expected {shape}")
    problems += [f"'{key}' is unexpected" for key in got if key not in want]
    if not problems:
        return ""
    more = f" ({len(problems)} bad keys in all)" if len(problems) > 1 else ""
    return f"first bad key {problems[0]}{more}"


def load_layouts(model: nn.Module, path: Path, layouts: tuple[Layout, ...], what: str) -> str:
    """Load ``path`` into ``model`` strictly in the best-matching layout; return its name.

    The layout sharing most key names with the file is checked key by key and shape by
    shape (in the release's names); any difference raises one line naming the first bad
    key, and nothing is loaded.
    """
    layout, got = match_layouts(model, read_state_dict(path), layouts, what, path)
    names = {layout.official(k): k for k in model.state_dict()}
    model.load_state_dict({names[k]: v for k, v in got.items()}, strict=True)
    return layout.name


def match_layouts(
    model: nn.Module,
    state: Mapping[str, torch.Tensor],
    layouts: tuple[Layout, ...],
    what: str,
    path: Path,
) -> tuple[Layout, dict[str, torch.Tensor]]:
    """The layout of ``layouts`` in which ``state`` is exactly ``model``'s (names and
    shapes; ``model`` may live on the meta device), and the tensors it uses; else one
    line naming the first bad key."""
    own = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    best: tuple[int, Layout, dict[str, str]] | None = None
    for layout in layouts:
        names = {layout.official(k): k for k in own}
        overlap = len(names.keys() & state.keys())
        if best is None or overlap > best[0]:
            best = (overlap, layout, names)
    assert best is not None
    overlap, layout, names = best
    if overlap == 0:
        options = ", ".join(lay.name for lay in layouts)
        first = next(iter(state), None)
        raise VPRBenchError(
            f"weights file '{path}' holds no key of {what} in any known layout ({options}); "
            f"first key: {first!r}"
        )
    got = {k: v for k, v in state.items() if not k.startswith(layout.ignore)}
    problem = _first_problem(got, {o: own[k] for o, k in names.items()})
    if problem:
        raise VPRBenchError(
            f"weights file '{path}' does not match {what} in the {layout.name} layout: {problem}"
        )
    return layout, got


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
