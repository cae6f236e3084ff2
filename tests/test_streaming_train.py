"""Training reads its images on demand, and trains exactly what the in-memory array trained."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
from torch import nn  # noqa: E402

from vprbench.data.lazy import LazyImages  # noqa: E402
from vprbench.data.store import ImageStore  # noqa: E402
from vprbench.errors import VPRBenchError  # noqa: E402
from vprbench.losses import build_loss  # noqa: E402
from vprbench.run import run_protocol  # noqa: E402
from vprbench.train import train  # noqa: E402
from vprbench.validate import parse_protocol  # noqa: E402


class _Loader:
    """``load(rows)`` over a fixed array, counting the most images one call returned."""

    def __init__(self, images: np.ndarray) -> None:
        self.images, self.most, self.calls = images, 0, 0

    def __call__(self, rows: pd.DataFrame) -> np.ndarray:
        self.calls += 1
        self.most = max(self.most, len(rows))
        return self.images[rows["i"].to_numpy()]


def _net() -> nn.Module:
    torch.manual_seed(3)
    return nn.Sequential(
        nn.Conv2d(3, 4, 3, stride=2), nn.ReLU(), nn.Conv2d(4, 8, 3, stride=2),
        nn.AdaptiveAvgPool2d(1), nn.Flatten(),
    )  # fmt: skip


@pytest.fixture(scope="module")
def images() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (40, 16, 32, 3), dtype=np.uint8)


def test_lazy_images_index_like_the_array(images):
    rows = pd.DataFrame({"i": np.arange(len(images))[::-1]})  # a table in another order
    lazy = LazyImages(_Loader(images), rows)
    want = images[::-1]
    assert len(lazy) == 40 and lazy.shape == want.shape and lazy.dtype == np.uint8
    order = np.array([5, 0, 5, 39, 2])
    np.testing.assert_array_equal(lazy[order], want[order])
    np.testing.assert_array_equal(lazy[3:9], want[3:9])
    np.testing.assert_array_equal(np.asarray(lazy), want)
    both = lazy.concat(LazyImages(lazy.load, pd.DataFrame({"i": [7]})))
    np.testing.assert_array_equal(both[np.array([40, 0])], images[[7, 39]])


@pytest.mark.parametrize("cache_frozen", [False, True])
def test_training_on_lazy_images_gives_the_same_weights(images, cache_frozen):
    triplets = np.random.default_rng(1).integers(0, len(images), (24, 3))
    runs = []
    for source in ("array", "lazy"):
        loader = _Loader(images)
        data = images if source == "array" else LazyImages(loader, pd.DataFrame({"i": range(40)}))
        model = _net()
        result = train(
            model, data, triplets, build_loss("TL"), batch_size=4, lr=0.05, seed=7,
            freeze=1 if cache_frozen else 0, cache_frozen=cache_frozen,
        )  # fmt: skip
        runs.append((result.losses, model.state_dict(), loader))
    (losses_a, state_a, _), (losses_l, state_l, loader) = runs
    assert losses_a == losses_l  # bit for bit, not approximately
    for key in state_a:
        assert torch.equal(state_a[key], state_l[key]), key
    # never more at once than a step (3 x batch) or a cache chunk (3 x batch) of images
    assert 0 < loader.most <= 12 and loader.calls > 1


def test_train_names_what_it_got_for_images():
    with pytest.raises(VPRBenchError, match="images must be a uint8 array"):
        train(_net(), [[0]], np.zeros((1, 3), int), build_loss("TL"), batch_size=1)


TRAINED = {
    "name": "stream-ft",
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 2.5, "query_spacing": 3.0},
    },
    "queries": {"conditions": ["cloudy"]},
    "describers": ["efficientnet-lite0"],
    "losses": ["TL"],
    "localization": {"mode": "global"},
    "training": {
        "fine": {"triplets": 12, "batch_size": 4, "freeze": 17, "checkpoints": 2, "lr": 0.01}
    },
    "outputs": {"plots": False},
}


@pytest.mark.slow
def test_a_streamed_environment_trains_the_same_checkpoint(tmp_path, monkeypatch):
    """The same protocol with the environment held in memory and streamed (every image
    read on demand): the same selected checkpoint, weight for weight, and the same table."""
    protocol = parse_protocol(TRAINED)
    held = run_protocol(protocol, results_root=tmp_path / "held", progress=False)
    monkeypatch.setattr(ImageStore, "KEEP_MAX", 0)  # stream whatever the size
    streamed = run_protocol(protocol, results_root=tmp_path / "streamed", progress=False)

    def selection(result) -> tuple[dict, dict]:
        (path,) = result.out_dir.glob("checkpoints/*/selection.json")
        chosen = json.loads(path.read_text())
        weights = torch.load(path.parent / chosen["checkpoint"], weights_only=False)["model"]
        return chosen, weights

    (a, weights_a), (b, weights_b) = selection(held), selection(streamed)
    assert a["checkpoint"] == b["checkpoint"] and len(a["scores"]) == 2
    # validation scores, and the weights' digest the descriptor cache is keyed by
    assert a["scores"] == b["scores"] and a["fingerprint"] == b["fingerprint"]
    assert weights_a.keys() == weights_b.keys()
    for key in weights_a:
        assert torch.equal(weights_a[key], weights_b[key]), key
    # (the checkpoint files' own bytes differ: torch.save names its archive after the
    # temporary file it writes)
    columns = ["cell", "condition", "recall_at_1", "recall_at_5", "mean_error_m"]
    pd.testing.assert_frame_equal(held.summary[columns], streamed.summary[columns])
