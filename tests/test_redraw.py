"""``vprbench report --redraw`` rewrites what follows from summary.csv and the manifest,
and nothing else: on a shipped report folder it reproduces that folder's own files."""

import shutil
from pathlib import Path

import pytest

from vprbench.cli import main
from vprbench.report.blocks import ReportError
from vprbench.report.redraw import redraw

SHIPPED = Path(__file__).resolve().parents[1] / "report" / "quickstart"


def test_redrawing_a_shipped_folder_reproduces_its_files_byte_for_byte(tmp_path):
    folder = tmp_path / "quickstart"
    shutil.copytree(SHIPPED, folder)
    written = sorted(path.relative_to(folder).as_posix() for path in redraw(folder))
    assert written == ["plots/bars.png", "results.json", "summary.md"]
    for name in written:
        assert (folder / name).read_bytes() == (SHIPPED / name).read_bytes(), name


@pytest.mark.parametrize(
    "name", ["exp1_losses", "exp2_robustness", "exp3_environments", "exp1_train_size"]
)
def test_redrawing_each_shipped_experiment_reproduces_its_figures(tmp_path, name):
    """The run and the redraw draw alike: the degradation curves keep the run's level
    labels ("128 px @ 512 (64 px here)"), read back from the manifest's protocol."""
    shipped = SHIPPED.parent / name
    folder = tmp_path / name
    shutil.copytree(shipped, folder)
    written = sorted(path.relative_to(folder).as_posix() for path in redraw(folder))
    assert any(name.startswith("plots/") for name in written)
    for name in written:
        assert (folder / name).read_bytes() == (shipped / name).read_bytes(), name


def test_redraw_refuses_a_folder_without_a_summary(tmp_path, capsys):
    with pytest.raises(ReportError, match="not a vprbench results folder"):
        redraw(tmp_path)
    assert main(["report", str(tmp_path), "--redraw"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no summary.csv" in err


def test_the_python_entry_point_is_the_runners_function():
    import vprbench
    from vprbench.api import run
    from vprbench.run import run as runner

    assert run is runner and callable(vprbench.run)
