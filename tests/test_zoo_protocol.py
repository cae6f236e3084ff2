"""protocols/zoo.yaml: models whose weights are given run, the others are skipped, not failed."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from tests.test_zoo import cosplace, random_state
from vprbench.matrix import expand
from vprbench.protocol import load_protocol
from vprbench.run import run_protocol

ZOO = Path(__file__).resolve().parents[1] / "protocols" / "zoo.yaml"
ZOO_VARS = [
    "VPRBENCH_COSPLACE_WEIGHTS",
    "VPRBENCH_EIGENPLACES_WEIGHTS",
    "VPRBENCH_MIXVPR_WEIGHTS",
    "VPRBENCH_SALAD_WEIGHTS",
    "VPRBENCH_BOQ_WEIGHTS",
    "VPRBENCH_NETVLAD_WEIGHTS",
]


@pytest.fixture
def no_weights(monkeypatch):
    for var in ZOO_VARS:
        monkeypatch.delenv(var, raising=False)
    return monkeypatch


def test_zoo_without_weights_skips_every_zoo_model(no_weights):
    matrix = expand(load_protocol(ZOO))
    # the paper's baseline (single-step, untrained) comes with the compared losses
    assert [c.cell_id for c in matrix.cells] == [
        "efficientnet-lite0 | loss=single-step",
        "efficientnet-lite0 | loss=none",
        "curriculum CV_TL->LT | loss=CV_TL->LT",
    ]
    skipped = dict(matrix.skipped)
    assert len(skipped) == 6
    assert "VPRBENCH_SALAD_WEIGHTS not set" in skipped["salad | loss=none:salad"]
    assert load_protocol(ZOO, profile="global").localization.mode == "global"


def test_zoo_runs_what_has_weights(no_weights, tmp_path):
    path = tmp_path / "resnet50_512.pth"
    torch.save(random_state(cosplace(512)), path)
    no_weights.setenv("VPRBENCH_COSPLACE_WEIGHTS", str(path))
    raw = yaml.safe_load(ZOO.read_text())
    # hog for the cheap baseline, cosplace (weights given), salad (not given).
    raw["describers"] = ["hog", raw["describers"][2], raw["describers"][5]]
    raw["losses"] = ["none", raw["losses"][2], raw["losses"][5]]
    raw["dataset"]["params"] = {
        "height": 32,
        "width": 128,
        "map_spacing": 1.5,
        "query_spacing": 2.5,
    }
    tiny = tmp_path / "zoo.yaml"
    tiny.write_text(yaml.safe_dump(raw))
    result = run_protocol(
        load_protocol(tiny), results_root=tmp_path / "r", cache_dir=tmp_path / "c", progress=False
    )
    summary = pd.read_csv(result.out_dir / "summary.csv")
    assert set(summary["cell"]) == {
        "hog | loss=single-step",
        "hog | loss=none",
        "cosplace | loss=none:cosplace",
    }
    rows = summary[summary["cell"] == "cosplace | loss=none:cosplace"]
    assert rows["recall_at_1"].between(0, 100).all() and len(rows) == 3  # three conditions
