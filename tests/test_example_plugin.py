"""The example plug-in (examples/tiny_plugin) end to end: untrained, fine-tuned, swept, gated.

It runs from another working directory without PYTHONPATH, as a user would: the
protocol's folder is where its ``tiny_model:TinyCNN`` and ``tiny_loss:...`` come from.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

from vprbench.cli import main

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "tiny_plugin"
PROTOCOL = EXAMPLE / "protocol.yaml"
FAST = ["--set", "queries.conditions=[cloudy]", "--no-progress"]


def cli(capsys, *args) -> int:
    code = main([str(a) for a in args])
    _, err = capsys.readouterr()
    assert "Traceback" not in err
    return code


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The example run twice (the second resumes) from an unrelated working directory."""
    root = tmp_path_factory.mktemp("example")
    mp = pytest.MonkeyPatch()
    mp.chdir(root)
    mp.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() != EXAMPLE])
    results, cache = root / "results", root / "cache"
    args = ["run", PROTOCOL, "--results", results, "--cache", cache, *FAST]
    try:
        first = main([str(a) for a in args])
        manifest1 = json.loads((results / "tiny-plugin" / "manifest.json").read_text())
        second = main([str(a) for a in args])
        manifest2 = json.loads((results / "tiny-plugin" / "manifest.json").read_text())
    finally:
        mp.undo()
    return root, results / "tiny-plugin", (first, second), (manifest1, manifest2)


def test_example_validates(capsys):
    assert cli(capsys, "validate", PROTOCOL) == 0


@pytest.mark.slow
def test_untrained_and_fine_tuned_cells_of_the_sweep(runs):
    _, out, codes, _ = runs
    assert codes == (0, 0)
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["loss_fine"]) == {"none", "tiny_loss:SoftMarginTriplet[scale=4.0]"}
    # the paper's baseline (single-step, untrained) comes with the compared losses
    assert set(summary["model"]) == {
        "tiny_model:TinyCNN",
        "tiny_model:TinyCNN single-step",
        "tiny_model:TinyCNN SMT",
    }
    assert sorted(set(summary["level"])) == [0, 40]  # the perturbation axis
    assert len(summary) == 6  # 3 models x 2 levels x 1 condition


@pytest.mark.slow
def test_fine_tuning_changes_the_fingerprint_and_the_numbers(runs):
    _, out, _, (manifest, _) = runs
    sys.path.append(str(EXAMPLE))
    try:
        from tiny_model import TinyCNN
    finally:
        sys.path.remove(str(EXAMPLE))
    untrained = TinyCNN(device="cpu").fingerprint()
    trained = {e["fingerprint"] for e in manifest["training"].values()}
    assert len(trained) == 2 and untrained not in trained  # coarse and fine models moved
    # The trained models missed the descriptor cache: each described its own images.
    env = next(iter(manifest["dataset"]["environments"].values()))
    images = env["n_map"] + sum(env["n_queries"].values())
    assert manifest["cache"]["described"] >= 3 * 2 * images  # 3 models x 2 noise levels
    records = pd.read_csv(out / "queries.csv")
    hierarchical = records["mode"] == "hierarchical"
    none = records[hierarchical & (records["loss_fine"] == "none")].reset_index(drop=True)
    smt = records[records["loss_fine"] != "none"].reset_index(drop=True)
    assert len(none) == len(smt) > 0
    differs = (none["error_m"] - smt["error_m"]).abs() > 1e-9
    assert differs.any()  # the fine-tuned rows are not the untrained rows


@pytest.mark.slow
def test_a_rerun_resumes_every_cell_without_training(runs):
    _, out, _, (first, second) = runs
    # nothing computed, nothing changed: the first run's manifest is kept as it was
    assert second == first
    log = (out / "run.log").read_text()
    assert "0 cells to run, 6 finished before" in log and "fine-tuning" not in log


def test_the_example_is_gated_against_a_baseline_it_blessed(runs, capsys):
    root, out, _, _ = runs
    baseline = root / "baseline"
    assert cli(capsys, "bless", out, "--to", baseline) == 0
    assert cli(capsys, "gate", out, "--baseline", baseline, "--report", root / "gate") == 0
    assert (root / "gate" / "gate.md").is_file()
