"""The world profile's calibration bands (issue 24): the band rules on hand-made profiles,
and the bands themselves on the rendered world at the experiments' size.

The profile is ``benchmarks/bench_world_profile.py``; it is loaded from its file, as the
benchmarks are scripts, not a package. The tests' usual size (32x128) is below the one
the world is calibrated for: there the untrained CNN loses some 10 points at night and 19
by sun in synth-office-a, against about 1 and 10 at 64x256 (measured while calibrating),
so the rendered check runs at 64x256, where every experiment protocol runs, on every
query (one query is 0.35 points of a band there).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_world_profile.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_world_profile", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up by name
    spec.loader.exec_module(module)
    return module


def _profile(bench, cnn, raw, per_room=None):
    conds = list(cnn)
    return bench.Profile(
        "synth-x", (64, 256), conds, {"efficientnet-lite0": cnn, "raw": raw}, {}, {},
        per_room or {},
    )  # fmt: skip


def test_bands_hand_computed(bench):
    # cloudy 90 in 85-96; night 2 below (within 4); sunny 10 below (6-15); raw loses
    # (30 + 40) / 2 = 35 against the CNN's (2 + 10) / 2 = 6: 35 >= 6 + 5 and 35 >= 6
    cnn = {"cloudy": 90.0, "night": 88.0, "sunny": 80.0}
    raw = {"cloudy": 99.0, "night": 69.0, "sunny": 59.0}
    rooms = {c: {"office-1": 60.0, "corridor": 90.0} for c in cnn}
    bands = bench.check_bands(_profile(bench, cnn, raw, rooms))
    assert [met for _, met in bands] == [True] * 6
    # each band misses on its own side
    cnn = {"cloudy": 97.0, "night": 92.0, "sunny": 92.0}
    raw = {"cloudy": 99.0, "night": 97.0, "sunny": 95.0}
    rooms = {"cloudy": {"office-1": 49.0}, "night": {"office-1": 80.0}, "sunny": {}}
    bands = bench.check_bands(_profile(bench, cnn, raw, rooms))
    assert [met for _, met in bands] == [False, False, False, False, False, False]
    assert "office-1 (cloudy) 49.0" in bands[-1][0]


def test_intervals_against_published_values(bench):
    # Wilson: 0 of 10 gives 0 to 27.75% (Newcombe 1998, Table I); Newcombe's method 10 for
    # 56/70 - 48/80 gives 0.0524 to 0.3339 (Newcombe 1998, the worked example)
    lo, hi = bench.wilson(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-9) and hi == pytest.approx(27.75, abs=0.01)
    lo, hi = bench.newcombe(56, 70, 48, 80)
    assert lo == pytest.approx(5.24, abs=0.01) and hi == pytest.approx(33.39, abs=0.01)


def test_a_miss_inside_the_sampling_error_says_so(bench):
    # cloudy 97.0 of 100 queries misses 85-96, but its Wilson interval (91.5 to 99.0)
    # reaches 96; night 30 points below cannot be within 4 of it at any sampling error
    cnn = {"cloudy": 97.0, "night": 67.0}
    p = _profile(bench, cnn, {"cloudy": 99.0, "night": 60.0})
    p.counts = {"cloudy": 100, "night": 100}
    bands = bench.check_bands(p)
    assert not bands[0][1] and "inside the sampling error" in bands[0][0]
    assert not bands[1][1] and "sampling error" not in bands[1][0]
    assert "95%: 91.5 to 99.0" in bands[0][0]


def test_recall_and_room_hits_by_definition(bench):
    truth = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    est = np.array([[0.49, 0.0], [1.0, 0.5], [2.0, -0.7]])  # errors 0.49, 0.5 (not < d), 0.7
    assert bench.recall_at_1(truth, est, 0.5) == pytest.approx(100.0 / 3)
    rep = np.eye(3)  # three rooms' representatives, unit descriptors
    query = np.array([[0.9, 0.1, 0.0], [0.0, 0.2, 0.8], [0.6, 0.8, 0.0]])
    query /= np.linalg.norm(query, axis=1, keepdims=True)
    hits = bench.room_hits(query, rep, np.array(["a", "b", "c"]), np.array(["a", "b", "b"]))
    assert hits.tolist() == [True, False, True]


@pytest.mark.slow
@pytest.mark.parametrize("env", ["synth-office-a", "synth-lab-a"])
def test_worlds_meet_every_band_at_the_experiments_size(bench, env):
    # renderer 4 meets every band at 64x256 in these two; synth-office-b misses its weakest
    # room by one query and the courtyard misses its day and night bands (docs/datasets.md,
    # the world profile), so they are not guarded yet. Every query: at every 4th the
    # sunny gap of synth-office-a moved from 12.6 to 18.1 points, noise larger than a band
    p = bench.profile(env, ["raw", "hog", "efficientnet-lite0"], 0.5, (64, 256), 1, None)
    bands = bench.check_bands(p)
    assert len(bands) >= 5 and all(met for _, met in bands), bands
