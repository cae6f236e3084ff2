"""The regression gate: verdict rules on hand-built runs, and end to end through the CLI."""

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
import yaml

from vprbench.cli import main
from vprbench.gate import (
    BASELINE_COLUMNS,
    GateMismatch,
    GateRules,
    Run,
    bless,
    compare,
    junit_xml,
    markdown,
)


def make_run(outcomes, protocol_hash="h", fingerprint="f", rooms=None):
    """A Run with one cell per condition; outcomes: {condition: bool array (recall@1)}."""
    frames = []
    for condition, correct in outcomes.items():
        n = len(correct)
        frames.append(
            pd.DataFrame(
                {
                    "cell": "raw",
                    "model": "raw",
                    "describer_coarse": "raw",
                    "describer_fine": "raw",
                    "loss_coarse": "none",
                    "loss_fine": "none",
                    "perturbation": "none",
                    "level": 0,
                    "apply_to": "none",
                    "train_size": "all",
                    "environment": "env",
                    "seed": 0,
                    "condition": condition,
                    "query_id": [f"{condition}/{i}" for i in range(n)],
                    "room_correct": correct if rooms is None else rooms[condition],
                    "correct": correct,
                    "first_correct_rank": np.where(correct, 1, 0),
                }
            )
        )
    queries = pd.concat(frames, ignore_index=True)
    queries["top5"] = queries["first_correct_rank"].between(1, 5)
    manifest = {"protocol_hash": protocol_hash, "dataset": {"fingerprint": fingerprint}}
    return Run(path=None, manifest=manifest, queries=queries)


def flips(n, worse, start=0):
    """n correct outcomes, with ``worse`` of them turned wrong."""
    out = np.ones(n, bool)
    out[start : start + worse] = False
    return out


def test_identical_runs_pass_with_zero_difference():
    base = make_run({"night": flips(100, 30)})
    result = compare(base, base, GateRules())
    assert not result.failed
    assert (result.table["difference"] == 0).all()
    assert (result.table["p_value"] == 1).all()
    assert (result.table[["ci_low", "ci_high"]].to_numpy() == 0).all()


def test_a_large_significant_drop_fails_and_names_the_cell():
    base = make_run({"cloudy": flips(200, 10), "night": flips(200, 10)})
    cur = make_run({"cloudy": flips(200, 10), "night": flips(200, 50)})
    result = compare(base, cur, GateRules(metrics=["recall_at_1"]))
    assert result.failed
    failed = result.table[result.table["verdict"] == "FAIL"]
    assert failed["cell"].tolist() == ["raw / env / night"]
    row = failed.iloc[0]
    assert row["difference"] == pytest.approx(-20.0)
    assert row["worse"] == 40 and row["better"] == 0
    assert row["ci_high"] < 0
    # two comparisons: Holm multiplies the smallest p by 2
    assert row["p_holm"] == pytest.approx(min(1.0, 2 * 0.5**40))


def test_a_few_flipped_queries_do_not_flap():
    # 2 of 200 queries flip (1 point): neither beyond max_drop nor significant
    base = make_run({"night": flips(200, 10)})
    cur = make_run({"night": flips(200, 12)})
    assert not compare(base, cur, GateRules()).failed


@pytest.mark.parametrize(
    "rules, failed",
    [
        (GateRules(max_drop=2.0, alpha=0.05, require="all"), False),  # 3 > 2 but p = 0.125
        (GateRules(max_drop=2.0, alpha=0.05, require="any"), True),
        (GateRules(max_drop=2.0, alpha=None), True),
        (GateRules(max_drop=None, alpha=0.05), False),
        (GateRules(max_drop=None, alpha=0.2), True),
        (GateRules(max_drop=10.0, alpha=None), False),
    ],
)
def test_rule_combinations(rules, failed):
    # recall drops 3 points on 100 queries: b = 3, c = 0, one-sided p = 2^-3 = 0.125
    base = make_run({"night": flips(100, 0)})
    cur = make_run({"night": flips(100, 3)})
    rules = rules.model_copy(update={"metrics": ["recall_at_1"]})
    result = compare(base, cur, rules)
    assert result.table["p_value"].iloc[0] == pytest.approx(0.125)
    assert result.failed is failed


def test_improvements_are_never_failures():
    base = make_run({"night": flips(100, 50)})
    cur = make_run({"night": flips(100, 0)})
    result = compare(base, cur, GateRules(max_drop=0.0, alpha=0.99, require="any"))
    assert set(result.table["verdict"]) == {"improved"} and not result.failed


def test_a_gain_within_noise_is_a_pass_not_an_improvement():
    # recall rises 3 points on 100 queries: c = 3, b = 0, one-sided p = 2^-3 = 0.125
    base = make_run({"night": flips(100, 3)})
    cur = make_run({"night": flips(100, 0)})
    rules = GateRules(max_drop=2.0, alpha=0.05, metrics=["recall_at_1"])
    row = compare(base, cur, rules).table.iloc[0]
    assert row["difference"] == pytest.approx(3.0) and row["p_value_better"] == pytest.approx(0.125)
    assert row["verdict"] == "pass"
    # the same gain on 1,000 queries with 30 flips is significant: improved
    big = compare(make_run({"night": flips(1000, 30)}), make_run({"night": flips(1000, 0)}), rules)
    assert big.table["verdict"].tolist() == ["improved"]


def test_mismatches_are_refused_unless_allowed():
    base = make_run({"night": flips(50, 5)})
    with pytest.raises(GateMismatch, match="protocol hash differs"):
        compare(base, make_run({"night": flips(50, 5)}, protocol_hash="other"), GateRules())
    with pytest.raises(GateMismatch, match="dataset fingerprint differs"):
        compare(base, make_run({"night": flips(50, 5)}, fingerprint="other"), GateRules())
    fewer = make_run({"night": flips(40, 5)})
    with pytest.raises(GateMismatch, match="query sets differ"):
        compare(base, fewer, GateRules())
    result = compare(base, fewer, GateRules(), allow_mismatch=True)
    assert (result.table["n_queries"] == 40).all() and result.mismatches


def test_missing_cells_are_reported():
    base = make_run({"night": flips(50, 5), "sunny": flips(50, 5)})
    cur = make_run({"night": flips(50, 5), "cloudy": flips(50, 5)})
    with pytest.raises(GateMismatch, match="cannot judge incomplete evidence: only in"):
        compare(base, cur, GateRules())
    result = compare(base, cur, GateRules(), allow_missing=True)
    assert "only in baseline: raw / env / sunny" in result.missing
    assert "only in current: raw / env / cloudy" in result.missing
    text = markdown(result, GateRules())
    assert "## Missing cells" in text and "only in current" in text


def test_junit_xml_lists_one_case_per_comparison():
    base = make_run({"cloudy": flips(200, 0), "night": flips(200, 0)})
    cur = make_run({"cloudy": flips(200, 0), "night": flips(200, 60)})
    result = compare(base, cur, GateRules())
    suite = ET.fromstring(junit_xml(result, GateRules()))
    assert suite.get("tests") == "4" and suite.get("failures") == "2"
    failures = suite.findall(".//failure")
    assert {f.get("message") for f in failures} == {
        "room_accuracy dropped 30.00 points",
        "recall_at_1 dropped 30.00 points",
    }


# ----------------------------------------------------------------------------- end to end

TINY = {
    "name": "tiny-gate",
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.0},
    },
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "sunny"]},
    "describers": ["fourier", {"name": "tests.plugins:DegradableRaw", "label": "model"}],
    "localization": {"mode": "hierarchical", "d": 0.5},
    "gate": {"max_drop": 2.0, "alpha": 0.05},
}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("gate")
    protocol = root / "tiny-gate.yaml"
    protocol.write_text(yaml.safe_dump(TINY))
    cache = root / "cache"
    base = ["run", str(protocol), "--no-progress", "--cache", str(cache)]
    assert main([*base, "--results", str(root / "a")]) == 0
    assert main(["bless", str(root / "a" / "tiny-gate"), "--to", str(root / "baseline")]) == 0
    return root, protocol, base


@pytest.mark.slow
def test_bless_stores_outcomes_and_manifest(workspace):
    root, _, _ = workspace
    stored = pd.read_csv(root / "baseline" / "queries.csv")
    assert list(stored.columns) == BASELINE_COLUMNS
    manifest = json.loads((root / "baseline" / "manifest.json").read_text())
    assert manifest["protocol"]["name"] == "tiny-gate"
    current = pd.read_csv(root / "a" / "tiny-gate" / "queries.csv")
    assert len(stored) == len(current) and set(stored["cell"]) == {"fourier", "model"}
    # blessing again replaces the baseline atomically and leaves no staging folder
    bless(root / "a" / "tiny-gate", root / "baseline")
    assert sorted(p.name for p in root.iterdir() if p.name.startswith(".")) == []


@pytest.mark.slow
def test_identical_rerun_passes(workspace, capsys):
    root, _, base = workspace
    assert main([*base, "--results", str(root / "b")]) == 0
    code = main(["gate", str(root / "b" / "tiny-gate"), "--baseline", str(root / "baseline")])
    out = capsys.readouterr().out
    assert code == 0
    assert "0 of 8 comparisons failed" in out
    assert (root / "b" / "tiny-gate" / "gate" / "junit.xml").exists()


@pytest.mark.slow
def test_degraded_model_fails_with_exit_1_naming_the_cells(workspace, capsys, monkeypatch):
    root, _, base = workspace
    monkeypatch.setenv("VPRBENCH_TEST_DEGRADE", "1")
    # The switch changes outputs but not the describer's code or conf, so its fingerprint
    # (the descriptor cache key) is unchanged: run on a fresh cache, as CI does.
    fresh = [*base[:-1], str(root / "cache-degraded")]
    assert main([*fresh, "--results", str(root / "c")]) == 0
    capsys.readouterr()
    code = main(["gate", str(root / "c" / "tiny-gate"), "--baseline", str(root / "baseline")])
    captured = capsys.readouterr()
    assert code == 1
    assert re.search(r"model / synth-office-a / \w+: recall_at_1", captured.err)
    assert "fourier" not in captured.err  # the untouched describer passes
    table = pd.read_csv(root / "c" / "tiny-gate" / "gate" / "gate.csv")
    assert set(table.loc[table["verdict"] == "FAIL", "cell"].str.split(" / ").str[0]) == {"model"}


@pytest.mark.slow
def test_mismatched_protocol_exits_2(workspace, capsys):
    root, _, base = workspace
    assert main([*base, "--results", str(root / "d"), "--set", "localization.d=1.0"]) == 0
    capsys.readouterr()
    code = main(["gate", str(root / "d" / "tiny-gate"), "--baseline", str(root / "baseline")])
    err = capsys.readouterr().err
    assert code == 2 and "protocol hash differs" in err and err.count("\n") == 1


@pytest.mark.slow
def test_gate_usage_errors_exit_2(workspace, tmp_path, capsys):
    root, _, _ = workspace
    assert main(["gate", str(tmp_path), "--baseline", str(root / "baseline")]) == 2
    assert "not a results folder" in capsys.readouterr().err
    run_dir, baseline = str(root / "a" / "tiny-gate"), str(root / "baseline")
    code = main(["gate", run_dir, "--baseline", baseline, "--alpha", "2"])
    assert code == 2 and "gate rules" in capsys.readouterr().err


@pytest.mark.slow
def test_a_stripped_seal_is_judged_only_when_the_user_says_so(workspace, tmp_path, capsys):
    import shutil

    root, _, _ = workspace
    stripped = tmp_path / "stripped"
    shutil.copytree(root / "baseline", stripped)
    manifest = json.loads((stripped / "manifest.json").read_text())
    for key in ("sha256", "files_sha256"):
        manifest.pop(key)
    (stripped / "manifest.json").write_text(json.dumps(manifest))
    queries = stripped / "queries.csv"  # now edited, as a stripped seal allows
    queries.write_text(queries.read_text().replace("False", "True"))
    run_dir = str(root / "a" / "tiny-gate")
    capsys.readouterr()
    assert main(["gate", run_dir, "--baseline", str(stripped)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no seal" in err and "--allow-unsealed" in err
    report = tmp_path / "report"
    code = main(["gate", run_dir, "--baseline", str(stripped), "--allow-unsealed",
                 "--report", str(report)])  # fmt: skip
    assert code in (0, 1)
    out = capsys.readouterr().out
    assert "judged without a seal (--allow-unsealed)" in out and str(stripped) in out
    junit = (report / "junit.xml").read_text()
    assert 'name="allow-unsealed"' in junit and str(stripped) in junit
    # a folder sealed without a digest of its queries is unsealed too
    manifest = json.loads((root / "baseline" / "manifest.json").read_text())
    manifest.pop("files_sha256")
    from vprbench.integrity import seal

    half = tmp_path / "half"
    shutil.copytree(root / "baseline", half)
    (half / "manifest.json").write_text(json.dumps(seal(manifest)))
    assert main(["gate", run_dir, "--baseline", str(half)]) == 2
    assert "no seal" in capsys.readouterr().err
