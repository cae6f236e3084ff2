"""Fingerprints remembered in the cache: the built describer's, never a stale one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from tests.test_rerun import TWO_CELLS
from vprbench.cli import main
from vprbench.describe.memo import FingerprintMemo, memo_key
from vprbench.errors import VPRBenchError

pytest.importorskip("efficientnet_lite_pytorch")
torch = pytest.importorskip("torch")

from vprbench.describe.efficientnet import EfficientNetLite0, default_weights_path  # noqa: E402

# the rerun tests' tiny world, with the CNN beside a handcrafted describer
TINY = {
    **TWO_CELLS,
    "name": "tiny-memo",
    "queries": {"conditions": ["night"]},
    "describers": ["efficientnet-lite0", "raw"],
}


class Builds:
    """A build callable that counts its calls."""

    def __init__(self, conf=None):
        self.conf, self.calls = conf or {}, 0

    def __call__(self):
        self.calls += 1
        return EfficientNetLite0(self.conf, device="cpu")


@pytest.mark.slow
def test_a_remembered_fingerprint_is_the_built_describers(tmp_path):
    memo, build = FingerprintMemo(tmp_path), Builds()
    first = memo.fingerprint(EfficientNetLite0, {}, "auto", build)
    again = FingerprintMemo(tmp_path).fingerprint(EfficientNetLite0, {}, "auto", build)
    assert build.calls == 1 and first == again
    assert first == EfficientNetLite0({}, device="cpu").fingerprint()
    assert len(list((tmp_path / "fingerprints").glob("*.json"))) == 1
    # another conf or device is another key, and so another build
    memo.fingerprint(EfficientNetLite0, {"layer": 5}, "auto", Builds({"layer": 5}))
    assert memo.fingerprint(EfficientNetLite0, {}, "cpu", build) == first and build.calls == 2


@pytest.mark.slow
def test_changed_weights_are_another_key(tmp_path):
    weights = tmp_path / "w.pth"
    state = torch.load(default_weights_path(), map_location="cpu", weights_only=True)
    torch.save(state, weights)
    conf = {"weights": str(weights)}
    memo = FingerprintMemo(tmp_path / "cache")
    before = memo.fingerprint(EfficientNetLite0, conf, "auto", Builds(conf))
    key = memo_key(EfficientNetLite0, EfficientNetLite0.check_conf(conf), "auto")
    state["_conv_stem.weight"][0, 0, 0, 0] += 1.0  # one weight of one file, same path
    torch.save(state, weights)
    assert memo_key(EfficientNetLite0, EfficientNetLite0.check_conf(conf), "auto") != key
    build = Builds(conf)
    after = memo.fingerprint(EfficientNetLite0, conf, "auto", build)
    assert build.calls == 1 and after != before
    assert after == EfficientNetLite0(conf, device="cpu").fingerprint()


def test_a_library_version_is_part_of_the_key(monkeypatch):
    from importlib import metadata

    conf = EfficientNetLite0.check_conf({})
    key = memo_key(EfficientNetLite0, conf, "auto")
    real = metadata.version
    monkeypatch.setattr(metadata, "version", lambda n: "0.0" if n == "torch" else real(n))
    assert memo_key(EfficientNetLite0, conf, "auto") != key


@pytest.mark.parametrize("damage", ["edited", "truncated", "misfiled"])
def test_a_damaged_or_misfiled_entry_is_not_used(tmp_path, damage):
    memo = FingerprintMemo(tmp_path)
    memo.fingerprint(EfficientNetLite0, {}, "auto", Builds())
    (entry,) = (tmp_path / "fingerprints").glob("*.json")
    conf = {}
    if damage == "edited":
        data = json.loads(entry.read_text())
        data["fingerprint"] = "0" * 64
        entry.write_text(json.dumps(data))
    elif damage == "truncated":
        entry.write_text(entry.read_text()[:40])
    else:  # a sound entry filed under the key of another conf
        conf = {"layer": 5}
        other = memo_key(EfficientNetLite0, EfficientNetLite0.check_conf(conf), "auto")
        entry.rename(entry.with_name(f"{other}.json"))
    right = EfficientNetLite0(conf, device="cpu").fingerprint()
    build = Builds(conf)
    assert memo.fingerprint(EfficientNetLite0, conf, "auto", build) == right
    assert build.calls == 1
    # and the entry is sound again: the next look-up builds nothing
    assert memo.fingerprint(EfficientNetLite0, conf, "auto", build) == right
    assert build.calls == 1


def test_a_memo_that_cannot_be_written_costs_a_build_not_the_run(tmp_path, caplog):
    (tmp_path / "fingerprints").write_text("a file where the folder should be")
    memo, build = FingerprintMemo(tmp_path), Builds()
    right = EfficientNetLite0({}, device="cpu").fingerprint()
    assert memo.fingerprint(EfficientNetLite0, {}, "auto", build) == right
    assert memo.fingerprint(EfficientNetLite0, {}, "auto", build) == right
    assert build.calls == 2 and "fingerprint memo not written" in caplog.text


def test_a_class_without_build_inputs_is_always_built(tmp_path):
    from vprbench.describe.raw import Raw

    memo, calls = FingerprintMemo(tmp_path), []

    def build():
        calls.append(1)
        return Raw({}, device="cpu")

    assert memo.fingerprint(Raw, {}, "auto", build) == memo.fingerprint(Raw, {}, "auto", build)
    assert len(calls) == 2 and not (tmp_path / "fingerprints").exists()


@pytest.mark.slow
def test_a_rerun_of_finished_cells_imports_no_torch_and_keeps_the_tables(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(TINY))
    args = ["run", str(path), "--results", str(tmp_path / "r"), "-q"]
    assert main(args) == 0
    out = tmp_path / "r" / "tiny-memo"
    before = {p.name: p.read_bytes() for p in out.glob("*.csv")}
    probe = (
        "import sys\n"
        "from vprbench.cli import main\n"
        f"rc = main({args!r})\n"
        "print('TORCH' if 'torch' in sys.modules else 'NO-TORCH', rc)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert "NO-TORCH 0" in done.stdout
    assert "resumed 2 finished cells" in done.stdout
    assert {p.name: p.read_bytes() for p in out.glob("*.csv")} == before
    # a cell recomputed beside the remembered fingerprint gives the same records
    queries = pd.read_csv(out / "queries.csv")
    (out / "cells" / "efficientnet-lite0.csv").unlink()
    assert main(args) == 0
    again = pd.read_csv(out / "queries.csv")
    pd.testing.assert_frame_equal(
        queries.drop(columns="search_ms"), again.drop(columns="search_ms")
    )


def test_a_missing_accelerator_is_still_an_error_with_a_remembered_fingerprint(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("needs a machine without CUDA")
    from vprbench.models import Models
    from vprbench.validate import parse_protocol

    protocol = parse_protocol({**TINY, "device": "cuda"})
    conf = protocol.describers[0].fine
    FingerprintMemo(tmp_path).fingerprint(EfficientNetLite0, {}, "cuda", Builds())
    models = Models(protocol, tmp_path / "checkpoints", progress=False, cache_dir=tmp_path)
    with pytest.raises(VPRBenchError, match="CUDA is not available"):
        models.base_fingerprint(conf)


@pytest.mark.slow
def test_plan_and_run_agree_on_the_fingerprint(tmp_path):
    from vprbench.plan import plan_protocol
    from vprbench.validate import parse_protocol

    protocol = parse_protocol(TINY)
    assert main(["run", _write(tmp_path, TINY), "--results", str(tmp_path / "r"), "-q"]) == 0
    plan = plan_protocol(protocol, results_root=tmp_path / "r", measure=False)
    assert plan.to_describe == 0 and plan.finished == 2
    # and, as a rerun, the plan of a finished run builds no network to know that
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(EfficientNetLite0, "__init__", _no_build)
        plan = plan_protocol(protocol, results_root=tmp_path / "r", measure=False)
    assert plan.to_describe == 0 and plan.finished == 2


def _no_build(self, *args, **kwargs):
    raise AssertionError("the describer was built")


def _write(folder: Path, data: dict) -> str:
    path = folder / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _folder_dataset(root: Path) -> dict:
    """A folder dataset of four 64x256 images, the third of which does not decode."""
    import cv2
    import numpy as np

    (root / "env").mkdir(parents=True)
    rows = ["path,x,y,room,condition,sequence,split"]
    for i in range(4):
        image = np.random.default_rng(i).integers(0, 255, (64, 256, 3), dtype=np.uint8)
        cv2.imwrite(str(root / "env" / f"{i}.jpg"), image)
        rows.append(f"env/{i}.jpg,{i},0,r1,cloudy,s1,map")
    (root / "env" / "2.jpg").write_bytes(b"not an image")
    (root / "manifest.csv").write_text("\n".join(rows) + "\n")
    return {
        "name": "bad-image",
        "dataset": {"adapter": "folder", "environment": root.name, "params": {"root": str(root)}},
        "map": {"conditions": ["cloudy"]},
        "queries": {"conditions": ["cloudy"]},
        "describers": ["efficientnet-lite0"],
        "localization": {"mode": "global", "d": 0.5},
    }


@pytest.mark.parametrize("where", ["local", "dask"])
def test_bad_input_after_fingerprinting_leaves_no_folder(tmp_path, where, capsys):
    """The fingerprints come first; an image that does not decode fails after them, and
    the folders this run made (the cache with what it remembered) go again."""
    protocol = _write(tmp_path, _folder_dataset(tmp_path / "data"))
    extra = ["--cluster", "local:1"] if where == "dask" else []
    assert main(["run", protocol, "--results", str(tmp_path / "r"), "-q", *extra]) == 2
    assert "2.jpg" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_a_zoo_models_fingerprint_is_remembered_by_its_weights_file(tmp_path):
    from tests.test_zoo import cosplace, random_state
    from vprbench.describe.zoo import CosPlace, TorchHub

    weights = tmp_path / "c.pth"
    torch.save(random_state(cosplace(512)), weights)
    conf = {"weights": str(weights), "size": [64, 256]}
    calls = []

    def build():
        calls.append(1)
        return CosPlace(conf, device="cpu")

    memo = FingerprintMemo(tmp_path / "cache")
    first = memo.fingerprint(CosPlace, conf, "auto", build)
    assert memo.fingerprint(CosPlace, conf, "auto", build) == first and len(calls) == 1
    assert first == CosPlace(conf, device="cpu").fingerprint()
    torch.save(random_state(cosplace(512), seed=1), weights)  # other weights, same path
    assert memo.fingerprint(CosPlace, conf, "auto", build) != first and len(calls) == 2
    # a torch.hub model is built by its repository's code: never remembered
    assert TorchHub.build_inputs(TorchHub.defaults()) is None


def test_clearing_a_memo_that_cannot_be_removed_raises_nothing(tmp_path, monkeypatch):
    """A failed run clears what it remembered; a file that will not go must not replace
    the run's own error with another."""
    memo = FingerprintMemo(tmp_path)
    memo.fingerprint(EfficientNetLite0, {}, "auto", Builds())
    (entry,) = (tmp_path / "fingerprints").glob("*.json")

    def refuse(self, missing_ok=False):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "unlink", refuse)
    memo.clear()  # no exception
    assert entry.exists()
    monkeypatch.undo()
    memo.clear()
    assert not (tmp_path / "fingerprints").exists()
