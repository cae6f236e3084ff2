"""Tests for vprbench.describe: the base class, the built-in describers and the driver."""

from __future__ import annotations

import subprocess
import sys
from typing import Any, ClassVar

import numpy as np
import pytest

from vprbench.describe import DESCRIBERS, Describer, build_describer, describe_images
from vprbench.errors import VPRBenchError

HANDCRAFTED = ["raw", "hog", "fourier"]


@pytest.fixture(scope="module")
def images() -> np.ndarray:
    """Six 64x256 'panoramas': smooth random blobs plus noise, so gradients exist."""
    rng = np.random.default_rng(0)
    low = rng.integers(0, 256, (6, 4, 16, 3)).astype(np.float32)
    smooth = np.repeat(np.repeat(low, 16, axis=1), 16, axis=2)
    return np.clip(smooth + rng.normal(0, 20, smooth.shape), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def cnn() -> Describer:
    pytest.importorskip("efficientnet_lite_pytorch")
    return build_describer("efficientnet-lite0", {"batch_size": 4}, device="cpu")


class MeanColour(Describer):
    """A user plug-in: the mean RGB colour."""

    name = "mean-colour"
    default_conf: ClassVar[dict[str, Any]] = {"offset": 1.0}

    @property
    def dim(self) -> int:
        return 3

    def _describe(self, images: np.ndarray) -> np.ndarray:
        return images.mean(axis=(1, 2)) + self.conf["offset"]


def not_a_describer(images: np.ndarray) -> np.ndarray:
    return images


# -- cardinality: shapes, dtype, unit norm ------------------------------------------------------


@pytest.mark.parametrize("name", HANDCRAFTED)
def test_handcrafted_shapes_and_norm(name: str, images: np.ndarray) -> None:
    d = build_describer(name)
    out = d.describe(images)
    assert out.shape == (len(images), d.dim)
    assert out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)


@pytest.mark.slow
def test_cnn_shapes_and_norm(cnn: Describer, images: np.ndarray) -> None:
    out = cnn.describe(images)
    assert out.shape == (len(images), 1280) and cnn.dim == 1280
    assert out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize(
    ("conf", "dim"), [({"layer": 10}, 112), ({"layer": 14, "dim": 64}, 64), ({"dim": 256}, 256)]
)
@pytest.mark.slow
def test_cnn_layer_and_projection(conf: dict, dim: int, images: np.ndarray) -> None:
    pytest.importorskip("efficientnet_lite_pytorch")
    d = build_describer("efficientnet-lite0", conf, device="cpu")
    out = d.describe(images[:2])
    assert d.dim == dim and out.shape == (2, dim)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)


def test_empty_batch() -> None:
    d = build_describer("raw")
    assert d.describe(np.zeros((0, 64, 256, 3), np.uint8)).shape == (0, d.dim)


# -- correctness against references -------------------------------------------------------------


def test_raw_matches_hand_computed() -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (1, 4, 8, 3), dtype=np.uint8)
    gray = img[0].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    blocks = gray.reshape(2, 2, 4, 2).mean(axis=(1, 3))  # 2x2 block means -> (2, 4)
    ref = (blocks - blocks.mean()).ravel()
    ref /= np.linalg.norm(ref)
    out = build_describer("raw", {"size": [2, 4]}).describe(img)
    np.testing.assert_allclose(out[0], ref, atol=1e-6)


@pytest.mark.parametrize("shift", [1, 37, 128, 255])
def test_fourier_invariant_to_column_shift(shift: int, images: np.ndarray) -> None:
    d = build_describer("fourier")
    rolled = np.roll(images, shift, axis=2)
    np.testing.assert_allclose(d.describe(rolled), d.describe(images), atol=1e-5)


def test_fourier_distinguishes_images(images: np.ndarray) -> None:
    out = build_describer("fourier").describe(images)
    assert (out[0] @ out[1]) < 0.9999


def test_constant_images_give_finite_output() -> None:
    flat = np.full((2, 64, 256, 3), 128, np.uint8)
    for name in HANDCRAFTED:
        out = build_describer(name).describe(flat)
        assert np.isfinite(out).all(), name
    # No signal: raw and hog give the zero vector rather than NaN.
    assert not build_describer("hog").describe(flat).any()


@pytest.mark.parametrize("layout", ["bands", "grid"])
def test_hog_responds_to_edge_orientation(layout: str) -> None:
    img = np.zeros((2, 64, 256, 3), np.uint8)
    img[0, :, 128:] = 255  # one vertical edge
    img[1, 32:] = 255  # one horizontal edge
    conf = {"layout": layout, "cell": 16 if layout == "grid" else 4}
    out = build_describer("hog", conf).describe(img)
    assert np.isfinite(out).all()
    assert out[0] @ out[1] < 0.1


@pytest.mark.parametrize("shift", [1, 37, 128, 255])
def test_hog_bands_invariant_to_heading(shift: int, images: np.ndarray) -> None:
    d = build_describer("hog")
    rolled = np.roll(images, shift, axis=2)
    np.testing.assert_allclose(d.describe(rolled), d.describe(images), atol=1e-5)


def test_hog_grid_depends_on_heading(images: np.ndarray) -> None:
    d = build_describer("hog", {"layout": "grid", "cell": 16})
    rolled = np.roll(images, 64, axis=2)
    assert (d.describe(rolled) * d.describe(images)).sum(axis=1).min() < 0.99


def test_hog_bands_by_hand() -> None:
    # One vertical step edge: all gradient is horizontal (orientation 0), which soft-bins
    # half into bin 0 (centre 10 deg) and half into the last bin (centre 170 deg), equally
    # in every band; each band then normalises to (1/sqrt 2, 0, ..., 0, 1/sqrt 2) before
    # the clip at 0.2 and renormalisation make all nonzero entries equal.
    img = np.zeros((1, 64, 256, 3), np.uint8)
    img[0, :, 100:] = 200
    out = build_describer("hog", {"cell": 16, "bins": 4}).describe(img).reshape(4, 4)
    expected = np.tile([1, 0, 0, 1], (4, 1)) / np.sqrt(8)
    np.testing.assert_allclose(out, expected, atol=1e-6)


# -- batching -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", HANDCRAFTED)
def test_describe_images_loader_and_batch_size(name: str, images: np.ndarray) -> None:
    ref = build_describer(name).describe(images)
    calls = []

    def load(idx: np.ndarray) -> np.ndarray:
        calls.append(idx.copy())
        return images[idx]

    for bs in (1, 4, 64):
        d = build_describer(name, {"batch_size": bs})
        calls.clear()
        np.testing.assert_array_equal(describe_images(d, load, n=len(images)), ref)
        np.testing.assert_array_equal(describe_images(d, images), ref)
        if bs == 4:
            assert [c.tolist() for c in calls] == [[0, 1, 2, 3], [4, 5]]


@pytest.mark.slow
def test_cnn_batch_independent(cnn: Describer, images: np.ndarray) -> None:
    ref = cnn.describe(images)
    one_by_one = np.concatenate([cnn.describe(images[i : i + 1]) for i in range(len(images))])
    np.testing.assert_allclose(one_by_one, ref, atol=1e-5)
    np.testing.assert_allclose(describe_images(cnn, lambda i: images[i], n=6), ref, atol=1e-5)


def test_describe_images_errors(images: np.ndarray) -> None:
    d = build_describer("raw")
    with pytest.raises(VPRBenchError, match="n is required"):
        describe_images(d, lambda idx: images[idx])
    with pytest.raises(VPRBenchError, match="returned 1 for 6"):
        describe_images(d, lambda idx: images[:1], n=6)
    with pytest.raises(VPRBenchError, match="n=3"):
        describe_images(d, images, n=3)


# -- CNN weights --------------------------------------------------------------------------------


@pytest.mark.slow
def test_cnn_identical_and_different_images(cnn: Describer, images: np.ndarray) -> None:
    batch = np.stack([images[0], images[0], images[1]])
    out = cnn.describe(batch)
    np.testing.assert_allclose(out[0], out[1], atol=1e-6)
    assert out[0] @ out[2] < 0.999


def test_cnn_weights_file_missing(tmp_path) -> None:
    pytest.importorskip("efficientnet_lite_pytorch")
    missing = tmp_path / "nope.pth"
    with pytest.raises(VPRBenchError, match=r"weights file .*nope\.pth.* not found"):
        build_describer("efficientnet-lite0", {"weights": str(missing)}, device="cpu")


def test_cnn_weights_keys_checked(tmp_path) -> None:
    torch = pytest.importorskip("torch")
    from vprbench.describe.efficientnet import default_weights_path

    state = torch.load(default_weights_path(), map_location="cpu", weights_only=True)
    del state["_conv_stem.weight"]
    state["_bn0.weight"] = torch.zeros(7)
    state["extra.weight"] = torch.zeros(1)
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    with pytest.raises(VPRBenchError, match=r"missing \(1\).*unexpected \(1\).*shape \(1\)"):
        build_describer("efficientnet-lite0", {"weights": str(path)}, device="cpu")
    path.write_bytes(b"not a torch file")
    with pytest.raises(VPRBenchError, match="cannot read weights file"):
        build_describer("efficientnet-lite0", {"weights": str(path)}, device="cpu")


@pytest.mark.slow
def test_cnn_saved_model_round_trip(tmp_path, images: np.ndarray) -> None:
    torch = pytest.importorskip("torch")
    conf = {"layer": 12, "dim": 32}
    d = build_describer("efficientnet-lite0", conf, device="cpu")
    with torch.no_grad():  # stand-in for fine-tuning
        d.model.aggregation[1].p.fill_(4.0)
    path = tmp_path / "finetuned.pth"
    torch.save(d.model.state_dict(), path)
    again = build_describer("efficientnet-lite0", {**conf, "weights": str(path)}, device="cpu")
    np.testing.assert_allclose(again.describe(images[:2]), d.describe(images[:2]), atol=1e-6)
    assert again.fingerprint() == d.fingerprint()  # the path is not part of the key
    with pytest.raises(VPRBenchError, match="does not match this describer"):
        build_describer("efficientnet-lite0", {"dim": 32, "weights": str(path)}, device="cpu")


# -- fingerprint --------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "change"), [("raw", {"size": [8, 32]}), ("hog", {"cell": 8})])
def test_fingerprint_stable_and_conf_sensitive(name: str, change: dict) -> None:
    a, b = build_describer(name), build_describer(name, {"batch_size": 3})
    assert a.fingerprint() == b.fingerprint()  # batch size does not change the output
    assert len(a.fingerprint()) == 64
    assert build_describer(name, change).fingerprint() != a.fingerprint()


def test_fingerprint_same_in_another_process() -> None:
    code = "from vprbench.describe import build_describer as b; print(b('fourier').fingerprint())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == build_describer("fourier").fingerprint()


def test_cnn_fingerprint(cnn: Describer) -> None:
    torch = pytest.importorskip("torch")
    other = build_describer("efficientnet-lite0", device="cpu")
    assert other.fingerprint() == cnn.fingerprint()
    assert build_describer("efficientnet-lite0", {"p": 2.0}).fingerprint() != cnn.fingerprint()
    with torch.no_grad():  # an in-place weight update (an optimizer step) changes the key
        other.model.backbone._conv_stem.weight.mul_(1.01)
    assert other.fingerprint() != cnn.fingerprint()


# -- exceptions ---------------------------------------------------------------------------------


def test_unknown_conf_key() -> None:
    with pytest.raises(VPRBenchError) as err:
        build_describer("hog", {"cels": 8})
    msg = str(err.value)
    assert "'hog'" in msg and "'cels'" in msg and "did you mean 'cell'" in msg
    assert "bins" in msg and "size" in msg


@pytest.mark.parametrize(
    ("name", "conf", "match"),
    [
        ("raw", {"size": [0, 64]}, "size"),
        ("raw", {"size": 16}, "size"),
        ("hog", {"size": [64, 250], "layout": "grid", "cell": 16}, "multiples of cell"),
        ("hog", {"size": [62, 256]}, "multiple of cell"),
        ("hog", {"layout": "polar"}, "layout"),
        ("fourier", {"k": 0}, "k"),
        ("raw", {"batch_size": 0}, "batch_size"),
    ],
)
def test_bad_conf_values(name: str, conf: dict, match: str) -> None:
    with pytest.raises(VPRBenchError, match=match):
        build_describer(name, conf)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((2, 64, 256, 3), np.float32), "uint8"),
        (np.zeros((64, 256), np.uint8), r"\(N, H, W, 3\)"),
        (np.zeros((64, 256, 3), np.uint8), r"image\[None\]"),
        (np.zeros((2, 64, 256, 4), np.uint8), "3 RGB channels"),
        ([[0]], "numpy array"),
    ],
)
def test_bad_input(bad, match: str) -> None:
    with pytest.raises(VPRBenchError, match=match):
        build_describer("raw").describe(bad)


def test_cnn_rejects_tiny_images(cnn: Describer) -> None:
    with pytest.raises(VPRBenchError, match="at least 32x32"):
        cnn.describe(np.zeros((1, 16, 64, 3), np.uint8))


def test_bad_device() -> None:
    pytest.importorskip("torch")
    from vprbench.device import resolve_device

    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type in {"cpu", "cuda"}
    with pytest.raises(VPRBenchError, match="unknown device"):
        resolve_device("gpu0")


# -- registry -----------------------------------------------------------------------------------


def test_registry_names_and_lazy_cnn() -> None:
    assert {"raw", "hog", "fourier", "efficientnet-lite0"} <= set(DESCRIBERS.names())
    code = "import sys, vprbench.describe; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_registry_unknown_name() -> None:
    with pytest.raises(VPRBenchError, match="did you mean 'fourier'"):
        build_describer("fourrier")


def test_user_describer_by_reference(images: np.ndarray) -> None:
    d = build_describer(f"{__name__}:MeanColour", {"offset": 2.0})
    assert isinstance(d, MeanColour) and d.conf == {"batch_size": 64, "offset": 2.0}
    out = d.describe(images)
    ref = images.mean(axis=(1, 2)) + 2.0
    np.testing.assert_allclose(out, ref / np.linalg.norm(ref, axis=1, keepdims=True), rtol=1e-6)
    with pytest.raises(VPRBenchError, match="not a subclass"):
        build_describer(f"{__name__}:not_a_describer")
