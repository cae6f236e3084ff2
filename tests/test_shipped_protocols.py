"""Every protocol the repository ships validates (and each of its profiles), and the
real-dataset ones fail before work with a message saying how to point at the data."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from tests.test_adapters import cold_tree, loc360_tree
from vprbench.errors import ProtocolError
from vprbench.matrix import expand
from vprbench.validate import load_protocol

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"
REAL = {"cold_exp3.yaml", "360loc_exp3.yaml"}
SYNTHETIC = sorted(p for p in PROTOCOLS.glob("*.yaml") if p.name not in REAL)


@pytest.mark.parametrize("path", SYNTHETIC, ids=lambda p: p.name)
def test_synthetic_protocols_and_profiles_validate(path):
    protocol = load_protocol(path)
    assert protocol.name == path.stem
    assert len(expand(protocol)) >= 1
    for profile in yaml.safe_load(path.read_text()).get("profiles", {}):
        assert load_protocol(path, profile=profile).name == f"{path.stem}-{profile}"


def test_exp1_matrix_is_the_ten_losses_plus_the_baseline():
    protocol = load_protocol(PROTOCOLS / "exp1_losses.yaml")
    ids = [pair.loss_id for pair in protocol.losses]
    table1 = ["TL", "LE", "LT", "SH", "BH", "CL", "AL"]
    assert ids == ["none", *table1, "CV_TL->LT", "CV_TL->BH", "CV_LT->BH"]
    paper = load_protocol(PROTOCOLS / "exp1_losses.yaml", profile="paper")
    assert paper.training.coarse.triplets == paper.training.fine.triplets == 50_000
    assert paper.training.fine.freeze == 0 and paper.dataset.params["height"] == 128


def test_exp2_levels_trimmed_for_three_seeds():
    protocol = load_protocol(PROTOCOLS / "exp2_robustness.yaml")
    axes = {a.name: a.levels for a in protocol.sweep.perturbations}
    assert axes == {
        "gaussian_noise": [0, 10, 20, 30, 50],
        "occlusion": [0, 32, 64, 128],
        "motion_blur": [1, 3, 7, 11],
    }
    assert protocol.sweep.seeds == [0, 1, 2]


CLAIM_ROWS = {"none", "LT", "CV_TL->LT", "CV_TL->BH", "CV_LT->BH", "curriculum"}


@pytest.mark.parametrize(
    "name", ["exp1_losses", "exp1_train_size", "exp2_robustness", "exp3_environments"]
)
def test_claim_rows_run_with_three_seeds_and_the_paper_parameters(name):
    protocol = load_protocol(PROTOCOLS / f"{name}.yaml")
    seeds: dict[str, set[int]] = {}
    for cell in expand(protocol).cells:
        seeds.setdefault(cell.losses.loss_id, set()).add(cell.seed)
    claimed = [loss for loss in seeds if loss in CLAIM_ROWS]
    assert "none" in claimed and len(claimed) >= 2
    assert all(len(seeds[loss]) >= 3 for loss in claimed), seeds
    for stage in ("coarse", "fine"):
        conf = getattr(protocol.training, stage)
        assert conf.params == "paper" and conf.batch_size is None  # Table 4 / 5's N


def test_exp3_runs_indoor_hierarchically_and_the_courtyard_single_step():
    settings = expand(load_protocol(PROTOCOLS / "exp3_environments.yaml")).settings
    modes = {env: s.mode for env, s in settings.items()}
    assert modes == {
        "synth-office-a": "hierarchical",
        "synth-office-b": "hierarchical",
        "synth-lab-a": "hierarchical",
        "synth-courtyard": "global",
    }


def test_cold_protocol_needs_a_root_and_validates_on_a_cold_tree(tmp_path, monkeypatch):
    monkeypatch.delenv("VPRBENCH_COLD_ROOT", raising=False)
    with pytest.raises(ProtocolError, match=r"no COLD root given.*VPRBENCH_COLD_ROOT"):
        load_protocol(PROTOCOLS / "cold_exp3.yaml")
    root = cold_tree(tmp_path / "COLD")
    protocol = load_protocol(
        PROTOCOLS / "cold_exp3.yaml",
        [f"dataset.params.root={root}", "sweep.environments=[FR-A]"],
    )
    setting = expand(protocol).settings["FR-A"]
    assert (setting.mode, setting.d, setting.map_conditions) == ("hierarchical", 0.5, ("cloudy",))
    with pytest.raises(ProtocolError, match="FR-B"):  # listed but not on disk
        load_protocol(PROTOCOLS / "cold_exp3.yaml", [f"dataset.params.root={root}"])


def test_360loc_protocol_uses_each_scene_s_radius(tmp_path, monkeypatch):
    root = tmp_path / "360Loc"
    for scene in ("atrium", "concourse"):
        loc360_tree(root, scene)
    monkeypatch.setenv("VPRBENCH_360LOC_ROOT", str(root))
    protocol = load_protocol(
        PROTOCOLS / "360loc_exp3.yaml", ["sweep.environments=[atrium, concourse]"]
    )
    settings = expand(protocol).settings
    assert {env: (s.mode, s.d) for env, s in settings.items()} == {
        "atrium": ("global", 10.0),
        "concourse": ("global", 5.0),
    }
