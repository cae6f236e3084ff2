"""Tests for the EigenPlaces VGG16 describer (vprbench.describe.vgg16).

No real weights exist offline, so every test writes a random state dict of the right
layout to a temporary file. The references are written out by hand here (the VGG16
table, EigenPlaces' key names, a float64 functional forward pass).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
import torch.nn.functional as F  # noqa: E402
from torch import nn  # noqa: E402

from vprbench.describe import DESCRIBERS, build_describer  # noqa: E402
from vprbench.describe.vgg16 import (  # noqa: E402
    CONV_INDICES,
    FREEZE_THROUGH_BLOCK,
    LAYER_NAMES,
    EigenPlacesNet,
)
from vprbench.errors import VPRBenchError  # noqa: E402
from vprbench.losses import build_loss  # noqa: E402
from vprbench.train import freeze_units, train  # noqa: E402

# VGG16 configuration "D" (Simonyan & Zisserman, Table 1), "M" = 2x2 max-pool.
CFG = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M"]
# Parameterised indices of torchvision's vgg16().features, hence EigenPlaces' backbone.
CONVS = [0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28]
EIGENPLACES_KEYS = sorted(
    [f"backbone.{i}.{w}" for i in CONVS for w in ("weight", "bias")]
    + ["aggregation.1.p", "aggregation.3.weight", "aggregation.3.bias"]
)
MEAN = np.array([0.485, 0.456, 0.406])
STD = np.array([0.229, 0.224, 0.225])


def _random_state(seed: int, fc_dim: int = 512) -> dict[str, torch.Tensor]:
    """Random weights that keep activations alive through 13 convs (He init), so
    descriptors of different images differ and the reference comparison means something."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = EigenPlacesNet(fc_dim=fc_dim)
        for conv in net.backbone:
            if isinstance(conv, nn.Conv2d):
                nn.init.kaiming_normal_(conv.weight, nonlinearity="relu")
                nn.init.normal_(conv.bias, std=0.1)
        nn.init.normal_(net.aggregation[3].weight, std=0.05)  # unlike the fixed init
        net.aggregation[1].p.data.fill_(2.5)
    return net.state_dict()


@pytest.fixture(scope="module")
def state() -> dict[str, torch.Tensor]:
    return _random_state(0)


@pytest.fixture(scope="module")
def ep_path(state, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vgg16") / "eigenplaces_VGG16_512.pth"
    torch.save(state, path)
    return path


@pytest.fixture(scope="module")
def tv_state(state) -> dict[str, torch.Tensor]:
    """The same backbone in torchvision naming, with a (shrunk) classifier to be ignored."""
    tv = {
        k.replace("backbone.", "features.", 1): v
        for k, v in state.items()
        if k.startswith("backbone.")
    }
    return {**tv, "classifier.0.weight": torch.zeros(4, 8), "classifier.0.bias": torch.zeros(4)}


@pytest.fixture(scope="module")
def tv_path(tv_state, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vgg16") / "vgg16-397923af.pth"
    torch.save(tv_state, path)
    return path


@pytest.fixture(scope="module")
def d(ep_path):
    return build_describer("eigenplaces-vgg16", {"weights": str(ep_path)}, device="cpu")


@pytest.fixture(scope="module")
def images() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (3, 32, 64, 3), dtype=np.uint8)


def _reference(state: dict[str, torch.Tensor], images: np.ndarray) -> np.ndarray:
    """float64 functional forward over the state dict: the architecture as published."""
    s = {k: v.double() for k, v in state.items()}
    x = torch.from_numpy((images / 255.0 - MEAN) / STD).permute(0, 3, 1, 2)
    index, ops = 0, []
    for v in CFG:
        if v == "M":
            ops.append(("pool", index))
            index += 1
        else:
            ops += [("conv", index), ("relu", index + 1)]
            index += 2
    for kind, i in ops[:-2]:  # drop the last ReLU and MaxPool
        if kind == "conv":
            x = F.conv2d(x, s[f"backbone.{i}.weight"], s[f"backbone.{i}.bias"], padding=1)
        elif kind == "relu":
            x = x.clamp(min=0)
        else:
            x = F.max_pool2d(x, 2, 2)
    f = x.numpy()  # (B, 512, h, w)
    f = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
    p = s["aggregation.1.p"].item()
    g = (np.maximum(f, 1e-6) ** p).mean(axis=(2, 3)) ** (1 / p)  # GeM, (B, 512)
    y = g @ s["aggregation.3.weight"].numpy().T + s["aggregation.3.bias"].numpy()
    return y / np.linalg.norm(y, axis=1, keepdims=True)


# -- architecture -------------------------------------------------------------------------------


def test_layer_sequence_is_vgg16_features_minus_two(d) -> None:
    layers = list(d.model.backbone.children())
    expected, channels = [], 3
    for v in CFG:
        if v == "M":
            expected.append(("MaxPool2d", None, None))
        else:
            expected += [("Conv2d", channels, v), ("ReLU", None, None)]
            channels = v
    expected = expected[:-2]
    got = [
        (type(m).__name__, getattr(m, "in_channels", None), getattr(m, "out_channels", None))
        for m in layers
    ]
    assert got == expected
    convs = [m for m in layers if isinstance(m, nn.Conv2d)]
    assert len(convs) == 13 and layers[-1] is convs[-1] and convs[-1].out_channels == 512
    assert all(c.kernel_size == (3, 3) and c.padding == (1, 1) for c in convs)
    pools = [m for m in layers if isinstance(m, nn.MaxPool2d)]
    assert len(pools) == 4 and all(m.kernel_size == 2 and m.stride == 2 for m in pools)
    assert list(CONV_INDICES) == CONVS
    assert LAYER_NAMES[0] == "conv1_1" and LAYER_NAMES[-1] == "conv5_3"


def test_state_dict_keys_match_eigenplaces(d) -> None:
    assert sorted(d.model.state_dict()) == EIGENPLACES_KEYS
    assert d.model.state_dict()["aggregation.3.weight"].shape == (512, 512)


@pytest.mark.slow
def test_describe_matches_reference(d, state, images) -> None:
    out = d.describe(images)
    assert out.shape == (3, 512) and out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(out, _reference(state, images), atol=1e-4)
    # Rows of different images differ far beyond the tolerance, so a wrong layer would show.
    i, j = np.triu_indices(3, 1)
    assert np.abs(out[i] - out[j]).max(axis=1).min() > 1e-2
    assert d.weights_layout == "eigenplaces"
    assert d.model.aggregation[1].p.item() == pytest.approx(2.5)  # the file's p, not conf


@pytest.mark.slow
def test_batch_split_does_not_change_rows(ep_path, d, images) -> None:
    one = build_describer(
        "eigenplaces-vgg16", {"weights": str(ep_path), "batch_size": 1}, device="cpu"
    )
    np.testing.assert_allclose(one.describe(images), d.describe(images), atol=1e-6)


@pytest.mark.slow
def test_size_resizes_first(ep_path, d, images) -> None:
    # Each pixel repeated 2x2: an area resize back to 32x64 is exact.
    big = images.repeat(2, axis=1).repeat(2, axis=2)
    sized = build_describer(
        "eigenplaces-vgg16", {"weights": str(ep_path), "size": [32, 64]}, device="cpu"
    )
    np.testing.assert_allclose(sized.describe(big), d.describe(images), atol=1e-6)


# -- weight files -------------------------------------------------------------------------------


@pytest.mark.slow
def test_torchvision_state_dict_loads_backbone_only(tv_path, state) -> None:
    d = build_describer("eigenplaces-vgg16", {"weights": str(tv_path), "p": 4.0}, device="cpu")
    assert d.weights_layout == "torchvision"
    got = d.model.state_dict()
    for k in (k for k in EIGENPLACES_KEYS if k.startswith("backbone.")):
        assert torch.equal(got[k], state[k]), k
    w = got["aggregation.3.weight"].double()
    torch.testing.assert_close(w @ w.T, torch.eye(512, dtype=torch.float64), atol=1e-5, rtol=0)
    assert not got["aggregation.3.bias"].any()
    assert got["aggregation.1.p"].item() == 4.0  # conf p: the file has none
    again = build_describer("eigenplaces-vgg16", {"weights": str(tv_path), "p": 4.0}, device="cpu")
    assert again.fingerprint() == d.fingerprint()  # the fixed seed-0 projection


@pytest.mark.slow
@pytest.mark.parametrize("wrapper", ["model_state_dict", "state_dict"])
def test_wrapped_and_dataparallel_checkpoints(wrapper, state, d, images, tmp_path) -> None:
    path = tmp_path / "checkpoint.pth"
    torch.save({"epoch_num": 3, wrapper: {f"module.{k}": v for k, v in state.items()}}, path)
    wrapped = build_describer("eigenplaces-vgg16", {"weights": str(path)}, device="cpu")
    np.testing.assert_array_equal(wrapped.describe(images[:1]), d.describe(images[:1]))
    assert wrapped.fingerprint() == d.fingerprint()  # same weights, other path


def test_weights_required() -> None:
    with pytest.raises(VPRBenchError, match=r"not shipped.*'weights: /path/to/file\.pth'"):
        build_describer("eigenplaces-vgg16", device="cpu")


class Pickled:
    """Stands for a whole pickled model (``torch.save(model)``) instead of its state dict."""


def _error(path: Path, **conf) -> str:
    with pytest.raises(VPRBenchError) as info:
        build_describer("eigenplaces-vgg16", {"weights": str(path), **conf}, device="cpu")
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_weight_file_errors(tmp_path) -> None:
    assert "not found" in _error(tmp_path / "nope.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a torch file")
    assert "cannot read weights file" in _error(bad)
    torch.save({"net": Pickled()}, bad)  # a pickled object is never unpickled
    assert "cannot read weights file" in _error(bad)
    torch.save([torch.zeros(1)], bad)
    assert "does not hold a state dict" in _error(bad)
    torch.save({"head.weight": torch.zeros(1)}, bad)
    assert "neither EigenPlaces VGG16 keys" in _error(bad) and "'head.weight'" in _error(bad)


def test_eigenplaces_key_and_shape_errors(state, ep_path, tmp_path) -> None:
    message = _error(ep_path, fc_dim=256)
    assert "fc_dim=256" in message
    assert "shape (2): aggregation.3.bias (512,) != (256,)" in message
    edited = {k: v for k, v in state.items() if k != "backbone.28.bias"}
    edited["aggregation.9.weight"] = torch.zeros(1)
    path = tmp_path / "edited.pth"
    torch.save(edited, path)
    message = _error(path)
    assert "missing (1): backbone.28.bias" in message
    assert "unexpected (1): aggregation.9.weight" in message


def test_torchvision_shape_error(tmp_path) -> None:
    path = tmp_path / "vgg_gray.pth"
    torch.save({"features.0.weight": torch.zeros(64, 1, 3, 3)}, path)
    message = _error(path)
    assert "torchvision VGG16" in message and "missing (25)" in message
    assert "shape (1): features.0.weight (64, 1, 3, 3) != (64, 3, 3, 3)" in message


@pytest.mark.parametrize(
    ("conf", "match"),
    [
        ({"fc_dim": 0}, "'fc_dim' must be an integer >= 1"),
        ({"p": 0}, "'p' must be a positive number"),
        ({"normalize": "caffe"}, r"'normalize' must be one of \['imagenet'\]"),
        ({"size": [8, 64]}, r"'size' must be \[height, width\], integers >= 16"),
        ({"weights": 3}, "'weights' must be the path of a local state dict file"),
        ({"wieghts": "x"}, "unknown conf key 'wieghts'; did you mean 'weights'"),
    ],
)
def test_bad_conf(conf, match, ep_path) -> None:
    with pytest.raises(VPRBenchError, match=match):
        build_describer("eigenplaces-vgg16", {"weights": str(ep_path), **conf}, device="cpu")


def test_rejects_images_smaller_than_the_pools(d) -> None:
    with pytest.raises(VPRBenchError, match="at least 16x16"):
        d.describe(np.zeros((1, 8, 64, 3), np.uint8))


# -- fingerprint --------------------------------------------------------------------------------


@pytest.mark.slow
def test_fingerprint_follows_weights(ep_path, tv_path, d) -> None:
    fresh = build_describer("eigenplaces-vgg16", {"weights": str(ep_path)}, device="cpu")
    before = fresh.fingerprint()
    assert before == d.fingerprint()
    assert (
        fresh.fingerprint()
        == build_describer(
            "eigenplaces-vgg16", {"weights": str(ep_path), "batch_size": 3}, device="cpu"
        ).fingerprint()
    )
    bias = fresh.model.backbone[28].bias
    value = bias[0].item()
    with torch.no_grad():
        bias[0] = value + 1.0
    assert fresh.fingerprint() != before
    with torch.no_grad():
        bias[0] = value
    assert fresh.fingerprint() == before
    other = build_describer("eigenplaces-vgg16", {"weights": str(tv_path)}, device="cpu")
    assert other.fingerprint() != before


# -- training -----------------------------------------------------------------------------------


def test_freeze_units_are_the_backbone_layers(d) -> None:
    units = freeze_units(d.model)
    assert [u[0] for u in units] == list(d.model.backbone.children())
    assert FREEZE_THROUGH_BLOCK == {1: 5, 2: 10, 3: 17, 4: 24, 5: 29}
    frozen = {
        b: [i for i in CONVS if i < k]  # conv i is frozen iff it is among the first k units
        for b, k in FREEZE_THROUGH_BLOCK.items()
    }
    assert frozen == {
        1: [0, 2],
        2: [0, 2, 5, 7],
        3: [0, 2, 5, 7, 10, 12, 14],
        4: [0, 2, 5, 7, 10, 12, 14, 17, 19, 21],
        5: CONVS,
    }


@pytest.mark.slow
@pytest.mark.parametrize("freeze", [0, 24, 29])
def test_one_training_step_respects_freeze(freeze, ep_path, images) -> None:
    d = build_describer("eigenplaces-vgg16", {"weights": str(ep_path)}, device="cpu")
    before = {k: v.clone() for k, v in d.model.state_dict().items()}
    fingerprint = d.fingerprint()
    # Anchor and negative are the same image, so D_an = 0 and TL = D_ap + m > 0: every
    # trainable weight gets a gradient. A large lr makes one step visible in float32.
    batch = images[[0, 1, 0], :16, :32]  # the smallest input VGG16 takes, for speed
    triplets = np.array([[0, 1, 2], [2, 1, 0]])
    result = train(
        d.model, batch, triplets, build_loss("TL"), batch_size=2, lr=1.0, freeze=freeze,
        preprocess=d.preprocess,
    )  # fmt: skip
    assert result.steps == 1 and result.losses[0] > 0
    after = d.model.state_dict()
    params = dict(d.model.named_parameters())
    for i in CONVS:
        for w in ("weight", "bias"):
            key = f"backbone.{i}.{w}"
            frozen = i < freeze
            assert torch.equal(after[key], before[key]) == frozen, key
            assert (params[key].grad is None) == frozen, key
    for key in ("aggregation.1.p", "aggregation.3.weight", "aggregation.3.bias"):
        assert params[key].grad.abs().max() > 0, key
        assert not torch.equal(after[key], before[key]), key
    assert all(p.requires_grad for p in d.model.parameters())
    assert d.fingerprint() != fingerprint


@pytest.mark.parametrize("freeze", [1, 24, 29])
def test_frozen_prefix_split_composes_to_the_model(freeze, d, images) -> None:
    import vprbench.train

    split_frozen = getattr(vprbench.train, "split_frozen", None)
    if split_frozen is None:
        pytest.skip("vprbench.train has no split_frozen")
    prefix, rest = split_frozen(d.model, freeze)
    x = d.preprocess(images[:2])
    with torch.no_grad():
        torch.testing.assert_close(rest(prefix(x)), d.model(x), atol=1e-6, rtol=0)


def test_registry_lists_it() -> None:
    assert "eigenplaces-vgg16" in DESCRIBERS.names()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(ep_path, d, images) -> None:
    gpu = build_describer("eigenplaces-vgg16", {"weights": str(ep_path)}, device="cuda")
    assert next(gpu.model.parameters()).device.type == "cuda"
    cos = (gpu.describe(images) * d.describe(images)).sum(axis=1)
    assert (cos > 0.999).all()
