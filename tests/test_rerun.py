"""A rerun that changes nothing rewrites nothing; a changed input redraws what depends on it."""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vprbench import run as run_module
from vprbench.output_index import INDEX_FILE, OutputIndex, input_digest
from vprbench.results import write_text
from vprbench.run import run_protocol
from vprbench.validate import parse_protocol

TWO_CELLS = {
    "name": "rerun",
    "seed": 0,
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 1.5, "query_spacing": 2.0},
    },
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw", "fourier"],
    "localization": {"mode": "hierarchical", "d": 0.5},
}
#: Written by every invocation by design: the log of that run, and the lock's holder.
PER_INVOCATION = {"run.log", ".vprbench.lock", ".vprbench.lock.holder"}


def _snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    """{relative path: (mtime_ns, sha256)} of every file under ``folder``."""
    return {
        f.relative_to(folder).as_posix(): (
            f.stat().st_mtime_ns,
            hashlib.sha256(f.read_bytes()).hexdigest(),
        )
        for f in sorted(folder.rglob("*"))
        if f.is_file() and f.name not in PER_INVOCATION
    }


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """A finished two-cell run with figures, and the arguments it gave write_outputs."""
    root = tmp_path_factory.mktemp("rerun")
    protocol = parse_protocol(TWO_CELLS)
    calls = []
    original = run_module.write_outputs

    def spy(*args):
        calls.append(args)
        return original(*args)

    run_module.write_outputs = spy
    try:
        result = run_protocol(protocol, results_root=root / "r", progress=False)
    finally:
        run_module.write_outputs = original
    return protocol, root, result, calls[0]


@pytest.mark.slow
def test_a_rerun_that_changes_nothing_rewrites_nothing(ran):
    protocol, root, result, _ = ran
    before = _snapshot(result.out_dir)
    assert {"plots/bars.png", "plots/map_raw.png", "plots/map_fourier.pdf", INDEX_FILE,
            "manifest.json", "report.html", "summary.csv"} <= set(before)  # fmt: skip
    time.sleep(0.01)  # a rewrite would show in the nanosecond mtimes
    again = run_protocol(protocol, results_root=root / "r", progress=False)
    assert _snapshot(result.out_dir) == before  # every byte and every mtime
    log = (result.out_dir / "run.log").read_text()
    assert "figures and tables: 3 kept (inputs unchanged), 0 drawn" in log
    assert "manifest of the run finished" in log and "kept as it was" in log
    pd.testing.assert_frame_equal(again.summary, result.summary)
    # the kept manifest is the cold run's, whose stages add up to its wall time
    manifest = json.loads((result.out_dir / "manifest.json").read_text())
    assert manifest == again.manifest
    started = pd.Timestamp(manifest["started"])
    wall = (pd.Timestamp(manifest["finished"]) - started).total_seconds()
    assert math.isclose(sum(manifest["stage_seconds"].values()), wall, rel_tol=0.05, abs_tol=0.5)


@pytest.mark.slow
def test_the_first_rerun_of_a_single_step_run_redraws_nothing(tmp_path):
    """A single-step cell's records hold no room outcome: None in the frame a run made,
    NaN in the one a rerun reads back. The outputs are drawn from what was stored, so
    the first rerun finds every input digest unchanged (it redrew 2 outputs)."""
    protocol = parse_protocol(
        {**TWO_CELLS, "name": "rerun-global", "localization": {"mode": "global", "d": 0.5}}
    )
    first = run_protocol(protocol, results_root=tmp_path, progress=False)
    before = _snapshot(first.out_dir)
    time.sleep(0.01)
    run_protocol(protocol, results_root=tmp_path, progress=False)
    assert _snapshot(first.out_dir) == before
    assert ", 0 drawn" in (first.out_dir / "run.log").read_text()


@pytest.mark.slow
def test_an_altered_or_missing_figure_is_redrawn_alone(ran):
    protocol, root, result, _ = ran
    out = result.out_dir
    (out / "plots" / "map_raw.png").write_bytes(b"not a png")
    (out / "plots" / "bars.pdf").unlink()
    before = _snapshot(out)
    run_protocol(protocol, results_root=root / "r", progress=False)
    after = _snapshot(out)
    changed = {name for name in after if after[name] != before.get(name)}
    # the two damaged figures and nothing else: each one's twin is drawn again with the
    # same bytes and so kept, and the index records the same digests as before
    assert changed == {"plots/map_raw.png", "plots/bars.pdf"}
    assert (
        after["plots/map_raw.png"][1]
        == hashlib.sha256((out / "plots" / "map_raw.png").read_bytes()).hexdigest()
    )
    assert (out / "plots" / "map_raw.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_changed_records_redraw_exactly_their_outputs(ran):
    """One cell's outcomes change: its map, the bars and the tables are redrawn; the
    other cell's map stays untouched."""
    _, _, _, (protocol, matrix, out_dir, records, state) = ran
    run_module.write_outputs(protocol, matrix, out_dir, records, state)  # settle
    before = _snapshot(out_dir)
    changed_records = records.copy()
    flip = changed_records.index[changed_records["cell"] == "fourier"][:3]
    changed_records.loc[flip, "correct"] = ~changed_records.loc[flip, "correct"].astype(bool)
    time.sleep(0.01)
    run_module.write_outputs(protocol, matrix, out_dir, changed_records, state)
    after = _snapshot(out_dir)
    changed = {name for name in after if after[name] != before.get(name)}
    assert {"plots/map_fourier.png", "plots/map_fourier.pdf", "plots/bars.png",
            "summary.csv", "queries.csv", INDEX_FILE} <= changed  # fmt: skip
    assert not changed & {"plots/map_raw.png", "plots/map_raw.pdf"}
    # and back: the figures of the original records are drawn again, not taken stale
    run_module.write_outputs(protocol, matrix, out_dir, records, state)
    restored = _snapshot(out_dir)
    for name in ("plots/map_fourier.png", "plots/bars.png", "summary.csv"):
        assert restored[name][1] == before[name][1]


def test_write_atomic_keeps_a_file_with_the_same_bytes(tmp_path):
    path = write_text(tmp_path / "a.txt", "same\n")
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))
    write_text(path, "same\n")
    assert path.stat().st_mtime_ns == 1_000_000_000  # kept
    write_text(path, "other\n")
    assert path.read_text() == "other\n" and path.stat().st_mtime_ns != 1_000_000_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temporaries left


def test_input_digest_is_by_content_and_type():
    a = pd.DataFrame({"x": [1.0, np.nan], "s": ["a", "b"]})
    b = pd.DataFrame({"x": [1.0, np.nan], "s": pd.Series(["a", "b"], dtype=object)})
    assert input_digest(a) == input_digest(b)  # NaN equals itself; str vs object alike
    assert input_digest(a) != input_digest(a.assign(x=[1.0, 2.0]))
    assert input_digest(a) != input_digest(a[["s", "x"]])  # column order is drawn
    assert len({input_digest(1), input_digest(1.0), input_digest("1"), input_digest(True)}) == 4
    assert input_digest({"b": 1, "a": 2}) == input_digest({"a": 2, "b": 1})
    assert input_digest(np.zeros(3, np.float32)) != input_digest(np.zeros(3, np.float64))
    assert input_digest([(0.5, np.arange(4, dtype=np.uint8))]) != input_digest(
        [(0.5, np.arange(1, 5, dtype=np.uint8))]
    )
    strings = np.array(["a", "b,c"], dtype=object)  # hashed in one go
    assert input_digest(strings) != input_digest(np.array(["a,b", "c"], dtype=object))
    assert input_digest(strings) != input_digest(np.array(["a", None], dtype=object))
    assert input_digest(np.array(["a", None], dtype=object)) != input_digest(
        np.array(["a", "None"], dtype=object)
    )
    assert input_digest(strings) == input_digest(np.array(["a", "b,c"], dtype=object))


def test_output_index_redraws_on_a_new_input_and_ignores_a_foreign_index(tmp_path):
    drawn = []

    def make(text: str) -> Path:
        drawn.append(text)
        return write_text(tmp_path / "t.md", text)

    index = OutputIndex(tmp_path)
    index.produce("t", "one", lambda: make("1"))
    OutputIndex(tmp_path).produce("t", "one", lambda: make("1"))
    assert drawn == ["1"]  # the second index read the first's record
    OutputIndex(tmp_path).produce("t", "two", lambda: make("2"))
    assert drawn == ["1", "2"] and (tmp_path / "t.md").read_text() == "2"
    (tmp_path / INDEX_FILE).write_text('{"version": 999, "entries": {}}')
    OutputIndex(tmp_path).produce("t", "two", lambda: make("2"))
    assert drawn == ["1", "2", "2"]  # unknown index version: redrawn


def test_a_level_that_is_the_identity_at_this_width_is_found_in_the_cache(tmp_path):
    """A blur given at 512 px is none at 128 (kernel 3 -> 0.75 px): its cells share the
    clean descriptors. Before the store knew its width without loading an image, a run
    whose descriptors were all cached keyed such a level as blurred and described again."""
    import shutil

    from vprbench.plan import plan_protocol

    raw = {
        **TWO_CELLS,
        "name": "identity-width",
        "queries": {"conditions": ["cloudy"]},
        "describers": ["raw"],
        "sweep": {"perturbations": [
            {"name": "motion_blur", "levels": [1, 3], "params": {"relative_to": 512},
             "apply_to": "both"},
        ]},
    }  # fmt: skip
    protocol = parse_protocol(raw)
    first = run_protocol(protocol, results_root=tmp_path, progress=False)
    clean = first.records["query_id"].nunique()  # the queries; the map comes on top
    assert first.manifest["describers"]["raw"]["images"] > clean  # map and queries, once
    shutil.rmtree(tmp_path / "identity-width" / "cells")
    plan = plan_protocol(protocol, results_root=tmp_path, measure=False)
    assert plan.to_describe == 0  # both levels are the clean images, already cached
    again = run_protocol(protocol, results_root=tmp_path, progress=False)
    assert again.manifest["describers"].get("raw", {}).get("images", 0) == 0
    timing = [c for c in first.summary.columns if c.endswith("_ms_per_query")]
    pd.testing.assert_frame_equal(again.summary.drop(columns=timing),
                                  first.summary.drop(columns=timing))  # fmt: skip
