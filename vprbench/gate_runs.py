"""The runs a gate compares: reading a results folder (verified by its seal), and blessing
one as the baseline.

:func:`load_run` reads a folder's manifest and per-query records into a :class:`Run`,
refusing (:class:`GateMismatch`) one whose seal is missing or does not match unless
``allow_unsealed``; :func:`bless` stores a run as the new baseline, swapped in whole.
:mod:`vprbench.gate` compares two of them; reports read them too.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vprbench.errors import VPRBenchError
from vprbench.integrity import file_sha256, seal, unseal
from vprbench.metrics import CELL_KEYS, restore_strings
from vprbench.results import make_dir_like_mkdir, read_table, write_json, write_table

__all__ = [
    "BASELINE_COLUMNS",
    "CELL_COLUMNS",
    "OUTCOMES",
    "GateMismatch",
    "Run",
    "bless",
    "load_run",
    "with_mode",
]

#: Per-query outcome behind each gated metric.
OUTCOMES = {"room_accuracy": "room_correct", "recall_at_1": "correct", "recall_at_5": "top5"}
CELL_COLUMNS = [*CELL_KEYS, "condition"]
BASELINE_COLUMNS = [*CELL_COLUMNS, "query_id", "room_correct", "correct", "first_correct_rank"]


class GateMismatch(VPRBenchError):
    """The two runs are not comparable (exit code 2)."""

    exit_code = 2


@dataclass
class Run:
    """What the gate needs from a results folder (or a blessed baseline)."""

    path: Path
    manifest: dict[str, Any]
    queries: pd.DataFrame
    #: accepted without a seal (``allow_unsealed``): its records are not verified
    unsealed: bool = False


def with_mode(queries: pd.DataFrame) -> pd.DataFrame:
    """Records blessed before they carried ``mode``: single-step cells have no room outcome."""
    if "mode" in queries.columns or "room_correct" not in queries.columns:
        return queries
    room = queries["room_correct"].replace("", None)
    return queries.assign(mode=room.isna().map({True: "global", False: "hierarchical"}))


def load_run(path: Path, allow_unsealed: bool = False, flag: str = "--allow-unsealed") -> Run:
    """Read a results folder's manifest and per-query records, verified by its seal.

    ``flag``: how the caller's command accepts an unsealed folder ("" when it cannot).
    """
    path = Path(path)
    manifest_path, queries_path = path / "manifest.json", path / "queries.csv"
    for needed in (manifest_path, queries_path):
        if not needed.exists():
            raise GateMismatch(f"{path}: not a results folder ({needed.name} missing)")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (ValueError, UnicodeDecodeError):
        raise GateMismatch(f"{manifest_path}: not valid JSON") from None
    damage = unseal(manifest, required=False)  # an unsealed one is judged just below
    if damage is not None:
        raise GateMismatch(f"{manifest_path}: {damage}")
    files = manifest.get("files_sha256") if isinstance(manifest, dict) else None
    expected = files.get(queries_path.name) if isinstance(files, dict) else None
    unsealed = "sha256" not in manifest or expected is None
    if unsealed and not allow_unsealed:
        raise GateMismatch(
            f"{manifest_path}: no seal (no sha256, or no files_sha256 for queries.csv): "
            "its records cannot be verified, so they are not judged; make it again with "
            "this vprbench (run, or bless)"
            + (f", or use {flag} to judge them anyway" if flag else "")
        )
    if expected is not None and file_sha256(queries_path) != expected:
        raise GateMismatch(
            f"{queries_path}: checksum mismatch with manifest.json (edited or damaged)"
        )
    try:
        queries = with_mode(restore_strings(read_table(queries_path)))
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise GateMismatch(f"{queries_path}: unreadable ({type(exc).__name__})") from None
    missing = [c for c in BASELINE_COLUMNS if c not in queries.columns]
    if missing:
        raise GateMismatch(f"{queries_path}: missing columns {missing}")
    for column in ("room_correct", "correct"):
        queries[column] = queries[column].map(_as_outcome)
    rank = pd.to_numeric(queries["first_correct_rank"], errors="coerce")
    queries["top5"] = rank.between(1, 5).where(rank.notna(), other=None)
    return Run(path, manifest, queries, unsealed=unsealed)


_OUTCOME_VALUES = {True: True, False: False, "True": True, "False": False}


def _as_outcome(value: Any) -> Any:
    """True/False as stored (CSV turns a column with one odd value into strings); NaN
    stays empty; anything else is kept as is, so the gate names it as invalid."""
    if isinstance(value, float) and value != value:
        return value
    return _OUTCOME_VALUES.get(value, value) if isinstance(value, bool | str) else value


def bless(results_dir: Path, baseline_dir: Path) -> Path:
    """Store a run as the new baseline: the per-query outcomes and the manifest.

    The new baseline is assembled in a temporary folder beside the target and swapped
    in with renames, so an interrupted bless leaves the old baseline intact.
    """
    run = load_run(results_dir)
    baseline_dir = Path(baseline_dir)
    baseline_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=baseline_dir.parent, prefix=f".{baseline_dir.name}."))
    make_dir_like_mkdir(staging)
    try:
        write_table(staging / "queries.csv", run.queries[BASELINE_COLUMNS])
        files = {"queries.csv": file_sha256(staging / "queries.csv")}
        write_json(staging / "manifest.json", seal({**run.manifest, "files_sha256": files}))
        summary = Path(results_dir) / "summary.csv"
        if summary.exists():
            shutil.copyfile(summary, staging / "summary.csv")
        old = None
        if baseline_dir.exists():
            old = baseline_dir.with_name(f".{baseline_dir.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            baseline_dir.rename(old)
        staging.rename(baseline_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return baseline_dir
