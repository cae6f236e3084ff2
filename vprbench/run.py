"""The local runner: claim and lock the folders, execute every cell, write the results.

    protocol -> matrix -> execute (per cell: select -> train -> describe -> localize ->
    score -> write) -> outputs -> manifest -> report

The cells run through :func:`vprbench.execute.run_cells`, as a Dask cell task runs them
(:mod:`vprbench.graph`); this module adds what only a whole run does: the folders' locks
and claim, ``run.log``, the tables and figures, the manifest and the report. It also
holds :func:`run`, the Python entry point (``vprbench.run(...)``).

Each finished cell's per-query records are stored under ``cells/`` as soon as the cell
ends, tagged with a hash of everything the cell depends on (its config, the dataset
fingerprint, the untrained describers' fingerprints); a rerun (after a crash or Ctrl-C,
or with more levels added to a sweep) skips those cells and ends with the same tables.
Descriptors go through the on-disk :class:`~vprbench.cache.DescriptorCache`, so no
image is described twice by the same model under the same perturbation.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import types
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from vprbench import blas_thread_timeout
from vprbench import cells as cell_steps
from vprbench.cache import DescriptorCache
from vprbench.describe.backend import thread_count, tune_allocator
from vprbench.describe.memo import FingerprintMemo
from vprbench.errors import VPRBenchError
from vprbench.execute import new_state, run_cells
from vprbench.faults import clean_stale_temporaries, folder_lock, remove_if_only_lock
from vprbench.folder import MARKER, claim
from vprbench.integrity import seal
from vprbench.manifest import build_manifest
from vprbench.matrix import Matrix, expand
from vprbench.metrics import CELL_KEYS
from vprbench.output_index import RUN_ONLY, unchanged_manifest
from vprbench.outputs import write_outputs
from vprbench.overlay import usable_cache
from vprbench.protocol import Protocol, apply_overrides, apply_profile
from vprbench.results import write_json, write_results_json, write_text
from vprbench.runlog import LOG_FILE, log, run_log
from vprbench.runlog import stage as log_stage
from vprbench.timing import StageTimer as _Timer  # stages exclusive: render inside describe
from vprbench.validate import load_protocol, parse_protocol

__all__ = ["RunResult", "run", "run_protocol"]

logger = logging.getLogger(__name__)


@dataclass
class RunResult:
    """A finished run: ``summary`` (one row per cell and condition), ``records`` (one row
    per query; also as ``queries``), the results folder ``out_dir`` and its manifest."""

    out_dir: Path
    summary: pd.DataFrame
    records: pd.DataFrame
    files: list[Path] = field(default_factory=list)
    skipped_cells: list[str] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    #: This invocation's own clock and counters (stage_seconds, cache, ...): the same as
    #: the manifest's, except after a rerun that changed nothing, which keeps the manifest
    #: of the run that made the outputs.
    invocation: dict[str, Any] = field(default_factory=dict)

    @property
    def queries(self) -> pd.DataFrame:
        """The per-query records (``queries.csv``)."""
        return self.records


def _check_counts(records: pd.DataFrame, datasets: dict[str, dict[str, Any]]) -> None:
    """Every (cell, condition) holds one record per query of its condition, no more, no less."""
    groups = records.groupby([*CELL_KEYS, "condition"], sort=False, dropna=False)
    for key, group in groups:
        parts = dict(zip([*CELL_KEYS, "condition"], key, strict=True))
        expected = datasets[parts["environment"]]["n_queries"].get(parts["condition"])
        if expected != len(group) or group["query_id"].duplicated().any():
            raise VPRBenchError(
                f"cell {parts['cell']} / {parts['condition']}: {len(group)} records for "
                f"{expected} queries; the results folder is inconsistent (rerun)"
            )


def run_protocol(
    protocol: Protocol,
    *,
    overrides: list[str] | None = None,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
    source: str = "",
    profile: str | None = None,
    overwrite: bool = False,
    lock_timeout: float | None = None,
    cache_overlay: Path | None = None,
) -> RunResult:
    """Run every cell of ``protocol`` and write its results folder; return the summary.

    The results folder and the cache are checked to be writable and locked first
    (``vprbench.faults``): another run of them waits, or gives up after ``lock_timeout``
    seconds; then the temporaries a killed run left there are removed. The folder
    belongs to the protocol's hash: another protocol's folder is refused
    (:class:`~vprbench.folder.FolderInUse`, exit 2) unless ``overwrite`` clears its old
    outputs first. ``run.log`` records the run; the report is rewritten at the end.

    A cache on a read-only disk (or any cache, with ``cache_overlay``) is read, never
    written: what it holds is reused and what is missing goes to ``cache_overlay``, or,
    without one, to a temporary folder removed afterwards (:mod:`vprbench.overlay`).
    """
    out_dir = protocol.results_dir(results_root)
    cache_dir = Path(cache_dir or (out_dir.parent / "cache"))
    with usable_cache(cache_dir, cache_overlay) as cache_dir:
        return _claimed_run(protocol, out_dir, cache_dir, overrides, progress, source,
                            profile, overwrite, lock_timeout)  # fmt: skip


def _claimed_run(
    protocol: Protocol,
    out_dir: Path,
    cache_dir: Path,
    overrides: list[str] | None,
    progress: bool,
    source: str,
    profile: str | None,
    overwrite: bool,
    lock_timeout: float | None,
) -> RunResult:
    """Lock and claim the folders, run, and on a failure leave nothing half-made."""
    created = [p for p in [out_dir, *out_dir.parents] if not p.exists()]  # innermost first
    new_cache = not cache_dir.exists()
    try:
        with contextlib.ExitStack() as locks:
            for folder, what in ((out_dir, "results folder"), (cache_dir, "cache")):
                if folder.resolve() != out_dir.resolve() or what == "results folder":
                    locks.enter_context(folder_lock(folder, what, lock_timeout))
                clean_stale_temporaries(folder)
            removed = claim(out_dir, protocol.hash(), overwrite)
            return _logged_run(protocol, out_dir, removed, overrides, cache_dir, progress,
                               source, profile)  # fmt: skip
    except BaseException as exc:
        # bad input found on the way (a describer that cannot be built, no images for a
        # selection) or an interruption before any cell: the folders this run created go
        # again if they hold nothing else than its marker, log and lock, so nothing
        # half-written stays
        if created and isinstance(exc, VPRBenchError):
            for name in (MARKER, LOG_FILE):
                with contextlib.suppress(OSError):  # e.g. the folder could not be made
                    (out_dir / name).unlink(missing_ok=True)
        if new_cache:  # remembered fingerprints are cheap to remake: they go with it
            FingerprintMemo(cache_dir).clear()
            remove_if_only_lock(cache_dir)
        for folder in created:
            remove_if_only_lock(folder)
            if folder.exists():
                break  # not empty: something else was written, keep it
        raise


def _logged_run(
    protocol: Protocol,
    out_dir: Path,
    removed: list[Path],
    overrides: list[str] | None,
    cache_dir: Path,
    progress: bool,
    source: str,
    profile: str | None,
) -> RunResult:
    with run_log(out_dir):
        if removed:
            log.info("--overwrite: removed %d old outputs from %s", len(removed), out_dir)
        log.debug("run %s (protocol hash %s) into %s", protocol.name, protocol.hash()[:12], out_dir)
        try:
            result = _run(protocol, out_dir, overrides, cache_dir, progress, source, profile)
        finally:
            # a local run's last map is not needed after it; a Dask worker's task (which
            # does not come here) keeps it for the next cell of the same map
            cell_steps.LOCALIZERS.clear()
        log.info("results in %s (%d files)", out_dir, len(result.files))
        return result


def _run(
    protocol: Protocol,
    out_dir: Path,
    overrides: list[str] | None,
    cache_dir: Path,
    progress: bool,
    source: str,
    profile: str | None,
) -> RunResult:
    started = datetime.now(timezone.utc)
    timer = _Timer()
    # applied to torch when a cell is to run: a rerun of finished cells imports no torch
    threads = thread_count(protocol.describe.threads)
    allocator = tune_allocator()  # no mmap/munmap of every large activation
    cache = DescriptorCache(cache_dir / "descriptors")
    matrix: Matrix = expand(protocol, source)
    state = new_state(protocol)
    done = run_cells(protocol, matrix, out_dir, cache_dir, cache, timer, progress, state)
    with timer("report"), log_stage("summary and figures"):
        records = pd.concat([done[c.cell_id] for c in matrix.cells], ignore_index=True)
        _check_counts(records, state["datasets"])
        summary, files = write_outputs(protocol, matrix, out_dir, records, state)
        as_run = yaml.safe_dump(protocol.model_dump(mode="json"), sort_keys=False)
        files.append(write_text(out_dir / "protocol.yaml", as_run))
    resumed = sorted(set(done) - set(state["ran"]))
    manifest = build_manifest(
        protocol, matrix, state, out_dir, cache, timer,
        source=source, profile=profile, overrides=overrides, started=started,
        execution={"threads": threads, "glibc_no_mmap": allocator,
                   "openblas_thread_timeout": blas_thread_timeout()}, resumed=resumed,
    )  # fmt: skip
    invocation = {k: manifest[k] for k in RUN_ONLY if k in manifest}
    kept = None if state["ran"] else unchanged_manifest(out_dir / "manifest.json", manifest)
    if kept is None:
        manifest = seal(manifest)  # what the file holds, as a kept manifest would be
        files.append(write_json(out_dir / "manifest.json", manifest))
    else:  # nothing computed, nothing changed: the manifest of the run that made the outputs
        log.info(
            "nothing computed, no input changed: the manifest of the run finished %s "
            "kept as it was", kept["finished"],
        )  # fmt: skip
        manifest = kept
        files.append(out_dir / "manifest.json")
    files.append(write_results_json(out_dir / "results.json", summary, manifest))
    with log_stage("report"):
        from vprbench.report.html import write_report

        files += write_report(out_dir)
    return RunResult(out_dir, summary, records, files, resumed, manifest, invocation)


def run(
    protocol_or_path: Protocol | str | Path,
    overrides: list[str] | None = None,
    *,
    results: str | Path | None = None,
    cache: str | Path | None = None,
    profile: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
) -> RunResult:
    """Run a protocol and return a :class:`~vprbench.run.RunResult`.

    ``protocol_or_path``: a :class:`~vprbench.protocol.Protocol` or a protocol YAML file.
    ``overrides``: ``"key.path=value"`` strings, as ``--set`` (value parsed as YAML).
    ``results``: the results root (default: the protocol's ``outputs.dir``); ``cache``:
    the render/descriptor cache (default ``<results>/cache``). ``profile``: apply the
    protocol's ``profiles.<name>``. The result has ``summary`` and ``queries``
    (DataFrames), ``out_dir`` (the results folder) and ``manifest``.
    """
    overrides = list(overrides or [])
    if isinstance(protocol_or_path, Protocol):
        source = "<protocol>"
        protocol = protocol_or_path
        if overrides or profile:
            raw = protocol.model_dump(mode="json")
            if profile:
                raw = apply_profile(raw, profile, source)
            protocol = parse_protocol(apply_overrides(raw, overrides, source), source)
        source = ""
    else:
        protocol = load_protocol(protocol_or_path, overrides, profile=profile)
        source = str(protocol_or_path)
    return run_protocol(
        protocol,
        overrides=overrides,
        results_root=Path(results) if results is not None else None,
        cache_dir=Path(cache) if cache is not None else None,
        progress=progress,
        source=source,
        profile=profile,
        overwrite=overwrite,
    )


class _CallableModule(types.ModuleType):
    """``vprbench.run`` is this module once it is imported: calling it runs the API."""

    def __call__(self, *args: Any, **kwargs: Any) -> RunResult:
        return run(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
