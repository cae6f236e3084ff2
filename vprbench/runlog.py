"""What a run tells people while it works: ``run.log`` in its folder and console lines.

Everything goes through the stdlib :mod:`logging` logger ``vprbench``. A run adds a file
handler for ``<results>/run.log`` (stage starts and ends with their times, each cell's
headline numbers, warnings, at DEBUG and above) for as long as it works; the console
handler (``configure_console``) is the CLI's and prints INFO and above by default,
WARNING with ``-q``, DEBUG with ``-v``. Python warnings are routed into the same log.
Progress bars are for an interactive terminal only: without one (CI, a pipe) or with
``--no-progress`` the console gets one line per stage and per cell instead.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOGGER = "vprbench"
LOG_FILE = "run.log"
PARTIAL_LOG = "run.log.partial"  # the log of a run still at work
FAILED_LOG = "run.failed.log"  # the log of a run that failed beside a finished one
FORMAT = "%(asctime)s %(levelname)-7s %(message)s"

log = logging.getLogger(LOGGER)


def configure_console(verbosity: int = 0) -> logging.Handler:
    """One stderr handler on the ``vprbench`` logger: -1 quiet, 0 normal, 1 verbose.

    Calling it again replaces the previous console handler (tests call ``main`` often).
    """
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    for handler in list(log.handlers):
        if getattr(handler, "_vprbench_console", False):
            log.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("vprbench: %(message)s"))
    handler.setLevel(level)
    handler._vprbench_console = True  # type: ignore[attr-defined]
    log.addHandler(handler)
    log.setLevel(logging.DEBUG)
    log.propagate = False  # the console handler prints it; a root handler would print it twice
    return handler


def show_progress(requested: bool) -> bool:
    """Bars only when asked for and stderr is a terminal (no control characters in logs)."""
    return requested and sys.stderr.isatty()


class _LogFile(logging.FileHandler):
    """A log file whose failed writes (a full disk) are dropped, not printed as a
    traceback per record: the run's own one-line error is what the user should read."""

    def handleError(self, record: logging.LogRecord) -> None:
        self.failed = True


@contextmanager
def run_log(out_dir: Path) -> Iterator[Path]:
    """Log this run to ``out_dir/run.log`` while the block runs.

    The log is written as ``run.log.partial`` and becomes ``run.log`` when the block
    finishes, or fails where no run has finished before: nothing a finished run wrote
    changes unless the new run finishes too. A run that fails beside a finished run's
    log leaves that log as it was and its own beside it, as ``run.failed.log``.
    """
    out_dir = Path(out_dir)
    path, live = out_dir / LOG_FILE, out_dir / PARTIAL_LOG
    path.parent.mkdir(parents=True, exist_ok=True)
    handler = _LogFile(live, mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter(FORMAT))
    handler.setLevel(logging.DEBUG)
    if log.level == logging.NOTSET or log.level > logging.DEBUG:
        log.setLevel(logging.DEBUG)
    warnings_logger = logging.getLogger("py.warnings")
    logging.captureWarnings(True)
    log.addHandler(handler)
    warnings_logger.addHandler(handler)
    finished = False
    try:
        yield path
        finished = True
    finally:
        log.removeHandler(handler)
        warnings_logger.removeHandler(handler)
        logging.captureWarnings(False)
        handler.close()
        target = path if finished or not path.exists() else out_dir / FAILED_LOG
        with contextlib.suppress(OSError):  # a log is not worth the run's own error
            os.replace(live, target)
            if finished:
                (out_dir / FAILED_LOG).unlink(missing_ok=True)  # of an earlier failure


@contextmanager
def stage(name: str, level: int = logging.INFO) -> Iterator[None]:
    """Log a stage's start and end with its duration."""
    log.log(level, "%s: started", name)
    start = time.perf_counter()
    try:
        yield
    except BaseException:
        log.log(level, "%s: stopped after %.1f s", name, time.perf_counter() - start)
        raise
    log.log(level, "%s: finished in %.1f s", name, time.perf_counter() - start)
