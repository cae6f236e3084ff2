"""vprbench: robustness benchmark and harness for omnidirectional visual place recognition.

``vprbench.run(protocol_or_path, overrides=[...])`` runs a protocol from Python and
returns its results (see :func:`vprbench.run.run`); ``vprbench`` / ``python -m vprbench``
is the command line.
"""

from __future__ import annotations

import os
import sys
from typing import Any

__version__ = "0.1.0"

#: numpy's OpenBLAS keeps its idle threads spinning for 2^28 cycles (about 0.1 s) after
#: every call, on the cores that faiss's OpenMP threads need for the next search: beside
#: them faiss searched about half as fast (docs/benchmarks.md, "Exact search"). 2^20
#: cycles (well under a millisecond) still bridge back-to-back numpy calls. OpenBLAS
#: reads the variable when numpy loads, so it is set here, before anything imports
#: numpy; a value already in the environment wins.
BLAS_THREAD_TIMEOUT = "20"
_BLAS_TIMEOUT_SET = "numpy" not in sys.modules or "OPENBLAS_THREAD_TIMEOUT" in os.environ
os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", BLAS_THREAD_TIMEOUT)


def blas_thread_timeout() -> str | None:
    """The OpenBLAS idle-thread timeout numpy runs with, or None where numpy was imported
    before vprbench without one (its OpenBLAS then keeps the default 2^28 cycles)."""
    return os.environ["OPENBLAS_THREAD_TIMEOUT"] if _BLAS_TIMEOUT_SET else None


def __getattr__(name: str) -> Any:
    # ``vprbench.run`` is also the pipeline module (``from vprbench import run``); the
    # module is callable and calls its function run, so both spellings work, and the
    # heavy imports wait until a run is asked for.
    if name == "run":
        import importlib

        return importlib.import_module("vprbench.run")
    raise AttributeError(f"module 'vprbench' has no attribute {name!r}")
