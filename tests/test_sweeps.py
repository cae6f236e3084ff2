"""End to end on tiny protocols: perturbation sweeps, the descriptor cache, resume, plan."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from vprbench.cells import subsample_map
from vprbench.plan import plan_protocol
from vprbench.run import run_protocol
from vprbench.validate import parse_protocol

WORLD = {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.0}
SWEEP = {
    "name": "sweep",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a", "params": WORLD},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw"],
    "sweep": {
        "perturbations": [
            {"name": "gaussian_noise", "levels": [0, 20]},
            {"name": "occlusion", "levels": [0, 64], "apply_to": "queries"},
        ],
    },
    "outputs": {"plots": False},
}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    protocol = parse_protocol(SWEEP)
    plan = plan_protocol(protocol, results_root=root / "r", cache_dir=root / "c", measure=False)
    cold = run_protocol(protocol, results_root=root / "r", cache_dir=root / "c", progress=False)
    return root, protocol, plan, cold


@pytest.mark.slow
def test_summary_has_the_sweep_columns_and_clean_levels_agree(swept):
    _, _, _, cold = swept
    s = cold.summary
    assert set(s["perturbation"]) == {"gaussian_noise", "occlusion"}
    assert sorted(s["level"].unique()) == [0, 20, 64]
    assert set(s["apply_to"]) == {"both", "queries"}
    clean = s[s["level"] == 0].set_index(["perturbation", "condition"])["recall_at_1"]
    # level 0 is the clean image whatever the perturbation: identical results
    assert clean["gaussian_noise"].equals(clean["occlusion"])
    for metric in ("room_accuracy", "recall_at_1"):
        assert (s[f"{metric}_ci_low"] <= s[metric]).all()
        assert (s[metric] <= s[f"{metric}_ci_high"]).all()
        assert (s[f"{metric}_ci_high"] > s[f"{metric}_ci_low"]).any()


@pytest.mark.slow
def test_bootstrap_is_paired_across_levels(swept):
    _, _, _, cold = swept
    s = cold.summary.set_index(["perturbation", "level", "condition"])
    # identical outcomes at the two clean levels -> identical intervals (same resamples)
    a, b = s.loc[("gaussian_noise", 0, "night")], s.loc[("occlusion", 0, "night")]
    assert (a["recall_at_1_ci_low"], a["recall_at_1_ci_high"]) == (
        b["recall_at_1_ci_low"],
        b["recall_at_1_ci_high"],
    )


@pytest.mark.slow
def test_cold_run_does_the_minimum_number_of_forward_passes(swept):
    _, _, plan, cold = swept
    n_map = cold.manifest["dataset"]["environments"]["synth-office-a"]["n_map"]
    n_query = sum(cold.manifest["dataset"]["environments"]["synth-office-a"]["n_queries"].values())
    # clean map + clean queries, noisy map + noisy queries, occluded queries (map shared)
    assert plan.forward_passes == 2 * (n_map + n_query) + n_query
    assert cold.manifest["cache"]["described"] == plan.forward_passes
    assert plan.to_describe == plan.forward_passes


@pytest.mark.slow
def test_warm_rerun_describes_nothing_and_gives_the_same_tables(swept):
    root, protocol, _, cold = swept
    warm = run_protocol(protocol, results_root=root / "r", cache_dir=root / "c", progress=False)
    # this run's counters (its manifest is the cold run's, kept: nothing changed)
    assert warm.invocation["cache"]["described"] == 0 and warm.manifest == cold.manifest
    assert len(warm.skipped_cells) == len(cold.summary["cell"].unique())
    pd.testing.assert_frame_equal(
        warm.summary.drop(columns=["describe_ms_per_query", "localization_ms_per_query"]),
        cold.summary.drop(columns=["describe_ms_per_query", "localization_ms_per_query"]),
    )
    again = plan_protocol(protocol, results_root=root / "r", cache_dir=root / "c", measure=False)
    assert again.to_describe == 0 and again.finished == len(cold.summary["cell"].unique())


def test_a_lost_cell_is_recomputed_from_cached_descriptors(swept):
    root, protocol, _, cold = swept
    cells = sorted((root / "r" / "sweep" / "cells").glob("*.csv"))
    cells[0].unlink()
    rerun = run_protocol(protocol, results_root=root / "r", cache_dir=root / "c", progress=False)
    assert rerun.manifest["cache"]["described"] == 0 and rerun.manifest["cache"]["hits"] > 0
    assert len(rerun.skipped_cells) == len(cold.summary["cell"].unique()) - 1
    cols = ["cell", "condition", "room_accuracy", "recall_at_1", "recall_at_1_ci_low"]
    pd.testing.assert_frame_equal(rerun.summary[cols], cold.summary[cols])


def test_robustness_table_and_manifest_are_written(swept):
    root, _, _, _ = swept
    out = root / "r" / "sweep"
    table = pd.read_csv(out / "robustness.csv")
    noise = table[(table["perturbation"] == "gaussian_noise") & (table["metric"] == "recall_at_1")]
    assert set(noise["condition"]) == {"cloudy", "night", "avg"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["protocol_hash"]) == 64 and manifest["versions"]["numpy"]
    assert manifest["seeds"]["cells"] == [0] and "git" in manifest
    assert set(manifest["cache"]) >= {"described", "hits", "recomputed"}
    assert (out / "protocol.yaml").read_text().startswith("name: sweep")


@pytest.mark.slow
def test_changed_levels_reuse_finished_cells(tmp_path):
    raw = {**SWEEP, "sweep": {"perturbations": [{"name": "motion_blur", "levels": [1, 5]}]}}
    first = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    raw["sweep"] = {"perturbations": [{"name": "motion_blur", "levels": [1, 5, 9]}]}
    # another protocol for the folder: --overwrite replaces the results, keeps the cells
    second = run_protocol(
        parse_protocol(raw), results_root=tmp_path, progress=False, overwrite=True
    )
    # only the new level is described; the two finished cells are kept
    n_images = first.manifest["cache"]["described"] // 2
    assert second.manifest["cache"]["described"] == n_images
    assert len(second.skipped_cells) == 2


def test_subsample_map_even_and_random():
    rows = pd.DataFrame({"id": [f"m{i}" for i in range(10)], "x": np.arange(10.0)})
    assert list(subsample_map(rows, 4, "even", 0)["id"]) == ["m0", "m3", "m6", "m9"]
    assert subsample_map(rows, "all", "even", 0) is rows
    a, b = subsample_map(rows, 4, "random", 1), subsample_map(rows, 4, "random", 1)
    assert list(a["id"]) == list(b["id"]) and len(set(a["id"])) == 4
    assert list(a["x"]) == sorted(a["x"])  # trajectory order kept


@pytest.mark.slow
def test_one_or_two_workers_write_identical_results(tmp_path):
    raw = {
        **SWEEP,
        "sweep": {
            "perturbations": [
                {"name": "gaussian_noise", "levels": [15]},
                {"name": "occlusion", "levels": [40]},
            ]
        },
    }
    tables = {}
    for workers in (1, 2):
        raw["sweep"]["workers"] = workers
        protocol = parse_protocol(raw)
        result = run_protocol(protocol, results_root=tmp_path / str(workers), progress=False)
        timing = [c for c in result.records.columns if c.endswith("_ms")]
        tables[workers] = (protocol.hash(), result.records.drop(columns=timing))
    assert tables[1][0] == tables[2][0]  # workers do not change what a result means
    pd.testing.assert_frame_equal(tables[1][1], tables[2][1])


def test_plan_and_report_commands(swept, capsys, tmp_path):
    import yaml

    from vprbench.cli import main

    root, _, _, _ = swept
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(SWEEP))
    args = ["--results", str(root / "r"), "--cache", str(root / "c"), "--no-estimate"]
    assert main(["plan", str(path), *args]) == 0
    out = capsys.readouterr().out
    assert "4 cells" in out and "0 still to run" in out and "4 already finished" in out
    assert main(["report", str(root / "r" / "sweep")]) == 0
    html = (root / "r" / "sweep" / "report.html").read_text()
    assert "robustness" in html.lower() and (root / "r" / "sweep" / "report.md").exists()
    assert main(["report", str(tmp_path)]) == 2  # not a results folder: bad input, one line
    assert "not a vprbench results folder" in capsys.readouterr().err


def test_plan_and_run_name_the_same_field_for_an_empty_map(tmp_path):
    from vprbench.errors import ProtocolError

    protocol = parse_protocol({**SWEEP, "map": {"sequences": ["no-such-sequence"]}})
    with pytest.raises(ProtocolError) as planned:
        plan_protocol(
            protocol, results_root=tmp_path / "r", cache_dir=tmp_path / "c", measure=False
        )
    with pytest.raises(ProtocolError) as ran:
        run_protocol(
            protocol, results_root=tmp_path / "r", cache_dir=tmp_path / "c", progress=False
        )
    assert str(planned.value) == str(ran.value)
    assert str(ran.value).startswith("map: no map images")
