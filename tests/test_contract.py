"""The plug-in contract: trainability, harness-derived fingerprints, loading, shared checks."""

from __future__ import annotations

import importlib
import sys
import textwrap
import uuid

import numpy as np
import pytest
import torch
import yaml

from vprbench.cache import DescriptorCache
from vprbench.cli import main
from vprbench.describe import DESCRIBERS, Describer, TrainableDescriber, build_describer
from vprbench.describe.contract import claims_trainable, trainability_problem
from vprbench.describe.fingerprint import code_hash, files_of, tensor_hash
from vprbench.errors import ProtocolError
from vprbench.registry import Registry
from vprbench.validate import load_protocol, parse_protocol

BASE = {"name": "c", "describers": ["raw"], "outputs": {"plots": False}}


def unique(prefix: str) -> str:
    return f"{prefix}_{uuid.uuid4().hex[:8]}"


def write_module(folder, name: str, source: str):
    path = folder / f"{name}.py"
    path.write_text(textwrap.dedent(source))
    return path


def write_protocol(folder, data, name="p.yaml"):
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


PLUGIN = """
    import numpy as np
    import torch
    from torch import nn

    from vprbench.describe import Describer, TrainableDescriber


    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            gen = torch.Generator().manual_seed(0)
            self.backbone = nn.Sequential(nn.Conv2d(3, 4, 3, stride=2), nn.ReLU())
            self.aggregation = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(4, 8))
            with torch.no_grad():
                for p in self.parameters():
                    p.copy_(torch.randn(p.shape, generator=gen))

        def forward(self, x):
            return self.aggregation(self.backbone(x))


    def _input(images):
        return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255


    class Good(TrainableDescriber):
        dim = 8

        def __init__(self, conf=None, device="auto"):
            super().__init__(conf, device)
            self.torch_device = torch.device("cpu")
            self.model = Net()

        def preprocess(self, images):
            return _input(images)


    class Undeclared(Describer):
        # a plain Describer that sets everything in __init__: checked by building it
        dim = 8

        def __init__(self, conf=None, device="auto"):
            super().__init__(conf, device)
            self.torch_device = torch.device("cpu")
            self.model = Net()

        def preprocess(self, images):
            return _input(images)

        def _describe(self, images):
            with torch.no_grad():
                return self.model(self.preprocess(images)).numpy()


    class NoDevice(Describer):
        # the issue's case: model and preprocess, no torch_device
        dim = 8

        def __init__(self, conf=None, device="auto"):
            super().__init__(conf, device)
            self.model = Net()

        def preprocess(self, images):
            return _input(images)

        def _describe(self, images):
            with torch.no_grad():
                return self.model(self.preprocess(images)).numpy()
"""


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """A plug-in module next to a protocol folder; returns (folder, module name, module)."""
    name = unique("plug")
    write_module(tmp_path, name, PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path, name, importlib.import_module(name)


# ----------------------------------------------------------------------------- trainability


def test_trainability_of_classes_and_instances(plugin):
    _, _, mod = plugin
    assert trainability_problem(mod.Good) == "" and trainability_problem(mod.Good()) == ""
    assert trainability_problem(mod.Undeclared()) == ""
    assert "no 'torch_device'" in trainability_problem(mod.NoDevice())
    assert "no 'model' and no 'torch_device'" in trainability_problem(mod.Undeclared)
    raw = DESCRIBERS.get("raw")
    assert not claims_trainable(raw) and claims_trainable(mod.NoDevice)
    for name in ("efficientnet-lite0", "eigenplaces-vgg16"):
        # the built-ins satisfy the contract without being built
        assert trainability_problem(DESCRIBERS.get(name)) == ""


def test_no_torch_device_is_an_exit_2_line_at_validate_run_and_plan(plugin, capsys, tmp_path):
    folder, name, _ = plugin
    data = {**BASE, "describers": [f"{name}:NoDevice"], "losses": ["none", "TL"]}
    path = write_protocol(folder, data)
    results = tmp_path / "results"
    for command in (["validate"], ["run", "--results", results], ["plan", "--results", results]):
        code, _, err = cli(capsys, command[0], path, *command[1:])
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "describers.0.coarse" in err and "no 'torch_device'" in err
    assert not results.exists()  # nothing written


def test_handcrafted_describers_with_a_loss_are_skipped_not_errors():
    protocol = parse_protocol(
        {**BASE, "describers": ["raw", "efficientnet-lite0"], "losses": ["TL"]}
    )
    from vprbench.matrix import expand

    matrix = expand(protocol)
    assert [c.cell_id for c in matrix.cells] == ["efficientnet-lite0 | loss=TL"]
    assert "cannot be fine-tuned" in matrix.skipped[0][1]


# ----------------------------------------------------------------------------- shared checks


def test_validate_imports_plugins_and_checks_conf_keys(tmp_path, capsys):
    path = write_protocol(tmp_path, {**BASE, "describers": ["nosuch.mod:Foo"]})
    code, _, err = cli(capsys, "validate", path)
    assert code == 2 and "describers.0.coarse.name" in err and "cannot import module" in err
    path = write_protocol(tmp_path, {**BASE, "describers": [{"name": "hog", "conf": {"cel": 16}}]})
    for command in ("validate", "run", "plan"):
        code, _, err = cli(
            capsys, command, path, *(["--results", tmp_path / "r"] * (command != "validate"))
        )
        assert code == 2, err
        assert "unknown conf key 'cel'; did you mean 'cell'?" in err
    assert not (tmp_path / "r").exists()


def test_conf_values_of_handcrafted_describers_are_checked_at_validate(tmp_path, capsys):
    bad = {**BASE, "describers": [{"name": "raw", "conf": {"size": [0, 4]}}]}
    code, _, err = cli(capsys, "validate", write_protocol(tmp_path, bad))
    assert code == 2 and "describers.0.coarse.conf" in err and "'size'" in err


def test_check_conf_does_not_build_a_trainable_describer(monkeypatch):
    cls = DESCRIBERS.get("efficientnet-lite0")

    def boom(*args, **kwargs):
        raise AssertionError("built during validation")

    monkeypatch.setattr(cls, "__init__", boom)
    parse_protocol({**BASE, "describers": ["efficientnet-lite0"], "losses": ["none", "TL"]})
    for conf, message in (
        ({"layer": 99}, "conf 'layer' must be 'head' or a block index 0..15, got 99"),
        ({"weights": "/no/such.pt"}, "weights file '/no/such.pt' not found"),
        ({"size": [8, 8]}, r"conf 'size' must be \[height, width\], integers >= 32"),
    ):
        with pytest.raises(ProtocolError, match=message):
            parse_protocol({**BASE, "describers": [{"name": "efficientnet-lite0", "conf": conf}]})
    with pytest.raises(ProtocolError, match="unknown conf key 'layr'; did you mean 'layer'"):
        parse_protocol(
            {**BASE, "describers": [{"name": "efficientnet-lite0", "conf": {"layr": 3}}]}
        )


def test_duplicate_describers_are_found_in_linear_time():
    many = [{"name": "raw", "conf": {"size": [4, 4 * (i + 1)]}} for i in range(300)]
    protocol = parse_protocol({**BASE, "describers": many})
    assert len(protocol.describers) == 300
    with pytest.raises(ProtocolError, match="duplicate entry"):
        parse_protocol({**BASE, "describers": [*many, many[7]]})


# ----------------------------------------------------------------------------- fingerprints


def test_fingerprint_follows_the_model_tensors(plugin):
    _, _, mod = plugin
    a, b = mod.Good(), mod.Good()
    assert a.fingerprint() == b.fingerprint()
    with torch.no_grad():
        b.model.aggregation[2].bias.add_(1e-3)  # "fine-tuning": an in-place update
    assert a.fingerprint() != b.fingerprint()
    b.model.load_state_dict(a.model.state_dict())  # back to the same weights
    assert a.fingerprint() == b.fingerprint()
    b.model.aggregation[2].weight = torch.nn.Parameter(a.model.aggregation[2].weight * 2)
    assert a.fingerprint() != b.fingerprint()  # a replaced tensor is seen too


def test_plugins_differing_only_in_weights_never_share_cache_entries(plugin, tmp_path):
    _, _, mod = plugin
    a, b = mod.Good(), mod.Good()
    with torch.no_grad():
        b.model.backbone[0].weight.mul_(-1)
    cache = DescriptorCache(tmp_path / "cache")
    images = np.random.default_rng(0).integers(0, 255, (3, 16, 32, 3), dtype=np.uint8)
    ids = ["i0", "i1", "i2"]
    got = {}
    for describer in (a, b):
        key = cache.key(describer.fingerprint(), "data", "none", None)
        got[describer.fingerprint()] = cache.get(
            key, ids, lambda pos, d=describer: d.describe(images[pos])
        )
    assert len(got) == 2
    first, second = got.values()
    assert not np.allclose(first, second)
    assert cache.stats.hits == 0


def test_tensor_hash_is_empty_without_a_torch_model():
    assert tensor_hash(build_describer("raw")) == ""


def test_builtin_code_hash_covers_the_vprbench_modules_it_imports():
    names = {p.name for p in files_of(DESCRIBERS.get("efficientnet-lite0"))}
    assert {"efficientnet.py", "base.py", "layers.py", "fingerprint.py"} <= names
    assert "html.py" not in names and "run.py" not in names


def test_editing_a_helper_module_changes_the_fingerprint(tmp_path, monkeypatch):
    main_name, helper = unique("model"), unique("helper")
    write_module(tmp_path, helper, "SCALE = 1.0\n")
    source = f"""
        import numpy as np
        from {helper} import SCALE
        from vprbench.describe import Describer

        class Scaled(Describer):
            dim = 3
            def _describe(self, images):
                return images.mean(axis=(1, 2)) * SCALE
    """
    write_module(tmp_path, main_name, source)
    write_module(tmp_path, unique("unrelated"), "X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    before = importlib.import_module(main_name).Scaled().fingerprint()
    names = {p.name for p in files_of(sys.modules[main_name].Scaled)}
    # its own module, the helper it imports, and the vprbench modules the base imports
    assert {f"{main_name}.py", f"{helper}.py", "base.py", "fingerprint.py"} <= names
    assert not any(n.startswith("unrelated") for n in names)
    assert "run.py" not in names and "html.py" not in names
    write_module(tmp_path, helper, "SCALE = 2.0  # edited\n")
    importlib.reload(sys.modules[helper])
    after = importlib.reload(sys.modules[main_name]).Scaled().fingerprint()
    assert before != after


def test_a_package_plugin_hashes_every_file_of_its_package(tmp_path, monkeypatch):
    pkg = unique("pkg")
    (tmp_path / pkg).mkdir()
    (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / pkg / "util.py").write_text("FACTOR = 1\n")  # never imported
    write_module(
        tmp_path / pkg,
        "model",
        "from vprbench.describe.raw import Raw\n\nclass R(Raw):\n    pass\n",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = importlib.import_module(f"{pkg}.model").R
    assert {"__init__.py", "util.py", "model.py"} <= {p.name for p in files_of(cls)}
    before = code_hash(cls)
    (tmp_path / pkg / "util.py").write_text("FACTOR = 2\n")
    cls2 = importlib.reload(sys.modules[f"{pkg}.model"]).R
    assert code_hash(cls2) != before


# ----------------------------------------------------------------------------- loading


def test_plugin_next_to_the_protocol_loads_without_pythonpath(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "proto"
    folder.mkdir()
    name = unique("nextto")
    write_module(
        folder, name, "from vprbench.describe.raw import Raw\n\nclass Mine(Raw):\n    pass\n"
    )
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    monkeypatch.setattr(sys, "path", list(sys.path))
    code, _, err = cli(
        capsys, "validate", write_protocol(folder, {**BASE, "describers": [f"{name}:Mine"]})
    )
    assert code == 0, err
    assert DESCRIBERS.origin(f"{name}:Mine") == f"module {folder / (name + '.py')}"


def test_plugin_in_the_working_directory_loads_without_pythonpath(tmp_path, monkeypatch, capsys):
    here = tmp_path / "work"
    here.mkdir()
    name = unique("incwd")
    write_module(
        here, name, "from vprbench.describe.raw import Raw\n\nclass Mine(Raw):\n    pass\n"
    )
    protocols = tmp_path / "protocols"
    protocols.mkdir()
    monkeypatch.chdir(here)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(here))])
    code, _, err = cli(
        capsys, "validate", write_protocol(protocols, {**BASE, "describers": [f"{name}:Mine"]})
    )
    assert code == 0, err


def test_a_plugin_missing_its_own_dependency_names_it(tmp_path, capsys):
    name = unique("needs")
    write_module(tmp_path, name, "import no_such_dependency_xyz\n")
    code, _, err = cli(
        capsys, "validate", write_protocol(tmp_path, {**BASE, "describers": [f"{name}:X"]})
    )
    assert code == 2 and "no_such_dependency_xyz" in err


ENTRY_POINTS = """
[vprbench.describers]
ep-raw = {mod}:EpRaw

[vprbench.losses]
ep-loss = {mod}:EpLoss

[vprbench.perturbations]
ep-noise = {mod}:EpNoise
"""

EP_MODULE = """
from torch import nn

from vprbench.describe.raw import Raw
from vprbench.perturb.builtins import GaussianNoise


class EpRaw(Raw):
    pass


class EpLoss(nn.Module):
    def forward(self, a, p, n):
        return ((a - p).norm(dim=1) - (a - n).norm(dim=1)).clamp(min=0).mean()


class EpNoise(GaussianNoise):
    pass
"""


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """A distribution 'vpb-demo' installed as a *.dist-info folder on sys.path."""
    mod = unique("epmod")
    write_module(tmp_path, mod, EP_MODULE)
    info = tmp_path / "vpb_demo-1.2.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: vpb-demo\nVersion: 1.2\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS.format(mod=mod))
    monkeypatch.syspath_prepend(str(tmp_path))
    from vprbench.losses import LOSSES
    from vprbench.perturb import PERTURBATIONS

    for registry in (DESCRIBERS, LOSSES, PERTURBATIONS):
        monkeypatch.setattr(registry, "_entries", dict(registry._entries))
        monkeypatch.setattr(registry, "_origins", dict(registry._origins))
        registry.reload_entry_points()
    return mod


def test_entry_points_register_describers_losses_and_perturbations(installed, tmp_path, capsys):
    from vprbench.losses import LOSSES, build_loss
    from vprbench.perturb import PERTURBATIONS, build_perturbation

    assert DESCRIBERS.get("ep-raw").__name__ == "EpRaw"
    assert "vpb-demo 1.2" in DESCRIBERS.origin("ep-raw")
    assert type(build_loss("ep-loss")).__name__ == "EpLoss" and "vpb-demo" in LOSSES.origin(
        "ep-loss"
    )
    assert type(build_perturbation("ep-noise", 5)).__name__ == "EpNoise"
    assert "vpb-demo" in PERTURBATIONS.origin("ep-noise")
    assert DESCRIBERS.origin("raw") == "built-in"
    code, out, _ = cli(capsys, "list")
    assert code == 0
    assert "ep-raw [entry point vprbench.describers of vpb-demo 1.2" in out
    assert (
        "raw [built-in]" in out and "ep-loss [entry point" in out and "ep-noise [entry point" in out
    )
    protocol = {**BASE, "describers": ["ep-raw"]}
    code, _, err = cli(capsys, "validate", write_protocol(tmp_path, protocol))
    assert code == 0, err


def test_fresh_registry_reads_the_plural_group(installed):
    registry = Registry("describer")
    assert "ep-raw" in registry.names()


def test_registry_refuses_a_reference_of_the_wrong_kind():
    from vprbench.errors import RegistryError

    with pytest.raises(RegistryError, match=r"not a subclass of vprbench\.describe\.Describer"):
        DESCRIBERS.get("json:loads")


def test_trainable_describer_default_describe_matches_the_model(plugin):
    _, _, mod = plugin
    d = mod.Good()
    images = np.random.default_rng(1).integers(0, 255, (5, 16, 32, 3), dtype=np.uint8)
    with torch.no_grad():
        want = d.model(d.preprocess(images)).double().numpy()
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(d.describe(images), want, atol=1e-6)
    assert isinstance(d, TrainableDescriber) and isinstance(d, Describer)


def test_protocol_folder_search_path_survives_into_run(tmp_path, capsys):
    # load_protocol registers the folder, so later imports (fine-tuning) find the module
    name = unique("later")
    write_module(
        tmp_path, name, "from vprbench.describe.raw import Raw\n\nclass L(Raw):\n    pass\n"
    )
    load_protocol(write_protocol(tmp_path, {**BASE, "describers": [f"{name}:L"]}))
    assert build_describer(f"{name}:L").describe(np.zeros((1, 16, 64, 3), np.uint8)).shape == (
        1,
        1024,
    )


def test_comments_docstrings_and_layout_do_not_change_the_code_hash(tmp_path, monkeypatch):
    name = unique("layout")
    body = "from vprbench.describe.raw import Raw\n\nclass R(Raw):\n    pass\n"
    write_module(tmp_path, name, body)
    monkeypatch.syspath_prepend(str(tmp_path))
    before = code_hash(importlib.import_module(name).R)
    write_module(tmp_path, name, '"""Docs."""\n# a comment\n' + body.replace("pass", '"""R."""'))
    same = code_hash(importlib.reload(sys.modules[name]).R)
    write_module(tmp_path, name, body.replace("pass", "version = 2"))
    changed = code_hash(importlib.reload(sys.modules[name]).R)
    assert same == before != changed
