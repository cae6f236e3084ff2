"""The model zoo: the VPR models papers compare against, as backbone + head specs.

Each describer below composes a backbone (:mod:`~vprbench.describe.backbones`) and a head
(:mod:`~vprbench.describe.heads`) into a :class:`~vprbench.describe.torchnet.ZooNet`, and
names the key layout of its official release; everything else (strict loading,
panoramas, preprocessing, device, weights hash) is :class:`ZooDescriber`'s.

| name        | backbone            | head     | D             | release layout     | freeze* |
|:------------|:--------------------|:---------|:--------------|:-------------------|--------:|
| cosplace    | ResNet-50           | GeM + FC | fc_dim (512)  | ``backbone.N``     |       6 |
| eigenplaces | ResNet-50           | GeM + FC | fc_dim (2048) | ``backbone.N``     |       6 |
| mixvpr      | ResNet-50 to layer3 | MixVPR   | 4096          | ``backbone.model`` |       6 |
| salad       | DINOv2 ViT-B/14     | SALAD    | 8448          | ``backbone.model`` |       9 |
| boq         | DINOv2 ViT-B/14     | BoQ      | 12288         | ``backbone.dino``  |      11 |
| netvlad     | VGG16 to conv5_3    | NetVLAD  | 32768 or PCA  | ``encoder, pool``  |      24 |
| torchhub    | any local hub entry | -        | its output    | the entry's own    |       - |

(*) ``freeze=k`` of ``vprbench.train`` that freezes what the release's own training
froze: ResNet units are ``[conv1, bn1, relu, maxpool, layer1..layer4]`` (6: through
layer2, as CosPlace/EigenPlaces/MixVPR train), ViT units ``[tokens, block 0..11, norm]``
(9: SALAD trains the last 4 blocks; 11: BoQ the last 2), VGG16 units as in
:mod:`~vprbench.describe.vgg16` (24: NetVLAD trains conv5). The paper fine-tunes all
layers (``freeze=0``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from vprbench.describe.backbones import VIT_B14, resnet50, vit_b14
from vprbench.describe.heads import BoQHead, MixVPRHead, NetVLADHead, SALADHead, gem_fc
from vprbench.describe.state_dict import OWN, Layout, load_layouts, read_state_dict
from vprbench.describe.torchnet import InputSpec, ZooDescriber, ZooNet
from vprbench.describe.vgg16 import CHANNELS as VGG16_CHANNELS
from vprbench.describe.vgg16 import vgg16_backbone
from vprbench.errors import VPRBenchError

#: torchvision's ResNet-50 attribute names of our backbone indices (2, 3: relu, maxpool).
RESNET_NAMES = {0: "conv1", 1: "bn1", 4: "layer1", 5: "layer2", 6: "layer3", 7: "layer4"}


def _resnet_renames(prefix: str) -> tuple[tuple[str, Any], ...]:
    """``backbone.<i>.`` -> ``<prefix><torchvision name>.`` (MixVPR's ``backbone.model.``)."""
    return ((r"^backbone\.(\d+)\.", lambda m: f"{prefix}{RESNET_NAMES[int(m.group(1))]}."),)


def _vit_renames(prefix: str, norm: bool) -> tuple[tuple[str, Any], ...]:
    """ViT units -> DINOv2 hub names under ``prefix`` (``tokens`` -> top level, blocks, norm)."""
    depth = VIT_B14["depth"]
    renames: list[tuple[str, Any]] = [(r"^backbone\.0\.", prefix)]
    if norm:
        renames.append((rf"^backbone\.{depth + 1}\.norm\.", f"{prefix}norm."))
    renames.append((r"^backbone\.(\d+)\.", lambda m: f"{prefix}blocks.{int(m.group(1)) - 1}."))
    return tuple(renames)


class _GeMResNet(ZooDescriber):
    """ResNet-50 -> L2Norm -> GeM -> Linear(2048, fc_dim) -> L2Norm (Berton et al.)."""

    default_conf: ClassVar[dict[str, Any]] = {"fc_dim": 512}
    # CosPlace's and EigenPlaces' GeoLocalizationNet: backbone = resnet50 children[:-2].
    layouts = (OWN,)
    inputs = InputSpec(release="the image at its own size (test-time resize off)")
    min_size = 32

    def build_net(self) -> ZooNet:
        fc_dim = self._int("fc_dim")
        backbone = resnet50()
        return ZooNet(backbone, gem_fc(backbone.out_channels, fc_dim), fc_dim, self.views)


class CosPlace(_GeMResNet):
    """CosPlace ResNet-50 (Berton, Masone & Caputo, "Rethinking Visual Geo-localization for
    Large-Scale Applications", CVPR 2022): GeM over layer4, projected to ``fc_dim``.

    Released as ``ResNet50_<fc_dim>_cosplace.pth``, fc_dim 32..2048 (gmberton/CosPlace v1.0).

        >>> d = CosPlace({"weights": "ResNet50_512_cosplace.pth"})  # doctest: +SKIP
    """

    name = "cosplace"
    what = "CosPlace ResNet-50 (ResNet50_<fc_dim>_cosplace.pth)"


class EigenPlaces(_GeMResNet):
    """EigenPlaces ResNet-50 (Berton et al., "EigenPlaces", ICCV 2023): CosPlace's network,
    trained for viewpoint robustness; released as ``ResNet50_<fc_dim>_eigenplaces.pth``
    (128..2048, gmberton/EigenPlaces v1.0).
    """

    name = "eigenplaces"
    default_conf: ClassVar[dict[str, Any]] = {"fc_dim": 2048}
    what = "EigenPlaces ResNet-50 (ResNet50_<fc_dim>_eigenplaces.pth)"


class MixVPR(ZooDescriber):
    """MixVPR (Ali-bey, Chaib-draa & Giguere, WACV 2023): ResNet-50 to layer3 + feature mixer.

    The released ``resnet50_MixVPR_4096_channels(1024)_rows(4).ckpt`` evaluates 320 x 320
    images resized with Pillow's bicubic filter (its ``demo.py``): 20 x 20 feature cells,
    whose positions its token-mixing MLP is tied to. So a panorama is described as four
    320 x 320 crops by default, and no other view size is accepted (a 160 x 640 view has
    the same 400 cells on a 10 x 40 grid, and scrambles what the mixer learnt).
    """

    name = "mixvpr"
    what = "MixVPR ResNet-50 4096-d checkpoint"
    default_conf: ClassVar[dict[str, Any]] = {"panorama": {"crops": 4}}
    inputs = InputSpec(
        full=(320, 320), crop=(320, 320), multiple=16, resize="pil-bicubic", grid=(20, 20),
        release="320x320, Pillow bicubic (demo.py)",
    )  # fmt: skip
    layouts = (
        Layout("MixVPR", (*_resnet_renames("backbone.model."), (r"^aggregation\.", "aggregator."))),
        OWN,
    )

    def build_net(self) -> ZooNet:
        backbone = resnet50(stages=3)  # the view size is checked against inputs.grid
        return ZooNet(backbone, MixVPRHead(backbone.out_channels, 400), 4096, self.views)


class _DINOv2(ZooDescriber):
    inputs = InputSpec(full=(224, 896), crop=(322, 322), multiple=14)
    min_size = 14


class SALAD(_DINOv2):
    """DINOv2 SALAD (Izquierdo & Civera, "Optimal Transport Aggregation for Visual Place
    Recognition", CVPR 2024): ViT-B/14 tokens after the final norm -> SALAD, 8448-d.

    Released as ``dino_salad.ckpt`` (serizba/salad, v1.0.0): trained at 224 x 224,
    evaluated at 322 x 322 resized with Pillow's bilinear filter.
    """

    name = "salad"
    inputs = InputSpec(
        full=(224, 896), crop=(322, 322), multiple=14, resize="pil-bilinear",
        release="322x322, Pillow bilinear (trained at 224x224)",
    )  # fmt: skip
    what = "DINOv2 SALAD checkpoint (dino_salad.ckpt)"
    layouts = (
        Layout(
            "SALAD",
            (*_vit_renames("backbone.model.", norm=True), (r"^aggregation\.", "aggregator.")),
        ),
        OWN,
    )

    def build_net(self) -> ZooNet:
        return ZooNet(
            vit_b14(final_norm=True), SALADHead(VIT_B14["dim"]), 64 * 128 + 256, self.views
        )


class BoQ(_DINOv2):
    """DINOv2 BoQ (Ali-bey, Chaib-draa & Giguere, "BoQ: A Place is Worth a Bag of Learnable
    Queries", CVPR 2024): the last ViT-B/14 block's patch tokens -> Bag-of-Queries, 12288-d.

    Released as ``dinov2_12288.pth`` (amaralibey/Bag-of-Queries, v1.0): trained at
    224 x 224, evaluated at 322 x 322 resized by torch (bicubic, antialiased) on float
    pixels. DINOv2's final norm is in the checkpoint but BoQ does not use it (ignored on
    loading).
    """

    name = "boq"
    inputs = InputSpec(
        full=(224, 896), crop=(322, 322), multiple=14, resize="torch-bicubic-antialias",
        release="322x322, torch bicubic with antialias (trained at 224x224)",
    )  # fmt: skip
    what = "DINOv2 BoQ checkpoint (dinov2_12288.pth)"
    layouts = (
        Layout(
            "BoQ",
            (*_vit_renames("backbone.dino.", norm=False), (r"^aggregation\.", "aggregator.")),
            ignore=("backbone.dino.norm.",),
        ),
        OWN,
    )

    def build_net(self) -> ZooNet:
        h, w = self.view_size or self.inputs.full  # type: ignore[misc]
        head = BoQHead(VIT_B14["dim"], grid=(h // 14, w // 14))
        return ZooNet(vit_b14(final_norm=False), head, 384 * 32, self.views)


class NetVLAD(ZooDescriber):
    """NetVLAD on VGG16 conv5_3 (Arandjelovic et al., CVPR 2016), Pittsburgh-trained.

    Layout of Nanne/pytorch-NetVlad's ``checkpoint.pth.tar`` (``encoder.<i>``,
    ``pool.conv.weight``, ``pool.centroids``), with Patch-NetVLAD's whitening PCA
    (``WPCA.0.weight``, ``WPCA.0.bias``, e.g. ``pittsburgh_WPCA4096.pth.tar``) when conf
    ``whiten`` is true: then D = ``whiten_dim``, else 64 * 512 = 32768.
    """

    name = "netvlad"
    what = "NetVLAD VGG16 Pittsburgh checkpoint"
    inputs = InputSpec(release="its own size (Patch-NetVLAD's: 480x640, Pillow bilinear)")
    default_conf: ClassVar[dict[str, Any]] = {
        "whiten": False,  # apply the checkpoint's PCA whitening (WPCA.*)
        "whiten_dim": 4096,  # its output dims (the checkpoint's WPCA.0.weight rows)
        "clusters": 64,
    }
    layouts = (
        Layout(
            "NetVLAD",
            (
                (r"^backbone\.", "encoder."),
                (r"^aggregation\.whiten\.", "WPCA.0."),
                (r"^aggregation\.", "pool."),
            ),
        ),
        OWN,
    )
    min_size = 16

    def build_net(self) -> ZooNet:
        if not isinstance(self.conf["whiten"], bool):
            raise self._conf_error("whiten", "must be true or false")
        clusters = self._int("clusters")
        whiten = self._int("whiten_dim") if self.conf["whiten"] else None
        head = NetVLADHead(VGG16_CHANNELS, clusters, whiten)
        return ZooNet(vgg16_backbone(), head, whiten or clusters * VGG16_CHANNELS, self.views)


class HubNet(nn.Module):
    """A ``torch.hub`` model's first output tensor, L2-normalised, averaged over views."""

    def __init__(self, net: nn.Module, views: int = 1) -> None:
        super().__init__()
        self.net = net
        self.views = views
        self.dim = 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, kw = x.shape
        k = self.views
        x = x.reshape(b, c, h, k, kw // k).permute(0, 3, 1, 2, 4).reshape(b * k, c, h, kw // k)
        out = self.net(x)
        while isinstance(out, (tuple, list)):  # BoQ's hub model returns (desc, attentions)
            out = out[0]
        if not isinstance(out, torch.Tensor):
            raise VPRBenchError(f"torchhub: the model returned {type(out).__name__}, not a tensor")
        d = F.normalize(out.flatten(1).float(), dim=-1)
        return F.normalize(d.reshape(b, k, -1).mean(dim=1), dim=-1)


class TorchHub(ZooDescriber):
    """Any model of a local ``torch.hub`` directory: ``torch.hub.load(repo_dir, model,
    source="local", **kwargs)``, for a model the zoo lacks.

    The entry must not download (pass its ``pretrained=False``-style kwarg and give the
    weights as conf ``weights``, loaded strictly into the hub model, or let the entry read
    a local file). D is the model's output length (a tuple output: its first tensor).
    """

    name = "torchhub"
    default_conf: ClassVar[dict[str, Any]] = {
        "repo_dir": None,  # required: a local directory with a hubconf.py
        "model": None,  # required: the entry point's name in hubconf.py
        "kwargs": {},  # keyword arguments for the entry point
    }
    inputs = InputSpec(
        full=(224, 896), crop=(224, 224), multiple=14, release="the hub entry's own transform"
    )
    what = "a state dict of the hub model"
    weights_required = False
    min_size = 8

    def _weights_path(self) -> Path | None:  # type: ignore[override]
        if self.conf["weights"] is None:
            return None
        return super()._weights_path()

    def build_net(self) -> ZooNet:  # type: ignore[override]
        repo, entry, kwargs = self.conf["repo_dir"], self.conf["model"], self.conf["kwargs"]
        if (
            not isinstance(repo, (str, Path))
            or not (Path(repo).expanduser() / "hubconf.py").is_file()
        ):
            raise self._conf_error("repo_dir", "must be a local directory holding a hubconf.py")
        if not isinstance(entry, str) or not re.fullmatch(r"[A-Za-z_]\w*", entry):
            raise self._conf_error("model", "must name an entry point of the hubconf.py")
        if not isinstance(kwargs, dict):
            raise self._conf_error("kwargs", "must be a mapping of keyword arguments")
        try:
            net = torch.hub.load(str(Path(repo).expanduser()), entry, source="local", **kwargs)
        except Exception as exc:  # the hub entry is user code: any failure is a bad conf
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise VPRBenchError(
                f"describer 'torchhub': torch.hub.load('{repo}', '{entry}') failed: {first}"
            ) from None
        if not isinstance(net, nn.Module):
            raise self._conf_error("model", "must return a torch nn.Module")
        if self.weights_path is not None:
            load_layouts(net, self.weights_path, (OWN,), f"torchhub model '{entry}'")
        model = HubNet(net, self.views)
        h, w = self.view_size or self.inputs.full  # type: ignore[misc]
        model.eval()
        with torch.no_grad():
            model.dim = int(model(torch.zeros(1, 3, h, w * self.views)).shape[1])
        return model  # type: ignore[return-value]


def check_checkpoint(model: str, path: Path, conf: dict[str, Any] | None = None) -> dict[str, Any]:
    """Load ``path`` into zoo model ``model`` strictly (CPU) and say what it is: its
    layout, descriptor dimension, size and sha256 and its tensor count; a file that does
    not fit raises one line naming the first bad key (``vprbench zoo check``)."""
    from vprbench.describe import DESCRIBERS
    from vprbench.seals import file_sha256

    cls = DESCRIBERS.get(model)
    if not (isinstance(cls, type) and issubclass(cls, ZooDescriber)) or not cls.weights_required:
        zoo = [n for n in DESCRIBERS.names() if getattr(DESCRIBERS.get(n), "weights_required", 0)]
        raise VPRBenchError(f"zoo check: '{model}' is not a zoo model (one of: {', '.join(zoo)})")
    path = Path(path)
    describer = cls({**(conf or {}), "weights": str(path)}, device="cpu")
    return {
        "model": model,
        "file": str(path.resolve()),
        "layout": describer.weights_layout,
        "dim": describer.dim,
        "tensors": len(read_state_dict(path, mmap=True)),
        "bytes": path.stat().st_size,
        "sha256": file_sha256(path),
    }


__all__ = [
    "SALAD",
    "BoQ",
    "CosPlace",
    "EigenPlaces",
    "MixVPR",
    "NetVLAD",
    "TorchHub",
    "check_checkpoint",
]
