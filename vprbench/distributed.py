"""Run a protocol's units on a Dask cluster (``vprbench run P --cluster local:N`` or
``--scheduler tcp://host:port``).

The run becomes a task graph (:mod:`vprbench.graph`): fine-tuning jobs, describe chunks
(model x image set x perturbation level) and one localization task per cell, each keyed
by the content hash the caches use (checkpoint key, descriptor block key, cell tag), with
the dependencies explicit (a cell after the descriptors and models it needs). Two cells
needing the same descriptors or model share one task, and a task that already ran is a
cache hit. Every task is idempotent and writes atomically, so the task of a lost worker
is simply run again, by Dask, elsewhere. The client first claims the results folder for
the protocol (``.protocol_hash``, :mod:`vprbench.folder`; a folder of another protocol is
refused before any task runs, and tasks refuse an unclaimed folder); when all tasks are
done it runs the protocol locally: every cell is finished, so it only gathers the
records and writes the report, and the tables are the ones a local run writes.

Workers must see the same results and cache folders (a shared file system). Tasks that
run a torch model on CUDA ask for one ``GPU`` worker resource (start such workers with
``--resources GPU=1``); the others ask for none. Batch systems (SLURM, PBS, ...) work
through ``dask-jobqueue``: start a ``SLURMCluster``, and pass its ``scheduler_address``
to ``--scheduler``. Dask is imported only here, only when asked for; the execution
backend does not enter the protocol hash.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from vprbench.describe.memo import FingerprintMemo
from vprbench.errors import VPRBenchError
from vprbench.faults import clean_stale_temporaries, folder_lock, remove_if_only_lock
from vprbench.folder import MARKER, claim
from vprbench.graph import build_graph, run_unit
from vprbench.protocol import Protocol

_LOCAL = re.compile(r"^local:([1-9][0-9]*)$")


def parse_cluster(spec: str) -> int:
    """``local:N`` -> N worker processes."""
    match = _LOCAL.match(spec)
    if not match:
        raise VPRBenchError(f"--cluster: expected local:N (N worker processes), got {spec!r}")
    return int(match.group(1))


def run_distributed(
    protocol: Protocol,
    *,
    scheduler: str | None = None,
    cluster: str | None = None,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    **local: Any,
) -> Any:
    """Run ``protocol``'s task graph on Dask, then write the report here (a RunResult).

    ``local`` goes to the final :func:`vprbench.run.run_protocol` (overrides, source,
    profile, progress, overwrite, lock_timeout).
    """
    if (scheduler is None) == (cluster is None):
        raise VPRBenchError("give exactly one of --scheduler ADDRESS and --cluster local:N")
    n_workers = None if cluster is None else parse_cluster(cluster)
    try:
        from dask.distributed import Client, LocalCluster, wait
    except ImportError:
        raise VPRBenchError(
            "distributed runs need dask.distributed: pip install 'dask[distributed]'"
        ) from None
    from vprbench.run import run_protocol

    out_dir = protocol.results_dir(results_root)
    cache = Path(cache_dir or (out_dir.parent / "cache")).absolute()
    # The folder is this protocol's before any worker writes into it (another
    # protocol's folder is refused here, or cleared with --overwrite).
    created = [p for p in [out_dir, *out_dir.parents] if not p.exists()]  # innermost first
    new_cache = not cache.exists()
    try:
        with folder_lock(out_dir, "results folder", local.get("lock_timeout")):
            clean_stale_temporaries(out_dir)
            claim(out_dir, protocol.hash(), bool(local.pop("overwrite", False)))
        units = build_graph(
            protocol, results_root=results_root, cache_dir=cache, source=local.get("source", "")
        )
    except VPRBenchError:
        # bad input found while building the graph: the folders made for this run go
        # again if they hold nothing but its marker and lock (nothing half-written stays)
        if created:
            (out_dir / MARKER).unlink(missing_ok=True)
        if new_cache:  # only the fingerprints it remembered: cheap to remake
            FingerprintMemo(cache).clear()
            remove_if_only_lock(cache)
        for folder in created:
            remove_if_only_lock(folder)
            if folder.exists():
                break
        raise
    payload = protocol.model_dump(mode="json")
    root = None if results_root is None else str(Path(results_root).absolute())
    local_cluster = None
    if n_workers is not None:
        gpu = any(unit.gpu for unit in units)
        local_cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True,
            dashboard_address=None, resources={"GPU": 1} if gpu else None,
        )  # fmt: skip
    try:
        with Client(local_cluster if local_cluster is not None else scheduler) as client:
            futures: dict[str, Any] = {}
            for unit in units:
                futures[unit.key] = client.submit(
                    run_unit, payload, unit.spec, root, str(cache),
                    *(futures[k] for k in unit.deps),
                    key=unit.key, resources={"GPU": 1} if unit.gpu else None,
                    retries=2, pure=False,
                )  # fmt: skip
            wait(list(futures.values()))
            for future in futures.values():
                future.result()  # the first failed task's error, here
    finally:
        if local_cluster is not None:
            local_cluster.close()
    return run_protocol(protocol, results_root=results_root, cache_dir=cache_dir, **local)
