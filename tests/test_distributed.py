"""A run as a Dask task graph (train / describe / cell units) on a LocalCluster of 2 worker
processes: the same tables as a local run, also when a worker is killed mid-run."""

import os
import signal
import sys
import threading
import time

import pandas as pd
import pytest

from vprbench.distributed import ClusterSpec, parse_cluster, run_distributed
from vprbench.errors import VPRBenchError
from vprbench.folder import MARKER, FolderInUse
from vprbench.graph import build_graph, run_unit
from vprbench.run import run_protocol
from vprbench.validate import parse_protocol

distributed = pytest.importorskip("dask.distributed")

WORLD = {"height": 32, "width": 128, "map_spacing": 2.0, "query_spacing": 2.0}
STAGE = {"triplets": 8, "batch_size": 4, "freeze": 17, "checkpoints": 2, "lr": 0.01}
SWEEP = {
    "name": "dask-sweep",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a", "params": WORLD},
    "queries": {"conditions": ["cloudy"]},
    "describers": ["efficientnet-lite0"],
    "losses": ["none", {"coarse": "TL", "fine": "TL"}],
    "training": {"coarse": STAGE, "fine": STAGE},
    "sweep": {"perturbations": [{"name": "gaussian_noise", "levels": [0, 20]}]},
    "outputs": {"plots": False},
    # eager torch, one thread: no ONNX export per fine-tuned model in every fresh worker
    # (the backend is outside the protocol hash; tests/test_backend.py covers ONNX)
    "describe": {"backend": "torch", "threads": 1},
}
TIMING = ["search_ms", "search_ms_per_query", "describe_ms_per_query", "localization_ms_per_query"]


def tables(out_dir):
    """Every table of the results folder as CSV text, timing columns dropped."""
    out = {}
    for name in ("summary.csv", "queries.csv", "robustness.csv"):
        frame = pd.read_csv(out_dir / name)
        out[name] = frame.drop(columns=[c for c in TIMING if c in frame]).to_csv(index=False)
    out["summary.md"] = (out_dir / "summary.md").read_text()
    return out


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    root = tmp_path_factory.mktemp("local")
    protocol = parse_protocol(SWEEP)
    run_protocol(protocol, results_root=root / "r", cache_dir=root / "c", progress=False)
    return protocol, tables(root / "r" / "dask-sweep")


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster of 2 Nanny-managed worker processes for the module (~20 s to start)."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster


def test_graph_shares_units_between_cells(tmp_path):
    protocol = parse_protocol(SWEEP)
    units = build_graph(protocol, results_root=tmp_path / "r", cache_dir=tmp_path / "c")
    kinds = [u.kind for u in units]
    # 6 cells (2 losses and the single-step baseline x 2 levels). Trained: a coarse and a
    # fine model, shared by both levels. Described: the untrained model (coarse = fine =
    # single-step) for map and queries at each level (4), each trained model likewise (2 x 4).
    assert kinds.count("cell") == 6
    assert kinds.count("train") == 2
    assert kinds.count("describe") == 4 + 2 * 4
    keys = [u.key for u in units]
    assert len(set(keys)) == len(keys)
    seen: set[str] = set()
    for unit in units:  # submitted in this order: dependencies first
        assert set(unit.deps) <= seen
        seen.add(unit.key)
    for unit in units:
        if unit.kind == "describe":
            trained = unit.deps != []
            assert all(k.startswith("vprbench-train-") for k in unit.deps)
            assert trained == ("TL" in unit.spec["cell"])
        if unit.kind == "cell":
            assert len([k for k in unit.deps if k.startswith("vprbench-train-")]) == (
                2 if "TL" in unit.spec["cell"] else 0
            )
            assert len([k for k in unit.deps if k.startswith("vprbench-describe-")]) == (
                4 if "TL" in unit.spec["cell"] else 2
            )
        assert unit.gpu is False  # this machine: no CUDA
    # The backend stays out of the protocol hash: the same folder name and hash.
    assert protocol.results_dir(tmp_path) == tmp_path / "dask-sweep"


@pytest.mark.slow
def test_local_cluster_gives_the_local_tables(local, cluster, tmp_path):
    protocol, expected = local
    result = run_distributed(
        protocol, scheduler=cluster.scheduler_address, results_root=tmp_path / "r",
        cache_dir=tmp_path / "c", progress=False,
    )  # fmt: skip
    assert tables(result.out_dir) == expected
    assert len(list((result.out_dir / "cells").glob("*.csv"))) == 6
    # every describing second was measured by a describe task and reported
    assert all(v["images"] > 0 for v in result.manifest["describers"].values())
    # a rerun is a cache hit: nothing pending, so no unit at all
    assert build_graph(protocol, results_root=tmp_path / "r", cache_dir=tmp_path / "c") == []


@pytest.mark.slow
def test_killed_worker_still_finishes_with_the_same_tables(local, cluster, tmp_path):
    protocol, expected = local
    cells = tmp_path / "r" / "dask-sweep" / "cells"
    outcome, killed = {}, []

    def run():
        try:
            outcome["result"] = run_distributed(
                protocol, scheduler=cluster.scheduler_address, results_root=tmp_path / "r",
                cache_dir=tmp_path / "c", progress=False,
            )  # fmt: skip
        except Exception as exc:  # reported by the assertion below
            outcome["error"] = exc

    with distributed.Client(cluster.scheduler_address) as client:
        client.wait_for_workers(2, timeout=120)
        pids = client.run(os.getpid)  # worker address -> process id
        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        # as soon as a worker is busy with a unit, kill its process (SIGKILL); its
        # Nanny starts a new one and the scheduler reruns the lost unit
        deadline = time.monotonic() + 300
        while not killed and runner.is_alive() and time.monotonic() < deadline:
            busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
            if busy:
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed.append(busy[0])
            time.sleep(0.05)
        runner.join(timeout=600)  # never hang the suite
    assert killed, "no worker was killed: the test did not test anything"
    assert "error" not in outcome and "result" in outcome, outcome
    assert tables(outcome["result"].out_dir) == expected
    assert len(list(cells.glob("*.csv"))) == 6


def test_another_protocols_folder_is_refused_before_any_task(tmp_path):
    protocol = parse_protocol(SWEEP)
    out = tmp_path / "r" / "dask-sweep"
    out.mkdir(parents=True)
    (out / MARKER).write_text("0" * 64 + "\n")
    with pytest.raises(FolderInUse, match="another protocol"):
        # refused before a cluster is started or a task submitted
        run_distributed(protocol, cluster="local:1", results_root=tmp_path / "r",
                        cache_dir=tmp_path / "c", progress=False)  # fmt: skip
    assert not (out / "cells").exists() and not (out / "checkpoints").exists()
    # and a worker's task refuses a folder its client has not claimed
    unit = next(u for u in build_graph(protocol, results_root=tmp_path / "r2",
                                       cache_dir=tmp_path / "c") if u.kind == "cell")  # fmt: skip
    with pytest.raises(FolderInUse, match="not claimed"):
        run_unit(protocol.model_dump(mode="json"), unit.spec, str(tmp_path / "r2"),
                 str(tmp_path / "c"))  # fmt: skip
    assert not (tmp_path / "r2" / "dask-sweep" / "cells").exists()


def test_bad_input_while_building_the_graph_leaves_no_folder(tmp_path, monkeypatch):
    import vprbench.distributed as dist

    def bad(*args, **kwargs):
        raise VPRBenchError("describers[0]: no such weights file")

    monkeypatch.setattr(dist, "build_graph", bad)
    with pytest.raises(VPRBenchError, match="no such weights"):
        run_distributed(parse_protocol(SWEEP), cluster="local:1", results_root=tmp_path / "r",
                        cache_dir=tmp_path / "c", progress=False)  # fmt: skip
    assert not (tmp_path / "r").exists()


def test_bad_cluster_specs_are_refused():
    assert parse_cluster("local:3") == ClusterSpec("local", 3)
    assert parse_cluster("slurm:2") == ClusterSpec("slurm", 2)
    spec = parse_cluster("slurm:4,partition=gpu,cores=8,memory=32GB,gpus=1,logs=/shared/l")
    assert spec.n == 4
    assert spec.options == {
        "partition": "gpu", "cores": "8", "memory": "32GB", "gpus": "1", "logs": "/shared/l"
    }  # fmt: skip
    for bad in ("local:0", "local", "slurm:0", "local:x", "slurm:2,", "pbs:2"):
        with pytest.raises(VPRBenchError, match="local:N"):
            parse_cluster(bad)
    with pytest.raises(VPRBenchError, match="unknown option 'queue'"):
        parse_cluster("slurm:2,queue=gpu")
    with pytest.raises(VPRBenchError, match="cores must be a whole number"):
        parse_cluster("slurm:2,cores=two")
    with pytest.raises(VPRBenchError, match="exactly one"):
        run_distributed(parse_protocol(SWEEP))


def test_a_worker_keeps_its_last_environment_and_only_that(tmp_path, monkeypatch):
    from vprbench import graph
    from vprbench.matrix import expand

    protocol = parse_protocol(SWEEP)
    matrix = expand(protocol)
    setting = matrix.settings["synth-office-a"]
    # outside a worker every task loads its own
    monkeypatch.setattr(graph._Environment, "shared", None)
    first = graph._Environment.get(protocol, matrix, setting, tmp_path)
    assert graph._Environment.get(protocol, matrix, setting, tmp_path) is not first
    # on a worker the next task gets the same places and image store
    monkeypatch.setattr(graph._Environment, "shared", {})
    kept = graph._Environment.get(protocol, matrix, setting, tmp_path)
    assert graph._Environment.get(protocol, matrix, setting, tmp_path) is kept
    # validation images are in the store when the environment fine-tunes (as a local run)
    assert (kept[3].rows["role"] == "validation").any()
    # another cache folder is another environment, and replaces the kept one
    other = graph._Environment.get(protocol, matrix, setting, tmp_path / "other")
    assert other is not kept and len(graph._Environment.shared) == 1


@pytest.mark.slow
def test_a_workers_shared_describers_hold_under_threads(monkeypatch):
    """A worker with several threads (dask-jobqueue's cores=8, processes=1) runs tasks
    at once: each gets the describer its key names, and the cache stays bounded."""
    from concurrent.futures import ThreadPoolExecutor

    from vprbench.models import Models

    monkeypatch.setattr(Models, "shared", {})
    models = Models.__new__(Models)  # _shared needs no run state

    def task(i):
        keys = [(f"k{(i + j) % 12}",) for j in range(60)]
        return all(models._shared(key, lambda key=key: {"key": key})["key"] == key for key in keys)

    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # threads switch every microsecond: races show sooner
    try:
        with ThreadPoolExecutor(4) as pool:
            assert all(pool.map(task, range(8)))
    finally:
        sys.setswitchinterval(before)
    assert len(Models.shared) <= Models.SHARED_MAX


def test_cuda_work_asks_for_a_gpu_resource_and_cpu_work_does_not(tmp_path, monkeypatch):
    """Built here without CUDA: torch describing and training ask for one GPU when the
    protocol's device resolves to CUDA, a raw describer and the cells do not."""
    from vprbench import graph

    assert graph.wants_gpu(parse_protocol({**SWEEP, "device": "cuda:0"}))  # taken as is
    assert not graph.wants_gpu(parse_protocol({**SWEEP, "device": "cpu"}))
    monkeypatch.setattr(graph, "wants_gpu", lambda protocol: True)  # auto on a CUDA machine
    protocol = parse_protocol({**SWEEP, "describers": ["raw", "efficientnet-lite0"]})
    units = build_graph(protocol, results_root=tmp_path / "r", cache_dir=tmp_path / "c")
    for unit in units:
        if unit.kind == "train":
            assert unit.gpu
        elif unit.kind == "describe":
            raw = unit.spec["cell"].startswith("raw")
            assert unit.gpu is not raw, unit.spec
        else:
            assert unit.gpu is False  # device auto: cells load models where the workers are
    assert {u.kind for u in units if u.gpu} == {"train", "describe"}
    assert any(u.kind == "describe" and not u.gpu for u in units)  # raw's


def test_a_slurm_cluster_asks_for_what_the_spec_names(tmp_path):
    """The job script dask-jobqueue would submit (no SLURM needed to write it)."""
    pytest.importorskip("dask_jobqueue", reason="needs dask-jobqueue (pip install '.[slurm]')")
    from vprbench.distributed import slurm_cluster

    spec = parse_cluster("slurm:3,partition=gpu,cores=4,memory=16GB,gpus=1,walltime=02:00:00")
    cluster = slurm_cluster(spec, gpu=True, logs=tmp_path / "logs")
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for line in ("#SBATCH -p gpu", "#SBATCH --cpus-per-task=4", "#SBATCH --mem=15G",
                 "#SBATCH -t 02:00:00", "#SBATCH --gres=gpu:1", f"{tmp_path}/logs/"):  # fmt: skip
        assert line in script, line
    assert "--resources GPU=1" in script and "--nthreads 4" in script
    with pytest.raises(VPRBenchError, match="gpus=G"):
        slurm_cluster(parse_cluster("slurm:1"), gpu=True, logs=tmp_path)


def test_cli_starts_the_forkserver_early_but_no_worker_on_bad_input(tmp_path, monkeypatch, capsys):
    """`run --cluster local:N` starts the workers' forkserver (its imports overlap this
    process's) before the protocol is read, yet a bad protocol starts no worker, exits 2
    on one line and leaves no folder."""
    import yaml

    import vprbench.distributed as dist
    from vprbench.cli import main

    started = []
    monkeypatch.setattr(dist, "start_forkserver", lambda training=True: started.append(1))

    def no_cluster(*args, **kwargs):
        raise AssertionError("a worker was started for a bad protocol")

    monkeypatch.setattr(dist, "local_cluster", no_cluster)
    bad = dict(SWEEP, localization={"mode": "hierarchical", "d": -1})
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad))
    code = main(["run", str(path), "--cluster", "local:2", "--results", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "localization.d" in err[0], err
    assert started == [1]
    assert not (tmp_path / "r").exists()
