"""Runs never mix, every run logs, results.json, the Python API and the command line's
manners (--version, did you mean, python -m, help with defaults and examples)."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import warnings
from pathlib import Path

import pandas as pd
import pytest
import yaml

import vprbench
from vprbench import execute as execute_module
from vprbench.cli import main
from vprbench.folder import MARKER
from vprbench.validate import parse_protocol

TINY = {
    "name": "folder",
    "seed": 0,
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.5},
    },
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw"],
    "localization": {"mode": "hierarchical", "d": 0.5},
}


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """One CLI run into a fresh root: (root, protocol path, its stderr, its summary)."""
    root = tmp_path_factory.mktemp("folder")
    path = root / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    # the same protocol (outputs are not part of its hash) without figures, for speed
    (root / "quiet.yaml").write_text(yaml.safe_dump({**TINY, "outputs": {"plots": False}}))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):  # not a terminal, as in CI
        code = main(["run", str(path), "--results", str(root / "r")])
    assert code == 0
    summary = pd.read_csv(root / "r" / "folder" / "summary.csv")
    return root, path, err.getvalue(), summary


def _run(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_run_logs_stages_and_cells_without_a_terminal(first):
    root, _, err, _ = first
    out_dir = root / "r" / "folder"
    # not a terminal (pytest captures stderr): lines, not bars, and no control characters
    assert "\r" not in err and "\x1b" not in err
    lines = err.splitlines()
    assert any(line.startswith("vprbench: load synth-office-a: finished in") for line in lines)
    cell = next(line for line in lines if "cell 1/1 raw:" in line)
    summary = pd.read_csv(out_dir / "summary.csv").set_index("condition")
    assert f"cloudy R@1 {summary.loc['cloudy', 'recall_at_1']:.2f}%" in cell
    assert f"room {summary.loc['night', 'room_accuracy']:.2f}%" in cell
    log = (out_dir / "run.log").read_text()
    for text in ("load synth-office-a: started", "cell 1/1 raw:", "report: finished in"):
        assert text in log
    assert "cell raw: started" in log  # DEBUG lines go to the file, not the console
    assert "cell raw: started" not in err
    assert (out_dir / MARKER).read_text().strip() == json.loads(
        (out_dir / "manifest.json").read_text()
    )["protocol_hash"]


@pytest.mark.slow
def test_results_json_holds_the_summary_and_the_headline(first):
    root = first[0]
    out_dir = root / "r" / "folder"
    data = json.loads((out_dir / "results.json").read_text())
    manifest = json.loads((out_dir / "manifest.json").read_text())
    summary = pd.read_csv(out_dir / "summary.csv")
    assert data["run"]["protocol"] == "folder"
    assert data["run"]["protocol_hash"] == manifest["protocol_hash"]
    assert data["run"]["dataset"]["fingerprint"] == manifest["dataset"]["fingerprint"]
    assert len(data["summary"]) == len(summary)
    for row, (_, expected) in zip(data["summary"], summary.iterrows(), strict=True):
        assert row["cell"] == expected["cell"] and row["condition"] == expected["condition"]
        assert row["recall_at_1"] == pytest.approx(expected["recall_at_1"], abs=1e-9)
        assert row["recall_at_1_ci_low"] == pytest.approx(expected["recall_at_1_ci_low"])


@pytest.mark.slow
def test_a_run_regenerates_its_report(first):
    root = first[0]
    out_dir = root / "r" / "folder"
    html = (out_dir / "report.html").read_text()
    assert "within d = 0.5 m" in html and "data:image/png;base64," in html


def test_another_protocol_is_refused_then_overwritten(first, capsys):
    root, path = first[0], first[0] / "quiet.yaml"
    out_dir = root / "r" / "folder"
    before = (out_dir / "summary.csv").read_bytes()
    report_before = (out_dir / "report.html").read_bytes()
    code, _, err = _run(capsys, "run", path, "--results", root / "r", "--set", "localization.d=1.0")
    assert code == 2
    lines = [line for line in err.splitlines() if line.startswith("vprbench: error:")]
    assert len(lines) == 1 and "Traceback" not in err
    assert str(out_dir) in lines[0] and "--set name=" in lines[0] and "--overwrite" in lines[0]
    assert (out_dir / "summary.csv").read_bytes() == before  # nothing touched
    assert (out_dir / "report.html").read_bytes() == report_before

    stale = out_dir / "plots" / "stale.png"
    stale.parent.mkdir(exist_ok=True)
    stale.write_bytes(b"old")
    cells = sorted(p.name for p in (out_dir / "cells").iterdir())
    code, _, _ = _run(
        capsys, "run", path, "--results", root / "r", "--set", "localization.d=1.0", "--overwrite"
    )
    assert code == 0
    assert not stale.exists()  # an output of the old run
    assert sorted(p.name for p in (out_dir / "cells").iterdir()) == cells  # verified cache kept
    assert "within d = 1 m" in (out_dir / "report.html").read_text()
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["protocol"]["localization"]["d"] == 1.0
    assert "--overwrite: removed" in (out_dir / "run.log").read_text()

    # the same protocol again resumes quietly: no refusal, no overwrite needed
    code, _, err = _run(
        capsys, "run", path, "--results", root / "r", "--set", "localization.d=1.0", "-q"
    )
    assert code == 0 and err == ""  # -q: warnings and errors only


@pytest.mark.slow
@pytest.mark.filterwarnings("default")  # the warning must be emitted, to be logged
def test_warnings_reach_run_log(first, monkeypatch, capsys):
    root, path = first[0], first[0] / "quiet.yaml"
    real = execute_module.subsample_map

    def warn(*args, **kwargs):
        warnings.warn("a warning from inside the run", UserWarning, stacklevel=1)
        return real(*args, **kwargs)

    monkeypatch.setattr(execute_module, "subsample_map", warn)
    code, _, _ = _run(capsys, "run", path, "--results", root / "w", "-v")
    assert code == 0
    log = (root / "w" / "folder" / "run.log").read_text()
    assert "UserWarning: a warning from inside the run" in log


@pytest.mark.slow
def test_python_api_returns_the_run(first):
    root, path = first[0], first[0] / "quiet.yaml"
    result = vprbench.run(path, overrides=["name=api"], results=root / "api")
    assert result.out_dir == root / "api" / "api"
    cli = first[3]
    # the same protocol as the first CLI run (renamed): the same numbers
    assert list(result.summary["condition"]) == list(cli["condition"])
    for metric in ("room_accuracy", "recall_at_1", "recall_at_1_ci_low", "median_error_m"):
        assert result.summary[metric].tolist() == pytest.approx(cli[metric].tolist())
    assert len(result.queries) == result.summary["n_queries"].sum()
    assert (result.out_dir / "report.html").is_file()

    protocol = parse_protocol({**TINY, "name": "api-object"})
    again = vprbench.run(protocol, overrides=["localization.d=1.0"], results=root / "api")
    assert again.manifest["protocol"]["localization"]["d"] == 1.0
    assert again.out_dir.name == "api-object"


def test_version_and_did_you_mean(capsys):
    code, out, _ = _run(capsys, "--version")
    assert code == 0 and out.strip() == f"vprbench {vprbench.__version__}"
    code, _, err = _run(capsys, "rnu", "protocols/quickstart.yaml")
    assert (
        code == 2 and err.strip() == "vprbench: error: unknown command 'rnu'; did you mean 'run'?"
    )
    code, _, err = _run(capsys, "-q", "reprot", "x")
    assert code == 2 and "did you mean 'report'?" in err
    code, out, err = _run(capsys, "-q", "list")  # -q / -v before the sub-command too
    assert code == 0 and "describers" in out and err == ""
    code, _, err = _run(capsys, "run")  # a usage error is exit 2 as well
    assert code == 2 and "protocol" in err


def test_python_dash_m(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "vprbench", "--version"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(Path(vprbench.__file__).parent.parent), "PATH": ""},
    )
    assert done.returncode == 0 and done.stdout.strip() == f"vprbench {vprbench.__version__}"


@pytest.mark.parametrize(
    "command", ["run", "validate", "plan", "report", "gate", "bless", "list", "render"]
)
def test_every_help_has_an_example(command, capsys):
    code, out, _ = _run(capsys, command, "--help")
    assert code == 0 and "example:\n  vprbench " + command in out


def test_help_shows_defaults_and_exit_codes(capsys):
    _, out, _ = _run(capsys, "--help")
    assert "exit codes:" in out and "1    'vprbench gate' found a regression" in out
    _, out, _ = _run(capsys, "gate", "--help")
    assert "else 2)" in out and "else 0.05)" in out  # the built-in GateRules defaults
    _, out, _ = _run(capsys, "list", "--help")
    assert "perturbations and losses" in out
