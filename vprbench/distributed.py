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
through ``dask-jobqueue``: ``--cluster slurm:N[,partition=P,cores=C,memory=M,gpus=G,...]``
submits N worker jobs from this process (:func:`slurm_cluster`; a job lost mid-run, by
``scancel`` or its walltime, is submitted again), or start a ``SLURMCluster`` yourself
and pass its ``scheduler_address`` to ``--scheduler``. Dask is imported only here, only
when asked for; the execution backend does not enter the protocol hash.
"""

from __future__ import annotations

import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vprbench.describe.memo import FingerprintMemo
from vprbench.errors import VPRBenchError
from vprbench.faults import clean_stale_temporaries, folder_lock, remove_if_only_lock
from vprbench.folder import MARKER, claim
from vprbench.graph import build_graph, prerender, run_unit
from vprbench.protocol import Protocol

_LOCAL = re.compile(r"^local:([1-9][0-9]*)$")
_SLURM = re.compile(r"^slurm:([1-9][0-9]*)((?:,[a-z_]+=[^,=]+)*)$")
#: ``slurm:N,key=value`` keys -> what they set (dask-jobqueue's SLURMCluster arguments;
#: anything else comes from the dask config's ``jobqueue.slurm`` section)
SLURM_OPTIONS = {
    "partition": "queue (sbatch -p)",
    "account": "account (sbatch -A)",
    "cores": "cores per job (threads of its one worker; default 1)",
    "memory": "memory per job (default 4GB)",
    "walltime": "walltime per job (HH:MM:SS)",
    "gpus": "GPUs per job (--gres=gpu:G, and worker resource GPU=G)",
    "logs": "folder of the jobs' output (default: slurm-logs beside the cache)",
}
CLUSTER_FORMS = "local:N (N worker processes) or slurm:N[,key=value...] (N SLURM jobs)"


@dataclass(frozen=True)
class ClusterSpec:
    """A parsed ``--cluster``: ``kind`` local or slurm, ``n`` workers or jobs, options."""

    kind: str
    n: int
    options: dict[str, str] = field(default_factory=dict)


def parse_cluster(spec: str) -> ClusterSpec:
    """``local:N`` -> N worker processes; ``slurm:N,key=value...`` -> N SLURM jobs."""
    match = _LOCAL.match(spec)
    if match:
        return ClusterSpec("local", int(match.group(1)))
    match = _SLURM.match(spec)
    if not match:
        raise VPRBenchError(f"--cluster: expected {CLUSTER_FORMS}, got {spec!r}")
    options = dict(item.split("=", 1) for item in match.group(2).split(",") if item)
    unknown = sorted(set(options) - set(SLURM_OPTIONS))
    if unknown:
        raise VPRBenchError(
            f"--cluster {spec!r}: unknown option {unknown[0]!r}; expected one of "
            + ", ".join(SLURM_OPTIONS)
        )
    for key in ("cores", "gpus"):
        if key in options and not options[key].isdigit():
            raise VPRBenchError(f"--cluster {spec!r}: {key} must be a whole number")
    return ClusterSpec("slurm", int(match.group(1)), options)


#: what a local worker process would import first; the forkserver imports it once
PRELOAD = ["distributed", "numpy", "pandas", "torch", "onnxruntime", "vprbench.graph"]
PRELOAD += ["vprbench.execute", "vprbench.cells", "vprbench.describe", "vprbench.localize"]
#: and when the run fine-tunes: the optimizer's first construction imports torch._dynamo
#: (8.6 s of a 17.6 s training task in each worker, profiled on the loaded machine)
PRELOAD_TRAINING = ["torch.optim", "torch._dynamo", "vprbench.finetune"]


def start_forkserver(training: bool = True) -> None:
    """Start the forkserver local workers fork from, with its imports, now: it imports
    torch and vprbench (about 4.5 s on the quiet 2-core development machine) on the
    other core while this process imports, validates the protocol, builds the graph and
    renders; no worker starts until the graph is built (:func:`local_cluster`). When
    ``training`` is unknown yet it preloads the optimizer's imports too."""
    import multiprocessing
    from multiprocessing import forkserver

    preload = PRELOAD + (PRELOAD_TRAINING if training else [])
    multiprocessing.get_context("forkserver").set_forkserver_preload(preload)
    forkserver.ensure_running()


def local_cluster(n: int, training: bool = False) -> Any:
    """A LocalCluster of ``n`` one-thread worker processes, forked from a forkserver that
    has imported torch and vprbench once (spawned workers import them each, about 15 s
    of wall on the loaded 2-core development machine; the forkserver never runs torch,
    so no OpenMP pool is forked). Each worker offers one ``GPU``: tasks that ask for it
    (CUDA work) run one at a time per worker, the others ask for none."""
    import dask
    from dask.distributed import LocalCluster
    from distributed.utils import get_mp_context

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        preload = PRELOAD + (PRELOAD_TRAINING if training else [])
        get_mp_context().set_forkserver_preload(preload)  # unless start_forkserver ran
        return LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            resources={"GPU": 1},
        )  # fmt: skip


def slurm_cluster(spec: ClusterSpec, *, gpu: bool, logs: Path) -> Any:
    """A dask-jobqueue SLURMCluster of ``spec.n`` one-worker jobs (not yet scaled).

    Each job is one worker process with ``cores`` threads; its environment is the one
    ``sbatch`` passes on (this process's, ``--export=ALL``), and further job settings
    (a prologue that activates an environment, extra directives) come from the dask
    config's ``jobqueue.slurm`` section (docs/scaling.md).
    """
    try:
        import dask
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise VPRBenchError(
            "--cluster slurm: needs dask-jobqueue: pip install 'vprbench[slurm]'"
        ) from None
    opts = spec.options
    gpus = int(opts.get("gpus", 0))
    if gpu and not gpus:
        raise VPRBenchError(
            "--cluster slurm: this protocol's tasks run on CUDA and ask for a GPU: "
            "give gpus=G (GPUs per job)"
        )
    conf = dask.config.get("jobqueue.slurm", {})
    kwargs: dict[str, Any] = {
        "cores": int(opts.get("cores", conf.get("cores") or 1)),
        "memory": opts.get("memory", conf.get("memory") or "4GB"),
        "processes": 1,  # one worker per job: its threads share the models it keeps
        "log_directory": str(Path(opts.get("logs", logs)).absolute()),
        "scheduler_options": {"dashboard_address": ":0"},  # no fixed port to collide on
    }
    for key, arg in (("partition", "queue"), ("account", "account"), ("walltime", "walltime")):
        if key in opts:
            kwargs[arg] = opts[key]
    if gpus:
        kwargs["job_extra_directives"] = [
            *(conf.get("job-extra-directives") or []),
            f"--gres=gpu:{gpus}",
        ]
        kwargs["worker_extra_args"] = [
            *(conf.get("worker-extra-args") or []),
            "--resources",
            f"GPU={gpus}",
        ]
    return SLURMCluster(**kwargs)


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
        raise VPRBenchError(
            f"give exactly one of --scheduler ADDRESS and --cluster {CLUSTER_FORMS}"
        )
    spec = None if cluster is None else parse_cluster(cluster)
    try:
        from dask.distributed import Client
    except ImportError:
        raise VPRBenchError(
            "distributed runs need dask.distributed: pip install 'dask[distributed]'"
        ) from None
    from vprbench.run import run_protocol

    out_dir = protocol.results_dir(results_root)
    cache = Path(cache_dir or (out_dir.parent / "cache")).absolute()
    units = _claim_and_build(protocol, out_dir, cache, results_root, local)
    if not units:  # every cell finished: nothing for workers (no jobs queued for nothing)
        return run_protocol(protocol, results_root=results_root, cache_dir=cache_dir, **local)
    own = None  # the cluster this process starts, and closes
    try:
        if spec is not None and spec.kind == "local":
            # the workers start (import torch, ...) while this process renders the images
            # once, so that they do not each render them at the same time
            training = any(pair.loss_id != "none" for pair in protocol.losses)
            with ThreadPoolExecutor(1, thread_name_prefix="vprbench-cluster") as pool:
                booting = pool.submit(local_cluster, spec.n, training)
                try:
                    prerender(protocol, cache)
                finally:
                    own = booting.result()
        elif spec is not None:
            gpu = any(unit.gpu for unit in units)
            own = slurm_cluster(spec, gpu=gpu, logs=cache.parent / "slurm-logs")
            own.scale(jobs=spec.n)
        _run_units(
            Client(own if own is not None else scheduler), units, protocol, results_root,
            cache, own if spec is not None and spec.kind == "slurm" else None, spec,
        )  # fmt: skip
    finally:
        _close(own)
    return run_protocol(protocol, results_root=results_root, cache_dir=cache_dir, **local)


def _close(cluster: Any) -> None:
    if cluster is not None:
        cluster.close()


def _claim_and_build(
    protocol: Protocol, out_dir: Path, cache: Path, results_root: Path | None, local: dict
) -> list[Any]:
    """Claim the results folder for ``protocol`` and build its task graph.

    The folder is this protocol's before any worker writes into it (another protocol's
    folder is refused here, or cleared with --overwrite); on bad input found while
    building the graph the folders made for this run go again if they hold nothing but
    its marker and lock (nothing half-written stays).
    """
    created = [p for p in [out_dir, *out_dir.parents] if not p.exists()]  # innermost first
    new_cache = not cache.exists()
    try:
        with folder_lock(out_dir, "results folder", local.get("lock_timeout")):
            clean_stale_temporaries(out_dir)
            claim(out_dir, protocol.hash(), bool(local.pop("overwrite", False)))
        return build_graph(
            protocol, results_root=results_root, cache_dir=cache, source=local.get("source", "")
        )
    except VPRBenchError:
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


def _run_units(
    client: Any,
    units: list[Any],
    protocol: Protocol,
    results_root: Path | None,
    cache: Path,
    jobs: Any,
    spec: ClusterSpec | None,
) -> None:
    """Submit every unit (after the ones it needs) and wait for all; raise the first error.

    Trainings go first (the longest chains start on them): a free worker takes one
    before an untrained model's describing."""
    payload = protocol.model_dump(mode="json")
    root = None if results_root is None else str(Path(results_root).absolute())
    with client:
        futures: dict[str, Any] = {}
        # trainings first: a task goes to a free worker as soon as it is submitted
        for unit in sorted(units, key=lambda u: u.kind != "train"):
            futures[unit.key] = client.submit(
                run_unit, payload, unit.spec, root, str(cache),
                *(futures[k] for k in unit.deps),
                key=unit.key, resources={"GPU": 1} if unit.gpu else None,
                retries=2, pure=False, priority=1 if unit.kind == "train" else 0,
            )  # fmt: skip
        _wait(list(futures.values()), jobs, spec)
        for future in futures.values():
            future.result()  # the first failed task's error, here


def _wait(futures: list[Any], jobs: Any, spec: ClusterSpec | None, poll: float = 2.0) -> None:
    """Wait for ``futures``; on a SLURM cluster of our own keep ``spec.n`` jobs asked for.

    A job that ends mid-run (``scancel``, its walltime, a node lost) takes its worker
    with it; the scheduler reschedules that worker's tasks, and asking for the same
    number of jobs again submits a job in its place (dask's SpecCluster starts the
    workers it lists but no longer has), so the run finishes without help.
    """
    from dask.distributed import wait

    if jobs is None or spec is None:
        wait(futures)
        return
    while True:
        try:
            wait(futures, timeout=poll)
            return
        except TimeoutError:  # dask's wait raises it while some are pending
            jobs.scale(jobs=spec.n)
