"""Tests for vprbench.train: triplet samplers, the training loop and checkpoint selection."""

from __future__ import annotations

import copy
import logging
import re
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
from torch import nn  # noqa: E402

from vprbench.errors import VPRBenchError  # noqa: E402
from vprbench.losses import build_loss  # noqa: E402
from vprbench.train import (  # noqa: E402
    checkpoint_key,
    checkpoints,
    coarse_triplets,
    fine_triplets,
    freeze_units,
    load_checkpoint,
    select_checkpoint,
    split_frozen,
    to_tensor,
    train,
)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors: thread start-up and contention on a busy machine dwarf the work."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    rng = np.random.default_rng(1)
    n = 300
    return pd.DataFrame(
        {
            "room": rng.choice(["kitchen", "office", "corridor"], n),
            "x": rng.uniform(0, 6, n),
            "y": rng.uniform(0, 4, n),
        }
    )


def _dist(table: pd.DataFrame, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    xy = table[["x", "y"]].to_numpy()
    return np.linalg.norm(xy[i] - xy[j], axis=1)


# -- samplers -----------------------------------------------------------------------------------


def test_coarse_constraints(table: pd.DataFrame) -> None:
    t = coarse_triplets(table, 2000, seed=0)
    assert t.shape == (2000, 3) and t.dtype == np.int64
    room = table["room"].to_numpy()
    assert (room[t[:, 0]] == room[t[:, 1]]).all()
    assert (t[:, 0] != t[:, 1]).all()
    assert (room[t[:, 0]] != room[t[:, 2]]).all()
    assert t.min() >= 0 and t.max() < len(table)
    # every room serves as anchor and as negative
    assert set(room[t[:, 0]]) == set(room[t[:, 2]]) == set(room)


def test_coarse_two_images_per_room() -> None:
    small = pd.DataFrame({"room": ["a", "b", "a", "b", "c"], "x": 0.0, "y": 0.0})
    t = coarse_triplets(small, 200, seed=3)
    room = small["room"].to_numpy()
    assert (room[t[:, 0]] == room[t[:, 1]]).all() and (t[:, 0] != t[:, 1]).all()
    assert (room[t[:, 0]] != room[t[:, 2]]).all()
    assert "c" not in set(room[t[:, 0]])  # a single-image room has no positive
    assert "c" in set(room[t[:, 2]])  # but serves as a negative


@pytest.mark.parametrize("sampler", [coarse_triplets, fine_triplets])
def test_sampler_determinism(table: pd.DataFrame, sampler) -> None:
    a = sampler(table, 500, seed=7)
    np.testing.assert_array_equal(a, sampler(table, 500, seed=7))
    assert not np.array_equal(a, sampler(table, 500, seed=8))
    assert sampler(table, 0, seed=7).shape == (0, 3)


def test_fine_constraints(table: pd.DataFrame) -> None:
    t = fine_triplets(table, 2000, seed=0, r_pos=0.4, r_neg=0.4)
    assert t.shape == (2000, 3)
    assert (t[:, 0] != t[:, 1]).all()
    assert (_dist(table, t[:, 0], t[:, 1]) <= 0.4).all()
    assert (_dist(table, t[:, 0], t[:, 2]) > 0.4).all()
    t = fine_triplets(table, 500, seed=0, r_pos=0.3, r_neg=1.5)
    assert (_dist(table, t[:, 0], t[:, 1]) <= 0.3).all()
    assert (_dist(table, t[:, 0], t[:, 2]) > 1.5).all()


def test_fine_triplets_do_not_depend_on_the_distance_chunk(table, monkeypatch) -> None:
    from vprbench.train import sampling

    whole = fine_triplets(table, 300, seed=3)
    monkeypatch.setattr(sampling, "_CHUNK", 3 * len(table) + 1)  # chunks of 3 rows
    np.testing.assert_array_equal(fine_triplets(table, 300, seed=3), whole)


def test_fine_skips_anchors_without_positive_and_ignores_rooms() -> None:
    # Room-less: images 0, 1 are 0.2 m apart, 2 and 3 alone.
    roomless = pd.DataFrame({"room": "", "x": [0.0, 0.2, 3.0, 9.0], "y": 0.0})
    t = fine_triplets(roomless, 100, seed=0)
    assert set(t[:, 0]) == {0, 1}
    assert set(map(tuple, t[:, :2])) == {(0, 1), (1, 0)}
    assert set(t[:, 2]) == {2, 3}


def test_fine_rare_negatives() -> None:
    # Negatives are rare (1 image in 101): the exact fallback after rejection sampling.
    table = pd.DataFrame({"x": [0.0] * 100 + [5.0], "y": 0.0, "room": ""})
    t = fine_triplets(table, 50, seed=0)
    assert (t[:, 2] == 100).all()


def test_sampler_errors(table: pd.DataFrame) -> None:
    sparse = pd.DataFrame({"room": "", "x": [0.0, 1.0, 2.0], "y": 0.0})
    with pytest.raises(VPRBenchError, match="no image has a positive"):
        fine_triplets(sparse, 10, seed=0)
    with pytest.raises(VPRBenchError, match="r_neg"):
        fine_triplets(table, 10, seed=0, r_pos=0.5, r_neg=0.4)
    with pytest.raises(VPRBenchError, match="no room label"):
        coarse_triplets(sparse, 10, seed=0)
    with pytest.raises(VPRBenchError, match="two rooms"):
        coarse_triplets(sparse.assign(room="a"), 10, seed=0)
    with pytest.raises(VPRBenchError, match="no room has two images"):
        coarse_triplets(sparse.assign(room=["a", "b", "c"]), 10, seed=0)
    with pytest.raises(VPRBenchError, match="lacks column"):
        fine_triplets(table[["room"]], 10, seed=0)
    with pytest.raises(VPRBenchError, match="n must be"):
        coarse_triplets(table, -1, seed=0)


# -- training on a toy problem ------------------------------------------------------------------


def tiny_model(seed: int = 0) -> nn.Module:
    """conv -> BN -> ReLU -> average pool -> Linear -> dropout -> L2 norm: (B, 3, H, W) -> (B, 8).

    The dropout makes training use the torch RNG, so determinism and resume cover it.
    """

    class L2(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return nn.functional.normalize(x, dim=1)

    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Conv2d(3, 8, 3, padding=1),
        nn.BatchNorm2d(8),
        nn.ReLU(),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(8, 8),
        nn.Dropout(0.1),
        L2(),
    )


@pytest.fixture(scope="module")
def toy() -> tuple[np.ndarray, np.ndarray]:
    """36 16x64 images whose colour (with noise) encodes one of 3 classes, and triplets."""
    rng = np.random.default_rng(0)
    classes = np.repeat(np.arange(3), 12)
    colours = np.array([[200, 40, 40], [40, 200, 40], [40, 40, 200]], np.float32)
    images = colours[classes][:, None, None, :] + rng.normal(0, 30, (36, 16, 64, 3))
    images = np.clip(images, 0, 255).astype(np.uint8)
    table = pd.DataFrame({"room": classes.astype(str), "x": 0.0, "y": 0.0})
    return images, coarse_triplets(table, 240, seed=0)


def state(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_loss_decreases(toy) -> None:
    images, triplets = toy
    model = tiny_model()
    result = train(model, images, triplets, build_loss("TL"), batch_size=8, lr=0.05)
    assert result.steps == 30 and len(result.losses) == 30
    assert np.mean(result.losses[-5:]) < 0.5 * np.mean(result.losses[:5])
    assert result.ws == [None] * 30
    assert result.triplets_per_second > 0 and result.checkpoints == []


def test_determinism_and_restored_model(toy) -> None:
    images, triplets = toy
    a, b = tiny_model(), tiny_model()
    a.eval()
    ra = train(a, images, triplets, build_loss("TL"), batch_size=8, lr=0.05, seed=3)
    rb = train(b, images, triplets, build_loss("TL"), batch_size=8, lr=0.05, seed=3)
    assert_same(state(a), state(b))
    assert ra.losses == rb.losses
    assert not a.training and b.training  # the caller's mode is restored
    c = tiny_model()
    train(c, images, triplets, build_loss("TL"), batch_size=8, lr=0.05, seed=4)
    assert not torch.equal(c[5].weight, a[5].weight)  # the seed drives dropout
    assert all(p.requires_grad for p in a.parameters())
    # bn="frozen": the running statistics are not touched
    fresh = tiny_model()
    assert torch.equal(a[1].running_mean, fresh[1].running_mean)
    assert torch.equal(c[1].running_mean, fresh[1].running_mean)
    d = tiny_model()
    train(d, images, triplets, build_loss("TL"), batch_size=8, lr=0.05, bn="train")
    assert not torch.equal(d[1].running_mean, fresh[1].running_mean)


def test_freeze(toy) -> None:
    images, triplets = toy
    model, before = tiny_model(), state(tiny_model())
    assert len(freeze_units(model)) == 8
    train(model, images, triplets[:32], build_loss("TL"), batch_size=8, lr=0.05, freeze=1)
    after = state(model)
    assert torch.equal(after["0.weight"], before["0.weight"])
    assert torch.equal(after["0.bias"], before["0.bias"])
    assert not torch.equal(after["5.weight"], before["5.weight"])
    assert model[0].weight.requires_grad  # flags restored
    with pytest.raises(VPRBenchError, match="freeze"):
        train(model, images, triplets, build_loss("TL"), batch_size=8, freeze=9)


def test_curriculum_weight_goes_from_one_to_zero(toy) -> None:
    images, triplets = toy
    result = train(tiny_model(), images, triplets, build_loss("CV_TL->BH"), batch_size=8)
    assert result.ws[0] == 1.0 and result.ws[-1] == 0.0
    assert all(x >= y for x, y in zip(result.ws, result.ws[1:], strict=False))
    np.testing.assert_allclose(result.ws, np.linspace(1, 0, result.steps))


class Interrupt(Exception):
    pass


def stop_at(k: int):
    """A train callback that interrupts the run right after step ``k`` (0-based)."""

    def callback(step: int, loss: float) -> None:
        if step == k:
            raise Interrupt

    return callback


@pytest.mark.slow
def test_resume_equals_uninterrupted(toy, tmp_path: Path) -> None:
    images, triplets = toy
    kw = {"batch_size": 8, "lr": 0.05, "seed": 5, "optimizer": "sgd", "bn": "train"}
    ref_model = tiny_model()
    ref = train(ref_model, images, triplets, build_loss("CV_TL->BH"), **kw)

    model = tiny_model()
    ckpt = tmp_path / checkpoint_key(kw, "toy", 5)
    with pytest.raises(Interrupt):
        train(model, images, triplets, build_loss("CV_TL->BH"), **kw, checkpoint_dir=ckpt,
              checkpoint_every=2, callback=stop_at(4))  # fmt: skip
    assert [p.name for p in checkpoints(ckpt)] == ["step_000002.pt", "step_000004.pt"]

    model = tiny_model()  # a fresh process: the weights come from the checkpoint
    result = train(model, images, triplets, build_loss("CV_TL->BH"), **kw, checkpoint_dir=ckpt,
                   checkpoint_every=2)  # fmt: skip
    assert result.resumed_from == 4
    assert_same(state(model), state(ref_model))
    assert result.losses == ref.losses and result.ws == ref.ws
    names = [p.name for p in result.checkpoints]
    assert names == [f"step_{s:06d}.pt" for s in range(2, 31, 2)]
    # no temporary files left; each checkpoint has its digest beside it
    assert sorted(p.name for p in ckpt.iterdir()) == sorted(
        [*names, *(f"{n}.sha256" for n in names)]
    )
    saved = load_checkpoint(ckpt / "step_000030.pt", tiny_model())
    assert saved["step"] == 30 and saved["losses"] == ref.losses

    # A complete run is not redone; another config does not resume these checkpoints.
    again = train(tiny_model(), images, triplets, build_loss("CV_TL->BH"), **kw,
                  checkpoint_dir=ckpt, checkpoint_every=2)  # fmt: skip
    assert again.resumed_from == 30 and again.losses == ref.losses
    with pytest.raises(VPRBenchError, match="different training config"):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw, checkpoint_dir=ckpt)


@pytest.mark.slow
def test_adam_resume(toy, tmp_path: Path) -> None:
    images, triplets = toy
    kw = {"batch_size": 16, "lr": 0.01, "optimizer": "adam"}
    ref = tiny_model()
    train(ref, images, triplets, build_loss("TL"), **kw)
    model = tiny_model()
    with pytest.raises(Interrupt):
        train(model, images, triplets, build_loss("TL"), **kw, checkpoint_dir=tmp_path,
              checkpoint_every=3, callback=stop_at(7))  # fmt: skip
    model = tiny_model()
    train(model, images, triplets, build_loss("TL"), **kw, checkpoint_dir=tmp_path)
    assert_same(state(model), state(ref))


class _Lines:
    """Collect the records of the 'vprbench' logger (which a run may stop propagating)."""

    def __init__(self) -> None:
        self.records: list[logging.LogRecord] = []
        self.handler = logging.Handler(logging.INFO)
        self.handler.emit = self.records.append  # type: ignore[method-assign]
        self.logger = logging.getLogger("vprbench")

    def __enter__(self) -> list:
        self.level = self.logger.level
        self.logger.setLevel(logging.INFO)
        self.logger.addHandler(self.handler)
        return self.records

    def __exit__(self, *exc) -> None:
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)


def _resumes(records: list) -> list[str]:
    return [r.getMessage() for r in records if "resuming" in r.getMessage()]


def test_a_training_records_its_threads_and_cpu_and_says_when_a_resume_changes_them(
    toy, tmp_path: Path, monkeypatch
) -> None:
    from vprbench.train import checkpoint

    images, triplets = toy
    kw = {"batch_size": 8, "lr": 0.05, "checkpoint_every": 2}
    triplets = triplets[:48]  # 6 steps
    cpu, ext = checkpoint.cpu_info()["cpu"], checkpoint.cpu_info()["cpu_vector_extensions"]
    with _Lines() as records, pytest.raises(Interrupt):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw,
              checkpoint_dir=tmp_path / "a", callback=stop_at(1))  # fmt: skip
    assert _resumes(records) == []
    saved = load_checkpoint(tmp_path / "a" / "step_000002.pt")
    assert saved["trained_on"] == [
        {"from_step": 0, "threads": 1, "cpu": cpu, "cpu_vector_extensions": ext, "device": "cpu"}
    ]
    torch.set_num_threads(2)  # another thread count than the module's one
    try:
        with _Lines() as records:
            result = train(tiny_model(), images, triplets, build_loss("TL"), **kw,
                           checkpoint_dir=tmp_path / "a")  # fmt: skip
    finally:
        torch.set_num_threads(1)
    (line,) = _resumes(records)  # exactly one line, a warning, not an error
    assert "\n" not in line and "step 2 with 2 thread(s)" in line and "ran with 1 on" in line
    assert result.resumed_from == 2 and result.steps == 6
    assert [(s["from_step"], s["threads"]) for s in result.trained_on] == [(0, 1), (2, 2)]
    assert load_checkpoint(tmp_path / "a" / "step_000006.pt")["trained_on"] == result.trained_on
    # a finished training trains nothing more: no line, and the record is unchanged
    with _Lines() as records:
        again = train(tiny_model(), images, triplets, build_loss("TL"), **kw,
                      checkpoint_dir=tmp_path / "a")  # fmt: skip
    assert _resumes(records) == [] and again.trained_on == result.trained_on

    # the same machine resumes silently; another CPU model is said on one line
    with pytest.raises(Interrupt):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw,
              checkpoint_dir=tmp_path / "b", callback=stop_at(1))  # fmt: skip
    with _Lines() as records, pytest.raises(Interrupt):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw,
              checkpoint_dir=tmp_path / "b", callback=stop_at(3))  # fmt: skip
    assert _resumes(records) == []
    other = {"cpu": "Other CPU 9000", "cpu_vector_extensions": ext}
    monkeypatch.setattr(checkpoint, "cpu_info", lambda: other)
    with _Lines() as records:
        result = train(tiny_model(), images, triplets, build_loss("TL"), **kw,
                       checkpoint_dir=tmp_path / "b")  # fmt: skip
    (line,) = _resumes(records)
    assert "step 4 with 1 thread(s) on Other CPU 9000 (cpu)" in line and f"on {cpu}" in line
    assert [s["cpu"] for s in result.trained_on] == [cpu, "Other CPU 9000"]

    # the same model name with other vector extensions is another machine too
    with pytest.raises(Interrupt):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw,
              checkpoint_dir=tmp_path / "c", callback=stop_at(1))  # fmt: skip
    monkeypatch.setattr(checkpoint, "cpu_info", lambda: {**other, "cpu_vector_extensions": "avx"})
    with _Lines() as records:
        result = train(tiny_model(), images, triplets, build_loss("TL"), **kw,
                       checkpoint_dir=tmp_path / "c")  # fmt: skip
    (line,) = _resumes(records)
    assert "on Other CPU 9000 with other vector extensions" in line
    assert [s["cpu_vector_extensions"] for s in result.trained_on] == [ext, "avx"]


def test_checkpoint_written_atomically(toy, tmp_path: Path, monkeypatch) -> None:
    images, triplets = toy
    real_save = torch.save

    def broken_save(obj, f) -> None:  # writes half a file, then dies
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        train(tiny_model(), images, triplets, build_loss("TL"), batch_size=8,
              checkpoint_dir=tmp_path, checkpoint_every=2)  # fmt: skip
    assert list(tmp_path.iterdir()) == []  # neither a step file nor a temporary one
    monkeypatch.setattr(torch, "save", real_save)
    result = train(tiny_model(), images, triplets[:40], build_loss("TL"), batch_size=8,
                   checkpoint_dir=tmp_path, checkpoint_every=2)  # fmt: skip
    # every 2 steps and at the end (step 5)
    assert [p.name for p in result.checkpoints] == [
        "step_000002.pt",
        "step_000004.pt",
        "step_000005.pt",
    ]


def test_one_training_writes_the_same_checkpoint_bytes_twice(toy, tmp_path: Path) -> None:
    # the atomic write's temporary file name must not reach the archive (torch names the
    # zip's folder after a path it is given)
    images, triplets = toy
    runs = []
    for name in ("a", "b"):
        torch.manual_seed(0)
        result = train(tiny_model(), images, triplets[:24], build_loss("TL"), batch_size=8,
                       checkpoint_dir=tmp_path / name, checkpoint_every=2, seed=3)  # fmt: skip
        runs.append([p.read_bytes() for p in result.checkpoints])
    assert len(runs[0]) == 2 and runs[0] == runs[1]


def test_train_input_errors(toy) -> None:
    images, triplets = toy
    loss = build_loss("TL")
    with pytest.raises(VPRBenchError, match="uint8"):
        train(tiny_model(), images.astype(np.float32), triplets, loss, batch_size=4)
    with pytest.raises(VPRBenchError, match="indices"):
        train(tiny_model(), images, triplets + 100, loss, batch_size=4)
    with pytest.raises(VPRBenchError, match="batch_size"):
        train(tiny_model(), images, triplets, loss, batch_size=0)
    with pytest.raises(VPRBenchError, match="optimizer"):
        train(tiny_model(), images, triplets, loss, batch_size=4, optimizer="rmsprop")
    with pytest.raises(VPRBenchError, match="checkpoint_every"):
        train(tiny_model(), images, triplets, loss, batch_size=4, checkpoint_every=0)


def test_checkpoint_key() -> None:
    key = checkpoint_key({"loss": "TL", "lr": 0.001}, "data", 0)
    assert len(key) == 64
    assert key == checkpoint_key({"lr": 0.001, "loss": "TL"}, "data", 0)
    assert key != checkpoint_key({"loss": "TL", "lr": 0.001}, "data", 1)
    assert key != checkpoint_key({"loss": "TL", "lr": 0.001}, "other", 0)
    assert key != checkpoint_key({"loss": "BH", "lr": 0.001}, "data", 0)


def test_efficientnet_smoke() -> None:
    pytest.importorskip("efficientnet_lite_pytorch")
    from vprbench.describe import build_describer

    d = build_describer("efficientnet-lite0", {"layer": 3}, device="cpu")
    assert len(freeze_units(d.model)) == 5  # stem + blocks 0..3, no head
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (4, 32, 128, 3), dtype=np.uint8)
    before = copy.deepcopy(d.model.state_dict())
    start = time.perf_counter()
    result = train(d.model, images, np.array([[0, 1, 2], [1, 0, 3]]), build_loss("TL"),
                   batch_size=2, preprocess=d.preprocess, freeze=1, lr=0.1)  # fmt: skip
    assert time.perf_counter() - start < 10
    assert result.steps == 1 and np.isfinite(result.losses[0])
    after = d.model.state_dict()
    assert torch.equal(after["backbone._conv_stem.weight"], before["backbone._conv_stem.weight"])
    changed = [k for k in after if not torch.equal(after[k], before[k])]
    assert any(k.startswith("backbone._blocks.0.") for k in changed)
    assert not d.model.training  # the describer's eval mode is restored


# -- frozen-prefix caching ----------------------------------------------------------------------


def assert_close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], atol: float) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k].double(), b[k].double(), atol=atol, rtol=0), k


@pytest.fixture(scope="module")
def effnet():
    """The packaged ImageNet EfficientNet-Lite0 describer (one load for the module)."""
    pytest.importorskip("efficientnet_lite_pytorch")
    from vprbench.describe import build_describer

    return build_describer("efficientnet-lite0", {}, device="cpu")


@pytest.mark.parametrize(
    ("freeze", "bn", "dtype", "atol"),
    [
        (12, "frozen", torch.float32, 1e-5),
        (17, "frozen", torch.float32, 1e-5),
        # Batch statistics over 6 images of 1x2 positions amplify float32 rounding to ~1e-3
        # (rounding: in float64 the runs agree to 1e-14), so this case runs in float64.
        (12, "train", torch.float64, 1e-12),
    ],
)
@pytest.mark.slow
def test_cache_frozen_same_weights_efficientnet(
    effnet, freeze: int, bn: str, dtype: torch.dtype, atol: float
) -> None:
    rng = np.random.default_rng(freeze)
    images = rng.integers(0, 256, (6, 32, 64, 3), dtype=np.uint8)
    triplets = np.array([[0, 1, 2], [3, 4, 5], [1, 0, 4], [2, 5, 3], [4, 3, 0], [5, 2, 1]])
    # lr 0.05 moves weights by ~0.05; a larger one amplifies rounding past the tolerance
    kw = {"batch_size": 2, "lr": 0.05, "freeze": freeze, "bn": bn, "seed": 1,
          "preprocess": lambda im: effnet.preprocess(im).to(dtype)}  # fmt: skip
    model = copy.deepcopy(effnet.model).to(dtype)
    before = state(model)
    plain, cached = copy.deepcopy(model), copy.deepcopy(model)
    r_plain = train(plain, images, triplets, build_loss("TL"), **kw)
    r_cached = train(cached, images, triplets, build_loss("TL"), **kw,
                     cache_frozen=True)  # fmt: skip
    np.testing.assert_allclose(r_cached.losses, r_plain.losses, rtol=1e-5)
    assert_close(state(cached), state(plain), atol=atol)
    after = state(plain)
    changed = {k for k in after if not torch.equal(after[k], before[k])}
    trainable = [f"backbone._blocks.{i}." for i in range(freeze - 1, 16)]
    trainable += ["backbone._conv_head.", "backbone._bn1.", "aggregation."]  # the head unit
    assert changed and all(k.startswith(tuple(trainable)) for k in changed)
    assert any(k.startswith("backbone._conv_head") for k in changed)
    # The cache holds the prefix output of the 6 images: blocks 0..10 end at 112
    # channels, stride 16; block 15 at 320 channels, stride 32.
    c, stride = {12: (112, 16), 17: (320, 32)}[freeze]
    itemsize = torch.finfo(dtype).bits // 8
    assert r_cached.cache_bytes == 6 * c * (32 // stride) * (64 // stride) * itemsize
    assert r_plain.cache_bytes == 0 and r_cached.cache_seconds > 0


@pytest.mark.slow
@pytest.mark.parametrize("freeze", [24, 25])
def test_cache_frozen_same_weights_vgg16(freeze: int) -> None:
    """EigenPlaces' layout; at 25 the rest starts with an in-place ReLU on the features."""
    vgg16 = pytest.importorskip("vprbench.describe.vgg16")
    torch.manual_seed(0)
    model = vgg16.EigenPlacesNet(fc_dim=16)
    for module in model.backbone:  # He init keeps activations alive through 13 convs
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
    images = np.random.default_rng(0).integers(0, 256, (6, 32, 32, 3), dtype=np.uint8)
    triplets = np.array([[0, 1, 2], [3, 4, 5], [1, 0, 4], [2, 5, 3]])
    kw = {"batch_size": 2, "lr": 0.01, "freeze": freeze, "seed": 0}
    plain, cached = copy.deepcopy(model), copy.deepcopy(model)
    r_plain = train(plain, images, triplets, build_loss("TL"), **kw)
    r_cached = train(cached, images, triplets, build_loss("TL"), **kw, cache_frozen=True)
    assert_close(state(cached), state(plain), atol=1e-5)
    np.testing.assert_allclose(r_cached.losses, r_plain.losses, rtol=1e-5)
    before, after = state(model), state(plain)
    assert not torch.equal(after["backbone.28.weight"], before["backbone.28.weight"])
    assert torch.equal(after["backbone.21.weight"], before["backbone.21.weight"])  # conv4_3
    # pool4 / conv5_1: 512 channels at stride 16, 2 x 2 positions, float32
    assert r_cached.cache_bytes == 6 * 512 * 2 * 2 * 4


def test_split_frozen_efficientnet_keeps_block_indices(effnet) -> None:
    """In train mode (drop connect on), the split draws the same masks as the forward."""
    model = copy.deepcopy(effnet.model)
    x = torch.from_numpy(np.random.default_rng(0).normal(size=(4, 3, 32, 64)).astype(np.float32))
    model.train()
    for module in model.modules():  # BatchNorm on running statistics: rows independent
        if isinstance(module, nn.BatchNorm2d):
            module.eval()
    torch.manual_seed(0)
    with torch.no_grad():
        want = model(x)
        prefix, rest = split_frozen(model, 12)
        torch.manual_seed(0)
        got = rest(prefix(x))
        torch.manual_seed(1)
        other = model(x)
    assert torch.allclose(got, want, atol=1e-6)
    assert not torch.allclose(other, want, atol=1e-3)  # the masks do change the output


class BackboneAggregation(nn.Module):
    """The EigenPlaces layout: ``aggregation(backbone(x))``, ``backbone`` a Sequential."""

    def __init__(self, offset: float = 0.0) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.backbone = nn.Sequential(
            nn.Conv2d(3, 8, 3, padding=1), nn.ReLU(), nn.Conv2d(8, 8, 3, padding=1), nn.ReLU()
        )
        self.aggregation = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(8, 8))
        self.offset = offset

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.aggregation(self.backbone(x)) + self.offset, dim=1)


class Normalized(BackboneAggregation):
    """``BackboneAggregation`` whose aggregation ends with the L2 norm, so its forward fits."""

    def __init__(self) -> None:
        super().__init__()
        self.aggregation.append(Normalize())


class Normalize(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(x, dim=1)


@pytest.mark.parametrize(("make", "freeze"), [(tiny_model, 1), (tiny_model, 3), (Normalized, 2)])
def test_cache_frozen_same_weights_small_models(toy, make, freeze: int) -> None:
    """In float64: over 10 batch-hard steps float32 rounding grows to ~2e-5, float64's ~1e-14."""
    images, triplets = toy
    kw = {"batch_size": 8, "lr": 0.05, "seed": 2, "freeze": freeze,
          "preprocess": lambda im: to_tensor(im).double()}  # fmt: skip
    plain, cached = make().double(), make().double()
    r_plain = train(plain, images, triplets[:80], build_loss("CV_TL->BH"), **kw)
    r_cached = train(cached, images, triplets[:80], build_loss("CV_TL->BH"), **kw,
                     cache_frozen=True)  # fmt: skip
    assert_close(state(cached), state(plain), atol=1e-12)
    np.testing.assert_allclose(r_cached.losses, r_plain.losses, rtol=1e-12)
    fresh = state(make().double())
    assert any(not torch.equal(v, fresh[k]) for k, v in state(plain).items())  # it trained
    assert r_cached.cache_bytes > 0


def test_cache_frozen_resume(toy, tmp_path: Path) -> None:
    images, triplets = toy
    kw = {"batch_size": 8, "lr": 0.05, "seed": 5, "freeze": 1, "bn": "train"}
    ref = tiny_model()
    train(ref, images, triplets, build_loss("TL"), **kw, cache_frozen=True)
    model = tiny_model()
    with pytest.raises(Interrupt):
        train(model, images, triplets, build_loss("TL"), **kw, cache_frozen=True,
              checkpoint_dir=tmp_path, checkpoint_every=3, callback=stop_at(10))  # fmt: skip
    # the uncached path does not resume the cached run's checkpoints
    with pytest.raises(VPRBenchError, match="different training config"):
        train(tiny_model(), images, triplets, build_loss("TL"), **kw, checkpoint_dir=tmp_path)
    model = tiny_model()
    result = train(model, images, triplets, build_loss("TL"), **kw, cache_frozen=True,
                   checkpoint_dir=tmp_path)  # fmt: skip
    assert result.resumed_from == 9
    assert_same(state(model), state(ref))


def test_cache_frozen_off_keeps_the_config_hash(toy, tmp_path: Path) -> None:
    """freeze=0 caches nothing, and cache_frozen=False checkpoints resume as before."""
    images, triplets = toy
    kw = {"batch_size": 8, "checkpoint_dir": tmp_path}
    train(tiny_model(), images, triplets[:16], build_loss("TL"), **kw)
    again = train(tiny_model(), images, triplets[:16], build_loss("TL"), **kw, cache_frozen=True)
    assert again.resumed_from == 2 and again.cache_bytes == 0


def test_cache_frozen_errors(toy) -> None:
    images, triplets = toy
    loss = build_loss("TL")

    class Wrapped(nn.Module):  # neither kind: a forward split_frozen cannot know
        def __init__(self) -> None:
            super().__init__()
            net = tiny_model()
            self.stem, self.rest = net[:2], net[2:]

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.rest(self.stem(x))

    with pytest.raises(VPRBenchError, match="cannot split a Wrapped"):
        train(Wrapped(), images, triplets, loss, batch_size=4, freeze=1, cache_frozen=True)
    assert len(train(Wrapped(), images, triplets[:4], loss, batch_size=4, freeze=1).losses) == 1
    # the layout fits but the forward adds an offset before its L2 norm: caught by the check
    with pytest.raises(VPRBenchError, match="output differs"):
        train(BackboneAggregation(offset=3.0), images, triplets, loss, batch_size=4, freeze=2,
              cache_frozen=True)  # fmt: skip
    with pytest.raises(VPRBenchError, match="cache_frozen must be"):
        train(tiny_model(), images, triplets, loss, batch_size=4, freeze=1, cache_frozen=1)
    with pytest.raises(VPRBenchError, match="freeze must be"):
        split_frozen(tiny_model(), 9)


def test_progress_bar_shows_rate_loss_and_w(toy, capsys) -> None:
    images, triplets = toy
    train(tiny_model(), images, triplets[:32], build_loss("CV_TL->BH"), batch_size=8,
          freeze=1, cache_frozen=True, progress=True)  # fmt: skip
    err = capsys.readouterr().err
    assert "cache frozen" in err and "image" in err
    last = err.replace("\r", "\n").strip().splitlines()[-1]
    assert re.search(r"32/32 .*triplet/s, loss=\d+\.\d{4}, w=0\.000\]", last), last


# -- model selection ----------------------------------------------------------------------------


def test_select_checkpoint(tmp_path: Path) -> None:
    paths = [tmp_path / f"step_{s:06d}.pt" for s in (30, 10, 20, 40)]
    scores = {"step_000010.pt": 0.5, "step_000020.pt": 0.8, "step_000030.pt": 0.8,
              "step_000040.pt": 0.1}  # fmt: skip
    best, got = select_checkpoint(paths, lambda p: scores[p.name])
    assert best.name == "step_000030.pt"  # the tie with step 20 goes to the later one
    assert [p.name for p in got] == sorted(scores)
    assert got[best] == 0.8
    best, _ = select_checkpoint(paths[:1], lambda p: 0.0)
    assert best == paths[0]
    with pytest.raises(VPRBenchError, match="no checkpoints"):
        select_checkpoint([], lambda p: 0.0)
    with pytest.raises(VPRBenchError, match="finite"):
        select_checkpoint(paths, lambda p: float("nan"))
