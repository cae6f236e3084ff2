"""End to end through the command line on a tiny protocol."""

import json

import pandas as pd
import pytest
import yaml

from vprbench import execute as execute_module
from vprbench import run as run_module
from vprbench.cli import main
from vprbench.outputs import SUMMARY_COLUMNS

TINY = {
    "name": "tiny",
    "seed": 0,
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.5},
    },
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw", {"coarse": "fourier", "fine": "hog"}],
    "localization": {"mode": "hierarchical", "d": 0.5},
}
CELLS = ["raw", "fourier+hog"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A results root shared by the module, so the world is rendered once."""
    return tmp_path_factory.mktemp("results")


def write_protocol(tmp_path, data=TINY, name="tiny.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def run_cli(*args):
    return main([str(a) for a in args])


@pytest.mark.slow
def test_run_writes_every_output(tmp_path, root, capsys):
    code = run_cli("run", write_protocol(tmp_path), "--results", root, "--no-progress")
    assert code == 0
    out_dir = root / "tiny"
    printed = capsys.readouterr().out
    assert "Room retrieval accuracy" in printed and f"results in {out_dir}" in printed

    summary = pd.read_csv(out_dir / "summary.csv")
    assert list(summary.columns[: len(SUMMARY_COLUMNS)]) == SUMMARY_COLUMNS
    assert len(summary) == len(CELLS) * 2
    assert set(summary["cell"]) == set(CELLS)
    assert (summary["loss_coarse"] == "none").all() and (summary["perturbation"] == "none").all()
    assert (summary["level"] == 0).all() and (summary["train_size"] == "all").all()
    for col in ("room_accuracy", "recall_at_1", "recall_at_5"):
        assert summary[col].between(0, 100).all()
    assert (summary["recall_at_5"] >= summary["recall_at_1"]).all()

    queries = pd.read_csv(out_dir / "queries.csv", keep_default_na=False)
    assert len(queries) == summary["n_queries"].sum()
    for col in (
        "room_true",
        "room_pred",
        "room_pred2",
        "n_rooms_fine",
        "x_est",
        "y_est",
        "error_m",
        "correct",
        "first_correct_rank",
        "search_ms",
    ):
        assert col in queries.columns
    # summary numbers come from the per-query records
    raw_night = queries[(queries["cell"] == "raw") & (queries["condition"] == "night")]
    row = summary[(summary["cell"] == "raw") & (summary["condition"] == "night")].iloc[0]
    assert row["recall_at_1"] == pytest.approx(
        raw_night["correct"].astype(str).eq("True").mean() * 100
    )

    manifest = json.loads((out_dir / "manifest.json").read_text())
    for key in (
        "protocol",
        "protocol_hash",
        "seeds",
        "versions",
        "git",
        "dataset",
        "started",
        "finished",
        "stage_seconds",
        "peak_memory",
        "describers",
    ):
        assert key in manifest
    assert manifest["versions"]["torch"] and manifest["dataset"]["fingerprint"]
    import vprbench

    # numpy loaded before vprbench in this process: None, as the run really had it
    timeout = manifest["execution"]["openblas_thread_timeout"]
    assert timeout == vprbench.blas_thread_timeout()
    from vprbench.results import code_sha256

    assert manifest["code_sha256"] == code_sha256()  # the package that made it
    md = (out_dir / "summary.md").read_text()
    assert "| Cloudy | Night | Avg. |" in md and "Recall@1" in md
    for name in ("bars.png", "map_raw.png", "map_fourier+hog.png"):
        assert (out_dir / "plots" / name).stat().st_size > 1000
    assert not list(out_dir.rglob(".*.tmp*")) and not list(out_dir.rglob(".summary*"))


@pytest.mark.slow
def test_rerun_resumes_and_gives_the_same_tables(tmp_path, root):
    before = pd.read_csv(root / "tiny" / "summary.csv")
    result = run_module.run_protocol(
        __import__("vprbench.validate").validate.load_protocol(write_protocol(tmp_path)),
        results_root=root,
        progress=False,
    )
    assert result.skipped_cells == sorted(CELLS)
    after = pd.read_csv(root / "tiny" / "summary.csv")
    pd.testing.assert_frame_equal(
        before.drop(columns=[c for c in before if "ms" in c]),
        after.drop(columns=[c for c in after if "ms" in c]),
    )


@pytest.mark.slow
def test_interrupted_run_resumes_without_losing_or_duplicating(tmp_path, root, monkeypatch):
    data = {**TINY, "name": "tiny-interrupted"}
    path = write_protocol(tmp_path, data)
    real = execute_module.localize_cell
    calls = []

    def interrupt_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(execute_module, "localize_cell", interrupt_second)
    assert run_cli("run", path, "--results", root, "--no-progress") == 130
    out_dir = root / "tiny-interrupted"
    assert not (out_dir / "summary.csv").exists()
    assert [p.stem for p in (out_dir / "cells").glob("*.csv")] == ["raw"]

    monkeypatch.setattr(execute_module, "localize_cell", real)
    assert run_cli("run", path, "--results", root, "--no-progress") == 0
    resumed = pd.read_csv(out_dir / "queries.csv")
    reference = pd.read_csv(root / "tiny" / "queries.csv")
    assert len(resumed) == len(reference)
    assert not resumed.duplicated(["cell", "query_id"]).any()
    pd.testing.assert_frame_equal(
        resumed.drop(columns="search_ms"), reference.drop(columns="search_ms")
    )
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["cells_resumed"] == ["raw"]


@pytest.mark.slow
def test_changed_describer_code_is_not_resumed(tmp_path, root, monkeypatch):
    from vprbench.describe.raw import Raw

    data = {**TINY, "name": "tiny-changed-model"}
    path = write_protocol(tmp_path, data)
    assert run_cli("run", path, "--results", root, "--no-progress") == 0
    monkeypatch.setattr(Raw, "version", Raw.version + 1)  # as a release that changes raw
    assert run_cli("run", path, "--results", root, "--no-progress") == 0
    manifest = json.loads((root / "tiny-changed-model" / "manifest.json").read_text())
    assert manifest["cells_resumed"] == ["fourier+hog"]


@pytest.mark.slow
def test_changed_protocol_does_not_reuse_cells(tmp_path, root):
    path = write_protocol(tmp_path)
    assert (
        run_cli(
            "run",
            path,
            "--results",
            root,
            "--no-progress",
            "--set",
            "localization.d=2.0",
            "--overwrite",
        )
        == 0
    )
    summary = pd.read_csv(root / "tiny" / "summary.csv")
    manifest = json.loads((root / "tiny" / "manifest.json").read_text())
    assert manifest["cells_resumed"] == [] and manifest["overrides"] == ["localization.d=2.0"]
    assert manifest["protocol"]["localization"]["d"] == 2.0
    assert (summary["recall_at_1"] > 0).all()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"localization": {"d": -1}}, "localization.d: Input should be greater than 0"),
        ({"describers": ["rw"]}, "unknown describer 'rw'; did you mean 'raw'?"),
        ({"queries": {"conditions": ["night"], "sequences": ["nope"]}}, "queries: no query images"),
    ],
)
def test_bad_protocol_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, change, message):
    path = write_protocol(tmp_path, {**TINY, "name": "bad", **change})
    results = tmp_path / "results"
    assert run_cli("run", path, "--results", results) == 2
    err = capsys.readouterr().err
    # one error line; the run's progress lines before it (if it got as far) are not errors
    errors = [line for line in err.splitlines() if not line.startswith("vprbench: load ")]
    assert len(errors) == 1 and message in errors[0] and "Traceback" not in err
    assert not (results / "bad").exists()


def test_validate_and_list(tmp_path, capsys):
    assert run_cli("validate", write_protocol(tmp_path)) == 0
    assert "ok:" in capsys.readouterr().out
    assert run_cli("list") == 0
    out = capsys.readouterr().out
    for name in (
        "synthetic",
        "synth-office-a",
        "synth-courtyard",
        "raw",
        "hog",
        "fourier",
        "efficientnet-lite0",
    ):
        assert name in out


def test_help_on_each_subcommand(capsys):
    for command in ("run", "validate", "list", "render"):
        assert main([command, "--help"]) == 0  # main returns argparse's exit code
    assert "usage: vprbench render" in capsys.readouterr().out


@pytest.mark.slow
def test_global_mode_on_the_room_less_world(tmp_path, root):
    from vprbench.world import ENVIRONMENTS

    conditions = list(ENVIRONMENTS.get("synth-courtyard").conditions)
    data = {
        **TINY,
        "name": "tiny-courtyard",
        "dataset": {**TINY["dataset"], "environment": "synth-courtyard"},
        "map": {"conditions": conditions[:1]},
        "queries": {"conditions": conditions},
        "describers": ["fourier"],
        "localization": {"mode": "global", "d": 2.0},
    }
    assert run_cli("run", write_protocol(tmp_path, data), "--results", root, "--no-progress") == 0
    summary = pd.read_csv(root / "tiny-courtyard" / "summary.csv")
    assert summary["room_accuracy"].isna().all()
    assert set(summary["condition"]) == set(conditions)
    assert "Room retrieval" not in (root / "tiny-courtyard" / "summary.md").read_text()


@pytest.mark.slow
def test_render_writes_cold_layout_and_preview(tmp_path, capsys):
    out = tmp_path / "world"
    args = [
        "render",
        "synth-office-a",
        "--out",
        out,
        "--preview",
        "--no-progress",
        "--set",
        "height=16",
        "--set",
        "width=64",
        "--set",
        "map_spacing=2.0",
        "--set",
        "query_spacing=3.0",
    ]
    assert run_cli(*args) == 0
    printed = capsys.readouterr().out
    assert "preview:" in printed
    train = list((out / "Train").rglob("*.png"))
    assert train and all("_x" in p.name and "_y" in p.name and "_a" in p.name for p in train)
    assert (out / "TestNight").is_dir() and (out / "TestSunny").is_dir()


def test_render_rejects_unknown_world_parameter(tmp_path, capsys):
    assert run_cli("render", "synth-office-a", "--out", tmp_path, "--set", "heigth=3") == 2
    assert "heigth" in capsys.readouterr().err


def test_the_command_line_starts_without_pandas_and_lists_its_commands():
    import subprocess
    import sys

    probe = "import sys, vprbench.cli as c; c.build_parser(); print('pandas' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.stdout.strip() == "False"  # --version and --help need no pandas
    bare = subprocess.run([sys.executable, "-m", "vprbench"], capture_output=True, text=True)
    assert bare.returncode == 2
    for command in ("run", "validate", "plan", "gate", "zoo"):
        assert command in bare.stderr


def test_plan_counts_zipped_axes_once(capsys):
    from pathlib import Path

    zoo = Path(__file__).resolve().parents[1] / "protocols" / "zoo.yaml"
    assert main(["plan", str(zoo), "--no-estimate"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "(describers + losses, zipped) x 1 perturbation levels" in first
    assert "describers x" not in first


@pytest.mark.slow
def test_plan_estimates_every_stage_a_run_pays_and_prints_no_training_steps(tmp_path, capsys):
    import yaml

    from tests.test_finetune import TRAINED

    raw = {
        **TRAINED,
        "name": "plan-stages",
        "sweep": {"perturbations": [{"name": "gaussian_noise", "levels": [0, 10]}]},
        "outputs": {"plots": True},
    }
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    capsys.readouterr()
    assert main(["plan", str(path), "--results", str(tmp_path / "r")]) == 0
    captured = capsys.readouterr()
    line = next(x for x in captured.out.splitlines() if x.startswith("estimated time"))
    for stage in ("describe", "train", "load/render", "perturb", "figures"):
        assert f"{stage} " in line
    assert "not counted: the tables and the report" in line and "figure " in line
    assert "perturb gaussian_noise=10" in line and "load img" in line
    assert "train: step" not in captured.err  # its own timing probe says nothing
