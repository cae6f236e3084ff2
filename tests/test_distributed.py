"""Cells as Dask tasks on a LocalCluster of 2 worker processes: the same tables as a local
run, also when a worker is killed mid-run."""

import os
import signal
import threading
import time

import pandas as pd
import pytest

from vprbench.distributed import parse_cluster, run_distributed
from vprbench.errors import VPRBenchError
from vprbench.protocol import parse_protocol
from vprbench.run import run_protocol

distributed = pytest.importorskip("dask.distributed")

WORLD = {"height": 32, "width": 128, "map_spacing": 1.5, "query_spacing": 1.5}
SWEEP = {
    "name": "dask-sweep",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a", "params": WORLD},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw"],
    "sweep": {"perturbations": [{"name": "gaussian_noise", "levels": [0, 20, 40]}]},
    "outputs": {"plots": False},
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


def test_local_cluster_gives_the_local_tables(local, tmp_path):
    protocol, expected = local
    result = run_distributed(
        protocol, cluster="local:2", results_root=tmp_path / "r", cache_dir=tmp_path / "c",
        progress=False,
    )  # fmt: skip
    assert tables(result.out_dir) == expected
    assert len(list((result.out_dir / "cells").glob("*.csv"))) == 3


def test_killed_worker_still_finishes_with_the_same_tables(local, tmp_path):
    protocol, expected = local
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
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

    try:
        with distributed.Client(cluster.scheduler_address) as client:
            pids = client.run(os.getpid)  # worker address -> process id
            runner = threading.Thread(target=run, daemon=True)
            runner.start()
            # as soon as a worker is busy with a cell, kill its process (SIGKILL)
            deadline = time.monotonic() + 300
            while not killed and runner.is_alive() and time.monotonic() < deadline:
                busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                time.sleep(0.1)
            runner.join(timeout=600)  # never hang the suite
    finally:
        cluster.close()
    assert killed, "no worker was killed: the test did not test anything"
    assert "error" not in outcome and "result" in outcome, outcome
    assert tables(outcome["result"].out_dir) == expected
    assert len(list(cells.glob("*.csv"))) == 3


def test_bad_cluster_specs_are_refused():
    assert parse_cluster("local:3") == 3
    for bad in ("local:0", "local", "slurm:2", "local:x"):
        with pytest.raises(VPRBenchError, match="local:N"):
            parse_cluster(bad)
    with pytest.raises(VPRBenchError, match="exactly one"):
        run_distributed(parse_protocol(SWEEP))
