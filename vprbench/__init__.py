"""vprbench: robustness benchmark and harness for omnidirectional visual place recognition.

``vprbench.run(protocol_or_path, overrides=[...])`` runs a protocol from Python and
returns its results (see :func:`vprbench.run.run`); ``vprbench`` / ``python -m vprbench``
is the command line.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    # ``vprbench.run`` is also the pipeline module (``from vprbench import run``); the
    # module is callable and calls its function run, so both spellings work, and the
    # heavy imports wait until a run is asked for.
    if name == "run":
        import importlib

        return importlib.import_module("vprbench.run")
    raise AttributeError(f"module 'vprbench' has no attribute {name!r}")
