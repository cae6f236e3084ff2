"""Nothing stale is reused: a result is reused only if every input that made it (code,
conf, weights, data, export) is byte-identical; anything else is recomputed.

One test per way a stale input used to slip through (issue 25): a damaged ONNX export
(the seal itself is tested in test_backend.py), a weights file read by a plug-in that no
tensor hash or declared input sees (numpy, torch, a subclass of a built-in, an entry
point), a helper module outside the plug-in's folder, and the training code.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.test_rerun import TWO_CELLS
from vprbench.describe import DESCRIBERS, build_describer
from vprbench.describe import fingerprint as fingerprint_module
from vprbench.describe.fingerprint import code_hash, code_inputs
from vprbench.describe.memo import FingerprintMemo


def unique(prefix: str) -> str:
    return f"{prefix}_{uuid.uuid4().hex[:8]}"


def write(path: Path, source: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(source))
    return path


def rewrite_in_place(path: Path, data: bytes) -> None:
    """New bytes of the same length, the modification time put back: what a date-and-size
    check cannot tell from the old file."""
    before = path.stat()
    assert len(data) == before.st_size
    path.write_bytes(data)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))


NUMPY_PLUGIN = """
    import numpy as np

    from vprbench.describe import Describer


    class NumpyNet(Describer):
        default_conf = {"weights": ""}

        def __init__(self, conf=None, device="auto"):
            super().__init__(conf, device)
            self.w = np.load(self.conf["weights"])  # (3, 4): no torch, no tensor hash

        @property
        def dim(self):
            return self.w.shape[1]

        def _describe(self, images):
            return images.reshape(len(images), -1, 3).mean(axis=1) @ self.w
"""


def numpy_weights(path: Path, scale: float) -> Path:
    w = np.arange(12, dtype=np.float64).reshape(3, 4) % 5 + 1
    np.save(path, w * np.array([1.0, scale, 1.0, 1.0]))
    return path


# ------------------------------------------------------------------------- ONNX exports


@pytest.mark.slow
def test_a_run_never_uses_a_damaged_export_and_its_manifest_says_so(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("efficientnet_lite_pytorch")
    import shutil

    import pandas as pd

    from tests.test_memo import TINY
    from vprbench.run import run_protocol
    from vprbench.validate import parse_protocol

    raw = {**TINY, "describers": ["efficientnet-lite0"], "outputs": {"plots": False}}
    first = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    (export,) = (tmp_path / "cache" / "onnx").glob("*.onnx")
    data = bytearray(export.read_bytes())
    data[len(data) // 2] ^= 0x01  # a flipped bit in its weights: it still loads and runs
    export.write_bytes(bytes(data))
    shutil.rmtree(tmp_path / "cache" / "descriptors")  # so the network runs again
    shutil.rmtree(first.out_dir / "cells")
    again = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    (entry,) = [e for e in again.manifest["recomputed"] if "ONNX export" in e["what"]]
    assert export.name in entry["what"] and "checksum mismatch" in entry["why"]
    assert export.read_bytes() != bytes(data)  # made anew
    cols = ["cell", "condition", "room_accuracy", "recall_at_1"]
    pd.testing.assert_frame_equal(again.summary[cols], first.summary[cols])


# ----------------------------------------------------------------- weights read while built


def test_a_numpy_plugins_weights_file_is_part_of_its_fingerprint(tmp_path, monkeypatch):
    name = unique("npnet")
    write(tmp_path / f"{name}.py", NUMPY_PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    weights = numpy_weights(tmp_path / "w.npy", 1.0)
    conf = {"weights": str(weights)}
    before = build_describer(f"{name}:NumpyNet", conf).fingerprint()
    assert build_describer(f"{name}:NumpyNet", conf).fingerprint() == before  # stable
    rewrite_in_place(weights, numpy_weights(tmp_path / "new.npy", 2.0).read_bytes())
    assert build_describer(f"{name}:NumpyNet", conf).fingerprint() != before


def test_a_torch_plugins_weights_file_is_part_of_its_fingerprint(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    name = unique("tnet")
    write(
        tmp_path / f"{name}.py",
        """
        import torch

        from vprbench.describe import TrainableDescriber


        class TorchNet(TrainableDescriber):
            default_conf = {"weights": ""}
            dim = 4

            def __init__(self, conf=None, device="auto"):
                super().__init__(conf, device)
                self.torch_device = torch.device("cpu")
                self.model = torch.nn.Sequential(
                    torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(), torch.nn.Linear(3, 4)
                )
                self.model.load_state_dict(torch.load(self.conf["weights"]))

            def preprocess(self, images):
                return torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    layer = torch.nn.Sequential(torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(),
                                torch.nn.Linear(3, 4))  # fmt: skip
    weights = tmp_path / "w.pt"
    torch.save(layer.state_dict(), weights)
    conf = {"weights": str(weights)}
    before = build_describer(f"{name}:TorchNet", conf).fingerprint()
    with torch.no_grad():
        layer[2].bias.add_(1.0)
    (tmp_path / "new").mkdir()  # torch.save records the file's name: the same one
    torch.save(layer.state_dict(), tmp_path / "new" / "w.pt")
    rewrite_in_place(weights, (tmp_path / "new" / "w.pt").read_bytes())
    assert build_describer(f"{name}:TorchNet", conf).fingerprint() != before


@pytest.mark.slow
def test_a_subclass_of_a_built_in_with_its_own_weights_is_never_remembered_stale(
    tmp_path, monkeypatch
):
    """The subclass inherits the built-in's declared build inputs (its ImageNet weights),
    so a rerun knows its fingerprint without building it: the file it reads on top of
    them must be checked too, or the memo hands back the old weights' fingerprint."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("efficientnet_lite_pytorch")
    name = unique("subeff")
    write(
        tmp_path / f"{name}.py",
        """
        import torch

        from vprbench.describe.efficientnet import EfficientNetLite0


        class Tuned(EfficientNetLite0):
            default_conf = {"head": ""}

            def __init__(self, conf=None, device="auto"):
                super().__init__(conf, device)
                first = next(self.model.parameters())
                first.data.copy_(torch.load(self.conf["head"]))
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = importlib.import_module(name).Tuned
    base = DESCRIBERS.get("efficientnet-lite0")({}, device="cpu")
    stem = next(base.model.parameters()).detach().clone()
    head = tmp_path / "head.pt"
    torch.save(stem, head)
    conf = {"head": str(head)}
    builds = []

    def build():
        builds.append(1)
        return cls(conf, device="cpu")

    memo = FingerprintMemo(tmp_path / "cache")
    first = memo.fingerprint(cls, conf, "auto", build)
    assert FingerprintMemo(tmp_path / "cache").fingerprint(cls, conf, "auto", build) == first
    assert len(builds) == 1  # remembered: not built again
    (tmp_path / "new").mkdir()  # torch.save records the file's name: the same one
    torch.save(stem * 2, tmp_path / "new" / "head.pt")
    rewrite_in_place(head, (tmp_path / "new" / "head.pt").read_bytes())
    after = FingerprintMemo(tmp_path / "cache").fingerprint(cls, conf, "auto", build)
    assert len(builds) == 2 and after != first
    assert after == cls(conf, device="cpu").fingerprint()


def test_an_entry_point_plugins_weights_file_is_part_of_its_fingerprint(tmp_path, monkeypatch):
    mod = unique("epnp")
    write(tmp_path / f"{mod}.py", NUMPY_PLUGIN)
    info = tmp_path / "vpb_weights-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: vpb-weights\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[vprbench.describers]\nep-numpy = {mod}:NumpyNet\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(DESCRIBERS, "_entries", dict(DESCRIBERS._entries))
    monkeypatch.setattr(DESCRIBERS, "_origins", dict(DESCRIBERS._origins))
    DESCRIBERS.reload_entry_points()
    weights = numpy_weights(tmp_path / "w.npy", 1.0)
    before = build_describer("ep-numpy", {"weights": str(weights)}).fingerprint()
    rewrite_in_place(weights, numpy_weights(tmp_path / "new.npy", 3.0).read_bytes())
    assert build_describer("ep-numpy", {"weights": str(weights)}).fingerprint() != before


def test_what_a_build_reads_from_the_installation_or_as_code_does_not_count(tmp_path):
    from vprbench.describe.reads import build_reads

    data = numpy_weights(tmp_path / "w.npy", 1.0)
    script = write(tmp_path / "helper.py", "X = 1\n")
    numpy_file = Path(np.__file__)
    reads = build_reads({str(data), str(script), str(numpy_file), "/proc/cpuinfo", "/nonexist"})
    assert list(reads) == [str(data.resolve())]


# ------------------------------------------------------------------- the rerun, end to end


def _run_cli(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vprbench", *args], capture_output=True, text=True, env=env,
        timeout=600,
    )  # fmt: skip


@pytest.mark.slow
def test_a_rerun_recomputes_the_cells_of_an_edited_helper_and_of_rewritten_weights(tmp_path):
    """A plug-in whose helper module lives in another folder on the path, reading a
    numpy weights file: editing the helper, or rewriting the weights in place, makes a
    rerun into the same folders compute its cells again; changing nothing reuses them."""
    plugins, helpers = tmp_path / "plugins", tmp_path / "lib"
    helper = unique("helper")
    write(helpers / f"{helper}.py", "OFFSET = 0.0\n")
    name = unique("helped")
    write(
        plugins / f"{name}.py",
        NUMPY_PLUGIN.replace(
            "import numpy as np\n", f"import numpy as np\n\n    from {helper} import OFFSET\n", 1
        ).replace(") @ self.w", ") @ self.w + OFFSET"),
    )
    weights = numpy_weights(tmp_path / "w.npy", 1.0)
    protocol = {
        **TWO_CELLS,
        "name": "stale",
        "queries": {"conditions": ["night"]},
        "describers": [{"name": f"{name}:NumpyNet", "conf": {"weights": str(weights)}}],
        "outputs": {"plots": False},
    }
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(protocol))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugins), str(helpers)])}
    results = tmp_path / "results"
    args = ["run", str(path), "--results", str(results), "--no-progress", "-q"]

    def run() -> dict[str, str]:
        """Run; the tag of each stored cell (a cell computed again is stored anew)."""
        done = _run_cli(args, env)
        assert done.returncode == 0, done.stderr
        return cell_tags(results / "stale")

    first = run()
    assert first and run() == first  # nothing changed: every cell reused
    write(helpers / f"{helper}.py", "OFFSET = 0.25  # edited\n")
    edited_helper = run()
    assert all(edited_helper[c] != first[c] for c in first)  # the helper's edit is seen
    rewrite_in_place(weights, numpy_weights(tmp_path / "new.npy", 4.0).read_bytes())
    rewritten = run()
    assert all(rewritten[c] != edited_helper[c] for c in first)  # so are the new bytes


def cell_tags(folder: Path) -> dict[str, str]:
    """{cell file: the tag its records were computed under}."""
    return {p.stem: json.loads(p.read_text())["tag"] for p in (folder / "cells").glob("*.json")}


# ------------------------------------------------------------------------ code of plug-ins


def test_a_helper_module_outside_the_plugins_folder_is_in_its_code_hash(tmp_path, monkeypatch):
    helper = unique("farhelper")
    write(tmp_path / "elsewhere" / f"{helper}.py", "SCALE = 1.0\n")
    name = unique("near")
    write(
        tmp_path / "plugin" / f"{name}.py",
        f"""
        from {helper} import SCALE
        from vprbench.describe.raw import Raw


        class Scaled(Raw):
            pass
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path / "elsewhere"))
    monkeypatch.syspath_prepend(str(tmp_path / "plugin"))
    cls = importlib.import_module(name).Scaled
    files, _ = code_inputs(cls)
    assert f"{helper}.py" in {p.name for p in files}
    before = code_hash(cls)
    write(tmp_path / "elsewhere" / f"{helper}.py", "SCALE = 2.0\n")
    code_hash.cache_clear()  # a new process: the code hash is computed once per process
    assert code_hash(cls) != before


def test_an_installed_distribution_counts_by_name_and_version(tmp_path, monkeypatch):
    name = unique("usesnp")
    write(
        tmp_path / f"{name}.py",
        "import numpy as np\nimport json\nfrom vprbench.describe.raw import Raw\n\n"
        "class R(Raw):\n    pass\n",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    files, dists = code_inputs(importlib.import_module(name).R)
    assert dists.get("numpy") == np.__version__
    assert not any("site-packages" in str(p) for p in files)  # not numpy's files
    assert not any(p.name == "json" or "json" in p.parts for p in files)  # the stdlib
    monkeypatch.setattr(fingerprint_module, "_distribution_versions",
                        lambda top: {"numpy": "0.0"} if top == "numpy" else None)  # fmt: skip
    assert code_inputs(importlib.import_module(name).R)[1] == {"numpy": "0.0"}


# -------------------------------------------------------------------------- training code


TRAINING_FILES = [
    "vprbench/train/sampling.py",
    "vprbench/train/trainer.py",
    "vprbench/train/select.py",
    "vprbench/train/checkpoint.py",
    "vprbench/train/prefix_cache.py",
    "vprbench/describe/freezing.py",
    "vprbench/finetune/stage.py",
    "vprbench/finetune/validation.py",
    "vprbench/losses/triplet.py",
    "vprbench/losses/curriculum.py",
    "vprbench/losses/schedule.py",
    "vprbench/losses/paramsets.py",
]


@pytest.fixture
def fresh_code_hashes():
    """Code hashes as a new process computes them (they are cached per process)."""
    fingerprint_module._modules_code_hash.cache_clear()
    code_hash.cache_clear()
    yield
    fingerprint_module._modules_code_hash.cache_clear()
    code_hash.cache_clear()


def edited(monkeypatch, relative: str) -> None:
    """Make the code hash read ``relative`` (under the repository) as if it were edited."""
    target = (Path(__file__).resolve().parents[1] / relative).resolve()
    real = fingerprint_module._file_code

    def code(path):
        out = real(path)
        return out + b"# edited" if Path(path).resolve() == target else out

    monkeypatch.setattr(fingerprint_module, "_file_code", code)
    fingerprint_module._modules_code_hash.cache_clear()


@pytest.mark.parametrize("relative", TRAINING_FILES)
def test_an_edit_to_any_module_of_the_training_path_expires_trained_results(
    relative, monkeypatch, fresh_code_hashes
):
    from vprbench.finetune import training_code

    spec = {"curriculum": {"easy": "TL", "hard": "BH"}}
    before = training_code(spec)
    edited(monkeypatch, relative)
    assert training_code(spec) != before


def test_an_edit_to_a_plugin_loss_or_to_an_unrelated_module(
    tmp_path, monkeypatch, fresh_code_hashes
):
    from vprbench.finetune import training_code

    name = unique("myloss")
    path = write(tmp_path / f"{name}.py", "from torch import nn\n\nclass L(nn.Module):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = {"curriculum": {"easy": "TL", "hard": f"{name}:L"}}
    before, builtin = training_code(spec), training_code("TL")
    assert before != builtin
    write(path, "from torch import nn\n\nclass L(nn.Module):\n    margin = 2\n")
    fingerprint_module._modules_code_hash.cache_clear()
    assert training_code(spec) != before and training_code("TL") == builtin
    edited(monkeypatch, "vprbench/report/html.py")  # not on the training path
    assert training_code("TL") == builtin


STAGE = {"triplets": 8, "batch_size": 4, "freeze": 17, "checkpoints": 1, "lr": 0.01}


@pytest.mark.slow
def test_a_rerun_after_an_edit_to_the_sampler_trains_again(
    tmp_path, monkeypatch, fresh_code_hashes
):
    pytest.importorskip("efficientnet_lite_pytorch")
    from vprbench.run import run_protocol
    from vprbench.validate import parse_protocol

    raw = {
        "name": "stale-train",
        "dataset": {
            "adapter": "synthetic",
            "environment": "synth-courtyard",
            "params": {"height": 32, "width": 128, "map_spacing": 1.5, "query_spacing": 2.0},
        },
        "queries": {"conditions": ["day"]},
        "describers": ["efficientnet-lite0"],
        "losses": [{"coarse": "TL", "fine": "TL"}],
        "training": {"coarse": STAGE, "fine": STAGE},
        "outputs": {"plots": False},
    }

    def run():
        return run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False).manifest

    folder = tmp_path / "stale-train"
    first = run()
    (trained,) = first["training"].values()
    tags, checkpoints = cell_tags(folder), sorted((folder / "checkpoints").iterdir())
    run()
    assert cell_tags(folder) == tags  # nothing changed: reused, nothing trained
    assert sorted((folder / "checkpoints").iterdir()) == checkpoints
    edited(monkeypatch, "vprbench/train/sampling.py")
    code_hash.cache_clear()
    after = run()
    (retrained,) = after["training"].values()
    assert retrained["resumed_from"] == 0 and retrained["steps"] > 0
    assert retrained["checkpoint_dir"] != trained["checkpoint_dir"]
    trained_cells = [c for c in tags if "single-step" not in c and "none" not in c]
    assert trained_cells and all(cell_tags(folder)[c] != tags[c] for c in trained_cells)


def test_the_manifest_names_the_cpu_and_its_vector_extensions():
    from vprbench.results import package_versions

    versions = package_versions()
    assert versions["cpu"] and versions["cpu"] != "unknown"
    if Path("/proc/cpuinfo").is_file() and "avx" in Path("/proc/cpuinfo").read_text():
        assert "avx" in versions["cpu_vector_extensions"].split()
