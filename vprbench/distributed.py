"""Run a protocol's cells on a Dask cluster (``vprbench run P --cluster local:N`` or
``--scheduler tcp://host:port``).

Each cell of the matrix is one task, keyed by the protocol hash and the cell id (the
same content that names the cell's records), and runs :func:`vprbench.run.run_protocol`
for that cell alone on a worker: it fine-tunes what the cell needs, describes through
the shared descriptor cache and stores the cell's records under ``cells/``. Every task
is idempotent (a finished cell is recognised by its tag and skipped, caches are written
atomically), so the task of a lost worker is simply run again, by Dask, elsewhere.
When all tasks are done the client runs the protocol locally: every cell is finished,
so it only gathers the records and writes the report, and the tables are the ones a
local run writes.

Workers must see the same results and cache folders (a shared file system). Cells on a
CUDA device ask for one ``GPU`` worker resource (start such workers with
``--resources GPU=1``). Batch systems (SLURM, PBS, ...) work through ``dask-jobqueue``:
start a ``SLURMCluster``, and pass its ``scheduler_address`` to ``--scheduler``.
Dask is imported only here, only when asked for; the execution backend does not enter
the protocol hash.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from vprbench.errors import VPRBenchError
from vprbench.matrix import config_hash, expand
from vprbench.protocol import Protocol

_LOCAL = re.compile(r"^local:([1-9][0-9]*)$")


def parse_cluster(spec: str) -> int:
    """``local:N`` -> N worker processes."""
    match = _LOCAL.match(spec)
    if not match:
        raise VPRBenchError(f"--cluster: expected local:N (N worker processes), got {spec!r}")
    return int(match.group(1))


def _run_cell(payload: dict[str, Any], cell_id: str, root: str | None, cache: str | None) -> str:
    """One task: the cell's records, on whichever worker runs it."""
    from vprbench.run import run_protocol

    protocol = Protocol.model_validate(payload)
    run_protocol(
        protocol,
        results_root=None if root is None else Path(root),
        cache_dir=None if cache is None else Path(cache),
        progress=False,
        cells_only={cell_id},
    )
    return cell_id


def _wants_gpu(protocol: Protocol) -> bool:
    if protocol.device.startswith("cuda"):
        return True
    if protocol.device != "auto":
        return False
    try:
        import torch
    except ImportError:
        return False
    return torch.cuda.is_available()


def run_distributed(
    protocol: Protocol,
    *,
    scheduler: str | None = None,
    cluster: str | None = None,
    results_root: Path | None = None,
    cache_dir: Path | None = None,
    **local: Any,
) -> Any:
    """Run ``protocol``'s cells as Dask tasks, then write the report here (a RunResult).

    ``local`` goes to the final :func:`vprbench.run.run_protocol` (overrides, source,
    profile, progress).
    """
    if (scheduler is None) == (cluster is None):
        raise VPRBenchError("give exactly one of --scheduler ADDRESS and --cluster local:N")
    try:
        from dask.distributed import Client, LocalCluster, wait
    except ImportError:
        raise VPRBenchError(
            "distributed runs need dask.distributed: pip install 'dask[distributed]'"
        ) from None
    from vprbench.run import run_protocol

    matrix = expand(protocol, local.get("source", ""))
    payload = protocol.model_dump(mode="json")
    root = None if results_root is None else str(Path(results_root).absolute())
    cache = None if cache_dir is None else str(Path(cache_dir).absolute())
    resources = {"GPU": 1} if _wants_gpu(protocol) else None
    local_cluster = None
    if cluster is not None:
        local_cluster = LocalCluster(
            n_workers=parse_cluster(cluster), threads_per_worker=1, processes=True,
            dashboard_address=None, resources=resources,
        )  # fmt: skip
    try:
        with Client(local_cluster if local_cluster is not None else scheduler) as client:
            futures = []
            for cell in matrix.cells:
                key = f"vprbench-cell-{config_hash([protocol.hash(), cell.cell_id])}"
                task = (_run_cell, payload, cell.cell_id, root, cache)
                futures.append(client.submit(*task, key=key, resources=resources, retries=2))
            wait(futures)
            for future in futures:
                future.result()  # the first failed task's error, here
    finally:
        if local_cluster is not None:
            local_cluster.close()
    return run_protocol(protocol, results_root=results_root, cache_dir=cache_dir, **local)
