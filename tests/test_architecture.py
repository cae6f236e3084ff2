"""The package keeps its shape: the import-linter contracts in pyproject.toml hold (no
import cycle between siblings at any depth; each layer imports only the layers below
it), and no module outgrows what a newcomer can hold in their head."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: lines a module may have (docs/architecture.md); generated data is data, not Python
MAX_LINES = 400


def test_import_contracts_hold():
    # in a process of its own: import-linter's logging setup disables the loggers that
    # exist already (vprbench's run log among them) for the rest of the process
    check = (
        "import sys; from importlinter.cli import lint_imports; "
        f"sys.exit(lint_imports(config_filename={str(ROOT / 'pyproject.toml')!r}, no_cache=True))"
    )
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr  # names the import that breaks it


def test_every_module_is_at_most_400_lines():
    sizes = {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for path in (ROOT / "vprbench").rglob("*.py")
    }
    over = {path: n for path, n in sizes.items() if n > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines (split by responsibility): {over}"
