"""The model zoo: official key layouts load strictly, heads match their definitions.

Checkpoints are written here with random weights under key names and shapes listed
independently of the package (from the official releases' model code), so a wrong
module name or shape in the zoo fails to load. Inputs are tiny; the ViT-B state is
drawn once per module and shared by SALAD and BoQ.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from vprbench.describe import DESCRIBERS, build_describer, torchnet
from vprbench.describe.heads import NetVLADHead, SALADHead, log_optimal_transport
from vprbench.describe.weights import missing_weights
from vprbench.describe.zoo import SALAD, BoQ, MixVPR
from vprbench.errors import VPRBenchError
from vprbench.train import freeze_units, split_frozen

# -- official layouts, written from the releases' model code ---------------------------

VGG16_CONVS = [
    (0, 3, 64),
    (2, 64, 64),
    (5, 64, 128),
    (7, 128, 128),
    (10, 128, 256),
    (12, 256, 256),
    (14, 256, 256),
    (17, 256, 512),
    (19, 512, 512),
    (21, 512, 512),
    (24, 512, 512),
    (26, 512, 512),
    (28, 512, 512),
]


def _bn(prefix: str, c: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}{k}": (c,) for k in ("weight", "bias", "running_mean", "running_var")} | {
        f"{prefix}num_batches_tracked": ()
    }


def torchvision_resnet50(names: dict[str, str], stages: int = 4) -> dict[str, tuple[int, ...]]:
    """torchvision resnet50 state dict shapes, each top-level name mapped by ``names``."""
    keys = {f"{names['conv1']}weight": (64, 3, 7, 7), **_bn(names["bn1"], 64)}
    inplanes = 64
    for s, (blocks, width) in enumerate([(3, 64), (4, 128), (6, 256), (3, 512)][:stages]):
        for i in range(blocks):
            p = f"{names[f'layer{s + 1}']}{i}."
            keys[f"{p}conv1.weight"] = (width, inplanes if i == 0 else 4 * width, 1, 1)
            keys |= _bn(f"{p}bn1.", width)
            keys[f"{p}conv2.weight"] = (width, width, 3, 3)
            keys |= _bn(f"{p}bn2.", width)
            keys[f"{p}conv3.weight"] = (4 * width, width, 1, 1)
            keys |= _bn(f"{p}bn3.", 4 * width)
            if i == 0:
                keys[f"{p}downsample.0.weight"] = (4 * width, inplanes, 1, 1)
                keys |= _bn(f"{p}downsample.1.", 4 * width)
        inplanes = 4 * width
    return keys


def dinov2_vitb14(prefix: str) -> dict[str, tuple[int, ...]]:
    """facebookresearch/dinov2 ``dinov2_vitb14`` state dict shapes (no registers)."""
    keys = {
        f"{prefix}cls_token": (1, 1, 768),
        f"{prefix}pos_embed": (1, 1 + 37 * 37, 768),
        f"{prefix}mask_token": (1, 768),
        f"{prefix}patch_embed.proj.weight": (768, 3, 14, 14),
        f"{prefix}patch_embed.proj.bias": (768,),
    }
    for i in range(12):
        b = f"{prefix}blocks.{i}."
        keys |= {
            f"{b}norm1.weight": (768,),
            f"{b}norm1.bias": (768,),
            f"{b}attn.qkv.weight": (2304, 768),
            f"{b}attn.qkv.bias": (2304,),
            f"{b}attn.proj.weight": (768, 768),
            f"{b}attn.proj.bias": (768,),
            f"{b}ls1.gamma": (768,),
            f"{b}norm2.weight": (768,),
            f"{b}norm2.bias": (768,),
            f"{b}mlp.fc1.weight": (3072, 768),
            f"{b}mlp.fc1.bias": (3072,),
            f"{b}mlp.fc2.weight": (768, 3072),
            f"{b}mlp.fc2.bias": (768,),
            f"{b}ls2.gamma": (768,),
        }
    return keys | {f"{prefix}norm.weight": (768,), f"{prefix}norm.bias": (768,)}


def _mha(prefix: str, d: int) -> dict[str, tuple[int, ...]]:
    return {
        f"{prefix}in_proj_weight": (3 * d, d),
        f"{prefix}in_proj_bias": (3 * d,),
        f"{prefix}out_proj.weight": (d, d),
        f"{prefix}out_proj.bias": (d,),
    }


def _ln(prefix: str, d: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}weight": (d,), f"{prefix}bias": (d,)}


def boq_head(d: int = 384) -> dict[str, tuple[int, ...]]:
    keys = {"aggregator.proj_c.weight": (d, 768, 3, 3), "aggregator.proj_c.bias": (d,)}
    keys |= _ln("aggregator.norm_input.", d)
    for j in range(2):
        b = f"aggregator.boqs.{j}."
        keys |= _mha(f"{b}encoder.self_attn.", d)
        keys |= {
            f"{b}encoder.linear1.weight": (4 * d, d),
            f"{b}encoder.linear1.bias": (4 * d,),
            f"{b}encoder.linear2.weight": (d, 4 * d),
            f"{b}encoder.linear2.bias": (d,),
        }
        keys |= _ln(f"{b}encoder.norm1.", d) | _ln(f"{b}encoder.norm2.", d)
        keys[f"{b}queries"] = (1, 64, d)
        keys |= _mha(f"{b}self_attn.", d) | _ln(f"{b}norm_q.", d)
        keys |= _mha(f"{b}cross_attn.", d) | _ln(f"{b}norm_out.", d)
    return keys | {"aggregator.fc.weight": (32, 128), "aggregator.fc.bias": (32,)}


def salad_head() -> dict[str, tuple[int, ...]]:
    a = "aggregator."
    return {
        f"{a}token_features.0.weight": (512, 768),
        f"{a}token_features.0.bias": (512,),
        f"{a}token_features.2.weight": (256, 512),
        f"{a}token_features.2.bias": (256,),
        f"{a}cluster_features.0.weight": (512, 768, 1, 1),
        f"{a}cluster_features.0.bias": (512,),
        f"{a}cluster_features.3.weight": (128, 512, 1, 1),
        f"{a}cluster_features.3.bias": (128,),
        f"{a}score.0.weight": (512, 768, 1, 1),
        f"{a}score.0.bias": (512,),
        f"{a}score.3.weight": (64, 512, 1, 1),
        f"{a}score.3.bias": (64,),
        f"{a}dust_bin": (),
    }


def mixvpr_head() -> dict[str, tuple[int, ...]]:
    keys: dict[str, tuple[int, ...]] = {}
    for i in range(4):
        m = f"aggregator.mix.{i}.mix."
        keys |= {
            f"{m}0.weight": (400,),
            f"{m}0.bias": (400,),
            f"{m}1.weight": (400, 400),
            f"{m}1.bias": (400,),
            f"{m}3.weight": (400, 400),
            f"{m}3.bias": (400,),
        }
    return keys | {
        "aggregator.channel_proj.weight": (1024, 1024),
        "aggregator.channel_proj.bias": (1024,),
        "aggregator.row_proj.weight": (4, 400),
        "aggregator.row_proj.bias": (4,),  # the released checkpoint's (its demo loads strictly)
    }


def netvlad(whiten: int | None) -> dict[str, tuple[int, ...]]:
    keys: dict[str, tuple[int, ...]] = {}
    for i, cin, cout in VGG16_CONVS:
        keys |= {f"encoder.{i}.weight": (cout, cin, 3, 3), f"encoder.{i}.bias": (cout,)}
    keys |= {"pool.conv.weight": (64, 512, 1, 1), "pool.centroids": (64, 512)}
    if whiten:
        keys |= {"WPCA.0.weight": (whiten, 64 * 512, 1, 1), "WPCA.0.bias": (whiten,)}
    return keys


COSPLACE_NAMES = {
    "conv1": "backbone.0.",
    "bn1": "backbone.1.",
    **{f"layer{i}": f"backbone.{3 + i}." for i in range(1, 5)},
}
MIXVPR_NAMES = {k: f"backbone.model.{k}." for k in ["conv1", "bn1", "layer1", "layer2", "layer3"]}


def cosplace(fc_dim: int) -> dict[str, tuple[int, ...]]:
    return torchvision_resnet50(COSPLACE_NAMES) | {
        "aggregation.1.p": (1,),
        "aggregation.3.weight": (fc_dim, 2048),
        "aggregation.3.bias": (fc_dim,),
    }


def random_state(shapes: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, torch.Tensor]:
    """Random tensors that keep a deep random network's signal alive (He-scaled, unit norms)."""
    gen = torch.Generator().manual_seed(seed)
    out = {}
    for key, shape in shapes.items():
        if key.endswith("num_batches_tracked"):
            out[key] = torch.tensor(0)
        elif key.endswith(("running_var", "gamma")) or (len(shape) == 1 and key.endswith("weight")):
            out[key] = 1 + 0.1 * torch.rand(shape, generator=gen)  # BN / LayerNorm gains
        elif key.endswith(".p"):
            out[key] = torch.full(shape, 3.0)
        elif len(shape) >= 2 and key.endswith("weight"):
            fan_in = math.prod(shape[1:])
            out[key] = torch.randn(shape, generator=gen) * math.sqrt(2.0 / fan_in)
        else:  # biases, running means, tokens, embeddings, centroids, queries, dustbin
            out[key] = 0.02 * torch.randn(shape, generator=gen)
    for key in out:  # residual branches start small, as zero-init-residual does
        if key.endswith("bn3.weight"):
            out[key] = out[key] * 0.2
    return out


@pytest.fixture(scope="module")
def cosplace_path(tmp_path_factory) -> Path:
    return _save(random_state(cosplace(512)), tmp_path_factory.mktemp("zoo") / "c.pth")


@pytest.fixture(scope="module")
def cosplace_full(cosplace_path):
    return build_describer("cosplace", {"weights": str(cosplace_path)}, device="cpu")


@pytest.fixture(scope="module")
def vit_state() -> dict[str, torch.Tensor]:
    return random_state(dinov2_vitb14(""), seed=1)


@pytest.fixture(scope="module")
def images() -> np.ndarray:
    """Two synthetic-world panoramas (the harness's own data, 70 x 280)."""
    from vprbench.world import get_world

    world = get_world("synth-office-a", {"height": 70, "width": 280})
    keys = list(world.records().key.iloc[[0, -1]])  # a map image and a far sunny query
    return world.render_many(keys)


def _save(state: dict[str, torch.Tensor], path: Path) -> Path:
    torch.save(state, path)
    return path


def _check(d, images: np.ndarray, dim: int) -> np.ndarray:
    assert d.dim == dim
    out = d.describe(images)
    assert out.shape == (len(images), dim) and out.dtype == np.float32
    assert np.isfinite(out).all()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    assert np.abs(out[0] - out[1]).max() > 1e-5  # random weights, yet not a constant
    return out


def _splits(d, images: np.ndarray, freeze: int) -> None:
    """The release's freeze prefix is cacheable: rest(prefix(x)) == model(x)."""
    prefix, rest = split_frozen(d.model, freeze)
    x = d.preprocess(images[:1])
    with torch.no_grad():
        torch.testing.assert_close(rest(prefix(x)), d.model(x), rtol=1e-4, atol=1e-5)


def _loaded(d, state: dict[str, torch.Tensor], official: str, own: str) -> None:
    """The file's tensor ``official`` is the network's ``own`` (so names map one to one)."""
    torch.testing.assert_close(d.model.state_dict()[own], state[official].float())


# -- each model loads its release layout strictly and describes the synthetic world -----


@pytest.mark.slow
@pytest.mark.parametrize(("name", "fc_dim"), [("cosplace", 512), ("eigenplaces", 2048)])
def test_cosplace_eigenplaces_layout(name, fc_dim, images, tmp_path):
    state = random_state(cosplace(fc_dim))
    path = _save(state, tmp_path / f"resnet50_{fc_dim}.pth")
    d = build_describer(name, {"weights": str(path), "fc_dim": fc_dim}, device="cpu")
    assert d.weights_layout == "vprbench"  # the release's layout is the harness's
    _loaded(d, state, "backbone.7.2.conv3.weight", "backbone.7.2.conv3.weight")
    _check(d, images, fc_dim)


@pytest.mark.slow
def test_mixvpr_layout(images, tmp_path):
    state = random_state(torchvision_resnet50(MIXVPR_NAMES, stages=3) | mixvpr_head())
    # MixVPR's Lightning checkpoint nests the weights under "state_dict".
    path = _save({"state_dict": state, "epoch": torch.tensor(3)}, tmp_path / "mixvpr.ckpt")
    d = build_describer("mixvpr", {"weights": str(path)}, device="cpu")
    # the release's 320 x 320 views (four crops of a panorama), Pillow's bicubic resize
    assert d.weights_layout == "MixVPR" and d.view_size == (320, 320) and d.views == 4
    _loaded(d, state, "backbone.model.layer3.5.bn3.running_var", "backbone.6.5.bn3.running_var")
    _loaded(d, state, "aggregator.row_proj.weight", "aggregation.row_proj.weight")
    _loaded(d, state, "aggregator.row_proj.bias", "aggregation.row_proj.bias")
    _check(d, images, 4096)
    full = build_describer("mixvpr", {"weights": str(path), "panorama": "full"}, device="cpu")
    _splits(full, images, 6)
    # the same 400 cells on a 10 x 40 grid scramble what the token mixer learnt
    for size in ([160, 640], [160, 320]):
        with pytest.raises(VPRBenchError, match=r"conf 'size' must be \[320, 320\] \(a 20x20"):
            build_describer("mixvpr", {"weights": str(path), "size": size}, device="cpu")


def test_mixvpr_refuses_a_file_without_the_releases_row_bias(tmp_path):
    state = random_state(torchvision_resnet50(MIXVPR_NAMES, stages=3) | mixvpr_head())
    del state["aggregator.row_proj.bias"]  # MixVPR's code before its weights were released
    path = _save(state, tmp_path / "old.ckpt")
    with pytest.raises(VPRBenchError, match=r"'aggregator.row_proj.bias' is missing"):
        build_describer("mixvpr", {"weights": str(path)}, device="cpu")


@pytest.mark.slow
def test_salad_layout(vit_state, images, tmp_path):
    state = {f"backbone.model.{k}": v for k, v in vit_state.items()}
    state |= random_state(salad_head(), seed=2)
    path = _save(state, tmp_path / "dino_salad.ckpt")
    d = build_describer("salad", {"weights": str(path), "size": [70, 280]}, device="cpu")
    assert d.weights_layout == "SALAD"
    _loaded(d, state, "backbone.model.blocks.11.mlp.fc2.weight", "backbone.12.mlp.fc2.weight")
    _loaded(d, state, "backbone.model.norm.weight", "backbone.13.norm.weight")
    _check(d, images, 8448)
    _splits(d, images, 9)
    del state


@pytest.mark.slow
def test_boq_layout(vit_state, images, tmp_path):
    state = {f"backbone.dino.{k}": v for k, v in vit_state.items()}
    state |= random_state(boq_head(), seed=3)
    path = _save(state, tmp_path / "dinov2_12288.pth")
    d = build_describer("boq", {"weights": str(path), "size": [70, 280]}, device="cpu")
    assert d.weights_layout == "BoQ"
    _loaded(d, state, "backbone.dino.blocks.0.attn.qkv.bias", "backbone.1.attn.qkv.bias")
    _loaded(d, state, "aggregator.boqs.1.queries", "aggregation.boqs.1.queries")
    _check(d, images, 12288)
    _splits(d, images, 11)


@pytest.mark.slow
@pytest.mark.parametrize("whiten", [None, 32])
def test_netvlad_layout(whiten, images, tmp_path):
    state = random_state(netvlad(whiten))
    path = _save({"state_dict": state}, tmp_path / "checkpoint.pth.tar")
    conf = {"weights": str(path)}
    if whiten:
        conf |= {"whiten": True, "whiten_dim": whiten}
    d = build_describer("netvlad", conf, device="cpu")
    assert d.weights_layout == "NetVLAD"
    _loaded(d, state, "pool.centroids", "aggregation.centroids")
    _check(d, images, whiten or 32768)
    _splits(d, images, 24)


# -- bad files are one line naming the first bad key -----------------------------------


@pytest.mark.slow
def test_bad_files_name_the_first_bad_key(tmp_path):
    shapes = cosplace(512)
    state = random_state(shapes)
    missing = dict(state)
    del missing["backbone.4.0.conv2.weight"]
    path = _save(missing, tmp_path / "missing.pth")
    with pytest.raises(VPRBenchError) as info:
        build_describer("cosplace", {"weights": str(path)}, device="cpu")
    msg = str(info.value)
    assert "'backbone.4.0.conv2.weight' is missing" in msg and "\n" not in msg
    path = _save(state, tmp_path / "dim.pth")
    with pytest.raises(VPRBenchError, match=r"first bad key 'aggregation.3.weight' has shape"):
        build_describer("cosplace", {"weights": str(path), "fc_dim": 256}, device="cpu")
    extra = {**state, "aggregation.9.weight": torch.zeros(2)}
    with pytest.raises(VPRBenchError, match=r"'aggregation.9.weight' is unexpected"):
        build_describer("cosplace", {"weights": str(_save(extra, tmp_path / "x.pth"))})
    with pytest.raises(VPRBenchError, match="holds no key of"):
        build_describer("cosplace", {"weights": str(_save({"a": torch.zeros(1)}, tmp_path / "a"))})
    with pytest.raises(VPRBenchError, match="not found"):
        build_describer("netvlad", {"weights": str(tmp_path / "nope.pth")})
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(VPRBenchError, match="cannot read weights file"):
        build_describer("boq", {"weights": str(tmp_path / "junk.pth")})
    with pytest.raises(VPRBenchError, match="no weights file given"):
        build_describer("salad")


@pytest.mark.slow
def test_weights_from_environment(cosplace_path, cosplace_full, monkeypatch):
    conf = {"weights": "${VPRBENCH_TEST_COSPLACE}"}
    monkeypatch.delenv("VPRBENCH_TEST_COSPLACE", raising=False)
    assert "VPRBENCH_TEST_COSPLACE not set" in missing_weights("cosplace", conf)
    assert missing_weights("cosplace", {"weights": "/typo/path.pth"}) == ""  # an error, later
    with pytest.raises(VPRBenchError, match="no weights file given"):
        build_describer("cosplace", conf)
    copy = cosplace_path.with_name("copy.pth")
    copy.write_bytes(cosplace_path.read_bytes())
    monkeypatch.setenv("VPRBENCH_TEST_COSPLACE", str(copy))
    assert missing_weights("cosplace", conf) == ""
    d = build_describer("cosplace", conf, device="cpu")
    assert d.weights_path == copy
    # The same weights from another path: the path is not part of the cache key.
    assert d.fingerprint() == cosplace_full.fingerprint()


# -- panorama views ----------------------------------------------------------------------


@pytest.mark.slow
def test_panorama_crops_average_sector_descriptors(cosplace_path, cosplace_full):
    rng = np.random.default_rng(0)
    pano = rng.integers(0, 256, (2, 64, 256, 3), dtype=np.uint8)
    w = str(cosplace_path)
    crops = build_describer("cosplace", {"weights": w, "panorama": {"crops": 4}}, device="cpu")
    full = cosplace_full
    assert crops.fingerprint() != full.fingerprint()
    got = crops.describe(pano)
    # Reference: each 90-degree sector described alone as a full image, averaged, L2.
    sectors = [
        full.describe(np.ascontiguousarray(pano[:, :, 64 * j : 64 * (j + 1)])) for j in range(4)
    ]
    want = np.mean(sectors, axis=0)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(got, want, atol=1e-5)
    crops.view_size = (32, 48)  # what conf size: [32, 48] sets
    assert crops.preprocess(pano).shape == (2, 3, 32, 4 * 48)
    with pytest.raises(VPRBenchError, match="cache_frozen=False"):
        split_frozen(crops.model, 2)  # averaged views: no prefix cache is the same function
    assert len(freeze_units(crops.model)) == 8  # freezing still works
    for bad in ({"crops": 1}, "crops", {"crops": 2, "x": 1}):
        with pytest.raises(VPRBenchError, match="conf 'panorama' must be"):
            build_describer("cosplace", {"weights": w, "panorama": bad})


def test_vit_sizes_are_multiples_of_the_patch():
    with pytest.raises(VPRBenchError, match="multiples of 14"):
        build_describer("salad", {"weights": "x", "size": [70, 270]})


# -- training: freeze units and the frozen-prefix split --------------------------------


@pytest.mark.slow
def test_zoo_models_train_with_a_frozen_prefix(cosplace_path):
    from vprbench.losses import build_loss
    from vprbench.train import train

    d = build_describer("cosplace", {"weights": str(cosplace_path)}, device="cpu")
    units = freeze_units(d.model)
    assert len(units) == 8  # conv1, bn1, relu, maxpool, layer1..4
    x = d.preprocess(np.random.default_rng(1).integers(0, 256, (2, 32, 64, 3), np.uint8))
    prefix, rest = split_frozen(d.model, 7)
    with torch.no_grad():
        torch.testing.assert_close(rest(prefix(x)), d.model(x))
    before = d.fingerprint()
    images = np.random.default_rng(2).integers(0, 256, (4, 32, 64, 3), np.uint8)
    triplets = np.array([[0, 1, 2], [1, 0, 3]])
    result = train(
        d.model,
        images,
        triplets,
        build_loss("TL"),
        batch_size=2,
        freeze=7,
        cache_frozen=True,
        preprocess=d.preprocess,
        device=d.torch_device,
    )
    assert result.steps == 1 and result.cache_bytes > 0
    assert d.fingerprint() != before


# -- heads against their definitions (float64 loops) ----------------------------------


def test_netvlad_head_matches_loops():
    torch.manual_seed(0)
    head = NetVLADHead(channels=5, clusters=3).double()
    x = torch.randn(2, 5, 2, 3, dtype=torch.float64)
    got = head(x)
    for b in range(2):
        feats = F.normalize(x[b].reshape(5, -1).T, dim=1)  # (n, C)
        w = head.conv.weight[:, :, 0, 0]
        v = torch.zeros(3, 5, dtype=torch.float64)
        for i in range(len(feats)):
            a = torch.softmax(w @ feats[i], dim=0)
            for k in range(3):
                v[k] += a[k] * (feats[i] - head.centroids[k])
        v = F.normalize(v, dim=1).reshape(-1)
        torch.testing.assert_close(got[b], v / v.norm())


def test_sinkhorn_marginals():
    scores = torch.randn(2, 4, 9, dtype=torch.float64)
    p = log_optimal_transport(scores, torch.tensor(1.0, dtype=torch.float64), 200).exp()
    # Scaled by m + n: each token's column sums to 1, each cluster row to 1, dustbin n - m.
    torch.testing.assert_close(p.sum(1), torch.ones(2, 9, dtype=torch.float64))
    want = torch.tensor([1.0, 1, 1, 1, 5], dtype=torch.float64).expand(2, 5)
    torch.testing.assert_close(p.sum(2), want)


def test_salad_needs_more_tokens_than_clusters():
    head = SALADHead(channels=8, clusters=4, cluster_dim=3, token_dim=2)
    with pytest.raises(ValueError, match="more than 4 patch tokens"):
        head(torch.randn(1, 1 + 4, 8))
    assert head(torch.randn(2, 1 + 6, 8)).shape == (2, 4 * 3 + 2)


# -- torch.hub from a local directory ----------------------------------------------------

HUBCONF = """
import torch
dependencies = ["torch"]

class Tiny(torch.nn.Module):
    def __init__(self, width):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, width, 3)
    def forward(self, x):
        return self.conv(x).mean((2, 3)), "extra"

def tiny(width=4):
    return Tiny(width)
"""


def test_torchhub_local(tmp_path):
    (tmp_path / "hubconf.py").write_text(HUBCONF)
    d = build_describer(
        "torchhub",
        {"repo_dir": str(tmp_path), "model": "tiny", "kwargs": {"width": 6}, "size": [28, 56]},
        device="cpu",
    )
    out = d.describe(np.random.default_rng(0).integers(0, 256, (2, 40, 80, 3), np.uint8))
    assert out.shape == (2, 6)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1, atol=1e-6)
    sd = {"conv.weight": torch.zeros(6, 3, 3, 3), "conv.bias": torch.ones(6)}
    w = _save(sd, tmp_path / "w.pth")
    d2 = build_describer(
        "torchhub",
        {
            "repo_dir": str(tmp_path),
            "model": "tiny",
            "weights": str(w),
            "kwargs": {"width": 6},
            "size": [28, 56],
        },
        device="cpu",
    )
    assert d2.fingerprint() != d.fingerprint()
    with pytest.raises(VPRBenchError, match=r"torch\.hub\.load"):
        build_describer("torchhub", {"repo_dir": str(tmp_path), "model": "nosuch"})
    with pytest.raises(VPRBenchError, match="repo_dir"):
        build_describer("torchhub", {"repo_dir": str(tmp_path / "none"), "model": "tiny"})


def test_registered_lazily():
    import subprocess
    import sys

    code = "import sys, vprbench.describe as d; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    for name in ("cosplace", "eigenplaces", "mixvpr", "salad", "boq", "netvlad", "torchhub"):
        assert name in DESCRIBERS


def _bare(cls, size, panorama="full"):
    """A zoo describer with no network: enough of one for ``preprocess``."""
    d = cls.__new__(cls)
    d.conf = cls.check_conf({"panorama": panorama, "size": size, "weights": "unused"})
    d.views = d._views()
    d.view_size = d._view_size()
    d.torch_device = torch.device("cpu")
    mean, std = torchnet.IMAGENET
    d._mean = torch.tensor(mean).view(1, 3, 1, 1)
    d._std = torch.tensor(std).view(1, 3, 1, 1)
    return d


def _photo() -> np.ndarray:
    """A 480 x 640 'photo' with edges and texture (what a resize filter shows on)."""
    rng = np.random.default_rng(7)
    img = cv2.resize(rng.integers(0, 256, (30, 40, 3), dtype=np.uint8), (640, 480),
                     interpolation=cv2.INTER_NEAREST)  # fmt: skip
    return np.clip(img.astype(np.int16) + rng.integers(-20, 20, img.shape), 0, 255).astype(np.uint8)


def _release_normalize(x01: torch.Tensor) -> torch.Tensor:
    """torchvision's Normalize with ImageNet's statistics, on 0..1 pixels (B, 3, H, W)."""
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    return (x01 - mean) / std


@pytest.mark.parametrize(
    "cls, size, release",
    [
        (MixVPR, (320, 320), "pil-bicubic"),  # MixVPR demo.py
        (SALAD, (322, 322), "pil-bilinear"),  # SALAD's eval transform
        (BoQ, (322, 322), "torch-bicubic-antialias"),  # BoQ's eval transform
    ],
)
def test_a_photo_is_resized_as_the_models_release_resizes_it(cls, size, release):
    from PIL import Image

    photo = _photo()
    h, w = size
    if release.startswith("pil-"):  # Resize on the PIL image, then ToTensor
        mode = Image.Resampling.BICUBIC if release == "pil-bicubic" else Image.Resampling.BILINEAR
        pixels = np.array(Image.fromarray(photo).resize((w, h), mode))
        x01 = torch.from_numpy(pixels).permute(2, 0, 1)[None].float() / 255
    else:  # ToTensor, then Resize on the float tensor with antialias
        x01 = torch.from_numpy(photo).permute(2, 0, 1)[None].float() / 255
        x01 = F.interpolate(x01, size=(h, w), mode="bicubic", antialias=True, align_corners=False)
    want = _release_normalize(x01)
    got = _bare(cls, list(size)).preprocess(photo[None])
    torch.testing.assert_close(got, want, rtol=0, atol=2e-5)
    assert cls.inputs.resize == release


@pytest.mark.slow
def test_zoo_check_names_layout_dimension_and_digest(cosplace_path, tmp_path, capsys):
    import hashlib

    from vprbench.cli import main

    assert main(["zoo", "check", "cosplace", str(cosplace_path)]) == 0
    out = capsys.readouterr().out
    assert "in the vprbench layout" in out and "descriptor dimension 512" in out
    assert hashlib.sha256(cosplace_path.read_bytes()).hexdigest() in out
    # a multi-GPU NetVLAD (nn.DataParallel): encoder.module.<i>, pool.module.<name>
    state = random_state(netvlad(None))
    wrapped = {re.sub(r"^(encoder|pool)\.", r"\1.module.", k): v for k, v in state.items()}
    path = _save({"state_dict": wrapped}, tmp_path / "multi_gpu.pth.tar")
    assert main(["zoo", "check", "netvlad", str(path)]) == 0
    assert "in the NetVLAD layout" in capsys.readouterr().out
    # the wrong model, or the wrong dimension: one line naming the first bad key
    assert main(["zoo", "check", "mixvpr", str(cosplace_path)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "does not match MixVPR" in line and "first bad key" in line
    assert main(["zoo", "check", "cosplace", str(cosplace_path), "--set", "fc_dim=2048"]) == 2
    assert "first bad key" in capsys.readouterr().err
    assert main(["zoo", "check", "hog", str(cosplace_path)]) == 2
    assert "not a zoo model" in capsys.readouterr().err


def test_a_legacy_format_checkpoint_is_read_when_it_cannot_be_mapped(tmp_path):
    path = tmp_path / "legacy.pth"
    torch.save({"module.a": torch.ones(2)}, path, _use_new_zipfile_serialization=False)
    state = torchnet.read_state_dict(path, mmap=True)  # what validate's check maps
    assert list(state) == ["a"] and torch.equal(state["a"], torch.ones(2))
