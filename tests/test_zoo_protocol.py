"""protocols/zoo.yaml: models whose weights are given run, the others are skipped, not failed."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from tests.test_zoo import cosplace, random_state
from vprbench.matrix import expand
from vprbench.run import run_protocol
from vprbench.validate import load_protocol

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
        "efficientnet-lite0 | loss=CV_TL->LT",
    ]
    skipped = dict(matrix.skipped)
    assert len(skipped) == 12  # each zoo model as released, and its single-step baseline
    assert "VPRBENCH_SALAD_WEIGHTS not set" in skipped["salad | loss=none"]
    assert "salad | loss=single-step" in skipped
    assert load_protocol(ZOO, profile="global").localization.mode == "global"


@pytest.mark.slow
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
    # no loss is compared (every entry none), so no single-step baseline is added
    assert set(summary["cell"]) == {"hog | loss=none", "cosplace | loss=none"}
    rows = summary[summary["cell"] == "cosplace | loss=none"]
    assert rows["recall_at_1"].between(0, 100).all() and len(rows) == 3  # three conditions
    # which checkpoint made the numbers: manifest, cell records and report name it
    import hashlib
    import json

    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    ((label, weights),) = result.manifest["weights"].items()
    assert weights["sha256"] == digest and weights["path"] == str(path.resolve())
    assert weights["given"] == "${VPRBENCH_COSPLACE_WEIGHTS}" and weights["bytes"] > 0
    sidecars = [json.loads(p.read_text()) for p in (result.out_dir / "cells").glob("*.json")]
    assert {json.dumps(m.get("weights")) for m in sidecars} == {"{}", json.dumps({label: digest})}
    assert digest in (result.out_dir / "report.md").read_text()


@pytest.mark.slow
def test_validate_refuses_a_weights_file_that_run_refuses(no_weights, tmp_path, capsys):
    from vprbench.cli import main

    good = tmp_path / "resnet50_512.pth"
    torch.save(random_state(cosplace(512)), good)
    cases = {
        str(tmp_path / "missing.pth"): "weights file '.*missing.pth' not found",
        str(good): "first bad key 'backbone.*' has shape|first bad key",  # fc_dim 2048 given
    }
    for weights, message in cases.items():
        raw = {
            "name": "w",
            "describers": [{"name": "cosplace", "conf": {"weights": weights, "fc_dim": 2048}}],
        }
        protocol = tmp_path / "p.yaml"
        protocol.write_text(yaml.safe_dump(raw))
        for command in ("validate", "plan"):
            args = [command, str(protocol)] + (["--no-estimate"] if command == "plan" else [])
            assert main(args) == 2
            (line,) = capsys.readouterr().err.strip().splitlines()
            assert str(protocol) in line and "describers.0.coarse.conf" in line, line
            assert re.search(message, line), line
