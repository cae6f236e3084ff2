"""The run matrix: axes, zip, cell ids, skipped cells, per-environment settings, profiles."""

from __future__ import annotations

import pytest
import yaml

from vprbench.errors import ProtocolError
from vprbench.matrix import expand, resolve_setting
from vprbench.protocol import loss_label
from vprbench.validate import load_protocol, parse_protocol

BASE = {
    "name": "m",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a"},
    "describers": ["efficientnet-lite0"],
}


def proto(**extra):
    return parse_protocol({**BASE, **extra})


def test_a_protocol_without_sweeps_keeps_the_short_cell_ids():
    matrix = expand(proto(describers=["raw", "hog"]))
    assert [c.cell_id for c in matrix.cells] == ["raw", "hog"]
    cell = matrix.cells[0]
    assert cell.keys()["perturbation"] == "none" and cell.keys()["apply_to"] == "none"
    assert (cell.setting.mode, cell.setting.d) == ("hierarchical", 0.5)
    assert cell.setting.map_conditions == ("cloudy",)
    assert cell.setting.query_conditions == ("cloudy", "night", "sunny")


def test_product_of_axes_in_order():
    p = proto(
        losses=["none", "TL"],
        sweep={
            "perturbations": [
                {"name": "gaussian_noise", "levels": [0, 10]},
                {"name": "rotation", "levels": [90]},
            ],
            "train_size": [50, "all"],
            "seeds": [0, 1],
        },
    )
    matrix = expand(p)
    # every untrained cell has its single-step twin (the paper's baseline) in front of it
    assert len(matrix) == (1 + 2) * 3 * 2 * 1 * 2
    first, second = matrix.cells[:2]
    assert first.cell_id == (
        "efficientnet-lite0 | loss=single-step | gaussian_noise=0 | n=50 | seed=0"
    )
    assert second.cell_id == "efficientnet-lite0 | loss=none | gaussian_noise=0 | n=50 | seed=0"
    # paper semantics: noise on both sets; a yaw shift only on the queries
    applies = {c.perturbation.name: c.perturbation.apply_to for c in matrix.cells}
    assert applies == {"gaussian_noise": "both", "rotation": "queries"}
    assert len({c.cell_id for c in matrix.cells}) == len(matrix)


def test_zip_advances_axes_together_and_checks_lengths():
    p = proto(
        losses=["TL", "BH"],
        sweep={"seeds": [3, 4], "zip": [["losses", "seeds"]]},
    )
    pairs = [(c.losses.loss_id, c.seed) for c in expand(p).cells]
    assert pairs == [("TL", 3), ("BH", 4)]
    with pytest.raises(ProtocolError, match="equal lengths"):
        proto(losses=["TL", "BH"], sweep={"seeds": [1, 2, 3], "zip": [["losses", "seeds"]]})


def test_untrainable_describers_with_a_loss_are_skipped_with_the_reason():
    matrix = expand(proto(describers=["hog", "efficientnet-lite0"], losses=["none", "TL"]))
    assert [c.cell_id for c in matrix.cells] == [
        "hog | loss=single-step",
        "hog | loss=none",
        "efficientnet-lite0 | loss=single-step",
        "efficientnet-lite0 | loss=none",
        "efficientnet-lite0 | loss=TL",
    ]
    assert matrix.skipped == [("hog | loss=TL", "describer 'hog' cannot be fine-tuned (loss TL)")]
    with pytest.raises(ProtocolError, match="no runnable cell"):
        proto(describers=["hog"], losses=["TL"])


def test_the_paper_baseline_is_a_single_step_twin_of_the_untrained_cell():
    """Sec. 4.2: Table 5's baseline is single-step localization without fine-tuning."""
    matrix = expand(
        proto(losses=["none", "TL"], sweep={"environments": ["synth-office-a", "synth-courtyard"]})
    )
    by_id = {c.cell_id: c for c in matrix.cells}
    twin = by_id["efficientnet-lite0 | loss=single-step | env=synth-office-a"]
    untrained = by_id["efficientnet-lite0 | loss=none | env=synth-office-a"]
    assert (twin.setting.mode, untrained.setting.mode) == ("global", "hierarchical")
    assert twin.keys()["loss_fine"] == twin.keys()["loss_coarse"] == "none"
    assert (twin.keys()["mode"], untrained.keys()["mode"]) == ("global", "hierarchical")
    assert twin.model == "efficientnet-lite0 single-step"
    assert twin.config() != untrained.config()  # stored apart
    # the courtyard is single-step already: its untrained cell is the baseline, no twin
    assert "efficientnet-lite0 | loss=single-step | env=synth-courtyard" not in by_id
    assert by_id["efficientnet-lite0 | loss=none | env=synth-courtyard"].setting.mode == "global"
    # nothing to compare with (no fine-tuned loss): no twin, the gate's matrix is unchanged
    assert [c.cell_id for c in expand(proto(describers=["raw"])).cells] == ["raw"]


def test_environments_resolve_their_own_conditions_mode_and_radius():
    p = proto(sweep={"environments": ["synth-office-b", "synth-courtyard"]})
    settings = expand(p).settings
    b, court = settings["synth-office-b"], settings["synth-courtyard"]
    assert (b.mode, b.map_conditions, b.query_conditions) == (
        "hierarchical",
        ("cloudy",),
        ("cloudy", "sunny"),
    )
    assert (court.mode, court.map_conditions, court.query_conditions) == (
        "global",
        ("day",),
        ("day", "night"),
    )
    # a named condition an environment lacks fails validation, naming the environment
    with pytest.raises(ProtocolError, match="synth-office-b' has no condition 'night'"):
        proto(queries={"conditions": ["night"]}, sweep={"environments": ["synth-office-b"]})
    with pytest.raises(ProtocolError, match="needs rooms"):
        resolve_setting(proto(localization={"mode": "hierarchical"}), "synth-courtyard")


def test_loss_pairs_labels_and_models():
    p = proto(
        losses=[
            "none",
            {"coarse": "TL", "fine": "LT"},
            {"name": "CL", "margin": 0.25, "gamma": 64, "label": "circle"},
            {"curriculum": {"easy": "TL", "hard": "BH", "schedule": "cosine"}},
        ]
    )
    ids = [pair.loss_id for pair in p.losses]
    assert ids == ["none", "TL/LT", "circle", "TL->BH[schedule=cosine]"]
    assert loss_label({"name": "CL", "gamma": 64, "margin": 0.25}) == "CL[gamma=64,margin=0.25]"
    models = [c.model for c in expand(p).cells]
    assert models[:3] == [
        "efficientnet-lite0 single-step",
        "efficientnet-lite0",
        "efficientnet-lite0 TL/LT",
    ]
    with pytest.raises(ProtocolError, match=r"losses\.0\.coarse: .*unknown parameter 'margn'"):
        proto(losses=[{"name": "TL", "margn": 1}])


def test_perturbation_axes_are_validated_before_work():
    with pytest.raises(ProtocolError, match=r"sweep\.perturbations\.0: .*no parameter 'sigma'"):
        proto(
            sweep={
                "perturbations": [{"name": "gaussian_noise", "levels": [1], "params": {"sigma": 1}}]
            }
        )
    with pytest.raises(ProtocolError, match="levels must be distinct"):
        proto(sweep={"perturbations": [{"name": "occlusion", "levels": [16, 16]}]})
    p = proto(
        sweep={"perturbations": [{"albumentations": {"name": "RandomFog"}, "levels": [0, 1]}]}
    )
    cell = expand(p).cells[1]
    assert cell.perturbation.name == "albumentations"
    assert cell.perturbation.params["transform"] == "RandomFog"


def test_reference_must_name_a_model_of_the_matrix():
    with pytest.raises(ProtocolError, match=r"sweep\.reference: no model 'hog'"):
        proto(sweep={"reference": "hog"})


def test_profiles_override_keys_and_rename_the_run(tmp_path):
    raw = {
        **BASE,
        "training": {"coarse": {"triplets": 100}},
        "profiles": {"paper": {"training.coarse.triplets": 50000, "dataset.params.height": 256}},
    }
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    default = load_protocol(path)
    paper = load_protocol(path, profile="paper")
    assert default.training.coarse.triplets == 100 and default.name == "m"
    assert paper.training.coarse.triplets == 50000 and paper.name == "m-paper"
    assert paper.dataset.params == {"height": 256}
    assert paper.hash() != default.hash()
    with pytest.raises(ProtocolError, match="no profile 'gpu' \\(defined: paper\\)"):
        load_protocol(path, profile="gpu")


def test_training_enters_the_hash_only_when_something_is_trained():
    plain = proto()
    assert proto(training={"coarse": {"triplets": 7}}).hash() == plain.hash()
    trained = proto(losses=["TL"])
    assert proto(losses=["TL"], training={"coarse": {"triplets": 7}}).hash() != trained.hash()
    assert proto(sweep={"workers": 2}).hash() == plain.hash()


def test_a_losses_entry_can_carry_its_own_seeds():
    p = proto(
        losses=[
            {"name": "none", "seeds": [0, 1, 2]},
            "TL",
            {"name": "LT", "seeds": [0, 1, 2]},
            {"coarse": "CV_TL->BH", "fine": "CV_TL->LT", "label": "cv", "seeds": [1, 2]},
        ]
    )
    assert p.losses[2].coarse == "LT" and p.losses[2].loss_id == "LT"
    cells = expand(p).cells
    seeds = {}
    for cell in cells:
        seeds.setdefault(cell.losses.loss_id, []).append(cell.seed)
    # TL has no seeds of its own: the seeds axis, i.e. the protocol's seed
    assert seeds == {"single-step": [0, 1, 2], "none": [0, 1, 2], "TL": [0], "LT": [0, 1, 2],
                     "cv": [1, 2]}  # fmt: skip
    assert cells[0].cell_id == "efficientnet-lite0 | loss=single-step | seed=0"
    with pytest.raises(ProtocolError, match="per-entry seeds"):
        proto(
            losses=[{"name": "TL", "seeds": [0, 1]}, "BH"],
            sweep={"seeds": [3, 4], "zip": [["losses", "seeds"]]},
        )
