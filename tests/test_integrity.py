"""Integrity faults: damaged artifacts, bad numbers, incomplete gate evidence, full disks.

Each persisted artifact is damaged the ways an outside audit did (truncated, flipped,
edited, swapped, duplicated) and must be detected and recomputed, never reused; each
environment fault must give one line and exit 2 with nothing half-written.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.test_adapters import logged_warning
from vprbench import results as results_module
from vprbench.cli import main
from vprbench.errors import ResourceError, VPRBenchError
from vprbench.faults import (
    HOLDER_NAME,
    LOCK_NAME,
    check_writable,
    clean_stale_temporaries,
    sigterm_as_interrupt,
)
from vprbench.integrity import (
    check_descriptors,
    check_records,
    read_cell_records,
    seal,
    sidecar_damage,
    unseal,
    write_cell_records,
    write_sidecar_digest,
)
from vprbench.results import write_text

# ----------------------------------------------------------------------------- cell records


def records_frame(n: int = 6) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "cell": "raw",
            "condition": ["night" if i % 2 else "cloudy" for i in range(n)],
            "query_id": [f"q/{i:03d}.png" for i in range(n)],
            "room_correct": [bool(i % 3) for i in range(n)],
            "correct": [bool(i % 2) for i in range(n)],
            "error_m": [0.25 * i for i in range(n)],
        }
    )


def expected_ids(frame: pd.DataFrame) -> dict[str, list[str]]:
    return {c: g["query_id"].tolist() for c, g in frame.groupby("condition", sort=False)}


def test_intact_records_are_reused(tmp_path):
    frame = records_frame()
    path = tmp_path / "raw.csv"
    write_cell_records(path, frame, "tag-1", "raw", describe={"raw": {"seconds": 1.0}})
    records, meta, why = read_cell_records(path, "tag-1", "raw")
    assert why is None and meta["describe"]["raw"]["seconds"] == 1.0
    pd.testing.assert_frame_equal(records, frame)
    assert check_records(records, expected_ids(frame)) is None


def test_stale_tag_is_not_damage_but_other_cell_is(tmp_path):
    path = tmp_path / "raw.csv"
    write_cell_records(path, records_frame(), "tag-1", "raw")
    assert read_cell_records(path, "tag-2", "raw") == (None, {}, None)  # config changed
    assert read_cell_records(tmp_path / "absent.csv", "tag-1", "raw") == (None, {}, None)
    other = tmp_path / "other.csv"
    write_cell_records(other, records_frame(4), "tag-1", "other")
    other.replace(path)  # another cell's records swapped in under this cell's sidecar
    assert "checksum mismatch" in read_cell_records(path, "tag-1", "raw")[2]


def test_records_without_checksum_are_recomputed(tmp_path):
    path = tmp_path / "raw.csv"
    records_frame().to_csv(path, index=False)
    path.with_suffix(".json").write_text(json.dumps({"tag": "t", "cell": "raw"}))
    records, _, why = read_cell_records(path, "t", "raw")
    assert records is None and "no checksum" in why


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_single_byte_change_is_detected(tmp_path, data):
    path = tmp_path / "raw.csv"
    write_cell_records(path, records_frame(), "tag", "raw")
    blob = bytearray(path.read_bytes())
    position = data.draw(st.integers(0, len(blob) - 1))
    value = data.draw(st.integers(0, 255).filter(lambda v: v != blob[position]))
    blob[position] = value
    path.write_bytes(bytes(blob))
    assert read_cell_records(path, "tag", "raw")[0] is None


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_single_byte_change_of_the_sidecar_is_detected(tmp_path, data):
    path = tmp_path / "raw.csv"
    write_cell_records(path, records_frame(), "tag", "raw", describe={"raw": {"seconds": 0.5}})
    sidecar = path.with_suffix(".json")
    original = json.loads(sidecar.read_text())
    blob = bytearray(sidecar.read_bytes())
    position = data.draw(st.integers(0, len(blob) - 1))
    blob[position] = data.draw(st.integers(0, 255).filter(lambda v: v != blob[position]))
    sidecar.write_bytes(bytes(blob))
    try:
        unchanged = json.loads(bytes(blob)) == original  # e.g. a space turned into a tab
    except ValueError:
        unchanged = False
    assert unchanged or read_cell_records(path, "tag", "raw")[0] is None


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    how=st.sampled_from(["duplicate", "delete", "truncate", "append", "swap-sidecar"]),
    row=st.integers(0, 5),
    cut=st.integers(1, 200),
)
def test_any_row_corruption_is_detected(tmp_path, how, row, cut):
    path = tmp_path / "raw.csv"
    write_cell_records(path, records_frame(), "tag", "raw")
    lines = path.read_bytes().splitlines(keepends=True)  # header + 6 rows
    body = lines[1:]
    if how == "duplicate":
        body.insert(row, body[row])
    elif how == "delete":
        del body[row]
    elif how == "append":
        body.append(body[row])
    if how == "truncate":
        blob = b"".join(lines)
        path.write_bytes(blob[: max(0, len(blob) - cut)])
    elif how == "swap-sidecar":
        write_cell_records(tmp_path / "b.csv", records_frame(5), "tag", "raw")
        (tmp_path / "b.json").replace(path.with_suffix(".json"))
    else:
        path.write_bytes(b"".join([lines[0], *body]))
    assert read_cell_records(path, "tag", "raw")[0] is None


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda f: pd.concat([f, f.iloc[:1]]), "twice"),
        (lambda f: f.iloc[1:], "records for"),
        (
            lambda f: f.assign(correct=f["correct"].astype(object).where(f.index > 0, "")),
            "True/False",
        ),
        (lambda f: f.assign(error_m=f["error_m"].where(f.index > 0, np.inf)), "finite"),
        (lambda f: f.assign(condition="sunny"), "records for"),
    ],
)
def test_check_records_refuses_incomplete_or_invalid(damage, message):
    frame = records_frame()
    assert message in check_records(damage(frame), expected_ids(frame))


@pytest.mark.slow
@given(st.dictionaries(st.text(max_size=5), st.integers() | st.text(max_size=5), max_size=5))
def test_seal_round_trips_and_any_change_is_detected(data):
    sealed = json.loads(json.dumps(seal(data)))
    assert unseal(sealed) is None
    sealed["__changed__"] = 1
    assert unseal(sealed) is not None
    assert unseal(data) == "no checksum" and unseal(data, required=False) is None


# ----------------------------------------------------------------------------- numbers


class _Named:
    name, dim = "nanny", 4


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_descriptors_name_the_describer_and_images(bad):
    desc = np.ones((7, 4), np.float32)
    desc[3, 1] = bad
    ids = [f"img{i}" for i in range(7)]
    with pytest.raises(VPRBenchError, match=r"describer 'nanny'.*1 of 7 images, first: img3"):
        check_descriptors(desc, _Named(), ids)
    with pytest.raises(VPRBenchError, match="declares dim = 4"):
        check_descriptors(np.ones((7, 5), np.float32), _Named(), ids)
    check_descriptors(np.ones((7, 4), np.float32), _Named(), ids)


def test_cache_refuses_to_store_or_load_non_finite(tmp_path):
    from vprbench.cache import DescriptorCache
    from vprbench.cache_format import DamagedChunk as _Damaged
    from vprbench.cache_format import decode_chunk as _decode
    from vprbench.cache_format import encode_chunk as _encode

    cache = DescriptorCache(tmp_path)
    key = cache.key("d", "ds", "none", None)
    bad = np.ones((2, 3), np.float32)
    bad[1, 0] = np.nan
    with pytest.raises(VPRBenchError, match="non-finite"):
        cache.get(key, ["a", "b"], lambda pos: bad)
    assert cache.size_bytes() == 0
    with pytest.raises(_Damaged):
        _decode(_encode(key, ["a", "b"], bad), key)  # a chunk holding NaN is damaged


# ----------------------------------------------------------------------------- checkpoints


def test_checkpoint_digest_detects_a_flipped_bit(tmp_path):
    path = tmp_path / "step_000002.pt"
    path.write_bytes(b"\x00" * 64)
    assert sidecar_damage(path) == "no checksum"
    import hashlib

    write_sidecar_digest(path, hashlib.sha256(path.read_bytes()).hexdigest())
    assert sidecar_damage(path) is None
    blob = bytearray(path.read_bytes())
    blob[10] ^= 0x40
    path.write_bytes(bytes(blob))
    assert sidecar_damage(path) == "checksum mismatch"
    path.unlink()
    assert sidecar_damage(path) == "missing"


def _train_toy(tmp_path, **extra):
    from tests.test_train import tiny_model
    from tests.test_train import toy as toy_fixture
    from vprbench.losses import build_loss
    from vprbench.train import train

    images, triplets = toy_fixture.__wrapped__()
    model = tiny_model()
    kw = {"batch_size": 8, "lr": 0.05, "seed": 5, "optimizer": "sgd", "bn": "train"}
    result = train(model, images, triplets[:64], build_loss("TL"), **kw, **extra)
    return model, result


@pytest.mark.slow
def test_damaged_last_checkpoint_is_retrained_not_used(tmp_path):
    import torch

    ckpt = tmp_path / "ckpt"
    ref, _ = _train_toy(tmp_path, checkpoint_dir=tmp_path / "ref", checkpoint_every=2)
    _train_toy(tmp_path, checkpoint_dir=ckpt, checkpoint_every=2)
    last = sorted(ckpt.glob("step_*.pt"))[-1]
    blob = bytearray(last.read_bytes())
    blob[len(blob) // 2] ^= 0x01  # one flipped bit in the weights
    last.write_bytes(bytes(blob))
    model, result = _train_toy(tmp_path, checkpoint_dir=ckpt, checkpoint_every=2)
    assert result.discarded == [f"{last.name}: checksum mismatch"]
    assert result.resumed_from == 6
    for a, b in zip(model.state_dict().values(), ref.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert sidecar_damage(last) is None  # written again


@pytest.mark.slow
def test_selection_whose_chosen_checkpoint_is_gone_is_redone(tmp_path):
    from vprbench.finetune.stage import _check_stored
    from vprbench.integrity import file_sha256
    from vprbench.results import write_json

    _train_toy(tmp_path, checkpoint_dir=tmp_path, checkpoint_every=2)
    saved = sorted(tmp_path.glob("step_*.pt"))
    chosen = {"checkpoint": saved[0].name, "scores": {}, "checkpoints": [p.name for p in saved]}
    chosen["checkpoint_sha256"] = file_sha256(saved[0])
    write_json(tmp_path / "selection.json", seal(chosen))
    assert _check_stored(tmp_path) == []  # intact: reused
    saved[0].unlink()
    why = _check_stored(tmp_path)
    assert (len(why) == 1 and "chosen" in why[0]) or "listed" in why[0]
    assert not (tmp_path / "selection.json").exists() and not list(tmp_path.glob("step_*"))
    # an edited selection is not trusted either
    _train_toy(tmp_path, checkpoint_dir=tmp_path, checkpoint_every=2)
    chosen["checkpoint_sha256"] = file_sha256(tmp_path / saved[0].name)
    sealed = seal(chosen)
    sealed["checkpoint"] = saved[-1].name
    write_json(tmp_path / "selection.json", sealed)
    assert "selection.json: checksum mismatch" in _check_stored(tmp_path)[0]


# ----------------------------------------------------------------------------- gate


def _gate_runs():
    from tests.test_gate import flips, make_run

    return make_run, flips


def test_gate_refuses_empty_or_invalid_outcomes_and_missing_cells():
    from vprbench.gate import GateMismatch, GateRules, compare

    make_run, flips = _gate_runs()
    base = make_run({"night": flips(50, 5), "sunny": flips(50, 5)})
    blank = make_run({"night": flips(50, 5), "sunny": flips(50, 5)})
    blank.queries["correct"] = blank.queries["correct"].astype(object)
    blank.queries.loc[3, "correct"] = np.nan
    with pytest.raises(GateMismatch, match="1 empty outcomes"):
        compare(base, blank, GateRules())
    odd = make_run({"night": flips(50, 5), "sunny": flips(50, 5)})
    odd.queries["correct"] = odd.queries["correct"].astype(object)
    odd.queries.loc[0, "correct"] = "maybe"
    with pytest.raises(GateMismatch, match="invalid outcome 'maybe'"):
        compare(base, odd, GateRules())
    one = make_run({"night": flips(50, 5)})
    with pytest.raises(GateMismatch, match="only in baseline: raw / env / sunny"):
        compare(base, one, GateRules())
    result = compare(base, blank, GateRules(), allow_missing=True)
    assert any("empty outcomes" in m for m in result.missing)
    assert set(result.table["cell"]) == {"raw / env / sunny", "raw / env / night"}
    dup = make_run({"night": flips(50, 5), "sunny": flips(50, 5)})
    dup.queries = pd.concat([dup.queries, dup.queries.iloc[:1]], ignore_index=True)
    with pytest.raises(GateMismatch, match="duplicated queries in current"):
        compare(base, dup, GateRules())


# ----------------------------------------------------------------------------- environment


def test_write_atomic_turns_a_full_disk_into_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    target = tmp_path / "summary.csv"
    with pytest.raises(ResourceError) as info:
        write_text(target, "x")
    assert str(info.value) == f"cannot write {target}: no space left on the device (ENOSPC)"
    assert isinstance(info.value, OSError) and info.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []  # the temporary was removed


@pytest.mark.parametrize(
    "where, code",
    [
        (lambda t: t / "file" / "sub" / "x.csv", "ENOTDIR"),
        (lambda t: t / ("n" * 300), "ENAMETOOLONG"),
    ],
)
def test_write_atomic_names_path_and_cause(tmp_path, where, code):
    (tmp_path / "file").write_text("")
    with pytest.raises(ResourceError, match=rf"cannot write .*\({code}\)$"):
        write_text(where(tmp_path), "x")


def test_check_writable_refuses_read_only_and_file_paths(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    with pytest.raises(ResourceError, match=r"results folder is not usable.*\((ENOTDIR|EEXIST)\)"):
        check_writable(tmp_path / "file", "results folder")
    real = results_module.tempfile.mkstemp

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", kwargs.get("dir"))

    monkeypatch.setattr("vprbench.faults.tempfile.mkstemp", read_only)
    with pytest.raises(ResourceError, match=r"cache folder is not usable.*read-only.*\(EROFS\)"):
        check_writable(tmp_path / "c", "cache folder")
    monkeypatch.setattr("vprbench.faults.tempfile.mkstemp", real)
    assert check_writable(tmp_path / "c", "cache folder") == tmp_path / "c"
    assert list((tmp_path / "c").iterdir()) == []  # the probe was removed


def test_stale_temporaries_are_cleaned_but_nothing_else(tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    stale = [plots / ".bars.png.k2_x9aq1.png", tmp_path / "cells" / ".raw.csv.abcd1234.csv"]
    stale.append(tmp_path / "x.tmp")
    keep = [plots / "bars.png", tmp_path / LOCK_NAME, tmp_path / ".gitignore"]
    for path in [*stale, *keep]:
        path.parent.mkdir(exist_ok=True)
        path.write_text("")
    assert sorted(clean_stale_temporaries(tmp_path)) == sorted(stale)
    assert all(p.exists() for p in keep)


def test_sigterm_is_handled_like_ctrl_c(capsys, monkeypatch):
    with pytest.raises(KeyboardInterrupt), sigterm_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
    import vprbench.cli.catalog as cli

    def terminated(args):
        os.kill(os.getpid(), signal.SIGTERM)
        return 0

    monkeypatch.setattr(cli, "_cmd_list", terminated)
    assert main(["list"]) == 143
    err = capsys.readouterr().err
    assert err == "vprbench: terminated (SIGTERM); finished cells are kept and a rerun resumes\n"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


# ----------------------------------------------------------------------------- end to end

TINY = {
    "name": "tiny-integrity",
    "seed": 0,
    "dataset": {
        "adapter": "synthetic",
        "environment": "synth-office-a",
        "params": {"height": 32, "width": 128, "map_spacing": 1.0, "query_spacing": 1.5},
    },
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw", "fourier"],
    "localization": {"mode": "hierarchical", "d": 0.5},
}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity")
    protocol = root / "tiny.yaml"
    protocol.write_text(yaml.safe_dump(TINY))
    args = ["run", str(protocol), "--no-progress", "--cache", str(root / "cache")]
    assert main([*args, "--results", str(root / "ref")]) == 0
    return root, protocol, args


def _copy_reference(root, name):
    import shutil

    target = root / name
    shutil.copytree(root / "ref", target)
    return target, target / "tiny-integrity"


CORRUPTIONS = {
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),
    "flipped correct": lambda p: p.write_text(p.read_text().replace("True", "False", 1)),
    "edited error_m": lambda p: p.write_text(p.read_text().replace(".", "9.", 1)),
    "duplicated rows": lambda p: p.write_text(p.read_text() + p.read_text().splitlines()[1] + "\n"),
    "swapped in": lambda p: p.write_bytes((p.parent / "fourier.csv").read_bytes()),
}


@pytest.mark.slow
@pytest.mark.parametrize("how", list(CORRUPTIONS))
def test_damaged_cell_records_are_recomputed_not_reused(workspace, how, capsys):
    root, _, args = workspace
    results, out_dir = _copy_reference(root, f"damaged-{how.replace(' ', '-')}")
    CORRUPTIONS[how](out_dir / "cells" / "raw.csv")
    capsys.readouterr()
    assert main([*args, "--results", str(results)]) == 0
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["cells_resumed"] == ["fourier"]
    assert [r["what"] for r in manifest["recomputed"]] == ["cell records raw.csv"]
    assert "recomputed cell records raw.csv" in capsys.readouterr().out
    ref = pd.read_csv(root / "ref" / "tiny-integrity" / "queries.csv")
    now = pd.read_csv(out_dir / "queries.csv")
    pd.testing.assert_frame_equal(ref.drop(columns="search_ms"), now.drop(columns="search_ms"))
    summary = pd.read_csv(out_dir / "summary.csv").set_index("cell")
    # the resumed cell's timing comes from its records (the recomputed one's descriptors
    # all came from the cache, so it has no describing time to report)
    assert np.isfinite(summary.loc["fourier", "describe_ms_per_query"]).all()


@pytest.mark.slow
def test_resumed_run_keeps_describe_timing(workspace):
    root, _, args = workspace
    results, out_dir = _copy_reference(root, "resumed")
    assert main([*args, "--results", str(results)]) == 0
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert "0 cells to run, 2 finished before" in (out_dir / "run.log").read_text()
    ref = json.loads((root / "ref" / "tiny-integrity" / "manifest.json").read_text())
    # the stored per-cell timing, summed, is what the reference holds; had it differed,
    # the manifest would have been rewritten rather than kept as it is
    assert manifest["describers"] == ref["describers"] and manifest["recomputed"] == []
    assert unseal(manifest) is None


#: Console lines of a run without a terminal (one per stage and cell), not errors.
PROGRESS_LINES = ("vprbench: load ", "vprbench: synth-", "vprbench: summary ", "vprbench: cell ")


@pytest.mark.slow
def test_nan_describer_is_refused_with_one_line(workspace, tmp_path, capsys):
    root, _, _ = workspace
    data = {**TINY, "name": "tiny-nan", "describers": [{"name": "tests.plugins:NaNRaw"}]}
    path = tmp_path / "nan.yaml"
    path.write_text(yaml.safe_dump(data))
    capsys.readouterr()
    code = main(["run", str(path), "--no-progress", "--results", str(tmp_path / "r"),
                 "--cache", str(root / "cache")])  # fmt: skip
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if not line.startswith(PROGRESS_LINES)]
    assert code == 2 and len(errors) == 1
    assert "describer 'nan-raw' returned non-finite (NaN or inf) descriptors" in err
    assert not (tmp_path / "r" / "tiny-nan" / "summary.csv").exists()


def test_unwritable_results_folder_is_found_before_any_work(
    workspace, tmp_path, capsys, monkeypatch
):
    _, protocol, _ = workspace
    import vprbench.execute as execute_module

    monkeypatch.setattr(execute_module, "run_environment", lambda *a: pytest.fail("work started"))
    (tmp_path / "file").write_text("")
    code = main(["run", str(protocol), "--no-progress", "--results", str(tmp_path / "file")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "results folder is not usable" in err
    assert str(tmp_path / "file") in err


def test_second_run_says_who_holds_the_lock_and_gives_up(workspace, capsys):
    from filelock import FileLock

    root, _, args = workspace
    out_dir = root / "ref" / "tiny-integrity"
    held = FileLock(str(out_dir / LOCK_NAME))
    held.acquire()
    (out_dir / HOLDER_NAME).write_text(json.dumps({"pid": 4242, "host": "box", "since": "t"}))
    try:
        code = main([*args, "--results", str(root / "ref"), "--lock-timeout", "0.2"])
    finally:
        held.release()
        (out_dir / HOLDER_NAME).unlink()
    err = capsys.readouterr().err
    assert code == 2
    assert "in use by pid 4242 on box (since t); waiting up to 0.2 s" in err
    assert err.strip().splitlines()[-1].endswith("gave up after 0.2 s (--lock-timeout)")


def test_stale_plot_temporary_is_removed_at_start(workspace):
    root, _, args = workspace
    results, out_dir = _copy_reference(root, "stale")
    stale = out_dir / "plots" / ".bars.png.q1w2e3r4.png"
    stale.write_bytes(b"half a png")
    assert main([*args, "--results", str(results)]) == 0
    assert not stale.exists()


def _disk_full_for(monkeypatch, name: str):
    """Every write of a file called ``name`` meets a full disk; returns the real writer."""
    real = results_module.write_atomic

    def full_for(path, write):
        if Path(path).name == name:
            return real(path, lambda tmp: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full")))
        return real(path, write)

    monkeypatch.setattr(results_module, "write_atomic", full_for)
    return real


def test_full_results_disk_gives_one_line(workspace, monkeypatch, capsys):
    root, _, args = workspace
    results, out_dir = _copy_reference(root, "full")
    _disk_full_for(monkeypatch, "summary.csv")
    capsys.readouterr()
    assert main([*args, "--results", str(results)]) == 2
    err = capsys.readouterr().err
    err = "".join(line for line in err.splitlines(True) if not line.startswith(PROGRESS_LINES))
    cause = "no space left on the device (ENOSPC)"
    assert err == f"vprbench: error: cannot write {out_dir / 'summary.csv'}: {cause}\n"
    assert not list(out_dir.glob(".summary.csv.*"))


def test_a_failed_rerun_leaves_the_finished_runs_log_and_writes_its_own_beside(
    workspace, monkeypatch, capsys
):
    root, _, args = workspace
    results, out_dir = _copy_reference(root, "full-log")
    finished = (out_dir / "run.log").read_bytes()
    real = _disk_full_for(monkeypatch, "summary.csv")
    assert main([*args, "--results", str(results)]) == 2
    assert (out_dir / "run.log").read_bytes() == finished  # the finished run's, untouched
    assert "summary and figures: stopped" in (out_dir / "run.failed.log").read_text()
    assert not (out_dir / "run.log.partial").exists()
    monkeypatch.setattr(results_module, "write_atomic", real)
    assert main([*args, "--results", str(results)]) == 0  # a run that finishes: its log
    assert (out_dir / "run.log").read_bytes() != finished
    assert not (out_dir / "run.failed.log").exists()


def test_a_log_file_on_a_full_disk_prints_no_tracebacks(tmp_path, capsys, monkeypatch):
    from vprbench.runlog import log, run_log

    monkeypatch.setattr(log, "handlers", [])  # no console handler of an earlier test
    with run_log(tmp_path):
        handler = next(h for h in log.handlers if isinstance(h, logging.FileHandler))

        def full(text):
            raise OSError(errno.ENOSPC, "No space left on device")

        handler.stream.write = full
        for _ in range(3):
            log.warning("a line the disk cannot take")
    assert "Traceback" not in capsys.readouterr().err


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


# ----------------------------------------------------------------------------- shared caches


def _tree(folder: Path) -> dict[str, tuple[int, str]]:
    """{relative path: (mtime_ns, sha256)} of every file under ``folder``."""
    import hashlib

    return {
        str(p.relative_to(folder)): (
            p.stat().st_mtime_ns,
            hashlib.sha256(p.read_bytes()).hexdigest(),
        )
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def read_only_disk(monkeypatch):
    """Make every folder under the returned list refuse writes as a read-only mount does
    (as root, file modes would not stop a write)."""
    import tempfile

    from vprbench import results as results_module

    roots: list[Path] = []

    def under(path) -> bool:
        path = Path(path).absolute()
        return any(path == r or r in path.parents for r in roots)

    def refuse(path):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    real_mkstemp, real_replace, real_mkdir = tempfile.mkstemp, os.replace, Path.mkdir

    def mkstemp(*args, **kwargs):
        if under(kwargs.get("dir") or "."):
            refuse(kwargs.get("dir"))
        return real_mkstemp(*args, **kwargs)

    def replace(src, dst, *args, **kwargs):
        if under(dst):
            refuse(dst)
        return real_replace(src, dst, *args, **kwargs)

    def mkdir(self, *args, **kwargs):
        if under(self) and not self.exists():
            refuse(self)
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert results_module.tempfile is tempfile
    return roots


@pytest.mark.slow
def test_a_read_only_cache_is_reused_and_never_written(tmp_path, read_only_disk):
    from vprbench.run import run_protocol
    from vprbench.validate import parse_protocol

    protocol = parse_protocol({**TINY, "name": "tiny-shared"})
    cache = tmp_path / "shared-cache"
    warm = run_protocol(protocol, results_root=tmp_path / "warm", cache_dir=cache, progress=False)
    before = _tree(cache)
    read_only_disk.append(cache.absolute())
    with pytest.raises(ResourceError):  # what every writer now meets there
        write_text(cache / "probe.txt", "x")

    overlay = tmp_path / "overlay"
    with logged_warning(f"the cache {cache} is read only here: reusing") as said:
        again = run_protocol(protocol, results_root=tmp_path / "a", cache_dir=cache,
                             cache_overlay=overlay, progress=False)  # fmt: skip
    (line,) = [r.getMessage() for r in said]  # one line
    assert str(overlay) in line
    assert again.manifest["cache"]["described"] == 0  # everything it held was reused
    cols = ["cell", "condition", "room_accuracy", "recall_at_1"]
    pd.testing.assert_frame_equal(again.summary[cols], warm.summary[cols])
    assert _tree(cache) == before

    # what the cache lacks (another describer) is computed, and goes to the overlay
    more = parse_protocol({**TINY, "name": "tiny-shared", "describers": ["raw", "hog"]})
    grown = run_protocol(more, results_root=tmp_path / "b", cache_dir=cache,
                         cache_overlay=overlay, progress=False)  # fmt: skip
    assert grown.manifest["cache"]["described"] > 0 and _tree(cache) == before
    own = [p for p in overlay.rglob("*") if p.is_file() and not p.is_symlink()]
    assert any("descriptors" in p.parts for p in own)

    # no overlay named: a temporary one, removed after the run
    with logged_warning("is read-only: reusing"):
        alone = run_protocol(more, results_root=tmp_path / "c", cache_dir=cache, progress=False)
    pd.testing.assert_frame_equal(alone.summary[cols], grown.summary[cols])
    assert _tree(cache) == before
